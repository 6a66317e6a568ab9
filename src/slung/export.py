"""Read a run directory, and export its trajectory to MATLAB ``.mat`` or CSV.

A *run directory* is what ``slung run`` (or :meth:`slung.Result.save`) writes: ``trajectory.parquet``
(one row per control step, SI units), ``metrics.json`` and ``config.toml``. The video, the browser
replay and the exports read only these files, so they work on any run, old or new, and they use the
optional columns (``wind_x/_y/_z``, ``uav{i}_alive``, ``cable{i}_attached``, rotor thrusts) when a run
has them. All three read it through one reader, :func:`load_run` (``slung._rundir``), which checks
the whole directory once and refuses a damaged or foreign one in one line naming the file and the
column.

Every output file follows one rule (:func:`atomic_output`): it is staged in a hidden directory beside
the target and then moved into place, so a failure leaves nothing half-written; an existing file is
never replaced unless ``force`` is set, and then only a regular file.
"""

from __future__ import annotations

import contextlib
import json
import re
import sys
from pathlib import Path

from ._config import ConfigError
from ._rundir import RunData, load_run

__all__ = ["RunData", "load_run", "column_unit", "units", "export", "to_mat", "to_csv"]

FORMATS = ("mat", "csv", "mcap", "rerun")  # mcap and rerun: slung.export_logs (slung[logs])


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
    """SI unit of a trajectory column, e.g. ``"N"`` for ``cable2_tension``; ``""`` when unknown.

    Parameters
    ----------
    name : str
        A trajectory column name.
    """
    for pat, unit in _UNITS:
        if re.fullmatch(pat, name):
            return unit
    return ""


def units(columns) -> dict:
    """``{column: unit}`` for the given column names (see :func:`column_unit`).

    Parameters
    ----------
    columns : iterable of str
        Trajectory column names.
    """
    return {c: column_unit(c) for c in columns}


@contextlib.contextmanager
def atomic_output(out, force: bool = False, field: str = "--out"):
    """Yield a path to write ``out`` to; on success put it in place, on any failure leave nothing.

    The file is staged as slung stages every output (:func:`slung._output.prepare`): the yielded
    path has ``out``'s own name (ffmpeg and savemat pick the format from its suffix) inside a hidden
    ``.slung-tmp.<name>.<random>`` directory beside ``out`` that carries a ``.slung-partial``
    marker, so a command killed midway (even by SIGKILL or SIGTERM) leaves only that directory, and
    the next command writing ``out`` removes it. An existing ``out`` is an error unless ``force``;
    even with ``force`` only a regular file is replaced, never a directory, a symbolic link, a
    device, a FIFO or a socket. A write that fails is reported against ``field``, never against the
    staging path.
    """
    from . import _output

    staged = _output.prepare(out, force=force, field=field, kind="files")
    for note in staged.notes:
        print(f"note: {note}", file=sys.stderr)
    tmp = staged.path / staged.target.name
    try:
        yield tmp
    except OSError as err:
        staged.abort()
        raise ConfigError(f"{field}: could not write {staged.target} ({err.strerror or type(err).__name__})") from None
    except BaseException:
        staged.abort()
        raise
    if not tmp.is_file():
        staged.abort()
        raise ConfigError(f"{field}: nothing was written to {staged.target}")
    try:
        staged.commit()
    finally:
        staged.abort()  # a no-op after a commit; otherwise the staging directory goes


# MATLAB variable names (``isvarname``): a letter, then letters, digits or underscores, at most
# ``namelengthmax`` = 63 characters, and not a keyword (``iskeyword``).
_MATLAB_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,62}")
_MATLAB_KEYWORDS = frozenset(
    "break case catch classdef continue else elseif end for function global if otherwise parfor "
    "persistent return spmd switch try while".split())
_MAT_RESERVED = ("units", "columns", "metrics_json", "config_toml")


