"""Figures of a simulated transport run: load, UAV states, cable tensions and control inputs.

The input is a run log as a :class:`pandas.DataFrame` with one row per control step, in SI
units. Agents and cables are numbered from 1; the number of agents ``n`` is read from the
``uav{i}_x`` columns. The columns used are

* ``t`` (s);
* ``load_x load_y load_z`` (m), ``load_ref_x load_ref_y load_ref_z`` (m), the load position
  x_L and its reference x_Ld;
* for each UAV i: ``uav{i}_x/_y/_z`` (m), the position x_i; ``uav{i}_ref_x/_y/_z`` (m), the
  desired position x_id; ``uav{i}_qw/_qx/_qy/_qz`` (-), the unit attitude quaternion, scalar
  first; ``uav{i}_thrust`` (N), the thrust f_i; ``uav{i}_tau_x/_y/_z`` (N m), the torque tau_i;
* for each cable i: ``cable{i}_tension`` and ``cable{i}_tension_ref`` (N), the tension T_i and
  its desired value T_id; optionally ``cable{i}_fx/_fy/_fz`` and ``cable{i}_fref_x/_fref_y/
  _fref_z`` (N, world frame), the vectors T_i alpha_i and T_id alpha_id. Without the vector
  columns only the tension magnitudes are drawn.

Velocity and body-rate columns may be present; they are not drawn.

A rigid-body load's run (its log has ``load_qw load_qx load_qy load_qz``, the load's attitude,
body to world, and ``load_att_error``, deg) gets a seventh figure, ``load_attitude``
(:data:`RIGID_FIGURE_FILES`): the load's roll, pitch and yaw (Z-Y-X Euler angles, deg, yaw
unwrapped) on top and its attitude error, the angle of R_d' R_L (deg), below.

:func:`figures` returns the six figures of the paper's numerical section as
:class:`matplotlib.figure.Figure` objects (no pyplot state, no window), and
:func:`save_figures` writes them as PNG files. matplotlib is imported only when a figure is
made. Long runs are thinned by a constant stride to at most ``max_points`` samples per line,
and for large teams the per-UAV figures show a subset of the agents (the first six and the
last); the trajectories figure always draws every path.

Honest scales. Every time plot is scaled to its samples without their outliers: the bulk of a
panel is the 0.5-99.5 % quantile range [lo, hi] of the lines drawn in it, and samples more than
5 (hi - lo) beyond the bulk are outliers (a start-up spike of the torque, a diverged end). Without
outliers the panel shows its full range; with them it shows the range of the other samples, and
the outliers are drawn as red triangles on the panel's edge, with a legend entry that says how
many were clipped and how far they went. Pass ``robust=False`` for plain full-range scaling.

Failures and faults. Given the run's ``status`` and ``t_fail`` (as :meth:`slung.Result.plot` and
``slung run`` do), every figure's title ends with the status (and ``t_fail`` when the run
failed), and every time plot has a vertical red line at ``t_fail`` and grey lines at each fault
time (release, thrust loss) and at the time the controller learns of it (detection).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = ["FIGURE_FILES", "FIGURE_FORMATS", "RIGID_FIGURE_FILES", "euler_zyx", "FigureWorker", "color_scale", "figure_file", "figures", "marks",
           "outcome_text", "run_marks", "save_figures"]

#: File name of each figure written by :func:`save_figures`, in the paper's order.
FIGURE_FILES: dict[str, str] = {
    "load_position": "01_load_position.png",
    "uav_positions": "02_uav_positions.png",
    "uav_quaternions": "03_uav_quaternions.png",
    "tensions": "04_tensions.png",
    "control_inputs": "05_control_inputs.png",
    "trajectories": "06_trajectories.png",
}

#: The figure a rigid-body load's run adds (after those of :data:`FIGURE_FILES`).
RIGID_FIGURE_FILES: dict[str, str] = {"load_attitude": "07_load_attitude.png"}

#: The columns that make a run log a rigid-body load's (its attitude and attitude error).
_RIGID_COLUMNS = ("load_qw", "load_qx", "load_qy", "load_qz", "load_att_error")

#: File formats :func:`save_figures` writes: raster PNG, or vector PDF and SVG.
FIGURE_FORMATS = ("png", "pdf", "svg")

_TITLES = {
    "load_position": "Load position $x_L$ and transportation error $x_e = x_L - x_{Ld}$",
    "uav_positions": "UAV positions $x_i$",
    "uav_quaternions": r"UAV attitude quaternions $\bar q_i$",
    "tensions": r"Cable tensions $T_i\alpha_i$",
    "control_inputs": r"Control inputs $u_i$ (thrust $f_i$, torque $\tau_i$)",
    "trajectories": "Trajectories of the transportation system",
    "load_attitude": r"Load attitude (roll $\phi$, pitch $\theta$, yaw $\psi$) and attitude error $\angle R_d^T R_L$",
}

_AXES = ("x", "y", "z")
_UAV_RE = re.compile(r"^uav(\d+)_x$")
_LOAD_COLORS = ("tab:blue", "tab:orange", "tab:green")
_ACTUAL = "-"
_DESIRED = "--"
_OTHER_COLOR = "0.65"


# --------------------------------------------------------------------------------------------
# Data access
# --------------------------------------------------------------------------------------------


def _agent_ids(df: pd.DataFrame) -> list[int]:
    """Sorted agent numbers i found as ``uav{i}_x`` columns."""
    ids = sorted({int(m.group(1)) for c in df.columns if (m := _UAV_RE.match(str(c)))})
    if not ids:
        raise ValueError("no UAV columns found: expected 'uav1_x', 'uav2_x', ...")
    return ids


def _required_columns(ids: list[int]) -> list[str]:
    cols = ["t"]
    cols += [f"load_{a}" for a in _AXES] + [f"load_ref_{a}" for a in _AXES]
    for i in ids:
        cols += [f"uav{i}_{a}" for a in _AXES] + [f"uav{i}_ref_{a}" for a in _AXES]
        cols += [f"uav{i}_q{c}" for c in "wxyz"]
        cols += [f"uav{i}_thrust"] + [f"uav{i}_tau_{a}" for a in _AXES]
        cols += [f"cable{i}_tension", f"cable{i}_tension_ref"]
    return cols


def _vector_columns(i: int) -> list[str]:
    return [f"cable{i}_f{a}" for a in _AXES] + [f"cable{i}_fref_{a}" for a in _AXES]


def _stride_index(n_rows: int, max_points: int) -> np.ndarray:
    """Row positions kept when thinning ``n_rows`` rows to at most ``max_points`` (+ last)."""
    if n_rows == 0:
        return np.zeros(0, dtype=int)
    stride = max(1, math.ceil(n_rows / max(1, max_points)))
    idx = np.arange(0, n_rows, stride)
    if idx[-1] != n_rows - 1:
        idx = np.append(idx, n_rows - 1)
    return idx


def _shown_agents(ids: list[int], max_uavs: int) -> tuple[list[int], str]:
    """Agents drawn in the per-UAV figures and a note saying which, empty if all."""
    if len(ids) <= max_uavs:
        return list(ids), ""
    shown = ids[:6] + [ids[-1]]
    note = f"showing UAVs {ids[0]}-{ids[5]} and {ids[-1]} of {len(ids)}"
    return shown, note


class _Run:
    """A thinned, validated view of a run log with numpy accessors."""

    def __init__(self, df: pd.DataFrame, max_points: int, max_uavs: int, marks: dict | None = None,
                 robust: bool = True) -> None:
        self.marks = _check_marks(marks)
        self.robust = bool(robust)
        self.ids = _agent_ids(df)
        missing = [c for c in _required_columns(self.ids) if c not in df.columns]
        if missing:
            more = f" (and {len(missing) - 8} more)" if len(missing) > 8 else ""
            raise KeyError(f"run log lacks columns: {', '.join(missing[:8])}{more}")
        if len(df) == 0:
            raise ValueError("run log has no rows")
        self.has_vectors = all(c in df.columns for i in self.ids for c in _vector_columns(i))
        self.n = len(self.ids)
        self.n_rows = len(df)
        self.d = df.iloc[_stride_index(len(df), max_points)]
        self.t = self.arr("t")
        self.shown, self.note = _shown_agents(self.ids, max_uavs)
        self.rigid = all(c in df.columns for c in _RIGID_COLUMNS)
        self.colors = _agent_colors(self.ids, self.shown)

    def arr(self, col: str) -> np.ndarray:
        return self.d[col].to_numpy(dtype=float)

    def vec(self, fmt: str) -> np.ndarray:
        """Stack the three columns ``fmt.format(a)`` for a in x, y, z into (rows, 3)."""
        return np.column_stack([self.arr(fmt.format(a)) for a in _AXES])


def marks(status: str | None = None, t_fail: float | None = None, faults=()) -> dict:
    """What a figure marks of a run: its ``status`` (``"ok"`` or its first failure), its failure
    time ``t_fail`` (s) and its fault events.

    ``faults`` are the scenario's ``[[faults]]`` entries (objects or dicts with ``agent``,
    ``kind``, ``time`` and optional ``detect_delay``). Returns a plain dict (JSON-able) for
    :func:`figures` and :func:`save_figures`; each event is ``[time_s, label, kind]``, with kind
    ``"fault"`` or ``"detect"``."""
    events = []
    for f in faults or ():
        g = (lambda k, d=None: f.get(k, d)) if isinstance(f, dict) else (lambda k, d=None: getattr(f, k, d))
        t, agent, kind = float(g("time")), int(g("agent")), str(g("kind"))
        events.append([t, f"{kind} UAV {agent} ({t:g} s)", "fault"])
        if g("detect_delay") is not None:
            td = t + float(g("detect_delay"))
            events.append([td, f"{kind} UAV {agent} detected ({td:g} s)", "detect"])
    tf = None if t_fail is None or not math.isfinite(float(t_fail)) else float(t_fail)
    return {"status": status, "t_fail": tf, "events": events}


def run_marks(metrics: dict, config: str = "") -> dict:
    """:func:`marks` of a run directory: the status and ``t_fail`` of its ``metrics.json`` and the
    fault events of the ``[[faults]]`` in its ``config.toml`` (as text), for the video and the replay.

    A run directory is shared data: a ``t_fail`` that is not a finite number is left out, and so is
    a ``[[faults]]`` entry without a finite ``time``, an integer ``agent`` and a string ``kind``.

    Parameters
    ----------
    metrics : dict
        The run's ``metrics.json``, parsed (empty when it has none).
    config : str
        The run's ``config.toml`` as text (empty when it has none; text TOML cannot parse gives no
        fault events).
    """
    import tomllib

    def num(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    status = metrics.get("status") if isinstance(metrics.get("status"), str) else None
    t_fail = metrics.get("t_fail") if num(metrics.get("t_fail")) else None
    try:
        doc = tomllib.loads(config) if config else {}
    except tomllib.TOMLDecodeError:
        doc = {}
    faults = [f for f in (doc.get("faults") if isinstance(doc.get("faults"), list) else [])
              if isinstance(f, dict) and num(f.get("time")) and isinstance(f.get("agent"), int)
              and isinstance(f.get("kind"), str) and (f.get("detect_delay") is None or num(f.get("detect_delay")))]
    return marks(status, t_fail, faults)


def outcome_text(m: dict) -> str:
    """A run's outcome in words: ``ok``, ``<status> at t = <t_fail> s``, or ``""`` if unknown.

    Parameters
    ----------
    m : dict
        The run's marks, from :func:`marks` or :func:`run_marks`.
    """
    m = _check_marks(m)
    if not m["status"]:
        return ""
    if m["status"] == "ok" or m["t_fail"] is None:
        return str(m["status"])
    return f"{m['status']} at t = {m['t_fail']:.4g} s"


def _check_marks(m: dict | None) -> dict:
    if m is None:
        return {"status": None, "t_fail": None, "events": []}
    return {"status": m.get("status"), "t_fail": m.get("t_fail"), "events": list(m.get("events") or [])}


def _status_text(m: dict) -> str:
    """`` [status: diverged at t_fail = 1.23 s]`` (empty if the status is unknown)."""
    if not m["status"]:
        return ""
    if m["status"] == "ok" or m["t_fail"] is None:
        return f" [status: {m['status']}]"
    return f" [status: {m['status']} at t_fail = {m['t_fail']:.4g} s]"


def _agent_colors(ids: list[int], shown: list[int]) -> dict[int, object]:
    """One color per agent, the same in every figure; agents not shown per UAV are grey."""
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(shown) <= 10 else "tab20"]
    colors: dict[int, object] = {i: _OTHER_COLOR for i in ids}
    colors.update({i: cmap(k) for k, i in enumerate(shown)})
    return colors


# --------------------------------------------------------------------------------------------
# Figure helpers
# --------------------------------------------------------------------------------------------


def _new_figure(run: _Run, key: str, title: str | None, size: tuple[float, float],
                per_uav: bool = False) -> Figure:
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    text = _TITLES[key]
    if per_uav and run.note:
        text = f"{text} ({run.note})"
    if title:
        text = f"{title}: {text}"
    fig.suptitle(text + _status_text(run.marks))
    return fig


def _style_axes(ax, ylabel: str, xlabel: str = "t (s)") -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.4)


def _style_handles(desired_label: str = "desired") -> list:
    from matplotlib.lines import Line2D

    return [
        Line2D([], [], color="0.3", ls=_ACTUAL, label="actual"),
        Line2D([], [], color="0.3", ls=_DESIRED, label=desired_label),
    ]


def _agent_handles(run: _Run, agents: list[int], prefix: str = "UAV") -> list:
    from matplotlib.lines import Line2D

    return [Line2D([], [], color=run.colors[i], label=f"{prefix} {i}") for i in agents]


def _figure_legend(fig: Figure, handles: list, title: str | None = None) -> None:
    ncol = 1 if len(handles) <= 16 else 2
    fig.legend(handles=handles, loc="outside right upper", fontsize="small", ncols=ncol,
               title=title, title_fontsize="small")


_CLIP_Q = 0.005  # quantiles (each side) that set a panel's bulk
_CLIP_SLACK = 5.0  # samples more than this many bulk spans beyond the bulk are clipped


def _robust_limits(y: np.ndarray) -> tuple[float, float] | None:
    """The y-limits of a panel with samples ``y``, or None when full-range scaling is honest.

    The bulk is the 0.5-99.5 % quantile range [lo, hi]; samples more than 5 (hi - lo) beyond it
    are outliers. Without outliers: None. With them: the range of the other samples."""
    y = y[np.isfinite(y)]
    if y.size < 3:
        return None
    lo, hi = np.quantile(y, [_CLIP_Q, 1 - _CLIP_Q])
    span = hi - lo
    if not span > 0:
        span = max(1e-6 * max(abs(lo), abs(hi)), 1e-12)
    inside = (y >= lo - _CLIP_SLACK * span) & (y <= hi + _CLIP_SLACK * span)
    if inside.all():
        return None
    return float(y[inside].min()), float(y[inside].max())


def color_scale(y) -> tuple[float, float, int]:
    """A colour scale from 0 for the samples ``y`` (cable tensions, N), robust as the time plots are.

    Returns ``(top, peak, clipped)``: the scale's top (the largest sample that is not an outlier in
    the sense of the time plots, so a failed run's kN spike does not set it), the largest sample,
    and how many samples lie above the top (drawn at the top colour). ``top`` is 1 when no sample
    is positive.

    Parameters
    ----------
    y : array
        The samples, any shape; non-finite ones are ignored.
    """
    y = np.asarray(y, float).ravel()
    y = y[np.isfinite(y)]
    if not y.size or not y.max() > 0:
        return 1.0, float(y.max()) if y.size else 0.0, 0
    lim = _robust_limits(y)
    peak = float(y.max())
    top = peak if lim is None or not lim[1] > 0 else float(lim[1])
    return top, peak, int(np.sum(y > top))


def _clip_panel(ax) -> object | None:
    """Scale one time panel to the bulk of its lines; mark what is clipped. Returns a legend handle."""
    from matplotlib.lines import Line2D

    lines = [ln for ln in ax.get_lines() if ln.get_gid() not in ("t_fail", "event")]
    if not lines:
        return None
    ys = np.concatenate([np.asarray(ln.get_ydata(), float) for ln in lines])
    lim = _robust_limits(ys)
    if lim is None:
        return None
    lo, hi = lim
    n_clip, worst = 0, 0.0
    for sign, edge, marker in ((1, hi, "^"), (-1, lo, "v")):
        ts, vs = [], []
        for ln in lines:
            t, y = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
            out = np.isfinite(y) & (sign * (y - edge) > 0)
            ts.append(t[out])
            vs.append(y[out])
        t_out, v_out = np.concatenate(ts), np.concatenate(vs)
        if t_out.size:
            n_clip += t_out.size
            far = v_out[np.argmax(np.abs(v_out))]
            worst = far if abs(far) > abs(worst) else worst
            ax.plot(t_out, np.full(t_out.shape, edge), marker, ls="", color="red", ms=5, clip_on=False,
                    zorder=6, gid="clipped")
    pad = 0.05 * (hi - lo) if hi > lo else max(1e-12, 1e-6 * abs(hi))
    lo, hi = lo - pad, hi + pad
    ax.set_ylim(lo, hi)
    return Line2D([], [], color="red", marker="^", ls="", ms=5,
                  label=f"clipped: {n_clip} samples beyond the axis (to {worst:.3g})")


def _finish_time_axes(run: _Run, axes) -> tuple[list, dict]:
    """Robust scales and the t_fail / fault lines on every time panel.

    Returns the handles of the event lines (for the figure's legend) and, per clipped panel
    (by its position in ``axes``), the handle that says what was clipped (for its own legend)."""
    from matplotlib.lines import Line2D

    axes = list(np.atleast_1d(axes))
    clipped = {}
    if run.robust:
        for k, ax in enumerate(axes):
            h = _clip_panel(ax)
            if h is not None:
                clipped[k] = h
    handles = []
    t0, t1 = float(np.nanmin(run.t)), float(np.nanmax(run.t))
    m = run.marks
    for t, label, kind in m["events"]:
        style = dict(color="0.35", ls=":" if kind == "detect" else "-.", lw=1.1)
        for ax in axes:
            ax.axvline(t, gid="event", **style)
        handles.append(Line2D([], [], label=label, **style))
    failed = m["t_fail"] is not None and m["status"] not in (None, "ok")
    if failed:
        style = dict(color="red", ls="--", lw=1.4)
        for ax in axes:
            ax.axvline(m["t_fail"], gid="t_fail", **style)
        handles.append(Line2D([], [], label=f"t_fail = {m['t_fail']:.4g} s ({m['status']})", **style))
    t_end = max(t1, m["t_fail"]) if failed else t1
    if t_end > t0:  # the fault lines must not widen the time axis
        for ax in axes:
            ax.set_xlim(t0, t_end)
    return handles, clipped


def _clip_legends(axes, clipped: dict) -> None:
    """A small legend on each clipped panel saying what was clipped."""
    axes = list(np.atleast_1d(axes))
    for k, h in clipped.items():
        axes[k].legend(handles=[h], loc="upper right", fontsize="small")


def _finish_value_and_error(fig: Figure, run: _Run, ax_v, ax_e) -> None:
    """Time axes, legends and the events' figure legend of a two-panel value-and-error figure.

    The value panel's legend sits upper left, the error panel's upper right; a clipped panel's
    legend also says what was clipped.
    """
    events, clipped = _finish_time_axes(run, (ax_v, ax_e))
    for k, (ax, loc) in enumerate(((ax_v, "upper left"), (ax_e, "upper right"))):
        h, lab = ax.get_legend_handles_labels()
        if k in clipped:
            h, lab = h + [clipped[k]], lab + [clipped[k].get_label()]
        ax.legend(h, lab, loc=loc, fontsize="small", ncols=3)
    if events:
        _figure_legend(fig, events)


# --------------------------------------------------------------------------------------------
# The six figures
# --------------------------------------------------------------------------------------------


def _fig_load_position(run: _Run, title: str | None) -> Figure:
    fig = _new_figure(run, "load_position", title, (10.0, 6.5))
    ax_p, ax_e = fig.subplots(2, 1, sharex=True)
    xl, xd = run.vec("load_{}"), run.vec("load_ref_{}")
    for k, a in enumerate(_AXES):
        c = _LOAD_COLORS[k]
        ax_p.plot(run.t, xl[:, k], _ACTUAL, color=c, lw=1.4, label=f"${a}_L$")
        ax_p.plot(run.t, xd[:, k], _DESIRED, color=c, lw=1.2, label=f"${a}_{{Ld}}$")
        ax_e.plot(run.t, xl[:, k] - xd[:, k], _ACTUAL, color=c, lw=1.2,
                  label=f"$x_{{e,{a}}}$")
    _style_axes(ax_p, "load position $x_L$ (m)")
    _style_axes(ax_e, "load error $x_e$ (m)")
    _finish_value_and_error(fig, run, ax_p, ax_e)
    return fig


def _fig_uav_positions(run: _Run, title: str | None) -> Figure:
    fig = _new_figure(run, "uav_positions", title, (11.0, 8.0), per_uav=True)
    axes = fig.subplots(3, 1, sharex=True)
    for i in run.shown:
        c = run.colors[i]
        x, xd = run.vec(f"uav{i}_{{}}"), run.vec(f"uav{i}_ref_{{}}")
        for k, ax in enumerate(axes):
            ax.plot(run.t, x[:, k], _ACTUAL, color=c, lw=1.3, gid=f"uav{i}")
            ax.plot(run.t, xd[:, k], _DESIRED, color=c, lw=1.0, gid=f"uav{i}_ref")
    for ax, a in zip(axes, _AXES):
        _style_axes(ax, f"${a}_i$ (m)")
    events, clipped = _finish_time_axes(run, axes)
    _clip_legends(axes, clipped)
    _figure_legend(fig, _agent_handles(run, run.shown) + _style_handles("desired $x_{id}$") + events)
    return fig


def _fig_uav_quaternions(run: _Run, title: str | None) -> Figure:
    fig = _new_figure(run, "uav_quaternions", title, (11.0, 8.5), per_uav=True)
    axes = fig.subplots(4, 1, sharex=True)
    for i in run.shown:
        c = run.colors[i]
        for ax, comp in zip(axes, "wxyz"):
            ax.plot(run.t, run.arr(f"uav{i}_q{comp}"), _ACTUAL, color=c, lw=1.2,
                    gid=f"uav{i}")
    for k, ax in enumerate(axes):
        _style_axes(ax, f"$q_{k}$ (-)")
    events, clipped = _finish_time_axes(run, axes)
    _clip_legends(axes, clipped)
    _figure_legend(fig, _agent_handles(run, run.shown) + events)
    return fig


def _fig_tensions(run: _Run, title: str | None) -> Figure:
    rows = 4 if run.has_vectors else 1
    size = (11.0, 9.0) if run.has_vectors else (11.0, 4.0)
    fig = _new_figure(run, "tensions", title, size, per_uav=True)
    axes = np.atleast_1d(fig.subplots(rows, 1, sharex=True))
    top = axes[0]
    for i in run.shown:
        c = run.colors[i]
        top.plot(run.t, run.arr(f"cable{i}_tension"), _ACTUAL, color=c, lw=1.3,
                 gid=f"cable{i}")
        top.plot(run.t, run.arr(f"cable{i}_tension_ref"), _DESIRED, color=c, lw=1.0,
                 gid=f"cable{i}_ref")
    _style_axes(top, "tension $T_i$ (N)")
    extra = []
    if run.has_vectors:
        from matplotlib.lines import Line2D

        total = np.zeros((len(run.t), 3))
        total_ref = np.zeros((len(run.t), 3))
        for i in run.ids:  # the total uses every cable, also those not drawn
            total += run.vec(f"cable{i}_f{{}}")
            total_ref += run.vec(f"cable{i}_fref_{{}}")
        top.plot(run.t, np.linalg.norm(total, axis=1), _ACTUAL, color="k", lw=1.6,
                 gid="total")
        top.plot(run.t, np.linalg.norm(total_ref, axis=1), _DESIRED, color="k", lw=1.3,
                 gid="total_ref")
        top.set_ylabel("tension $T_i$, total (N)")
        extra.append(Line2D([], [], color="k", label=r"total $\|\sum_i T_i\alpha_i\|$"))
        for i in run.shown:
            c = run.colors[i]
            f, fd = run.vec(f"cable{i}_f{{}}"), run.vec(f"cable{i}_fref_{{}}")
            for k, ax in enumerate(axes[1:]):
                ax.plot(run.t, f[:, k], _ACTUAL, color=c, lw=1.2, gid=f"cable{i}")
                ax.plot(run.t, fd[:, k], _DESIRED, color=c, lw=1.0, gid=f"cable{i}_ref")
        for ax, a in zip(axes[1:], _AXES):
            _style_axes(ax, rf"$(T_i\alpha_i)_{a}$ (N)")
    handles = _agent_handles(run, run.shown, "cable") + extra
    events, clipped = _finish_time_axes(run, axes)
    _clip_legends(axes, clipped)
    _figure_legend(fig, handles + _style_handles("desired ($T_{id}$)") + events)
    return fig


def _fig_control_inputs(run: _Run, title: str | None) -> Figure:
    fig = _new_figure(run, "control_inputs", title, (11.0, 8.5), per_uav=True)
    axes = fig.subplots(4, 1, sharex=True)
    for i in run.shown:
        c = run.colors[i]
        axes[0].plot(run.t, run.arr(f"uav{i}_thrust"), _ACTUAL, color=c, lw=1.2,
                     gid=f"uav{i}")
        for ax, a in zip(axes[1:], _AXES):
            ax.plot(run.t, run.arr(f"uav{i}_tau_{a}"), _ACTUAL, color=c, lw=1.2,
                    gid=f"uav{i}")
    _style_axes(axes[0], "thrust $f_i$ (N)")
    for ax, a in zip(axes[1:], _AXES):
        _style_axes(ax, rf"$\tau_{{i,{a}}}$ (N m)")
    events, clipped = _finish_time_axes(run, axes)
    _clip_legends(axes, clipped)
    _figure_legend(fig, _agent_handles(run, run.shown) + events)
    return fig


def _cable_rows(run: _Run, count: int = 5) -> np.ndarray:
    """Positions in the thinned log at which cable segments are drawn."""
    m = len(run.t)
    return np.unique(np.linspace(0, m - 1, min(count, m)).round().astype(int))


def _fig_trajectories(run: _Run, title: str | None) -> Figure:
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3-D projection)
    from matplotlib.colors import to_rgba
    from matplotlib.lines import Line2D

    fig = _new_figure(run, "trajectories", title, (14.0, 6.5))
    ax2 = fig.add_subplot(1, 2, 1)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    xl, xd = run.vec("load_{}"), run.vec("load_ref_{}")
    uav = {i: run.vec(f"uav{i}_{{}}") for i in run.ids}
    shown = set(run.shown)
    others = [i for i in run.ids if i not in shown]
    cable_rows = _cable_rows(run)

    for ax, dims in ((ax2, (0, 1)), (ax3, (0, 1, 2))):

        def cols(p, rows=slice(None)):
            return [p[rows, d] for d in dims]

        for i in others + run.shown:  # the highlighted agents on top
            lw = 1.2 if i in shown else 0.6
            ax.plot(*cols(uav[i]), _ACTUAL, color=run.colors[i], lw=lw, gid=f"uav{i}")
        ax.plot(*cols(xd), _DESIRED, color="0.35", lw=1.3, gid="load_ref")
        ax.plot(*cols(xl), _ACTUAL, color="k", lw=2.0, gid="load")
        # cables: one segment UAV -> load per agent at a few sampled times
        for r in cable_rows:
            for i in run.ids:
                seg = np.vstack([uav[i][r], xl[r]])
                ax.plot(*cols(seg), "-", color="0.4", lw=0.9, alpha=0.8, gid="cable")
        # start markers
        starts = np.vstack([xl[0]] + [uav[i][0] for i in run.ids])
        colors = [to_rgba("k")] + [to_rgba(run.colors[i]) for i in run.ids]
        ax.scatter(*cols(starts), marker="o", s=30, c=colors, edgecolors="k",
                   linewidths=0.6, zorder=5, gid="start")

    ax2.set_aspect("equal", adjustable="datalim")
    _style_axes(ax2, "y (m)", "x (m)")
    ax2.set_title("top view ($x$-$y$ plane)", fontsize="medium")
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.set_title("3-D view", fontsize="medium")
    pts = np.vstack([xl, xd] + list(uav.values()))
    span = np.nanmax(pts, axis=0) - np.nanmin(pts, axis=0)
    span = np.where(np.isfinite(span) & (span > 1e-9), span, 1.0)
    ax3.set_box_aspect(tuple(span / span.max()), zoom=0.9)

    handles = [
        Line2D([], [], color="k", lw=2.0, label="load $x_L$"),
        Line2D([], [], color="0.35", ls=_DESIRED, lw=1.3, label="load reference $x_{Ld}$"),
    ]
    handles += _agent_handles(run, run.shown)
    if others:
        handles.append(Line2D([], [], color=_OTHER_COLOR, lw=0.6,
                              label=f"other UAVs ({len(others)})"))
    handles += [
        Line2D([], [], color="0.4", lw=0.9, label="cables (sampled times)"),
        Line2D([], [], color="0.4", marker="o", ls="", mec="k", label="start"),
    ]
    _figure_legend(fig, handles)
    return fig


def euler_zyx(q) -> np.ndarray:
    """Z-Y-X Euler angles (roll phi, pitch theta, yaw psi), rad, of unit quaternions q (..., 4),
    scalar first, body to world: R = Rz(psi) Ry(theta) Rx(phi). (..., 3).

    Parameters
    ----------
    q : array_like
        (..., 4) unit quaternions [q0, q1, q2, q3].
    """
    q = np.asarray(q, float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], -1)


def _fig_load_attitude(run: _Run, title: str | None) -> Figure:
    fig = _new_figure(run, "load_attitude", title, (10.0, 6.5))
    ax_a, ax_e = fig.subplots(2, 1, sharex=True)
    q = np.column_stack([run.arr(f"load_q{c}") for c in "wxyz"])
    e = np.degrees(euler_zyx(q))
    e[:, 2] = np.degrees(np.unwrap(np.radians(e[:, 2])))
    for k, (name, c) in enumerate(zip((r"roll $\phi$", r"pitch $\theta$", r"yaw $\psi$"), _LOAD_COLORS)):
        ax_a.plot(run.t, e[:, k], _ACTUAL, color=c, lw=1.3, label=name, gid=("roll", "pitch", "yaw")[k])
    ax_e.plot(run.t, run.arr("load_att_error"), _ACTUAL, color="k", lw=1.2, label="attitude error",
              gid="att_error")
    _style_axes(ax_a, "load attitude (deg)")
    _style_axes(ax_e, "attitude error (deg)")
    _finish_value_and_error(fig, run, ax_a, ax_e)
    return fig


_BUILDERS = {
    "load_position": _fig_load_position,
    "uav_positions": _fig_uav_positions,
    "uav_quaternions": _fig_uav_quaternions,
    "tensions": _fig_tensions,
    "control_inputs": _fig_control_inputs,
    "trajectories": _fig_trajectories,
    "load_attitude": _fig_load_attitude,
}


def _keys(run: _Run) -> list[str]:
    """The figures of a run: those of :data:`FIGURE_FILES`, and a rigid-body load's attitude."""
    return list(FIGURE_FILES) + (list(RIGID_FIGURE_FILES) if run.rigid else [])


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------


def figures(df: pd.DataFrame, title: str | None = None, *, max_points: int = 4000,
            max_uavs: int = 12, marks: dict | None = None, robust: bool = True) -> dict[str, Figure]:
    """Make the six figures of a run.

    Parameters
    ----------
    df : pandas.DataFrame
        Run log, one row per control step, SI units; columns as described in the module
        docstring. Positions in m, tensions and thrusts in N, torques in N m, time ``t``
        in s, quaternion components dimensionless. A run that stopped early (few rows, even
        one) is drawn as far as it goes.
    title : str, optional
        Text put before each figure's own title, e.g. the scenario name.
    max_points : int, default 4000
        Most samples drawn per line; longer logs are thinned by a constant row stride
        (the last row is always kept).
    max_uavs : int, default 12
        Largest team drawn in full in the per-UAV figures (positions, quaternions,
        tensions, control inputs). Larger teams show UAVs 1-6 and the last one, and the
        figure title says so. The trajectories figure always draws every UAV.
    marks : dict, optional
        The run's status, failure time and fault events, from :func:`marks`. With them each
        title ends with ``[status: ...]`` and each time plot has lines at t_fail and the faults.
    robust : bool, default True
        Scale each time plot to the bulk of its samples and mark clipped spikes (see the
        module docstring); False scales to the full range.

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        Keys, in order: ``load_position`` (x_L with dashed x_Ld on top, x_e = x_L - x_Ld
        below, m), ``uav_positions`` (x_i solid and x_id dashed, one panel per axis, m),
        ``uav_quaternions`` (q0..q3 of each UAV, -), ``tensions`` (T_i solid and T_id
        dashed, N; with the vector columns also the norm of the sum of T_i alpha_i on top
        and the x, y, z components of T_i alpha_i vs T_id alpha_id below, N),
        ``control_inputs`` (thrust f_i in N, torque components in N m) and ``trajectories``
        (x-y top view with equal aspect and 3-D view of the load, its reference and every
        UAV path, m, with start markers and cables at a few sampled times); a rigid-body
        load's run adds ``load_attitude`` (roll, pitch, yaw of the load and its attitude
        error, deg). The figures are not attached to pyplot; they need no display.

    Raises
    ------
    ValueError
        If there are no ``uav{i}_x`` columns or no rows.
    KeyError
        If a required column is missing.
    """
    run = _Run(df, max_points=max_points, max_uavs=max_uavs, marks=marks, robust=robust)
    return {key: _BUILDERS[key](run, title) for key in _keys(run)}


def save_figures(df: pd.DataFrame, directory: str | Path, dpi: int = 120, *,
                 title: str | None = None, max_points: int = 4000,
                 max_uavs: int = 12, worker: FigureWorker | None = None,
                 parquet: str | Path | None = None, marks: dict | None = None,
                 fmt: str = "png", robust: bool = True) -> list[Path]:
    """Write the six figures of a run as PNG (or PDF or SVG) files.

    Parameters
    ----------
    df : pandas.DataFrame
        Run log, as for :func:`figures`.
    directory : str or pathlib.Path
        Folder to write into; created (with parents) if missing. Existing files of the
        same names are overwritten.
    dpi : int, default 120
        Resolution of the PNG files, dots per inch.
    title, max_points, max_uavs, marks, robust
        As for :func:`figures`.
    fmt : {"png", "pdf", "svg"}, default "png"
        File format; the names of :data:`FIGURE_FILES` take this suffix. PDF and SVG are
        vector graphics (``dpi`` then only sets the resolution of rasterised parts) and are
        written without a creation date, so the same run gives the same bytes.
    worker : FigureWorker, optional
        A started :class:`FigureWorker`: it draws four of the figures from ``parquet`` (the
        same rows as ``df``, written to disk) while this process draws the others. The files
        are the same bytes either way; if the worker fails, this process draws its figures too.
    parquet : path, optional
        The run's trajectory.parquet, for ``worker``.

    Returns
    -------
    list of pathlib.Path
        The files written, in the order of :data:`FIGURE_FILES`: ``01_load_position.png``,
        ``02_uav_positions.png``, ``03_uav_quaternions.png``, ``04_tensions.png``,
        ``05_control_inputs.png``, ``06_trajectories.png``, and for a rigid-body load
        ``07_load_attitude.png``.
    """
    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"fmt: must be one of {', '.join(FIGURE_FORMATS)} (got {fmt!r})")
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    run = _Run(df, max_points=max_points, max_uavs=max_uavs, marks=marks, robust=robust)
    keys = _keys(run)
    theirs: list[str] = []
    if worker is not None and parquet is not None and worker.submit(
            parquet, out, _WORKER_KEYS, dpi=dpi, title=title, max_points=max_points, max_uavs=max_uavs,
            marks=run.marks, fmt=fmt, robust=robust):
        theirs = list(_WORKER_KEYS)
    for key in keys:
        if key not in theirs:
            _save_one(run, key, out, dpi, title, fmt)
    if theirs and not worker.wait():
        for key in theirs:  # the worker failed: draw its figures here
            _save_one(run, key, out, dpi, title, fmt)
    return [out / figure_file(k, fmt) for k in keys]


