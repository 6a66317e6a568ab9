"""Running trials: groups that share one compiled program, parts, and where they run.

Trials whose scenarios give the same array shapes and the same static choices (team size,
allocation method, cable model, control period, the real-world effects switched on: what the
compiled program depends on, as the simulator compares it) share one compiled program:
:func:`program_key` names that program, and a process compiles each program once (a Dask
worker keeps its programs between tasks).
"""

from __future__ import annotations

import json
import math
import os
from collections import OrderedDict

import jax
import numpy as np

from .._config import Scenario
from ._sampling import SampledTrial, trial
from ._spec import Spec
from ._columns import TIMING, flatten  # noqa: F401  (flatten: the trial table's columns)

STATUSES = ("ok", "diverged", "lcp_failed", "event_limit", "invalid")


# ---------------------------------------------------------------------- programs
def _stable(x) -> str:
    """A text for a static part that is the same for equal parts in one process: an object
    without its own ``repr`` (whose default repr is its address) is named by its type and its
    ``key`` (or hash), which its equality is defined by."""
    if isinstance(x, tuple):
        return "(" + ", ".join(_stable(v) for v in x) + ")"
    if type(x).__repr__ is object.__repr__:
        k = getattr(x, "key", None)
        return f"{type(x).__qualname__}{k!r}" if k is not None else f"{type(x).__qualname__}#{hash(x)}"
    return repr(x)


_DTYPES: dict = {}  # dtype -> its name (str(dtype) is slow, and a trial has about 33 leaves)


def _dtype(x) -> str:
    d = getattr(x, "dtype", None)
    d = np.asarray(x).dtype if d is None else d
    name = _DTYPES.get(d)
    return _DTYPES.setdefault(d, str(d)) if name is None else name


_KEYS: dict = {}  # (tree structure, shapes, static parts) -> program key text


def _key_static(sc: Scenario):
    """(:func:`program_key`, the simulator's static parts, the build) from one build of the scenario.

    The key is read off the build alone: its static parts (what the compiled program depends on
    beyond array shapes, :attr:`slung.Built.static`, which the simulator itself compares) and the
    structure, shapes and dtypes of its per-trial trees. A scenario's other strings and switches
    (its name, what to plot) change no program and split no group. The text is made once per
    distinct key in a process (made per trial with the scenario's skeleton in it, it was a large
    part of a short trial's host time).
    """
    from ..sim import build

    b = build(sc)
    leaves, treedef = jax.tree_util.tree_flatten((b.plant, b.control, b.state0, b.memory0))
    shapes = tuple((tuple(np.shape(x)), _dtype(x)) for x in leaves)
    static = b.static
    try:
        memo = (treedef, shapes, static)
        key = _KEYS.get(memo)
    except TypeError:  # a static part that cannot be hashed: the text is made each time
        memo, key = None, None
    if key is None:
        key = json.dumps([str(treedef), shapes, _stable(static)], default=str)
        if memo is not None:
            if len(_KEYS) >= 1024:  # bounded: a static part hashed by identity would make one a trial
                _KEYS.clear()
            _KEYS[memo] = key
    return key, static, b


def program_key(sc: Scenario) -> str:
    """A string equal for two scenarios exactly when they can share one compiled program.

    Trials that differ only in data (masses, gains, a non-zero wind's value) give the same key;
    a value that switches a model on or off (a zero against a non-zero wind), or a change in a
    shape or a static choice (team size, allocation method), gives another.

    Parameters
    ----------
    sc : Scenario
        The scenario.
    """
    return _key_static(sc)[0]


# (program key, static parts) -> compiled Runner, per process; the least recently used beyond
# _RUNNER_CACHE are dropped, so a long-lived worker that runs many sweeps does not keep every
# program it ever compiled (each holds its machine code: memory, and hundreds of memory mappings)
_PROGRAMS: "OrderedDict[str, list]" = OrderedDict()
_RUNNER_CACHE = 16


def _static(sc: Scenario):
    """The simulator's static parts of a scenario (compared by equality, as the runner does)."""
    return _key_static(sc)[1]


