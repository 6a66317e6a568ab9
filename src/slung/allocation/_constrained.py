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
split, flagged by ``Allocated.infeasible``; see :mod:`slung.allocation._solver`. Derivatives in F (the
controller's two ``jvp``) are the implicit derivatives at the active set.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _solver as _qp
from ._nominal import Team as _MinNormTeam
from ._nominal import min_norm
from ..plugins import Allocation

#: Sides of the inscribed polygons of the cone and thrust constraints.
SIDES = 8
E3 = np.array([0.0, 0.0, 1.0])


class QPTeam(NamedTuple):
    """What the constrained allocations know about the team (all SI, float64)."""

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


class Context(NamedTuple):
    """What the allocation needs from the controller at this period."""

    a_Ld: jax.Array  # (3,) desired load acceleration (feed-forward), m/s^2


class Allocated(NamedTuple):
    """t : (n, 3) cable forces T_id alpha_id, N; infeasible : () bool; status : () int
    (:data:`slung.allocation._solver.STATUS`); violation : () largest constraint violation (units of the row)."""

    t: jax.Array
    infeasible: jax.Array
    status: jax.Array
    violation: jax.Array


class Problem(NamedTuple):
    """The QP data (:func:`slung.allocation._solver.solve`) for x = vec(t) (3n,), and the reference split."""

    H: jax.Array
    c: jax.Array
    A: jax.Array
    b: jax.Array
    G: jax.Array
    h: jax.Array
    t_ref: jax.Array  # (n, 3)


def polygon_normals(sides: int = SIDES) -> np.ndarray:
    """(sides, 3) horizontal unit normals c_k of the inscribed regular polygon."""
    phi = 2 * np.pi * np.arange(sides) / sides
    return np.stack([np.cos(phi), np.sin(phi), np.zeros(sides)], 1)


def neighbour_pairs(x: np.ndarray, x_L: np.ndarray, reach: float) -> np.ndarray:
    """Pairs (i < j) whose initial UAV positions are closer than ``reach`` (m); all pairs if
    ``reach`` is infinite. x (n, 3), x_L (3,) -> (P, 2) int. For n = 1 there are no pairs; the
    problem then carries one always-slack dummy row so its shapes stay fixed."""
    n = x.shape[0]
    i, j = np.triu_indices(n, 1)
    if math.isfinite(reach):
        d = np.linalg.norm(x[i] - x[j], axis=1)
        i, j = i[d < reach], j[d < reach]
    return np.stack([i, j], 1).astype(np.int32)


def reference_split(F, team: QPTeam):
    """The min-norm split of F (the ``qp`` target and the separation linearisation point)."""
    return min_norm(F, _MinNormTeam(team.a, team.m_L, team.g, team.weight))


def _blockdiag(B):
    """(n, r, 3) per-agent rows -> (n r, 3 n) block-diagonal matrix."""
    n, r, _ = B.shape
    return (B[:, :, None, :] * jnp.eye(n)[:, None, :, None]).reshape(n * r, 3 * n)


def _rows(F, team: QPTeam, ctx: Context):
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
    h_agent = jnp.concatenate(
        [
            -team.T_min * one[:, None],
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
        h_sep = D - team.d_min
    return B, h_agent, gi, gj, h_sep, t_ref


def residual(F, team: QPTeam, ctx: Context, x):
    """(G x - h, h) of :func:`constraints` for x = vec(t) (3n,), computed row family by row
    family without forming G (O(n r + P) work instead of O((n r + P) n))."""
    B, h_agent, gi, gj, h_sep, _ = _rows(F, team, ctx)
    t = x.reshape(-1, 3)
    r_agent = jnp.sum(B * t[:, None, :], -1) - h_agent  # element-wise: fuses, unlike a CPU dot
    if team.pairs.shape[0] == 0:
        r_sep = -h_sep
    else:
        i, j = team.pairs[:, 0], team.pairs[:, 1]
        r_sep = jnp.sum(gi * t[i], -1) - jnp.sum(gj * t[j], -1) - h_sep
    return jnp.concatenate([r_agent.reshape(-1), r_sep]), jnp.concatenate([h_agent.reshape(-1), h_sep])


def constraints(F, team: QPTeam, ctx: Context):
    """The inequality rows G vec(t) <= h and the reference split, with the row blocks in order:
    tension low (n), tension high (n), cone (SIDES n), thrust vertical (n), thrust horizontal
    (SIDES n), separation (P, or one slack row when P = 0). Returns (G, h, t_ref, blocks)."""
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


def problem(F, team: QPTeam, ctx: Context, objective: str) -> Problem:
    """The QP of ``objective`` ("qp" or "min-thrust") for F (3,), N."""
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
    return Problem(H, c, A, F, G, h, t_ref)


def allocate(F, team: QPTeam, ctx: Context, objective: str = "qp") -> Allocated:
    """Solve the allocation QP. F (3,) N -> :class:`Allocated` with t (n, 3), N.

    Pure and ``jit``/``vmap``-able; forward-mode differentiable in F (and in the team data)
    away from active-set changes.
    """
    sol = _qp.solve_built(lambda args: problem(*args, objective)[:6], (F, team, ctx),
                          check=lambda args, x: residual(*args, x))
    t = sol.x.reshape(-1, 3)
    return Allocated(t, sol.status == _qp.INFEASIBLE, sol.status, sol.violation)


def qp(F, team: QPTeam, ctx: Context) -> Allocated:
    """``qp``: the min-norm split projected (weights w_i) onto the constraints."""
    return allocate(F, team, ctx, "qp")


def min_thrust(F, team: QPTeam, ctx: Context) -> Allocated:
    """``min-thrust``: minimise sum_i |u_i^ff|^2 under the same constraints."""
    return allocate(F, team, ctx, "min-thrust")


#: Air density (kg/m^3) and total rotor disk area of one UAV (m^2; four 0.1 m rotors) used by
#: :func:`induced_power` by default.
AIR_DENSITY = 1.225
DISK_AREA = 4 * math.pi * 0.1**2


def induced_power(f, rho: float = AIR_DENSITY, area: float = DISK_AREA):
    """Ideal induced power by momentum theory, P = f^{3/2} / sqrt(2 rho A) (W), per UAV.

    f : thrust (N), any shape; rho : air density, kg/m^3; area : total rotor disk area, m^2.
    The energy of a run is the time integral of the sum over the UAVs.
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
        out = allocate(F, team, Context(ref[2]), self.objective)
        return out.t, out.infeasible.astype(F.dtype)

    def __call__(self, F, team: QPTeam):
        return self.with_context(F, team, jnp.zeros((5, 3)))[0]


QP = ConstrainedAllocation("qp")
MIN_THRUST = ConstrainedAllocation("min-thrust")

