"""slung's pull-only plant against an independent simulator: the same team built in MuJoCo.

:mod:`slung.crosscheck` writes the scenario as MJCF (free bodies, spatial tendons limited to
[0, L_i], thrust and torque actuators on each UAV's site) and drives it with slung's recorded
inputs (open loop) or with slung's controller evaluated on MuJoCo's state (closed loop). The
tolerances are the measured deviations (``benchmarks/crosscheck_mujoco.py``) with a margin of
about ten; where the residual comes from is said at each one.
"""

from __future__ import annotations

import numpy as np
import pytest

import slung

mujoco = pytest.importorskip("mujoco")

from slung import crosscheck as cc  # noqa: E402
from slung.crosscheck._mujoco import _angle_deg  # noqa: E402

#: The drop's first taut event, replayed at a 10 us MuJoCo step: measured 0.023 mm.
TAUT_MM = 0.2


def _smooth(duration=1.0):
    return slung.scenarios.get("paper-smooth").updated(**{"sim.duration": duration})


def _drop(duration):
    """paper-smooth with the load 5 cm above its place: every cable starts slack, and the load falls
    onto them (slung's taut events: cable 3 at 0.058 s and 0.251 s, cables 1 and 2 6 us apart at 0.267 s)."""
    return _smooth(duration).updated(**{"load.position": [0.0, 0.0, 0.05]})


def test_the_model_is_the_scenario():
    """Masses, inertias, cable lengths, gravity, time step, actuators and constraint settings of the
    MJCF are the scenario's and the stated ones; nothing touches anything."""
    sc = _smooth()
    team = cc.MujocoTeam(sc)
    m = team.model
    n = sc.team.n
    assert (m.nbody, m.nu, m.ntendon) == (n + 2, 4 * n, n)
    np.testing.assert_array_equal(m.body_mass[1:], [*sc.team.mass, sc.load.mass])
    np.testing.assert_array_equal(m.body_inertia[1:n + 1], sc.team.inertia)
    np.testing.assert_array_equal(m.body_inertia[n + 1], [cc.LOAD_INERTIA] * 3)
    np.testing.assert_array_equal(m.tendon_range, [[0.0, L] for L in sc.team.cable_length])
    assert m.tendon_limited.all()
    np.testing.assert_array_equal(m.tendon_solref_lim, [[2 * m.opt.timestep, cc.DAMPRATIO]] * n)
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -sc.sim.gravity])
    assert m.opt.timestep == sc.sim.control_dt / cc.STEPS_PER_PERIOD
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    # thrust along the site's z axis, torques about its axes (the site is the body frame)
    np.testing.assert_array_equal(m.actuator_gear[:4, :6], np.hstack([np.zeros((4, 2)), np.eye(4)]))
    np.testing.assert_array_equal(m.site_quat[:n], [[1.0, 0, 0, 0]] * n)


def test_a_rigid_payload_is_the_same_model_with_attachment_points():
    """The load as a rigid body: its inertia and the cables' attachment points in its frame are the
    only changes; a cable then pulls on the load off its centre (a torque), which a point mass never
    feels."""
    sc = _smooth()
    attach = np.array([[0.1, 0.0, 0.0], [-0.05, 0.08, 0.0], [-0.05, -0.08, 0.0]])
    team = cc.MujocoTeam(sc, load_inertia=[1e-3, 2e-3, 3e-3], attach=attach)
    m = team.model
    np.testing.assert_array_equal(m.body_inertia[-1], [1e-3, 2e-3, 3e-3])
    np.testing.assert_array_equal(m.site_pos[-3:], attach)
    assert (m.site_bodyid[-3:] == m.nbody - 1).all()


def _tilted(J, a=0.4, b=0.3):
    """J turned by R = Rz(a) Rx(b): the same body in axes that are not its principal ones."""
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(b), -np.sin(b)], [0.0, np.sin(b), np.cos(b)]])
    R = Rz @ Rx
    return R @ np.asarray(J) @ R.T


