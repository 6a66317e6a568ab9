"""Rigid-body load oracles: point-mass limit, energy, momentum through impulses, inextensibility,
the rank-6 LCP against enumeration and the Woodbury solve against a dense one."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slung._quaternion import axis_angle, rotmat
from slung.dynamics import Params, State, inputs, step
from slung.dynamics import rigid_body as rb

from _fixtures import cone, level_weight_thrust

step_p = jax.jit(step)
step_b = jax.jit(rb.step)


def run(stepper, s, u, p, h, n_steps):
    def body(c, _):
        s2, info = stepper(c, u, p, h)
        return s2, (s2, info.tension, info.events, info.impulse)

    return jax.jit(lambda s0: jax.lax.scan(body, s0, None, length=n_steps))(s)


def as_body(s, p, r=None, J_L=None, q_L=None, w_L=None):
    n = p.L.shape[0]
    r = jnp.zeros((n, 3)) if r is None else jnp.asarray(r, float)
    J_L = jnp.diag(jnp.array([0.01, 0.02, 0.03])) if J_L is None else jnp.asarray(J_L, float)
    bp = rb.BodyParams(p.m, p.J, p.L, p.m_L, p.g, J_L, r, p.cable)
    return rb.body_state(s, q_L, w_L), bp


def plank(g=9.81, L=1.0, m=0.5, m_L=1.0, tilt=0.3, q_L=None):
    """4 UAVs above the corners of a 1.0 x 0.3 x 0.05 m plank, each cable leaning outwards by
    ``tilt`` rad, every cable at its length."""
    a, b, c = 1.0, 0.3, 0.05
    r = np.array([[a / 2, b / 2, 0.0], [-a / 2, b / 2, 0.0], [-a / 2, -b / 2, 0.0], [a / 2, -b / 2, 0.0]])
    J_L = m_L / 12 * np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    q_L = np.array([1.0, 0, 0, 0]) if q_L is None else np.asarray(q_L)
    R = np.asarray(rotmat(jnp.asarray(q_L)))
    P = (R @ r.T).T
    out = P / np.linalg.norm(P[:, :2], axis=1, keepdims=True) * np.array([1, 1, 0])
    d = np.sin(tilt) * out + np.cos(tilt) * np.array([0, 0, 1.0])
    x = P + L * d
    n = 4
    s = rb.BodyState(jnp.array(x), jnp.zeros((n, 3)), jnp.tile(jnp.array([1.0, 0, 0, 0]), (n, 1)),
                     jnp.zeros((n, 3)), jnp.zeros(3), jnp.zeros(3), jnp.asarray(q_L, float), jnp.zeros(3))
    p = rb.BodyParams(jnp.full(n, m), jnp.tile(jnp.array([0.0232, 0.0232, 0.04]), (n, 1)), jnp.full(n, L),
                      jnp.array(m_L), jnp.array(g), jnp.array(J_L), jnp.array(r))
    return s, p


def _dense_M(p, alpha, c):
    G = np.concatenate([alpha, c], axis=1)
    W = np.zeros((6, 6))
    W[:3, :3] = np.eye(3) / float(p.m_L)
    W[3:, 3:] = np.linalg.inv(np.asarray(p.J_L))
    return np.diag(1 / np.asarray(p.m)) + G @ W @ G.T


# ------------------------------------------------------------------ the point-mass limit


@pytest.mark.slow
@pytest.mark.parametrize("case", ["taut-gravity", "slack-free-flight"])
def test_centred_attachments_equal_point_mass_plant(case):
    """Every r_i = 0 and any inertia: the load's translation and every UAV follow the point-mass
    plant to 1e-9 (m, m/s) over 600 steps of 1 ms, through located taut events in the slack case;
    the load does not turn."""
    if case == "taut-gravity":
        s, p = cone(3, np.pi / 6)
        s = s._replace(v=jnp.cross(jnp.array([0.0, 0.0, 2.0]), s.x - s.x_L) + 0.3, v_L=jnp.array([0.3, 0.3, 0.3]))
        u = level_weight_thrust(p)
    else:
        s, p = cone(3, np.pi / 6, g=0.0)
        s = s._replace(x=s.x * 0.8, v_L=jnp.array([0.3, 0.1, -1.5]),
                       v=jnp.array([[0.1, 0, 0.2], [0, 0, 0], [0, -0.3, 0]]))
        u = inputs(jnp.zeros(3), jnp.zeros((3, 3)))
    J_L = np.array([[0.02, 0.003, -0.001], [0.003, 0.05, 0.002], [-0.001, 0.002, 0.04]])
    sb, pb = as_body(s, p, J_L=J_L)
    _, (tp, Tp, evp, _) = run(step, s, u, p, 1e-3, 600)
    _, (tb, Tb, evb, _) = run(rb.step, sb, u, pb, 1e-3, 600)
    if case == "slack-free-flight":
        assert int(jnp.sum(evp)) >= 1
    np.testing.assert_array_equal(np.asarray(evp), np.asarray(evb))
    for f in ("x", "v", "x_L", "v_L"):
        np.testing.assert_allclose(np.asarray(getattr(tb, f)), np.asarray(getattr(tp, f)), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(Tb), np.asarray(Tp), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(tb.q_L), np.broadcast_to([1.0, 0, 0, 0], tb.q_L.shape), atol=1e-12)
    np.testing.assert_allclose(np.asarray(tb.w_L), 0.0, atol=1e-12)


# ------------------------------------------------------------------ conservation and constraint


@pytest.mark.slow
def test_energy_conserved_every_cable_taut_no_input():
    """A plank on 4 cables at its corners, UAVs level with thrust equal to their own weight (so
    the thrust does no net work: the UAVs feel only their cables), the team drifting and
    spinning: E = KE (translation and rotation) + m_L g z_L is conserved to 1e-7 relative over
    2 s of 1 ms steps, every cable stays taut (no event), and the cable lengths stay at L to
    1e-9 m."""
    s, p = plank(tilt=0.25)
    spin = jnp.array([0.0, 0.0, 1.0])
    drift = jnp.array([0.3, -0.2, 0.1])
    P = rb.attachments(s, p)[0]
    s = s._replace(v=jnp.cross(spin, s.x - s.x_L) + drift, v_L=drift, w_L=spin)
    # a consistent start: every cable's extension rate is zero
    s, _ = rb.project(s, p)
    s, _, _ = rb.impulse(s, p, jnp.ones(4, bool))
    u = level_weight_thrust(p)
    E0 = float(rb.energy(s, p, include_uav_potential=False))
    _, (traj, T, ev, _) = run(rb.step, s, u, p, 1e-3, 2000)
    assert float(jnp.min(T)) > 0.05
    assert int(jnp.sum(ev)) == 0
    assert float(jnp.max(jnp.abs(traj.w_L))) > 0.5  # the plank turns: the rotational terms are in play
    E = jax.vmap(lambda x: rb.energy(x, p, include_uav_potential=False))(traj)
    assert float(jnp.max(jnp.abs(E - E0))) / abs(E0) < 1e-7
    dist = jax.vmap(lambda x: rb.geometry(x, p)[0])(traj)
    assert float(jnp.max(jnp.abs(dist - 1.0))) < 1e-9
    del P


def _free_flight_plank():
    """g = 0, no thrust: the UAVs start inside their cables' reach and fly apart from a turning plank."""
    s, p = plank(g=0.0, tilt=0.4)
    rng = np.random.default_rng(3)
    x = s.x_L + (s.x - s.x_L) * 0.85
    s = s._replace(x=x, v=jnp.array(rng.normal(scale=0.6, size=(4, 3))), v_L=jnp.array([0.2, -0.1, -0.8]),
                   w_L=jnp.array([0.5, -1.0, 0.8]))
    return s, p


