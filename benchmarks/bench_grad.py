"""The cost of one derivative of a run's cost against one forward run: compile and run time apart.

    python benchmarks/bench_grad.py [--scenario paper-smooth] [--duration 2] [--repeats 3]
                                    [--mode forward|reverse|both] [--out benchmarks/results/grad.json]

Three programs of the same scenario and duration, each compiled once and run ``--repeats`` times
(median wall seconds, with min and max): the simulator's own run (``slung.Runner``, its compiled
chunk program), the pure run ``slung.rollout`` under ``jax.jit`` (a ``scan`` of the same control
period, the program the derivative differentiates), and ``slung.value_and_grad`` of the RMS load
error with respect to every gain, in forward mode (one tangent per gain), reverse mode (one
backward pass over checkpointed pieces of the run) or both (``--mode``). The persistent compile
caches are off, so every compile is a first compile. The machine's load average (1 min) is
recorded before each program, since a shared machine's load moves the wall figures.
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
    ap.add_argument("--mode", choices=("forward", "reverse", "both"), default="forward")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)

    import jax

    import slung
    from slung._grad import _cost_fn, _program

    sc = slung.scenarios.get(a.scenario).updated(**{"sim.duration": a.duration})
    out = {"scenario": a.scenario, "duration_s": a.duration, "repeats": a.repeats, "cpu_count": os.cpu_count()}
    load = out["load_avg_1min"] = {"start": os.getloadavg()[0]}

    runner = slung.Runner(sc)
    walls = [runner.run(keep_rows=True).wall_time for _ in range(a.repeats)]
    out["simulate"] = {"compile_s": runner.compile_time, "run_s": _stats(walls)}

    load["rollout_cost"] = os.getloadavg()[0]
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

    grads = {}
    for mode in (("forward", "reverse") if a.mode == "both" else (a.mode,)):
        key = "grad_all_gains" if mode == "forward" else "grad_all_gains_reverse"
        load[key] = os.getloadavg()[0]
        prog, theta0, tr0, _, compile_s, _ = _program("rms_load_error", sc, "gains", {}, mode)
        walls = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            g, (value, status, _, events) = jax.block_until_ready(prog(theta0, tr0))
            walls.append(time.perf_counter() - t0)
        grads[mode] = g
        out[key] = {"mode": mode, "n_params": int(theta0.size), "compile_s": compile_s, "run_s": _stats(walls),
                    "events": int(events), "status": slung.STATUS[int(status)], "cost": float(value)}
        sfx = "" if mode == "forward" else "_reverse"
        out["ratio_run_grad%s_over_simulate" % sfx] = out[key]["run_s"]["median"] / out["simulate"]["run_s"]["median"]
        out["ratio_compile_grad%s_over_rollout" % sfx] = out[key]["compile_s"] / out["rollout_cost"]["compile_s"]
        out["ratio_run_grad%s_over_rollout" % sfx] = out[key]["run_s"]["median"] / out["rollout_cost"]["run_s"]["median"]
    if len(grads) == 2:  # the two modes' derivatives, relative to the largest component
        import numpy as np

        f, r = np.asarray(grads["forward"]), np.asarray(grads["reverse"])
        out["reverse_vs_forward_max_rel"] = float(np.max(np.abs(r - f)) / np.max(np.abs(f)))
    load["end"] = os.getloadavg()[0]
    print(json.dumps(out, indent=1))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