def test_a_rigid_scenario_builds_its_own_inertia_and_attachment_points():
    """A rigid-body scenario's MJCF is its load: the inertia tensor (diagonal, as ``plank``'s is:
    ``diaginertia``) and one site per cable at its attachment point in the load's body frame, where
    the cable's tendon ends. A tensor with products of inertia goes in whole (``fullinertia``), and
    the principal moments and axes MuJoCo compiles it to give the tensor back to 1e-15."""
    sc = slung.scenarios.get("plank")
    team = cc.MujocoTeam(sc)
    m, n = team.model, sc.team.n
    J = np.asarray(sc.load.inertia)
    np.testing.assert_array_equal(m.body_inertia[-1], np.diag(J))
    np.testing.assert_array_equal(m.body_iquat[-1], [1.0, 0, 0, 0])
    assert m.body_mass[-1] == sc.load.mass
    np.testing.assert_array_equal(m.site_pos[-n:], sc.load.attachments)
    assert (m.site_bodyid[-n:] == m.nbody - 1).all()
    assert (m.wrap_objid[1::2] == np.arange(n, 2 * n)).all()  # each tendon ends at its load site
    Jt = _tilted(J)
    m = cc.MujocoTeam(sc.updated(**{"load.inertia": Jt.tolist()})).model
    assert "fullinertia" in cc.mjcf(sc.updated(**{"load.inertia": Jt.tolist()}))
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.body_iquat[-1])
    R = R.reshape(3, 3)
    np.testing.assert_allclose(R @ np.diag(m.body_inertia[-1]) @ R.T, Jt, rtol=0, atol=1e-15)
    with pytest.raises(slung.ConfigError, match=r"^load_inertia: a 3 x 3 inertia must be symmetric"):
        cc.mjcf(sc, load_inertia=[[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]])


def test_a_hanging_load_stretches_its_cable_by_nanometres():
    """The soft tendon limit as an inextensible cable: UAV 1 held still by its thrust carries the
    load at rest on its cable, UAVs 2 and 3 hover beside the load on slack cables. The tension is
    m_L g, and the extension is MuJoCo's constraint softness alone: at rest its soft constraint
    balances d k r = (1 - d) a0, with the impedance d = 0.9999, the stiffness
    k = 1 / (d tc zeta)^2 and a0 = g (1 + m_L / m_1) the extension's acceleration without the
    cable, so r = (1 - d) d a0 (tc zeta)^2 = 1.42e-9 m at tc = 0.2 ms, zeta = 5 (measured
    1.42e-9 m)."""
    sc = _smooth()
    team = cc.MujocoTeam(sc)
    L = sc.team.cable_length[0]
    x = np.array([[0.0, 0, L], [0.3, 0, 0], [-0.3, 0, 0]])
    team.set_state(x, np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)), np.zeros((3, 3)), np.zeros(3), np.zeros(3))
    m, m_L, g = np.asarray(sc.team.mass), sc.load.mass, sc.sim.gravity
    f = m * g
    f[0] += m_L * g
    for _ in range(200):
        team.period(f, np.zeros((3, 3)))
    T = team.set_inputs(f, np.zeros((3, 3)))
    assert abs(T[0] - m_L * g) < 1e-9 * m_L * g and (T[1:] == 0).all()
    stretch = team.cable_lengths()[0] - L
    d, tc, zeta = cc.SOLIMP[0], 2 * team.model.opt.timestep, cc.DAMPRATIO
    assert stretch == pytest.approx((1 - d) * d * g * (1 + m_L / m[0]) * (tc * zeta) ** 2, rel=1e-3)
    np.testing.assert_allclose(team.state()["x_L"], 0.0, atol=1e-9)
    np.testing.assert_allclose(team.state()["x"], x, atol=1e-9)


