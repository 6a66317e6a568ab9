"""Summary of a trial table: success rates with Wilson intervals, the load-error CDF, certificates."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from ._spec import Spec


def wilson(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float, float]:
    """The Wilson score interval of a binomial proportion.

    Returns (p_hat, low, high); for n = 0, (nan, 0, 1). ``z`` defaults to the two-sided 95 % level.

    Parameters
    ----------
    successes : int
        Number of successes.
    n : int
        Number of trials.
    z : float
        Standard-normal quantile of the interval.
    """
    if n == 0:
        return math.nan, 0.0, 1.0
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return p, max(0.0, centre - half), min(1.0, centre + half)


def success_mask(spec: Spec, df) -> np.ndarray:
    """Per trial: status ok and the success metric below the threshold."""
    if spec.success_metric not in df.columns:
        return np.zeros(len(df), bool)
    v = df[spec.success_metric].to_numpy(float)
    return (df["status"].to_numpy() == "ok") & np.isfinite(v) & (v < spec.success_threshold)


def _rate(ok: np.ndarray) -> dict:
    s, n = int(ok.sum()), int(ok.size)
    p, lo, hi = wilson(s, n)
    return {"n": n, "successes": s, "rate": None if n == 0 else p, "low": lo, "high": hi}


def summarize(spec: Spec, df) -> dict:
    """The content of summary.json (see the docs page Sweeps, docs/sweeps.md).

    Parameters
    ----------
    spec : Spec
        A validated sweep specification (:func:`load_spec`).
    df : pandas.DataFrame
        The trial table, one row per trial.
    """
    ok = success_mask(spec, df)
    points = spec.points
    pt = df["point"].to_numpy(int) if len(df) else np.zeros(0, int)
    out: dict = {
        "trials": int(len(df)),
        "expected_trials": spec.n_trials,
        "status": dict(Counter(df["status"])) if len(df) else {},
        "success": {"metric": spec.success_metric, "threshold": spec.success_threshold, **_rate(ok)},
        "axes": {},
        "points": [],
    }
    for key, values in spec.grid.items():
        rows = []
        for v in values:
            sel = np.array([points[p][key] == v for p in pt], bool) if len(pt) else np.zeros(0, bool)
            rows.append({"value": v, **_rate(ok[sel])})
        out["axes"][key] = rows
    for p, values in enumerate(points):
        out["points"].append({"point": p, "values": values, **_rate(ok[pt == p])})
    if spec.success_metric in df.columns:
        e = np.sort(df[spec.success_metric].to_numpy(float)[df["status"].to_numpy() == "ok"])
        e = e[np.isfinite(e)]
        qs = [0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0]
        out["error_cdf"] = {"metric": spec.success_metric, "n": int(e.size),
                            "quantiles": {str(q): (float(np.quantile(e, q)) if e.size else None) for q in qs}}
    if spec.certify and "cert.load_bound" in df.columns:
        b = df["cert.load_bound"].to_numpy(float)
        sim = df.get("load_error.steady.max")
        sim = sim.to_numpy(float) if sim is not None else np.full(len(df), np.nan)
        has = np.isfinite(b) & np.isfinite(sim)
        out["certificate"] = {
            "certified": int(np.isfinite(b).sum()),
            "compared": int(has.sum()),
            "simulated_within_bound": int((sim[has] <= b[has]).sum()),
            "median_bound_over_simulated": float(np.median(b[has] / np.maximum(sim[has], 1e-300)))
            if has.any() else None,
            "simulated": "load_error.steady.max (m), against cert.load_bound (m)",
        }
    return out
