"""Gains that fit the hardware: the derived bandwidths, the linearised loop margins they give
(pinned), the named gain sets and their automatic choice, anti-windup, and the printed gains'
failure kept reproducible."""

import math

import numpy as np
import pytest

import slung
from slung.control import _gains as G


@pytest.fixture(scope="module")
def gusty():
    return slung.scenarios.get("paper-gusty")


@pytest.fixture(scope="module")
def margins(gusty):
    return G.margins(gusty)


def test_loop_margins_of_the_hardware_gains_are_pinned(margins):
    """paper-gusty (20 ms motors, 0.68 N m of roll torque about hover, 1 ms period, one period of
    latency): attitude PM 45.0 deg (the design's floor) and GM 28.2; UAV loop PM 34.0 deg, GM 3.08;
    load loop PM 69.9 deg, GM 3.43; the discrete closed attitude loop has spectral radius 0.985."""
    want = {"attitude": (45.0, 28.18), "yaw": (60.5, 90.2), "uav": (34.0, 3.08), "load": (69.9, 3.43)}
    for loop, (pm, gm) in want.items():
        assert abs(margins[loop]["pm"] - pm) < 0.5, (loop, margins[loop])
        assert abs(margins[loop]["gm"] / gm - 1) < 0.02, (loop, margins[loop])
        assert margins[loop]["pm"] >= 30 and margins[loop]["gm"] >= 2  # every loop: robust
    assert 0.98 < margins["rho"] < 0.99


def test_gain_margin_agrees_with_the_closed_loop_eigenvalues(gusty):
    """Two routes to one fact: the attitude loop with its gains scaled by the gain margin (from the
    frequency response) is on the edge of stability (closed-loop spectral radius 1, from the
    eigenvalues), and 10 % below it is stable, 10 % above unstable."""
    d = G.design(gusty)
    J, w = d.J[0], d.w_att[0]
    Kp, Kd = J * w**2, 2 * G.ZETA * J * w
    gm = G.margins(gusty)["attitude"]["gm"]
    rho = lambda k: np.max(np.abs(np.linalg.eigvals(G.attitude_closed_loop(J, k * Kp, k * Kd, d.tau_m, d.dt,
                                                                              d.latency)[0])))
    assert abs(rho(gm) - 1) < 2e-3
    assert rho(0.9 * gm) < 1 < rho(1.1 * gm)


def test_printed_attitude_gains_are_unstable_on_the_same_model(gusty):
    """The paper's K_d = 16, rho = 62.5 (K_p = 500 N m/rad) on the discrete axis with one period of
    latency: spectral radius 1.016 with the 20 ms motor and 1.013 with 5 ms, unstable before any
    saturation, where the hardware design gives 0.985."""
    J = 0.0232
    for tau_m, want in ((0.02, 1.016), (0.005, 1.013)):
        A = G.attitude_closed_loop(J, 500.0, 16.0, tau_m, 1e-3, 1)[0]
        assert abs(np.max(np.abs(np.linalg.eigvals(A))) - want) < 1e-3


def test_bandwidths_follow_the_actuators(gusty):
    """The attitude bandwidth is set by the margins for a 20 ms motor (12.6 rad/s), rises as the
    motor gets faster, and is capped by the torque authority when the motor is ideal; each outer
    loop is SEPARATION times slower."""
    d = G.design(gusty)
    assert abs(d.w_att[0] - 12.59) < 0.05 and d.limits["attitudex"] == "margin"
    assert d.w_uav == pytest.approx(d.w_att[0] / G.SEPARATION) and d.w_load == pytest.approx(d.w_uav / G.SEPARATION)
    f_h = (0.5 + 0.225 / 3) * 9.81 / 4  # hover rotor thrust, N; the room below it (to 0) is the smaller
    np.testing.assert_allclose(d.tau_max[:2], 4 * 0.17 / math.sqrt(2) * min(2.5 * 0.5 * 9.81 / 4 - f_h, f_h))
    fast = G.design(gusty.updated(**{"actuators.motor_tau": 0.005}))
    assert fast.w_att[0] > d.w_att[0]
    ideal = G.design(gusty.updated(**{"actuators.motor_tau": 0.0}))
    assert ideal.limits["attitudex"] == "authority"
    assert ideal.w_att[0] == pytest.approx(math.sqrt(ideal.tau_max[0] / (0.0232 * G.THETA_LIN)))


