"""The numeric data of a team: masses, cable lengths and PID gains, validated.

A :class:`TeamModel` holds exactly what enters the closed-loop error dynamics
`model:errorfullstate`: the load mass and gains, and each agent's mass, cable length and
gains. Agents with identical data form one *type*; every reduction in this package works
per type, so a team of identical agents costs the same as a team of one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ._errors import CertifyError

AXES = ("x", "y", "z")


def _scalar(name: str, v: Any, *, positive: bool = True) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise CertifyError(f"{name}: must be a number (got {v!r})") from None
    if not np.isfinite(x):
        raise CertifyError(f"{name}: must be finite (got {x})")
    if positive and not x > 0:
        raise CertifyError(f"{name}: must be positive (got {x:g})")
    return x


def _first_bad(mask: np.ndarray) -> str:
    """``"[i, j]"`` of the first True entry ("" for a scalar)."""
    if mask.ndim == 0:
        return ""
    idx = np.argwhere(mask)[0]
    return "[" + ", ".join(str(int(i)) for i in idx) + "]"


def _array(name: str, v: Any, shape: tuple[int, ...], *, positive: bool = False) -> np.ndarray:
    """A float array broadcast (without copying) to ``shape``, checked finite (and positive).

    The checks run on the given array before broadcasting, so a scalar or a shared row
    costs O(1) whatever the team size.
    """
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise CertifyError(f"{name}: must be numeric") from None
    try:
        out = np.broadcast_to(a, shape)
    except ValueError:
        want = " or ".join(str(s) for s in dict.fromkeys([shape[-1:], shape]))
        raise CertifyError(f"{name}: has shape {a.shape}, expected {want}") from None
    bad = ~np.isfinite(a)
    if bad.any():
        raise CertifyError(f"{name}{_first_bad(bad)}: must be finite (got {a[bad].ravel()[0]})")
    if positive:
        bad = ~(a > 0)
        if bad.any():
            raise CertifyError(f"{name}{_first_bad(bad)}: must be positive")
    return out


def _pid(name: str, k: Any) -> tuple[Any, Any, Any]:
    """(kp, kd, ki) from a sequence, a mapping or an object with ``kp``, ``kd``, ``ki``."""
    if isinstance(k, dict):
        try:
            return k["kp"], k["kd"], k["ki"]
        except KeyError as err:
            raise CertifyError(f"{name}: missing key {err.args[0]!r} (need kp, kd, ki)") from None
    if all(hasattr(k, a) for a in ("kp", "kd", "ki")):
        return k.kp, k.kd, k.ki
    try:
        kp, kd, ki = k
    except (TypeError, ValueError):
        raise CertifyError(f"{name}: must be (kp, kd, ki) or a mapping with keys kp, kd, ki") from None
    return kp, kd, ki


@dataclass(frozen=True, eq=False)
class Types:
    """Distinct agents ("types") and how many agents share each.

    Attributes
    ----------
    m, L : ndarray, shape (T,)
        Mass (kg) and cable length (m) of each type.
    kp, kd, ki : ndarray, shape (T, 3)
        Per-axis gains of each type (N/m, N s/m, N/(m s)).
    count : ndarray, shape (T,)
        Number of agents of each type (sums to n).
    index : ndarray of int, shape (n,), or None
        Type of each agent; ``None`` when T == 1 (all agents identical).
    first : ndarray of int, shape (T,)
        Lowest agent index (0-based) of each type.
    """

    m: np.ndarray
    L: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray
    count: np.ndarray
    index: np.ndarray | None
    first: np.ndarray

    @property
    def T(self) -> int:
        return int(self.m.shape[0])


@dataclass(frozen=True, eq=False)
class TeamModel:
    """A load and n agents, as they enter `model:errorfullstate`.

    Attributes
    ----------
    m_L : float
        Load mass, kg.
    kpL, kdL, kiL : ndarray, shape (3,)
        Load PID gains per axis (N/m, N s/m, N/(m s)), the diagonals of k_pL, k_dL, k_iL.
    m, L : ndarray, shape (n,)
        Agent masses (kg) and cable lengths (m).
    kp, kd, ki : ndarray, shape (n, 3)
        Agent PID gains per agent and axis, the diagonals of k_pi, k_di, k_ii.

    Arrays may be read-only broadcast views (a team of a million identical agents stores
    one row).
    """

    m_L: float
    kpL: np.ndarray
    kdL: np.ndarray
    kiL: np.ndarray
    m: np.ndarray
    L: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray

    @property
    def n(self) -> int:
        """Number of agents."""
        return int(self.m.shape[0])

    @cached_property
    def types(self) -> Types:
        """The distinct agents and their multiplicities (see :class:`Types`)."""
        n = self.n
        rows = (self.m[:, None], self.L[:, None], self.kp, self.kd, self.ki)
        if all(r.strides[0] == 0 or np.all(r == r[0]) for r in rows):  # stride 0: a broadcast row
            one = lambda a: np.ascontiguousarray(a[:1])  # noqa: E731
            return Types(one(self.m), one(self.L), one(self.kp), one(self.kd), one(self.ki),
                         np.array([n]), None, np.array([0]))
        table = np.concatenate([np.asarray(r, float) for r in rows], axis=1)
        uniq, first, index, count = np.unique(table, axis=0, return_index=True, return_inverse=True,
                                              return_counts=True)
        order = np.argsort(first)  # types in order of first appearance
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        uniq, first, count = uniq[order], first[order], count[order]
        index = rank[np.ravel(index)]
        return Types(uniq[:, 0].copy(), uniq[:, 1].copy(), uniq[:, 2:5].copy(), uniq[:, 5:8].copy(),
                     uniq[:, 8:11].copy(), count, index, first)

    def agent_type(self) -> np.ndarray:
        """Type index of every agent, shape (n,) (materialised; O(n))."""
        t = self.types
        return np.zeros(self.n, dtype=int) if t.index is None else t.index


def make_team(m_L, kL, m, L, kU, n: int | None = None) -> TeamModel:
    """Validate the numeric inputs of :func:`slung.certify.certify` into a :class:`TeamModel`.

    Parameters
    ----------
    m_L : float
        Load mass, kg.
    kL : (kpL, kdL, kiL), mapping or object with ``kp``, ``kd``, ``ki``
        Load gains, each shape (3,).
    m, L : array_like, shape (n,) or scalar
        Agent masses (kg) and cable lengths (m). Scalars need ``n``.
    kU : (kp, kd, ki), mapping or object with ``kp``, ``kd``, ``ki``
        Agent gains, each shape (3,) (shared) or (n, 3).
    n : int, optional
        Number of agents; inferred from ``m`` or ``L`` when they are arrays.
    """
    m_L = _scalar("m_L", m_L)
    kpL, kdL, kiL = (_array(f"kL.{k}", v, (3,)) for k, v in zip(("kp", "kd", "ki"), _pid("kL", kL)))
    kp, kd, ki = _pid("kU", kU)
    if n is None:
        for v in (m, L):
            a = np.asarray(v)
            if a.ndim == 1:
                n = a.shape[0]
                break
        else:
            for v in (kp, kd, ki):
                a = np.asarray(v)
                if a.ndim == 2:
                    n = a.shape[0]
                    break
            else:
                raise CertifyError("n: cannot infer the number of agents; pass m as an array or give n")
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise CertifyError(f"n: must be a positive integer (got {n!r})")
    n = int(n)
    m_ = _array("m", m, (n,), positive=True)
    L_ = _array("L", L, (n,), positive=True)
    kp_, kd_, ki_ = (_array(f"kU.{k}", v, (n, 3)) for k, v in zip(("kp", "kd", "ki"), (kp, kd, ki)))
    return TeamModel(m_L, kpL, kdL, kiL, m_, L_, kp_, kd_, ki_)


@dataclass(frozen=True, eq=False)
class Disturbance:
    """Bounds of Assumptions 1-3, per agent.

    Attributes
    ----------
    c1, c2, c3 : ndarray, shape (n,)
        c1i >= |zeta_i|^2 (N^2), c2i >= |ddalpha_id|^2 (1/s^4), c3i >= |zeta_Li|^2 (N^2).
    total : float
        sum_i (c1i + c2i + c3i); beta = eps * total (`OP-Load`).
    """

    c1: np.ndarray
    c2: np.ndarray
    c3: np.ndarray
    total: float


def make_bounds(c1, c2, c3, n: int) -> Disturbance:
    """Validate the bounds c1, c2, c3 (each scalar or shape (n,), finite and >= 0)."""
    out = []
    for name, c in (("c1", c1), ("c2", c2), ("c3", c3)):
        try:
            a = np.asarray(c, dtype=float)
        except (TypeError, ValueError):
            raise CertifyError(f"{name}: must be numeric") from None
        if a.ndim == 0:
            v = float(a)
            if not (np.isfinite(v) and v >= 0):
                raise CertifyError(f"{name}: must be finite and non-negative (got {v})")
            out.append((np.broadcast_to(a, (n,)), v * n))
            continue
        if a.shape != (n,):
            raise CertifyError(f"{name}: has shape {a.shape}, expected () or ({n},)")
        bad = ~(np.isfinite(a) & (a >= 0))
        if bad.any():
            i = int(np.argmax(bad))
            raise CertifyError(f"{name}[{i}]: must be finite and non-negative (got {a[i]})")
        out.append((a, float(np.sum(a))))
    return Disturbance(out[0][0], out[1][0], out[2][0], out[0][1] + out[1][1] + out[2][1])


def team_from_scenario(scenario) -> TeamModel:
    """The :class:`TeamModel` of a :class:`slung.Scenario`.

    Reads ``scenario.load.mass``, ``scenario.team.mass``, ``scenario.team.cable_length``,
    ``scenario.gains.load.kp/kd/ki`` and ``scenario.gains.uav.kp/kd/ki`` (one 3-vector
    shared by all agents, or one per agent), of the named gain set the scenario flies with
    (``gains.set``; see :mod:`slung.control._gains`).
    """
    from .._config import per_agent
    from ..control._gains import resolve

    n = scenario.team.n
    g = resolve(scenario).gains
    kU = tuple(per_agent(getattr(g.uav, k), n) for k in ("kp", "kd", "ki"))
    kL = tuple(np.asarray(getattr(g.load, k), float) for k in ("kp", "kd", "ki"))
    m, L = (_shared(getattr(scenario.team, k)) for k in ("mass", "cable_length"))
    kU = tuple(_shared(k) for k in kU)
    return make_team(scenario.load.mass, kL, m, L, kU, n=n)


def _shared(v):
    """One row when every agent has the same value, else the (n, ...) array: a team of identical
    agents then takes the O(1) path of :func:`make_team` instead of grouping n equal rows."""
    a = np.asarray(v, float)
    if a.ndim >= 1 and a.shape[0] > 1 and np.all(a == a[0]):
        return a[0]
    return a
