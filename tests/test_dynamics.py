"""Plant oracles: statics, conservation laws, constraint, impacts, LCP, convergence order."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slung.dynamics import (
    Params, State, apply_M, at_length, energy, geometry, inputs, momentum, solve_active, solve_lcp, step, tensions,
)

from _fixtures import cone, level_weight_thrust, static_hover

step_j = jax.jit(step)


def run_plant(s, u, p, h, n_steps):
    def body(c, _):
        s2, info = step(c, u, p, h)
        return s2, (s2, info.tension, info.events)

    return jax.jit(lambda s0: jax.lax.scan(body, s0, None, length=n_steps))(s)


@pytest.mark.parametrize("n,theta", [(1, 0.0), (3, np.pi / 6), (5, np.pi / 5), (12, np.pi / 4)])
def test_hover_tensions_equal_statics(n, theta):
    """Symmetric cone at rest: T_i = m_L g / (n cos theta); every acceleration vanishes (1e-10)."""
    s, p = cone(n, theta)
    T_an = 0.225 * 9.81 / (n * np.cos(theta))
    s, u = static_hover(s, p, np.full(n, T_an))
    T, ok = tensions(s, u, p, at_length(s, p))
    assert bool(ok)
    np.testing.assert_allclose(np.asarray(T), T_an, rtol=1e-12)
    s1, _ = step_j(s, u, p, 1e-3)
    np.testing.assert_allclose(np.asarray(s1.x), np.asarray(s.x), atol=1e-12)
    np.testing.assert_allclose(np.asarray(s1.x_L), np.asarray(s.x_L), atol=1e-12)


def test_hover_asymmetric_statics():
    """Unequal tensions chosen at random are recovered when thrusts are set for them."""
    rng = np.random.default_rng(0)
    s, p = cone(4, np.pi / 6)
    x = np.asarray(s.x) + rng.normal(scale=0.05, size=(4, 3))
    x = x / np.linalg.norm(x, axis=1, keepdims=True)  # stay on the sphere of radius L = 1
    s = s._replace(x=jnp.array(x))
    _, alpha, _, _ = geometry(s)
    # tensions that hold the load: sum T_i alpha_i = -m_L g e3 has a 1-parameter family for n = 4
    A = np.asarray(alpha).T
    T0 = np.linalg.lstsq(A, -0.225 * 9.81 * np.array([0, 0, 1.0]), rcond=None)[0]
    null = np.linalg.svd(A)[2][-1]
    T = T0 + 0.05 * null * np.sign(null.sum())
    assert np.all(T > 0)
    s, u = static_hover(s, p, T)
    Tn, _ = tensions(s, u, p, at_length(s, p))
    np.testing.assert_allclose(np.asarray(Tn), T, rtol=1e-10)


def test_energy_conserved_taut_no_drive():
    """Thrust balances only the UAVs' own weight: E = KE + m_L g z_L is conserved (rel 1e-7 over 3 s)."""
    s, p = cone(3, np.pi / 6)
    # a consistent start: the team spins about the vertical through the load and drifts sideways
    spin = jnp.cross(jnp.array([0.0, 0.0, 3.0]), s.x - s.x_L)
    drift = jnp.array([0.4, -0.2, 0.1])
    s = s._replace(v=spin + drift, v_L=drift)
    u = level_weight_thrust(p)
    E0 = float(energy(s, p, include_uav_potential=False))
    sf, (traj, T, ev) = run_plant(s, u, p, 1e-3, 3000)
    assert float(jnp.min(T)) > 0.05  # every cable stayed taut: the oracle applies
    assert int(jnp.sum(ev)) == 0
    E = jax.vmap(lambda x: energy(x, p, include_uav_potential=False))(traj)
    assert float(jnp.max(jnp.abs(E - E0))) / abs(E0) < 1e-7
    # the cable length stays at L_i while taut (1e-9 m)
    r = jnp.linalg.norm(traj.x_L[:, None, :] - traj.x, axis=-1)
    assert float(jnp.max(jnp.abs(r - 1.0))) < 1e-9


