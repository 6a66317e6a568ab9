"""Do the tuned gains hold out of sample? The start and each method's best gains on fresh full-length trials.

    python benchmarks/tune_out_of_sample.py [--trials 1000] [--seed 5000] [--duration 20] [--settle 10]
                                            [--sets start,gradient-0.05,gradient-0.2,cma-es,nelder-mead]
                                            [--out benchmarks/results/tune_out_of_sample.json] [--add]

The gain sets are those of ``benchmarks/bench_tune.py``'s recorded runs: the start (the scenario's
hardware-fitted gains, flown as a printed set, as the tuning flew them) and the best log-gain
factors ``theta_best`` of each method (``gradient`` from ``bench_tune.json``, Adam step 0.05, and
``bench_tune_lr0.2.json``, step 0.2; CMA-ES and Nelder-Mead from ``bench_tune_lr0.2.json``, the
run the docs' out-of-sample table shows), turned into gains exactly as the tuning did
(``slung._tune_mc.BatchObjective.scenario``). Each set runs as one ``slung.sweep`` of ``--trials``
trials of the scenario at full length: the same random world as the tuning (``sim.seed`` per
trial, the payload mass drawn uniformly within +-20 % while the controller keeps the nominal mass,
the scenario's wind), with the spec seed ``--seed``, disjoint from the tuning's seeds (0; and
1000 for the reduced out-of-sample check). The same seed for every set: the sets fly the same
trials. Success: status ok and the steady max load error (t >= settle) under 5 cm, with its
Wilson 95 % interval; the steady max's p50 / p95 / max (a failed trial counts as inf).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path

SUCCESS_M = 0.05
RESULTS = Path(__file__).parent / "results"
#: gain set -> (recorded run, method)
SOURCES = {"gradient-0.05": ("bench_tune.json", "gradient"),
           "gradient-0.2": ("bench_tune_lr0.2.json", "gradient"),
           "cma-es": ("bench_tune_lr0.2.json", "cma-es"),
           "nelder-mead": ("bench_tune_lr0.2.json", "nelder-mead")}


def _q(x, p):
    import numpy as np

    x = np.sort(np.asarray(x, float))
    return float(np.quantile(x, p, method="inverted_cdf")) if x.size else None


def gain_sets(names, duration, settle):
    """{set name: (scenario, theta)} from the recorded results."""
    import numpy as np

    import slung
    from slung._tune_mc import BatchObjective

    out = {}
    recorded = {}
    for f in {f for f, _ in SOURCES.values()}:
        recorded[f] = json.loads((RESULTS / f).read_text())
    scen = {recorded[f]["scenario"] for f in recorded}
    if len(scen) != 1:
        raise SystemExit(f"the recorded runs tuned different scenarios: {sorted(scen)}")
    scenario = scen.pop()
    sc = slung.scenarios.get(scenario).updated(**{"sim.duration": duration, "sim.settle_time": settle})
    bo = BatchObjective(sc, trials=1, seed=0, objective="robustness")  # the gains' map; nothing compiles
    for name in names:
        if name == "start":
            theta = np.zeros(len(bo.names))
        else:
            f, method = SOURCES[name]
            if recorded[f]["parameters"] != bo.names:
                raise SystemExit(f"{f}: parameters {recorded[f]['parameters']} differ from {bo.names}")
            theta = np.asarray(recorded[f]["methods"][method]["theta_best"], float)
        out[name] = (bo.scenario(theta, name=f"{scenario}-{name}"), theta)
    return scenario, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=5000)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--settle", type=float, default=10.0)
    ap.add_argument("--mass-error", type=float, default=0.2)
    ap.add_argument("--tile", type=int, default=64)
    ap.add_argument("--sets", default="start," + ",".join(SOURCES))
    ap.add_argument("--out", default=None)
    ap.add_argument("--add", action="store_true",
                    help="keep the sets already in --out (same settings) and add these to them")
    a = ap.parse_args(argv)

    import numpy as np

    import slung
    from slung.sweep import wilson

    names = [s.strip() for s in a.sets.split(",") if s.strip()]
    unknown = [s for s in names if s != "start" and s not in SOURCES]
    if unknown:
        raise SystemExit(f"--sets: unknown {unknown} (known: start, {', '.join(SOURCES)})")
    scenario, sets = gain_sets(names, a.duration, a.settle)
    out = {"scenario": scenario, "duration_s": a.duration, "settle_s": a.settle, "trials": a.trials,
           "seed": a.seed, "mass_error": a.mass_error, "tile": a.tile,
           "success_rule": f"status ok and load_error.steady.max < {SUCCESS_M} m",
           "sources": {k: list(v) for k, v in SOURCES.items() if k in names},
           "host": {"cpus": os.cpu_count(), "machine": platform.machine(), "processor": platform.processor()},
           "sets": {}}
    if a.add and a.out and Path(a.out).exists():
        old = json.loads(Path(a.out).read_text())
        same = ("scenario", "duration_s", "settle_s", "trials", "seed", "mass_error", "tile")
        if any(old.get(k) != out[k] for k in same):
            raise SystemExit(f"--add: {a.out} has other settings ({', '.join(same)})")
        out["sets"] = old["sets"]
        out["sources"] = {**old.get("sources", {}), **out["sources"]}

    def clean(x):
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return None if isinstance(x, float) and not math.isfinite(x) else x

    for name, (sc, theta) in sets.items():
        base = sc.updated(**{"controller.load_mass": float(sc.load.mass)}).model_dump(exclude_none=True)
        spec = {"base": base, "trials": a.trials, "seed": a.seed, "tile": a.tile, "part_size": max(a.trials, 1),
                "random": {"load.mass": {"dist": "uniform", "low": 1 - a.mass_error, "high": 1 + a.mass_error,
                                         "relative": True}},
                "success": {"metric": "load_error.steady.max", "threshold": SUCCESS_M}}
        t0 = time.perf_counter()
        df = slung.sweep(spec)
        wall = time.perf_counter() - t0
        ok = (df["status"] == "ok").to_numpy()
        emax = df["load_error.steady.max"].to_numpy(float)
        e = np.where(ok, emax, np.inf)
        succ = int((ok & (emax < SUCCESS_M)).sum())
        p, lo, hi = wilson(succ, len(df))
        row = {"ok": int(ok.sum()), "success": succ, "n": int(len(df)), "success_rate": p,
               "wilson95": [lo, hi], "steady_max_p50": _q(e, 0.5), "steady_max_p95": _q(e, 0.95),
               "steady_max_max": float(np.max(e)) if len(e) else None,
               "steady_max_ok_max": float(np.max(emax[ok])) if ok.any() else None,
               "steady_rms_mean": float(df["load_error.steady.rms"].mean()) if "load_error.steady.rms" in df else None,
               "status_counts": {str(k): int(v) for k, v in df["status"].value_counts().items()},
               "t_fail_p50": _q(df.loc[~ok, "t_fail"], 0.5) if (~ok).any() and "t_fail" in df else None,
               "wall_s": wall, "theta": theta.tolist()}
        out["sets"][name] = row
        print(f"[{name}] {json.dumps({k: v for k, v in row.items() if k != 'theta'})}", flush=True)
        if a.out:  # after each set, so that a cut run keeps what it measured
            Path(a.out).write_text(json.dumps(clean(out), indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
