"""The sweep specification: a base scenario, a grid, random parameters, trials and a seed.

A spec is a TOML file (or the same as a dict)::

    base = "paper-smooth"        # a built-in scenario name or a scenario TOML path
    trials = 4                   # trials per grid point
    seed = 0                     # trial k's numbers derive from (seed, k) alone
    part_size = 64               # trials per part file (the unit of resume; fixed by the spec)
    tile = 64                    # lanes per vmap-ed program; trial k runs in lane k mod tile
    certify = false              # certified load-error bound per trial (slung.certify)

    [set]                        # fixed overrides of the base scenario
    "sim.duration" = 2.0

    [grid]                       # Cartesian product of these values
    "load.mass" = [0.18, 0.225, 0.27]

    [random]                     # sampled per trial
    "team.mass" = { dist = "uniform", low = 0.9, high = 1.1, relative = true }

    [keep]
    trajectories = "none"        # none | failed | all
    every = 10                   # keep every 10th control step of a kept trajectory

    [success]
    metric = "load_error.all.max"  # a flattened metric column, compared with...
    threshold = 0.05               # ...this bound (same units, here m)

Keys are the dotted paths of :class:`slung.Scenario` and are checked against its schema, so a
field added to the schema can be swept without changes here. ``relative = true`` makes the
distribution's parameters fractions of the base value: the value is ``base * X`` with ``X``
drawn from the distribution (``low = 0.8, high = 1.2`` is a +-20 % error). A list-valued key
(per-agent masses) is sampled per element. ``lognormal`` takes the mean and standard deviation
of the variable itself (not of its logarithm). A key may be both on the grid and random: the
relative base is then the grid point's value.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import BaseModel

from .._config import ConfigError, Scenario

#: Bounds of one sweep: trials in all (grid points x trials per point) and grid points. A sweep
#: beyond them is a typo (10**15 trials would take about 10^10 core-hours at n = 3 and 2 s trials);
#: the start line and every refusal give the estimated time and table size.
MAX_TRIALS = 10_000_000
MAX_POINTS = 1_000_000
#: Lanes of one compiled program (tile) and trials of one part file, at most: both shape buffers
#: (a tile is one vmap-ed program's width; a part is held whole before it is written).
MAX_TILE = 4096
MAX_PART = 100_000
#: Rough speed of a sweep per core, agent-steps per second: the README's sweeps measured
#: 1.0-2.3e6 system-steps/s at n = 3 on two cores, 64-lane tiles (about 1.5e6 agent-steps/s a core);
#: the estimate takes the slower end.
AGENT_STEPS_PER_CORE_S = 1.5e6
#: Bytes of one trial's row in the trial table, per metric column (parquet, uncompressed).
TABLE_BYTES_PER_VALUE = 8

TOP_KEYS = {"base", "trials", "seed", "part_size", "tile", "certify", "set", "grid", "random", "keep", "success"}
DISTS = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("mean", "std")}
KEEP = ("none", "failed", "all")


@dataclass(frozen=True)
class Random:
    """One sampled parameter: ``dist`` with its two parameters, relative or absolute.

    Attributes
    ----------
    key : str
        the scenario key sampled, as a dotted path
    dist : str
        ``uniform``, ``normal`` or ``lognormal``
    a : float
        low or mean
    b : float
        high or std
    relative : bool
        the value is the base value times the draw
    """

    key: str
    dist: str
    a: float  # low or mean
    b: float  # high or std
    relative: bool = False


@dataclass
class Spec:
    """A validated sweep specification (see the module docstring for each field).

    Attributes
    ----------
    base : Scenario
        The base scenario with ``set`` applied.
    base_name : str
        What ``base`` named (a built-in name or a path).
    grid : dict[str, list]
        Grid axes in spec order; the product varies the last axis fastest.
    random : list[Random]
    trials, seed, part_size : int
    tile : int
        Lanes of the compiled vmap-ed program (1: the unbatched program of ``slung.simulate``).
        Part of the spec because XLA's batched code rounds a lane's arithmetic differently at
        another width or lane (about 1e-14 relative): fixing it makes the trial table exactly
        the same whatever the batch size, the workers and the order. Default 64: the fastest
        width measured (``benchmarks/bench_sweep.py --compare-tiles``; figures on the docs' Speed
        page and in benchmarks/README.md); a program with fewer trials than the tile still runs
        the whole tile.
    keep : str
        ``none``, ``failed`` or ``all``.
    every : int
        Decimation of kept trajectories, control steps.
    certify : bool
    success_metric : str
    success_threshold : float
    raw : dict
        The spec as given (with the resolved base scenario), for the output directory's marker.
    """

    base: Scenario
    base_name: str
    grid: dict[str, list] = field(default_factory=dict)
    random: list[Random] = field(default_factory=list)
    trials: int = 1
    seed: int = 0
    part_size: int = 64
    tile: int = 64
    keep: str = "none"
    every: int = 10
    certify: bool = False
    success_metric: str = "load_error.all.max"
    success_threshold: float = 0.05
    raw: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ enumeration
    @property
    def points(self) -> list[dict]:
        """Grid points in order, each a dict key -> value (one empty point without a grid)."""
        if not self.grid:
            return [{}]
        keys = list(self.grid)
        return [dict(zip(keys, vals)) for vals in itertools.product(*self.grid.values())]

    @property
    def n_points(self) -> int:
        return math.prod(len(v) for v in self.grid.values()) if self.grid else 1

    @property
    def n_trials(self) -> int:
        return self.n_points * self.trials

    @property
    def n_parts(self) -> int:
        return -(-self.n_trials // self.part_size)

    def part_range(self, p: int) -> range:
        """Trial indices of part ``p``: fixed by the spec, whatever the batch size."""
        return range(p * self.part_size, min((p + 1) * self.part_size, self.n_trials))

    def point_of(self, k: int) -> int:
        return k // self.trials

    def estimate(self) -> dict:
        """What running the whole spec costs, roughly: ``trials``, ``agent_steps``, ``core_hours``
        (at :data:`AGENT_STEPS_PER_CORE_S`, compiles apart) and ``table_bytes`` (the trial table:
        about 40 metric columns plus 4 per agent and one per random element, 8 B each; kept
        trajectories apart)."""
        return estimate(self.base, self.n_points, self.trials, len(self.random))

    def digest(self) -> str:
        """A hash of everything that decides the trial table (not of where it runs)."""
        return hashlib.sha256(json.dumps(self.raw, sort_keys=True, default=str).encode()).hexdigest()[:16]


def estimate(base: Scenario, n_points: int, trials: int, n_random: int = 0) -> dict:
    """:meth:`Spec.estimate` from its parts (no list of points is made)."""
    total = n_points * trials
    steps = round(base.sim.duration / base.sim.control_dt)
    n = base.team.n
    agent_steps = total * steps * n
    cols = 40 + 4 * n + n_random * max(1, n) + 1
    return {"trials": total, "agent_steps": agent_steps, "core_hours": agent_steps / AGENT_STEPS_PER_CORE_S / 3600,
            "table_bytes": total * cols * TABLE_BYTES_PER_VALUE}


def describe(est: dict) -> str:
    """An estimate as text: 'about 2.1 core-hours, a 3.2 MB trial table'."""
    h = est["core_hours"]
    when = f"{h * 3600:.3g} core-seconds" if h < 1 else f"{h:.3g} core-hours" if h < 24 * 365 else \
        f"{h / 24 / 365:.3g} core-years"
    return f"about {when} and a {_size(est['table_bytes'])} trial table"


def _size(b: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= scale:
            return f"{b / scale:.3g} {unit}"
    return f"{b:.0f} B"


def metric_names(sc: Scenario, certify: bool) -> set[str]:
    """The flat metric columns a trial of ``sc`` has in the trial table (:func:`slung.sweep._execute.flatten`
    of :attr:`slung.Result.metrics`), made from zero accumulators, so nothing is compiled."""
    import numpy as np

    from .._result import Result
    from ..sim._metrics import zero_acc
    from ._columns import flatten

    # one step in each part, so that every part's statistics exist
    acc = zero_acc(sc.team.n)._replace(steps=np.array(1), cnt=np.ones(2, int))
    m = Result(sc, None, "ok", None, 1.0, 0.0, acc=acc).metrics
    from ..world import _stage

    if _stage.enabled(sc):
        try:
            w = _stage.World(sc)
            m["world"] = w.metrics(w.acc0(), sc, 0.0)
        except Exception:  # a world the run itself refuses; its trials are then "invalid"
            pass
    names = set(flatten(m)) | {"alloc_infeasible", "t_fail"}
    if certify:
        names |= {"cert.load_bound", "cert.size"}
    return names


# ---------------------------------------------------------------------- schema walking
def _model_in(annotation):
    """The pydantic model inside an annotation (``Model`` or ``Model | None``), else None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        m = _model_in(arg)
        if m is not None:
            return m
    return None