def figure_file(key: str, fmt: str = "png") -> str:
    """File name of figure ``key`` in format ``fmt`` (``04_tensions.svg``)."""
    return str(Path({**FIGURE_FILES, **RIGID_FIGURE_FILES}[key]).with_suffix("." + fmt))


def _save_one(run: _Run, key: str, out: Path, dpi: int, title: str | None, fmt: str = "png") -> None:
    fig = _BUILDERS[key](run, title)
    if fmt == "png":
        # zlib level 1 instead of 6: a much faster savefig for slightly larger files
        kw = {"pil_kwargs": {"compress_level": 1}}
    else:  # no creation date and fixed SVG ids: the same run gives the same file
        kw = {"metadata": {"CreationDate": None} if fmt == "pdf" else {"Date": None}}
    import matplotlib

    with matplotlib.rc_context({"svg.hashsalt": "slung"}):
        fig.savefig(out / figure_file(key, fmt), dpi=dpi, format=fmt, **kw)
    fig.clear()  # release the artists; the figure is not registered with pyplot


# --------------------------------------------------------------------------------------------
# A second process for figures
# --------------------------------------------------------------------------------------------

#: The figures a :class:`FigureWorker` draws: four of six, because the main process also imports
#: pandas and matplotlib and builds the DataFrame before it draws (four was the faster split;
#: figures in benchmarks/README.md, *Behind the code*).
_WORKER_KEYS = ("uav_quaternions", "tensions", "control_inputs", "trajectories")