def _runner(key: str, sc: Scenario, static=None):
    """A compiled Runner for this program, one per process and (key, static parts)."""
    from ..sim import Runner

    static = _static(sc) if static is None else static
    for k, st, r in _PROGRAMS.get(key, []):
        if st == static:
            _PROGRAMS.move_to_end(key)
            return r
    r = Runner(sc)
    _PROGRAMS.setdefault(key, []).append((key, static, r))
    _PROGRAMS.move_to_end(key)
    while sum(len(v) for v in _PROGRAMS.values()) > _RUNNER_CACHE and len(_PROGRAMS) > 1:
        _PROGRAMS.popitem(last=False)
    return r


def _groups(scenarios: list[Scenario], builts: list | None = None) -> list[tuple[str, object, list[int]]]:
    """(program key, static parts, member positions) of each program, in order of first member.

    ``builts``, when given (an empty list), receives each scenario's build, in order."""
    groups: list[tuple[str, object, list[int]]] = []
    for i, sc in enumerate(scenarios):
        key, static, b = _key_static(sc)
        if builts is not None:
            builts.append(b)
        for g in groups:
            if g[0] == key and g[1] == static:  # the simulator's own test, by equality
                g[2].append(i)
                break
        else:
            groups.append((key, static, [i]))
    return groups


def program_groups(scenarios: list[Scenario]) -> list[list[int]]:
    """The positions of ``scenarios`` that run in one compiled program, one list per program.

    Trials differing only in data (masses, gains, a non-zero wind's value) share a program;
    a key that changes a shape or a static choice (team size, allocation method, the wind
    model on or off) puts trials in separate programs.
    """
    return [idx for _, _, idx in _groups(scenarios)]


def tiles(ks: list[int], tile: int) -> list[list[int | None]]:
    """Place trials (by index k) in ``tile``-wide lanes: trial k always in lane k mod tile.

    Returns the tiles as lists of positions into ``ks`` (None: an idle lane). A trial's lane and
    the program's width depend on k and the spec only, never on the batch size or the worker:
    XLA's batched code gives a lane the same bits only at the same width and lane position.
    """
    buckets: dict[int, list[int]] = {}
    for pos, k in enumerate(ks):
        buckets.setdefault(k % tile, []).append(pos)
    depth = max((len(v) for v in buckets.values()), default=0)
    return [[buckets[j][d] if j in buckets and d < len(buckets[j]) else None for j in range(tile)]
            for d in range(depth)]


def _run_many(runner, scs: list[Scenario], ks: list[int], tile: int, rows: bool, threads: int,
              builts: list | None = None, shared_reference: bool = False) -> list:
    """Results of ``scs`` (one program): ``tile``-wide vmap-ed calls, ``threads`` at a time.

    ``tile = 1`` is the unbatched program of :func:`slung.simulate` (the same bits). ``builts``
    are the scenarios' builds when already made; ``shared_reference``: every trial follows the
    same reference (see :meth:`slung.Runner.run_batch`).
    """
    if tile == 1:
        return [runner.run(scenario=sc, keep_rows=rows) for sc in scs]
    out: list = [None] * len(scs)

    def one(lanes):
        first = next(p for p in lanes if p is not None)
        pos = [first if p is None else p for p in lanes]
        res = runner.run_batch([scs[p] for p in pos], keep_rows=rows,
                               built=None if builts is None else [builts[p] for p in pos],
                               shared_reference=shared_reference)
        for p, r in zip(lanes, res):
            if p is not None:
                out[p] = r

    work = tiles(ks, tile)
    if not work:
        return out
    if not runner.batch_compiled(tile, rows, shared_reference):
        one(work[0])  # compiles the program (once per process), alone
        work = work[1:]
    if threads > 1 and len(work) > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(min(threads, len(work))) as pool:
            list(pool.map(one, work))  # XLA releases the GIL while it runs
    else:
        for lanes in work:
            one(lanes)
    return out


# ---------------------------------------------------------------------- metrics as columns