def test_momentum_kept_through_an_impulse():
    """One inelastic impulse on cables at length with extension rates: the total linear and
    angular momentum (about the world origin, orbital and spin) change by at most 1e-13 of
    their size; afterwards no cable extends (1e-12 m/s) and the impulses are complementary to
    the extension rates."""
    s, p = plank(g=0.0, tilt=0.3, q_L=axis_angle(jnp.array([0.3, 0.5, 0.81]) / np.linalg.norm([0.3, 0.5, 0.81]), 0.7))
    rng = np.random.default_rng(7)
    s = s._replace(v=jnp.array(rng.normal(size=(4, 3))), v_L=jnp.array([0.1, 0.2, -1.0]),
                   w_L=jnp.array([1.0, -2.0, 0.5]))
    K = jnp.ones(4, bool)
    lin0, ang0 = rb.momentum(s, p)
    rdot0 = np.asarray(rb.geometry(s, p)[3])
    assert np.any(rdot0 > 0.05) and np.any(rdot0 < -0.05)  # some extend, some do not
    s1, P, ok = rb.impulse(s, p, K)
    assert bool(ok)
    lin1, ang1 = rb.momentum(s1, p)
    np.testing.assert_allclose(np.asarray(lin1), np.asarray(lin0), rtol=0, atol=1e-13 * float(jnp.linalg.norm(lin0) + 1))
    np.testing.assert_allclose(np.asarray(ang1), np.asarray(ang0), rtol=0, atol=1e-13 * float(jnp.linalg.norm(ang0) + 1))
    rdot1 = np.asarray(rb.geometry(s1, p)[3])
    P = np.asarray(P)
    assert np.all(P >= 0) and np.all(rdot1 <= 1e-12) and np.all(np.abs(P * rdot1) <= 1e-12)
    assert np.sum(P > 0) >= 1


