"""Gain tuning side by side: Adam on the exact derivative, CMA-ES and Nelder-Mead, same objective.

    python benchmarks/bench_tune.py [--scenario paper-gusty] [--duration 2] [--settle 1] [--trials 8]
                                    [--budget-s 90] [--seed 0] [--oos-trials 64] [--ratio-duration 0]
                                    [--out benchmarks/results/bench_tune.json]

The three methods minimise the same function (``slung._tune_mc.BatchObjective``): the mean over
``--trials`` trials of the scenario's random world (wind and sensor-noise seeds, payload mass
+-20 %, the controller keeping the nominal mass) of the RMS load error over t >= settle
(``robustness``), in the 18 log-gain factors of the paper's controller (every gain field, x/y and
z apart, shared by the agents), from the scenario's gains (the hardware set for ``paper-gusty``).
Each gets the same wall-clock budget ``--budget-s`` (compiles apart, measured once and reported),
the same trials and seeds. The history of each (wall seconds, simulated seconds, best cost) is
written out. Out of sample: the start's and each method's best gains on ``--oos-trials`` fresh
trials (seed + 1000): success rate (status ok and steady max load error under 5 cm, the robustness
table's rule) and the p50 / p95 of the steady max load error (a failed trial counts as inf).

The cost of one derivative against one forward run is measured on the tuning batch itself (the
same compiled programs), and, with ``--ratio-duration T``, for one trial of T seconds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time

SUCCESS_M = 0.05


def _q(x, p):
    import numpy as np

    x = np.sort(np.asarray(x, float))
    return float(np.quantile(x, p, method="inverted_cdf")) if x.size else None


def _ratio(bo, theta, repeats=3):
    tv, tg = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        bo.value(theta)
        tv.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        bo.value_and_grad(theta)
        tg.append(time.perf_counter() - t0)
    v, g = statistics.median(tv), statistics.median(tg)
    return {"forward_s": v, "gradient_s": g, "ratio": g / v, "n_params": len(bo.names),
            "trials": bo.n_trials, "compile_s": dict(bo.compile_time)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-gusty")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--settle", type=float, default=1.0)
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--budget-s", type=float, default=90.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--learning-rate", type=float, default=0.05)
    ap.add_argument("--sigma0", type=float, default=0.2)
    ap.add_argument("--oos-trials", type=int, default=64)
    ap.add_argument("--ratio-duration", type=float, default=0.0)
    ap.add_argument("--ratio-only", action="store_true", help="only the one-trial ratio (--ratio-duration)")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)

    import slung
    from slung._tune_mc import BatchObjective, search

    sc = slung.scenarios.get(a.scenario).updated(**{"sim.duration": a.duration, "sim.settle_time": a.settle})
    out = {"scenario": a.scenario, "duration_s": a.duration, "settle_s": a.settle, "trials": a.trials,
           "objective": "robustness", "budget_wall_s": a.budget_s, "seed": a.seed,
           "host": {"cpus": os.cpu_count(), "machine": platform.machine(), "processor": platform.processor()},
           "methods": {}}
    if a.ratio_only:
        a.oos_trials = 0
        out = {k: out[k] for k in ("scenario", "seed", "host")}
    else:
        tuning(a, sc, out, BatchObjective, search)
    ratio(a, out, slung, BatchObjective)

    def clean(x):
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return None if isinstance(x, float) and not math.isfinite(x) else x

    if a.out:
        with open(a.out, "w") as f:
            json.dump(clean(out), f, indent=1)
    return out


def tuning(a, sc, out, BatchObjective, search):
    import numpy as np

    bo = BatchObjective(sc, trials=a.trials, seed=a.seed, objective="robustness")
    out["parameters"] = bo.names
    t0 = time.perf_counter()
    bo._compiled("value")
    bo._compiled("grad")
    out["compile_s"] = {**bo.compile_time, "total": time.perf_counter() - t0}
    out["gradient_vs_forward_tuning_batch"] = _ratio(bo, bo.theta0)
    print(json.dumps(out["gradient_vs_forward_tuning_batch"]), flush=True)
    best = {}
    for method in ("gradient", "cma-es", "nelder-mead"):
        t0 = time.perf_counter()
        theta, f, hist, info = search(bo, method, iterations=100000, learning_rate=a.learning_rate,
                                      sigma0=a.sigma0, seed=a.seed, budget_s=a.budget_s,
                                      progress=lambda m, k=method: print(f"[{k}] {m}", flush=True))
        best[method] = theta
        out["methods"][method] = {"cost_start": hist.rows[0]["cost"], "cost_best": f, "theta_best": theta.tolist(),
                                  "evaluations": info["evaluations"], "wall_s": info["wall_s"], "sim_s": info["sim_s"],
                                  "elapsed_s": time.perf_counter() - t0,
                                  **{k: info[k] for k in ("popsize", "rejected_steps") if k in info},
                                  "history": [{k: r[k] for k in ("wall_s", "sim_s", "cost", "best")} for r in hist.rows]}
        print(f"[{method}] best {f:.6g} after {info['evaluations']} evaluations, {info['wall_s']:.1f} s", flush=True)

    # time for the gradient to reach CMA-ES's final cost
    target = out["methods"]["cma-es"]["cost_best"]
    hit = [r for r in out["methods"]["gradient"]["history"] if r["best"] is not None and r["best"] <= target]
    out["gradient_reaches_cma_final"] = {
        "cma_final_cost": target, "cma_wall_s": out["methods"]["cma-es"]["wall_s"],
        "gradient_wall_s": hit[0]["wall_s"] if hit else None,
        "fraction_of_cma_wall": (hit[0]["wall_s"] / out["methods"]["cma-es"]["wall_s"]) if hit else None}

    if a.oos_trials > 0:
        oos = BatchObjective(sc, trials=a.oos_trials, seed=a.seed + 1000, objective="robustness")
        t0 = time.perf_counter()
        oos._compiled("value")
        res = {"trials": a.oos_trials, "seed": a.seed + 1000, "success_rule": f"status ok and steady max < {SUCCESS_M} m",
               "compile_s": time.perf_counter() - t0}
        for name, theta in [("start", bo.theta0)] + list(best.items()):
            status, v, emax = oos.trial_metrics(theta)
            ok = status == 0
            e = np.where(ok, emax, np.inf)
            res[name] = {"ok": int(ok.sum()), "success": int((ok & (emax < SUCCESS_M)).sum()),
                         "success_rate": float((ok & (emax < SUCCESS_M)).mean()),
                         "cost_mean": float(np.mean(v)) if ok.all() else None,
                         "steady_max_p50": _q(e, 0.5), "steady_max_p95": _q(e, 0.95)}
            print(f"[out of sample] {name}: {res[name]}", flush=True)
        out["out_of_sample"] = res


def ratio(a, out, slung, BatchObjective):
    if a.ratio_duration > 0:
        sc_r = slung.scenarios.get(a.scenario).updated(**{"sim.duration": a.ratio_duration})
        one = BatchObjective(sc_r, trials=1, seed=a.seed, objective="robustness")
        one._compiled("value")
        one._compiled("grad")
        out["gradient_vs_forward_one_trial"] = {"duration_s": a.ratio_duration, **_ratio(one, one.theta0, repeats=1)}
        print(json.dumps(out["gradient_vs_forward_one_trial"]), flush=True)


if __name__ == "__main__":
    main()
