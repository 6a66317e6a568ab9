"""Render a run directory as an H.264 MP4 video (1280 x 720), with matplotlib Agg and imageio-ffmpeg.

Needs the ``video`` extra (``pip install "slung[video]"``); imageio-ffmpeg's wheel ships the ffmpeg
binary.

Each frame shows, at the run's time t:

* every UAV as its body frame: two arms and four rotor discs, oriented by ``uav{i}_q*`` (R(q) of
  `model:RotMat`, body to world), with a short line along the thrust axis R e3; each disc is coloured
  by its rotor's thrust (plasma, 0 to the run's largest) when the run logged ``uav{i}_rotor{j}_thrust``;
* every cable from UAV to load, coloured by its tension T_i (colour bar, N); a slack cable
  (T_i <= 1e-9 N) is a dashed grey line; a released cable (``cable{i}_attached`` = 0) is not drawn;
  a UAV whose ``uav{i}_alive`` is 0 is drawn in grey. The colours run from 0 to the robust top of
  the run's tensions (:func:`slung.plotting.color_scale`, the outlier rule of the figures), so a
  failed run's kN spike does not turn every cable one colour: tensions above the top take the top
  colour, the bar gets an arrow, and a line above it gives the range in N and how many values
  were clipped (and their peak); the tension plot is clipped the same way;
* on every frame, the run's outcome: ``run: ok`` or ``run: <status> at t = <t_fail> s`` (from
  ``metrics.json``); from t_fail on, the line turns red and says that the run stopped there. The
  fault events of ``config.toml``'s ``[[faults]]`` (release, thrust loss, and detection when the
  fault has a ``detect_delay``) are listed under it, and the time plots mark them with grey lines
  and t_fail with a red dashed one, as the figures do (:func:`slung.plotting.run_marks`);
* the load x_L (a rigid-body load, with ``load_q*`` columns, also as the outline through its
  cables' attachment points, which the cables then end at), the trail of its reference x_Ld up to t, and the wind as an arrow when the run
  logged ``wind_x/_y/_z`` (m/s);
* a clock, the load error |x_L - x_Ld| and the tensions, with a plot of each against time and a
  cursor at t.

Frame k (k = 0 .. N-1) shows the logged row nearest to t_k = t_from + k * speed / fps, with
N = floor((t_to - t_from) * fps / speed) + 1: the video lasts (t_to - t_from) / speed seconds.
Frames are rendered in parallel by ``workers`` processes, each drawing a contiguous segment into its
own H.264 file, and the segments are joined without re-encoding. The matplotlib figure of a worker
is built once and its artists are updated for every frame.
"""

from __future__ import annotations

import math
import os
import subprocess
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ._config import ConfigError
from .plotting import color_scale, outcome_text, run_marks

__all__ = ["render", "VideoInfo", "frame_times", "WIDTH", "HEIGHT"]

WIDTH, HEIGHT = 1280, 720
_DPI = 100
_SLACK = 1e-9  # N: a cable at or below this tension is slack (as in metrics.json)
_SEGMENT = 48  # frames per parallel work item


class VideoInfo(NamedTuple):
    """What :func:`render` wrote.

    Attributes
    ----------
    path : Path
        The MP4 file.
    frames : int
        Number of frames.
    fps : float
        Frame rate of the file, 1/s.
    duration : float
        Length of the video, s.
    render_time : float
        Wall time of drawing and encoding, s (reading the run excluded).
    frames_per_second : float
        ``frames / render_time``.
    workers : int
        Processes that drew frames.
    """

    path: Path
    frames: int
    fps: float
    duration: float
    render_time: float
    frames_per_second: float
    workers: int


