"""Figures of a sweep: success rate against each grid axis, the error CDF, certified vs simulated."""

from __future__ import annotations

import itertools
import json
import re

import numpy as np

from ._spec import Spec
from ._summary import success_mask, wilson


def _label(v) -> str:
    return v if isinstance(v, str) else json.dumps(v)


def _x(values):
    """Numeric x positions for axis values: the value, its norm for vectors, else the index."""
    try:
        return np.array([float(np.linalg.norm(np.asarray(v, float))) if isinstance(v, list) else float(v)
                         for v in values]), True
    except (TypeError, ValueError):
        return np.arange(len(values), dtype=float), False


def figures(spec: Spec, df) -> dict:
    """A dict name -> matplotlib Figure (not tracked by pyplot; nothing is shown)."""
    from matplotlib.figure import Figure

    figs = {}
    ok = success_mask(spec, df)
    pt = df["point"].to_numpy(int)
    points = spec.points
    keys = list(spec.grid)
    for key in keys:
        values = spec.grid[key]
        x, numeric = _x(values)
        others = [k for k in keys if k != key]
        combos = list(itertools.product(*(spec.grid[k] for k in others))) if others else [()]
        if len(combos) > 8:
            combos = [None]  # too many lines: pool over the other axes
        fig = Figure(figsize=(6.4, 4.2), layout="constrained")
        ax = fig.add_subplot()
        for combo in combos:
            rates, lo, hi = [], [], []
            for v in values:
                sel = np.array([points[p][key] == v and (combo is None or all(
                    points[p][k] == c for k, c in zip(others, combo))) for p in pt], bool)
                r, a, b = wilson(int(ok[sel].sum()), int(sel.sum()))
                rates.append(r)
                lo.append(a)
                hi.append(b)
            rates, lo, hi = map(np.asarray, (rates, lo, hi))
            label = "all" if combo is None or not others else ", ".join(
                f"{k} = {_label(c)}" for k, c in zip(others, combo))
            ax.errorbar(x, rates, yerr=[np.clip(np.nan_to_num(rates - lo), 0, None), np.clip(np.nan_to_num(hi - rates), 0, None)], marker="o",
                        capsize=3, label=label)
        ax.set_xlabel(key + ("" if numeric else " (index)") + (" (norm)" if isinstance(values[0], list) else ""))
        if not numeric:
            ax.set_xticks(x, [_label(v) for v in values])
        ax.set_ylabel("success rate (95 % Wilson interval)")
        ax.set_ylim(-0.03, 1.03)
        ax.set_title(f"success: status ok and {spec.success_metric} < {spec.success_threshold:g}", fontsize=9)
        if others or len(combos) > 1:
            ax.legend(fontsize=8)
        figs["success_vs_" + re.sub(r"[^A-Za-z0-9_.-]", "_", key)] = fig

    if spec.success_metric in df.columns:
        e = np.sort(df[spec.success_metric].to_numpy(float)[df["status"].to_numpy() == "ok"])
        e = e[np.isfinite(e)]
        fig = Figure(figsize=(6.4, 4.2), layout="constrained")
        ax = fig.add_subplot()
        if e.size:
            ax.step(e, np.arange(1, e.size + 1) / e.size, where="post")
            if e.min() > 0:
                ax.set_xscale("log")
        ax.axvline(spec.success_threshold, color="k", ls="--", lw=0.8, label="success threshold")
        ax.set_xlabel(f"{spec.success_metric} (SI units)")
        ax.set_ylabel("fraction of ok trials")
        ax.set_title(f"CDF over {e.size} trials with status ok", fontsize=9)
        ax.legend(fontsize=8)
        figs["error_cdf"] = fig

    if spec.certify and "cert.load_bound" in df.columns and "load_error.steady.max" in df.columns:
        b = df["cert.load_bound"].to_numpy(float)
        s = df["load_error.steady.max"].to_numpy(float)
        has = np.isfinite(b) & np.isfinite(s) & (s > 0)
        fig = Figure(figsize=(5.2, 4.8), layout="constrained")
        ax = fig.add_subplot()
        if has.any():
            ax.loglog(s[has], b[has], "o", ms=3)
            lim = [min(s[has].min(), b[has].min()), max(s[has].max(), b[has].max())]
            ax.plot(lim, lim, "k--", lw=0.8, label="bound = simulated")
            ax.legend(fontsize=8)
        ax.set_xlabel("simulated max |x_e| after settling, m")
        ax.set_ylabel("certified bound on |x_e|, m")
        ax.set_title("each trial's certificate against its run", fontsize=9)
        figs["certified_vs_simulated"] = fig
    return figs


def save(spec: Spec, df, directory) -> list:
    """Write every figure as PNG into ``directory``; returns the paths."""
    from pathlib import Path

    from .._output import replace_file

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figures(spec, df).items():
        paths.append(replace_file(d / f"{name}.png", lambda tmp, fig=fig: fig.savefig(tmp, dpi=110, format="png")))
    return paths