def check_mat_names(run: RunData) -> None:
    """Refuse a run whose columns cannot each be a MATLAB variable of their own.

    savemat would drop a name that starts with ``_``, MATLAB cannot load one longer than 63
    characters, and the names :func:`to_mat` adds (``units``, ``columns``, ``metrics_json``,
    ``config_toml``) would be overwritten. Such a column is refused, not renamed, so that every
    variable in the file has its Parquet name; CSV keeps any name.
    """
    traj = run.path / "trajectory.parquet"
    for c in run.columns:
        shown = json.dumps(c)
        if not _MATLAB_NAME.fullmatch(c) or c in _MATLAB_KEYWORDS:
            why = "longer than MATLAB's 63 characters" if len(c) > 63 and _MATLAB_NAME.fullmatch(c[:63]) \
                else "not a MATLAB variable name (a letter, then letters, digits or _)"
            raise ConfigError(f"run_dir: {traj}: column {shown[:80]}{'...' if len(shown) > 80 else ''} is {why}; "
                              "the .mat export keeps every name as it is, so export this run with --format csv")
        if c in _MAT_RESERVED:
            raise ConfigError(f"run_dir: {traj}: column {shown} has the name of the .mat file's own "
                              f"'{c}' variable; export this run with --format csv")


def to_mat(run: RunData, out) -> None:
    """Write ``run`` as a MATLAB ``.mat`` file (version 5, ``scipy.io.savemat``).

    The file holds one double column vector (rows x 1) per Parquet column, under the Parquet name
    (``t``, ``load_x``, ``uav1_qw``, ...), and:

    * ``units``: a struct with one char field per column, its SI unit (``units.cable1_tension = 'N'``);
    * ``columns``: a cell array of the column names, in file order;
    * ``metrics_json`` and ``config_toml``: the run's ``metrics.json`` and ``config.toml`` as text.

    In MATLAB: ``S = load('run.mat'); plot(S.t, S.load_x); ylabel(S.units.load_x)``.

    A column that cannot be a MATLAB variable under its own name (``_x``, a name of 64 or more
    characters, a keyword) or that has the name of one of the four variables above is refused (see
    :func:`check_mat_names`), never dropped, renamed or overwritten.

    Parameters
    ----------
    run : slung.export.RunData
        A run directory loaded with :func:`slung.export.load_run`.
    out : str or Path
        The file to write (:func:`export` writes it through a temporary name).
    """
    import numpy as np
    import scipy.io

    check_mat_names(run)
    data = {c: np.asarray(run.table[c], dtype=float).reshape(-1, 1) for c in run.columns}
    data["units"] = {c: column_unit(c) for c in run.columns}
    data["columns"] = np.array(run.columns, dtype=object).reshape(-1, 1)
    data["metrics_json"] = json.dumps(run.metrics)
    data["config_toml"] = run.config
    scipy.io.savemat(out, data, do_compression=True, oned_as="column", long_field_names=True)


def to_csv(run: RunData, out) -> None:
    """Write ``run`` as CSV: a header of the Parquet column names, then one row per step.

    Values are written with 17 significant digits, so they read back bit for bit. Units are those of
    :func:`column_unit` (SI; listed in the docs page "What a run writes").

    Parameters
    ----------
    run : slung.export.RunData
        A run directory loaded with :func:`slung.export.load_run`.
    out : str or Path
        The file to write (:func:`export` writes it through a temporary name).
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
    suffix = "rrd" if fmt == "rerun" else fmt
    out = Path(run_dir) / f"trajectory.{suffix}" if out is None else Path(out)
    if out.suffix.lower() != f".{suffix}":
        raise ConfigError(f"--out: --format {fmt} writes a .{suffix} file; got '{out.name}'")
    run = load_run(run_dir)
    if fmt == "mat":
        check_mat_names(run)
    with atomic_output(out, force) as tmp:
        write(run, tmp)
    return out