def check_key(where: str, key: str) -> None:
    """Raise ConfigError unless ``key`` is a dotted path to a field of the Scenario schema."""
    if not isinstance(key, str) or not key:
        raise ConfigError(f"{where}: keys must be dotted config paths such as \"load.mass\"")
    model = Scenario
    parts = key.split(".")
    for i, part in enumerate(parts):
        f = model.model_fields.get(part) if model is not None else None
        if f is None:
            raise ConfigError(f"{where}.{key}: unknown key (no field '{'.'.join(parts[: i + 1])}' in the scenario)")
        model = _model_in(f.annotation)
        if i < len(parts) - 1 and model is None:
            raise ConfigError(f"{where}.{key}: unknown key ('{'.'.join(parts[: i + 1])}' is not a section)")
    if model is not None:
        raise ConfigError(f"{where}.{key}: is a whole section; name one of its fields")


def get_value(data: dict, key: str):
    """The value at a dotted path of a dumped scenario (None when absent)."""
    node = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def apply(sc: Scenario, changes: dict, where: str) -> Scenario:
    """``sc.updated(**changes)``, with an error that says which spec entry caused it."""
    try:
        return sc.updated(**changes)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _numeric_shape(v):
    """True for a number or a (nested) list of numbers."""
    if _is_number(v):
        return True
    return isinstance(v, list) and len(v) > 0 and all(_numeric_shape(x) for x in v)