def frame_times(t, fps: float = 30.0, speed: float = 1.0, t_from=None, t_to=None):
    """Times shown by the frames, and the row drawn for each.

    Parameters
    ----------
    t : array, shape (rows,)
        The run's time column, s, increasing.
    fps : float
        Frames per second of the video, 1/s.
    speed : float
        Simulated seconds per second of video.
    t_from, t_to : float, optional
        Simulated window, s (default: the whole run).

    Returns
    -------
    times : array, shape (N,)
        t_k = t_from + k * speed / fps, s.
    rows : array of int, shape (N,)
        Index of the row nearest to each t_k.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) == 0 or not np.isfinite(t).all() or (len(t) > 1 and not (np.diff(t) > 0).all()):
        # the run's fault, not an option's (load_run refuses such a run before this)
        raise ConfigError("run_dir: the time column t must be finite and strictly increasing")
    fps = _check_number("--fps", fps, lo=0.0, hi=240.0)
    speed = _check_number("--speed", speed, lo=0.0, hi=1e4)
    t0 = float(t[0]) if t_from is None else _check_number("--from", t_from)
    t1 = float(t[-1]) if t_to is None else _check_number("--to", t_to)
    if t0 < t[0] - 1e-12 or t0 > t[-1] + 1e-12:
        raise ConfigError(f"--from: {t0:g} s is outside the run (t = {t[0]:g} .. {t[-1]:g} s)")
    if t_to is not None and (t1 < t[0] - 1e-12 or t1 > t[-1] + 1e-12):
        raise ConfigError(f"--to: {t1:g} s is outside the run (t = {t[0]:g} .. {t[-1]:g} s)")
    if t1 < t0:
        if t_from is None:
            raise ConfigError(f"--to: {t1:g} s is before the start of the run ({t0:g} s)")
        if t_to is None:
            raise ConfigError(f"--from: {t0:g} s is after the end of the run ({t1:g} s)")
        raise ConfigError(f"--from: {t0:g} s is after --to ({t1:g} s)")
    step = speed / fps
    n = int(math.floor((t1 - t0) / step + 1e-9)) + 1
    times = t0 + step * np.arange(n)
    rows = np.clip(np.searchsorted(t, times), 1, len(t) - 1) if len(t) > 1 else np.zeros(n, int)
    if len(t) > 1:
        rows = np.where(np.abs(t[rows - 1] - times) <= np.abs(t[rows] - times), rows - 1, rows)
    return times, rows.astype(int)


def _check_number(field, v, lo=None, hi=None):
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{field}: expected a number, got {v!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{field}: must be finite, got {v}")
    if lo is not None and v <= lo:
        raise ConfigError(f"{field}: must be > {lo:g}, got {v:g}")
    if hi is not None and v > hi:
        raise ConfigError(f"{field}: must be <= {hi:g}, got {v:g}")
    return v


def _ffmpeg():
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ConfigError("video: needs the 'video' extra (pip install \"slung[video]\")") from None
    return imageio_ffmpeg


def _quiet_fp(fn):
    """Run ``fn`` without numpy's floating-point warnings: a run with huge (finite) values draws
    what it can, and a warning line from deep inside numpy would tell the user nothing."""
    import functools

    @functools.wraps(fn)
    def wrapped(*a, **k):
        with np.errstate(all="ignore"):
            return fn(*a, **k)
    return wrapped


class _Scene:
    """One figure whose artists are updated for each frame."""

    @_quiet_fp
    def __init__(self, run):
        import matplotlib

        matplotlib.use("Agg", force=False)
        from matplotlib import cm, colors
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.run = run
        tab, n = run.table, run.n
        self.n = n
        self.t = run.t
        self.x = run.stack("uav{i}_{c}")  # (rows, n, 3), m
        self.q = run.stack("uav{i}_q{c}", ("w", "x", "y", "z"))  # (rows, n, 4)
        self.xL = np.stack([tab[f"load_{c}"] for c in "xyz"], -1)
        self.ref = np.stack([tab[f"load_ref_{c}"] for c in "xyz"], -1) if run.has("load_ref_x") else None
        self.T = np.stack([tab[f"cable{i}_tension"] for i in range(1, n + 1)], -1) \
            if run.has("cable1_tension") else np.zeros((len(self.t), n))
        self.attached = np.stack([tab[f"cable{i}_attached"] for i in range(1, n + 1)], -1) > 0.5 \
            if run.has("cable1_attached") else None
        self.alive = np.stack([tab[f"uav{i}_alive"] for i in range(1, n + 1)], -1) > 0.5 \
            if run.has("uav1_alive") else None
        self.wind = np.stack([tab[f"wind_{c}"] for c in "xyz"], -1) if run.has("wind_x") else None
        self.err = np.linalg.norm(self.xL - self.ref, axis=1) if self.ref is not None else None
        self.ends = _attachment_ends(run, self.xL)  # a rigid-body load: (rows, n, 3), else None

        fig = Figure(figsize=(WIDTH / _DPI, HEIGHT / _DPI), dpi=_DPI)
        self.canvas = FigureCanvasAgg(fig)
        self.fig = fig
        ax = fig.add_axes((0.0, 0.02, 0.62, 0.96), projection="3d")
        self.ax = ax
        pts = np.concatenate([self.x.reshape(-1, 3), self.xL] + ([self.ref] if self.ref is not None else []))
        pts = pts[np.all(np.isfinite(pts), 1)]
        lo, hi = np.percentile(pts, 0.5, 0), np.percentile(pts, 99.5, 0)
        span = max(float(np.max(hi - lo)), 1.0)
        c = (lo + hi) / 2
        half = 0.55 * span
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
        ax.set_zlim(c[2] - half, c[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.view_init(elev=22, azim=-60)
        self.arm = float(np.clip(0.05 * span, 0.12, 1.0))  # arm half-length drawn, m

        # tension colours: 0 .. the robust top of the run's tensions (a failed run's spike does not set
        # it); tensions above it are clipped to the top colour, and the bar says so
        top, peak, clipped = color_scale(self.T)
        self.tension_scale = (0.0, top, peak, clipped)
        self.norm = colors.Normalize(vmin=0.0, vmax=max(top, 1e-6), clip=True)
        self.cmap = matplotlib.colormaps["viridis"]
        sm = cm.ScalarMappable(norm=self.norm, cmap=self.cmap)
        cax = fig.add_axes((0.6, 0.12, 0.011, 0.5))
        fig.colorbar(sm, cax=cax, label="cable tension T_i (N)", extend="max" if clipped else "neither")
        scale = f"T_i colour: 0 to {top:.3g} N"
        if clipped:
            scale += f"\n{clipped} values above,\nclipped (peak {peak:.3g} N)"
        self.scale_text = fig.text(0.615, 0.64 if clipped else 0.635, scale, fontsize=8, ha="right", va="bottom",
                                   color="#c0392b" if clipped else "#34495e", usetex=False, parse_math=False,
                                   bbox=dict(facecolor="white", alpha=0.85, lw=0, pad=1.5))

        body_color = "#c0392b"
        self.arms = [ax.plot([], [], [], "-", color=body_color, lw=2.2)[0] for _ in range(n)]
        # one line per rotor disc: coloured by its thrust when the run logged uav{i}_rotor{j}_thrust
        self.rotors = [[ax.plot([], [], [], "-", color="#34495e", lw=1.0)[0] for _ in range(4)] for _ in range(n)]
        self.rotor_thrust = None
        if run.has("uav1_rotor1_thrust"):
            self.rotor_thrust = np.stack([np.stack([tab[f"uav{i}_rotor{j}_thrust"] for j in range(1, 5)], -1)
                                          for i in range(1, n + 1)], 1)  # (rows, n, 4), N
            self.rotor_norm = colors.Normalize(0.0, max(float(np.nanmax(self.rotor_thrust)), 1e-6))
            self.rotor_cmap = matplotlib.colormaps["plasma"]
        self.thrust_axis = [ax.plot([], [], [], "-", color="#e67e22", lw=1.2)[0] for _ in range(n)]
        self.cables = [ax.plot([], [], [], "-", lw=1.6)[0] for _ in range(n)]
        self.load = ax.plot([], [], [], "o", color="#2c3e50", ms=8)[0]
        # a rigid-body load: its outline through the attachment points, and its body x axis
        self.body = ax.plot([], [], [], "-", color="#2c3e50", lw=2.5)[0]
        self.trail = ax.plot([], [], [], "-", color="#2980b9", lw=1.0, alpha=0.8,
                             label="reference x_Ld (trail)")[0]
        ax.legend(loc="lower left", fontsize=8, frameon=False)
        self.wind_arrow = ax.plot([], [], [], "-", color="#16a085", lw=2.5)[0] if self.wind is not None else None
        if self.wind is not None:
            self.wind_base = np.array([c[0] - 0.8 * half, c[1] - 0.8 * half, c[2] + 0.8 * half])
            wmax = float(np.nanmax(np.linalg.norm(self.wind, axis=1))) or 1.0
            self.wind_scale = 0.35 * half / wmax  # m of arrow per m/s of wind
        # unit circle for the rotor discs, and the arm tips in the body frame (X configuration)
        th = np.linspace(0, 2 * np.pi, 17)
        self.circle = np.stack([np.cos(th), np.sin(th), 0 * th], 1) * 0.4 * self.arm
        d = self.arm / np.sqrt(2)
        self.tips = np.array([[d, d, 0], [-d, -d, 0], [d, -d, 0], [-d, d, 0]])

        self.clock = fig.text(0.015, 0.955, "", fontsize=13, family="monospace", va="top")
        self.status = fig.text(0.015, 0.84, "", fontsize=10, family="monospace", va="top",
                               color="#34495e")
        name = getattr(run, "name", "") or run.path.name
        fig.text(0.62, 0.965, f"slung: {name}, n = {n}", fontsize=11, va="top", ha="right",
                 usetex=False, parse_math=False)  # the name is shown as it is, never as TeX
        # the run's outcome on every frame, and its fault events (read as the figures read them)
        self.marks = run_marks(run.metrics, run.config)
        m = self.marks
        self.failed = m["t_fail"] is not None and m["status"] not in (None, "ok")
        self.outcome = outcome_text(m) or "status unknown (no metrics.json)"
        self.outcome_artist = fig.text(0.015, 0.80, "", fontsize=10, family="monospace", va="top",
                                       usetex=False, parse_math=False)
        ev = [label for _, label, _ in m["events"]]
        if ev:
            more = f" (and {len(ev) - 4} more)" if len(ev) > 4 else ""
            fig.text(0.015, 0.765, "faults: " + ", ".join(ev[:4]) + more, fontsize=9, family="monospace",
                     va="top", color="#555555", usetex=False, parse_math=False)

        # time plots on the right, decimated for display; the cursor follows t
        tt = self.t
        dec = max(1, len(tt) // 1500)
        self.ax_e = fig.add_axes((0.72, 0.58, 0.265, 0.34))
        self.ax_T = fig.add_axes((0.72, 0.12, 0.265, 0.34))
        if self.err is not None:
            self.ax_e.plot(tt[::dec], 1e3 * self.err[::dec], color="#2c3e50", lw=1.0)
        self.ax_e.set_ylabel("load error |x_L - x_Ld| (mm)")
        self.ax_e.set_xlim(tt[0], tt[-1])
        for i in range(n if n <= 12 else 0):
            self.ax_T.plot(tt[::dec], self.T[::dec, i], lw=0.9, label=f"T{i + 1}")
        if n > 12:
            self.ax_T.plot(tt[::dec], self.T[::dec].min(1), lw=0.9, label="min")
            self.ax_T.plot(tt[::dec], self.T[::dec].max(1), lw=0.9, label="max")
        self.ax_T.set_ylabel("tension (N)")
        self.ax_T.set_xlabel("t (s)")
        self.ax_T.set_xlim(tt[0], tt[-1])
        self.ax_T.legend(fontsize=7, ncol=6, loc="best", frameon=False)
        for a in (self.ax_e, self.ax_T):  # fault lines and t_fail as in the figures
            for te, _, kind in m["events"]:
                a.axvline(te, color="0.35", ls=":" if kind == "detect" else "-.", lw=1.0)
            if self.failed:
                a.axvline(m["t_fail"], color="red", ls="--", lw=1.3)
        if self.failed:
            self.ax_e.set_title(f"stopped at t_fail = {m['t_fail']:.4g} s (red dashed line)", fontsize=8,
                                color="red", usetex=False, parse_math=False)
        if clipped:  # the tension plot is scaled as the colours are: a failed run's spike is clipped
            lo_T = min(0.0, float(np.nanmin(self.T)))
            self.ax_T.set_ylim(lo_T - 0.05 * top, 1.1 * top)
            self.ax_T.set_title(f"clipped above {1.1 * top:.3g} N (peak {peak:.3g} N)", fontsize=8,
                                color="#c0392b", usetex=False, parse_math=False)
        self.cursors = [a.axvline(tt[0], color="#c0392b", lw=1.0) for a in (self.ax_e, self.ax_T)]

        # Blitting: the camera is fixed, so axes, ticks, panes and the time plots are drawn once; each
        # frame restores that background and draws only the moving artists over it.
        self.dynamic = [*self.arms, *(r for rs in self.rotors for r in rs), *self.thrust_axis, *self.cables, self.load, self.body, self.trail,
                        *([self.wind_arrow] if self.wind_arrow is not None else []), self.clock, self.status,
                        self.outcome_artist,
                        *self.cursors]
        for a in self.dynamic:
            a.set_animated(True)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(fig.bbox)

    def stopped(self, t_show: float) -> bool:
        """Whether the frame at t_show is at or after the run's failure (t_fail)."""
        return self.failed and t_show >= self.marks["t_fail"] - 1e-9

    def overlay(self, t_show: float) -> str:
        """The outcome line of the frame at t_show: ``run: ok`` or ``run: <status> at t = <t_fail> s``,
        and from t_fail on the words that the run has stopped there."""
        text = f"run: {self.outcome}"
        if self.stopped(t_show):
            text += f"  -- STOPPED: no rows after t_fail = {self.marks['t_fail']:.4g} s"
        return text

    def _body(self, i, k):
        q0, q1, q2, q3 = self.q[k, i]
        R = np.array([
            [1 - 2 * (q2**2 + q3**2), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
            [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1**2 + q3**2), 2 * (q2 * q3 - q0 * q1)],
            [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1**2 + q2**2)],
        ])  # `model:RotMat`, body to world
        p = self.x[k, i]
        tips = p + self.tips @ R.T
        nan = np.full((1, 3), np.nan)
        arms = np.concatenate([tips[0:2], nan, tips[2:4]])
        rot = [tip + self.circle @ R.T for tip in tips]
        axis = np.stack([p, p + 0.6 * self.arm * R[:, 2]])
        return arms, rot, axis

    @_quiet_fp
    def draw(self, k: int, t_show: float) -> np.ndarray:
        """Update the artists to row k and return the RGBA frame, shape (720, 1280, 4), uint8.

        The array is the canvas's own buffer: it changes with the next call."""
        n = self.n
        xL = self.xL[k]
        for i in range(n):
            arms, rot, axis = self._body(i, k)
            self.arms[i].set_data_3d(arms[:, 0], arms[:, 1], arms[:, 2])
            for j, disc in enumerate(rot):
                self.rotors[i][j].set_data_3d(disc[:, 0], disc[:, 1], disc[:, 2])
                if self.rotor_thrust is not None:
                    self.rotors[i][j].set_color(self.rotor_cmap(self.rotor_norm(self.rotor_thrust[k, i, j])))
            self.thrust_axis[i].set_data_3d(axis[:, 0], axis[:, 1], axis[:, 2])
            dead = self.alive is not None and not self.alive[k, i]
            self.arms[i].set_color("#95a5a6" if dead else "#c0392b")
            cab = self.cables[i]
            if self.attached is not None and not self.attached[k, i]:
                cab.set_visible(False)
                continue
            cab.set_visible(True)
            seg = np.stack([self.x[k, i], xL if self.ends is None else self.ends[k, i]])
            cab.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
            Ti = self.T[k, i]
            if not Ti > _SLACK:
                cab.set_color("#9e9e9e")
                cab.set_linestyle((0, (3, 3)))
            else:
                cab.set_color(self.cmap(self.norm(Ti)))
                cab.set_linestyle("-")
        self.load.set_data_3d([xL[0]], [xL[1]], [xL[2]])
        if self.ends is not None and n >= 2:
            ring = np.concatenate([self.ends[k], self.ends[k, :1]])
            self.body.set_data_3d(ring[:, 0], ring[:, 1], ring[:, 2])
        if self.ref is not None:
            dec = max(1, k // 400)
            tr = np.concatenate([self.ref[: k + 1: dec], self.ref[k: k + 1]])
            self.trail.set_data_3d(tr[:, 0], tr[:, 1], tr[:, 2])
        wind_txt = ""
        if self.wind is not None:
            w = self.wind[k]
            tip = self.wind_base + self.wind_scale * w
            sh = np.stack([self.wind_base, tip])
            self.wind_arrow.set_data_3d(sh[:, 0], sh[:, 1], sh[:, 2])
            wind_txt = f"\nwind     {np.linalg.norm(w):.2f} m/s"
        tk = self.t[k]
        err = f"{1e3 * self.err[k]:.3f} mm" if self.err is not None else "n/a"
        if n <= 6:
            tens = "  ".join(f"T{i + 1} {self.T[k, i]:.3f}" for i in range(n)) + " N"
        else:
            tens = f"min {np.min(self.T[k]):.3f}  max {np.max(self.T[k]):.3f} N"
        slack = int(np.sum(~(self.T[k] > _SLACK)))
        self.clock.set_text(f"t = {tk:7.3f} s\nload error {err}{wind_txt}")
        extra = []
        if slack:
            extra.append(f"{slack} slack")
        if self.attached is not None and (~self.attached[k]).any():
            extra.append(f"{int((~self.attached[k]).sum())} released")
        if self.alive is not None and (~self.alive[k]).any():
            extra.append(f"{int((~self.alive[k]).sum())} UAV down")
        self.status.set_text(f"tensions  {tens}" + ("   [" + ", ".join(extra) + "]" if extra else ""))
        self.outcome_artist.set_text(self.overlay(t_show))
        self.outcome_artist.set_color("red" if self.stopped(t_show) else ("#34495e" if not self.failed else "#c0392b"))
        for c in self.cursors:
            c.set_xdata([tk, tk])
        self.canvas.restore_region(self.background)
        for a in self.dynamic:
            if a.get_visible():
                self.fig.draw_artist(a)
        return np.asarray(self.canvas.buffer_rgba())  # ffmpeg takes RGBA as it is: no strided copy


_WORKER_SCENE = {}


def _attachment_ends(run, xL):
    """The cables' ends on a rigid-body load, x_L + R(q_L) r_i, (rows, n, 3) m, from the run's
    ``load_q*`` columns and ``config.toml``'s ``load.attachments``; None for a point mass."""
    if not run.has("load_qw"):
        return None
    import tomllib

    try:
        att = tomllib.loads(run.config or "").get("load", {}).get("attachments")
    except tomllib.TOMLDecodeError:
        att = None
    r = np.zeros((run.n, 3)) if att is None else np.asarray(att, float)
    if r.shape != (run.n, 3):
        return None
    q = np.stack([run.table[f"load_q{c}"] for c in "wxyz"], -1)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q0, q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    R = np.stack([
        np.stack([1 - 2 * (q2**2 + q3**2), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)], -1),
        np.stack([2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1**2 + q3**2), 2 * (q2 * q3 - q0 * q1)], -1),
        np.stack([2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1**2 + q2**2)], -1),
    ], -2)
    return xL[:, None, :] + np.einsum("tij,nj->tni", R, r)


