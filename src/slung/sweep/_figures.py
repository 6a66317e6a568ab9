"""Figures of a sweep: success rate against each grid axis, the error CDF, certified vs simulated."""

from __future__ import annotations

import itertools
import json
import re

import numpy as np

from ._spec import Spec
from ._summary import success_mask, wilson


# ------------------------------------------------------------------ units of the axes
#: Units an axis label may carry: a parameter's schema description must end in one of these (or be
#: one), so that a description that ends in prose, a count or a qualified unit gives no unit rather
#: than a false one.
_SI_UNITS = frozenset({
    "m", "s", "kg", "N", "m/s", "m/s^2", "rad", "rad/s", "deg", "N/m", "N s/m", "N/(m s)", "1/s", "N m",
    "N m s/rad", "s/rad", "kg m^2", "m^2", "kg/m^3", "m s", "N s",
})

#: Units of the trial table's metric columns (``slung.sweep._columns.flatten`` names; see the docs
#: page "What a run writes"), by pattern; a column that matches none has no unit.
_METRIC_UNITS = (
    (r"(load_error|uav_error)\.(transient|steady|all)\.(max|rms)", "m"),
    (r"uav_error_per_agent_rms\[\d+\]", "m"),
    (r"tension\.(min|max|ref_min|ref_max)", "N"),
    (r"slack\.(first_time|total_time|per_cable_time\[\d+\])", "s"),
    (r"compression\.total_time", "s"),
    (r"compression\.min_tension", "N"),
    (r"taut_events\.total_impulse", "N s"),
    (r"thrust\.(peak|min)", "N"),
    (r"tilt_deg\.peak", "deg"),
    (r"constraint_drift\.max_length_error_taut", "m"),
    (r"world\.rotor_saturation\.any_time", "s"),
    (r"world\.wind\.(peak_speed|rms_speed)", "m/s"),
    (r"world\.faults\[\d+\]\.(time|recovery_time)", "s"),
    (r"world\.faults\[\d+\]\.peak_error", "m"),
    (r"cert\.load_bound", "m"),
    (r"(t_fail|wall_time|compile_time)", "s"),
)


def metric_unit(name: str) -> str:
    """SI unit of a trial-table metric column, e.g. ``"m"`` for ``load_error.steady.max``; ``""`` when
    the column is a count, a ratio or unknown."""
    for pat, unit in _METRIC_UNITS:
        if re.fullmatch(pat, name):
            return unit
    return ""


def _field(model, key: str):
    """The pydantic field that the dotted scenario path ``key`` names, or None."""
    import typing

    from pydantic import BaseModel

    field = None
    for part in key.split("."):
        if model is None or part not in getattr(model, "model_fields", {}):
            return None
        field = model.model_fields[part]
        ann, model = field.annotation, None
        for t in (ann, *typing.get_args(ann)):
            if isinstance(t, type) and issubclass(t, BaseModel):
                model = t
                break
    return field


def parameter_unit(key: str) -> str:
    """SI unit of a swept scenario field (``"m/s"`` for ``wind.mean``, ``"kg"`` for ``load.mass``),
    read from the end of its description in the scenario schema (``"mean wind velocity (world),
    m/s"``); ``""`` for a field without a plain unit there (a count, a name, a gain scaled by a
    mass, an unknown key)."""
    from .._config import Scenario

    field = _field(Scenario, key)
    desc = (field.description or "").strip() if field is not None else ""
    note = ""
    if desc.endswith(")"):  # a closing remark, "(default ...)": set it aside (its parentheses may nest)
        depth = 0
        for i in range(len(desc) - 1, -1, -1):
            depth += {")": 1, "(": -1}.get(desc[i], 0)
            if depth == 0:
                desc, note = desc[:i].rstrip(), desc[i + 1:-1]
                break
    if note.startswith("times"):  # "1/s^2 (times m_L)": not the field's own unit
        return ""
    unit = desc.rsplit(", ", 1)[-1]
    return unit if unit in _SI_UNITS else ""


def _with_unit(text: str, unit: str) -> str:
    """An axis label as the run figures write it, ``t (s)``; no parentheses without a unit."""
    return f"{text} ({unit})" if unit else text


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
        if not numeric:
            ax.set_xlabel(key)  # the values are the tick labels
        else:
            ax.set_xlabel(_with_unit(f"|{key}|" if isinstance(values[0], list) else key, parameter_unit(key)))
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
        ax.set_xlabel(_with_unit(spec.success_metric, metric_unit(spec.success_metric)))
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
        ax.set_xlabel(_with_unit("simulated max |x_e| after settling", metric_unit("load_error.steady.max")))
        ax.set_ylabel(_with_unit("certified bound on |x_e|", metric_unit("cert.load_bound")))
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
