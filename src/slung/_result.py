"""The result of a run: logged rows, metrics, a table view, figures and files."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ._config import Scenario

_SLACK_TOL = 1e-9  # N: a tension at or below this counts as slack


def _tilt_deg(q):
    bz = 1 - 2 * (q[..., 1] ** 2 + q[..., 2] ** 2)
    return np.degrees(np.arccos(np.clip(bz, -1, 1)))


def _err_stats(err, t, split):
    """max and RMS of a (T,) or (T, k) error norm before and after ``split`` seconds."""
    out = {}
    for name, mask in (("transient", t < split), ("steady", t >= split), ("all", np.ones_like(t, bool))):
        e = err[mask]
        out[name] = (
            {"max": float(np.max(e)), "rms": float(np.sqrt(np.mean(e**2)))} if e.size else {"max": None, "rms": None}
        )
    return out


@dataclass
class Result:
    """A finished (or stopped) run.

    Attributes
    ----------
    scenario : Scenario
        The resolved configuration.
    log : dict
        Per-control-step arrays (first axis is time); ``log["state"]`` is a :class:`State`.
    status : str
        ``"ok"`` or ``"diverged"``.
    t_fail : float or None
        Time at which the run diverged, s.
    wall_time, compile_time : float
        Run time after compilation, and compilation time, s.
    """

    scenario: Scenario
    log: dict
    status: str
    t_fail: float | None
    wall_time: float
    compile_time: float
    built: object = field(default=None, repr=False)

    @property
    def n(self) -> int:
        return self.scenario.team.n

    @property
    def t(self) -> np.ndarray:
        return np.asarray(self.log["t"], float)

    @cached_property
    def length_error(self) -> np.ndarray:
        """|x_L - x_i| - L_i per step and cable, m. Shape (T, n)."""
        s = self.log["state"]
        return np.linalg.norm(s.x_L[:, None, :] - s.x, axis=-1) - np.asarray(self.scenario.team.cable_length)

    # ------------------------------------------------------------------ tables
    def to_pandas(self):
        """One row per control step, SI units, columns as documented in the README."""
        import pandas as pd

        return pd.DataFrame(self.columns())

    def columns(self) -> dict[str, np.ndarray]:
        lg, s, a = self.log, self.log["state"], self.log["aux"]
        cols: dict[str, np.ndarray] = {"t": self.t}
        for k, ax in enumerate("xyz"):
            cols[f"load_{ax}"] = s.x_L[:, k]
        for k, ax in enumerate("xyz"):
            cols[f"load_v{ax}"] = s.v_L[:, k]
        for k, ax in enumerate("xyz"):
            cols[f"load_ref_{ax}"] = a.x_Ld[:, k]
        for i in range(self.n):
            p = f"uav{i + 1}_"
            for k, ax in enumerate("xyz"):
                cols[p + ax] = s.x[:, i, k]
            for k, ax in enumerate("xyz"):
                cols[p + "v" + ax] = s.v[:, i, k]
            for k, ax in enumerate("xyz"):
                cols[p + "ref_" + ax] = a.x_id[:, i, k]
            for k, c in enumerate("wxyz"):
                cols[p + "q" + c] = s.q[:, i, k]
            for k, ax in enumerate("xyz"):
                cols[p + "w" + ax] = s.w[:, i, k]
            cols[p + "thrust"] = lg["f"][:, i]
            for k, ax in enumerate("xyz"):
                cols[p + "tau_" + ax] = lg["tau"][:, i, k]
        d = s.x_L[:, None, :] - s.x
        alpha = d / np.linalg.norm(d, axis=-1, keepdims=True)
        for i in range(self.n):
            p = f"cable{i + 1}_"
            cols[p + "tension"] = lg["T"][:, i]
            cols[p + "tension_ref"] = a.T_d[:, i]
            for k, ax in enumerate("xyz"):
                cols[p + "f" + ax] = lg["T"][:, i] * alpha[:, i, k]
            for k, ax in enumerate("xyz"):
                cols[p + "fref_" + ax] = a.t_d[:, i, k]
            cols[p + "impulse"] = lg["impulse"][:, i]
            cols[p + "length_error"] = self.length_error[:, i]
        return cols

    # ------------------------------------------------------------------ metrics
    @cached_property
    def metrics(self) -> dict:
        """Summary figures of the run (SI units; see the README for each key)."""
        sc, lg, s, a = self.scenario, self.log, self.log["state"], self.log["aux"]
        t, dt = self.t, sc.sim.control_dt
        split = sc.sim.settle_time
        m: dict = {"status": self.status, "t_fail": self.t_fail, "n": self.n, "steps": int(t.size)}
        if t.size == 0:
            return m
        load_err = np.linalg.norm(s.x_L - a.x_Ld, axis=-1)
        uav_err = np.linalg.norm(s.x - a.x_id, axis=-1)
        m["load_error"] = _err_stats(load_err, t, split)
        m["uav_error"] = _err_stats(np.max(uav_err, axis=1), t, split)
        m["uav_error_per_agent_rms"] = [float(np.sqrt(np.mean(uav_err[:, i] ** 2))) for i in range(self.n)]
        T = lg["T"]
        m["tension"] = {"min": float(T.min()), "max": float(T.max()), "ref_min": float(a.T_d.min()),
                        "ref_max": float(a.T_d.max())}
        slack = T <= _SLACK_TOL
        onsets = slack[1:] & ~slack[:-1]
        n_onsets = int(onsets.sum() + slack[0].sum())
        any_slack = slack.any(axis=1)
        m["slack"] = {
            "events": n_onsets,
            "first_time": float(t[np.argmax(any_slack)]) if any_slack.any() else None,
            "total_time": float(any_slack.sum() * dt),
            "per_cable_time": [float(x) for x in slack.sum(axis=0) * dt],
        }
        push = T < -_SLACK_TOL  # only rigid cables can push
        m["compression"] = {"total_time": float(push.any(axis=1).sum() * dt), "min_tension": float(min(T.min(), 0.0))}
        m["taut_events"] = {"count": int(lg["events"].sum()), "total_impulse": float(lg["impulse"].sum())}
        m["thrust"] = {"peak": float(lg["f"].max()), "min": float(lg["f"].min())}
        m["tilt_deg"] = {"peak": float(_tilt_deg(s.q).max())}
        taut = ~slack
        le = np.abs(self.length_error)
        m["constraint_drift"] = {
            "max_length_error_taut": float(le[taut].max()) if taut.any() else 0.0,
            "max_projection": float(lg["correction"].max()),
        }
        m["lcp_failures"] = int((~np.asarray(lg["lcp_ok"], bool)).sum())
        m["wall_time"] = self.wall_time
        m["compile_time"] = self.compile_time
        sim_time = float(t.size * dt)
        m["real_time_factor"] = sim_time / self.wall_time if self.wall_time > 0 else None
        m["steps_per_s"] = t.size / self.wall_time if self.wall_time > 0 else None
        return m

    # ------------------------------------------------------------------ certification signals
    def disturbances(self) -> dict[str, np.ndarray]:
        """The Theorem's disturbances and error state, per control step.

        Returns ``zeta`` = f_i R_i e3 - f_id R_id e3 (T, n, 3) N, ``ddalpha`` = ddalpha_id
        (T, n, 3) 1/s^2 (the controller's model value), ``zeta_L`` = T_i alpha_i - T_id alpha_id
        (T, n, 3) N, ``chi`` (T, 9 (n + 1)) and ``t`` (T,) s.
        """
        from ._quaternion import body_z

        s, a, lg = self.log["state"], self.log["aux"], self.log
        bz = np.asarray(body_z(s.q))
        d = s.x_L[:, None, :] - s.x
        alpha = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return {
            "t": self.t,
            "zeta": lg["f"][..., None] * bz - a.u_d,
            "ddalpha": np.asarray(a.ddalpha_d),
            "zeta_L": lg["T"][..., None] * alpha - a.t_d,
            "chi": np.asarray(a.chi),
        }

    def disturbance_bounds(self, after: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-agent bounds (c1, c2, c3): sup |zeta_i|^2, sup |ddalpha_id|^2, sup |zeta_Li|^2 for
        t >= ``after`` (default ``sim.settle_time``). Each has shape (n,)."""
        after = self.scenario.sim.settle_time if after is None else after
        d = self.disturbances()
        mask = d["t"] >= after
        if not mask.any():
            raise ValueError(f"settle time {after:g} s is after the end of the run ({d['t'][-1]:g} s)")
        sup = lambda x: np.max(np.sum(x[mask] ** 2, -1), axis=0)
        return sup(d["zeta"]), sup(d["ddalpha"]), sup(d["zeta_L"])

    # ------------------------------------------------------------------ figures / files
    def plot(self):
        """The six figures as a dict of matplotlib figures (nothing is shown)."""
        from .plotting import figures

        return figures(self.to_pandas(), title=self.scenario.name)

    def save(self, directory: str | Path, plots: bool = True) -> Path:
        """Write trajectory.parquet, metrics.json, config.toml and figures/ into ``directory``."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        cols = self.columns()
        pq.write_table(pa.table(cols), out / "trajectory.parquet")
        (out / "metrics.json").write_text(json.dumps(_clean(self.metrics), indent=2) + "\n")
        (out / "config.toml").write_text(self.scenario.to_toml())
        if plots:
            import pandas as pd

            from .plotting import save_figures

            save_figures(pd.DataFrame(cols), out / "figures", title=self.scenario.name)
        return out


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
