"""Simulator speed: compile time apart from run time, steps/s, real-time factor, per-step cost vs n.

    python benchmarks/bench_sim.py [--out benchmarks/results/sim.json] [--repeats 5]

Prints a table and writes JSON. Timings are wall-clock on this machine; the median of
``--repeats`` runs after compilation is reported with min and max.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import jax

import slung
from slung._simulate import Runner


def _time_scenario(sc, repeats):
    """Compile once (``Runner``), then time complete runs as ``slung.simulate`` does them."""
    t0 = time.perf_counter()
    runner = Runner(sc)
    setup_s = time.perf_counter() - t0
    runner.run()  # warm
    runs = []
    for _ in range(repeats):
        r = runner.run()
        runs.append(r.wall_time)
    assert r.status == "ok", "benchmark run did not finish with status ok"
    med = statistics.median(runs)
    steps = r.t.size
    return {
        "n": sc.team.n,
        "steps": steps,
        "control_dt_s": sc.sim.control_dt,
        "simulated_s": sc.sim.duration,
        "compile_s": runner.compile_time,
        "build_and_compile_s": setup_s,
        "run_s": {"median": med, "min": min(runs), "max": max(runs)},
        "steps_per_s": steps / med,
        "us_per_step": med / steps * 1e6,
        "real_time_factor": sc.sim.duration / med,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "sim.json"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sizes", default="3,30,300,3000")
    args = ap.parse_args()

    res = {"machine": {"python": platform.python_version(), "jax": jax.__version__, "cpus": os.cpu_count(),
                       "device": str(jax.devices()[0])}}
    ps = _time_scenario(slung.scenarios.get("paper-smooth"), args.repeats)
    res["paper_smooth"] = ps
    print(f"paper-smooth 20 s: compile {ps['compile_s']:.2f} s, run {ps['run_s']['median'] * 1e3:.1f} ms "
          f"(min {ps['run_s']['min'] * 1e3:.1f}, max {ps['run_s']['max'] * 1e3:.1f}), "
          f"{ps['steps_per_s']:.0f} steps/s, {ps['real_time_factor']:.0f}x real time")
    res["ring"] = []
    print(f"{'n':>6} {'compile s':>10} {'us/step':>10} {'us/step/agent':>14}")
    for n in [int(x) for x in args.sizes.split(",")]:
        sc = slung.scenarios.get("ring", n).updated(**{"sim.duration": 2.0 if n < 1000 else 0.5})
        r = _time_scenario(sc, max(1, args.repeats // 2))
        res["ring"].append(r)
        print(f"{n:>6} {r['compile_s']:>10.2f} {r['us_per_step']:>10.1f} {r['us_per_step'] / n:>14.3f}")
    ns = [r["n"] for r in res["ring"]]
    us = [r["us_per_step"] for r in res["ring"]]
    if len(ns) >= 2:
        import numpy as np

        slope = float(np.polyfit(np.log(ns[1:]), np.log(us[1:]), 1)[0]) if len(ns) > 2 else None
        res["ring_loglog_slope_n30_up"] = slope
        print(f"log-log slope of per-step cost vs n (n >= 30): {slope:.2f} (1.0 = linear)")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