def test_a_taut_event_in_mujoco_rebounds_with_one_percent_of_its_speed():
    """Where the two models differ by construction: slung's taut event is inelastic, MuJoCo's soft
    limit (a spring and a damper that may only pull) lets go with part of the impact speed. Without
    gravity, the load reaching its cable's length at 1 m/s away from UAV 1 leaves at 1.08 % of that
    with the damping ratio of 5 (15.9 % at MuJoCo's usual 1); measured, bound 1.5 %."""
    sc = _smooth()
    rebound = {}
    for zeta in (1.0, cc.DAMPRATIO):
        team = cc.MujocoTeam(sc, dampratio=zeta)
        team.model.opt.gravity[:] = 0.0
        L = sc.team.cable_length[0]
        x = np.array([[0.0, 0, L - 1e-3], [0.3, 0, 0], [-0.3, 0, 0]])
        v_L = np.array([0.0, 0.0, -1.0])
        team.set_state(x, np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)), np.zeros((3, 3)), np.zeros(3), v_L)
        for _ in range(20):
            team.period(np.zeros(3), np.zeros((3, 3)))
        st = team.state()
        rebound[zeta] = st["v_L"][2] - st["v"][0, 2]  # > 0: the load comes back towards UAV 1
    assert 0 < rebound[cc.DAMPRATIO] < 0.015
    assert rebound[1.0] > 0.1


@pytest.mark.slow
def test_open_loop_replay_of_paper_smooth_agrees_to_a_micrometre():
    """1 s of paper-smooth (every cable taut): the recorded inputs replayed open loop in MuJoCo.

    Measured: load 6.0e-5 mm, UAV 1.4e-5 mm, attitude 2.4e-6 deg, tension 4.6e-5 N, MuJoCo's cable
    stretch 6.7e-5 mm. The positions' residual is MuJoCo's constraint softness (it shrinks with the
    stretch as MuJoCo's step is refined: 2.8e-6 mm at 25 us); the attitude's 2.4e-6 deg is the floor
    of its arccos measure, two rounding units of the quaternions' dot product (slung against itself at
    ten plant sub-steps per period reads the same). A model 1 % off in the load mass parts by 8 mm, so
    the check can tell."""
    r = slung.simulate(_smooth())
    s = cc.replay(r).summary()
    assert s["horizon_s"] == pytest.approx(0.999)
    assert s["load_mm"] < 1e-3 and s["uav_mm"] < 1e-3
    assert s["attitude_deg"] < 3e-5
    assert s["tension_N"] < 5e-4
    assert s["stretch_mm"] < 1e-3
    off = cc.replay(r, model=r.scenario.updated(**{"load.mass": 1.01 * r.scenario.load.mass})).summary()
    assert off["load_mm"] > 1.0


@pytest.mark.slow
def test_slungs_controller_flies_the_mujoco_team_as_it_flies_slungs():
    """The closed loop: slung's controller on MuJoCo's state each control period, against slung's own
    run, over 1 s of paper-smooth. Measured: load 6.0e-5 mm, UAV 8.7e-5 mm, attitude 5.6e-5 deg
    (the attitude loop's gain turns the plants' micrometre differences into these torques)."""
    r = slung.simulate(_smooth())
    s = cc.closed_loop(r).summary()
    assert s["load_mm"] < 1e-3 and s["uav_mm"] < 1e-3
    assert s["attitude_deg"] < 1e-3
    assert s["tension_N"] < 5e-4


@pytest.mark.slow
def test_a_taut_event_agrees_to_micrometres():
    """The drop's first taut event (cable 3 at 0.058 s, 0.17 N s) and the 0.14 s after it, replayed
    open loop with MuJoCo's step at 10 us (the cable's time constant 20 us). Measured over the first
    0.2 s: load 0.023 mm, UAV 0.009 mm (0.11 and 0.05 mm at MuJoCo's default 100 us step). The
    residual is the soft limit's impact, spread over about 2 time constants and rebounding with
    about 1 % of the impact speed, where slung's impulse is instant and inelastic; slung against
    itself at ten plant sub-steps moves the load by 0.04 mm over 0.3 s of the same drop."""
    r = slung.simulate(_drop(0.2))
    assert np.asarray(r.log["impulse"]).max() > 0.1  # the event happened in slung
    s = cc.replay(r, steps_per_period=100).summary()
    assert s["load_mm"] < TAUT_MM and s["uav_mm"] < TAUT_MM
    assert s["attitude_deg"] < 3e-5


