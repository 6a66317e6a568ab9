"""The result of a run: logged rows, metrics, a table view, figures and files."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ._config import ConfigError, Scenario
from ._jaxsetup import environment

def columns(log, sc: Scenario) -> dict[str, np.ndarray]:
    """The table of a :class:`slung.Log` (rows x columns as documented in docs/outputs.md), SI units."""
    lg, s = log, log.state
    n = sc.team.n
    cols: dict[str, np.ndarray] = {"t": np.asarray(lg.t, float)}
    for k, ax in enumerate("xyz"):
        cols[f"load_{ax}"] = s.x_L[:, k]
    for k, ax in enumerate("xyz"):
        cols[f"load_v{ax}"] = s.v_L[:, k]
    for k, ax in enumerate("xyz"):
        cols[f"load_ref_{ax}"] = lg.x_Ld[:, k]
    rigid = getattr(sc.load, "kind", "point") == "rigid"
    if rigid:  # the rigid-body load's attitude (body to world) and body rate
        for k, c in enumerate("wxyz"):
            cols[f"load_q{c}"] = s.q_L[:, k]
        for k, ax in enumerate("xyz"):
            cols[f"load_w{ax}"] = s.w_L[:, k]
    for i in range(n):
        p = f"uav{i + 1}_"
        for k, ax in enumerate("xyz"):
            cols[p + ax] = s.x[:, i, k]
        for k, ax in enumerate("xyz"):
            cols[p + "v" + ax] = s.v[:, i, k]
        for k, ax in enumerate("xyz"):
            cols[p + "ref_" + ax] = lg.x_id[:, i, k]
        for k, c in enumerate("wxyz"):
            cols[p + "q" + c] = s.q[:, i, k]
        for k, ax in enumerate("xyz"):
            cols[p + "w" + ax] = s.w[:, i, k]
        cols[p + "thrust"] = lg.f[:, i]
        for k, ax in enumerate("xyz"):
            cols[p + "tau_" + ax] = lg.tau[:, i, k]
    if rigid:  # each cable ends at its attachment point x_L + R_L r_i
        from ._quaternion import rotmat

        R = np.asarray(rotmat(np.asarray(s.q_L)))
        ends = s.x_L[:, None, :] + np.einsum("tij,nj->tni", R, sc.load.attachment_points(n))
        d = ends - s.x
    else:
        d = s.x_L[:, None, :] - s.x
    dist = np.linalg.norm(d, axis=-1)
    alpha = d / dist[..., None]
    length_error = dist - np.asarray(sc.team.cable_length)
    for i in range(n):
        p = f"cable{i + 1}_"
        cols[p + "tension"] = lg.T[:, i]
        cols[p + "tension_ref"] = lg.T_d[:, i]
        for k, ax in enumerate("xyz"):
            cols[p + "f" + ax] = lg.T[:, i] * alpha[:, i, k]
        for k, ax in enumerate("xyz"):
            cols[p + "fref_" + ax] = lg.t_d[:, i, k]
        cols[p + "impulse"] = lg.impulse[:, i]
        cols[p + "length_error"] = length_error[:, i]
    if getattr(lg, "world", None) is not None:  # the real-world effects' columns (slung.world)
        from .world import columns as _world_columns

        cols.update(_world_columns(lg.world, n))
    if rigid:  # the attitude error against the controller's desired attitude (level, no yaw without one)
        from .sim._metrics import load_attitude_error

        cols["load_att_error"] = np.asarray(load_attitude_error(np.asarray(s.q_L), getattr(lg.extra, "q_Ld", None)))
    if hasattr(lg.extra, "alloc_infeasible"):  # 1.0 where the allocation fell back to least violation
        cols["alloc_infeasible"] = np.asarray(lg.extra.alloc_infeasible, float)
    return cols


def arrow_table(cols: dict):
    """A pyarrow Table of float64 columns, built from the numpy buffers directly.

    ``pa.table`` of numpy arrays imports pandas on first use (slow); wrapping each
    contiguous float64 buffer does not, and copies nothing more. Other dtypes go through
    ``pa.array``.
    """
    import pyarrow as pa

    arrays = []
    for v in cols.values():
        a = np.asarray(v)
        if a.dtype == np.float64 and a.ndim == 1:
            a = np.ascontiguousarray(a)
            arrays.append(pa.Array.from_buffers(pa.float64(), len(a), [None, pa.py_buffer(a)]))
        else:
            arrays.append(pa.array(a))
    return pa.Table.from_arrays(arrays, names=list(cols))


def _empty_log(n: int, rigid: bool = False):
    from .sim._types import Log
    from .dynamics import BodyState, State

    z = lambda *shape: np.zeros((0,) + shape)
    st = State(z(n, 3), z(n, 3), z(n, 4), z(n, 3), z(3), z(3))
    if rigid:
        st = BodyState(*st, z(4), z(3))
    return Log(z(), st, z(n), z(n, 3), z(n), z(n), z(), z(), z(), z(3), z(n, 3), z(n, 3), z(n), ())


#: Parquet writer options for trajectories: no dictionary encoding. Float columns of a run have
#: few repeated values, so pyarrow builds each dictionary only to drop it; without it a trajectory
#: writes several times faster and is smaller (figures in benchmarks/README.md, *Behind the code*).
PARQUET_OPTIONS = {"use_dictionary": False}


class TrajectoryWriter:
    """Append rows to a trajectory.parquet file as they come, one row group per chunk.

    ``simulate(sc, sink=TrajectoryWriter(path, sc))`` streams a run to disk with bounded memory;
    close it (or use it as a context manager) to finish the file. A run with no rows leaves a
    file with the columns and no rows.

    Parameters
    ----------
    path : str or Path
        The Parquet file to write.
    scenario : Scenario
        The run's scenario; it fixes the team size and so the columns.
    """

    def __init__(self, path: str | Path, scenario: Scenario):
        import pyarrow.parquet  # noqa: F401  (imported here, before the run, not inside its timing)

        self.path = Path(path)
        self.scenario = scenario
        self._writer = None
        self.rows = 0

    def __call__(self, log) -> None:
        """Append one chunk of rows (a :class:`slung.Log`)."""
        import pyarrow.parquet as pq

        table = arrow_table(columns(log, self.scenario))
        if self._writer is None:
            self._writer = pq.ParquetWriter(self.path, table.schema, **PARQUET_OPTIONS)
        self._writer.write_table(table)
        self.rows += table.num_rows

    def close(self) -> None:
        """Finish the file (writes the columns alone if no row came)."""
        if self._writer is None:
            import pyarrow.parquet as pq

            pq.write_table(arrow_table(columns(_empty_log(self.scenario.team.n, self.scenario.load.kind == "rigid"), self.scenario)), self.path,
                           **PARQUET_OPTIONS)
        else:
            self._writer.close()
            self._writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _part_stats(mx, ss, cnt):
    """max and RMS per part (transient, steady) and for the whole run, from the accumulators."""
    out = {}
    for name, k in (("transient", [0]), ("steady", [1]), ("all", [0, 1])):
        c = int(np.sum(cnt[k]))
        out[name] = ({"max": float(np.max(mx[k])), "rms": float(np.sqrt(np.sum(ss[k]) / c))} if c
                     else {"max": None, "rms": None})
    return out


@dataclass
class Result:
    """A finished (or stopped) run.

    Attributes
    ----------
    scenario : Scenario
        The resolved configuration.
    log : slung.Log or None
        The kept rows (every ``sim.log_every``-th control step; first axis is time), or None when
        the run kept none. ``log.state`` is a :class:`slung.dynamics.State`; ``log.extra`` holds
        the controller's own signals.
    status : str
        ``"ok"``, ``"diverged"``, ``"lcp_failed"`` or ``"event_limit"``: the first failure.
    t_fail : float or None
        Time of the first failure, s.
    wall_time, compile_time : float
        Run time after compilation, and compilation time (0 when the program was already
        compiled in this process), s.
    acc : slung.Acc
        The metric accumulators, from every control step whatever ``sim.log_every``.
    built : object
        What the simulator built from the scenario (plant, controller, reference), for the
        methods that need it again, such as :meth:`disturbances`; None for a result read back.
    """

    scenario: Scenario
    log: object
    status: str
    t_fail: float | None
    wall_time: float
    compile_time: float
    built: object = field(default=None, repr=False)
    acc: object = field(default=None, repr=False)

    @property
    def n(self) -> int:
        """Number of UAVs."""
        return self.scenario.team.n

    def _rows(self):
        if self.log is None:
            raise ValueError("rows: this run kept no rows (run it with keep_rows=True, or read its run "
                             "directory back with slung.load(RUN_DIR))")
        return self.log

    @property
    def t(self) -> np.ndarray:
        """Row times, s. Shape (T,)."""
        return np.asarray(self._rows().t, float)

    @cached_property
    def length_error(self) -> np.ndarray:
        """|x_L - x_i| - L_i per row and cable, m. Shape (T, n)."""
        s = self._rows().state
        return np.linalg.norm(s.x_L[:, None, :] - s.x, axis=-1) - np.asarray(self.scenario.team.cable_length)

    # ------------------------------------------------------------------ tables
    def to_pandas(self):
        """One row per kept control step, SI units, columns as documented in docs/outputs.md."""
        import pandas as pd

        return pd.DataFrame(self.columns())

    def columns(self) -> dict[str, np.ndarray]:
        """The rows as named columns (see the docs page "What a run writes", docs/outputs.md)."""
        return columns(self._rows(), self.scenario)

    # ------------------------------------------------------------------ metrics
    @cached_property
    def metrics(self) -> dict:
        """Summary figures of the run (SI units; see docs/outputs.md for each key).

        They come from accumulators updated at every control step inside the scan, so they are
        complete whatever ``sim.log_every``, and for a run that kept no rows."""
        sc, a = self.scenario, self.acc
        dt = sc.sim.control_dt
        steps = int(a.steps)
        m: dict = {"status": self.status, "t_fail": self.t_fail, "n": self.n, "steps": steps}
        if steps == 0:
            return m
        m["load_error"] = _part_stats(a.load_max, a.load_ss, a.cnt)
        m["uav_error"] = _part_stats(a.uav_max, a.uav_ss, a.cnt)
        m["uav_error_per_agent_rms"] = [float(np.sqrt(x / steps)) for x in a.uav_ss_agent]
        m["tension"] = {"min": float(a.T_min), "max": float(a.T_max), "ref_min": float(a.Td_min),
                        "ref_max": float(a.Td_max)}
        m["slack"] = {
            "events": int(a.slack_onsets),
            "first_time": float(a.slack_first) if np.isfinite(a.slack_first) else None,
            "total_time": float(int(a.slack_any) * dt),
            "per_cable_time": [float(x) for x in np.asarray(a.slack_steps) * dt],
        }
        m["compression"] = {"total_time": float(int(a.push_steps) * dt), "min_tension": float(min(a.T_min, 0.0))}
        m["taut_events"] = {"count": int(a.events), "total_impulse": float(a.impulse)}
        m["thrust"] = {"peak": float(a.f_max), "min": float(a.f_min)}
        # body torque |tau_i|: max over steps and agents, RMS over steps and agents, per part
        m["torque"] = _part_stats(a.tau_max, a.tau_ss, np.asarray(a.cnt) * self.n)
        m["tilt_deg"] = {"peak": float(np.degrees(np.arccos(np.clip(a.bz_min, -1, 1))))}
        m["constraint_drift"] = {"max_length_error_taut": float(a.drift_max), "max_projection": float(a.corr_max)}
        m["lcp_failures"] = int(a.lcp_fail)
        if getattr(a, "pose", None) is not None:  # the rigid-body load's attitude error, deg
            m["load_att_error"] = _part_stats(np.asarray(a.pose[0]), np.asarray(a.pose[1]), a.cnt)
        if getattr(a, "world", None) is not None and getattr(self.built, "world", None) is not None:
            m["world"] = self.built.world.metrics(a.world, sc, float(a.t_last))
        if self.log is not None and hasattr(self.log.extra, "alloc_infeasible"):
            # steps (of the kept rows) whose allocation constraints were infeasible
            m["alloc_infeasible"] = int(np.sum(np.asarray(self.log.extra.alloc_infeasible) > 0.5))
        m["wall_time"] = self.wall_time
        m["compile_time"] = self.compile_time
        sim_time = float(steps * dt)
        m["real_time_factor"] = sim_time / self.wall_time if self.wall_time > 0 else None
        m["steps_per_s"] = steps / self.wall_time if self.wall_time > 0 else None
        return m

    # ------------------------------------------------------------------ certification signals
    def disturbances(self) -> dict[str, np.ndarray]:
        """The Theorem's disturbances and error state, per control step.

        Returns ``zeta`` = f_i R_i e3 - f_id R_id e3 (T, n, 3) N, ``ddalpha`` = ddalpha_id
        (T, n, 3) 1/s^2 (the controller's model value), ``zeta_L`` = T_i alpha_i - T_id alpha_id
        (T, n, 3) N, ``chi`` (T, 9 (n + 1)) and ``t`` (T,) s.
        """
        from ._quaternion import body_z

        lg = self._rows()
        s, a = lg.state, lg.extra
        if not self.scenario.sim.log_signals:
            raise ConfigError("sim.log_signals: is false, so the run kept none of the controller's signals; "
                              "certification needs them (run with sim.log_signals = true)")
        if not all(getattr(a, k, None) is not None for k in ("u_d", "ddalpha_d", "chi")):
            raise ValueError("controller: its signals (ControlOut.extra) have no u_d, ddalpha_d and chi; "
                             "certification needs the paper controller's PaperSignals")
        bz = np.asarray(body_z(s.q))
        d = s.x_L[:, None, :] - s.x
        alpha = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return {
            "t": self.t,
            "zeta": lg.f[..., None] * bz - a.u_d,
            "ddalpha": np.asarray(a.ddalpha_d),
            "zeta_L": lg.T[..., None] * alpha - lg.t_d,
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
        from .plotting import figures, marks

        return figures(self.to_pandas(), title=self.scenario.name,
                       marks=marks(self.status, self.t_fail, self.scenario.faults))

    def save(self, directory: str | Path, plots: bool = True, trajectory: bool = True,
             figure_worker=None, figure_format: str = "png") -> Path:
        """Write trajectory.parquet, metrics.json, config.toml and figures/ into ``directory``.

        A run that kept no rows writes metrics.json and config.toml only (stream its rows with
        ``simulate(sc, out=directory)`` instead). ``trajectory=False`` leaves an existing
        trajectory.parquet alone. ``figure_worker`` (a started :class:`slung.plotting.FigureWorker`)
        draws four of the figures in a second process from the trajectory.parquet there."""
        import pyarrow.parquet as pq

        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        cols = self.columns() if self.log is not None and (trajectory or plots) else None
        if trajectory and cols is not None:
            pq.write_table(arrow_table(cols), out / "trajectory.parquet", **PARQUET_OPTIONS)
        metrics = {**_clean(self.metrics), "environment": environment()}  # what the timings depend on
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        (out / "config.toml").write_text(self.scenario.to_toml())
        if plots and cols is not None:
            import pandas as pd

            from .plotting import marks, save_figures

            pq_path = out / "trajectory.parquet"
            save_figures(pd.DataFrame(cols), out / "figures", title=self.scenario.name, worker=figure_worker,
                         parquet=pq_path if figure_worker is not None and pq_path.exists() else None,
                         marks=marks(self.status, self.t_fail, self.scenario.faults), fmt=figure_format)
        return out


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
