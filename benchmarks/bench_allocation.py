"""Allocations compared in closed loop, and the cost of a constrained allocation step.

    python benchmarks/bench_allocation.py [--duration 20] [--cost-duration 0.5] [--out FILE]

For paper-smooth and ring --n 12, for each of paper, min-norm, qp and min-thrust: load error
RMS, peak thrust, energy (momentum theory, slung.allocation.induced_power integrated over
the run and summed over the UAVs), minimum tension, time with a cable slack, minimum distance
between two UAVs, steps whose allocation was infeasible, and the real-time factor. Then the
per-step cost of a run of ring --n N (N = 3, 12, 100) with each allocation, compile time apart
(best of three warm runs, wall and process CPU time, with the load average). Prints a table and
writes benchmarks/results/allocation.json.

    python benchmarks/bench_allocation.py --scenarios "" --out benchmarks/results/allocation_cost.json

measures the step costs only.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

import slung
from slung.allocation import induced_power

METHODS = ("paper", "min-norm", "qp", "min-thrust")


def min_separation(x: np.ndarray) -> float:
    """Smallest distance between two UAVs over the run; x (T, n, 3), m."""
    n = x.shape[1]
    if n < 2:
        return float("nan")
    i, j = np.triu_indices(n, 1)
    best = np.inf
    for k in range(0, x.shape[0], 500):  # in blocks: (T, pairs) can be large
        d = np.linalg.norm(x[k:k + 500, i] - x[k:k + 500, j], axis=-1)
        best = min(best, float(d.min()))
    return best


def closed_loop(name: str, n: int | None, method: str, duration: float) -> dict:
    sc = slung.scenarios.get(name, n).updated(**{"sim.duration": duration, "allocation.method": method})
    r = slung.simulate(sc)
    m = r.metrics
    log = r.log
    dt = sc.sim.control_dt
    energy = float(np.sum(induced_power(np.asarray(log.f))) * dt)
    slack = m.get("slack", {})
    return {
        "scenario": name if n is None else f"{name} --n {n}",
        "allocation": method,
        "status": r.status,
        "t_fail": r.t_fail,
        "load_error_rms_m": m["load_error"]["all"]["rms"],
        "peak_thrust_N": m["thrust"]["peak"],
        "energy_J": energy,
        "min_tension_N": m["tension"]["min"],
        "slack_time_s": slack.get("total_time"),
        "min_uav_separation_m": min_separation(np.asarray(log.state.x)),
        "infeasible_steps": m.get("alloc_infeasible", 0),
        "real_time_factor": m["real_time_factor"],
        "compile_time_s": m["compile_time"],
    }


def step_cost(n: int, method: str, duration: float, repeats: int = 3) -> dict:
    """Cost of a control step of ring --n n: the best of ``repeats`` warm runs, wall and process
    CPU time over the steps (the CPU time is less sensitive to other load on the machine)."""
    sc = slung.scenarios.get("ring", n).updated(**{"sim.duration": duration, "allocation.method": method})
    runner = slung.Runner(sc)
    runner.run()  # warm
    wall = cpu = np.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        r = runner.run()
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    steps = int(r.metrics["steps"])
    return {"n": n, "allocation": method, "compile_time_s": runner.compile_time, "steps": steps,
            "us_per_step": 1e6 * wall / steps, "cpu_us_per_step": 1e6 * cpu / steps, "status": r.status,
            "infeasible_steps": r.metrics.get("alloc_infeasible", 0), "load_average": os.getloadavg()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="closed-loop runs, s")
    ap.add_argument("--cost-duration", type=float, default=0.5, help="step-cost runs, s")
    ap.add_argument("--sizes", default="3,12,100", help="team sizes of the step-cost runs ('' for none)")
    ap.add_argument("--scenarios", default="paper-smooth,ring", help="closed-loop scenarios (ring is --n 12)")
    ap.add_argument("--cost-methods", default=",".join(METHODS), help="allocations of the step-cost runs")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "allocation.json")
    args = ap.parse_args()

    rows = []
    for name in filter(None, args.scenarios.split(",")):
        n = 12 if name == "ring" else None
        for method in METHODS:
            row = closed_loop(name, n, method, args.duration)
            rows.append(row)
            print(json.dumps(row), flush=True)
    cost = []
    methods = [m for m in args.cost_methods.split(",") if m]
    for n in (int(s) for s in args.sizes.split(",") if s):
        for method in methods:
            c = step_cost(n, method, args.cost_duration)
            cost.append(c)
            print(json.dumps(c), flush=True)
    # each allocation's step cost over min-norm's, same n (wall and CPU time)
    ratio: dict = {}
    for c in cost:
        base = [b for b in cost if b["n"] == c["n"] and b["allocation"] == "min-norm"]
        if base and c["allocation"] != "min-norm":
            ratio.setdefault(c["allocation"], {})[c["n"]] = {
                "wall": c["us_per_step"] / base[0]["us_per_step"], "cpu": c["cpu_us_per_step"] / base[0]["cpu_us_per_step"]}
    print("step cost / min-norm:", json.dumps(ratio))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    out = {"closed_loop": rows, "step_cost": cost, "over_min_norm": ratio,
           "duration_s": args.duration, "cost_duration_s": args.cost_duration,
           "machine": platform.platform(), "python": platform.python_version()}
    # a part that was not run this time (--scenarios "" or --sizes "") keeps its figures from the file
    old = json.loads(args.out.read_text()) if args.out.is_file() else {}
    if not rows and "closed_loop" in old:
        out.update(closed_loop=old["closed_loop"], duration_s=old.get("duration_s"))
    if not cost and "step_cost" in old:
        out.update(step_cost=old["step_cost"], over_min_norm=old.get("over_min_norm", {}),
                   cost_duration_s=old.get("cost_duration_s"))
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