def _certify_columns(res) -> dict:
    """The certified load-error bound of one run, with the run's own disturbance bounds."""
    from ..certify import certify_scenario

    try:
        cert = certify_scenario(res.scenario, res.disturbance_bounds())
    except Exception as err:  # a certificate that cannot be formed is data, not a crash
        return {"cert.status": f"error: {type(err).__name__}", "cert.load_bound": None, "cert.size": None}
    ok = cert.status == "optimal" and cert.bounds is not None
    return {
        "cert.status": cert.status,
        # |x_e| <= the norm of the per-axis bounds, m
        "cert.load_bound": float(np.linalg.norm(cert.bounds.load_position)) if ok else None,
        "cert.size": float(cert.size) if ok else None,
    }


def run_group(scenarios: list[Scenario], *, ks: list[int] | None = None, tile: int = 1, threads: int = 1,
              certify: bool = False, rows_for=None, every: int = 1, shared_reference: bool = False) -> list[dict]:
    """Run scenarios, one compiled program per shape group, ``tile`` trials per vmap-ed call.

    Parameters
    ----------
    scenarios : list of Scenario
    ks : list of int, optional
        Each scenario's trial index, which fixes its lane (default 0, 1, 2, ...).
    tile : int
        Lanes per compiled call; 1 runs each trial in the unbatched program of ``slung.simulate``.
    threads : int
        Calls in flight at once (a sweep uses one more than the cores, so that host work overlaps).
    certify : bool
        Add ``cert.status``, ``cert.load_bound`` (m) and ``cert.size`` from :mod:`slung.certify`
        with each run's own disturbance bounds (after ``sim.settle_time``); needs the rows.
    rows_for : callable(dict) -> bool, optional
        Given a trial's dict, whether to keep its trajectory; kept ones come back under
        ``"_trajectory"`` (a pandas DataFrame, every ``every``-th logged row). A trial that ran
        without rows is run again alone for them (same inputs, the unbatched program).
    shared_reference : bool
        Every scenario follows the same reference (a ValueError when not): a tile computes it
        once a step instead of once a lane. A sweep sets it when no ``reference.*`` key varies,
        so that a trial's bits never depend on the trials batched with it.

    Returns
    -------
    list of dict
        ``status``, ``t_fail`` (s, None when ok) and the flattened run metrics, in order.
    """
    ks = list(range(len(scenarios))) if ks is None else list(ks)
    out: list[dict | None] = [None] * len(scenarios)
    builts: list = []
    for key, static, idx in _groups(scenarios, builts):
        runner = _runner(key, scenarios[idx[0]], static)
        results = _run_many(runner, [scenarios[i] for i in idx], [ks[i] for i in idx], tile, certify, threads,
                            [builts[i] for i in idx], shared_reference)
        for i, res in zip(idx, results):
            d = {"status": res.status, "t_fail": res.t_fail, **flatten(res.metrics)}
            if certify:
                d.update(_certify_columns(res) if res.status == "ok" else
                         {"cert.status": "not run", "cert.load_bound": None, "cert.size": None})
            if rows_for is not None and rows_for(d):
                if getattr(res, "log", None) is None:
                    res = runner.run(scenario=scenarios[i])
                d["_trajectory"] = res.to_pandas().iloc[::every].reset_index(drop=True)
            out[i] = d
    return out  # type: ignore[return-value]


# ---------------------------------------------------------------------- parts
def success(spec: Spec, d: dict) -> bool:
    """Status ok and the success metric below the threshold."""
    v = d.get(spec.success_metric)
    return d.get("status") == "ok" and v is not None and math.isfinite(v) and v < spec.success_threshold