def _scene_for(run_dir):
    key = str(run_dir)
    if key not in _WORKER_SCENE:
        from .export import load_run

        _WORKER_SCENE.clear()
        _WORKER_SCENE[key] = _Scene(load_run(run_dir))
    return _WORKER_SCENE[key]


def _writer(path, fps):
    import warnings

    ff = _ffmpeg()
    w = ff.write_frames(str(path), (WIDTH, HEIGHT), fps=fps, codec="libx264", pix_fmt_in="rgba",
                        pix_fmt_out="yuv420p", quality=None, macro_block_size=16, ffmpeg_log_level="error",
                        output_params=["-crf", "23", "-preset", "veryfast", "-f", "mp4"])
    with warnings.catch_warnings():
        # ffmpeg is started by fork + exec; JAX's warning about forking a threaded process is moot
        warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
        w.send(None)
    return w


def _render_segment(run_dir, rows, times, path, fps):
    """Draw ``rows`` into the H.264 file ``path`` (run in a worker process)."""
    scene = _scene_for(run_dir)
    w = _writer(path, fps)
    try:
        for k, tk in zip(rows, times):
            w.send(scene.draw(int(k), float(tk)))
    finally:
        w.close()
    return len(rows)


def _concat(parts, out):
    ff = _ffmpeg()
    lst = Path(out).with_suffix(".txt")
    lst.write_text("".join(f"file '{Path(p).resolve()}'\n" for p in parts))
    try:
        r = subprocess.run([ff.get_ffmpeg_exe(), "-v", "error", "-y", "-f", "concat", "-safe", "0", "-i",
                            str(lst), "-c", "copy", "-movflags", "+faststart", "-f", "mp4", str(out)],
                           capture_output=True, text=True)
    finally:
        lst.unlink(missing_ok=True)
    if r.returncode != 0:
        why = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit status {r.returncode}"
        raise ConfigError(f"--out: ffmpeg could not join the video segments ({why.replace(str(Path(out).parent), '...')[:200]})")