def test_gain_set_is_chosen_automatically_and_printed_stays_reachable(gusty):
    smooth = slung.scenarios.get("paper-smooth")
    assert G.chosen(smooth) == "printed" and G.resolve(smooth) is smooth  # no [actuators]: untouched
    assert G.chosen(gusty) == "hardware"
    hw = G.resolve(gusty).gains
    assert hw.set == "hardware" and hw.attitude.beta == [0.0] * 3
    assert hw.uav.feedforward == "uav" and hw.uav.drag_feedforward is True and hw.uav.alpha_rate_term is True
    printed = gusty.updated(**{"gains.set": "printed"})
    assert G.resolve(printed) is printed
    assert printed.gains.attitude.kd == [16.0] * 3 and printed.gains.attitude.rho == [62.5] * 3  # the Table
    assert printed.gains.uav.kp == [40.0, 40.0, 60.0] and printed.gains.load.kp == [9.0] * 3
    # the hardware set on a scenario without actuators: ideal actuators, bandwidth from the period
    assert G.chosen(smooth.updated(**{"gains.set": "hardware"})) == "hardware"


def test_gains_derive_from_the_bandwidths(gusty):
    d = G.design(gusty)
    hw = G.resolve(gusty).gains
    wi = d.w_uav / G.INTEGRAL_RATIO
    assert hw.uav.kp[0] == pytest.approx(0.5 * (d.w_uav**2 + 2 * G.ZETA * d.w_uav * wi))
    assert hw.uav.ki[0] == pytest.approx(0.5 * d.w_uav**2 * wi)
    Kd, rho = hw.attitude.kd[0], hw.attitude.rho[0]
    assert Kd * rho / 2 == pytest.approx(0.0232 * d.w_att[0] ** 2)  # K_p of the quaternion law
    assert hw.attitude.k_R[0] == pytest.approx(Kd * rho / 2) and hw.attitude.k_W[0] == pytest.approx(Kd)
    assert hw.geometric.k_q == pytest.approx(d.w_uav**2)
    assert hw.geometric.k_x[0] == pytest.approx(d.w_load**2 * (1 + 2 * G.ZETA / G.INTEGRAL_RATIO))


def test_every_integrator_has_an_anti_windup_bound(gusty):
    lim_L, lim_u = G.integral_limits(gusty)
    hw = G.resolve(gusty).gains
    room = 4 * 2.5 * 0.5 * 9.81 / 4 - (0.5 + 0.075) * 9.81
    np.testing.assert_allclose(np.asarray(hw.uav.ki) * lim_u, G.INTEGRAL_SHARE * room)
    np.testing.assert_allclose(np.asarray(hw.load.ki) * lim_L, G.INTEGRAL_SHARE * 0.225 * 9.81)
    np.testing.assert_allclose(np.asarray(hw.geometric.k_i) * G.geometric_integral_limit(gusty),
                               G.INTEGRAL_SHARE * 9.81)
    assert G.integral_limits(slung.scenarios.get("paper-smooth")) is None


def test_printed_gains_still_fail_and_the_hardware_gains_fly(gusty):
    """By name, the printed gains in the former paper-gusty world (the fixed moderate preset at 10 m)
    stop with event_limit at 1.663 s, as before; the hardware set, chosen by default, flies 3 s of
    the same world."""
    old = gusty.updated(**{"gains.set": "printed", "sim.duration": 2.0, "wind.turbulence": "moderate",
                           "wind.altitude": 10.0})
    bad = slung.simulate(old)
    assert bad.status == "event_limit" and abs(bad.t_fail - 1.663) < 2e-3
    good = slung.simulate(old.updated(**{"gains.set": "auto", "sim.duration": 3.0}))
    assert good.status == "ok"


def test_certificate_reads_the_gain_set_the_scenario_flies(gusty):
    """The certificate of paper-gusty is that of the hardware gains it flies, not the printed Table."""
    from slung.certify._team import team_from_scenario

    t = team_from_scenario(gusty)
    hw = G.resolve(gusty).gains
    np.testing.assert_allclose(t.kpL, hw.load.kp)
    np.testing.assert_allclose(np.asarray(t.kp).reshape(-1, 3)[0], hw.uav.kp)
    printed = team_from_scenario(gusty.updated(**{"gains.set": "printed"}))
    np.testing.assert_allclose(printed.kpL, [9.0] * 3)


def test_anti_windup_clamps_every_integral_in_both_forms_of_the_controller(gusty):
    """A wound-up memory (1e6 m s in every integral) comes out of one control period clamped to the
    bounds, in the single-run controller and in the lane-last one the batched sweeps use."""
    import jax
    import jax.numpy as jnp

    from slung.control import Memory
    from slung.control import _lanes

    b = slung.build(gusty)
    lim_L, lim_u = G.integral_limits(gusty)
    ref = np.zeros((5, 3))
    for sign in (1.0, -1.0):
        mem = Memory(np.full(3, sign * 1e6), np.full((3, 3), sign * 1e6))
        _, new, _ = b.controller(0.0, b.state0, ref, b.control, mem)
        np.testing.assert_array_equal(new.int_eL, sign * lim_L)
        np.testing.assert_array_equal(new.int_e, sign * lim_u)
        lane = lambda tree: jax.tree_util.tree_map(lambda x: jnp.asarray(x)[..., None], tree)
        _, new_l, _ = _lanes.control(b.controller, 0.0, lane(b.state0), lane(ref), lane(b.control), lane(mem))
        np.testing.assert_array_equal(np.asarray(new_l.int_eL)[:, 0], sign * lim_L)
        np.testing.assert_array_equal(np.asarray(new_l.int_e)[..., 0], sign * lim_u)
    printed = slung.build(gusty.updated(**{"gains.set": "printed"}))
    assert printed.control.int_limits is None
    _, new, _ = printed.controller(0.0, printed.state0, ref, printed.control, Memory(np.full(3, 1e6), np.full((3, 3), 1e6)))
    assert np.all(np.asarray(new.int_eL) > 1e6 - 1)  # the printed set keeps its unbounded integrals