def _plank_turn(duration=3.0, **changes):
    """``plank`` with its 45 deg yaw turn brought forward to 0.5-2.5 s: the load turns by 46 deg
    within the horizon, on cables that stay taut throughout (no taut impulse over 1e-12 N s)."""
    return slung.scenarios.get("plank").updated(**{"sim.duration": duration, "load.pose.yaw_start": 0.5,
                                                   "load.pose.yaw_duration": 2.0, **changes})


@pytest.mark.slow
def test_open_loop_replay_of_a_turning_plank_agrees_within_a_millimetre_and_a_tenth_of_a_degree():
    """The rigid-body load in MuJoCo: 3 s of ``plank`` turning 46 deg in yaw, the recorded inputs
    replayed open loop from the run's first row (its load attitude and body rate included).
    Asked: positions within 1 mm, attitudes (UAVs' and the load's) within 0.1 deg. Measured: load
    1.2e-4 mm, UAV 7.9e-5 mm, UAV attitude 2.4e-6 deg (the floor of its arccos measure: two rounding
    units of the quaternions' dot product), load attitude 3.1e-6 deg, tension 1.0e-4 N. A model
    whose load inertia is 10 % high parts by 0.69 deg and 2.6 mm, so the check can tell."""
    r = slung.simulate(_plank_turn())
    q_L = np.asarray(r.log["state"].q_L)
    assert _angle_deg(q_L[:1], q_L).max() > 40  # the load turns
    assert np.asarray(r.log["T"]).min() > 1.0  # every cable taut
    s = cc.replay(r).summary()
    assert s["horizon_s"] == pytest.approx(2.999)
    assert s["position_mm"] < 1.0 and s["attitude_deg"] < 0.1 and s["load_attitude_deg"] < 0.1  # the target
    assert s["position_mm"] < 1e-3 and s["load_attitude_deg"] < 1e-4  # measured, margin about ten
    assert s["tension_N"] < 1e-3
    off = cc.replay(r, load_inertia=1.1 * np.asarray(r.scenario.load.inertia)).summary()
    assert off["load_attitude_deg"] > 0.1


@pytest.mark.slow
def test_a_full_inertia_tensor_replays_as_its_principal_axes():
    """The plank's inertia in axes turned by Rz(0.4) Rx(0.3) (products of inertia up to 0.027 kg m^2),
    2 s of the turn replayed: MuJoCo's own diagonalisation of ``fullinertia`` agrees with slung's
    tensor to load 1.2e-4 mm, UAV 8.1e-5 mm and load attitude 2.9e-6 deg (measured); the same
    principal moments on the body axes instead part by 0.69 deg and 2.3 mm."""
    sc = _plank_turn(2.0)
    Jt = _tilted(sc.load.inertia)
    r = slung.simulate(sc.updated(**{"load.inertia": Jt.tolist()}))
    s = cc.replay(r).summary()
    assert s["position_mm"] < 3e-3 and s["load_attitude_deg"] < 1e-4
    off = cc.replay(r, load_inertia=np.linalg.eigvalsh(Jt)).summary()
    assert off["load_attitude_deg"] > 0.1


@pytest.mark.slow
def test_slungs_pose_controller_flies_the_mujoco_plank_as_it_flies_slungs():
    """The closed loop on a rigid-body load: the pose controller reads MuJoCo's load attitude and body
    rate every period. 1.5 s of ``plank-turn`` (the load turning from 0.5 s on), measured: load
    1.7e-4 mm, UAV 3.1e-5 mm, UAV attitude 4.5e-6 deg, load attitude 6.8e-7 deg (over 3 s: 1.8e-4 mm
    and 2.0e-6 deg, ``benchmarks/crosscheck_mujoco.py``)."""
    r = slung.simulate(_plank_turn(1.5))
    s = cc.closed_loop(r).summary()
    assert s["position_mm"] < 2e-3 and s["attitude_deg"] < 1e-4 and s["load_attitude_deg"] < 1e-4