# The worker loads this file by path, not as ``slung.plotting``: importing the package would
# import jax (most of a second) for nothing. It imports what drawing needs, then waits for one job.
_BOOT = r"""
import importlib.util, json, os, signal, sys
signal.signal(signal.SIGTERM, lambda *_: os._exit(0))  # an unused worker is ended while it imports
import numpy, pandas, pyarrow.parquet as pq, matplotlib
matplotlib.use("Agg")
import matplotlib.figure, matplotlib.backends.backend_agg
spec = importlib.util.spec_from_file_location("_slung_plotting", sys.argv[1])
mod = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mod)
line = sys.stdin.readline()
if not line.strip():
    sys.exit(0)
job = json.loads(line)
df = pq.read_table(job["parquet"]).to_pandas()
run = mod._Run(df, max_points=job["max_points"], max_uavs=job["max_uavs"], marks=job["marks"],
               robust=job["robust"])
from pathlib import Path
for key in job["keys"]:
    mod._save_one(run, key, Path(job["directory"]), job["dpi"], job["title"], job["fmt"])
sys.stdout.write("done\n")
"""


class FigureWorker:
    """A separate process, started ahead of time, that draws some of a run's figures.

    Drawing is single-threaded Python (matplotlib holds the GIL), so a second process is what
    uses a second core. Starting it costs an interpreter and the imports of numpy, pandas,
    pyarrow and matplotlib (about a second), which is why it is started before the run, not
    when the figures are due: ``slung run`` starts one when it will write figures and hands it
    to :func:`save_figures`. A worker takes one job; :meth:`close` ends an unused one.
    """

    def __init__(self) -> None:
        import subprocess
        import sys

        self._proc = subprocess.Popen([sys.executable, "-c", _BOOT, str(Path(__file__).resolve())],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True)
        self._busy = False

    def submit(self, parquet, directory, keys, *, dpi, title, max_points, max_uavs, marks=None, fmt="png",
               robust=True) -> bool:
        """Hand over one job; False if the worker is gone or already has one."""
        import json

        if self._busy or self._proc.poll() is not None:
            return False
        job = {"parquet": str(Path(parquet).resolve()), "directory": str(Path(directory).resolve()),
               "keys": list(keys), "dpi": int(dpi), "title": title, "max_points": int(max_points),
               "max_uavs": int(max_uavs), "marks": _check_marks(marks), "fmt": fmt, "robust": bool(robust)}
        try:
            self._proc.stdin.write(json.dumps(job) + "\n")
            self._proc.stdin.flush()
        except OSError:
            return False
        self._busy = True
        return True

    def wait(self, timeout: float = 300.0) -> bool:
        """Whether the submitted job finished and wrote its figures."""
        import subprocess

        try:
            outs, _ = self._proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.communicate()
            return False
        return self._proc.returncode == 0 and outs.strip() == "done"

    def close(self) -> None:
        """End the worker: an unused one exits when it sees its closed stdin, or, still importing
        after 2 s (a loaded machine), on SIGTERM, which it takes as a clean exit once its first
        line has run; a busy one is stopped. It is killed only if neither ends it in 10 s."""
        if self._proc.poll() is None:
            if not self._busy:
                try:
                    self._proc.stdin.close()
                except OSError:
                    pass
                try:
                    self._proc.wait(timeout=2)  # it sees the closed stdin once its imports are done
                    return
                except Exception:
                    pass
                self._proc.terminate()
                try:
                    self._proc.wait(timeout=10)
                    return
                except Exception:
                    pass
            self._proc.kill()
            self._proc.wait()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
