"""Constrained allocations: ``qp`` and ``min-thrust``, one small QP per control period.

Both split the load's virtual control F = -u_L (`virtual:load`) into cable forces
t_i = T_id alpha_id (N), with t_i pointing from UAV i to the load, subject to

* **the sum**: sum_i t_i = F exactly (an equality of the QP, restored to round-off);
* **tension bounds**: T_min <= a_i . t_i <= T_max, linear in the component along the nominal
  direction a_i. Since |t_i| >= a_i . t_i, the lower bound also holds for the magnitude
  T_id (the cable stays taut with margin T_min); the upper bound is on the component, so
  T_id may exceed T_max by the factor 1 / cos(t_i, a_i);
* **the cone**: t_i within theta_max of -e3 (every desired UAV position above the load), as
  the inscribed regular ``SIDES``-gon pyramid c_k . t_i <= tan(theta_max) cos(pi/SIDES) (-e3 . t_i),
  c_k = (cos 2 pi k/SIDES, sin 2 pi k/SIDES, 0). Inscribed, so every admissible t_i lies in the
  true circular cone;
* **thrust**: the feed-forward part of the UAV's virtual control (`control:ui` with nu_i = 0),
      u_i^ff = m_i (g e3 + a_Ld) - t_i,
  lies in the cylinder inscribed in the ball |u| <= f_max with half-angle psi_max:
  e3 . u_i^ff <= f_max cos psi_max and the horizontal part in the inscribed ``SIDES``-gon of
  radius f_max sin psi_max. So |u_i^ff| <= f_max and the feed-forward tilt is at most about
  psi_max. The feedback nu_i is not known to the allocation (it depends on the allocation's
  own output through x_id), so the applied thrust may exceed f_max by |nu_i|;
* **separation**: the desired UAV positions x_id = x_Ld - L_i alpha_id stay at least d_min apart,
  linearised as col-trans does, about the reference split t^r = the min-norm split of the same F
  (`slung.allocation.min_norm`): with alpha^r_i = t^r_i/|t^r_i|, x^r_i = -L_i alpha^r_i,
  n_ij = (x^r_i - x^r_j)/|x^r_i - x^r_j| and d alpha_i ~= (I - alpha^r_i alpha^r_i') dt_i/|t^r_i|,
      n_ij . (x_id - x_jd) ~= |x^r_i - x^r_j| - n_ij . (L_i P^r_i t_i/|t^r_i| - L_j P^r_j t_j/|t^r_j|) >= d_min.
  It is imposed for the pairs in ``team.pairs`` (chosen once from the initial geometry, see
  :func:`neighbour_pairs`). The true separation differs from the linearised one at second
  order in the change of direction; the closed-loop minimum is a reported metric.

Objectives:
* ``qp``: sum_i w_i |t_i - t_i^nom|^2, t^nom = the min-norm split (along the nominal directions,
  already summing to F). With no constraint active, ``qp`` returns exactly the min-norm split.
* ``min-thrust``: sum_i |u_i^ff|^2, the feed-forward thrust squared: the simplest convex form of
  the paper's "minimise the total energy" (hover induced power grows as f^{3/2}).

Infeasible constraints (say the team cannot lift the load within f_max) give the least-violation
split, flagged by ``QPAllocated.infeasible``; see :mod:`slung.allocation._solver`. Derivatives in F (the
controller's two ``jvp``) are the implicit derivatives at the active set.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _solver as _qp
from ._nominal import LEFT_OUT_FORCE
from ._nominal import Team as _MinNormTeam
from ._nominal import min_norm
from ..plugins import Allocation

#: Sides of the inscribed polygons of the cone and thrust constraints.
SIDES = 8
E3 = np.array([0.0, 0.0, 1.0])


class QPTeam(NamedTuple):
    """What the constrained allocations know about the team (all SI, float64).

    Attributes
    ----------
    a : jax.Array
        (n, 3) nominal cable directions, unit, UAV towards load
    m : jax.Array
        (n,) UAV masses, kg
    L : jax.Array
        (n,) cable lengths, m
    m_L : jax.Array
        () load mass, kg
    g : jax.Array
        () gravity, m/s^2
    weight : jax.Array
        () min-norm off-direction penalty of the reference split (>= 1)
    w : jax.Array
        (n,) qp objective weights (> 0)
    T_min : jax.Array
        () lower bound of a_i . t_i, N (> 0)
    T_max : jax.Array
        () upper bound of a_i . t_i, N
    theta_max : jax.Array
        () cone half-angle about the vertical, rad
    f_max : jax.Array
        () thrust limit of the feed-forward u_i^ff, N
    psi_max : jax.Array
        () half-angle of the inscribed thrust cylinder, rad
    d_min : jax.Array
        () minimum distance between desired UAV positions, m
    pairs : jax.Array
        (P, 2) int, agent pairs with a separation constraint
    live : jax.Array or None
        (n,) bool or weights in [0, 1]: the agents the allocation may use, a failed agent's weight
        falling along the fault hand-over (None: all)
    """

    a: jax.Array  # (n, 3) nominal cable directions, unit, UAV towards load
    m: jax.Array  # (n,) UAV masses, kg
    L: jax.Array  # (n,) cable lengths, m
    m_L: jax.Array  # () load mass, kg
    g: jax.Array  # () gravity, m/s^2
    weight: jax.Array  # () min-norm off-direction penalty of the reference split (>= 1)
    w: jax.Array  # (n,) qp objective weights (> 0)
    T_min: jax.Array  # () lower bound of a_i . t_i, N (> 0)
    T_max: jax.Array  # () upper bound of a_i . t_i, N
    theta_max: jax.Array  # () cone half-angle about the vertical, rad
    f_max: jax.Array  # () thrust limit of the feed-forward u_i^ff, N
    psi_max: jax.Array  # () half-angle of the inscribed thrust cylinder, rad
    d_min: jax.Array  # () minimum distance between desired UAV positions, m
    pairs: jax.Array  # (P, 2) int, agent pairs with a separation constraint
    live: jax.Array | None = None  # (n,) bool or weights in [0, 1]: agents the allocation may use (None: all)


class AllocationContext(NamedTuple):
    """What the allocation needs from the controller at this period.

    Attributes
    ----------
    a_Ld : jax.Array
        (3,) desired load acceleration (feed-forward), m/s^2
    """

    a_Ld: jax.Array  # (3,) desired load acceleration (feed-forward), m/s^2


class QPAllocated(NamedTuple):
    """What a constrained allocation returns.

    Attributes
    ----------
    t : jax.Array
        (n, 3) cable forces T_id alpha_id, N
    infeasible : jax.Array
        () bool, the constraints could not all hold (t is then the least-violation split)
    status : jax.Array
        () int, :data:`slung.allocation._solver.STATUS`
    violation : jax.Array
        () largest constraint violation (units of the row)
    """

    t: jax.Array
    infeasible: jax.Array
    status: jax.Array
    violation: jax.Array


class Problem(NamedTuple):
    """The QP data (:func:`slung.allocation._solver.solve`) for x = vec(t) (3n,), and the reference split.

    Attributes
    ----------
    H : jax.Array
        (3n,) positive diagonal of the Hessian
    c : jax.Array
        (3n,) linear cost
    A : jax.Array
        (3, 3n) equality rows: sum_i t_i = F
    b : jax.Array
        (3,) F, N
    G : jax.Array
        (P, 3n) inequality rows G x <= h (tension, cone, thrust, separation)
    h : jax.Array
        (P,) their bounds
    t_ref : jax.Array
        (n, 3) the reference (min-norm) split, N
    """

    H: jax.Array
    c: jax.Array
    A: jax.Array
    b: jax.Array
    G: jax.Array
    h: jax.Array
    t_ref: jax.Array  # (n, 3)


def polygon_normals(sides: int = SIDES) -> np.ndarray:
    """(sides, 3) horizontal unit normals c_k of the inscribed regular polygon.

    Parameters
    ----------
    sides : int
        Sides of the polygon.
    """
    phi = 2 * np.pi * np.arange(sides) / sides
    return np.stack([np.cos(phi), np.sin(phi), np.zeros(sides)], 1)


def neighbour_pairs(x: np.ndarray, x_L: np.ndarray, reach: float) -> np.ndarray:
    """Pairs (i < j) whose initial UAV positions are closer than ``reach`` (m); all pairs if
    ``reach`` is infinite. x (n, 3), x_L (3,) -> (P, 2) int. For n = 1 there are no pairs; the
    problem then carries one always-slack dummy row so its shapes stay fixed.

    Parameters
    ----------
    x : np.ndarray
        (n, 3) initial UAV positions, m.
    x_L : np.ndarray
        (3,) initial load position, m.
    reach : float
        Pairs closer than this are kept, m.
    """
    n = x.shape[0]
    i, j = np.triu_indices(n, 1)
    if math.isfinite(reach):
        d = np.linalg.norm(x[i] - x[j], axis=1)
        i, j = i[d < reach], j[d < reach]
    return np.stack([i, j], 1).astype(np.int32)


def reference_split(F, team: QPTeam):
    """The min-norm split of F (the ``qp`` target and the separation linearisation point), over
    the live agents when ``team.live`` is set.

    Parameters
    ----------
    F : jax.Array
        (3,) the total cable force to split, N.
    team : QPTeam
        The team's data and bounds (:meth:`ConstrainedAllocation.team`).
    """
    return min_norm(F, _MinNormTeam(team.a, team.m_L, team.g, team.weight, team.live))


#: Smallest live weight in the hand-over penalty (1 - w) / max(w, LIVE_FLOOR) of :func:`problem`.
LIVE_FLOOR = 1e-9


def _live(team: QPTeam):
    """The allocation weights (n,) in [0, 1] as floats, or None when every agent is live."""
    return None if team.live is None else jnp.asarray(team.live, team.a.dtype)


def _blockdiag(B):
    """(n, r, 3) per-agent rows -> (n r, 3 n) block-diagonal matrix."""
    n, r, _ = B.shape
    return (B[:, :, None, :] * jnp.eye(n)[:, None, :, None]).reshape(n * r, 3 * n)


def _rows(F, team: QPTeam, ctx: AllocationContext):
    """The inequality rows in factored form: per agent B (n, r, 3) and h_agent (n, r), row k of
    agent i being B[i, k] . t_i <= h_agent[i, k]; per separation pair gi, gj (P, 3) and h_sep,
    gi . t_i - gj . t_j <= h_sep (one always-slack row 0 <= 1 when there are no pairs); and
    the reference split."""
    n = team.a.shape[0]
    a = team.a
    ck = jnp.asarray(polygon_normals())
    cosk = math.cos(math.pi / SIDES)
    b_ff = team.m[:, None] * (team.g * E3 + ctx.a_Ld)  # (n, 3) u_i^ff = b_ff_i - t_i
    one = jnp.ones(n)

    ten_lo = -a[:, None, :]
    ten_hi = a[:, None, :]
    cone_row = ck + (jnp.tan(team.theta_max) * cosk) * E3  # c_k . t + tan cos(pi/K) t_z <= 0
    cone = jnp.broadcast_to(cone_row, (n, SIDES, 3))
    thr_v = jnp.broadcast_to(-E3, (n, 1, 3))  # e3 . (b - t) <= f cos psi
    thr_h = jnp.broadcast_to(-ck, (n, SIDES, 3))  # c_k . (b - t) <= f sin psi cos(pi/K)
    B = jnp.concatenate([ten_lo, ten_hi, cone, thr_v, thr_h], 1)
    w = _live(team)
    # an agent being left out (live weight w < 1) keeps the upper bound but its lower bound fades
    # to 0 with w, so that the hand-over penalty of :func:`problem` can take its share to the token
    lo = team.T_min * one if w is None else team.T_min * w
    h_agent = jnp.concatenate(
        [
            -lo[:, None],
            team.T_max * one[:, None],
            jnp.zeros((n, SIDES)),
            (team.f_max * jnp.cos(team.psi_max) - b_ff[:, 2])[:, None],
            team.f_max * jnp.sin(team.psi_max) * cosk - jnp.sum(b_ff[:, None, :] * ck, -1),
        ],
        1,
    )

    t_ref = reference_split(F, team)
    T_ref = jnp.linalg.norm(t_ref, axis=-1)
    al = t_ref / T_ref[:, None]
    x_r = -team.L[:, None] * al
    pairs = team.pairs
    if pairs.shape[0] == 0:
        gi = gj = jnp.zeros((1, 3))
        h_sep = jnp.ones(1)
    else:
        i, j = pairs[:, 0], pairs[:, 1]
        dx = x_r[i] - x_r[j]
        D = jnp.sqrt(jnp.sum(dx * dx, -1))
        nij = dx / D[:, None]
        # n . L P dt / |t| with P symmetric: the row is (L/|t|) P n.
        Pn = lambda k: (team.L[k] / T_ref[k])[:, None] * (nij - al[k] * jnp.sum(al[k] * nij, -1, keepdims=True))
        gi, gj = Pn(i), Pn(j)
        if w is not None:
            # a left-out agent's direction is pinned to its a_i (its force is the token along a_i):
            # its side of the row fades with its weight, so the row keeps the others away from it
            gi, gj = w[i][:, None] * gi, w[j][:, None] * gj
        h_sep = D - team.d_min
    return B, h_agent, gi, gj, h_sep, t_ref


def residual(F, team: QPTeam, ctx: AllocationContext, x):
    """(G x - h, h) of :func:`constraints` for x = vec(t) (3n,), computed row family by row
    family without forming G (O(n r + P) work instead of O((n r + P) n)).

    Parameters
    ----------
    F : jax.Array
        (3,) the total cable force to split, N.
    team : QPTeam
        The team's data and bounds (:meth:`ConstrainedAllocation.team`).
    ctx : AllocationContext
        What the controller passes each period (the feed-forward a_Ld).
    x : jax.Array
        (3n,) vec(t), the split to check.
    """
    B, h_agent, gi, gj, h_sep, _ = _rows(F, team, ctx)
    t = x.reshape(-1, 3)
    r_agent = jnp.sum(B * t[:, None, :], -1) - h_agent  # element-wise: fuses, unlike a CPU dot
    if team.pairs.shape[0] == 0:
        r_sep = -h_sep
    else:
        i, j = team.pairs[:, 0], team.pairs[:, 1]
        r_sep = jnp.sum(gi * t[i], -1) - jnp.sum(gj * t[j], -1) - h_sep
    return jnp.concatenate([r_agent.reshape(-1), r_sep]), jnp.concatenate([h_agent.reshape(-1), h_sep])


def constraints(F, team: QPTeam, ctx: AllocationContext):
    """The inequality rows G vec(t) <= h and the reference split, with the row blocks in order:
    tension low (n), tension high (n), cone (SIDES n), thrust vertical (n), thrust horizontal
    (SIDES n), separation (P, or one slack row when P = 0). Returns (G, h, t_ref, blocks).

    Parameters
    ----------
    F : jax.Array
        (3,) the total cable force to split, N.
    team : QPTeam
        The team's data and bounds (:meth:`ConstrainedAllocation.team`).
    ctx : AllocationContext
        What the controller passes each period (the feed-forward a_Ld).
    """
    n = team.a.shape[0]
    B, h_agent, gi, gj, h_sep, t_ref = _rows(F, team, ctx)
    G_agent = _blockdiag(B)
    if team.pairs.shape[0] == 0:
        G_sep = jnp.zeros((1, 3 * n))
    else:
        i, j = team.pairs[:, 0], team.pairs[:, 1]
        oh = lambda k: jax.nn.one_hot(k, n, dtype=F.dtype)
        G_sep = (oh(i)[:, :, None] * gi[:, None, :] - oh(j)[:, :, None] * gj[:, None, :]).reshape(-1, 3 * n)
    G = jnp.concatenate([G_agent, G_sep])
    h = jnp.concatenate([h_agent.reshape(-1), h_sep])
    r = 2 + 2 * SIDES + 1
    names = ("tension_low", "tension_high", "cone", "thrust_vertical", "thrust_horizontal")
    sizes = (1, 1, SIDES, 1, SIDES)
    starts = np.cumsum((0,) + sizes)
    blocks = {nm: (int(s), int(s + z), r) for nm, s, z in zip(names, starts, sizes)}
    return G, h, t_ref, blocks


def problem(F, team: QPTeam, ctx: AllocationContext, objective: str) -> Problem:
    """The QP of ``objective`` ("qp" or "min-thrust") for F (3,), N.

    Parameters
    ----------
    F : jax.Array
        (3,) the total cable force to split, N.
    team : QPTeam
        The team's data and bounds (:meth:`ConstrainedAllocation.team`).
    ctx : AllocationContext
        What the controller passes each period (the feed-forward a_Ld).
    objective : str
        ``"qp"`` (closest to the min-norm split) or ``"min-thrust"``.
    """
    n = team.a.shape[0]
    G, h, t_ref, _ = constraints(F, team, ctx)
    A = jnp.tile(jnp.eye(3), (1, n))
    if objective == "qp":
        H = jnp.repeat(2.0 * team.w, 3)
        c = -(H * t_ref.reshape(-1))
    elif objective == "min-thrust":
        b_ff = team.m[:, None] * (team.g * E3 + ctx.a_Ld)
        H = jnp.full(3 * n, 2.0)
        c = -2.0 * b_ff.reshape(-1)
    else:
        raise ValueError(f"objective: unknown {objective!r}")
    w = _live(team)
    if w is not None:
        # hand-over: rho_i |t_i - tok a_i|^2 with rho_i = (1 - w_i) / w_i, 0 for a live agent and
        # growing without bound as w_i -> 0, so its share falls continuously to the token
        # LEFT_OUT_FORCE along a_i (the force min-norm and paper give a left-out agent)
        rho = jnp.repeat((1.0 - w) / jnp.maximum(w, LIVE_FLOOR), 3)
        H = H + 2.0 * rho
        c = c - 2.0 * rho * (LEFT_OUT_FORCE * team.a).reshape(-1)
    return Problem(H, c, A, F, G, h, t_ref)


def allocate(F, team: QPTeam, ctx: AllocationContext, objective: str = "qp") -> QPAllocated:
    """Solve the allocation QP. F (3,) N -> :class:`QPAllocated` with t (n, 3), N.

    Pure and ``jit``/``vmap``-able; forward-mode differentiable in F (and in the team data)
    away from active-set changes.

    Parameters
    ----------
    F : jax.Array
        (3,) the total cable force to split, N.
    team : QPTeam
        The team's data and bounds (:meth:`ConstrainedAllocation.team`).
    ctx : AllocationContext
        What the controller passes each period (the feed-forward a_Ld).
    objective : str
        ``"qp"`` (closest to the min-norm split) or ``"min-thrust"``.
    """
    sol = _qp.solve_built(lambda args: problem(*args, objective)[:6], (F, team, ctx),
                          check=lambda args, x: residual(*args, x))
    t = sol.x.reshape(-1, 3)
    return QPAllocated(t, sol.status == _qp.INFEASIBLE, sol.status, sol.violation)


def _build(objective):
    return lambda args: problem(*args, objective)[:6]


def _check(args, x):
    return residual(*args, x)


def working_sets(F, team: QPTeam, ctx: AllocationContext, objective: str = "qp") -> _qp.WorkingSets:
    """The active sets :func:`allocate` chooses for F, with no derivatives (see
    :func:`slung.allocation._solver.working_sets`); :func:`allocate_at` holds them fixed.

    Parameters
    ----------
    F : jax.Array
        (3,) the total cable force to split, N.
    team : QPTeam
        The team's data and bounds (:meth:`ConstrainedAllocation.team`).
    ctx : AllocationContext
        What the controller passes each period (the feed-forward a_Ld).
    objective : str
        ``"qp"`` (closest to the min-norm split) or ``"min-thrust"``.
    """
    return _qp.working_sets(_build(objective), (F, team, ctx), check=_check)


def allocate_at(F, team: QPTeam, ctx: AllocationContext, objective: str, sets: _qp.WorkingSets) -> QPAllocated:
    """:func:`allocate` with the active sets ``sets`` held fixed: the same split at the point
    they were found for, and the implicit derivatives there (of any order, with no loop).

    Parameters
    ----------
    F : jax.Array
        (3,) the total cable force to split, N.
    team : QPTeam
        The team's data and bounds (:meth:`ConstrainedAllocation.team`).
    ctx : AllocationContext
        What the controller passes each period (the feed-forward a_Ld).
    objective : str
        ``"qp"`` (closest to the min-norm split) or ``"min-thrust"``.
    sets : WorkingSets
        The choices of :func:`working_sets` at the point to differentiate about.
    """
    sol = _qp.solve_at(_build(objective), (F, team, ctx), sets, check=_check)
    t = sol.x.reshape(-1, 3)
    return QPAllocated(t, sol.status == _qp.INFEASIBLE, sol.status, sol.violation)


def qp(F, team: QPTeam, ctx: AllocationContext) -> QPAllocated:
    """``qp``: the min-norm split projected (weights w_i) onto the constraints.

    Parameters
    ----------
    F : jax.Array
        (3,) the total cable force to split, N.
    team : QPTeam
        The team's data and bounds (:meth:`ConstrainedAllocation.team`).
    ctx : AllocationContext
        What the controller passes each period (the feed-forward a_Ld).
    """
    return allocate(F, team, ctx, "qp")


def min_thrust(F, team: QPTeam, ctx: AllocationContext) -> QPAllocated:
    """``min-thrust``: minimise sum_i |u_i^ff|^2 under the same constraints.

    Parameters
    ----------
    F : jax.Array
        (3,) the total cable force to split, N.
    team : QPTeam
        The team's data and bounds (:meth:`ConstrainedAllocation.team`).
    ctx : AllocationContext
        What the controller passes each period (the feed-forward a_Ld).
    """
    return allocate(F, team, ctx, "min-thrust")


#: Air density (kg/m^3) and total rotor disk area of one UAV (m^2; four 0.1 m rotors) used by
#: :func:`induced_power` by default.
AIR_DENSITY = 1.225
DISK_AREA = 4 * math.pi * 0.1**2


def induced_power(f, rho: float = AIR_DENSITY, area: float = DISK_AREA):
    """Ideal induced power by momentum theory, P = f^{3/2} / sqrt(2 rho A) (W), per UAV.

    f : thrust (N), any shape; rho : air density, kg/m^3; area : total rotor disk area, m^2.
    The energy of a run is the time integral of the sum over the UAVs.

    Parameters
    ----------
    f : array_like
        Thrust, N, any shape.
    rho : float
        Air density, kg/m^3.
    area : float
        Total rotor disk area, m^2.
    """
    f = np.maximum(np.asarray(f, float), 0.0)
    return f**1.5 / math.sqrt(2 * rho * area)


class ConstrainedAllocation(Allocation):
    """The ``qp`` or ``min-thrust`` allocation as a plug-in of the hierarchical controller.

    Besides ``allocate(F, team) -> t`` (the registry's plain contract, with a_Ld = 0) it has the
    two hooks the controller looks for:

    * ``team(scenario, plant, base) -> QPTeam``: host side, once per run, from the scenario's
      ``allocation`` table (see :class:`slung.Scenario`): tension_min/max, cone_deg, thrust_max,
      thrust_tilt_deg, separation and separation_reach;
    * ``with_context(F, team, ref) -> (t, infeasible)``: ``ref`` (5, 3) is x_Ld and its
      derivatives, so the thrust rows use the feed-forward a_Ld = ref[2]; ``infeasible`` is 1.0
      when the least-violation split was returned (logged as ``alloc_infeasible``).

    Parameters
    ----------
    objective : str
        ``"qp"`` (closest to the min-norm split) or ``"min-thrust"``.
    """

    def __init__(self, objective: str):
        self.objective = objective

    def __repr__(self):
        return f"ConstrainedAllocation({self.objective!r})"

    def team(self, sc, plant, base) -> QPTeam:
        al = sc.allocation
        n = sc.team.n
        x = np.asarray(sc.team.position, float)
        x_L = np.asarray(sc.load.position, float)
        reach = al.separation_reach
        if reach is None:
            reach = math.inf if n <= 20 else 4 * al.separation
        f = lambda v: jnp.asarray(v, float)
        return QPTeam(base.a, plant.m, plant.L, plant.m_L, plant.g, base.weight, jnp.ones(n), f(al.tension_min),
                      f(al.tension_max), f(math.radians(al.cone_deg)), f(al.thrust_max),
                      f(math.radians(al.thrust_tilt_deg)), f(al.separation),
                      jnp.asarray(neighbour_pairs(x, x_L, reach)))

    def with_context(self, F, team: QPTeam, ref):
        if team.a.shape[0] == 1:  # one cable: t = F is the only split
            return F[None, :], jnp.zeros(())
        out = allocate(F, team, AllocationContext(ref[2]), self.objective)
        return out.t, out.infeasible.astype(F.dtype)

    def __call__(self, F, team: QPTeam):
        return self.with_context(F, team, jnp.zeros((5, 3)))[0]

    def freeze(self, F, team: QPTeam, ref):
        """The split with the active sets chosen once at ``(F, ref)`` (:func:`working_sets`) and
        held fixed, so that each derivative of it is the polish's, with no active-set loop."""
        if team.a.shape[0] == 1:
            return lambda F_, ref_: F_[None, :]
        sets = working_sets(F, team, AllocationContext(ref[2]), self.objective)
        return lambda F_, ref_: allocate_at(F_, team, AllocationContext(ref_[2]), self.objective, sets).t

    def start(self, sc):
        """The scenario the run starts from (the simulator's hook, called once per run).

        ``min-thrust`` starts from its own hover formation (:func:`hover_formation`) when the given
        formation is not it: the UAVs then sit where the allocation's hover split puts them, and
        the nominal directions are those whose min-norm split lies along the new cables (the
        separation rows' linearisation point), so the run starts in equilibrium instead of
        pulling every desired position towards the centre at the first step (the ring of 12,
        built for min-norm, would see its desired positions move 1.28 m inward). ``qp`` returns
        the min-norm split at hover whenever that is feasible, so a formation built for min-norm
        is already its own and is kept as given. The load's position and the UAVs' velocities,
        attitudes and rates are kept; a formation within 1e-9 m of the hover formation is kept
        bit for bit."""
        if self.objective != "min-thrust" or sc.team.n == 1:
            return sc
        x, a = hover_formation(sc)
        if np.max(np.abs(x - np.asarray(sc.team.position, float))) <= 1e-9:
            return sc
        return sc.updated(**{"team.position": x.tolist(), "allocation.directions": a.tolist()})


def _host_qp(prob: Problem, x0: np.ndarray) -> np.ndarray:
    """Solve (:mod:`slung._qp`'s) QP on the host (a one-off problem at set-up, where compiling the
    in-loop solver would cost more than the solve): SciPy's SLSQP finds the active set, then the
    KKT system of the equalities and the active rows gives the point to round-off (kept when it
    is feasible, else SLSQP's own point). Raises when neither is feasible to 1e-8."""
    from scipy.optimize import minimize

    H, c, A, b, G, h = (np.asarray(v, float) for v in prob[:6])
    res = minimize(lambda x: 0.5 * x @ (H * x) + c @ x, x0, jac=lambda x: H * x + c, method="SLSQP",
                   constraints=[{"type": "eq", "fun": lambda x: A @ x - b, "jac": lambda x: A},
                                {"type": "ineq", "fun": lambda x: h - G @ x, "jac": lambda x: -G}],
                   options={"ftol": 1e-10, "maxiter": 200})
    scale = 1 + np.abs(h)
    viol = lambda x: max(np.max(np.abs(A @ x - b)), np.max((G @ x - h) / scale, initial=0.0))
    act = (h - G @ res.x) / scale < 1e-7
    C, d = np.vstack([A, G[act]]), np.concatenate([b, h[act]])
    Hi = 1.0 / H
    lam = np.linalg.lstsq((C * Hi) @ C.T, -(C * Hi) @ c - d, rcond=1e-13)[0]
    x = Hi * (-c - C.T @ lam)
    if viol(x) <= 1e-10:
        return x
    if viol(res.x) > 1e-8:
        from ..errors import ConfigError

        raise ConfigError(f"allocation.method: the hover split of min-thrust has no solution ({res.message})")
    return res.x


def hover_formation(sc) -> tuple[np.ndarray, np.ndarray]:
    """The min-thrust allocation's own hover formation of scenario ``sc``: (UAV positions (n, 3),
    m; nominal directions (n, 3), unit).

    At hover (load at rest, F = -m_L g e3, a_Ld = 0) the formation X (UAVs relative to the load)
    is a fixed point of X -> -L_i t_i/|t_i|, t = min-thrust split of F with the separation rows
    linearised about X itself. Each iteration solves the hover QP of :func:`problem` on the host
    and moves the nominal directions so that the min-norm split (the linearisation point) lies
    along the new cables (:func:`slung.scenarios.ring_directions`'s closed form, checked; where
    the formation is not made of evenly spaced circles the cables' own directions are used).
    At the fixed point every linearised separation row is exact, so the hover formation keeps
    ``allocation.separation`` between desired positions. Iterates until X moves by at most
    HOVER_TOL m; a formation that does not settle in HOVER_ITER iterations is refused."""
    import json

    al = sc.allocation
    key = json.dumps([sc.team.position, sc.team.mass, sc.team.cable_length, sc.load.mass, sc.load.position,
                      sc.sim.gravity, al.model_dump(mode="json")], default=str)
    x, a = _hover_formation(key)
    return x.copy(), a.copy()


def _directions_along(X: np.ndarray, weight: float, F: np.ndarray) -> np.ndarray:
    """Nominal directions whose min-norm split of F lies along the cables X (n, 3) (UAV -> load is -X)."""
    from .. import scenarios

    alpha = -X / np.linalg.norm(X, axis=1, keepdims=True)
    try:
        a = scenarios.ring_directions(X.shape[0], weight, positions=X)
    except Exception:  # noqa: BLE001 - a tilt min-norm cannot reach: use the cables themselves
        return alpha
    t = np.asarray(min_norm(jnp.asarray(F), _MinNormTeam(jnp.asarray(a), 0.0, 0.0, jnp.asarray(weight))))
    ok = np.max(np.abs(t / np.linalg.norm(t, axis=1, keepdims=True) - alpha)) < 1e-9
    return a if ok else alpha


import functools  # noqa: E402

#: Convergence of :func:`hover_formation`: largest move of a UAV between iterations, m; iterations.
HOVER_TOL = 1e-10
HOVER_ITER = 60


@functools.lru_cache(maxsize=1)
def _hover_problem():
    """The hover QP of min-thrust, compiled (its rows are many small operations: traced once)."""
    return jax.jit(lambda F, team: problem(F, team, AllocationContext(jnp.zeros(3)), "min-thrust"))


@functools.lru_cache(maxsize=16)
def _hover_formation(key: str):
    import json

    pos, mass, length, m_L, x_L, g, al = json.loads(key)
    n = len(pos)
    x_L = np.asarray(x_L, float)
    X = np.asarray(pos, float) - x_L
    L = np.asarray(length, float) if isinstance(length, list) else np.full(n, float(length))
    m = np.asarray(mass, float) if isinstance(mass, list) else np.full(n, float(mass))
    F = np.array([0.0, 0.0, -float(m_L) * float(g)])
    w = float(al["weight"])
    reach = al.get("separation_reach")
    reach = (math.inf if n <= 20 else 4 * al["separation"]) if reach is None else reach
    pairs = neighbour_pairs(X, np.zeros(3), reach)
    f = lambda v: np.asarray(v, float)
    build = _hover_problem()
    a = np.asarray(al["directions"], float) if al.get("directions") else -X / np.linalg.norm(X, axis=1, keepdims=True)
    x_prev = None
    for _ in range(HOVER_ITER):
        team = QPTeam(f(a), f(m), f(L), f(m_L), f(g), f(w), np.ones(n), f(al["tension_min"]), f(al["tension_max"]),
                      f(math.radians(al["cone_deg"])), f(al["thrust_max"]), f(math.radians(al["thrust_tilt_deg"])),
                      f(al["separation"]), pairs)
        prob = build(f(F), team)
        t = _host_qp(prob, np.asarray(prob.t_ref).reshape(-1)).reshape(n, 3)
        X = -L[:, None] * t / np.linalg.norm(t, axis=1, keepdims=True)
        a = _directions_along(X, w, F)
        if x_prev is not None and np.max(np.abs(X - x_prev)) <= HOVER_TOL:
            return x_L + X, a
        x_prev = X
    from ..errors import ConfigError

    raise ConfigError("team.position: the min-thrust hover formation did not settle (start from it by hand)")


QP = ConstrainedAllocation("qp")
MIN_THRUST = ConstrainedAllocation("min-thrust")

