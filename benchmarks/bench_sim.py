"""Simulator speed: compile time apart from run time, steps/s, real-time factor, per-step cost vs n.

    python benchmarks/bench_sim.py [--out benchmarks/results/sim.json] [--repeats 5] [--rounds 2]
                                   [--sizes 3,30,300,1000,3000] [--cases paper-smooth,paper-smooth-every10,paper]
                                   [--cost] [--baseline no-defaults|no-compile-options]
    python benchmarks/bench_sim.py --large 3:2,300:1,3000:0.5,10000:0.2 [--duration 0.2] [--repeats 2]

``--cases`` also takes ``ring<n>``, ``ring<n>-every10`` and ``ring<n>-lean`` (a large team with rows every
10 steps, or lean rows).

Each case runs in a fresh process (so that compile time is a first compile: the persistent
cache is off), once with slung's XLA loop option (the default) and once without it
(``SLUNG_XLA_DEFAULTS=0``), alternately, ``--rounds`` times: the side-by-side ratio is taken
round by round, so that a shared machine's drifting load falls on both. ``--baseline
no-compile-options`` makes the second process one that keeps the loop option but compiles without
slung's compile options (``slung._jaxsetup.COMPILER_OPTIONS``, no YNNPACK fusions), to measure
those alone. Within a process the
median of ``--repeats`` complete runs after compilation is reported with min and max, as wall
time and as process CPU time (the step runs on one thread, so its CPU time is the figure least
moved by other load; XLA's compile may use several threads, so compile CPU time can exceed
its wall time). Each run's minor page faults and system time are kept too: a run whose row buffer
is fresh memory (about 7200 faults for the 30 MB of a 20 s run) pays the kernel's page work.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

CASES = {
    # name: (scenario, n, duration s, extra settings)
    "paper-smooth": ("paper-smooth", None, 20.0, {}),
    "paper-smooth-every10": ("paper-smooth", None, 20.0, {"sim.log_every": 10}),
    "paper-smooth-lean": ("paper-smooth", None, 20.0, {"sim.log_signals": False}),
    "paper": ("paper", None, 20.0, {}),
}


def _child(case: str):
    """One process: build, compile, run; print one JSON line."""
    os.environ["SLUNG_NO_CACHE"] = "1"
    import slung
    from slung import _jaxsetup
    from slung.sim import Runner

    if os.environ.get("BENCH_NO_COMPILE_OPTIONS") == "1":
        _jaxsetup.COMPILER_OPTIONS.clear()

    if case.startswith("ring"):  # ring<n>, or ring<n>-every10 / ring<n>-lean with fewer rows
        size, _, rows = case[4:].partition("-")
        n = int(size)
        extra = {"": {}, "every10": {"sim.log_every": 10}, "lean": {"sim.log_signals": False}}[rows]
        dur = float(os.environ.get("BENCH_DURATION") or (2.0 if n < 1000 else 0.5))
        sc = slung.scenarios.get("ring", n).updated(**{"sim.duration": dur, **extra})
    else:
        name, n, dur, extra = CASES[case]
        sc = slung.scenarios.get(name, n).updated(**{"sim.duration": dur, **extra})
    c0, t0 = time.process_time(), time.perf_counter()
    runner = Runner(sc)
    setup_wall, setup_cpu = time.perf_counter() - t0, time.process_time() - c0
    runner.run()  # warm
    walls, cpus, faults, sys_s = [], [], [], []
    for _ in range(int(os.environ.get("BENCH_REPEATS", "5"))):
        c, u0 = time.process_time(), resource.getrusage(resource.RUSAGE_SELF)
        r = runner.run()
        cpus.append(time.process_time() - c)
        walls.append(r.wall_time)
        u1 = resource.getrusage(resource.RUSAGE_SELF)  # a fresh row buffer shows as page faults and system time
        faults.append(u1.ru_minflt - u0.ru_minflt)
        sys_s.append(u1.ru_stime - u0.ru_stime)
    steps = int(round(sc.sim.duration / sc.sim.control_dt))
    done = int(r.acc.steps)
    st = lambda xs: {"median": statistics.median(xs), "min": min(xs), "max": max(xs)}
    out = {
        "case": case, "n": sc.team.n, "steps": steps, "steps_done": done, "status": r.status,
        "log_every": sc.sim.log_every, "simulated_s": sc.sim.duration,
        "xla_option": _jaxsetup.applied["xla_option"], "compiler_options": _jaxsetup.applied["compiler_options"],
        "compile_s": runner.compile_time, "build_and_compile_s": setup_wall, "build_and_compile_cpu_s": setup_cpu,
        "run_s": st(walls), "run_cpu_s": st(cpus), "run_s_each": walls, "minor_faults_each": faults,
        "system_s_each": sys_s,
        "us_per_step": statistics.median(walls) / max(done, 1) * 1e6,
        "us_per_step_cpu": statistics.median(cpus) / max(done, 1) * 1e6,
        "real_time_factor": (done * sc.sim.control_dt) / statistics.median(walls),
        "taut_events": int(r.acc.events),
        "us_per_uav_step": statistics.median(walls) / max(done, 1) / sc.team.n * 1e6,
        "us_per_uav_step_cpu": statistics.median(cpus) / max(done, 1) / sc.team.n * 1e6,
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        # XLA's static count for the compiled chunk, each loop body counted once: about one step
        "xla_flops": _cost(runner.compiled, "flops"), "xla_bytes_accessed": _cost(runner.compiled, "bytes accessed"),
    }
    if os.environ.get("BENCH_COST") == "1":  # --cost: the same chunk without rows, compiled apart
        from slung.sim._program import _compiled

        (prog, _, _), _ = _compiled(runner.built, runner.chunk, False, None)
        out["xla_no_rows"] = {"flops": _cost(prog, "flops"), "bytes_accessed": _cost(prog, "bytes accessed")}
    print(json.dumps(out))


def rows_cost(repeats: int) -> dict:
    """The 20 s paper-smooth program with rows at the full rate, with lean rows
    (``sim.log_signals = false``) and without rows (metrics only), called in turn in one process:
    process CPU time per step, best and median of ``repeats`` calls each (the bare compiled
    calls, no host work)."""
    os.environ["SLUNG_NO_CACHE"] = "1"
    import jax
    import numpy as np

    import slung
    from slung.sim import Runner, carry0 as _carry0
    from slung.sim._program import _compiled

    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 20.0})
    progs = {}
    for name, lean, rows in (("with_rows", False, True), ("lean_rows", True, True), ("without_rows", False, False)):
        runner = Runner(sc.updated(**{"sim.log_signals": not lean}))
        b = runner.built
        (prog, pc, pt), _ = _compiled(b, runner.chunk, rows, None)
        c, t = jax.device_put((pc.pack(_carry0(b)), pt.pack(b.trial())))
        jax.block_until_ready(prog(c, t, np.asarray(0)))
        progs[name] = (prog, c, t)
    us = {k: [] for k in progs}
    for _ in range(repeats):
        for k, (prog, c, t) in progs.items():
            c0 = time.process_time()
            jax.block_until_ready(prog(c, t, np.asarray(0)))
            us[k].append((time.process_time() - c0) / runner.chunk * 1e6)
    out = {k: {"best_us_per_step": min(v), "median_us_per_step": statistics.median(v)} for k, v in us.items()}
    for k, v in out.items():
        print(f"{k:13s}: best {v['best_us_per_step']:.2f}, median {v['median_us_per_step']:.2f} us of CPU per step")
    return out


def large_teams(args) -> None:
    """``--large``: one fresh process per team size (no compilation cache), the run repeated
    ``--repeats`` times after a warm one; the figures per UAV and control step, and the peak RSS
    of the process (program, compile, state and the run's rows, which stay in memory here)."""
    from _machine import machine

    os.environ["BENCH_DURATION"] = str(args.duration)
    res = {"machine": machine(), "duration_s": args.duration, "repeats": args.repeats,
           "note": "wall times on a shared machine; CPU times are the process's own", "sizes": {}}
    print(f"{'n':>6s} {'steps':>6s} {'compile s':>9s} {'ms/step':>8s} {'us/UAV-step':>11s} {'cpu us/UAV-step':>15s} "
          f"{'peak RSS GB':>11s} {'status':>8s}")
    for item in (x for x in args.large.split(",") if x):  # n, or n:duration
        size, _, dur = item.partition(":")
        n = int(size)
        os.environ["BENCH_DURATION"] = dur or str(args.duration)
        r = _spawn(f"ring{n}", True, args.repeats)
        res["sizes"][str(n)] = r
        print(f"{n:6d} {r['steps_done']:6d} {r['compile_s']:9.2f} {r['us_per_step'] / 1e3:8.3f} "
              f"{r['us_per_uav_step']:11.3f} {r['us_per_uav_step_cpu']:15.3f} {r['peak_rss_bytes'] / 1e9:11.2f} "
              f"{r['status']:>8s}", flush=True)
    out = Path(args.out).with_name("large_team.json") if args.out == str(Path(__file__).parent / "results" / "sim.json") \
        else Path(args.out)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")


def _cost(compiled, key):
    try:
        ca = compiled.cost_analysis()
        ca = ca[0] if isinstance(ca, list) else ca
        return float(ca[key])
    except Exception:  # noqa: BLE001 - a figure for the report, not a requirement
        return None


def _spawn(case: str, xla: bool, repeats: int, cost: bool = False, baseline: str = "no-defaults") -> dict:
    env = dict(os.environ, BENCH_REPEATS=str(repeats), BENCH_COST="1" if cost else "0")
    env.pop("XLA_FLAGS", None)
    if not xla and baseline == "no-defaults":
        env["SLUNG_XLA_DEFAULTS"] = "0"
    elif not xla:
        env["BENCH_NO_COMPILE_OPTIONS"] = "1"
    p = subprocess.run([sys.executable, __file__, "--child", case], env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{case} failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "sim.json"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--sizes", default="3,30,300,1000,3000")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--cost", action="store_true",
                    help="also XLA's cost analysis of the step without rows (a second compile per case)")
    ap.add_argument("--rows-cost", action="store_true",
                    help="only: the 20 s paper-smooth program with rows against without, in turn in one process")
    ap.add_argument("--baseline", choices=("no-defaults", "no-compile-options"), default="no-defaults",
                    help="what the second process of each round leaves out: all of slung's XLA defaults "
                         "(SLUNG_XLA_DEFAULTS=0), or only its compile options")
    ap.add_argument("--large", default=None, metavar="SIZES",
                    help="only: ring<n> for each n of SIZES (e.g. 3:2,300:1,3000:0.5,10000:0.2: n, or n:simulated s), "
                         "slung's defaults on, --duration s where a size names none, one process each: compile s, us per UAV and control "
                         "step (wall and CPU), peak RSS; writes benchmarks/results/large_team.json")
    ap.add_argument("--duration", type=float, default=0.2, help="simulated s per run for --large")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return _child(args.child)
    if args.large:
        return large_teams(args)
    if args.rows_cost:
        from _machine import machine

        res = {"machine": machine(), "rows_cost": rows_cost(max(args.repeats, 10))}
        out = Path(args.out).with_name("sim_rows_cost.json") if args.out == ap.get_default("out") else Path(args.out)
        out.write_text(json.dumps(res, indent=2) + "\n")
        return print(f"wrote {out}")

    import jax

    from _machine import machine  # benchmarks/ is this script's own directory

    res = {"machine": machine(jax=jax.__version__),
           "note": "wall times on a shared machine; CPU times are the process's own",
           "baseline": args.baseline, "cases": {}}
    cases = [c for c in args.cases.split(",") if c] + [f"ring{n}" for n in args.sizes.split(",") if n]
    hdr = (f"{'case':22s} {'option':>6s} {'compile s':>9s} {'run ms':>8s} {'us/step':>8s} {'cpu us/step':>11s} "
           f"{'x real time':>11s} {'status':>8s}")
    print(hdr)
    for case in cases:
        rows = {"on": [], "off": []}
        for _ in range(args.rounds):
            for key in ("on", "off"):
                r = _spawn(case, key == "on", args.repeats if not case.startswith("ring") else
                           max(1, args.repeats // 2), args.cost and key == "on", args.baseline)
                rows[key].append(r)
                print(f"{case:22s} {key:>6s} {r['compile_s']:9.2f} {r['run_s']['median'] * 1e3:8.1f} "
                      f"{r['us_per_step']:8.2f} {r['us_per_step_cpu']:11.2f} {r['real_time_factor']:11.0f} "
                      f"{r['status']:>8s}  faults {'/'.join(str(f) for f in r['minor_faults_each'])}", flush=True)
        ratio = lambda k: statistics.median(a[k] / b[k] for a, b in zip(rows["on"], rows["off"]))
        res["cases"][case] = {"with_option": rows["on"], "without_option": rows["off"],
                              "ratio_on_over_off": {"us_per_step": ratio("us_per_step"),
                                                    "us_per_step_cpu": ratio("us_per_step_cpu"),
                                                    "compile_s": ratio("compile_s")}}
        rr = res["cases"][case]["ratio_on_over_off"]
        print(f"{'':22s} on/off: step {rr['us_per_step']:.2f} (cpu {rr['us_per_step_cpu']:.2f}), "
              f"compile {rr['compile_s']:.2f}", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