def run_parts(spec: Spec, parts: list[int], threads: int = 1) -> list:
    """Run the trials of ``parts`` together; one ``(p, table, trajectories)`` per part.

    ``table`` is a pandas DataFrame (one row per trial), ``trajectories`` a dict trial -> DataFrame.
    Pure in (spec, parts): a part gives the same table wherever, whenever and with whatever
    other parts it runs.
    """
    import pandas as pd

    points = spec.points
    base = spec.base.model_dump(exclude_none=True)  # once, not once a trial
    trials: list[SampledTrial] = [trial(spec, k, points, base) for p in parts for k in spec.part_range(p)]
    runnable = [t for t in trials if t.scenario is not None]
    rows_for = None
    if spec.keep == "all":
        rows_for = lambda d: True  # noqa: E731
    elif spec.keep == "failed":
        rows_for = lambda d: not success(spec, d)  # noqa: E731
    results = run_group([t.scenario for t in runnable], ks=[t.k for t in runnable], tile=spec.tile,
                        threads=threads, certify=spec.certify, rows_for=rows_for, every=spec.every,
                        shared_reference=not varies_reference(spec))
    by_k = {t.k: r for t, r in zip(runnable, results)}
    out = []
    for p in parts:
        records, trajectories = [], {}
        for t in trials:
            if spec.part_range(p).start <= t.k < spec.part_range(p).stop:
                rec = {"trial": t.k, "point": t.point, **t.params}
                r = by_k.get(t.k)
                if r is None:
                    rec.update({"status": "invalid", "t_fail": None, "error": t.error})
                else:
                    r = dict(r)
                    traj = r.pop("_trajectory", None)
                    if traj is not None:
                        trajectories[t.k] = traj
                    rec.update({"status": r.pop("status"), "t_fail": r.pop("t_fail"), "error": None, **r})
                records.append(rec)
        out.append((p, _typed(pd.DataFrame.from_records(records)), trajectories))
    return out


def varies_reference(spec: Spec) -> bool:
    """Whether the spec's grid or random keys change the reference trajectory (a key under
    ``reference``, the only section it is built from); when none does, every trial's tile shares
    one reference (a rule of the spec, not of the trials at hand: a trial's bits never depend on
    its batch)."""
    keys = list(spec.grid) + [r.key for r in spec.random]
    return any(k == "reference" or k.startswith("reference.") for k in keys)


def run_part(spec: Spec, p: int, threads: int = 1):
    """Part ``p`` alone: ``(table, trajectories)`` (see :func:`run_parts`).

    Parameters
    ----------
    spec : Spec
        A validated sweep specification (:func:`load_spec`).
    p : int
        Part index (trials ``p * part_size`` onwards).
    threads : int
        Calls in flight at once.
    """
    _, df, traj = run_parts(spec, [p], threads)[0]
    return df, traj


def _typed(df):
    """Fixed column types: ints for indices, strings for status, float64 for every metric."""
    import pandas as pd

    df["trial"] = df["trial"].astype("int64")
    df["point"] = df["point"].astype("int64")
    df["status"] = df["status"].astype(str)
    df["error"] = df["error"].astype(object).where(df["error"].notna(), None)
    df["t_fail"] = pd.to_numeric(df["t_fail"], errors="coerce").astype("float64")
    first_metric = list(df.columns).index("error") + 1
    for c in df.columns[first_metric:]:
        if c == "cert.status":
            df[c] = df[c].astype(object)
            continue
        df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64")
    return df


def local_threads() -> int:
    """Calls in flight in one process: one more than the cores, so that a call's host work
    (packing, results) overlaps the other calls' programs (32-lane tiles, B = 1024: 4.9e5
    system-steps/s with 3 threads against 4.5e5 with 2 on 2 cores, ``bench_sweep.py --threads``)."""
    return (os.cpu_count() or 1) + 1


def default_batch(spec: Spec) -> int:
    """Trials in flight at once when not given: two tiles per core (enough to keep every core
    busy; more would only lose more work to a kill), within a quarter of the free memory (rows
    are held on the host only for certificates)."""
    steps = int(round(spec.base.sim.duration / spec.base.sim.control_dt))
    n = spec.base.team.n
    per_trial = (steps * (60 * n + 40) * 8 * 2) if spec.certify else (64 << 10) * n  # B per lane
    try:
        free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        free = 2 << 30
    b = int(max(1, min(2 * spec.tile * (os.cpu_count() or 1), free // 4 // max(per_trial, 1))))
    return max(spec.tile, b // spec.tile * spec.tile)