# ---------------------------------------------------------------------- parsing
def _resolve_base(base, root: Path | None) -> tuple[Scenario, str]:
    from .. import scenarios
    from .._api import resolve

    if isinstance(base, Scenario):
        return base, base.name
    if isinstance(base, dict):
        from .._config import validate_scenario

        try:
            sc = validate_scenario(base)
        except ConfigError as err:
            raise ConfigError(f"base: {err}") from None
        return sc, sc.name
    if not isinstance(base, str) or not base:
        raise ConfigError("base: must be a built-in scenario name or a scenario TOML path")
    if base not in scenarios.BUILTINS and root is not None and not Path(base).is_absolute():
        cand = root / base
        if cand.is_file():
            base = str(cand)
    if base not in scenarios.BUILTINS and not base.endswith(".toml") and not Path(base).is_file():
        raise ConfigError(f"base: '{base}' is neither a built-in scenario ({', '.join(scenarios.BUILTINS)}) "
                          "nor a scenario file")
    try:
        return resolve(base), base
    except ConfigError as err:
        raise ConfigError(f"base: {err}") from None


def _int(data, name, default, lo, hi=None):
    v = data.get(name, default)
    if not isinstance(v, int) or isinstance(v, bool) or v < lo or (hi is not None and v > hi):
        bound = f">= {lo}" if hi is None else f"from {lo} to {hi}" if hi <= 10**6 else f"from {lo} to {hi:.3g}"
        raise ConfigError(f"{name}: must be an integer {bound} (got {str(v)[:40]})")
    return v


