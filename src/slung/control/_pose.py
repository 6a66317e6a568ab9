"""A pose controller for a rigid-body load (``controller.law = "pose"``), in the hierarchical
structure of :mod:`._hierarchical`:

1. the load's position law as today (:func:`slung.control.load_law`, PID): the force u_L the
   cables must put on the load;
2. an attitude PD law on SO(3) for the load (Lee's eq. 16 with the load's full inertia tensor)
   tracking R_d(t) = Rz(psi_d(t)), a yaw profile (``load.pose``): the body moment M;
3. a **wrench allocation**: the cable forces f_i on the load (world) that give the wrench
   (u_L, R_L M) through the grasp matrix
       G = [I_3 ... I_3; hat(rho_1) ... hat(rho_n)],   rho_i = R_L r_i,
   as the min-norm deviation from a nominal spread f0 (each cable along its initial direction
   in the load's body frame, turned with the load, carrying an equal share of the vertical force):
       f = f0 + G' (G G')^-1 (W - G f0),
   one 6 x 6 solve, O(n); the desired cable forces are t_d = -f (T_id alpha_id, UAV towards load);
4. the UAV position law as today (:func:`slung.control.uav_law`), with each UAV's reference the
   desired attachment point p_id = x_Ld + R_d r_i and its time derivatives, so
   x_id = p_id - L_i alpha_id;
5. the UAV attitude law as today (``gains.attitude.law``).

Simplifications, stated: the allocation's time derivatives (which feed the UAV law's
alpha_id rates) are taken through u_L's design-model derivatives and a load turning at the
desired yaw rate (the lever arms, nominal directions and moment turn with Rz(psi_d)); the
moment's own rate is left out; the desired attitude is a yaw profile only (a level load), and
the moment law has no integral action.

With every attachment at the centre the grasp matrix loses its moment rows: this controller
needs attachment points that span the load (use ``controller.law = "paper"`` for a centred one).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._quaternion import rotmat
from ..dynamics import Inputs
from ..allocation._solver import INFEASIBLE
from ..allocation._wrench import WrenchArgs, wrench_allocation, wrench_qp_at, wrench_sets
from ..plugins import AttitudeLaw, Controller, adapt
from ._hierarchical import (ControlOut, ControlParams, Memory, load_law, paper_params, thrust_and_attitude, uav_law,
                            zero_memory)
from ._so3 import attitude_errors

E3 = np.array([0.0, 0.0, 1.0])


class PoseParams(NamedTuple):
    """Per-run data of the pose controller (a pytree).

    Attributes
    ----------
    team : slung.allocation.Team
        the allocation's team data; its ``live`` weights (set by a detected fault) take a cable
        out of the wrench allocation
    base : ControlParams
        the hierarchical controller's parameters (gains, masses, lengths, control period)
    J_L : jax.Array
        (3, 3) load inertia the controller assumes, body frame, kg m^2
    r : jax.Array
        (n, 3) attachment points, body frame, m
    a0 : jax.Array
        (n, 3) nominal cable directions, UAV towards attachment point (unit), in the load's body
        frame (the nominal spread turns with the load)
    k_R : jax.Array
        (3,) attitude gain, 1/s^2 (times the inertia's diagonal)
    k_W : jax.Array
        (3,) rate gain, 1/s (times the inertia's diagonal)
    yaw : jax.Array
        (3,) the yaw profile: [turn angle rad, start s, duration s]
    qp : slung.allocation.QPTeam or None
        the wrench QP's bounds and separation pairs (``allocation.method = "qp"``), else None
        (the min-norm wrench split)
    """

    team: Any
    base: ControlParams
    J_L: Any
    r: Any
    a0: Any
    k_R: Any
    k_W: Any
    yaw: Any
    qp: Any = None


class PoseSignals(NamedTuple):
    """The pose controller's own signals (``ControlOut.extra``).

    Attributes
    ----------
    q_Ld : jax.Array
        (4,) desired load attitude, body to world
    M_d : jax.Array
        (3,) desired moment on the load, body frame, N m
    e_R : jax.Array
        (3,) load attitude error vector (Lee's e_R)
    load_att_error : jax.Array
        () load attitude error angle, deg
    u_d : jax.Array
        (n, 3) UAV virtual controls, N
    alloc_infeasible : Any
        () 1.0 when a live cable's desired tension is not positive: the wrench (pose) needs a
        cable to push, which no cable can
    """

    q_Ld: Any
    M_d: Any
    e_R: Any
    load_att_error: Any
    u_d: Any
    alloc_infeasible: Any = 0.0


def yaw_profile(t, yaw):
    """psi_d(t): 0 before ``start``, ``angle`` after ``start + duration``, a C^2 quintic
    (minimum-jerk) blend between.

    Parameters
    ----------
    t : float or jax.Array
        Time, s.
    yaw : jax.Array
        (3,) [angle rad, start s, duration s].
    """
    angle, start, dur = yaw[0], yaw[1], yaw[2]
    s = jnp.clip((t - start) / dur, 0.0, 1.0)
    return angle * s**3 * (10 - 15 * s + 6 * s**2)


def _rz(psi):
    c, s = jnp.cos(psi), jnp.sin(psi)
    z, o = jnp.zeros_like(psi), jnp.ones_like(psi)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def _derivs(f, t, order: int):
    """[f(t), f'(t), ..., f^(order)(t)] by nested forward-mode derivatives."""
    out = [f]
    for _ in range(order):
        g = out[-1]
        out.append(lambda tt, g=g: jax.jvp(g, (tt,), (jnp.ones_like(tt),))[1])
    return [h(t) for h in out]


@dataclasses.dataclass(frozen=True)
class Pose(Controller):
    """The pose controller (see the module docstring); needs ``load.kind = "rigid"``.

    Parameters
    ----------
    attitude : callable, optional
        The UAVs' attitude law; default ``gains.attitude.law``.
    alpha_rate_term : bool
        Keep the -k_d L_i dalpha_id term of the UAV law (``gains.uav.alpha_rate_term``).
    feedforward : str
        The UAV law's acceleration feed-forward (``gains.uav.feedforward``, see
        :func:`slung.control.uav_law`).
    wrench : str
        ``"min-norm"`` (the wrench split through the grasp matrix) or ``"qp"`` (the wrench QP
        with tension, cone, thrust and separation rows, :func:`slung.allocation.wrench_qp`),
        from ``allocation.method``: ``qp`` selects the QP, ``paper`` and ``min-norm`` the min-norm
        split, and ``min-thrust`` is refused.
    """

    attitude: Any = None
    alpha_rate_term: bool = True
    feedforward: str = "load"
    wrench: str = "min-norm"

    def specialise(self, sc, allocate=None, attitude=None) -> "Pose":
        from ..allocation import ConstrainedAllocation
        from ..errors import ConfigError
        from ._gains import resolve

        wrench = self.wrench
        if isinstance(allocate, ConstrainedAllocation):
            if allocate.objective != "qp":
                raise ConfigError(f'allocation.method: the pose controller splits its wrench by "qp" or min-norm '
                                  f'("paper", "min-norm"), not "{allocate.objective}"')
            wrench = "qp"
        return dataclasses.replace(self, attitude=adapt(self.attitude or attitude, AttitudeLaw, "attitude"),
                                   alpha_rate_term=bool(resolve(sc).gains.uav.alpha_rate_term),
                                   feedforward=resolve(sc).gains.uav.feedforward, wrench=wrench)

    def init(self, sc, plant):
        from ..errors import ConfigError

        if sc.load.kind != "rigid":
            raise ConfigError('controller.law: "pose" flies a rigid-body load (load.kind = "rigid")')
        r = sc.load.attachment_points(sc.team.n)
        if np.linalg.matrix_rank(np.cross(r[:, None, :], np.eye(3)[None]).reshape(-1, 3), tol=1e-9) < 3:
            raise ConfigError('load.attachments: the pose controller needs attachment points that span the load '
                              '(not all on one line through the centre)')
        base = paper_params(sc, plant)
        ends = np.asarray(sc.load.position, float) + r @ sc.load.rotation().T
        a0 = ends - np.asarray(sc.team.position, float)
        a0 = a0 / np.linalg.norm(a0, axis=1, keepdims=True) @ sc.load.rotation()  # in the load's body frame
        pose = sc.load.pose_gains()
        f = lambda v: np.asarray(v, dtype=float)  # noqa: E731
        qp = None
        if self.wrench == "qp":
            from ..allocation import QP

            qp = QP.team(sc, plant, base.team)
        p = PoseParams(base.team, base, f(sc.load.inertia), f(r), f(a0), f(pose.k_R), f(pose.k_W),
                       f([np.radians(pose.yaw), pose.yaw_start, pose.yaw_duration]), qp)
        return p, zero_memory(sc.team.n)

    def __call__(self, t, s, ref, pp: PoseParams, mem: Memory, accel=None):
        p = pp.base
        n = p.m.shape[0]
        ld = load_law(ref, s, p, mem)
        # the desired attitude and its rates (a yaw profile)
        psi, dpsi, ddpsi = _derivs(lambda tt: yaw_profile(tt, pp.yaw), jnp.asarray(t, float), 2)
        R_d = _rz(psi)
        W_d, dW_d = dpsi * E3, ddpsi * E3
        R = rotmat(s.q_L)
        e_R, e_W = attitude_errors(R, s.w_L, R_d, W_d)
        Jd = jnp.diag(pp.J_L)
        RtRd = R.T @ R_d
        M = (-pp.k_R * Jd * e_R - pp.k_W * Jd * e_W + jnp.cross(s.w_L, pp.J_L @ s.w_L)
             - pp.J_L @ (jnp.cross(s.w_L, RtRd @ W_d) - RtRd @ dW_d))
        rho = pp.r @ R.T
        M_w = R @ M
        a_w = pp.a0 @ R.T  # the nominal directions, turned with the load
        live = jnp.ones(n) if pp.team.live is None else jnp.asarray(pp.team.live, float)

        t = jnp.asarray(t, float)

        def turned(F, tau):
            Rt = _rz(yaw_profile(tau, pp.yaw) - psi)
            Fb = jnp.sum(Rt * F[:, None], axis=0)  # Rt' F
            f0 = -a_w * live[:, None] * (F[2] / jnp.sum(-a_w[:, 2] * live))  # live cables share F_z
            return Rt, Fb, f0

        def split(F, tau):
            # the design model turns the load with the desired rate, R(tau) = Rz(psi_d(tau) - psi_d(t)) R;
            # the allocation is equivariant under rotations, so it is solved in the load's turned frame
            # (F turned back by Rz' there), where G D G' is the same at every tau: its factorisation is
            # not differentiated
            Rt, Fb, f0 = turned(F, tau)
            f = wrench_allocation(Fb, M_w, rho, f0, live)
            return -jnp.sum(f[:, None, :] * Rt[None, :, :], axis=-1)  # t_d = T_id alpha_id = -Rt f_i

        qp_bad = jnp.zeros(())
        if pp.qp is not None:
            # the wrench QP in the same turned frame (its rows turn with the load about the vertical;
            # the cone's polygon and the thrust rows' a_Ld are taken in that frame), its active sets
            # chosen once at (u_L, t) and held fixed, so the two jvp are the polish's implicit derivatives
            qteam = pp.qp._replace(a=a_w, live=live)

            def qp_args(F, tau):
                Rt, Fb, f0 = turned(F, tau)
                aL = jnp.sum(Rt * ref[2][:, None], axis=0)
                return Rt, WrenchArgs(Fb, M_w, rho, f0, qteam, aL)

            sets = wrench_sets(qp_args(ld.u_L, t)[1])
            qp_bad = (sets.status == INFEASIBLE).astype(float)  # the least-violation split

            def split(F, tau):  # noqa: F811 - the QP replaces the min-norm split
                Rt, args = qp_args(F, tau)
                t_q = wrench_qp_at(args, sets).t
                return jnp.sum(t_q[:, None, :] * Rt[None, :, :], axis=-1)  # t_d = Rt t_i

        def split_d(F, tau, dF):
            return jax.jvp(split, (F, tau), (dF, jnp.ones_like(tau)))

        (t_d, dt_d), (_, ddt_d) = jax.jvp(split_d, (ld.u_L, t, ld.du_L), (ld.du_L, jnp.ones_like(t), ld.ddu_L))

        def direction(tt):  # a cable the allocation leaves out (t_d = 0) keeps its nominal direction
            nrm = jnp.linalg.norm(tt, axis=-1, keepdims=True)
            big = nrm > 1e-9
            return jnp.where(big, tt / jnp.where(big, nrm, 1.0), a_w)

        def direction_d(tt, dtt):
            return jax.jvp(direction, (tt,), (dtt,))

        (alpha_d, dalpha_d), (_, ddalpha_d) = jax.jvp(direction_d, (t_d, dt_d), (dt_d, ddt_d))
        # a tension that is not positive asks the cable to push: t_d . a0 <= 0
        infeasible = jnp.maximum(jnp.any((live > 0) & (jnp.sum(t_d * a_w, -1) <= 0)).astype(float), qp_bad)
        from ._hierarchical import Allocated

        al = Allocated(t_d, dt_d, alpha_d, dalpha_d, ddalpha_d, infeasible)
        # each UAV's reference: its desired attachment point p_id = x_Ld + R_d(psi(t)) r_i and derivatives
        offs = _derivs(lambda tt: pp.r @ _rz(yaw_profile(tt, pp.yaw)).T, jnp.asarray(t, float), 3)
        ref_i = jnp.stack([ref[k][None, :] + offs[k] for k in range(4)] + [jnp.broadcast_to(ref[4], (n, 3))])
        uo = uav_law(ref_i, s, p, mem, al, None, alpha_rate_term=self.alpha_rate_term, feedforward=self.feedforward)

        f_d, q_d, w_d, tau = thrust_and_attitude(self.attitude, uo, s, p)

        new_mem = Memory(mem.int_eL + p.dt * ld.e, mem.int_e + p.dt * uo.e_i)
        if p.int_limits is not None:
            lim_L, lim_u = p.int_limits
            new_mem = Memory(jnp.clip(new_mem.int_eL, -lim_L, lim_L), jnp.clip(new_mem.int_e, -lim_u, lim_u))
        u = Inputs(f_d, tau, jnp.zeros((n, 3)), jnp.zeros(3))
        q_Ld = jnp.stack([jnp.cos(psi / 2), 0.0 * psi, 0.0 * psi, jnp.sin(psi / 2)])
        extra = PoseSignals(q_Ld, M, e_R, attitude_error_deg(R, R_d), uo.u_i, infeasible)
        return u, new_mem, ControlOut(ref[0], uo.x_id, t_d, extra)


def attitude_error_deg(R, R_d):
    """The angle of R_d' R, deg (0 to 180)."""
    c = 0.5 * (jnp.sum(R_d * R, axis=(-2, -1)) - 1.0)
    return jnp.degrees(jnp.arccos(jnp.clip(c, -1.0, 1.0)))


POSE = Pose()
