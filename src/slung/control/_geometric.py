"""A second published controller: the cooperative geometric controller for a cable-suspended
point-mass load (T. Lee, K. Sreenath, V. Kumar, "Geometric control of cooperating multiple
quadrotor UAVs with a suspended payload", CDC 2013; T. Lee, "Geometric control of quadrotor
UAVs transporting a cable-suspended rigid body", IEEE TCST 2018, in its point-mass form),
with the SE(3) attitude law of Lee, Leok, McClamroch (CDC 2010) on each UAV.

Notation of this code base: world z up, gravity -g e3; q_i = alpha_i is the unit vector from
UAV i to the load (Lee's q_i, same sense), x_i = x_L - l_i q_i; omega_i = q_i x dq_i/dt is the
cable's angular velocity; u_i = f_i R_i e3 is UAV i's thrust vector; a = ddx_L + g e3.
Lee writes e3 pointing down; every sign below is re-derived for z up.

The plant with taut cables (`model:pos`, `model:load`, `model:restriction`) reduces to

    (m_L I + sum_i m_i q_i q_i') a = sum_i (u_i^par - m_i l_i |omega_i|^2 q_i)      load
    m_i l_i domega_i/dt = m_i q_i x a - q_i x u_i^perp                              cable i
    T_i = m_i q_i . a + m_i l_i |omega_i|^2 - q_i . u_i                             tension

with u^par = q q' u and u^perp = (I - q q') u. The controller (Lee's structure):

1. Load position (PD plus optional I, gains per unit load mass), the desired total force on
   the load from its cables:
       e_x = x_L - x_Ld,  e_v = v_L - v_Ld
       F_d = m_L (a_Ld + g e3 - k_x e_x - k_v e_v - k_i int e_x dt)
2. Allocation: sum_i mu_id = F_d, where mu_id = -T_id q_id is the desired force of cable i
   on the load. ``allocate(-F_d, team)`` of :mod:`slung.allocation` gives t_i = T_id alpha_id,
   so mu_id = -t_i and the desired cable direction is q_id = -mu_id/|mu_id| = t_i/|t_i|.
3. Parallel part: mu_i = q_i q_i' mu_id, and
       u_i^par = mu_i + m_i l_i |omega_i|^2 q_i + m_i q_i q_i' a,
   which gives m_L a = sum_i mu_i in closed loop, so a = sum_i mu_i / m_L is known from the
   state without measuring an acceleration (no algebraic loop).
4. Cable direction on S^2:
       e_q = q_id x q_i,  e_w = omega_i + hat(q_i)^2 omega_id,
       omega_id = q_id x dq_id,  domega_id = q_id x ddq_id,
       u_i^perp = m_i l_i q_i x X_i + m_i (I - q_i q_i') a,
       X_i = -k_q e_q - k_w e_w - (q_i . omega_id) dq_i - hat(q_i)^2 domega_id,
   which gives domega_i/dt = X_i: Psi_q = 1 - q_i . q_id decays exponentially (Lee's
   S^2 tracking law).
5. Thrust and attitude: b3d = u_i/|u_i|, b1d = e1 projected onto the plane normal to b3d
   (b2d = b3d x e1/|b3d x e1|, R_d = [b2d x b3d, b2d, b3d]), f_i = u_i . R_i e3 (the
   component the actual attitude can realise), and the SO(3) law of :mod:`._so3` for tau_i.

Derivatives the law needs, all in forward mode (``jax.jvp``), none from a measured
acceleration. The law is a function of the reduced state z = (x_L, v_L, int e_x, q_i, omega_i)
and of time, and every time derivative is taken along the closed loop the law itself asks for,
dz/dt = (v_L, a - g e3, e_x, omega_i x q_i, X_i), which is the plant's own reduced dynamics when
the cables are taut and each thrust vector is realised:
* dq_id, ddq_id (for omega_id, domega_id): q_id depends on (x_L, v_L, int e_x, t), so dq_id
  needs a = sum mu_i / m_L (hence q_i) and ddq_id also dq_i = omega_i x q_i, never X_i. The
  load's error acceleration is therefore the closed-loop one, not the value -k_x e_x - k_v e_v
  of perfect cable tracking that the paper's controller uses as its design model. With that
  value dq_id lags the real motion while q_i != q_id. Measured on paper-smooth with the thrust
  vectors applied exactly (k_q = 100/s^2, k_w = 20/s), the cable error then grew e-fold about
  every 0.5 s, and with the closed-loop value it decays.
* W_d and dW_d: R_d is a function of u_i, so dR_d/dt (and d^2R_d/dt^2) come from u_i along
  the same flow, with domega_i/dt = X_i. ``feedforward="rate"`` (the default) uses W_d and sets
  dW_d = 0; ``"full"`` also takes dW_d (one more level of forward mode; much slower to
  compile); ``"none"`` sets W_d = dW_d = 0 (the attitude law then only regulates R to R_d).
* The reference enters as its Taylor polynomial at t, built from the five derivatives the
  simulator passes (x_Ld .. its 4th derivative): exact up to the snap, so the 5th (for W_d)
  and 6th (for dW_d) derivatives of x_Ld are taken as zero.

Where this simplifies Lee's controller: the load is a point mass (no load attitude); the
acceleration a in steps 3-4 is the closed-loop value sum mu_i/m_L instead of a measured one;
the cable gains k_q, k_w are per unit of m_i l_i (1/s^2 and 1/s), and the load gains per unit
of m_L, so one set of defaults serves every team size; the integral term is optional
(k_i = 0 by default). A slack cable is not modelled by the law: it keeps using the geometric
direction (x_L - x_i)/|x_L - x_i|.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._quaternion import body_z, rotmat
from ..allocation import Team
from ..dynamics import Inputs, State
from ..plugins import Allocation, Controller, adapt
from ._hierarchical import ControlOut, rotate_diag
from ._so3 import SO3Gains, quat_from_rotmat, so3_torque, vee

E1 = np.array([1.0, 0.0, 0.0])
E3 = np.array([0.0, 0.0, 1.0])
FEEDFORWARD = ("rate", "full", "none")


class GeometricGains(NamedTuple):
    """Gains of the geometric controller. Load gains are per unit load mass and cable gains per
    unit m_i l_i, so all four are closed-loop rates.

    Attributes
    ----------
    k_x : jax.Array
        (3,) load position gain, 1/s^2
    k_v : jax.Array
        (3,) load velocity gain, 1/s
    k_i : jax.Array
        (3,) load integral gain, 1/s^3
    k_q : jax.Array
        (n,) cable direction gain, 1/s^2
    k_w : jax.Array
        (n,) cable angular-rate gain, 1/s
    attitude : SO3Gains
        k_R (n, 3) N m/rad, k_W (n, 3) N m s/rad
    k_iq : Any
        (n,) UAV integral gain, 1/s^3, of each UAV's offset e_i = x_i - (x_L - l_i q_id) = l_i (q_id - q_i)
        (the force -m_i k_iq int e_i dt); None: no UAV integral (the printed set)
    """

    k_x: jax.Array  # (3,) load position gain, 1/s^2
    k_v: jax.Array  # (3,) load velocity gain, 1/s
    k_i: jax.Array  # (3,) load integral gain, 1/s^3
    k_q: jax.Array  # (n,) cable direction gain, 1/s^2
    k_w: jax.Array  # (n,) cable angular-rate gain, 1/s
    attitude: SO3Gains  # k_R (n, 3) N m/rad, k_W (n, 3) N m s/rad
    k_iq: Any = None  # (n,) UAV integral gain, 1/s^3 (None: no UAV integral)


class GeometricParams(NamedTuple):
    """Per-run data of the geometric controller (a pytree; every leaf can be batched).

    Attributes
    ----------
    gains : GeometricGains
        the controller's gains
    m : jax.Array
        (n,) UAV masses, kg
    J : jax.Array
        (n, 3) inertia diagonals, kg m^2
    L : jax.Array
        (n,) cable lengths l_i, m
    m_L : jax.Array
        () load mass, kg
    g : jax.Array
        () gravity, m/s^2
    team : Team
        allocation data
    dt : jax.Array
        () control period, s (integrator)
    int_limit : Any
        (3,) anti-windup bound of the load integral, m s; None: no clamp (set by the hardware gain set)
    uav_int_limit : Any
        (n, 3) anti-windup bound of the UAV integrals, m s; None: no clamp
    drag : Any
        (n, 3) body-frame rotor drag diagonals the law compensates at the UAVs' desired velocity,
        N s/m (``gains.geometric.drag_feedforward``); None: no drag feed-forward
    observer : Any
        () bandwidth w_o of the team's external-force observer, rad/s; None: no observer
    observer_limit : Any
        (3,) bound on the observed force fed forward, N
    """

    gains: GeometricGains
    m: jax.Array  # (n,) UAV masses, kg
    J: jax.Array  # (n, 3) inertia diagonals, kg m^2
    L: jax.Array  # (n,) cable lengths l_i, m
    m_L: jax.Array  # () load mass, kg
    g: jax.Array  # () gravity, m/s^2
    team: Team  # allocation data
    dt: jax.Array  # () control period, s (integrator)
    int_limit: Any = None  # (3,) anti-windup bound of the load integral, m s (None: no clamp)
    uav_int_limit: Any = None  # (n, 3) anti-windup bound of the UAV integrals, m s (None: no clamp)
    drag: Any = None  # (n, 3) rotor drag diagonals compensated, N s/m (None: no drag feed-forward)
    observer: Any = None  # () bandwidth of the team's external-force observer, rad/s (None: off)
    observer_limit: Any = None  # (3,) bound on the observed force fed forward, N


class GeometricMemory(NamedTuple):
    """Controller state: the load's position integral, and the UAVs' (with ``k_iq``).

    Attributes
    ----------
    int_eL : jax.Array
        (3,) int e_x dt, m s
    int_eu : Any
        (n, 3) int l_i (q_id - q_i) dt, m s; None without a UAV integral
    xi : Any
        (3,) the observer's integral of sum_i u_i - M g e3 + f_hat, N s; None without the observer
    started : Any
        () 1 once the observer's integral has been set to the team's momentum, else 0
    """

    int_eL: jax.Array  # (3,) int e_x dt, m s
    int_eu: Any = None  # (n, 3) int l_i (q_id - q_i) dt, m s (None: no UAV integral)
    xi: Any = None  # (3,) observer integral, N s (None: no observer)
    started: Any = None  # () 1 once xi holds the team's momentum


class GeometricSignals(NamedTuple):
    """The geometric controller's own signals (``ControlOut.extra``).

    Attributes
    ----------
    q_d : jax.Array
        (n, 3) desired cable directions q_id (UAV to load)
    dq_d : jax.Array
        (n, 3) their time derivative, 1/s
    e_q : jax.Array
        (n, 3) cable direction error q_id x q_i
    u : jax.Array
        (n, 3) thrust vectors u_i asked for, N
    att_d : jax.Array
        (n, 4) desired attitudes R_d as quaternions, scalar first
    w_d : jax.Array
        (n, 3) desired body rates W_d, rad/s
    e_R : jax.Array
        (n, 3) attitude errors, rad
    """

    q_d: jax.Array  # (n, 3) desired cable directions q_id (UAV to load)
    dq_d: jax.Array  # (n, 3) their time derivative, 1/s
    e_q: jax.Array  # (n, 3) cable direction error q_id x q_i
    u: jax.Array  # (n, 3) thrust vectors u_i asked for, N
    att_d: jax.Array  # (n, 4) desired attitudes R_d as quaternions, scalar first
    w_d: jax.Array  # (n, 3) desired body rates W_d, rad/s
    e_R: jax.Array  # (n, 3) attitude errors, rad


class Reduced(NamedTuple):
    """The reduced state the law is written in (taut cables)."""

    x_L: jax.Array  # (3,) m
    v_L: jax.Array  # (3,) m/s
    int_eL: jax.Array  # (3,) int e_x dt, m s
    q: jax.Array  # (n, 3) cable directions, UAV to load
    w: jax.Array  # (n, 3) cable angular velocities omega_i, rad/s


def reduced_state(s: State, mem: GeometricMemory) -> Reduced:
    """q_i = (x_L - x_i)/|x_L - x_i| and omega_i = q_i x dq_i/dt from the plant state."""
    d = s.x_L - s.x
    r = jnp.sqrt(jnp.sum(d * d, -1, keepdims=True))
    q = d / r
    dd = s.v_L - s.v
    dq = (dd - q * jnp.sum(q * dd, -1, keepdims=True)) / r
    return Reduced(s.x_L, s.v_L, mem.int_eL, q, jnp.cross(q, dq))


def _rows_unit(t):
    return t / jnp.sqrt(jnp.sum(t * t, -1, keepdims=True))


def _dot(a, b):
    return jnp.sum(a * b, -1, keepdims=True)


def desired_rotation(u):
    """R_d = [b2d x b3d, b2d, b3d] with b3d = u/|u| and b2d = b3d x e1 / |b3d x e1| (b1d = e1
    projected). ``u`` (n, 3) N -> (n, 3, 3). Undefined when u is parallel to e1."""
    b3 = _rows_unit(u)
    b2 = _rows_unit(jnp.cross(b3, jnp.broadcast_to(E1, b3.shape)))
    return jnp.stack([jnp.cross(b2, b3), b2, b3], -1)


def _taylor(ref, tau, d: int):
    """The d-th derivative at t + tau of the reference's Taylor polynomial at t. ``ref`` (5, 3)."""
    return sum(ref[k] * tau ** (k - d) / math.factorial(k - d) for k in range(d, ref.shape[0]))