def _parse_random(key: str, entry, base: Scenario, grid: dict) -> Random:
    where = f"random.{key}"
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: must be a table such as {{ dist = \"uniform\", low = 0.9, high = 1.1 }}")
    dist = entry.get("dist")
    if dist not in DISTS:
        raise ConfigError(f"{where}.dist: must be one of {', '.join(DISTS)} (got {dist!r})")
    names = DISTS[dist]
    extra = set(entry) - {"dist", "relative", *names}
    if extra:
        raise ConfigError(f"{where}.{sorted(extra)[0]}: unknown key for dist = \"{dist}\" "
                          f"(expected {', '.join(names)}, relative)")
    for nm in names:
        if nm not in entry:
            raise ConfigError(f"{where}.{nm}: missing (dist = \"{dist}\" needs {' and '.join(names)})")
        try:
            ok = _is_number(entry[nm]) and math.isfinite(entry[nm])
        except OverflowError:  # an integer too large for a float
            ok = False
        if not ok:
            raise ConfigError(f"{where}.{nm}: must be a finite number (got {str(entry[nm])[:40]})")
    a, b = float(entry[names[0]]), float(entry[names[1]])
    relative = entry.get("relative", False)
    if not isinstance(relative, bool):
        raise ConfigError(f"{where}.relative: must be true or false")
    if dist == "uniform" and not a < b:
        raise ConfigError(f"{where}.high: must be greater than low ({b:g} <= {a:g})")
    if dist in ("normal", "lognormal") and not b >= 0:
        raise ConfigError(f"{where}.std: must be >= 0 (got {b:g})")
    if dist == "lognormal" and not a > 0:
        raise ConfigError(f"{where}.mean: must be > 0 for a lognormal (got {a:g})")
    # the sampler's own arithmetic must stay finite: high - low for a uniform, (std/mean)^2 for a
    # lognormal (numpy raises OverflowError beyond them)
    if dist == "uniform" and not math.isfinite(b - a):
        raise ConfigError(f"{where}.high: high - low = {b:g} - {a:g} overflows a float; give a narrower range")
    if dist == "lognormal" and not math.isfinite((b / a) ** 2 if b / a < 1e154 else math.inf):
        raise ConfigError(f"{where}.std: std / mean = {b / a:.3g} is too large to sample (at most 1e154)")
    value = get_value(base.model_dump(exclude_none=True), key)
    if key in grid:
        value = grid[key][0]
    if value is None:
        raise ConfigError(f"{where}: the base scenario has no value here to sample (set it in [set] first)")
    if not _numeric_shape(value):
        raise ConfigError(f"{where}: only numeric keys can be random (base value {value!r})")
    return Random(key, dist, a, b, relative)


def load_spec(spec, *, root: Path | None = None) -> Spec:
    """Validate a spec given as a :class:`Spec`, a dict, or a path to a TOML file.

    Raises
    ------
    ConfigError
        One line naming the spec field: an unknown key, bad distribution parameters, an empty
        grid, a value the scenario schema rejects.

    Parameters
    ----------
    spec : Spec, dict, str or Path
        The specification.
    root : Path, optional
        For a dict spec, the folder a relative ``base`` path is looked up in first (a spec file uses its own folder); otherwise the current directory.
    """
    import tomllib

    if isinstance(spec, Spec):
        return spec
    if isinstance(spec, (str, Path)):
        p = Path(spec)
        if not p.is_file():
            raise ConfigError(f"spec: {p} does not exist")
        try:
            raw_bytes = p.read_bytes()
        except OSError as err:
            raise ConfigError(f"spec: cannot read {p} ({err.strerror or err})") from None
        try:
            text = raw_bytes.decode("utf-8").removeprefix("\ufeff")
        except UnicodeDecodeError as err:
            raise ConfigError(f"spec: {p} is not UTF-8 text (byte 0x{raw_bytes[err.start]:02x} at offset "
                              f"{err.start}; save it as UTF-8)") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"spec: {p} is not valid TOML ({' '.join(str(err).split())})") from None
        except RecursionError:
            raise ConfigError(f"spec: {p} nests arrays or tables too deeply") from None
        root = p.parent
    elif isinstance(spec, dict):
        data = copy.deepcopy(spec)
    else:
        raise ConfigError("spec: must be a dict, a TOML path or a slung.sweep.Spec")

    unknown = sorted(set(data) - TOP_KEYS)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown key (expected {', '.join(sorted(TOP_KEYS))})")
    if "base" not in data:
        raise ConfigError("base: missing (a built-in scenario name such as \"paper-smooth\" or a TOML path)")
    base, base_name = _resolve_base(data["base"], root)
    # the defaults are Spec's own (one place to change them)
    trials = _int(data, "trials", Spec.trials, 1)
    seed = _int(data, "seed", Spec.seed, 0, 2**64 - 1)
    part_size = _int(data, "part_size", Spec.part_size, 1, MAX_PART)
    tile = _int(data, "tile", Spec.tile, 1, MAX_TILE)
    certify = data.get("certify", False)
    if not isinstance(certify, bool):
        raise ConfigError("certify: must be true or false")

    for section in ("set", "grid", "random", "keep", "success"):
        if section in data and not isinstance(data[section], dict):
            raise ConfigError(f"{section}: must be a table")

    sets = data.get("set", {})
    for key in sets:
        check_key("set", key)
    if sets:
        base = apply(base, sets, "set")

    grid_in = data.get("grid")
    grid: dict[str, list] = {}
    if grid_in is not None:
        if not grid_in:
            raise ConfigError("grid: is empty (give at least one key with a list of values, or leave [grid] out)")
        for key, values in grid_in.items():
            check_key("grid", key)
            if not isinstance(values, list):
                raise ConfigError(f"grid.{key}: must be a list of values (got {values!r})")
            if not values:
                raise ConfigError(f"grid.{key}: is an empty list")
            for i, v in enumerate(values):
                apply(base, {key: v}, f"grid.{key}[{i}]")
            grid[key] = values
        points = math.prod(len(v) for v in grid.values())
        if points > MAX_POINTS:
            raise ConfigError(f"grid: {points:.3g} grid points, more than the {MAX_POINTS:.0e} a sweep may have "
                              f"({describe(estimate(base, points, trials))}); use fewer values")
    n_points = math.prod(len(v) for v in grid.values()) if grid else 1
    if n_points * trials > MAX_TRIALS:
        raise ConfigError(f"trials: {n_points} grid point(s) x {trials} trial(s) = {n_points * trials:.3g} trials, more "
                          f"than the {MAX_TRIALS:.0e} a sweep may run ({describe(estimate(base, n_points, trials))}); "
                          "lower trials or the grid")

    random = []
    for key, entry in data.get("random", {}).items():
        check_key("random", key)
        random.append(_parse_random(key, entry, base, grid))
    if certify and (not base.sim.log_signals or any(v is False for v in grid.get("sim.log_signals", []))):
        # a certificate is formed from the controller's logged signals, which lean rows drop
        raise ConfigError("certify: needs the controller's signals in the rows, but sim.log_signals is false "
                          "(set it true, or leave certify out)")

    keep_in = data.get("keep", {})
    extra = set(keep_in) - {"trajectories", "every"}
    if extra:
        raise ConfigError(f"keep.{sorted(extra)[0]}: unknown key (expected trajectories, every)")
    keep = keep_in.get("trajectories", "none")
    if keep not in KEEP:
        raise ConfigError(f"keep.trajectories: must be one of {', '.join(KEEP)} (got {keep!r})")
    every = _int(keep_in, "every", 10, 1, 10**8) if "every" in keep_in else 10

    succ = data.get("success", {})
    extra = set(succ) - {"metric", "threshold"}
    if extra:
        raise ConfigError(f"success.{sorted(extra)[0]}: unknown key (expected metric, threshold)")
    metric = succ.get("metric", "load_error.all.max")
    if not isinstance(metric, str) or not metric:
        raise ConfigError("success.metric: must be a metric column name such as \"load_error.all.max\"")
    if metric not in metric_names(base, certify) and not any(
            metric in metric_names(apply(base, {key: v}, f"grid.{key}"), certify)
            for key, values in grid.items() for v in values[:1] + values[-1:]):
        close = sorted(n for n in metric_names(base, certify) if n.split(".")[0] == metric.split(".")[0])[:4]
        hint = f"; e.g. {', '.join(close)}" if close else "; e.g. load_error.all.max, tension.min, thrust.peak"
        raise ConfigError(f"success.metric: {metric[:80]!r} is not a metric of this sweep's trials{hint}")
    threshold = succ.get("threshold", 0.05)
    if not _is_number(threshold) or not math.isfinite(threshold):
        raise ConfigError(f"success.threshold: must be a finite number (got {threshold!r})")

    raw = dict(data)
    raw["base"] = base.model_dump(exclude_none=True)  # resolved: a worker needs no file
    raw.pop("set", None)
    return Spec(base=base, base_name=base_name, grid=grid, random=random, trials=trials, seed=seed,
                part_size=part_size, tile=tile, keep=keep, every=every, certify=certify, success_metric=metric,
                success_threshold=float(threshold), raw=raw)