def test_uav_feedforward_is_the_desired_acceleration_and_the_drag_at_the_desired_velocity(gusty):
    """gains.uav.feedforward = "uav" feeds m_i ddx_id = m_i (ddx_Ld - L_i ddalpha_id) forward
    instead of m_i ddx_Ld, and drag_feedforward adds R_i diag(D_i) R_i' dx_id: checked against a
    numpy evaluation (SciPy's rotation of the attitude quaternions) on a random state."""
    from scipy.spatial.transform import Rotation

    from slung.control import _hierarchical as H
    from slung.dynamics import State

    b = slung.build(gusty)
    p = b.trial().control
    n = 3
    rng = np.random.default_rng(3)
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    s = State(rng.standard_normal((n, 3)), rng.standard_normal((n, 3)), q, rng.standard_normal((n, 3)),
              rng.standard_normal(3), rng.standard_normal(3))
    a = rng.standard_normal((n, 3))
    al = H.Allocated(rng.standard_normal((n, 3)), rng.standard_normal((n, 3)), a / np.linalg.norm(a, axis=1)[:, None],
                     rng.standard_normal((n, 3)), rng.standard_normal((n, 3)), 0.0)
    ref = rng.standard_normal((5, 3))
    mem = H.Memory(rng.standard_normal(3), rng.standard_normal((n, 3)))
    assert p.drag is not None and np.allclose(p.drag, [0.223, 0.223, 0.436])  # the plant's aero.uav_drag
    load = H.uav_law(ref, s, p._replace(drag=None), mem, al, alpha_rate_term=True)
    uav = H.uav_law(ref, s, p._replace(drag=None), mem, al, alpha_rate_term=True, feedforward="uav")
    drag = H.uav_law(ref, s, p, mem, al, alpha_rate_term=True, feedforward="uav")
    m, L = np.asarray(p.m)[:, None], np.asarray(p.L)[:, None]
    np.testing.assert_allclose(np.asarray(uav.u_i - load.u_i), -m * L * np.asarray(al.ddalpha_d), atol=1e-12)
    R = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()  # SciPy takes (x, y, z, w)
    v_id = ref[1] - L * np.asarray(al.dalpha_d)
    want = np.einsum("nij,nj,nkj,nk->ni", R, np.asarray(p.drag), R, v_id)
    np.testing.assert_allclose(np.asarray(drag.u_i - uav.u_i), want, atol=1e-12)
    np.testing.assert_allclose(np.asarray(drag.x_id), np.asarray(load.x_id), atol=0)  # the targets are the same
    # a scenario that leaves drag_feedforward off carries no drag model
    assert slung.build(gusty.updated(**{"gains.set": "printed"})).trial().control.drag is None


@pytest.mark.slow
def test_uav_feedforward_removes_the_spiral_tracking_lag(gusty):
    """In still air without drag or noise (the 20 ms motor, latency and rotor limits kept; the
    hardware gains), the printed feed-forward m_i ddx_Ld leaves the spiral's formation motion to
    the slow UAV loop: a steady load error of 10.2 cm over 4-8 s. The hardware set's feed-forward
    of ddx_id takes it to 2.5 cm (benchmarks/error_budget.py has the 20 s figures)."""
    ideal = {"wind.mean": [0.0, 0.0, 0.0], "wind.turbulence": "none", "aero.uav_drag": [0.0, 0.0, 0.0],
             "aero.load_cd": 0.0, "sensors.position_noise": 0.0, "sensors.velocity_noise": 0.0,
             "sensors.attitude_noise": 0.0, "sensors.rate_noise": 0.0, "sim.duration": 8.0, "sim.settle_time": 4.0}
    hw = G.resolve(gusty).gains
    printed_ff = hw.model_copy(update={"set": "printed", "uav": hw.uav.model_copy(
        update=dict(feedforward="load", drag_feedforward=False, alpha_rate_term=False))}).model_dump()
    new = slung.simulate(gusty.updated(**ideal))
    old = slung.simulate(gusty.updated(**ideal, gains=printed_ff))
    assert new.status == old.status == "ok"
    e_new, e_old = new.metrics["load_error"]["steady"]["max"], old.metrics["load_error"]["steady"]["max"]
    assert e_old > 0.08 and e_new < 0.035, (e_old, e_new)