def _plank_tilted(duration):
    """``plank`` starting 3 deg pitched and 2 deg rolled (Z-Y-X), each UAV at its cable's length
    along the level start's direction, so every cable starts taut; the pose law levels it."""
    from scipy.spatial.transform import Rotation

    from slung.crosscheck._mujoco import _rotmat

    sc = slung.scenarios.get("plank")
    q = Rotation.from_euler("ZYX", [0.0, 3.0, 2.0], degrees=True).as_quat()[[3, 0, 1, 2]]
    r, x0 = np.asarray(sc.load.attachments), np.asarray(sc.team.position)
    d = (x0 - r) / np.linalg.norm(x0 - r, axis=1, keepdims=True)
    x = r @ _rotmat(q).T + np.asarray(sc.team.cable_length)[:, None] * d
    return sc.updated(**{"load.quaternion": q.tolist(), "team.position": x.tolist(), "sim.duration": duration})


@pytest.mark.slow
def test_a_tilted_plank_start_agrees_open_and_closed_loop():
    """3 s of ``plank`` from a 3.6 deg tilt on taut cables (no taut impulse over 1e-12 N s, least
    tension 2.3 N). Asked: 1 mm and 0.1 deg. Measured: load 5.8e-5 mm, UAV 3.4e-5 mm, load
    attitude 2.1e-6 deg, open loop and closed loop alike, tension 1.1e-4 N."""
    r = slung.simulate(_plank_tilted(3.0))
    assert r.status == "ok" and np.asarray(r.log["impulse"]).max() < 1e-12
    q_L = np.asarray(r.log["state"].q_L)
    assert _angle_deg(q_L[:1], np.array([[1.0, 0, 0, 0]]))[0] > 3.5  # it starts tilted
    for s in (cc.replay(r).summary(), cc.closed_loop(r).summary()):
        assert s["position_mm"] < 1e-3 and s["load_attitude_deg"] < 3e-5 and s["tension_N"] < 2e-3


@pytest.mark.slow
def test_box_failure_replays_through_its_released_cable():
    """``box-failure`` open loop over its 16 s: the MuJoCo tendon of cable 1 lets go at the period
    slung releases it (8 s). Every other cable stays taut (least tension 0.89 N after the release,
    no taut impulse over 1e-12 N s). Asked: 1 mm and 0.1 deg. Measured: load 5.7e-5 mm, UAV
    1.7e-4 mm, load attitude 2.2e-5 deg, tension 1.1e-4 N. Without the release in MuJoCo the
    replay parts by centimetres and degrees, so the check can tell."""
    r = slung.simulate(slung.scenarios.get("box-failure"))
    assert r.status == "ok"
    t, T = np.asarray(r.log["t"]), np.asarray(r.log["T"])
    assert T[t >= 8.0, 0].max() == 0.0 and T[t < 8.0, 0].min() > 0.5  # cable 1 pulls until it is released
    d = cc.replay(r)
    s = d.summary()
    assert s["horizon_s"] == pytest.approx(15.999)
    assert s["position_mm"] < 2e-3 and s["load_attitude_deg"] < 3e-4 and s["tension_N"] < 2e-3
    assert s["stretch_mm"] < 2e-3  # the released cable's own distance is not a stretch
    kept = cc.MujocoTeam.release
    try:
        cc.MujocoTeam.release = lambda self, i: None
        off = cc.replay(r, horizon=10.0).summary()
    finally:
        cc.MujocoTeam.release = kept
    assert off["position_mm"] > 1.0 and off["load_attitude_deg"] > 0.1