@pytest.mark.slow
def test_momentum_kept_through_located_taut_events():
    """Free flight (g = 0, no thrust) through located taut events (29 in 0.4 s, the cables snapping
    taut and slack again at the plank's corners; more than a hundred before a cable within 1e-6 of
    its length counted as taut, the rocking between corner pairs then being a new event each
    time): impulses in at least 20 steps, linear momentum to 1e-12
    kg m/s and angular momentum about the origin to 1e-11 kg m^2/s (measured 3e-13); no cable
    ever longer than L (1e-9 m). Every crossing is located here (no ``event_limit``): a step with
    more crossings than it resolves projects an unlocated one, which moves the angular momentum
    by the projection's size times the speeds (1e-7 at the first such step, at 0.417 s)."""
    s, p = _free_flight_plank()
    u = inputs(jnp.zeros(4), jnp.zeros((4, 3)))
    lin0, ang0 = rb.momentum(s, p)

    def body(c, _):
        s2, info = rb.step(c, u, p, 1e-3)
        return s2, (s2, info)

    _, (traj, info) = jax.jit(lambda s0: jax.lax.scan(body, s0, None, length=400))(s)
    assert int(jnp.sum(info.events)) >= 20 and int(jnp.sum(jnp.max(info.impulse, -1) > 0)) >= 20
    assert not bool(jnp.any(info.event_limit))
    lin, ang = jax.vmap(lambda x: rb.momentum(x, p))(traj)
    np.testing.assert_allclose(np.asarray(lin), np.broadcast_to(lin0, lin.shape), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(ang), np.broadcast_to(ang0, ang.shape), rtol=0, atol=1e-11)
    dist = jax.vmap(lambda x: rb.geometry(x, p)[0])(traj)
    assert float(jnp.max(dist - 1.0)) < 1e-9


@pytest.mark.slow
def test_inextensibility_drift_bounded_under_thrust():
    """A plank lifted by 4 level UAVs with unequal thrusts above their weight (it accelerates up
    and turns, every cable taut): each cable stays at its length to 1e-9 m over 0.8 s of 1 ms
    steps, the projection's correction per step stays under 1e-9 m and the load's quaternion
    stays unit to 1e-14. (Left uncontrolled for longer, the plank swings over and the cables go
    slack and taut in bursts of more crossings than a step resolves.)"""
    s, p = plank(tilt=0.3)
    u = inputs(jnp.array([9.0, 8.0, 7.5, 8.5]), jnp.zeros((4, 3)))

    def body(c, _):
        s2, info = rb.step(c, u, p, 1e-3)
        return s2, (s2, info.tension, info.correction, info.event_limit)

    _, (traj, T, corr, lim) = jax.jit(lambda s0: jax.lax.scan(body, s0, None, length=800))(s)
    assert float(jnp.min(T)) > 0.5 and not bool(jnp.any(lim))
    dist = np.asarray(jax.vmap(lambda x: rb.geometry(x, p)[0])(traj))
    assert np.max(np.abs(dist - 1.0)) < 1e-9
    assert float(jnp.max(corr)) < 1e-9
    assert float(jnp.max(jnp.abs(traj.w_L))) > 0.05  # it turns
    q_norm = np.linalg.norm(np.asarray(traj.q_L), axis=-1)
    np.testing.assert_allclose(q_norm, 1.0, atol=1e-14)


# ------------------------------------------------------------------ the cable LCP


def _brute_force_lcp(M, b):
    n = len(b)
    for mask in itertools.product([0, 1], repeat=n):
        S = np.array(mask, bool)
        z = np.zeros(n)
        if S.any():
            z[S] = np.linalg.solve(M[np.ix_(S, S)], b[S])
        w = M @ z - b
        if np.all(z >= -1e-12) and np.all(w[~S] >= -1e-12):
            return z
    raise AssertionError("no solution")


