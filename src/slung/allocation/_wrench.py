"""The wrench allocation of a rigid-body load: min-norm through the grasp matrix, and the QP
with tension bounds, cone and separation (``allocation.method = "qp"`` under the pose law).

The cables must put the wrench W = (F, M_w) on the load (force and moment about its centre of
mass, world frame). With f_i the force of cable i on the load and rho_i = R_L r_i its lever arm,

    G f = W,   G = [I_3 ... I_3; hat(rho_1) ... hat(rho_n)]   (6 x 3n, the grasp matrix).

**Min-norm** (:func:`wrench_allocation`): the nearest point to a nominal spread f0 in the sum
of squares weighted by 1 / w_i, f = f0 + D G' (G D G')^-1 (W - G f0), D = diag(w); one 6 x 6
solve.

**QP** (:func:`wrench_qp`): in the cable forces t_i = -f_i = T_id alpha_id (UAV towards the
load, the variables of the point-mass ``qp``, :mod:`._constrained`),

    minimise   sum_i |t_i - t_i^mn|^2 / w_i          (t^mn = -f, the min-norm wrench split)
    subject to sum_i t_i = -F,  sum_i rho_i x t_i = -M_w                    (G t = -W)
               T_min w_i <= a_i . t_i <= T_max                              (tension)
               c_k . t_i <= tan(theta_max) cos(pi/K) (-e3 . t_i)            (cone, K-gon)
               u_i^ff = m_i (g e3 + a_Ld) - t_i in the thrust cylinder       (thrust)
               n_ij . (x_id - x_jd) >= d_min                                (separation)

the objective of the point-mass ``qp`` (its 1 / w_i is that QP's hand-over penalty in the form
the min-norm wrench split uses). The per-cable rows (tension, cone, thrust) are the point-mass
QP's own (:func:`slung.allocation._constrained._rows`, with the nominal directions a_i turned
with the load); the thrust rows take the load's desired acceleration for the UAV's, as there.
The separation rows change: a UAV hangs from its attachment point, x_id = x_Ld + rho_i -
L_i alpha_id, so they are linearised about the min-norm split with the lever arms in,

    x^r_i = rho_i - L_i alpha^r_i,   n_ij = (x^r_i - x^r_j) / D_ij,
    (L_i / T^r_i) P^r_i n_ij . t_i - (L_j / T^r_j) P^r_j n_ij . t_j <= D_ij - d_min,

P^r_i = I - alpha^r_i alpha^r_i' (as col-trans does for the point mass). With no inequality
active the QP's solution is the min-norm split itself (it satisfies the equalities and is the
objective's minimiser). The solver is :mod:`._solver` (a dual active-set method and a KKT
polish whose forward-mode derivatives are the implicit ones at the active set).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..dynamics._rigid import solve_spd
from . import _solver as _qp
from ._constrained import LIVE_FLOOR, AllocationContext, QPTeam, _rows

#: Smallest reference tension of the separation rows' linearisation (a left-out cable has none), N.
T_FLOOR = 1e-9


def hat(v):
    """(..., 3) -> (..., 3, 3): hat(v) w = v x w."""
    z = jnp.zeros_like(v[..., 0])
    return jnp.stack([jnp.stack([z, -v[..., 2], v[..., 1]], -1), jnp.stack([v[..., 2], z, -v[..., 0]], -1),
                      jnp.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def wrench_allocation(F, M_w, rho, f0, w=None):
    """Cable forces on the load f (n, 3), world, N, with sum f_i = F and sum rho_i x f_i = M_w,
    nearest to ``f0`` (n, 3) in the sum of squares weighted by 1 / w_i (one 6 x 6 solve through
    G D G', D = diag(w)): f = f0 + D G' (G D G')^-1 (W - G f0). A cable with w_i = 0 keeps
    f_i = f0_i (give it f0_i = 0 to leave it out).

    Parameters
    ----------
    F : jax.Array
        (3,) force on the load, world, N.
    M_w : jax.Array
        (3,) moment about its centre of mass, world frame, N m.
    rho : jax.Array
        (n, 3) lever arms R_L r_i, m.
    f0 : jax.Array
        (n, 3) nominal forces, N.
    w : jax.Array, optional
        (n,) weights in [0, 1] (default 1: the plain min-norm deviation).
    """
    H = hat(rho)  # (n, 3, 3)
    w = jnp.ones(rho.shape[0]) if w is None else w
    # G D G' = [[sum w I, -sum w H], [sum w H, -sum w H H]]
    sH = jnp.sum(w[:, None, None] * H, 0)
    GG = jnp.block([[jnp.sum(w) * jnp.eye(3), -sH], [sH, -jnp.einsum("n,nij,njk->ik", w, H, H)]])
    W = jnp.concatenate([F, M_w])
    r = W - jnp.concatenate([jnp.sum(f0, 0), jnp.sum(jnp.cross(rho, f0), 0)])
    y = solve_spd(GG, r)
    # G' y: for cable i, y_F + hat(rho_i)' y_M = y_F - rho_i x y_M
    return f0 + w[:, None] * (y[:3] - jnp.cross(rho, y[3:]))


class WrenchArgs(NamedTuple):
    """One wrench QP's data (a pytree; :func:`wrench_problem` builds the QP from it).

    Attributes
    ----------
    F : jax.Array
        (3,) force the cables put on the load, world, N
    M_w : jax.Array
        (3,) moment they put on it about its centre of mass, world frame, N m
    rho : jax.Array
        (n, 3) lever arms R_L r_i, m
    f0 : jax.Array
        (n, 3) nominal forces on the load of the min-norm split, N
    team : QPTeam
        bounds, masses, lengths and separation pairs; ``a`` the nominal directions (UAV towards
        the load, turned with it) and ``live`` the allocation's weights w_i (None: all 1)
    a_Ld : jax.Array
        (3,) desired load acceleration (the thrust rows' feed-forward), m/s^2
    """

    F: jax.Array
    M_w: jax.Array
    rho: jax.Array
    f0: jax.Array
    team: QPTeam
    a_Ld: jax.Array


class WrenchAllocated(NamedTuple):
    """What :func:`wrench_qp` returns.

    Attributes
    ----------
    t : jax.Array
        (n, 3) cable forces T_id alpha_id (UAV towards the load), N
    t_min_norm : jax.Array
        (n, 3) the min-norm wrench split the objective is centred on, N
    infeasible : jax.Array
        () bool, the inequalities could not all hold (t is the least-violation split)
    status : jax.Array
        () int, :data:`slung.allocation._solver.STATUS`
    violation : jax.Array
        () largest inequality violation (units of the row)
    """

    t: jax.Array
    t_min_norm: jax.Array
    infeasible: jax.Array
    status: jax.Array
    violation: jax.Array


def _weights(args: WrenchArgs):
    n = args.rho.shape[0]
    return jnp.ones(n) if args.team.live is None else jnp.asarray(args.team.live, args.rho.dtype)


def grasp_rows(rho):
    """The equality rows A (6, 3n) of G t: [I_3 ... I_3; hat(rho_1) ... hat(rho_n)].

    Parameters
    ----------
    rho : jax.Array
        (n, 3) lever arms R_L r_i, m.
    """
    n = rho.shape[0]
    top = jnp.tile(jnp.eye(3), (1, n))
    bottom = jnp.transpose(hat(rho), (1, 0, 2)).reshape(3, 3 * n)
    return jnp.concatenate([top, bottom])


def separation_rows(t_ref, rho, team: QPTeam, w):
    """Rows (P, 3n) and bounds (P,) of the linearised separation of the desired UAV positions
    x_id = x_Ld + rho_i - L_i alpha_id about the split ``t_ref`` (see the module docstring); one
    always-slack row 0 <= 1 when there are no pairs. A left-out cable's side fades with w_i.

    Parameters
    ----------
    t_ref : jax.Array
        (n, 3) the linearisation point (the min-norm split), N.
    rho : jax.Array
        (n, 3) lever arms, m.
    team : QPTeam
        ``L``, ``d_min``, ``pairs`` and the nominal directions ``a``.
    w : jax.Array
        (n,) the allocation's weights.
    """
    n = rho.shape[0]
    if team.pairs.shape[0] == 0:
        return jnp.zeros((1, 3 * n)), jnp.ones(1)
    T = jnp.linalg.norm(t_ref, axis=-1)
    big = T > T_FLOOR
    al = jnp.where(big[:, None], t_ref / jnp.where(big, T, 1.0)[:, None], team.a)
    T = jnp.maximum(T, T_FLOOR)
    x_r = rho - team.L[:, None] * al
    i, j = team.pairs[:, 0], team.pairs[:, 1]
    dx = x_r[i] - x_r[j]
    D = jnp.sqrt(jnp.sum(dx * dx, -1))
    nij = dx / D[:, None]
    Pn = lambda k: (w[k] * team.L[k] / T[k])[:, None] * (nij - al[k] * jnp.sum(al[k] * nij, -1, keepdims=True))
    gi, gj = Pn(i), Pn(j)
    oh = lambda k: jax.nn.one_hot(k, n, dtype=rho.dtype)
    G = (oh(i)[:, :, None] * gi[:, None, :] - oh(j)[:, :, None] * gj[:, None, :]).reshape(-1, 3 * n)
    return G, D - team.d_min


def wrench_problem(args: WrenchArgs):
    """The QP data (H, c, A, b, G, h) of :mod:`slung.allocation._solver` for x = vec(t) (3n,),
    and the min-norm split t^mn (n, 3).

    Parameters
    ----------
    args : WrenchArgs
        The wrench, lever arms, nominal spread and team data.
    """
    F, M_w, rho, f0, team, a_Ld = args
    n = rho.shape[0]
    w = _weights(args)
    t_mn = -wrench_allocation(F, M_w, rho, f0, w)
    H = jnp.repeat(2.0 / jnp.maximum(w, LIVE_FLOOR), 3)
    c = -H * t_mn.reshape(-1)
    A = grasp_rows(rho)
    b = -jnp.concatenate([F, M_w])
    B, h_agent, _, _, _, _ = _rows(-F, team, AllocationContext(a_Ld))
    G_agent = (B[:, :, None, :] * jnp.eye(n)[:, None, :, None]).reshape(n * B.shape[1], 3 * n)
    G_sep, h_sep = separation_rows(t_mn, rho, team, w)
    G = jnp.concatenate([G_agent, G_sep])
    h = jnp.concatenate([h_agent.reshape(-1), h_sep])
    return (H, c, A, b, G, h), t_mn


def _build(args):
    return wrench_problem(args)[0]


def _result(sol, args):
    t_mn = wrench_problem(args)[1]
    return WrenchAllocated(sol.x.reshape(-1, 3), t_mn, sol.status == _qp.INFEASIBLE, sol.status, sol.violation)


def wrench_qp(args: WrenchArgs) -> WrenchAllocated:
    """Solve the wrench QP (see the module docstring). Pure and ``jit``/``vmap``-able.

    Parameters
    ----------
    args : WrenchArgs
        The wrench, lever arms, nominal spread and team data.
    """
    return _result(_qp.solve_built(_build, args), args)


def wrench_sets(args: WrenchArgs) -> _qp.WorkingSets:
    """The active sets :func:`wrench_qp` chooses for ``args``, with no derivatives
    (:func:`slung.allocation._solver.working_sets`); :func:`wrench_qp_at` holds them fixed.

    Parameters
    ----------
    args : WrenchArgs
        The wrench, lever arms, nominal spread and team data.
    """
    return _qp.working_sets(_build, args)


def wrench_qp_at(args: WrenchArgs, sets: _qp.WorkingSets) -> WrenchAllocated:
    """:func:`wrench_qp` with the active sets ``sets`` held fixed: the same split where they
    were found, and its implicit derivatives there, of any order, with no loop.

    Parameters
    ----------
    args : WrenchArgs
        The wrench, lever arms, nominal spread and team data.
    sets : WorkingSets
        From :func:`wrench_sets`.
    """
    return _result(_qp.solve_at(_build, args, sets), args)
