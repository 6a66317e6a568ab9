"""A run directory read back as a :class:`slung.Result`.

Every run directory slung writes holds ``config.toml`` (the resolved scenario), ``metrics.json``
(the summary, with the run's status and ``t_fail``) and, unless the run kept no rows at all,
``trajectory.parquet`` (one row per kept control step). That is true of ``slung run`` (whose
rows always stream to disk), of ``Result.save`` and of ``simulate(sc, out=...)`` with or without
``keep_rows``. :func:`load` reads such a directory into a :class:`LoadedResult`, a
:class:`slung.Result` whose rows come from the Parquet file: ``.to_pandas()`` returns the rows
exactly as written (world-effect columns included), ``.metrics`` the summary as written (the
machine record of ``metrics.json`` is ``.environment``), and ``.plot()`` the six figures with
the run's status, ``t_fail`` and fault lines. The rows are read when first asked for.

What a Parquet file does not hold is not invented: the controller's own signals (``log.extra``)
are not written, so :meth:`LoadedResult.disturbances` (certification) says to rerun the
scenario, and ``.log`` is None.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ._config import ConfigError, load_scenario
from ._result import Result

__all__ = ["LoadedResult", "load"]


@dataclass
class LoadedResult(Result):
    """A :class:`slung.Result` read from a run directory by :func:`slung.load`.

    Attributes beyond :class:`slung.Result`: ``path`` (the run directory) and ``environment``
    (what the run's timings depend on, from ``metrics.json``; empty if it has none). The fields
    ``scenario`` (from ``config.toml``), ``status``, ``t_fail``, ``wall_time`` and ``compile_time``
    (from ``metrics.json``) are those of :class:`slung.Result`; ``log`` is None (the rows are read
    from the file when used), and ``built`` and ``acc`` are None (no program ran)."""

    path: Path | None = None
    environment: dict = field(default_factory=dict, repr=False)
    _metrics: dict = field(default_factory=dict, repr=False)

    @property
    def has_rows(self) -> bool:
        """Whether the directory holds a trajectory.parquet."""
        return self.path is not None and (self.path / "trajectory.parquet").is_file()

    @cached_property
    def table(self):
        """The rows as a :class:`pyarrow.Table`, as written."""
        import pyarrow.parquet as pq

        f = self.path / "trajectory.parquet"
        if not f.is_file():
            raise ValueError(f"rows: {self.path} has no trajectory.parquet (the run kept no rows; rerun it with "
                             f"`slung run` or simulate(sc, out=...) to stream them)")
        try:
            return pq.read_table(f)
        except Exception as err:  # pyarrow raises several types for a damaged file
            raise ValueError(f"rows: {f} cannot be read as Parquet ({err})") from None

    def columns(self) -> dict[str, np.ndarray]:
        """The rows as named columns, SI units, as written."""
        return {name: self.table.column(name).to_numpy() for name in self.table.column_names}

    def to_pandas(self):
        """One row per kept control step, SI units, the columns as written."""
        return self.table.to_pandas()

    @property
    def t(self) -> np.ndarray:
        """Row times, s. Shape (T,)."""
        return np.asarray(self.table.column("t").to_numpy(), float)

    @cached_property
    def length_error(self) -> np.ndarray:
        """|x_L - x_i| - L_i per row and cable, m. Shape (T, n)."""
        return np.column_stack([self.table.column(f"cable{i + 1}_length_error").to_numpy()
                                for i in range(self.n)])

    @cached_property
    def metrics(self) -> dict:
        """The summary as written in metrics.json (non-finite values were written as null)."""
        return dict(self._metrics)

    def disturbances(self):
        raise ValueError("controller: a run directory holds no controller signals; certification needs them, "
                         "so rerun its config.toml (slung certify, or slung.run) instead of loading it")

    def save(self, directory, plots: bool = True, trajectory: bool = True, figure_worker=None,
             figure_format: str = "png") -> Path:
        """Write the run into ``directory`` (trajectory.parquet, metrics.json, config.toml, figures/)."""
        import pyarrow.parquet as pq

        from ._result import PARQUET_OPTIONS
        from .plotting import marks, save_figures

        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        if trajectory and self.has_rows:
            pq.write_table(self.table, out / "trajectory.parquet", **PARQUET_OPTIONS)
        (out / "metrics.json").write_text(json.dumps({**self._metrics, "environment": self.environment}, indent=2)
                                          + "\n")
        (out / "config.toml").write_text(self.scenario.to_toml())
        if plots and self.has_rows:
            save_figures(self.to_pandas(), out / "figures", title=self.scenario.name, fmt=figure_format,
                         marks=marks(self.status, self.t_fail, self.scenario.faults))
        return out


def load(run_dir: str | Path) -> LoadedResult:
    """Read a run directory (``slung run``'s output, ``Result.save``'s or a streamed
    ``simulate(sc, out=...)``'s) back as a :class:`slung.Result`.

    Parameters
    ----------
    run_dir : str or Path
        The run directory.

    Raises :class:`slung.ConfigError` naming the directory or the file when it is not a run
    directory (no such directory, no config.toml or metrics.json, or a damaged one). The rows are
    read lazily; a damaged trajectory.parquet raises ``ValueError`` when they are first used.
    """
    p = Path(run_dir)
    if not p.exists():
        raise ConfigError(f"run directory: {p} does not exist")
    if not p.is_dir():
        raise ConfigError(f"run directory: {p} is not a directory")
    for name in ("config.toml", "metrics.json"):
        if not (p / name).is_file():
            raise ConfigError(f"run directory: {p} has no {name}, so it is not a run slung wrote")
    try:
        sc = load_scenario(p / "config.toml")
    except ConfigError as err:
        raise ConfigError(f"run directory: {p / 'config.toml'}: {err}") from None
    try:
        m = json.loads((p / "metrics.json").read_text(encoding="utf-8"))
        if not isinstance(m, dict) or "status" not in m:
            raise ValueError("no status")
    except (ValueError, OSError) as err:
        raise ConfigError(f"run directory: {p / 'metrics.json'} is not a run's metrics ({err})") from None
    env = m.pop("environment", {}) or {}
    return LoadedResult(scenario=sc, log=None, status=str(m["status"]), t_fail=m.get("t_fail"),
                        wall_time=float(m.get("wall_time") or 0.0), compile_time=float(m.get("compile_time") or 0.0),
                        path=p, environment=env, _metrics=m)
