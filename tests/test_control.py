"""Controller oracles: attitude maps, derivatives against finite differences, allocation, errata."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import slung
from slung import allocation
from slung._quaternion import qconj, qmul, rotmat
from slung.sim import build
from slung.control import desired_attitude, desired_rate


def _uhat(t):
    v = jnp.array([0.3 * jnp.sin(2 * t), -0.2 * jnp.cos(3 * t) + 0.1, 1.0])
    return v / jnp.linalg.norm(v)


@pytest.mark.parametrize("t", [0.1, 0.7, 1.3])
def test_desired_attitude_and_rate(t):
    """q_d takes e3 to hat-u (1e-15), and Omega_d equals 2 vec(q_d* (x) dq_d/dt) by finite differences (1e-8)."""
    u = _uhat(t)
    q = desired_attitude(u)
    np.testing.assert_allclose(np.asarray(rotmat(q) @ jnp.array([0, 0, 1.0])), np.asarray(u), atol=1e-15)
    h = 1e-5
    dq = (desired_attitude(_uhat(t + h)) - desired_attitude(_uhat(t - h))) / (2 * h)
    w_fd = 2 * qmul(qconj(q), dq)[1:]
    du = (_uhat(t + h) - _uhat(t - h)) / (2 * h)
    np.testing.assert_allclose(np.asarray(desired_rate(u, du)), np.asarray(w_fd), atol=1e-8)


def _printed_omegad(u, du):
    """`omegad` exactly as printed (with hat-u_id throughout, erratum 3's first half)."""
    u1, u2, u3 = u
    d1, d2, d3 = du
    return jnp.stack([-d2 + d3 * u2 / (u3 + 1), d1 - d3 * u1 / (u3 + 1), (u1 * d2 - u2 * d1) / (u3 + 1)])


@pytest.mark.parametrize("t", [0.1, 0.7, 1.3])
def test_printed_omegad_is_the_world_frame_rate(t):
    """Erratum 3 witnessed: by finite differences of q_d (1e-8), the printed `omegad` equals the
    world-frame rate 2 vec(dq_d (x) q_d*) = R_d Omega_d, and slung's desired_rate the body-frame
    2 vec(q_d* (x) dq_d); the two differ (their third components have opposite signs)."""
    u = _uhat(t)
    q = desired_attitude(u)
    h = 1e-5
    dq = (desired_attitude(_uhat(t + h)) - desired_attitude(_uhat(t - h))) / (2 * h)
    du = (_uhat(t + h) - _uhat(t - h)) / (2 * h)
    world = 2 * qmul(dq, qconj(q))[1:]
    body = 2 * qmul(qconj(q), dq)[1:]
    np.testing.assert_allclose(np.asarray(_printed_omegad(u, du)), np.asarray(world), atol=1e-8)
    np.testing.assert_allclose(np.asarray(desired_rate(u, du)), np.asarray(body), atol=1e-8)
    np.testing.assert_allclose(np.asarray(rotmat(q) @ body), np.asarray(world), atol=1e-8)
    assert abs(float(world[2] - body[2])) > 1e-3


def _integral_signals(t):
    """Smooth test signals I(t) for the PID integrals (m s), load and 3 UAVs."""
    I_L = jnp.array([0.01 * jnp.sin(1.3 * t), 0.02 * jnp.cos(0.7 * t), 0.005 * t**2])
    k = jnp.arange(1.0, 4.0)[:, None]
    I = 0.01 * jnp.stack([jnp.sin(k[:, 0] * t), jnp.cos(0.5 * k[:, 0] * t), jnp.sin(0.3 * t + k[:, 0])], 1)
    return I_L, I


def _nth(f, t, k):
    for _ in range(k):
        f = (lambda g: (lambda tt: jax.jvp(g, (tt,), (1.0,))[1]))(f)
    return f(t)


@pytest.mark.parametrize("warp", [0.0, 4.0, 0.37])
def test_spiral_closed_form_derivatives_match_forward_mode(warp):
    """The spiral's closed-form derivatives (Faa di Bruno through the time warp) equal four nested
    jvp of the spiral itself: to 1e-12 of each order's largest magnitude, on a grid that
    crosses the end of the warp, and at t = 0 and t = T_w exactly."""
    from slung.reference import derivatives, reference_derivatives, spiral, spiral_params

    p = spiral_params((0.3, -0.2, 1.0), 1.3, 5.0, 0.1, warp)
    ts = np.concatenate([np.linspace(0.0, 12.0, 241), [warp, warp - 1e-9, warp + 1e-9]])
    ts = ts[ts >= 0]
    # each side compiled once and mapped over the grid (point by point, op by op, it took a minute)
    on_grid = lambda f: np.asarray(jax.jit(jax.vmap(f))(jnp.asarray(ts)))  # noqa: E731
    closed = on_grid(lambda t: reference_derivatives(spiral, t, p))
    auto = on_grid(lambda t: derivatives(lambda tt: spiral(tt, p), t, 4))
    scale = np.max(np.abs(auto), axis=(0, 2), keepdims=True)
    assert np.all(scale > 1e-3)
    np.testing.assert_allclose(closed / scale, auto / scale, rtol=0, atol=1e-12)
    # a reference without its own closed form goes by forward mode: it agrees with the closed
    # form (an independent computation), on the grid, to the same 1e-12 of each order's scale
    plain = lambda t, q: spiral(t, q)  # noqa: E731
    fwd = np.asarray(jax.jit(jax.vmap(lambda t: reference_derivatives(plain, t, p)))(jnp.asarray(ts[::12])))
    np.testing.assert_allclose(fwd / scale, closed[::12] / scale, rtol=0, atol=1e-12)


def test_controller_derivatives_match_finite_differences():
    """dalpha_id, ddalpha_id, dx_id and Omega_id, with the accelerations supplied, match central
    differences of the controller's own outputs along a smooth trajectory (rel 1e-6)."""
    from slung.reference import derivatives, spiral

    b = build(slung.scenarios.get("paper-smooth"))
    p = b.control
    ctrl = b.controller

    def ref(t):
        return derivatives(lambda tt: spiral(tt, b.ref), t, 4)

    def load_state(t):
        xd = ref(t)
        IL = lambda tt: _integral_signals(tt)[0]
        e, de, dde, ddde = (_nth(IL, t, k) for k in (1, 2, 3, 4))
        return xd[0] + e, xd[1] + de, xd[2] + dde, xd[3] + ddde, IL(t)

    def outputs(t):
        x_L, v_L, a_L, j_L, I_L = load_state(t)
        s0 = b.state0._replace(x_L=x_L, v_L=v_L)
        mem = b.memory0._replace(int_eL=I_L)
        acc = {"a_L": a_L, "j_L": j_L, "a": jnp.zeros((3, 3))}
        _, _, aux = ctrl(t, s0, ref(t), p, mem, acc)
        Ii = lambda tt: _integral_signals(tt)[1]
        a_Ld = a_L - _nth(lambda tt: _integral_signals(tt)[0], t, 3)
        a_id = a_Ld - p.L[:, None] * aux.extra.ddalpha_d  # desired UAV acceleration, from `xid`
        s = s0._replace(x=aux.x_id + _nth(Ii, t, 1), v=aux.extra.v_id + _nth(Ii, t, 2))
        mem = mem._replace(int_e=Ii(t))
        acc["a"] = a_id + _nth(Ii, t, 3)
        _, _, aux = ctrl(t, s, ref(t), p, mem, acc)
        return aux.extra._replace(u_d=aux.t_d, chi=aux.x_id)  # u_d: t_d, chi: x_id, for the checks

    out = jax.jit(outputs)
    h = 1e-5
    for t in (2.0, 6.3):
        a0, ap, am = out(t), out(t + h), out(t - h)
        alpha = lambda a: a.u_d / jnp.linalg.norm(a.u_d, axis=-1, keepdims=True)
        fd = lambda f: (f(ap) - f(am)) / (2 * h)
        np.testing.assert_allclose(fd(alpha), a0.dalpha_d, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(fd(lambda a: a.dalpha_d), a0.ddalpha_d, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(fd(lambda a: a.chi), a0.v_id, rtol=1e-6, atol=1e-9)
        w_fd = 2 * qmul(qconj(a0.q_d), fd(lambda a: a.q_d))[:, 1:]
        np.testing.assert_allclose(w_fd, a0.w_d, rtol=1e-5, atol=1e-7)


def _team(n, w=10.0):
    rng = np.random.default_rng(n)
    a = rng.normal(size=(n, 3)) * [0.4, 0.4, 0.0] + [0, 0, -1.0]
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return allocation.Team(jnp.array(a), jnp.array(0.225), jnp.array(9.81), jnp.array(w))


@pytest.mark.parametrize("method", ["paper", "min-norm"])
@pytest.mark.parametrize("n", [1, 3, 7])
def test_allocation_sums_to_total(method, n):
    F = jnp.array([0.3, -0.2, -2.5])
    t = allocation.METHODS[method](F, _team(n))
    assert t.shape == (n, 3)
    np.testing.assert_allclose(np.asarray(t.sum(0)), np.asarray(F), atol=1e-12)


def test_paper_allocation_matches_printed_vectors():
    """eq:t1, eq:t2: T_1 alpha_1d = -(m_L/3) R_(z,-pi/4) R_(y,-pi/6) g e3, and so on."""
    sc = slung.scenarios.get("paper")
    b = build(sc)
    t = allocation.paper(jnp.array([0, 0, -0.225 * 9.81]), b.control.team)
    Rz = lambda a: np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Ry = lambda a: np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    ge3 = np.array([0, 0, 9.81])
    np.testing.assert_allclose(np.asarray(t[0]), -(0.225 / 3) * Rz(-np.pi / 4) @ Ry(-np.pi / 6) @ ge3, atol=1e-12)
    np.testing.assert_allclose(np.asarray(t[1]), -(0.225 / 3) * Rz(np.pi / 4) @ Ry(-np.pi / 6) @ ge3, atol=1e-12)


def test_min_norm_is_optimal_and_equal_split_at_unit_weight():
    F = jnp.array([0.4, 0.1, -2.0])
    team = _team(5, w=1.0)
    np.testing.assert_allclose(np.asarray(allocation.min_norm(F, team)), np.tile(np.asarray(F) / 5, (5, 1)), atol=1e-12)
    team = _team(5, w=10.0)
    a = np.asarray(team.a)

    def cost(t):
        along = np.sum(a * t, 1)
        perp = t - along[:, None] * a
        return np.sum(10.0 * np.sum(perp**2, 1) + along**2)

    t = np.asarray(allocation.min_norm(F, team))
    rng = np.random.default_rng(3)
    for _ in range(20):
        d = rng.normal(size=(5, 3))
        d -= d.mean(0)  # keeps the sum
        assert cost(t + 1e-3 * d) > cost(t)


@pytest.mark.slow
def test_printed_load_sign_drops_the_load():
    """Erratum 1: the printed u_L = -m_L(g e3 + ddx_Ld) - nu_L asks cables to push; the load falls."""
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 3.0})
    good = slung.simulate(sc)
    bad = slung.simulate(sc.updated(**{"controller.load_sign": "printed"}))
    assert "load_sign = \"printed\"" in bad.scenario.to_toml()  # config.toml reproduces the run
    # bound 1.5 x the measured 1.353 mm (scripts/closed_loop_bounds.py, AMD EPYC)
    assert good.metrics["load_error"]["all"]["max"] < 2.1e-3
    z_drop = np.asarray(bad.log.x_Ld[:, 2] - bad.log.state.x_L[:, 2])
    assert bad.status == "diverged" or z_drop.max() > 1.0
    assert bad.metrics["slack"]["total_time"] > 0.1


@pytest.mark.slow
def test_paper_smooth_tracks_with_taut_cables():
    """The smooth-start case follows the spiral over 20 s, no slack cable. Measured on an AMD EPYC
    (scripts/closed_loop_bounds.py): load error 1.353 mm at most, 0.574 mm RMS steady, tension at
    least 0.685 N, taut length drift 1.1e-11 m. Bounds: 1.5 x the errors, the tension over 1.5,
    and the drift (a sum of roundings, so host-dependent in its digits) at 1e-10 m."""
    r = slung.run("paper-smooth")
    m = r.metrics
    assert m["status"] == "ok"
    assert m["load_error"]["all"]["max"] < 2.1e-3
    assert m["load_error"]["steady"]["rms"] < 8.7e-4
    assert m["slack"]["events"] == 0 and m["slack"]["total_time"] == 0.0
    assert m["tension"]["min"] > 0.45
    assert m["constraint_drift"]["max_length_error_taut"] < 1e-10
    assert m["lcp_failures"] == 0


@pytest.mark.slow
def test_paper_case_goes_slack_on_pull_only_cables():
    """The printed case starts the reference at full speed: the cables go slack and the load does
    not settle. This records the behaviour the README reports."""
    r = slung.run("paper", duration=4.0)
    m = r.metrics
    assert m["slack"]["total_time"] > 1.0
    assert m["taut_events"]["count"] > 10
    assert m["load_error"]["all"]["max"] > 0.3


@pytest.mark.slow
def test_closed_loop_converges_first_order_in_control_period():
    """Halving the control period (zero-order hold) halves the change in the load path:
    successive differences at 2, 1, 0.5 ms shrink by a factor in [1.6, 2.6]."""
    base = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 2.0})
    paths = []
    for dt in (0.002, 0.001, 0.0005):
        r = slung.simulate(base.updated(**{"sim.control_dt": dt}))
        assert r.status == "ok"
        paths.append(np.asarray(r.log["state"].x_L)[:: int(round(0.002 / dt))])
    d1 = np.abs(paths[0] - paths[1]).max()
    d2 = np.abs(paths[1] - paths[2]).max()
    assert 1.6 <= d1 / d2 <= 2.6, (d1, d2)
