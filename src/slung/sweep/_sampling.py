"""Trial k of a spec: its grid point, its sampled parameters and its scenario.

Every random number of trial k comes from ``numpy.random.SeedSequence(seed, spawn_key=(k, ...))``
(the same stream as ``SeedSequence(seed).spawn(k + 1)[k]``), so a trial's parameters do not
depend on the batch size, the number of workers or the order in which trials run.
Stream ``(k, 0)`` draws the [random] parameters in spec order, element by element; stream
``(k, 1)`` gives ``sim.seed`` (the simulation's own noise) when the scenario has that field.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._config import ConfigError, Scenario, updated_dump
from ._spec import Random, Spec, get_value


class SampledTrial(NamedTuple):
    """One trial, ready to run.

    ``scenario`` is None when the sampled values are rejected by the scenario schema; the
    trial is then recorded with status ``invalid`` and ``error`` says why.

    Attributes
    ----------
    k : int
        trial index
    point : int
        grid point index (k // trials)
    params : dict
        column name -> value (scalars; list values one column per element)
    scenario : Scenario | None
        the trial's scenario, or None when the schema rejected the sampled values
    error : str | None
        the schema's message for a rejected trial, else None
    """

    k: int
    point: int
    params: dict  # column name -> value (scalars; list values one column per element)
    scenario: Scenario | None
    error: str | None


def _columns(key: str, value) -> dict:
    """A value as flat columns: ``key`` for a scalar, ``key[i]`` (``key[i][j]``) for lists."""
    if isinstance(value, list):
        out = {}
        for i, v in enumerate(value):
            out.update(_columns(f"{key}[{i}]", v))
        return out
    return {key: value}


def draw(r: Random, base_value, rng: np.random.Generator):
    """Sample ``r`` with the shape of ``base_value`` (a number or a nested list of numbers)."""
    base = np.asarray(base_value, dtype=float)
    size = base.shape
    if r.dist == "uniform":
        x = rng.uniform(r.a, r.b, size)
    elif r.dist == "normal":
        x = rng.normal(r.a, r.b, size)
    else:  # lognormal with the given mean and std of the variable itself
        s2 = math.log1p((r.b / r.a) ** 2)
        x = rng.lognormal(math.log(r.a) - s2 / 2, math.sqrt(s2), size)
    x = base * x if r.relative else x
    return x.tolist() if size else float(x)


def sim_seed_field() -> bool:
    from .._config import Sim

    return "seed" in Sim.model_fields


def trial(spec: Spec, k: int, points: list[dict] | None = None, base: dict | None = None) -> SampledTrial:
    """Trial ``k`` (0 <= k < spec.n_trials) of ``spec``.

    ``points`` (``spec.points``) and ``base`` (``spec.base.model_dump(exclude_none=True)``), when
    given, spare recomputing them for every trial; ``base`` is not modified.
    """
    points = spec.points if points is None else points
    p = spec.point_of(k)
    changes = dict(points[p])
    params: dict = {}
    for key, v in changes.items():
        params.update(_columns(key, v))
    if spec.random:
        rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(k, 0)))
        data = base
        for r in spec.random:
            if r.key in changes:
                base_value = changes[r.key]
            else:
                data = spec.base.model_dump(exclude_none=True) if data is None else data
                base_value = get_value(data, r.key)
            v = draw(r, base_value, rng)
            changes[r.key] = v
            params.update(_columns(r.key, v))
    if sim_seed_field():
        s = int(np.random.SeedSequence(spec.seed, spawn_key=(k, 1)).generate_state(1, np.uint32)[0])
        changes["sim.seed"] = s
        params["sim.seed"] = s
    if not changes:
        return SampledTrial(k, p, params, spec.base, None)
    try:
        sc = spec.base.updated(**changes) if base is None else updated_dump(base, changes)
        return SampledTrial(k, p, params, sc, None)
    except ConfigError as err:
        return SampledTrial(k, p, params, None, str(err))