def test_momentum_conserved_free_flight_with_taut_impulse():
    """g = 0, no thrust: total momentum is exact through a located taut event (1e-12)."""
    s, p = cone(3, np.pi / 6, g=0.0)
    s = s._replace(x=s.x * 0.8, v_L=jnp.array([0.3, 0.1, -1.5]), v=jnp.array([[0.1, 0, 0.2], [0, 0, 0], [0, -0.3, 0]]))
    u = inputs(jnp.zeros(3), jnp.zeros((3, 3)))
    p0 = np.asarray(momentum(s, p))
    sf, (traj, T, ev) = run_plant(s, u, p, 1e-3, 600)
    assert int(jnp.sum(ev)) >= 1
    P = jax.vmap(lambda x: momentum(x, p))(traj)
    np.testing.assert_allclose(np.asarray(P), np.broadcast_to(p0, P.shape), atol=1e-12)
    r = jnp.linalg.norm(traj.x_L[:, None, :] - traj.x, axis=-1)
    assert float(jnp.max(r - 1.0)) < 1e-9  # no cable ever longer than L


def test_taut_event_is_located_in_time_and_inelastic():
    """Head-on: one UAV and the load separate at 2 m/s from 0.5 m apart (g = 0, no thrust).

    The cable becomes taut at t_e = 0.25 s exactly; afterwards both move with the centre-of-mass
    velocity. Positions after a 1 ms step that straddles t_e match the closed form to 1e-12 m,
    and the energy lost equals 1/2 mu v_rel^2 with mu = m m_L / (m + m_L).
    """
    m, mL = 0.5, 0.225
    p = Params(jnp.array([m]), jnp.array([[0.0232, 0.0232, 0.04]]), jnp.array([1.0]), jnp.array(mL), jnp.array(0.0))
    s = State(jnp.array([[0.0, 0.0, 0.5]]), jnp.array([[0.0, 0.0, 1.5]]), jnp.array([[1.0, 0, 0, 0]]),
              jnp.zeros((1, 3)), jnp.zeros(3), jnp.array([0.0, 0.0, -0.5]))
    u = inputs(jnp.zeros(1), jnp.zeros((1, 3)))
    h = 1e-3
    n_before = 249  # t = 0.249 s: still slack
    s_ = run_plant(s, u, p, h, n_before)[0]
    s1, info = step_j(s_, u, p, 0.0105)  # straddles t_e = 0.25 s, ends at 0.2595 s
    assert int(info.events) == 1
    v_cm = (m * 1.5 + mL * -0.5) / (m + mL)
    t_e, t_end = 0.25, 0.249 + 0.0105
    z_uav_e, z_L_e = 0.5 + 1.5 * t_e, -0.5 * t_e
    np.testing.assert_allclose(float(s1.x[0, 2]), z_uav_e + v_cm * (t_end - t_e), atol=1e-12)
    np.testing.assert_allclose(float(s1.x_L[2]), z_L_e + v_cm * (t_end - t_e), atol=1e-12)
    np.testing.assert_allclose(float(s1.v[0, 2]), v_cm, atol=1e-12)
    dE = float(energy(s_, p) - energy(s1, p))
    mu = m * mL / (m + mL)
    np.testing.assert_allclose(dE, 0.5 * mu * 2.0**2, rtol=1e-12)
    np.testing.assert_allclose(float(info.impulse[0]), mu * 2.0, rtol=1e-12)


def test_cable_never_pushes_and_goes_slack():
    """Free fall with zero thrust: no cable force at all; with the UAV pushed down, the cable goes slack."""
    s, p = cone(3)
    T, _ = tensions(s, inputs(jnp.zeros(3), jnp.zeros((3, 3))), p, at_length(s, p))
    np.testing.assert_allclose(np.asarray(T), 0.0, atol=1e-12)
    u = inputs(jnp.array([0.0, 20.0, 20.0]), jnp.zeros((3, 3)))  # UAV 1 drops, 2 and 3 pull up
    T, _ = tensions(s, u, p, at_length(s, p))
    assert float(T[0]) == 0.0 and float(T[1]) > 0 and float(T[2]) > 0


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


