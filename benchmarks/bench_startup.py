"""A newcomer's first result: `slung run` end to end, first-ever and second invocation.

    python benchmarks/bench_startup.py [--repeats 3] [--scenario paper-smooth] [--out benchmarks/results/startup.json]

Every figure is a fresh process, timed from outside (wall clock, interpreter start and exit
included). The cases are run interleaved, one of each per round, so that the load of a shared
machine falls on all of them alike; the median, min and max over the rounds are reported.

* ``import jax``, ``import slung.cli``: the import floor;
* ``first``: ``slung run --no-plots`` with an empty compilation cache (a new ``XDG_CACHE_HOME``);
* ``second``: the same command again, its program read from the persistent cache;
* ``second+figures``: the same, writing the six figures too;
* ``no-cache``: ``slung run --no-plots --no-cache`` (every invocation compiles).

The compile and run times each run reports in its ``metrics.json`` are kept beside the wall
times.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _timed(cmd, env, cwd):
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return wall


def _metrics(out: Path) -> dict:
    m = json.loads((out / "metrics.json").read_text())
    return {"compile_s": m["compile_time"], "run_s": m["wall_time"]}


def _stats(xs):
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "all": xs}


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenario", default="paper-smooth")
    ap.add_argument("--out", default=str(HERE / "results" / "startup.json"))
    args = ap.parse_args()

    slung_exe = shutil.which("slung") or str(Path(sys.executable).parent / "slung")
    work = Path(tempfile.mkdtemp(prefix="slung-bench-startup-"))
    base_env = {k: v for k, v in os.environ.items() if k not in ("SLUNG_NO_CACHE", "JAX_COMPILATION_CACHE_DIR")}
    base_env.setdefault("MPLBACKEND", "Agg")
    # matplotlib keeps its font list under $XDG_CACHE_HOME too; a user's is built once, on the first
    # figure ever, so it lives apart from the per-round compilation cache and is built before timing
    base_env["MPLCONFIGDIR"] = str(work / "matplotlib")
    subprocess.run([sys.executable, "-c", "import matplotlib.font_manager"], env=base_env, check=True)
    cases = ["import jax", "import slung.cli", "first", "second", "second+figures", "no-cache"]
    wall = {c: [] for c in cases}
    reported = {c: [] for c in cases[2:]}
    try:
        for r in range(args.repeats):
            cache = work / f"cache{r}"
            env = dict(base_env, XDG_CACHE_HOME=str(cache))
            run = lambda *extra: [slung_exe, "run", args.scenario, "--force", *extra]
            for case in cases:
                out = work / f"out-{case.replace('+', '-')}-{r}"
                if case.startswith("import"):
                    cmd = [sys.executable, "-c", case]
                elif case == "first":
                    cmd = run("--no-plots", "--out", str(out))  # the cache directory is still empty
                elif case == "second":
                    cmd = run("--no-plots", "--out", str(out))
                elif case == "second+figures":
                    cmd = run("--out", str(out))
                else:
                    cmd = run("--no-plots", "--no-cache", "--out", str(out))
                wall[case].append(_timed(cmd, env, work))
                if not case.startswith("import"):
                    reported[case].append(_metrics(out))
                print(f"round {r + 1}: {case:16s} {wall[case][-1]:6.2f} s", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)

    from _machine import machine  # benchmarks/ is this script's own directory

    res = {"machine": machine(load_avg_at_end=os.getloadavg()),
           "scenario": args.scenario, "repeats": args.repeats, "wall_s": {c: _stats(v) for c, v in wall.items()},
           "reported": {c: {k: _stats([m[k] for m in v]) for k in ("compile_s", "run_s")}
                        for c, v in reported.items()}}
    print(f"\n{'case':16s} {'wall median':>12s} {'min':>7s} {'max':>7s} {'compile':>8s} {'run':>7s}")
    for c in cases:
        w = res["wall_s"][c]
        rep = res["reported"].get(c)
        extra = f" {rep['compile_s']['median']:8.2f} {rep['run_s']['median']:7.3f}" if rep else ""
        print(f"{c:16s} {w['median']:12.2f} {w['min']:7.2f} {w['max']:7.2f}{extra}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
