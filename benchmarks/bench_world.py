"""Cost of the real-world effects: paper-gusty against paper-smooth, compile and run time apart.

    python benchmarks/bench_world.py [--out benchmarks/results/world.json] [--repeats 5]

Target: paper-gusty runs at no less than half the real-time factor of paper-smooth. Both are
compiled once and timed over complete 20 s runs (the median of ``--repeats``), alternating the
two so that machine load affects both alike.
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
from slung.sim import Runner


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "world.json"))
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    names = ("paper-smooth", "paper-gusty")
    runners, setup = {}, {}
    for name in names:
        t0 = time.perf_counter()
        runners[name] = Runner(slung.scenarios.get(name))
        setup[name] = time.perf_counter() - t0
        runners[name].run()  # warm
    runs = {name: [] for name in names}
    status, steps = {}, {}
    for _ in range(args.repeats):
        for name in names:
            r = runners[name].run()
            runs[name].append(r.wall_time)
            status[name] = r.status
            steps[name] = r.metrics["steps"]
    res = {"machine": {"python": platform.python_version(), "jax": jax.__version__, "cpus": os.cpu_count(),
                       "device": str(jax.devices()[0])}, "scenarios": {}}
    for name in names:
        sc = runners[name].scenario
        med = statistics.median(runs[name])
        # a run that stops early (a failure) is timed over the steps it simulated
        simulated = steps[name] * sc.sim.control_dt
        res["scenarios"][name] = {
            "status": status[name],
            "simulated_s": simulated,
            "compile_s": runners[name].compile_time,
            "build_and_compile_s": setup[name],
            "run_s": {"median": med, "min": min(runs[name]), "max": max(runs[name])},
            "real_time_factor": simulated / med,
        }
        print(f"{name:14s} compile {runners[name].compile_time:6.2f} s   run {med * 1e3:7.1f} ms "
              f"(min {min(runs[name]) * 1e3:.1f}, max {max(runs[name]) * 1e3:.1f})   "
              f"{simulated / med:6.1f}x real time over {simulated:.2f} s   status {status[name]}")
    ratio = res["scenarios"]["paper-gusty"]["real_time_factor"] / res["scenarios"]["paper-smooth"]["real_time_factor"]
    res["rtf_ratio_gusty_over_smooth"] = ratio
    res["target_met"] = ratio >= 0.5
    print(f"paper-gusty / paper-smooth real-time factor: {ratio:.2f} (target >= 0.5: "
          f"{'met' if ratio >= 0.5 else 'NOT met'})")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