def _random_body(seed, n):
    rng = np.random.default_rng(seed)
    m = rng.uniform(0.3, 1.0, n)
    A = rng.normal(size=(3, 3))
    J_L = A @ A.T * 0.05 + 0.01 * np.eye(3)
    r = rng.normal(scale=0.4, size=(n, 3))
    p = rb.BodyParams(jnp.array(m), jnp.ones((n, 3)) * 0.02, jnp.ones(n), jnp.array(rng.uniform(0.1, 1.0)),
                      jnp.array(9.81), jnp.array(J_L), jnp.array(r))
    alpha = rng.normal(size=(n, 3))
    alpha /= np.linalg.norm(alpha, axis=1, keepdims=True)
    c = np.cross(r, alpha)  # c_i = r_i x beta_i, with the load level (R = I): beta = alpha
    return p, alpha, c, rng


@pytest.mark.parametrize("seed", range(8))
def test_rigid_lcp_matches_enumeration(seed):
    """Block pivoting on diag + rank-6 M agrees with enumeration of all 2^n active sets (1e-10),
    and ``apply_M`` is the dense product (1e-12)."""
    n = 7
    p, alpha, c, rng = _random_body(seed, n)
    b = rng.normal(size=n)
    K = rng.uniform(size=n) > 0.2
    M = _dense_M(p, alpha, c)
    z, ok = rb.solve_lcp(p, jnp.array(alpha), jnp.array(c), jnp.array(b), jnp.array(K))
    zb = np.zeros(n)
    zb[K] = _brute_force_lcp(M[np.ix_(K, K)], b[K])
    assert bool(ok)
    np.testing.assert_allclose(np.asarray(z), zb, atol=1e-10)
    np.testing.assert_allclose(np.asarray(rb.apply_M(p, jnp.array(alpha), jnp.array(c), z)), M @ np.asarray(z),
                               atol=1e-12)


def test_rigid_woodbury_solve_matches_dense():
    """The O(n) active-set solve (one 6 x 6 system) equals the dense solve on that set (1e-10)."""
    n = 40
    p, alpha, c, rng = _random_body(11, n)
    b = rng.normal(size=n)
    s = (rng.uniform(size=n) > 0.3).astype(float)
    M = _dense_M(p, alpha, c)
    S = s > 0
    zd = np.zeros(n)
    zd[S] = np.linalg.solve(M[np.ix_(S, S)], b[S])
    z = rb.solve_active(p, jnp.array(alpha), jnp.array(c), jnp.array(b), jnp.array(s))
    np.testing.assert_allclose(np.asarray(z), zd, rtol=0, atol=1e-10 * max(1, np.abs(zd).max()))


def test_static_plank_tensions_hold_the_load():
    """A level plank hanging at rest: the tensions found by the plant balance its weight and
    its moments (sum T_i alpha_i = m_L g e3 and sum r_i x T_i alpha_i = 0, to 1e-10), and with
    thrusts set to them nothing accelerates (1e-10 m after one 1 ms step)."""
    s, p = plank(tilt=0.3)
    K = jnp.ones(4, bool)
    u0 = level_weight_thrust(p)
    T, ok = rb.tensions(s, u0, p, K)
    _, alpha, *_ = rb.geometry(s, p)
    # thrusts that give each UAV its cable's pull as well: f R e3 = m g e3 - T alpha
    Tn = np.asarray(T)
    a = np.asarray(alpha)
    A = np.concatenate([a.T, np.cross(np.asarray(p.r), a).T])
    # the symmetric statics: sum T alpha = -m_L g e3 (alpha points down towards the load)
    T_st = np.linalg.lstsq(A, np.r_[-float(p.m_L) * 9.81 * np.array([0, 0, 1.0]), np.zeros(3)], rcond=None)[0]
    assert np.all(T_st > 0)
    vec = np.asarray(p.m)[:, None] * 9.81 * np.array([0, 0, 1.0]) - T_st[:, None] * a
    f = np.linalg.norm(vec, axis=1)
    uh = vec / f[:, None]
    cq = np.sqrt(2 * uh[:, 2] + 2)
    q = np.stack([0.5 * cq, -uh[:, 1] / cq, uh[:, 0] / cq, np.zeros_like(cq)], 1)
    s = s._replace(q=jnp.array(q))
    u = inputs(f, np.zeros((4, 3)))
    T, ok = rb.tensions(s, u, p, K)
    assert bool(ok)
    np.testing.assert_allclose(np.asarray(T), T_st, rtol=1e-10)
    s1, _ = step_b(s, u, p, 1e-3)
    np.testing.assert_allclose(np.asarray(s1.x), np.asarray(s.x), atol=1e-10)
    np.testing.assert_allclose(np.asarray(s1.x_L), np.asarray(s.x_L), atol=1e-10)
    np.testing.assert_allclose(np.asarray(s1.q_L), np.asarray(s.q_L), atol=1e-10)
    del Tn
