"""The one reader of run directories, shared by ``slung video``, ``slung replay`` and ``slung export``.

A run directory is a file that people share, so nothing in it is trusted: :func:`load_run` checks it
once, completely, before any of the three commands draws or writes anything, and refuses it with one
line, ``run_dir: <file>: <problem>``, that names the file and, where there is one, the column. What
it checks:

``trajectory.parquet`` (required)
    readable Parquet with at least one row; every column has a non-empty, unique name and holds
    numbers (floating point, integer or boolean) with no missing values; every value is finite
    (slung never writes NaN or infinity: a run that fails numerically stops at ``t_fail`` with
    finite rows); ``t`` strictly increases; the columns every view draws are there: ``t``,
    ``load_x/_y/_z`` and, for each UAV i = 1 .. n (n is the largest i of a ``uav{i}_x`` column),
    ``uav{i}_x/_y/_z`` and ``uav{i}_qw/_qx/_qy/_qz``; an optional family is complete when it is
    there at all (``load_ref_x/_y/_z``, ``wind_x/_y/_z``, and ``cable{i}_tension``,
    ``cable{i}_attached``, ``uav{i}_alive``, ``uav{i}_rotor{1..4}_thrust`` for every i).
``metrics.json`` (optional)
    UTF-8 JSON whose top level is an object; its ``status``, when there, is a string.
``config.toml`` (optional)
    UTF-8 TOML; its ``name``, when there, is a non-empty string. The run's display name is that
    name, read by the TOML parser (so a ``name = ...`` line inside a multi-line string is text, not
    the name), or else the directory's name.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from pathlib import Path
from typing import NamedTuple

from ._config import ConfigError

__all__ = ["RunData", "load_run"]

FIELD = "run_dir"


class RunData(NamedTuple):
    """The contents of a run directory, checked by :func:`load_run`.

    Attributes
    ----------
    path : Path
        The run directory.
    table : dict[str, numpy.ndarray]
        Every Parquet column by name, each of shape (rows,), SI units (see :func:`slung.export.column_unit`).
    columns : list[str]
        Column names in file order.
    metrics : dict
        ``metrics.json`` (empty when the file is missing).
    config : str
        ``config.toml`` as text (empty when missing).
    n : int
        Number of UAVs (from the ``uav{i}_x`` columns).
    name : str
        The run's name: ``name`` of ``config.toml`` as the TOML parser reads it, else the
        directory's name.
    """

    path: Path
    table: dict
    columns: list
    metrics: dict
    config: str
    n: int
    name: str = ""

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


def _refuse(file: Path, problem: str):
    raise ConfigError(f"{FIELD}: {file}: {problem}")


def _text(file: Path) -> str:
    try:
        raw = file.read_bytes()
    except OSError as err:
        _refuse(file, f"cannot read it ({err.strerror or err})")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        _refuse(file, f"is not UTF-8 text (byte {err.start} is 0x{raw[err.start]:02x})")


def _col(name: str) -> str:
    return json.dumps(name, ensure_ascii=True)  # printable and unambiguous, also for odd names


def _need(file: Path, names: set, cols: list[str]) -> None:
    for c in cols:
        if c not in names:
            _refuse(file, f"column {_col(c)} is missing")


def _check_columns(traj: Path, schema) -> int:
    """Names, types and families of the trajectory's columns; returns n."""
    import pyarrow as pa

    seen: set = set()
    for f in schema:
        if f.name == "":
            _refuse(traj, "a column has an empty name")
        if f.name in seen:
            _refuse(traj, f"column {_col(f.name)} appears more than once")
        seen.add(f.name)
        ty = f.type
        if not (pa.types.is_floating(ty) or pa.types.is_integer(ty) or pa.types.is_boolean(ty)):
            _refuse(traj, f"column {_col(f.name)} holds {ty}, not numbers")
    _need(traj, seen, ["t", "load_x", "load_y", "load_z", "uav1_x"])
    n = max(int(m.group(1)) for c in seen if (m := re.fullmatch(r"uav([1-9][0-9]*)_x", c)))
    for i in range(1, n + 1):
        _need(traj, seen, [f"uav{i}_{c}" for c in ("x", "y", "z", "qw", "qx", "qy", "qz")])
    for first, family in (("load_ref_x", ["load_ref_x", "load_ref_y", "load_ref_z"]),
                          ("wind_x", ["wind_x", "wind_y", "wind_z"])):
        if any(c in seen for c in family):
            _need(traj, seen, family)
    for fmt in ("cable{i}_tension", "cable{i}_attached", "uav{i}_alive"):
        family = [fmt.format(i=i) for i in range(1, n + 1)]
        if any(c in seen for c in family):
            _need(traj, seen, family)
    rotors = [f"uav{i}_rotor{j}_thrust" for i in range(1, n + 1) for j in range(1, 5)]
    if any(c in seen for c in rotors):
        _need(traj, seen, rotors)
    return n


