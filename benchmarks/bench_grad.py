"""The cost of one derivative of a run's cost against one forward run: compile and run time apart.

    python benchmarks/bench_grad.py [--scenario paper-smooth] [--duration 2] [--repeats 3]
                                    [--out benchmarks/results/grad.json]

Three programs of the same scenario and duration, each compiled once and run ``--repeats`` times
(median wall seconds, with min and max): the simulator's own run (``slung.Runner``, its compiled
chunk program), the pure run ``slung.rollout`` under ``jax.jit`` (a ``scan`` of the same control
period, the program the derivative differentiates), and ``slung.value_and_grad`` of the RMS load
error with respect to every gain (forward mode: one tangent per gain). The persistent compile
caches are off, so every compile is a first compile.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("SLUNG_NO_CACHE", "1")  # every compile a first compile


def _stats(xs):
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-smooth")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)

    import jax

    import slung
    from slung._grad import _cost_fn, _program

    sc = slung.scenarios.get(a.scenario).updated(**{"sim.duration": a.duration})
    out = {"scenario": a.scenario, "duration_s": a.duration, "repeats": a.repeats}

    runner = slung.Runner(sc)
    walls = [runner.run(keep_rows=True).wall_time for _ in range(a.repeats)]
    out["simulate"] = {"compile_s": runner.compile_time, "run_s": _stats(walls)}

    fn, tr = slung.rollout(sc)
    cost = _cost_fn("rms_load_error")
    t0 = time.perf_counter()
    prog = jax.jit(lambda t: cost(fn(t)[0])).lower(tr).compile()
    compile_s = time.perf_counter() - t0
    walls = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(prog(tr))
        walls.append(time.perf_counter() - t0)
    out["rollout_cost"] = {"compile_s": compile_s, "run_s": _stats(walls)}

    prog, theta0, tr0, _, compile_s = _program("rms_load_error", sc, "gains", {})
    walls = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        _, (value, status, _, events) = jax.block_until_ready(prog(theta0, tr0))
        walls.append(time.perf_counter() - t0)
    out["grad_all_gains"] = {"n_params": int(theta0.size), "compile_s": compile_s, "run_s": _stats(walls),
                             "events": int(events), "status": slung.STATUS[int(status)], "cost": float(value)}
    out["ratio_run_grad_over_simulate"] = out["grad_all_gains"]["run_s"]["median"] / out["simulate"]["run_s"]["median"]
    out["ratio_compile_grad_over_rollout"] = out["grad_all_gains"]["compile_s"] / out["rollout_cost"]["compile_s"]
    out["ratio_run_grad_over_rollout"] = out["grad_all_gains"]["run_s"]["median"] / out["rollout_cost"]["run_s"]["median"]
    print(json.dumps(out, indent=1))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