@dataclasses.dataclass(frozen=True)
class Geometric(Controller):
    """The geometric controller (module docstring) in the controller protocol::

        controller(t, state, ref (5, 3), params, memory) -> (Inputs, memory, ControlOut)

    Parameters
    ----------
    allocate : callable, optional
        ``allocate(F (3,), team) -> t (n, 3)``; default: the scenario's ``allocation.method``.
    feedforward : {"rate", "full", "none"}, optional
        Which attitude feed-forward to compute (module docstring); default: the scenario's
        ``gains.geometric.feedforward``.
    """

    allocate: Callable | None = None
    feedforward: str | None = None

    def specialise(self, sc, allocate=None, attitude=None) -> "Geometric":
        """Fill the allocation and the feed-forward from the scenario. The attitude law is this
        controller's own SO(3) law, so ``attitude`` is ignored."""
        ff = self.feedforward or sc.gains.geometric.feedforward
        return dataclasses.replace(self, allocate=adapt(self.allocate or allocate, Allocation, "allocation"),
                                   feedforward=ff)

    def init(self, sc, plant):
        """:class:`GeometricParams` and zero :class:`GeometricMemory` for a scenario. An allocation
        builds its own data with :meth:`slung.plugins.Allocation.team` (the constrained ones of
        :mod:`slung.allocation`)."""
        p = geometric_params(sc, plant)
        if self.allocate is not None:
            p = p._replace(team=adapt(self.allocate, Allocation, "allocation").team(sc, plant, p.team))
        int_eu = None if p.gains.k_iq is None else jnp.zeros((p.m.shape[0], 3))
        xi, started = (None, None) if p.observer is None else (jnp.zeros(3), jnp.zeros(()))
        return p, GeometricMemory(jnp.zeros(3), int_eu, xi, started)

    # -- the law --------------------------------------------------------------------------
    @staticmethod
    def _demand(z: Reduced, tau, ref, p: GeometricParams):
        """F_d (`Lee:F_d`, the load's desired force) and the reference at t + tau."""
        g = p.gains
        ref_tau = jnp.stack([_taylor(ref, tau, d) for d in range(5)])
        x_Ld, v_Ld, a_Ld = ref_tau[0], ref_tau[1], ref_tau[2]
        e, de = z.x_L - x_Ld, z.v_L - v_Ld
        return p.m_L * (a_Ld + p.g * E3 - g.k_x * e - g.k_v * de - g.k_i * z.int_eL), ref_tau

    def _law(self, z: Reduced, tau, ref, p: GeometricParams, frozen):
        """u_i and the closed-loop flow dz/dt at (z, t + tau), with the signals worth logging.
        ``frozen(F, ref) -> t`` is the allocation frozen at this period's demand
        (:meth:`slung.plugins.Allocation.freeze`): every derivative below differentiates it at
        that one point, so a constrained allocation solves its QP once per period."""
        g = p.gains
        q, w = z.q, z.w
        dq = jnp.cross(w, q)
        # 1. Load position: F_d = sum mu_id, and its derivatives along the closed loop, where the
        # load's acceleration is a - g e3 with a = sum_i q_i q_i' mu_id / m_L.
        F_d, ref_tau = self._demand(z, tau, ref, p)
        x_Ld, v_Ld, a_Ld, j_Ld, s_Ld = ref_tau
        # a constrained allocation also takes the reference (its feed-forward); the others ignore it
        split = lambda F: frozen(F, ref_tau)
        e, de = z.x_L - x_Ld, z.v_L - v_Ld
        t_d = split(-F_d)  # 2. allocation: t_i = T_id alpha_id = -mu_id
        mu = -q * _dot(q, t_d)
        a = jnp.sum(mu, 0) / p.m_L
        dde = a - p.g * E3 - a_Ld
        dF_d = p.m_L * (j_Ld - g.k_x * de - g.k_v * dde - g.k_i * e)
        dt_d = jax.jvp(split, (-F_d,), (-dF_d,))[1]
        dmu = -dq * _dot(q, t_d) - q * (_dot(dq, t_d) + _dot(q, dt_d))
        ddde = jnp.sum(dmu, 0) / p.m_L - j_Ld
        ddF_d = p.m_L * (s_Ld - g.k_x * dde - g.k_v * ddde - g.k_i * de)
        split_d = lambda F, dF: jax.jvp(split, (F,), (dF,))
        (_, dt_d), (_, ddt_d) = jax.jvp(split_d, (-F_d, -dF_d), (-dF_d, -ddF_d))
        unit_d = lambda tt, dtt: jax.jvp(_rows_unit, (tt,), (dtt,))
        (q_d, dq_d), (_, ddq_d) = jax.jvp(unit_d, (t_d, dt_d), (dt_d, ddt_d))
        w_d = jnp.cross(q_d, dq_d)
        dw_d = jnp.cross(q_d, ddq_d)

        # 3. Parallel part (mu, a above), 4. cable direction on S^2.
        m, l = p.m[:, None], p.L[:, None]
        e_q = jnp.cross(q_d, q)
        e_w = w + q * _dot(q, w_d) - w_d  # omega + hat(q)^2 omega_d
        X = -g.k_q[:, None] * e_q - g.k_w[:, None] * e_w - _dot(q, w_d) * dq - (q * _dot(q, dw_d) - dw_d)
        u = mu + m * a + m * l * _dot(w, w) * q + m * l * jnp.cross(q, X)
        flow = Reduced(z.v_L, a - p.g * E3, e, dq, X)
        return u, flow, (t_d, q_d, dq_d, e_q, e, de)

    def _attitude_ref(self, z, tau, ref, p, frozen, law_out=None, u_extra=None):
        """R_d and W_d = vee(R_d' dR_d/dt), dR_d/dt along the closed loop (zero for "none").
        ``u_extra`` (n, 3) N is added to u_i and held constant (its rate is not fed forward)."""
        u, flow, _ = self._law(z, tau, ref, p, frozen) if law_out is None else law_out
        if u_extra is not None:
            u = u + u_extra
        if self.feedforward == "none":
            return desired_rotation(u), jnp.zeros_like(u)
        _, du = jax.jvp(lambda zz, tt: self._law(zz, tt, ref, p, frozen)[0], (z, tau), (flow, jnp.ones_like(tau)))
        R_d, dR_d = jax.jvp(desired_rotation, (u,), (du,))
        return R_d, vee(jnp.swapaxes(R_d, -1, -2) @ dR_d)

    def __call__(self, t, s: State, ref, p: GeometricParams, mem: GeometricMemory):
        if self.allocate is None or self.feedforward not in FEEDFORWARD:
            raise ValueError("Geometric: call specialise(scenario) first, or give allocate= and feedforward=")
        tau0 = jnp.zeros_like(jnp.asarray(t, dtype=float))
        z = reduced_state(s, mem)
        F_d, ref_tau = self._demand(z, tau0, ref, p)
        frozen = adapt(self.allocate, Allocation, "allocation").freeze(-F_d, p.team, ref_tau)
        law_out = self._law(z, tau0, ref, p, frozen)
        u, flow, (t_d, q_d, dq_d, e_q, e, de) = law_out
        R = rotmat(s.q)
        # What acts on each UAV that the taut-cable law does not model (the hardware gain set):
        # its rotor drag at its desired velocity dx_id = dx_Ld - l_i dq_id, and the integral of its
        # offset e_i = l_i (q_id - q_i) from where the cable should hold it, which carries a steady
        # force on the UAV (the wind's) with the UAV's own thrust. Both are held constant in the
        # attitude feed-forward.
        u_extra = u_drag = None
        if p.drag is not None:
            u_extra = u_drag = rotate_diag(R, p.drag, ref[1] - p.L[:, None] * dq_d)
        if mem.int_eu is not None:
            u_int = -p.m[:, None] * p.gains.k_iq[:, None] * mem.int_eu
            u_extra = u_int if u_extra is None else u_extra + u_int
        if p.observer is not None:
            # The team's external force from its momentum P = sum_i m_i v_i + m_L v_L, in which the
            # cable tensions cancel: dP/dt = sum_i u_i - M g e3 + f_ext. With the drag the law already
            # feeds forward taken as known, f_ext = -sum_i u_drag_i + f_r, a first-order observer,
            # f_hat = w_o (P - xi) with dxi/dt = sum_i (u_i - u_drag_i) - M g e3 + f_hat, gives the rest
            # f_r low-passed at w_o. Each UAV's thrust carries its share of the UAVs' mass of -f_hat
            # (clamped to the thrust room), on top of the drag and the UAV integrals, which settle
            # to what the observer leaves.
            M = jnp.sum(p.m) + p.m_L
            P = jnp.sum(p.m[:, None] * s.v, 0) + p.m_L * s.v_L
            xi = jnp.where(mem.started > 0, mem.xi, P)
            f_hat = p.observer * (P - xi)
            u_obs = -(p.m / jnp.sum(p.m))[:, None] * jnp.clip(f_hat, -p.observer_limit, p.observer_limit)
            u_extra = u_obs if u_extra is None else u_extra + u_obs
        if u_extra is not None:
            u = u + u_extra
        if self.feedforward == "full":
            (R_d, W_d), (_, dW_d) = jax.jvp(lambda zz, tt: self._attitude_ref(zz, tt, ref, p, frozen, None, u_extra),
                                            (z, tau0), (flow, jnp.ones_like(tau0)))
        else:
            R_d, W_d = self._attitude_ref(z, tau0, ref, p, frozen, law_out, u_extra)
            dW_d = jnp.zeros_like(W_d)

        f = jnp.sum(u * body_z(s.q), -1)  # f_i = u_i . R_i e3
        k = p.gains.attitude
        torque = so3_torque(R, s.w, R_d, W_d, dW_d, p.J, k.k_R, k.k_W)
        RdR = jnp.swapaxes(R_d, -1, -2) @ R
        e_R = 0.5 * vee(RdR - jnp.swapaxes(RdR, -1, -2))

        n = p.m.shape[0]
        x_id = ref[0] - p.L[:, None] * q_d
        extra = GeometricSignals(q_d, dq_d, e_q, u, quat_from_rotmat(R_d), W_d, e_R)
        new_mem = GeometricMemory(mem.int_eL + p.dt * e)
        if p.int_limit is not None:  # anti-windup (the hardware gain set)
            new_mem = GeometricMemory(jnp.clip(new_mem.int_eL, -p.int_limit, p.int_limit))
        if p.observer is not None:
            U = jnp.sum(f[:, None] * body_z(s.q), 0)  # the team's thrust, as commanded
            if u_drag is not None:
                U = U - jnp.sum(u_drag, 0)
            new_mem = new_mem._replace(xi=xi + p.dt * (U - M * p.g * E3 + f_hat), started=jnp.ones_like(mem.started))
        if mem.int_eu is not None:
            int_eu = mem.int_eu + p.dt * p.L[:, None] * (q_d - z.q)
            if p.uav_int_limit is not None:
                int_eu = jnp.clip(int_eu, -p.uav_int_limit, p.uav_int_limit)
            new_mem = new_mem._replace(int_eu=int_eu)
        return Inputs(f, torque, jnp.zeros((n, 3)), jnp.zeros(3)), new_mem, ControlOut(ref[0], x_id, t_d, extra)