def _check_values(traj: Path, tab) -> dict:
    import numpy as np

    table = {}
    for name in tab.column_names:
        col = tab.column(name)
        if col.null_count:
            k = int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
            _refuse(traj, f"column {_col(name)} has {col.null_count} missing values (the first in row {k})")
        a = np.asarray(col.to_numpy(zero_copy_only=False))
        if a.dtype.kind == "f":
            bad = ~np.isfinite(a)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                _refuse(traj, f"column {_col(name)} is not finite in {int(bad.sum())} of {len(a)} rows "
                              f"(the first in row {k}: {a[k]})")
        table[name] = a
    t = table["t"]
    if len(t) > 1:
        d = np.diff(t.astype(float))
        if not (d > 0).all():
            k = int(np.flatnonzero(~(d > 0))[0]) + 1
            _refuse(traj, f"column \"t\" does not increase: row {k} has t = {float(t[k]):.17g} s after "
                          f"{float(t[k - 1]):.17g} s")
    return table


def load_run(run_dir) -> RunData:
    """Read and check a run directory written by ``slung run`` (see the module notes).

    Parameters
    ----------
    run_dir : str or Path
        The directory holding ``trajectory.parquet`` (required), ``metrics.json`` and ``config.toml``.

    Raises
    ------
    ConfigError
        ``run_dir: ...``, one line naming the file and the column: a missing directory, one that is
        not a run directory, or any file in it that fails the checks above.
    """
    import pyarrow.parquet as pq

    p = Path(run_dir)
    if not p.exists():
        raise ConfigError(f"{FIELD}: {p} does not exist")
    if not p.is_dir():
        raise ConfigError(f"{FIELD}: {p} is not a directory")
    traj = p / "trajectory.parquet"
    if not traj.is_file():
        raise ConfigError(f"{FIELD}: {p} is not a run directory (no trajectory.parquet)")
    try:
        fh = open(traj, "rb")  # opened here, so that a path that is not UTF-8 works too
    except OSError as err:
        raise ConfigError(f"{FIELD}: cannot read {traj}: {err.strerror or err}") from None
    with fh:
        try:
            pf = pq.ParquetFile(fh)
            schema = pf.schema_arrow
        except Exception as err:  # pyarrow raises several types for a damaged file
            raise ConfigError(f"{FIELD}: cannot read {traj}: {_first_line(err)}") from None
        n = _check_columns(traj, schema)
        try:
            tab = pf.read()
        except Exception as err:
            raise ConfigError(f"{FIELD}: cannot read {traj}: {_first_line(err)}") from None
    if tab.num_rows == 0:
        raise ConfigError(f"{FIELD}: {traj} has no rows")
    table = _check_values(traj, tab)

    metrics: dict = {}
    mfile = p / "metrics.json"
    if mfile.is_file():
        try:
            metrics = json.loads(_text(mfile))
        except ValueError as err:
            _refuse(mfile, f"is not JSON ({_first_line(err)})")
        except RecursionError:
            _refuse(mfile, "is nested too deeply")
        if not isinstance(metrics, dict):
            _refuse(mfile, f"expected a JSON object at the top, got {_json_kind(metrics)}")
        if "status" in metrics and not isinstance(metrics["status"], str):
            _refuse(mfile, f"status: expected a string, got {_json_kind(metrics['status'])}")

    # a directory name that is not UTF-8 is shown with U+FFFD for its undecodable bytes
    dirname = p.resolve().name or str(p)
    config, name = "", dirname.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
    cfile = p / "config.toml"
    if cfile.is_file():
        config = _text(cfile)
        try:
            doc = tomllib.loads(config)
        except tomllib.TOMLDecodeError as err:
            _refuse(cfile, f"is not TOML ({_first_line(err)})")
        except RecursionError:
            _refuse(cfile, "is nested too deeply")
        if "name" in doc:
            if not isinstance(doc["name"], str) or not doc["name"]:
                _refuse(cfile, f"name: expected a non-empty string, got {doc['name']!r}"[:300])
            name = doc["name"]
    return RunData(p, table, list(tab.column_names), metrics, config, n, name)


def _first_line(err) -> str:
    s = str(err).strip()
    return s.splitlines()[0] if s else type(err).__name__


def _json_kind(v) -> str:
    if isinstance(v, bool) or v is None:
        return json.dumps(v)
    if isinstance(v, (int, float)):
        return "a number" if not isinstance(v, float) or math.isfinite(v) else str(v)
    return {list: "a list", str: "a string", dict: "an object"}.get(type(v), type(v).__name__)
