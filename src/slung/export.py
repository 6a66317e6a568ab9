"""Read a run directory, and export its trajectory to MATLAB ``.mat`` or CSV.

A *run directory* is what ``slung run`` (or :meth:`slung.Result.save`) writes: ``trajectory.parquet``
(one row per control step, SI units), ``metrics.json`` and ``config.toml``. The video, the browser
replay and the exports read only these files, so they work on any run, old or new, and they use the
optional columns (``wind_x/_y/_z``, ``uav{i}_alive``, ``cable{i}_attached``, rotor thrusts) when a run
has them.

Every output file follows one rule: it is written to a temporary name in the target folder and then
moved into place, so a failure leaves nothing half-written; an existing file is never replaced
unless ``force`` is set.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
from pathlib import Path
from typing import NamedTuple

from ._config import ConfigError

__all__ = ["RunData", "load_run", "column_unit", "units", "export", "to_mat", "to_csv"]

FORMATS = ("mat", "csv", "mcap", "rerun")  # mcap and rerun: slung.export_logs (slung[logs])


class RunData(NamedTuple):
    """The contents of a run directory.

    Attributes
    ----------
    path : Path
        The run directory.
    table : dict[str, numpy.ndarray]
        Every Parquet column by name, each of shape (rows,), SI units (see :func:`column_unit`).
    columns : list[str]
        Column names in file order.
    metrics : dict
        ``metrics.json`` (empty when the file is missing).
    config : str
        ``config.toml`` as text (empty when missing).
    n : int
        Number of UAVs (from the ``uav{i}_x`` columns).
    """

    path: Path
    table: dict
    columns: list
    metrics: dict
    config: str
    n: int

    @property
    def t(self):
        """Time of each row, s. Shape (rows,)."""
        return self.table["t"]

    def has(self, name: str) -> bool:
        """Whether the run logged column ``name``."""
        return name in self.table

    def stack(self, fmt: str, suffixes=("x", "y", "z")):
        """Columns ``fmt.format(i=i, c=c)`` for agents i = 1..n and each suffix c, shape (rows, n, k)."""
        import numpy as np

        return np.stack([np.stack([self.table[fmt.format(i=i, c=c)] for c in suffixes], -1)
                         for i in range(1, self.n + 1)], 1)


def load_run(run_dir) -> RunData:
    """Read a run directory written by ``slung run``.

    Parameters
    ----------
    run_dir : str or Path
        The directory holding ``trajectory.parquet`` (required), ``metrics.json`` and ``config.toml``.

    Raises
    ------
    ConfigError
        ``run_dir: ...`` when the directory is missing, is not a run directory, or its trajectory is
        unreadable or empty.
    """
    import numpy as np
    import pyarrow.parquet as pq

    p = Path(run_dir)
    if not p.exists():
        raise ConfigError(f"run_dir: {p} does not exist")
    if not p.is_dir():
        raise ConfigError(f"run_dir: {p} is not a directory")
    traj = p / "trajectory.parquet"
    if not traj.is_file():
        raise ConfigError(f"run_dir: {p} is not a run directory (no trajectory.parquet)")
    try:
        tab = pq.read_table(traj)
    except Exception as err:  # pyarrow raises several types for a damaged file
        raise ConfigError(f"run_dir: cannot read {traj}: {str(err).splitlines()[0]}") from None
    cols = list(tab.column_names)
    need = {"t", "load_x", "load_y", "load_z", "uav1_x"}
    if not need <= set(cols):
        raise ConfigError(f"run_dir: {traj} lacks the columns {sorted(need - set(cols))}")
    if tab.num_rows == 0:
        raise ConfigError(f"run_dir: {traj} has no rows")
    table = {c: np.asarray(tab.column(c).to_numpy(zero_copy_only=False)) for c in cols}
    n = 0
    while f"uav{n + 1}_x" in table:
        n += 1
    metrics = {}
    if (p / "metrics.json").is_file():
        try:
            metrics = json.loads((p / "metrics.json").read_text())
        except (OSError, ValueError) as err:
            raise ConfigError(f"run_dir: cannot read {p / 'metrics.json'}: {err}") from None
    config = (p / "config.toml").read_text() if (p / "config.toml").is_file() else ""
    return RunData(p, table, cols, metrics, config, n)


# Unit of each column family; the first matching pattern wins. Documented in README "What a run writes".
_UNITS = [
    (r"t", "s"),
    (r"load_(ref_)?[xyz]", "m"),
    (r"load_v[xyz]", "m/s"),
    (r"uav\d+_(ref_)?[xyz]", "m"),
    (r"uav\d+_v[xyz]", "m/s"),
    (r"uav\d+_q[wxyz]", "1"),
    (r"uav\d+_w[xyz]", "rad/s"),
    (r"uav\d+_tau_[xyz]", "N m"),
    (r"uav\d+_alive", "1 (boolean)"),
    (r"uav\d+_in_allocation", "1 (boolean)"),
    (r"alloc_infeasible", "1 (boolean)"),
    (r"uav\d+_thrust_fraction", "1"),
    (r"uav\d+_rotor\d+_cmd", "N"),
    (r".*thrust.*", "N"),
    (r"cable\d+_tension(_ref)?", "N"),
    (r"cable\d+_f[xyz]", "N"),
    (r"cable\d+_fref_[xyz]", "N"),
    (r"cable\d+_impulse", "N s"),
    (r"cable\d+_length_error", "m"),
    (r"cable\d+_attached", "1 (boolean)"),
    (r"wind_[xyz]", "m/s"),
]


def column_unit(name: str) -> str:
    """SI unit of a trajectory column, e.g. ``"N"`` for ``cable2_tension``; ``""`` when unknown."""
    for pat, unit in _UNITS:
        if re.fullmatch(pat, name):
            return unit
    return ""


def units(columns) -> dict:
    """``{column: unit}`` for the given column names (see :func:`column_unit`)."""
    return {c: column_unit(c) for c in columns}


@contextlib.contextmanager
def atomic_output(out, force: bool = False, field: str = "--out"):
    """Yield a temporary path beside ``out``; on success move it to ``out``.

    The temporary file keeps ``out``'s suffix (ffmpeg and savemat pick the format from it). Without
    ``force`` an existing ``out`` is an error, checked before any work and again at the move, which
    uses a hard link so that a file created meanwhile is not replaced either.
    """
    out = Path(out)
    if out.exists() and not force:
        raise ConfigError(f"{field}: {out} already exists (use --force to replace it)")
    if out.exists() and out.is_dir():
        raise ConfigError(f"{field}: {out} is a directory")
    if not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=out.suffix or ".tmp", dir=out.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o666 & ~umask)  # mkstemp makes it private; the finished file should not be
        if force:
            os.replace(tmp, out)
        else:
            try:
                os.link(tmp, out)
            except FileExistsError:
                raise ConfigError(f"{field}: {out} already exists (use --force to replace it)") from None
            except OSError:  # a file system without hard links
                if out.exists():
                    raise ConfigError(f"{field}: {out} already exists (use --force to replace it)") from None
                os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)


def to_mat(run: RunData, out) -> None:
    """Write ``run`` as a MATLAB ``.mat`` file (version 5, ``scipy.io.savemat``).

    The file holds one double column vector (rows x 1) per Parquet column, under the Parquet name
    (``t``, ``load_x``, ``uav1_qw``, ...), and:

    * ``units``: a struct with one char field per column, its SI unit (``units.cable1_tension = 'N'``);
    * ``columns``: a cell array of the column names, in file order;
    * ``metrics_json`` and ``config_toml``: the run's ``metrics.json`` and ``config.toml`` as text.

    In MATLAB: ``S = load('run.mat'); plot(S.t, S.load_x); ylabel(S.units.load_x)``.
    """
    import numpy as np
    import scipy.io

    data = {c: np.asarray(run.table[c], dtype=float).reshape(-1, 1) for c in run.columns}
    data["units"] = {c: column_unit(c) for c in run.columns}
    data["columns"] = np.array(run.columns, dtype=object).reshape(-1, 1)
    data["metrics_json"] = json.dumps(run.metrics)
    data["config_toml"] = run.config
    scipy.io.savemat(out, data, do_compression=True, oned_as="column", long_field_names=True)


def to_csv(run: RunData, out) -> None:
    """Write ``run`` as CSV: a header of the Parquet column names, then one row per step.

    Values are written with 17 significant digits, so they read back bit for bit. Units are those of
    :func:`column_unit` (SI; listed in README "What a run writes").
    """
    import pandas as pd

    pd.DataFrame({c: run.table[c] for c in run.columns}).to_csv(out, index=False, float_format="%.17g")


def export(run_dir, fmt: str = "csv", out=None, force: bool = False) -> Path:
    """Export a run's trajectory.

    Parameters
    ----------
    run_dir : str or Path
        A run directory (see :func:`load_run`).
    fmt : {"mat", "csv", "mcap", "rerun"}
        MATLAB ``.mat`` (:func:`to_mat`), CSV (:func:`to_csv`), MCAP for Foxglove or a Rerun
        ``.rrd`` recording (:mod:`slung.export_logs`).
    out : str or Path, optional
        Output file; default ``RUN_DIR/trajectory.<fmt>`` (``trajectory.rrd`` for rerun).
    force : bool
        Replace an existing output file.

    Returns
    -------
    Path
        The file written.
    """
    if fmt not in FORMATS:
        raise ConfigError(f"--format: must be one of {', '.join(FORMATS)}, got '{fmt}'")
    write = {"mat": to_mat, "csv": to_csv}.get(fmt)
    if write is None:
        from . import export_logs

        write = export_logs.writer(fmt)  # checks the optional packages before anything is read or written
    run = load_run(run_dir)
    out = Path(run_dir) / f"trajectory.{'rrd' if fmt == 'rerun' else fmt}" if out is None else Path(out)
    with atomic_output(out, force) as tmp:
        write(run, tmp)
    return out