@pytest.mark.slow
def test_a_tilted_plank_dropped_onto_its_cables_agrees_through_its_taut_events():
    """``plank`` 3 cm above its place and pitched 3 deg, every cable slack: slung's taut events are
    cables 1 and 4 together at 0.022 s and all four at 0.078 s. Replayed at a 10 us MuJoCo step over
    1 s, measured: load 2.8e-3 mm, UAV 2.1e-3 mm, load attitude 4.1e-4 deg (at 100 us: 0.038 mm and
    5.4e-3 deg). Asked: 1 mm and 0.1 deg."""
    q = [float(np.cos(np.radians(1.5))), 0.0, float(np.sin(np.radians(1.5))), 0.0]
    sc = slung.scenarios.get("plank").updated(**{"load.quaternion": q, "load.position": [0.0, 0.0, 0.03],
                                                 "sim.duration": 1.0})
    r = slung.simulate(sc)
    assert r.status == "ok"
    t, imp = np.asarray(r.log["t"]), np.asarray(r.log["impulse"])
    assert np.allclose(t[imp.max(1) > 1e-12], [0.022, 0.078])
    s = cc.replay(r, steps_per_period=100).summary()
    assert s["position_mm"] < 0.03 and s["load_attitude_deg"] < 4e-3


@pytest.mark.slow
def test_the_closed_loop_refuses_faults():
    with pytest.raises(slung.ConfigError, match=r"^sc: has \[\[faults\]\]; a released cable is cross-checked"):
        cc.closed_loop(slung.simulate(slung.scenarios.get("box-failure").updated(**{"sim.duration": 0.01})))


def test_a_thrust_loss_stays_refused():
    thrust = _smooth().updated(faults=[{"agent": 1, "time": 0.5, "kind": "thrust-loss", "fraction": 0.5}])
    with pytest.raises(slung.ConfigError, match=r"^sc: has real-world effects"):
        cc.mjcf(thrust)


def test_first_divergence_is_the_first_row_past_either_bound():
    t = np.array([0.1, 0.2, 0.3, 0.4])
    z = np.zeros(4)
    dev = cc.Deviation(t=t, load=np.array([0, 2e-3, 0, 0]), uav=z, attitude=np.array([0, 0, 0, 5.0]), tension=z,
                       stretch=z)
    assert cc.first_divergence(dev, position=1e-3, attitude=1.0) == 0.2
    assert cc.first_divergence(dev, position=1.0, attitude=1.0) == 0.4
    assert cc.first_divergence(dev, position=1.0, attitude=10.0) == float("inf")
    assert dev.upto(0.25).summary()["load_mm"] == 2.0


def test_the_load_attitude_measure_resolves_what_the_arccos_cannot():
    """The rigid-body load's attitude deviation is an atan2 of the relative quaternion: the same
    angle as the arccos of the dot product at large angles, and exact at 1e-10 rad, far below the
    arccos's floor of 1.7e-6 deg."""
    from slung.crosscheck._mujoco import _turn_deg

    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(8, 4)), rng.normal(size=(8, 4))
    np.testing.assert_allclose(_turn_deg(a, b), _angle_deg(a, b), rtol=0, atol=1e-12)
    th = 1e-10
    q = np.array([np.cos(th / 2), 0.0, 0.0, np.sin(th / 2)])
    assert _turn_deg(np.array([1.0, 0, 0, 0]), q) == pytest.approx(np.degrees(th), rel=1e-12)
    assert _angle_deg(np.array([1.0, 0, 0, 0]), q) == 0.0


def test_effects_mujoco_does_not_model_are_refused():
    with pytest.raises(slung.ConfigError, match=r"^sc: has real-world effects"):
        cc.mjcf(slung.scenarios.get("paper-gusty"))
    with pytest.raises(slung.ConfigError, match=r"^sim.cables: the MuJoCo model has pull-only cables only"):
        cc.mjcf(_smooth().updated(**{"sim.cables": "rigid"}))
    with pytest.raises(slung.ConfigError, match=r"^steps_per_period: must be a positive integer"):
        cc.mjcf(_smooth(), steps_per_period=0)
