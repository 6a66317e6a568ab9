"""Oracles for the SO(3) attitude law and the geometric (Lee et al.) controller.

The closed loops run on a small harness of their own: the plant's ``slung.dynamics.step`` in
a ``jax.lax.scan``, one RK4 step per 1 ms control period, as the simulator does.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import slung
from slung._quaternion import axis_angle, qdot, qmul, rotmat
from slung.control._geometric import Geometric, desired_rotation, geometric_params
from slung.control._hierarchical import Gains, attitude_torque
from slung.control._so3 import (SO3Gains, attitude_errors, error_function, hat, quat_from_rotmat, so3_attitude_torque,
                                so3_torque)
from slung.dynamics import step
from slung.sim import build
from slung.reference import derivatives, spiral, spiral_params

from _fixtures import cone

J = jnp.array([0.0232, 0.0232, 0.04])


def _random_rotations(k, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return jnp.asarray(q), rotmat(jnp.asarray(q))


# ---------------------------------------------------------------------------------- SO(3) errors

def test_errors_vanish_on_the_desired_motion():
    _, R_d = _random_rotations(8, 1)
    rng = np.random.default_rng(2)
    W_d = jnp.asarray(rng.normal(size=(8, 3)))
    W = jnp.einsum("kji,kjl,kl->ki", R_d, R_d, W_d)  # R' R_d W_d with R = R_d
    e_R, e_W = attitude_errors(R_d, W, R_d, W_d)
    assert float(jnp.max(jnp.abs(e_R))) < 1e-15
    assert float(jnp.max(jnp.abs(e_W))) < 1e-14
    assert float(jnp.max(jnp.abs(error_function(R_d, R_d)))) < 1e-15


def test_e_R_is_sin_theta_times_the_axis():
    """For R = R_d exp(theta hat(a)): e_R = sin(theta) a and Psi = 1 - cos(theta) (to 1e-14)."""
    _, R_d = _random_rotations(6, 3)
    rng = np.random.default_rng(4)
    a = rng.normal(size=(6, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    theta = np.array([0.1, 0.7, 1.2, np.pi / 2, 2.5, 3.0])
    R_err = rotmat(axis_angle(jnp.asarray(a), jnp.asarray(theta)))
    R = R_d @ R_err
    e_R, _ = attitude_errors(R, jnp.zeros((6, 3)), R_d, jnp.zeros((6, 3)))
    np.testing.assert_allclose(np.asarray(e_R), np.sin(theta)[:, None] * a, atol=1e-14)
    np.testing.assert_allclose(np.asarray(error_function(R, R_d)), 1 - np.cos(theta), atol=1e-14)
    # hat and the quaternion conversion used by the controller's log
    v = jnp.asarray(rng.normal(size=3))
    w = jnp.asarray(rng.normal(size=3))
    np.testing.assert_allclose(np.asarray(hat(v) @ w), np.cross(v, w), atol=1e-15)
    q, Rr = _random_rotations(50, 5)
    q_back = quat_from_rotmat(Rr)
    q_pos = jnp.where(q[:, :1] < 0, -q, q)
    np.testing.assert_allclose(np.asarray(q_back), np.asarray(q_pos), atol=1e-12)


def test_so3_torque_matches_the_quaternion_law_near_the_set_point():
    """With k_R = K_d rho / 2 and k_W = K_d (the default) both laws have the same linearisation;
    q and -q give the same SO(3) torque (no unwinding)."""
    rho, Kd = 62.5, 16.0
    g = Gains(*[jnp.zeros(3)] * 3, *[jnp.zeros((1, 3))] * 3, jnp.full((1, 3), rho), jnp.full((1, 3), Kd),
              jnp.zeros((1, 3)), jnp.ones((1, 3)))
    k = SO3Gains(jnp.full((1, 3), Kd * rho / 2), jnp.full((1, 3), Kd))
    q_d = axis_angle(jnp.array([[0.3, -0.4, 0.866]]) / np.linalg.norm([0.3, -0.4, 0.866]), jnp.array([0.4]))
    dq = axis_angle(jnp.array([[0.0, 0.6, 0.8]]), jnp.array([1e-5]))
    q = qmul(q_d, dq)
    w = jnp.array([[1e-5, -2e-5, 0.5e-5]])
    w_d = jnp.zeros((1, 3))
    t_q = attitude_torque(q, w, q_d, w_d, g)
    t_s = so3_attitude_torque(q, w, q_d, w_d, J[None], k)
    np.testing.assert_allclose(np.asarray(t_s), np.asarray(t_q), rtol=1e-4, atol=1e-12)
    np.testing.assert_allclose(np.asarray(so3_attitude_torque(-q, w, q_d, w_d, J[None], k)), np.asarray(t_s),
                               atol=1e-15)


def _rigid_body(R_d_of, k_R, k_W, q0, T=2.0, h=1e-3, feedforward=True, W0=jnp.zeros(3)):
    """A single rigid body J dW/dt + W x JW = tau under the SO(3) law, RK4 with a fixed step h.

    ``R_d_of(t)`` is the desired rotation; W_d and dW_d are its exact derivatives (forward mode)."""
    def ref(t):
        R, dR = jax.jvp(R_d_of, (t,), (jnp.ones_like(t),))
        W = jnp.stack([(R.T @ dR)[2, 1], (R.T @ dR)[0, 2], (R.T @ dR)[1, 0]])
        return R, W

    def ref_d(t):
        (R, W), (_, dW) = jax.jvp(ref, (t,), (jnp.ones_like(t),))
        return R, W, dW

    def field(y, t):
        q, W = y
        R_d, W_d, dW_d = ref_d(t)
        c = 1.0 if feedforward else 0.0
        tau = so3_torque(rotmat(q), W, R_d, c * W_d, c * dW_d, J, k_R, k_W)
        return qdot(q, W), (tau - jnp.cross(W, J * W)) / J

    def rk4(y, t):
        add = lambda y_, k_, c: jax.tree_util.tree_map(lambda a, b: a + c * b, y_, k_)
        k1 = field(y, t)
        k2 = field(add(y, k1, h / 2), t + h / 2)
        k3 = field(add(y, k2, h / 2), t + h / 2)
        k4 = field(add(y, k3, h), t + h)
        q, W = jax.tree_util.tree_map(lambda a, b, c, d, e: a + h / 6 * (b + 2 * c + 2 * d + e), y, k1, k2, k3, k4)
        return q / jnp.linalg.norm(q), W

    def body(y, k):
        t = k * h
        return rk4(y, t), error_function(rotmat(y[0]), R_d_of(t))

    _, psi = jax.jit(lambda y: jax.lax.scan(body, y, jnp.arange(int(round(T / h)))))((q0, W0))
    return np.arange(psi.shape[0]) * h, np.asarray(psi)


@pytest.mark.slow
def test_so3_law_converges_exponentially_from_a_90_degree_error():
    """Psi = 1/2 tr(I - R_d'R) from 1 (90 deg) decreases monotonically and, after 0.3 s, at the
    rate of the linearised loop J th'' + k_W th' + k_R th = 0: Psi ~ th^2 / 2 decays at twice its
    slowest rate (within 10 %)."""
    k_R, k_W = 2.0, 0.5  # N m/rad, N m s/rad: a slow, overdamped loop on J_xx = 0.0232
    q0 = axis_angle(jnp.array([1.0, 1.0, 0.0]) / np.sqrt(2), jnp.asarray(np.pi / 2))
    t, psi = _rigid_body(lambda t: jnp.eye(3), jnp.full(3, k_R), jnp.full(3, k_W), q0, T=2.0)
    assert psi[0] == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(psi) <= 1e-15)
    roots = np.roots([J[0], k_W, k_R])
    assert np.all(np.isreal(roots))
    rate = 2 * np.min(np.abs(roots.real))  # slowest decay of Psi, 1/s
    sl = (t >= 0.3) & (t <= 1.5)
    slope = np.polyfit(t[sl], np.log(psi[sl]), 1)[0]
    assert slope == pytest.approx(-rate, rel=0.10)
    assert psi[-1] < 1e-5


def test_so3_law_tracks_a_moving_attitude_exactly_with_its_feed_forward():
    """With W_d and dW_d the desired motion is an exact solution of the closed loop: started on it,
    Psi stays at round-off (the RK4 error); without them it does not."""
    def R_d_of(t):  # yaw 0.8 sin(t) after a steady pitch at 0.5 rad/s
        q = qmul(axis_angle(jnp.array([0.0, 0, 1]), 0.8 * jnp.sin(t)), axis_angle(jnp.array([0.0, 1, 0]), 0.5 * t))
        return rotmat(q)

    W0 = jnp.array([0.0, 0.5, 0.8])  # R_d(0) = I and W_d(0) = [0, 0.5, 0.8] rad/s
    k = (jnp.full(3, 500.0), jnp.full(3, 16.0))
    _, psi_ff = _rigid_body(R_d_of, *k, jnp.array([1.0, 0, 0, 0]), T=1.0, W0=W0)
    _, psi_no = _rigid_body(R_d_of, *k, jnp.array([1.0, 0, 0, 0]), T=1.0, W0=W0, feedforward=False)
    assert np.max(np.abs(psi_ff)) < 1e-12
    assert np.max(psi_no) > 1e-5


# ---------------------------------------------------------------------------------- harness

def _closed_loop(ctrl, plant, s0, params, mem0, ref_params, dt, steps):
    """The plant's ``step`` in a ``lax.scan`` under ``ctrl``; returns the last state and per-step
    (load error norm, tensions, thrusts, state)."""
    def one(c, k):
        s, mem = c
        t = k * dt
        ref = derivatives(lambda tt: spiral(tt, ref_params), t, 4)
        u, mem, out = ctrl(t, s, ref, params, mem)
        s2, info = step(s, u, plant, dt)
        return (s2, mem), (jnp.linalg.norm(s.x_L - out.x_Ld), info.tension, u.f, s)

    (s, _), rows = jax.jit(lambda s_, m_: jax.lax.scan(one, (s_, m_), jnp.arange(steps)))(s0, mem0)
    return s, jax.tree_util.tree_map(np.asarray, rows)


def test_geometric_hover_holds_the_closed_form_equilibrium():
    """A symmetric 30 deg cone holding a hover reference, started at the closed-form equilibrium
    (tensions T = m_L g / (n cos theta), thrust vectors m g e3 - T alpha_i, the controller's
    b1d = e1 attitude), stays there for 1 s: tensions within relative 1e-9 of T, load and UAVs
    within 1e-9 m of where they started, thrusts within relative 1e-9 of |m g e3 - T alpha_i|."""
    n, th, m, m_L, g = 4, np.pi / 6, 0.5, 0.3, 9.81
    s0, plant = cone(n=n, theta=th, m=m, m_L=m_L, g=g)
    sc = slung.scenarios.get("ring", n=n)  # only for the default gains
    params = geometric_params(sc, plant)
    alpha = np.asarray((s0.x_L - s0.x) / np.linalg.norm(s0.x_L - s0.x, axis=1)[:, None])
    # min-norm with a huge off-direction weight splits F along the nominal directions a_i = alpha_i
    params = params._replace(team=params.team._replace(a=jnp.asarray(alpha), weight=jnp.asarray(1e12)))
    ctrl = Geometric(allocate=slung.allocation.min_norm, feedforward="rate")
    T_exact = m_L * g / (n * np.cos(th))
    u_eq = m * g * np.array([0, 0, 1.0]) - T_exact * alpha
    s0 = s0._replace(q=quat_from_rotmat(desired_rotation(jnp.asarray(u_eq))))
    ref_p = spiral_params(center=(0.0, 0.0, 0.0), radius=0.0, period=10.0, climb_rate=0.0)
    s, (err, T, f, _) = _closed_loop(ctrl, plant, s0, params, ctrl.init(sc, plant)[1], ref_p, 1e-3, 1000)
    np.testing.assert_allclose(T, T_exact, rtol=1e-9)
    np.testing.assert_allclose(f, np.broadcast_to(np.linalg.norm(u_eq, axis=1), f.shape), rtol=1e-9)
    assert np.max(err) < 1e-9
    assert np.max(np.abs(np.asarray(s.x) - np.asarray(s0.x))) < 1e-9


@pytest.mark.slow
def test_geometric_tracks_paper_smooth_through_the_registry():
    """3 s of paper-smooth with ``controller.law = "geometric"`` and its default gains: the load
    error stays below 8 mm (the start, where agent 3's cable is 0.85 deg off the paper's split,
    costs 5.5 mm), is below 0.5 mm over the last 0.5 s, and every cable stays taut."""
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 3.0, "controller.law": "geometric"})
    r = slung.simulate(sc)
    assert r.status == "ok"
    err = np.linalg.norm(np.asarray(r.log.state.x_L) - np.asarray(r.log.x_Ld), axis=1)
    assert err.size == 3000
    # measured 5.53 mm and 0.483 mm (scripts/closed_loop_bounds.py, AMD EPYC): 1.45 x and 1.04 x;
    # rounding moves these by far less than the margin, the controller's changes would not
    assert np.max(err) < 8e-3
    assert np.max(err[-500:]) < 5e-4
    assert r.metrics["slack"]["total_time"] == 0.0
    assert r.metrics["tension"]["min"] > 0.1
    assert isinstance(r.log.extra, slung.control.GeometricSignals)


def test_so3_attitude_law_swaps_into_the_paper_controller():
    """``gains.attitude.law = "so3"`` changes only the attitude layer: the same desired attitudes
    q_id as the paper's controller at t = 0, other torques, and paper-smooth still tracks
    (1.5 s: load error below 2 mm)."""
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 1.5})
    r = slung.simulate(sc.updated(**{"gains.attitude.law": "so3"}))
    assert r.status == "ok"
    assert r.metrics["load_error"]["all"]["max"] < 2e-3
    from slung.sim import build

    b_q, b_s = build(sc), build(sc.updated(**{"gains.attitude.law": "so3"}))
    assert isinstance(b_s.control.attitude, SO3Gains)
    ref = derivatives(lambda tt: b_q.reference(tt, b_q.ref), 0.0, 4)
    s0 = b_q.state0._replace(q=axis_angle(jnp.array([1.0, 0, 0]), jnp.full((3,), 0.05)))
    u_q, _, o_q = jax.jit(b_q.controller)(0.0, s0, ref, b_q.control, b_q.memory0)
    u_s, _, o_s = jax.jit(b_s.controller)(0.0, s0, ref, b_s.control, b_s.memory0)
    np.testing.assert_allclose(np.asarray(o_s.extra.q_d), np.asarray(o_q.extra.q_d), atol=1e-15)
    np.testing.assert_allclose(np.asarray(u_s.f), np.asarray(u_q.f), atol=1e-15)
    assert float(jnp.max(jnp.abs(u_s.tau - u_q.tau))) > 1e-3


def test_geometric_gains_are_validated():
    sc = slung.scenarios.get("paper-smooth")
    with pytest.raises(slung.ConfigError, match=r"^gains\.geometric\.k_q: "):
        sc.updated(**{"gains.geometric.k_q": -1.0})
    with pytest.raises(slung.ConfigError, match=r"^gains\.geometric\.k_x: "):
        sc.updated(**{"gains.geometric.k_x": [1.0, 2.0]})
    with pytest.raises(slung.ConfigError, match=r"^gains\.geometric\.feedforward"):
        sc.updated(**{"gains.geometric.feedforward": "some"})
    with pytest.raises(slung.ConfigError, match=r"^gains\.attitude\.k_R: "):
        sc.updated(**{"gains.attitude.k_R": [1.0, float("nan"), 1.0]})


@pytest.mark.slow
def test_geometric_law_with_a_constrained_allocation_solves_one_qp_per_period():
    """The geometric law differentiates its split up to three times; with ``qp`` the active set
    is found once per period (``Allocation.freeze``) and every derivative holds it fixed, so the
    lowered control step holds the dual active-set method's two loops once, plus the Cholesky
    loops of the polishes that choose the set: 19 ``while`` ops in all. The held polish that is
    differentiated solves with LAPACK (``_spd_solve_held``); with the loop Cholesky there too, its
    three derivative orders made 47 (and 84 when each derivative ran the method), and the 0.2 s
    run's program took 129 s of CPU to compile instead of 29 s."""
    import re

    sc = slung.scenarios.get("paper-smooth").updated(**{"controller.law": "geometric", "allocation.method": "qp",
                                                        "sim.duration": 0.2})
    b = build(sc)
    f = lambda s, p, m: b.controller(jnp.asarray(0.0), s, jnp.zeros((5, 3)), p, m)  # noqa: E731
    text = jax.jit(f).lower(b.state0, b.control, b.memory0).as_text()
    assert len(re.findall("stablehlo.while", text)) <= 20