@pytest.mark.parametrize("seed", range(8))
def test_lcp_matches_brute_force(seed):
    """Block pivoting on diag + rank-3 M agrees with enumeration of all 2^n active sets (1e-10)."""
    rng = np.random.default_rng(seed)
    n = 7
    m = rng.uniform(0.3, 1.0, n)
    alpha = rng.normal(size=(n, 3))
    alpha /= np.linalg.norm(alpha, axis=1, keepdims=True)
    m_L = rng.uniform(0.1, 1.0)
    b = rng.normal(size=n)
    K = rng.uniform(size=n) > 0.2
    M = np.diag(1 / m) + alpha @ alpha.T / m_L
    z, ok = solve_lcp(jnp.array(m), jnp.array(m_L), jnp.array(alpha), jnp.array(b), jnp.array(K))
    zb = np.zeros(n)
    zb[K] = _brute_force_lcp(M[np.ix_(K, K)], b[K])
    assert bool(ok)
    np.testing.assert_allclose(np.asarray(z), zb, atol=1e-10)
    np.testing.assert_allclose(np.asarray(apply_M(m, m_L, alpha, z)), M @ np.asarray(z), atol=1e-12)


def _hard_lcp(n, seed):
    """A cable LCP with masses over e^+-5, a load mass over e^-6..e^3, directions clustered about
    a common axis and right-hand sides over e^+-3: some need more than the block iterations."""
    rng = np.random.default_rng(seed)
    m = np.exp(rng.uniform(-5, 5, n))
    alpha = rng.normal(size=(n, 3)) + rng.normal(size=3) * rng.uniform(0, 5)
    alpha /= np.linalg.norm(alpha, axis=1, keepdims=True)
    m_L = np.exp(rng.uniform(-6, 3))
    b = rng.normal(size=n) * np.exp(rng.uniform(-3, 3, n))
    K = rng.uniform(size=n) > 0.1
    return m, m_L, alpha, b, K


# found by a search over 16,000 such problems: these take 13 to 20 iterations in all (block
# principal pivoting cycles on them), against at most 8 for all but 20 of the rest
@pytest.mark.parametrize("n, seed", [(8, 181), (8, 1779), (8, 2161), (12, 1559), (12, 2528)])
def test_lcp_reaches_murtys_fallback_and_solves(n, seed):
    """README and docs/model.md: block principal pivoting switches to Murty's single-pivot rule
    after a few block iterations. On these problems the block iterations alone
    (``max_iter = _BLOCK_ITERS``) do not converge, so the fallback is reached; with it the solve
    converges and agrees with enumeration of all 2^n active sets to 1e-8 of the largest z (these
    matrices are ill-conditioned, masses over e^+-5: measured worst 1.5e-10), and its w = M z - b
    is non-negative and complementary to z (1e-9 of the largest |M| |z| + |b|)."""
    from slung.dynamics._cables import _BLOCK_ITERS

    m, m_L, alpha, b, K = _hard_lcp(n, seed)
    args = (jnp.array(m), jnp.array(m_L), jnp.array(alpha), jnp.array(b), jnp.array(K))
    _, ok_block = solve_lcp(*args, max_iter=_BLOCK_ITERS)
    assert not bool(ok_block)  # block pivoting alone has not found it
    z, ok = solve_lcp(*args)
    M = np.diag(1 / m) + alpha @ alpha.T / m_L
    zb = np.zeros(n)
    zb[K] = _brute_force_lcp(M[np.ix_(K, K)], b[K])
    assert bool(ok)
    np.testing.assert_allclose(np.asarray(z), zb, rtol=0, atol=1e-8 * max(1.0, np.abs(zb).max()))
    z = np.asarray(z)
    w = M @ z - b
    tol = 1e-9 * (np.abs(M) @ np.abs(z) + np.abs(b)).max()
    assert np.all(z >= 0) and np.all(z[~K] == 0) and np.all(w[K] >= -tol) and np.all(np.abs(z * w)[K] <= tol * max(1, z.max()))


def test_woodbury_solve_matches_dense():
    rng = np.random.default_rng(1)
    n = 50
    m, alpha, b = rng.uniform(0.3, 1, n), rng.normal(size=(n, 3)), rng.normal(size=n)
    M = np.diag(1 / m) + alpha @ alpha.T / 0.7
    z = solve_active(jnp.array(m), 0.7, jnp.array(alpha), jnp.array(b), jnp.ones(n))
    np.testing.assert_allclose(np.asarray(z), np.linalg.solve(M, b), rtol=1e-10)


