"""The geometric controller for a cable-suspended rigid body (``controller.law = "geometric-rigid"``):
T. Lee, "Geometric control of quadrotor UAVs transporting a cable-suspended rigid body", IEEE
TCST 2018, re-derived for this code base's z-up convention, with the SO(3) attitude law of Lee,
Leok, McClamroch (CDC 2010) on each UAV.

Notation: world z up, gravity -g e3. The load has position x_L, attitude R_L (body to world),
body rate W_L, mass m_L and inertia J_L; cable i is tied at r_i (body frame), lever arm
rho_i = R_L r_i, attachment point p_i = x_L + rho_i. q_i is the unit vector from UAV i to p_i
(Lee's q_i, same sense; Lee writes e3 pointing down, every sign below is re-derived for z up),
x_i = p_i - l_i q_i, omega_i = q_i x dq_i/dt, u_i = f_i R_i e3 is UAV i's thrust vector.

The plant with taut cables (pull-only, inextensible: slung's plant, :mod:`slung.dynamics.rigid_body`):

    m_i ddx_i = u_i - m_i g e3 + T_i q_i
    m_L ddx_L = -m_L g e3 - sum_i T_i q_i
    J_L dW_L/dt + W_L x J_L W_L = sum_i r_i x R_L' (-T_i q_i)

With a_i = ddp_i + g e3 the attachment point's acceleration plus gravity,
ddp_i = ddx_L + R_L (hat(W_L)^2 + hat(dW_L)) r_i, projecting UAV i's equation along q_i and
across it (q_i . ddq_i = -|omega_i|^2, q_i x ddq_i = domega_i/dt):

    T_i = m_i q_i . a_i + m_i l_i |omega_i|^2 - q_i . u_i                     tension
    m_i l_i domega_i/dt = m_i q_i x a_i - q_i x u_i                             cable i

the point-mass relations (:mod:`._geometric`) with the load's acceleration replaced by each
attachment point's. The controller (Lee's structure):

1. Load position and attitude: the desired force and moment on the load,
       e_x = x_L - x_Ld,  e_v = v_L - v_Ld,
       F_d = m_L (a_Ld + g e3 - k_x e_x - k_v e_v - k_i int e_x dt)           (world)
       e_R = 1/2 vee(R_d' R_L - R_L' R_d),  e_W = W_L - R_L' R_d W_d,
       M_d = -k_R J e_R - k_W J e_W + W_L x J_L W_L - J_L (hat(W_L) R_L' R_d W_d - R_L' R_d dW_d)
   (body; k_R, k_W per unit of the inertia's diagonal J), R_d(t) = Rz(psi_d(t)), the yaw profile
   of ``load.pose`` (:func:`slung.control.yaw_profile`).
2. Desired cable forces on the load, in its body frame, through the grasp matrix
   P = [I ... I; hat(r_1) ... hat(r_n)] (6 x 3n, constant in the body frame):
       f^b = f0 + P' (P P')^-1 ([R_L' F_d; M_d] - P f0),     mu_id = R_L f^b_i,
   the split of :func:`slung.allocation.wrench_allocation` (weights 1), with P' (P P')^-1 computed
   once (:func:`grasp_pinv`: P is constant in the body frame, which also keeps the nested
   derivatives below cheap). ``spread = "min-norm"`` is the paper's minimum-norm
   solution (f0 = 0). ``spread = "allocation"`` (the default) adds a null-space component: f0 is
   the scenario's point-mass split (``allocation.method``, ``"paper"`` or ``"min-norm"`` or a
   registered function) of R_L' F_d among the nominal directions in the load's body frame (each
   cable's direction at the start, turned with the load), so the grasp matrix only moves the
   forces by the least needed for the moment. The paper's split sends every cable straight up
   (for a symmetric load at hover), which bunches the UAVs over the attachment points; with every
   attachment at the centre it is the equal split F_d/n, all UAVs at one point. With every
   attachment at the centre the moment rows are dropped (the load cannot be turned) and
   ``"allocation"`` is the point-mass geometric controller's split exactly.
   q_id = -mu_id/|mu_id| (a cable pulls), T_id = |mu_id|.
3. Parallel part: mu_i = q_i q_i' mu_id and
       u_i^par = mu_i + m_i l_i |omega_i|^2 q_i + m_i q_i q_i' a_i,
   which gives T_i = -q_i . mu_id, so the load feels sum mu_i and sum rho_i x mu_i. Its
   acceleration then follows from the state alone (no measured acceleration, no algebraic loop):
       ddx_L = sum_i mu_i / m_L - g e3,  dW_L = J_L^-1 (sum_i r_i x R_L' mu_i - W_L x J_L W_L),
   and a_i from them.
4. Cable direction on S^2 (Lee's law):
       e_q = q_id x q_i,  e_w = omega_i + hat(q_i)^2 omega_id,
       omega_id = q_id x dq_id,  domega_id = q_id x ddq_id,
       X_i = -k_q e_q - k_w e_w - (q_i . omega_id) dq_i - hat(q_i)^2 domega_id,
       u_i^perp = m_i l_i q_i x X_i + m_i (I - q_i q_i') a_i,
   so that domega_i/dt = X_i and Psi_q = 1 - q_i . q_id decays exponentially.
5. Thrust and attitude: R_d(u_i) (b3d = u_i/|u_i|, b1d = e1 projected, as in
   :func:`slung.control._geometric.desired_rotation`), f_i = u_i . R_i e3, and the SO(3) law
   (:func:`slung.control.so3_torque`) for tau_i: the paper's full-model step.

Derivatives (all forward mode, ``jax.jvp``): mu_id is a function of the load's reduced state
(x_L, v_L, int e_x, R_L, W_L) and of time; dq_id is its derivative along the closed-loop flow
(v_L, ddx_L, e_x, R_L hat(W_L), dW_L) of step 3, which needs q_i, and ddq_id one more derivative
along the same flow with dq_i = omega_i x q_i (never X_i). W_d of each UAV is dR_d/dt along the
whole closed loop, with domega_i/dt = X_i (``feedforward = "rate"``, the default; ``"full"`` adds
dW_d, one more level; ``"none"`` sets both to zero). The reference enters as its Taylor polynomial
at t from the five derivatives the simulator passes (x_Ld .. snap), as in :mod:`._geometric`.

Simplifications, stated:

* the attachment points' accelerations a_i (the paper's feed-forward in u_i^par and u_i^perp) are
  the closed-loop values of step 3, not measured ones; every other feed-forward of the paper is
  kept (omega_id, domega_id, the |omega_i|^2 term, and the moment law's W_d, dW_d terms);
* the moment law is the SO(3) tracking law of Lee, Leok, McClamroch with the full inertia tensor
  (the pose controller's, :mod:`._pose`); its desired attitude is a yaw profile (a level load);
* the thrust vectors are designed for the model whose inputs are the u_i (the paper's simplified
  model); each UAV realises f_i = u_i . R_i e3 with its attitude driven to R_d(u_i) by the SO(3)
  law, and the code assumes no time-scale separation beyond choosing that loop much faster than
  the cable loop (no singular-perturbation reduction is made);
* the cables are rigid and pull-only in slung's plant, as the paper's are rigid links: a slack
  cable is not modelled by the law, which keeps the geometric direction (p_i - x_i)/|p_i - x_i|;
* gains are rates: k_x, k_v, k_i per unit m_L, k_R, k_W per unit of the inertia's diagonal,
  k_q, k_w per unit m_i l_i, so one set serves every team and load (``gains.geometric_rigid``);
* the ``hardware`` gain set (``gains.set``) does not derive these gains: they are used as given;
* the allocation's null-space term (``spread = "allocation"``, above) is not in the paper; the
  constrained allocations (``qp``, ``min-thrust``) are not offered.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._quaternion import body_z, rotmat
from ..allocation import Team
from ..dynamics import Inputs
from ..plugins import Allocation, Controller, adapt
from ._geometric import GeometricMemory, _taylor, desired_rotation
from ._hierarchical import ControlOut
from ._pose import _rz, attitude_error_deg, yaw_profile
from ._so3 import SO3Gains, attitude_errors, quat_from_rotmat, so3_torque, vee

E3 = np.array([0.0, 0.0, 1.0])
SPREADS = ("allocation", "min-norm")


class RigidGeometricGains(NamedTuple):
    """Gains of the rigid-body geometric controller, all closed-loop rates (see the module docstring).

    Attributes
    ----------
    k_x : jax.Array
        (3,) load position gain, 1/s^2 (times m_L)
    k_v : jax.Array
        (3,) load velocity gain, 1/s (times m_L)
    k_i : jax.Array
        (3,) load integral gain, 1/s^3 (times m_L)
    k_R : jax.Array
        (3,) load attitude gain, 1/s^2 (times the inertia's diagonal)
    k_W : jax.Array
        (3,) load body-rate gain, 1/s (times the inertia's diagonal)
    k_q : jax.Array
        (n,) cable direction gain, 1/s^2 (times m_i l_i)
    k_w : jax.Array
        (n,) cable angular-rate gain, 1/s (times m_i l_i)
    attitude : SO3Gains
        the UAVs' SO(3) law: k_R (n, 3) N m/rad, k_W (n, 3) N m s/rad
    """

    k_x: jax.Array
    k_v: jax.Array
    k_i: jax.Array
    k_R: jax.Array
    k_W: jax.Array
    k_q: jax.Array
    k_w: jax.Array
    attitude: SO3Gains


class RigidGeometricParams(NamedTuple):
    """Per-run data of the rigid-body geometric controller (a pytree).

    Attributes
    ----------
    gains : RigidGeometricGains
        the controller's gains
    m : jax.Array
        (n,) UAV masses, kg
    J : jax.Array
        (n, 3) UAV inertia diagonals, kg m^2
    L : jax.Array
        (n,) cable lengths l_i, m
    m_L : jax.Array
        () load mass, kg
    J_L : jax.Array
        (3, 3) load inertia, body frame, kg m^2
    J_Linv : jax.Array
        (3, 3) its inverse, 1/(kg m^2)
    r : jax.Array
        (n, 3) attachment points, body frame, m
    P_pinv : jax.Array
        (3n, 6) P' (P P')^-1 of the body-frame grasp matrix P (zero when every attachment is at
        the centre), 1 and 1/m
    g : jax.Array
        () gravity, m/s^2
    team : Team
        the point-mass allocation's data, its nominal directions in the load's body frame
    yaw : jax.Array
        (3,) the load's yaw profile: [turn angle rad, start s, duration s]
    dt : jax.Array
        () control period, s (integrator)
    """

    gains: RigidGeometricGains
    m: jax.Array
    J: jax.Array
    L: jax.Array
    m_L: jax.Array
    J_L: jax.Array
    J_Linv: jax.Array
    r: jax.Array
    P_pinv: jax.Array
    g: jax.Array
    team: Team
    yaw: jax.Array
    dt: jax.Array


class RigidGeometricSignals(NamedTuple):
    """The rigid-body geometric controller's own signals (``ControlOut.extra``).

    Attributes
    ----------
    q_Ld : jax.Array
        (4,) desired load attitude, body to world
    M_d : jax.Array
        (3,) desired moment on the load, body frame, N m
    e_RL : jax.Array
        (3,) load attitude error vector (Lee's e_R)
    load_att_error : jax.Array
        () load attitude error angle, deg
    q_d : jax.Array
        (n, 3) desired cable directions q_id (UAV to attachment point)
    e_q : jax.Array
        (n, 3) cable direction errors q_id x q_i
    u : jax.Array
        (n, 3) thrust vectors asked for, N
    att_d : jax.Array
        (n, 4) desired UAV attitudes, scalar first
    e_R : jax.Array
        (n, 3) UAV attitude errors, rad
    alloc_infeasible : jax.Array
        () 1.0 when a desired cable direction does not point down from its UAV (the UAV would
        have to be below its attachment point)
    """

    q_Ld: jax.Array
    M_d: jax.Array
    e_RL: jax.Array
    load_att_error: jax.Array
    q_d: jax.Array
    e_q: jax.Array
    u: jax.Array
    att_d: jax.Array
    e_R: jax.Array
    alloc_infeasible: jax.Array


class _Load(NamedTuple):
    x_L: jax.Array  # (3,) m
    v_L: jax.Array  # (3,) m/s
    int_eL: jax.Array  # (3,) m s
    R: jax.Array  # (3, 3) body to world
    W: jax.Array  # (3,) body rate, rad/s


class _Reduced(NamedTuple):
    load: _Load
    q: jax.Array  # (n, 3) cable directions, UAV to attachment point
    w: jax.Array  # (n, 3) cable angular velocities, rad/s


def _dot(a, b):
    return jnp.sum(a * b, -1, keepdims=True)


def _unit(t):
    return t / jnp.sqrt(jnp.sum(t * t, -1, keepdims=True))


def _hat(v):
    z = jnp.zeros_like(v[0])
    return jnp.array([[z, -v[2], v[1]], [v[2], z, -v[0]], [-v[1], v[0], z]])


def _reduced(s, mem, p: RigidGeometricParams) -> _Reduced:
    """q_i = (p_i - x_i)/|p_i - x_i| and omega_i = q_i x dq_i/dt from the plant state."""
    R = rotmat(s.q_L)
    rho = p.r @ R.T
    d = s.x_L + rho - s.x
    n_ = jnp.sqrt(jnp.sum(d * d, -1, keepdims=True))
    q = d / n_
    dd = s.v_L + jnp.cross(R @ s.w_L, rho) - s.v
    dq = (dd - q * _dot(q, dd)) / n_
    return _Reduced(_Load(s.x_L, s.v_L, mem.int_eL, R, s.w_L), q, jnp.cross(q, dq))


@dataclasses.dataclass(frozen=True)
class RigidGeometric(Controller):
    """The geometric controller for a rigid-body load (module docstring); needs ``load.kind = "rigid"``.

    Parameters
    ----------
    allocate : callable, optional
        The point-mass split of the null-space term, ``allocate(F, team) -> t``; default the
        scenario's ``allocation.method``.
    feedforward : {"rate", "full", "none"}, optional
        The UAVs' attitude feed-forward; default ``gains.geometric_rigid.feedforward``.
    spread : {"allocation", "min-norm"}, optional
        The cable-force spread; default ``gains.geometric_rigid.spread``.
    moment : bool
        Keep the grasp matrix's moment rows (set False by :meth:`init` when every attachment
        is at the centre).
    """

    allocate: Callable | None = None
    feedforward: str | None = None
    spread: str | None = None
    moment: bool = True

    def specialise(self, sc, allocate=None, attitude=None) -> "RigidGeometric":
        """Fill the allocation, the feed-forward and the spread from the scenario; the attitude
        law is this controller's own SO(3) law, so ``attitude`` is ignored."""
        from ..allocation import ConstrainedAllocation
        from ..errors import ConfigError

        a = self.allocate or allocate
        if isinstance(a, ConstrainedAllocation):
            raise ConfigError(f'allocation.method: the geometric-rigid controller takes "paper", "min-norm" or a '
                              f'registered split, not "{a.objective}"')
        gg = sc.gains.geometric_rigid
        return dataclasses.replace(self, allocate=adapt(a, Allocation, "allocation"),
                                   feedforward=self.feedforward or gg.feedforward, spread=self.spread or gg.spread,
                                   moment=bool(np.any(sc.load.attachment_points(sc.team.n) != 0)))

    def init(self, sc, plant):
        """:class:`RigidGeometricParams` and zero memory (the load's position integral)."""
        from ..errors import ConfigError

        if sc.load.kind != "rigid":
            raise ConfigError('controller.law: "geometric-rigid" flies a rigid-body load (load.kind = "rigid")')
        r = sc.load.attachment_points(sc.team.n)
        if np.any(r != 0) and np.linalg.matrix_rank(np.cross(r[:, None, :], np.eye(3)[None]).reshape(-1, 3),
                                                     tol=1e-9) < 3:
            raise ConfigError('load.attachments: the geometric-rigid controller needs attachment points that span '
                              'the load, or every one at the centre')
        return rigid_geometric_params(sc, plant), GeometricMemory(jnp.zeros(3))

    # -- the law --------------------------------------------------------------------------
    def _wrench(self, z: _Load, tau, t, ref, p: RigidGeometricParams, split):
        """F_d (world), M_d (body) and the desired cable forces mu_d (n, 3, world) at (z, t + tau)."""
        g = p.gains
        ref_tau = jnp.stack([_taylor(ref, tau, d) for d in range(5)])
        x_Ld, v_Ld, a_Ld = ref_tau[0], ref_tau[1], ref_tau[2]
        e, de = z.x_L - x_Ld, z.v_L - v_Ld
        F_d = p.m_L * (a_Ld + p.g * E3 - g.k_x * e - g.k_v * de - g.k_i * z.int_eL)
        psi_f = lambda tt: yaw_profile(tt, p.yaw)  # noqa: E731
        dpsi_f = lambda tt: jax.jvp(psi_f, (tt,), (jnp.ones_like(tt),))[1]  # noqa: E731
        T = t + tau
        psi, dpsi = jax.jvp(psi_f, (T,), (jnp.ones_like(T),))
        ddpsi = jax.jvp(dpsi_f, (T,), (jnp.ones_like(T),))[1]
        R_d, W_d, dW_d = _rz(psi), dpsi * E3, ddpsi * E3
        e_R, e_W = attitude_errors(z.R, z.W, R_d, W_d)
        Jd = jnp.diag(p.J_L)
        RtRd = z.R.T @ R_d
        M_d = (-g.k_R * Jd * e_R - g.k_W * Jd * e_W + jnp.cross(z.W, p.J_L @ z.W)
               - p.J_L @ (jnp.cross(z.W, RtRd @ W_d) - RtRd @ dW_d))
        F_b = z.R.T @ F_d
        if self.spread == "min-norm":
            f0 = jnp.zeros_like(p.r)
        else:
            f0 = -split(-F_b, ref_tau)  # the point-mass split of the force, in the load's body frame
        if self.moment:  # f0 + P' (P P')^-1 (W - P f0), with P and P' (P P')^-1 constant (body frame)
            res = jnp.concatenate([F_b - jnp.sum(f0, 0), M_d - jnp.sum(jnp.cross(p.r, f0), 0)])
            f_b = f0 + (p.P_pinv @ res).reshape(p.r.shape)
        elif self.spread == "min-norm":  # no moment rows: the minimum-norm split is the equal one
            f_b = jnp.broadcast_to(F_b / p.r.shape[0], p.r.shape)
        else:
            f_b = f0
        return F_d, M_d, f_b @ z.R.T, (e, R_d, e_R)

    @staticmethod
    def _load_accel(z: _Load, q, mu_d, p: RigidGeometricParams):
        """ddx_L, dW_L and a_i = ddp_i + g e3 in closed loop (step 3), with mu_i = q_i q_i' mu_id."""
        mu = q * _dot(q, mu_d)
        a_L = jnp.sum(mu, 0) / p.m_L - p.g * E3
        M_b = jnp.sum(jnp.cross(p.r, mu @ z.R), 0)
        dW = p.J_Linv @ (M_b - jnp.cross(z.W, p.J_L @ z.W))  # a product, not a LAPACK solve: nested jvp
        Wr = jnp.cross(jnp.broadcast_to(z.W, p.r.shape), p.r)
        acc_b = jnp.cross(jnp.broadcast_to(z.W, p.r.shape), Wr) + jnp.cross(jnp.broadcast_to(dW, p.r.shape), p.r)
        a_i = a_L + p.g * E3 + acc_b @ z.R.T
        return mu, a_L, dW, a_i

    def _load_flow(self, z: _Load, q, tau, t, ref, p, split):
        mu_d = self._wrench(z, tau, t, ref, p, split)[2]
        _, a_L, dW, _ = self._load_accel(z, q, mu_d, p)
        x_Ld = _taylor(ref, tau, 0)
        return _Load(z.v_L, a_L, z.x_L - x_Ld, z.R @ _hat(z.W), dW)

    def _law(self, z: _Reduced, tau, t, ref, p: RigidGeometricParams, split):
        """u_i and the closed-loop flow dz/dt at (z, t + tau), with the signals worth logging."""
        g = p.gains
        q, w = z.q, z.w
        dq = jnp.cross(w, q)
        one = jnp.ones_like(tau)

        def mu_of(zl, tt):
            return self._wrench(zl, tt, t, ref, p, split)[2]

        def mu_rate(zl, qq, tt):  # (mu_d, dmu_d) along the load's closed-loop flow
            return jax.jvp(mu_of, (zl, tt), (self._load_flow(zl, qq, tt, t, ref, p, split), jnp.ones_like(tt)))

        fl = self._load_flow(z.load, q, tau, t, ref, p, split)
        (mu_d, dmu_d), (_, ddmu_d) = jax.jvp(mu_rate, (z.load, q, tau), (fl, dq, one))
        F_d, M_d, _, (e, R_d, e_RL) = self._wrench(z.load, tau, t, ref, p, split)
        unit_d = lambda tt, dtt: jax.jvp(_unit, (tt,), (dtt,))  # noqa: E731
        (q_d, dq_d), (_, ddq_d) = jax.jvp(unit_d, (-mu_d, -dmu_d), (-dmu_d, -ddmu_d))
        w_d = jnp.cross(q_d, dq_d)
        dw_d = jnp.cross(q_d, ddq_d)
        mu, a_L, dW, a_i = self._load_accel(z.load, q, mu_d, p)

        m, l = p.m[:, None], p.L[:, None]
        e_q = jnp.cross(q_d, q)
        e_w = w + q * _dot(q, w_d) - w_d  # omega + hat(q)^2 omega_d
        X = -g.k_q[:, None] * e_q - g.k_w[:, None] * e_w - _dot(q, w_d) * dq - (q * _dot(q, dw_d) - dw_d)
        u = mu + m * a_i + m * l * _dot(w, w) * q + m * l * jnp.cross(q, X)
        flow = _Reduced(fl, dq, X)
        return u, flow, (mu_d, q_d, e_q, M_d, R_d, e_RL)

    def _attitude_ref(self, z, tau, t, ref, p, split, law_out=None):
        u, flow, _ = self._law(z, tau, t, ref, p, split) if law_out is None else law_out
        if self.feedforward == "none":
            return desired_rotation(u), jnp.zeros_like(u)
        _, du = jax.jvp(lambda zz, tt: self._law(zz, tt, t, ref, p, split)[0], (z, tau), (flow, jnp.ones_like(tau)))
        R_d, dR_d = jax.jvp(desired_rotation, (u,), (du,))
        return R_d, vee(jnp.swapaxes(R_d, -1, -2) @ dR_d)

    def _setup(self, t, s, ref, p, mem):
        """The reduced state and the point-mass split frozen at this period's force."""
        z = _reduced(s, mem, p)
        tau0 = jnp.zeros_like(t)
        ref0 = jnp.stack([_taylor(ref, tau0, d) for d in range(5)])
        F_d = self._wrench(z.load, tau0, t, ref, p, lambda F, r_: jnp.zeros((p.m.shape[0], 3)))[0]
        split = adapt(self.allocate, Allocation, "allocation").freeze(-(z.load.R.T @ F_d), p.team, ref0)
        return z, split

    def desired_wrench(self, t, s, ref, p: RigidGeometricParams, mem: GeometricMemory):
        """Steps 1 and 2 alone: the desired force and moment on the load and the desired cable forces.

        Parameters
        ----------
        t : float
            Time, s.
        s : slung.dynamics.BodyState
            The plant state.
        ref : jax.Array
            (5, 3) x_Ld and its first four derivatives.
        p : RigidGeometricParams
            The controller's parameters.
        mem : slung.control.GeometricMemory
            Its memory (the load's position integral).

        Returns
        -------
        tuple
            F_d (3,) N, world; M_d (3,) N m, body frame; mu_d (n, 3) N, the desired force of each
            cable on the load, world.
        """
        t = jnp.asarray(t, dtype=float)
        z, split = self._setup(t, s, ref, p, mem)
        F_d, M_d, mu_d, _ = self._wrench(z.load, jnp.zeros_like(t), t, ref, p, split)
        return F_d, M_d, mu_d

    def __call__(self, t, s, ref, p: RigidGeometricParams, mem: GeometricMemory):
        if self.allocate is None or self.feedforward not in ("rate", "full", "none") or self.spread not in SPREADS:
            raise ValueError("RigidGeometric: call specialise(scenario) first")
        t = jnp.asarray(t, dtype=float)
        tau0 = jnp.zeros_like(t)
        z, split = self._setup(t, s, ref, p, mem)
        law_out = self._law(z, tau0, t, ref, p, split)
        u, flow, (mu_d, q_d, e_q, M_d, R_dL, e_RL) = law_out
        if self.feedforward == "full":
            (R_d, W_d), (_, dW_d) = jax.jvp(lambda zz, tt: self._attitude_ref(zz, tt, t, ref, p, split), (z, tau0),
                                            (flow, jnp.ones_like(tau0)))
        else:
            R_d, W_d = self._attitude_ref(z, tau0, t, ref, p, split, law_out)
            dW_d = jnp.zeros_like(W_d)

        R = rotmat(s.q)
        f = jnp.sum(u * body_z(s.q), -1)  # f_i = u_i . R_i e3
        k = p.gains.attitude
        torque = so3_torque(R, s.w, R_d, W_d, dW_d, p.J, k.k_R, k.k_W)
        RdR = jnp.swapaxes(R_d, -1, -2) @ R
        e_R = 0.5 * vee(RdR - jnp.swapaxes(RdR, -1, -2))

        n = p.m.shape[0]
        t_d = -mu_d  # T_id q_id
        x_id = ref[0] + p.r @ R_dL.T - p.L[:, None] * q_d  # p_id - l_i q_id
        infeasible = jnp.any(t_d[:, 2] >= 0).astype(float)
        psi = yaw_profile(t, p.yaw)
        q_Ld = jnp.stack([jnp.cos(psi / 2), 0.0 * psi, 0.0 * psi, jnp.sin(psi / 2)])
        extra = RigidGeometricSignals(q_Ld, M_d, e_RL, attitude_error_deg(z.load.R, R_dL), q_d, e_q, u,
                                      quat_from_rotmat(R_d), e_R, infeasible)
        x_Ld = ref[0]
        new_mem = GeometricMemory(mem.int_eL + p.dt * (s.x_L - x_Ld))
        return Inputs(f, torque, jnp.zeros((n, 3)), jnp.zeros(3)), new_mem, ControlOut(x_Ld, x_id, t_d, extra)


def grasp_pinv(r) -> np.ndarray:
    """P' (P P')^-1 (3n, 6) of the body-frame grasp matrix P = [I ... I; hat(r_1) ... hat(r_n)],
    the paper's minimum-norm map from the wrench [F; M] to the cable forces (f_1; ...; f_n); zero
    when every attachment is at the centre (the moment rows vanish and are not used).

    Parameters
    ----------
    r : array_like
        (n, 3) attachment points, body frame, m.
    """
    r = np.asarray(r, float)
    n = r.shape[0]
    if not np.any(r != 0):
        return np.zeros((3 * n, 6))
    z = np.zeros(n)
    hat = np.stack([np.stack([z, -r[:, 2], r[:, 1]], -1), np.stack([r[:, 2], z, -r[:, 0]], -1),
                    np.stack([-r[:, 1], r[:, 0], z], -1)], -2)  # (n, 3, 3): hat(r_i) w = r_i x w
    P = np.concatenate([np.tile(np.eye(3), (1, n)), np.concatenate(list(hat), 1)], 0)
    return P.T @ np.linalg.inv(P @ P.T)


def rigid_geometric_params(sc, plant) -> RigidGeometricParams:
    """:class:`RigidGeometricParams` for a rigid-load scenario and its plant parameters.

    Parameters
    ----------
    sc : slung.Scenario
        A scenario with ``load.kind = "rigid"``.
    plant : slung.dynamics.Params
        Its plant parameters (the controller's masses).
    """
    from .._config import per_agent

    n = sc.team.n
    R0 = sc.load.rotation()
    r = sc.load.attachment_points(n)
    if sc.allocation.directions is not None:
        a = np.asarray(sc.allocation.directions, float)
    else:
        a = np.asarray(sc.load.position, float) + r @ R0.T - np.asarray(sc.team.position, float)
    a = a / np.linalg.norm(a, axis=1, keepdims=True) @ R0  # in the load's body frame
    team = Team(jnp.asarray(a), plant.m_L, plant.g, jnp.asarray(float(sc.allocation.weight)))
    gg = sc.gains.geometric_rigid
    f = lambda v: jnp.asarray(np.asarray(v, dtype=float))  # noqa: E731
    gains = RigidGeometricGains(f(gg.k_x), f(gg.k_v), f(gg.k_i), f(gg.k_R), f(gg.k_W), f(np.full(n, gg.k_q)),
                                f(np.full(n, gg.k_w)), SO3Gains(f(per_agent(gg.uav_k_R, n)), f(per_agent(gg.uav_k_W, n))))
    pose = sc.load.pose_gains()
    return RigidGeometricParams(gains, plant.m, plant.J, plant.L, plant.m_L, f(sc.load.inertia),
                                f(np.linalg.inv(np.asarray(sc.load.inertia, float))), f(r), f(grasp_pinv(r)), plant.g, team,
                                f([np.radians(pose.yaw), pose.yaw_start, pose.yaw_duration]),
                                jnp.asarray(float(sc.sim.control_dt)))


RIGID_GEOMETRIC = RigidGeometric()