def geometric_gains(sc) -> GeometricGains:
    """:class:`GeometricGains` from a scenario's ``gains.geometric`` (of its named gain set)."""
    from .._config import per_agent
    from ._gains import resolve

    sc = resolve(sc)
    n = sc.team.n
    f = lambda v: jnp.asarray(np.asarray(v, dtype=float))
    gg = sc.gains.geometric
    return GeometricGains(f(gg.k_x), f(gg.k_v), f(gg.k_i), f(np.full(n, gg.k_q)), f(np.full(n, gg.k_w)),
                          SO3Gains(f(per_agent(gg.k_R, n)), f(per_agent(gg.k_W, n))),
                          f(np.full(n, gg.k_iq)) if gg.k_iq else None)


def geometric_params(sc, plant) -> GeometricParams:
    """:class:`GeometricParams` for a scenario and its plant parameters."""
    if sc.allocation.directions is not None:
        a = np.asarray(sc.allocation.directions, float)
    else:
        a = np.asarray(sc.load.position, float) - np.asarray(sc.team.position, float)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    team = Team(jnp.asarray(a), plant.m_L, plant.g, jnp.asarray(float(sc.allocation.weight)))
    from ._gains import geometric_integral_limit, geometric_uav_integral_limit, resolve

    lim = geometric_integral_limit(sc)
    lim_u = geometric_uav_integral_limit(sc)
    gg, n = resolve(sc).gains.geometric, sc.team.n
    drag = None
    if gg.drag_feedforward:  # the controller's model of the rotor drag (default: the plant's)
        D = sc.controller.uav_drag if sc.controller.uav_drag is not None else sc.aero.uav_drag
        drag = jnp.asarray(np.broadcast_to(np.asarray(D, float), (n, 3)))
    obs, obs_lim = None, None
    if gg.observer > 0:  # bounded by INTEGRAL_SHARE of the team's thrust room, as its integrals are
        from ._gains import geometric_observer_limit

        obs, obs_lim = jnp.asarray(float(gg.observer)), jnp.asarray(geometric_observer_limit(sc))
    return GeometricParams(geometric_gains(sc), plant.m, plant.J, plant.L, plant.m_L, plant.g, team,
                           jnp.asarray(float(sc.sim.control_dt)), None if lim is None else jnp.asarray(lim),
                           None if lim_u is None else jnp.asarray(lim_u), drag, obs, obs_lim)


GEOMETRIC = Geometric()