def test_rk4_fourth_order_in_taut_phase():
    """Error at t = 0.4 s against h = T/1280 falls as h^p with fitted p in [3.6, 4.4]."""
    s, p = cone(3)
    s = s._replace(v=jnp.cross(jnp.array([0.0, 0.0, 3.0]), s.x - s.x_L), w=jnp.array([[0.5, -0.2, 0.1]] * 3))
    u = level_weight_thrust(p)._replace(tau=jnp.array([[0.01, 0.0, -0.005]] * 3))

    def integrate(h, k):
        return run_plant(s, u, p, h, k)[0]

    T = 0.4
    ref = integrate(T / 1280, 1280)
    hs = [T / 40, T / 80, T / 160]
    errs = []
    for h in hs:
        sf = integrate(h, int(round(T / h)))
        errs.append(max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(jax.tree_util.tree_leaves(sf),
                                                                     jax.tree_util.tree_leaves(ref))))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 3.6 <= slope <= 4.4, (slope, errs)


def test_rigid_cables_push_and_agree_with_pull_only_while_taut():
    """sim.cables = "rigid": the same statics (1e-12), a negative tension where a cable would
    have to push, and the same trajectory as pull-only when every tension stays positive."""
    s, p = cone(3)
    pr = Params(p.m, p.J, p.L, p.m_L, p.g, "rigid")
    T_an = 0.225 * 9.81 / (3 * np.cos(np.pi / 6))
    s_h, u_h = static_hover(s, p, np.full(3, T_an))
    np.testing.assert_allclose(np.asarray(tensions(s_h, u_h, pr, at_length(s_h, pr))[0]), T_an, rtol=1e-12)
    u = inputs(jnp.array([0.0, 20.0, 20.0]), jnp.zeros((3, 3)))
    T, _ = tensions(s, u, pr, at_length(s, pr))
    assert float(T[0]) < -0.1
    spin = jnp.cross(jnp.array([0.0, 0.0, 3.0]), s.x - s.x_L)
    s = s._replace(v=spin)
    a = run_plant(s, level_weight_thrust(p), p, 1e-3, 500)[0]
    b = run_plant(s, level_weight_thrust(p), pr, 1e-3, 500)[0]
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=1e-9)


@pytest.mark.parametrize("override", [False, True])
def test_settle_is_projection_then_impulse(override):
    """settle (the projection passes and the impulse in one loop) gives what project and then
    impulse on the cables at length give, to 1e-13 (m, m/s, N s); a cable model that overrides
    its projection takes the two functions themselves. The state has one cable
    over length and extending (it takes an impulse), one at length, one slack (none)."""
    from slung.dynamics import PullOnly, impulse, project, settle

    calls = []

    class Own(PullOnly):
        def projection(self, m, m_L, alpha, gap, K):
            calls.append(1)
            return self.tensions(m, m_L, alpha, gap, K)

    s, p = cone(3, np.pi / 6)
    if override:
        p = Params(p.m, p.J, p.L, p.m_L, p.g, cable=Own())
    d = s.x_L - s.x
    x = s.x.at[0].add(-1e-4 * d[0]).at[2].add(0.05 * d[2])  # cable 1 over length, cable 3 slack
    s = s._replace(x=x, v=jnp.array([[0.2, -0.1, 0.3], [0.0, 0.1, 0.4], [0.0, 0.0, 0.0]]),
                   v_L=jnp.array([0.1, 0.0, -0.2]))
    s1, corr1, P1, ok1 = jax.jit(settle)(s, p)
    assert len(calls) == (2 if override else 0)  # the overridden projection is the one used
    ref = jax.jit(lambda s_: project(s_, p))(s)
    s2, P2, ok2 = jax.jit(lambda s_: impulse(s_, p, at_length(s_, p)))(ref[0])
    assert bool(ok1) and bool(ok2) and float(P2[0]) > 0 and float(P2[2]) == 0 and float(ref[1]) > 1e-5
    tol = 1e-13
    for a, b in zip(jax.tree_util.tree_leaves((s1, corr1, P1)), jax.tree_util.tree_leaves((s2, ref[1], P2))):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=tol)