def default_workers(frames: int) -> int:
    """Processes to draw ``frames`` frames: one per two CPU cores, none idle for short videos.

    Each drawing process feeds an ffmpeg encoder of its own, which keeps a second core busy. On a
    2-core machine two workers were slower than one (``benchmarks/bench_video.py``), so the default
    there is one.
    """
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cpus // 2, frames // _SEGMENT))


def render(run_dir, out=None, fps: float = 30.0, speed: float = 1.0, t_from=None, t_to=None,
           quiet: bool = False, force: bool = False, workers: int | None = None) -> VideoInfo:
    """Render a run directory as an H.264 MP4 at 1280 x 720.

    Parameters
    ----------
    run_dir : str or Path
        A run directory written by ``slung run`` (see :func:`slung.export.load_run`).
    out : str or Path, optional
        The MP4 file (default ``RUN_DIR/video.mp4``). Written to a temporary name and moved into
        place; an existing file is an error unless ``force``.
    fps : float
        Frames per second, 0 < fps <= 240.
    speed : float
        Simulated seconds per second of video (2 plays twice as fast).
    t_from, t_to : float, optional
        Simulated time window, s (default the whole run).
    quiet : bool
        No progress bar (there is none either when stderr is not a terminal).
    force : bool
        Replace an existing ``out``.
    workers : int, optional
        Processes drawing frames (default :func:`default_workers`); 1 draws in this process.

    Returns
    -------
    VideoInfo

    Raises
    ------
    ConfigError
        ``<field>: <problem>`` for a missing or invalid run directory, a bad fps, speed or window, or
        an existing ``out`` without ``force``.
    """
    from ._progress import progress
    from .export import atomic_output, load_run

    _ffmpeg()
    run = load_run(run_dir)
    fps = _check_number("--fps", fps, lo=0.0, hi=240.0)
    times, rows = frame_times(run.t, fps, speed, t_from, t_to)
    out = Path(run_dir) / "video.mp4" if out is None else Path(out)
    if out.suffix.lower() != ".mp4":
        raise ConfigError(f"--out: the video is an MP4 file; got '{out.name}'")
    nf = len(rows)
    if workers is None:
        workers = default_workers(nf)
    elif int(workers) < 1:
        raise ConfigError(f"--workers: must be >= 1, got {workers}")
    workers = max(1, min(int(workers), max(1, nf)))
    t_start = time.perf_counter()
    with atomic_output(out, force) as tmp, progress(nf, "video", "frame", quiet) as bar:
        if workers == 1:
            scene = _Scene(run)
            w = _writer(tmp, fps)
            try:
                for k, tk in zip(rows, times):
                    w.send(scene.draw(int(k), float(tk)))
                    bar.update(1)
            finally:
                w.close()
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            chunks = [(i, min(i + _SEGMENT, nf)) for i in range(0, nf, _SEGMENT)]
            # the segments live inside the output's staging directory, so they go with it
            with tempfile.TemporaryDirectory(prefix="segments-", dir=tmp.parent) as d:
                parts = [Path(d) / f"part{j:05d}.mp4" for j in range(len(chunks))]
                with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
                    futs = [pool.submit(_render_segment, str(run.path), rows[a:b], times[a:b], parts[j], fps)
                            for j, (a, b) in enumerate(chunks)]
                    for f in futs:
                        bar.update(f.result())
                _concat(parts, tmp)
    dt = time.perf_counter() - t_start
    return VideoInfo(out, nf, float(fps), nf / float(fps), dt, nf / dt if dt > 0 else float("inf"), workers)
