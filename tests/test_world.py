"""Real-world effects: oracles for each model alone, then through the simulator."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, linalg, signal

from slung import world as W
from slung._quaternion import axis_angle, rotmat

# ---------------------------------------------------------------------------- turbulence

# Short scale lengths and a fast airspeed keep the correlation time (L/V = 2 s) short, so a
# 10,000 s record at 50 Hz has about 5,000 correlation times: the sample sigma is then within
# about 1 % of the true one (1 standard error), well inside the 5 % asserted.
SIG, LEN, V, DT = np.array([1.0, 0.8, 0.5]), np.array([10.0, 10.0, 5.0]), 5.0, 0.02


@pytest.fixture(scope="module")
def record():
    cfg = W.Wind(turbulence="custom", sigma=SIG.tolist(), scale_length=LEN.tolist(), airspeed=V)
    p = W.wind_params(cfg, DT)
    return np.asarray(W.turbulence_record(jax.random.PRNGKey(7), p, 2**19))


def test_turbulence_sample_sigma_within_5_percent(record):
    np.testing.assert_allclose(record.std(0), SIG, rtol=0.05)
    assert np.all(np.abs(record.mean(0)) < 0.1 * SIG)


def test_turbulence_welch_spectrum_follows_dryden(record):
    """Welch PSD against the Dryden PSD, averaged in 12 log-spaced bands from 0.02 Hz to 2.5 Hz
    (from below the corner frequencies 0.04 to 0.16 Hz to a tenth of the sample rate, where the
    sampling's aliasing is under 4 %): every band within +-20 %."""
    f, P = signal.welch(record, fs=1 / DT, nperseg=2**13, axis=0)  # (m/s)^2/Hz, one-sided
    Phi = W.dryden_psd(2 * np.pi * f, SIG, LEN, V).T * 2 * np.pi  # per rad/s -> per Hz
    edges = np.geomspace(0.02, 2.5, 13)
    for lo, hi in zip(edges[:-1], edges[1:]):
        band = (f >= lo) & (f < hi)
        ratio = P[band].mean(0) / Phi[band].mean(0)
        assert np.all(np.abs(ratio - 1) < 0.20), (lo, hi, ratio)


def test_dryden_filters_have_variance_sigma_squared():
    A, B, C = W.filters(SIG, LEN, V)
    P = linalg.solve_continuous_lyapunov(A, -B @ B.T)
    np.testing.assert_allclose(np.diag(C @ P @ C.T), SIG**2, rtol=1e-12)
    # the filter's |H(j omega)|^2 / pi is the one-sided Dryden PSD
    w = np.geomspace(1e-3, 1e2, 50)
    H = np.stack([C @ np.linalg.solve(1j * wi * np.eye(5) - A, B) for wi in w])  # (50, 3, 5)
    np.testing.assert_allclose(np.sum(np.abs(H) ** 2, -1).T / np.pi, W.dryden_psd(w, SIG, LEN, V), rtol=1e-10)


def test_exact_discretisation_against_quadrature():
    A, B, _ = W.filters(SIG, LEN, V)
    Phi, Qd = W.discretize(A, B, 0.05)
    np.testing.assert_allclose(Phi, linalg.expm(A * 0.05), rtol=1e-12, atol=1e-14)
    Q, _ = integrate.quad_vec(lambda s: linalg.expm(A * s) @ B @ B.T @ linalg.expm(A.T * s), 0, 0.05,
                              epsabs=1e-14, epsrel=1e-12)
    np.testing.assert_allclose(Qd, Q, rtol=1e-9, atol=1e-15)


def test_moderate_preset_at_10_m():
    """MIL-F-8785C at h = 10 m = 32.81 ft, W20 = 30 kt: sigma_w = 1.543 m/s,
    sigma_u = sigma_w / 0.20400^0.4 = 2.915 m/s, L_u = h / 0.20400^1.2 = 67.37 m, L_w = 10 m."""
    sigma, L = W.preset("moderate", 10.0)
    h = 10.0 / 0.3048
    d = 0.177 + 0.000823 * h
    sw = 0.1 * 30 * 0.514444
    np.testing.assert_allclose(sigma, [sw / d**0.4, sw / d**0.4, sw], rtol=1e-12)
    np.testing.assert_allclose(L, [10 / d**1.2, 10 / d**1.2, 10.0], rtol=1e-12)
    assert abs(sigma[2] - 1.5433) < 1e-3 and abs(sigma[0] - 2.915) < 2e-3 and abs(L[0] - 67.37) < 0.01


def test_turbulence_frame_follows_mean_wind():
    """u is along the horizontal mean wind, w is up: the (3, 5) output map rotates accordingly."""
    cfg = W.Wind(mean=[0.0, 2.0, 0.0], turbulence="custom", sigma=[1.0, 0.0, 0.0], scale_length=[10, 10, 5])
    p = W.wind_params(cfg, 0.01)
    np.testing.assert_allclose(np.asarray(p.C)[[0, 2]], 0.0, atol=1e-15)  # u drives world y only


def test_one_minus_cosine_gust():
    cfg = W.Wind(gusts=[{"start": 1.0, "duration": 2.0, "peak": [0.0, 4.0, -1.0]}])
    p = W.wind_params(cfg, 0.01)
    np.testing.assert_allclose(W.gusts(2.0, p), [0, 4.0, -1.0], atol=1e-15)  # the peak at mid-gust
    np.testing.assert_allclose(W.gusts(1.5, p), [0, 2.0, -0.5], atol=1e-14)  # half-way up
    for t in (0.99, 3.01, 10.0):
        np.testing.assert_array_equal(W.gusts(t, p), 0.0)


# ---------------------------------------------------------------------------- drag


def test_uav_drag_is_minus_R_D_Rt_v_rel():
    rng = np.random.default_rng(0)
    q = np.asarray(axis_angle(np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81]), 0.7))[None]
    q = np.repeat(q, 2, 0)
    v, w, D = rng.normal(size=(2, 3)), np.array([3.0, -1.0, 0.5]), np.array([[0.22, 0.22, 0.44], [0.1, 0.3, 0.0]])
    F = np.asarray(W.uav_drag(jnp.asarray(q), jnp.asarray(v), jnp.asarray(w), jnp.asarray(D)))
    R = np.asarray(rotmat(jnp.asarray(q)))
    for i in range(2):
        np.testing.assert_allclose(F[i], -R[i] @ np.diag(D[i]) @ R[i].T @ (v[i] - w), rtol=1e-13)


def test_load_drag_quadratic_formula():
    rho, cd, A = 1.225, 0.47, np.pi * 0.05**2
    v, w = np.array([1.0, -2.0, 0.5]), np.array([3.0, 0.0, 0.0])
    F = np.asarray(W.load_drag(jnp.asarray(v), jnp.asarray(w), 0.5 * rho * cd * A))
    rel = v - w
    np.testing.assert_allclose(F, -0.5 * rho * cd * A * np.linalg.norm(rel) * rel, rtol=1e-14)


# ---------------------------------------------------------------------------- actuators


def _rotors(f_max=3.0, f_min=0.0, tau_m=0.02, dt=0.001):
    return W.rotor_params(W.Actuators(enabled=True, thrust_min=f_min, thrust_max=f_max, motor_tau=tau_m), dt)


def test_mixer_inverts_its_allocation_matrix():
    p = W.rotor_params(W.Actuators(enabled=True), 0.001)._replace(f_min=jnp.asarray(-np.inf))  # no limit
    np.testing.assert_allclose(np.asarray(p.M) @ np.asarray(p.Minv), np.eye(4), atol=1e-14)
    rng = np.random.default_rng(1)
    f = rng.uniform(2, 8, 50)
    tau = rng.normal(scale=0.05, size=(50, 3))
    cmd, exact = W.mix(jnp.asarray(f), jnp.asarray(tau), p)  # unlimited: the exact allocation
    np.testing.assert_allclose(cmd, exact, rtol=0, atol=0)
    f2, tau2 = W.wrench(cmd, p)
    np.testing.assert_allclose(f2, f, rtol=1e-14)
    np.testing.assert_allclose(tau2, tau, rtol=1e-12, atol=1e-16)


def test_mixer_layout_torques():
    """Rotor 1 at (+l/sqrt2, +l/sqrt2) spinning +: unit thrust gives tau = (l/sqrt2, -l/sqrt2, kappa)."""
    M = W.allocation_matrix(0.17, 0.0244)
    np.testing.assert_allclose(M[:, 0], [1, 0.17 / np.sqrt(2), -0.17 / np.sqrt(2), 0.0244], rtol=1e-15)
    np.testing.assert_allclose(M[3], 0.0244 * np.array([1, -1, 1, -1]), rtol=1e-15)


def test_rotor_thrusts_never_leave_their_limits():
    p = _rotors(f_max=3.0, f_min=0.2)
    rng = np.random.default_rng(2)
    f = rng.uniform(-5, 20, 2000)
    tau = rng.normal(scale=1.0, size=(2000, 3))
    cmd, _ = W.mix(jnp.asarray(f), jnp.asarray(tau), p)
    cmd = np.asarray(cmd)
    assert cmd.min() >= 0.2 and cmd.max() <= 3.0


def test_mixer_priority_yaw_first_to_go():
    """A request whose roll, pitch and thrust fit but whose yaw does not: f, tau_x, tau_y are met
    exactly and |tau_z| is reduced, not reversed."""
    p = _rotors(f_max=3.0)
    f, tau = jnp.array([6.0]), jnp.array([[0.05, -0.04, 0.5]])
    cmd, exact = W.mix(f, tau, p)
    assert np.asarray(exact).max() > 3.0  # the exact allocation is infeasible
    f2, tau2 = W.wrench(cmd, p)
    np.testing.assert_allclose(f2, f, rtol=1e-12)
    np.testing.assert_allclose(tau2[0, :2], tau[0, :2], rtol=1e-12)
    assert 0 < float(tau2[0, 2]) < 0.5
    # roll and pitch beat collective thrust: a large thrust with a feasible torque keeps the torque
    f, tau = jnp.array([20.0]), jnp.array([[0.1, 0.05, 0.0]])
    cmd, _ = W.mix(f, tau, p)
    f2, tau2 = W.wrench(cmd, p)
    np.testing.assert_allclose(tau2[0, :2], tau[0, :2], rtol=1e-12)
    assert float(f2[0]) < 12.0 and np.asarray(cmd).max() == pytest.approx(3.0)
    # a torque beyond the rotors' range keeps its direction
    f, tau = jnp.array([6.0]), jnp.array([[3.0, 1.0, 0.0]])
    cmd, _ = W.mix(f, tau, p)
    _, tau2 = W.wrench(cmd, p)
    np.testing.assert_allclose(float(tau2[0, 0] / tau2[0, 1]), 3.0, rtol=1e-12)


def test_motor_lag_step_response_is_exact():
    tau_m, dt = 0.02, 0.001
    p = _rotors(f_max=10.0, tau_m=tau_m, dt=dt)
    rotor, cmd = jnp.zeros((1, 4)), jnp.ones((1, 4))
    out, means = [], []
    for _ in range(100):
        out.append(rotor[0, 0])
        rotor, mean = W.motor_step(rotor, cmd, p)
        means.append(mean[0, 0])
    t = dt * np.arange(100)
    np.testing.assert_allclose(np.asarray(out), 1 - np.exp(-t / tau_m), rtol=0, atol=1e-9)
    # the thrust held over each period is the period's exact mean: int (1 - e^{-t/tau}) dt / dt
    exact_mean = 1 - tau_m / dt * (np.exp(-t / tau_m) - np.exp(-(t + dt) / tau_m))
    np.testing.assert_allclose(np.asarray(means), exact_mean, rtol=0, atol=1e-12)


def test_at_limit_flags():
    p = _rotors(f_max=3.0, f_min=0.0)
    flags = W.at_limit(jnp.array([[1.0, 1, 1, 1], [3.0, 1, 1, 1], [0.0, 1, 1, 1]]), p)
    np.testing.assert_array_equal(flags, [False, True, True])


# ---------------------------------------------------------------------------- sensors


def _state(n=3):
    from slung.dynamics import State

    return State(jnp.zeros((n, 3)), jnp.zeros((n, 3)), jnp.tile(jnp.array([1.0, 0, 0, 0]), (n, 1)),
                 jnp.zeros((n, 3)), jnp.zeros(3), jnp.zeros(3))


def test_measurement_noise_statistics():
    sig = jnp.array([1e-3, 2e-3, np.radians(0.5), 5e-3])
    s = _state(4)
    keys = jax.random.split(jax.random.PRNGKey(3), 4000)
    m = jax.vmap(lambda k: W.measure(s, k, W.SensorParams(sig)))(keys)
    np.testing.assert_allclose(np.std(m.x), 1e-3, rtol=0.03)
    np.testing.assert_allclose(np.std(m.v_L), 2e-3, rtol=0.05)
    np.testing.assert_allclose(np.std(m.w), 5e-3, rtol=0.03)
    # attitude: the rotation angle 2 asin|q_vec| has mean square 3 sigma^2
    ang = 2 * np.arcsin(np.linalg.norm(np.asarray(m.q)[..., 1:], axis=-1))
    np.testing.assert_allclose(np.sqrt(np.mean(ang**2)), np.sqrt(3) * float(sig[2]), rtol=0.03)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(m.q), axis=-1), 1.0, atol=1e-14)


def test_latency_ring_buffer_delays_by_k_periods():
    lat = 3
    s = _state(1)
    buf = W.buffer_init(s, lat)
    seen = []
    for k in range(10):
        meas = s._replace(x_L=jnp.array([float(k), 0, 0]))
        read, buf = W.delay(buf, meas, k)
        seen.append(float(read.x_L[0]))
    np.testing.assert_array_equal(seen, [0, 0, 0, 0, 1, 2, 3, 4, 5, 6])


# ---------------------------------------------------------------------------- faults


def test_fault_masks():
    faults = [W.Fault(agent=2, time=1.0, kind="release", detect_delay=0.1, handover=0.0),
              W.Fault(agent=3, time=2.0, kind="thrust-loss", fraction=0.25),
              W.Fault(agent=3, time=3.0, kind="thrust-loss", fraction=0.5, detect_delay=0.0, handover=0.0)]
    p = W.fault_params(faults)
    att, scale, live = (np.asarray(a) for a in W.masks(0.5, p, 3))
    assert att.all() and live.all() and (scale == 1).all()
    att, scale, live = (np.asarray(a) for a in W.masks(1.05, p, 3))
    np.testing.assert_array_equal(att, [True, False, True])
    assert live.all()
    att, scale, live = (np.asarray(a) for a in W.masks(3.0, p, 3))
    np.testing.assert_array_equal(live, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(scale, [1, 1, 0.125])
    np.testing.assert_array_equal(W.cable_lengths(jnp.ones(3), jnp.asarray(att)), [1, 1e9, 1])


def test_fault_handover_ramps_the_allocation_weight():
    p = W.fault_params([W.Fault(agent=1, time=1.0, kind="release", detect_delay=0.5, handover=2.0)])
    # the quintic smooth step 1 - S(s), s = (t - 1.5) / 2: S(1/4) = 0.103515625
    for t, w in ((1.4, 1.0), (1.5, 1.0), (2.0, 0.896484375), (2.5, 0.5), (3.5, 0.0), (9.0, 0.0)):
        np.testing.assert_allclose(np.asarray(W.masks(t, p, 2)[2]), [w, 1.0], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------- allocation live mask


def test_allocations_with_a_live_mask_keep_the_sum_and_leave_agents_out():
    from slung import allocation as A

    rng = np.random.default_rng(4)
    a = rng.normal(size=(5, 3))
    a[:, 2] = -np.abs(a[:, 2]) - 1
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    team = A.Team(jnp.asarray(a), jnp.asarray(0.375), jnp.asarray(9.81), jnp.asarray(10.0))
    F = jnp.array([0.3, -0.2, -3.6])
    live = jnp.array([False, True, True, False, True])
    for fn in (A.paper, A.min_norm):
        full = fn(F, team)
        np.testing.assert_allclose(fn(F, team._replace(live=jnp.ones(5, bool))), full, rtol=1e-13, atol=1e-15)
        t = np.asarray(fn(F, team._replace(live=live)))
        np.testing.assert_allclose(t.sum(0), F, rtol=0, atol=1e-13)
        for i in (0, 3):  # left out: the token force along the nominal direction
            np.testing.assert_allclose(t[i], A.LEFT_OUT_FORCE * a[i], rtol=1e-12)
    for fn in (A.paper, A.min_norm):  # a handover weight in (0, 1) keeps the sum and sits between the two
        half = np.asarray(fn(F, team._replace(live=jnp.array([0.5, 1, 1, 0, 1]))))
        np.testing.assert_allclose(half.sum(0), F, rtol=0, atol=1e-13)
        n_on, n_off = (np.linalg.norm(np.asarray(fn(F, team._replace(live=jnp.array(m, bool))))[0])
                       for m in ([1, 1, 1, 0, 1], [0, 1, 1, 0, 1]))
        assert n_off < np.linalg.norm(half[0]) < n_on
    t = np.asarray(A.paper(F, team._replace(live=live)))
    np.testing.assert_allclose(t[1], 0.375 * 9.81 / 3 * a[1], rtol=1e-13)  # the live share m_L g / n_live
    # the last live agent (5) takes the remainder
    np.testing.assert_allclose(t[4], F - t[:4].sum(0), rtol=1e-13)


# ---------------------------------------------------------------------------- configuration

import slung  # noqa: E402
from slung import ConfigError, validate_scenario  # noqa: E402


def _smooth(**changes):
    return slung.scenarios.get("paper-smooth").updated(**changes)


@pytest.mark.parametrize("name", ["paper-gusty", "ring-failure"])
def test_new_scenarios_round_trip_through_toml_with_units(name):
    import tomllib

    sc = slung.scenarios.get(name)
    text = sc.to_toml()
    assert validate_scenario(tomllib.loads(text)) == sc
    lines = text.splitlines()
    if name == "paper-gusty":
        for key, unit in (("motor_tau", ", s"), ("uav_drag", "N s/m"), ("mean", "m/s"), ("position_noise", ", m"),
                          ("latency", "control periods"), ("thrust_max", ", N")):
            assert any(ln.startswith(key + " ") and unit in ln for ln in lines), key
    else:
        assert "[[faults]]" in text
        assert any(ln.startswith("detect_delay") and ", s" in ln for ln in lines)


@pytest.mark.parametrize("key, value, field", [
    ("wind.turbulence", "hurricane", "wind.turbulence"),
    ("wind.sigma", [1.0, 1.0, 1.0], "wind.sigma"),
    ("wind.altitude", 2000.0, "wind.altitude"),
    ("aero.load_cd", -1.0, "aero.load_cd"),
    ("aero.uav_drag", [[0.1, 0.1, 0.1]], "aero.uav_drag"),
    ("actuators.thrust_max", -1.0, "actuators.thrust_max"),
    ("actuators.motor_tau", float("nan"), "actuators.motor_tau"),
    ("sensors.latency", -1, "sensors.latency"),
    ("sensors.position_noise", -0.1, "sensors.position_noise"),
    ("faults", [{"agent": 4, "time": 1.0, "kind": "release"}], "faults[0].agent"),
    ("faults", [{"agent": 1, "time": 1.0, "kind": "thrust-loss", "fraction": 1.5}], "faults[0].fraction"),
    ("faults", [{"agent": 1, "time": 1.0, "kind": "explode"}], "faults[0].kind"),
    ("controller.load_mass", 0.0, "controller.load_mass"),
    ("controller.uav_mass", [0.5, 0.5], "controller.uav_mass"),
    ("sim.seed", 1.5, "sim.seed"),
])
def test_bad_world_values_give_one_line_field_errors(key, value, field):
    with pytest.raises(ConfigError) as err:
        _smooth(**{key: value})
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(field), msg


def test_cli_bad_world_value_exits_2_with_one_line(tmp_path):
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "slung.cli", "run", "paper-gusty", "--out", str(tmp_path / "x"),
                        "--set", "sensors.latency=-2"], capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.strip().startswith("error: sensors.latency:") and len(p.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_controller_model_error_changes_only_the_controller():
    b = slung.build(_smooth(**{"controller.load_mass": 0.3, "controller.uav_mass": 0.55}))
    assert float(b.plant.m_L) == 0.225 and np.all(np.asarray(b.plant.m) == 0.5)
    assert float(b.control.m_L) == 0.3 and np.all(np.asarray(b.control.m) == 0.55)
    assert float(b.control.team.m_L) == 0.3
    assert b.world is None  # model error alone needs no world stage


# ---------------------------------------------------------------------------- through the simulator


def test_effects_off_give_the_plain_rows_bit_for_bit():
    """Every world section present at its default: no stage is built, the rows equal a run of
    the scenario as shipped bit for bit (same host), and the recorded reference rows (taken with
    no world stage, on another host) to rounding (tolerance in ``_fixtures.rows_to_rounding``)."""
    from pathlib import Path

    from _fixtures import rows_to_rounding

    ref = np.load(Path(__file__).parent / "data" / "rows_reference.npz")
    for name in ("paper-smooth", "paper"):
        keys = [k.split("/", 1)[1] for k in ref.files if k.startswith(name + "/") and "/dist_" not in k]
        n_rows = ref[f"{name}/t"].size
        plain = slung.scenarios.get(name).updated(**{"sim.duration": n_rows * 1e-3})
        sc = slung.scenarios.get(name)
        sc = validate_scenario(dict(sc.model_dump(), sim=dict(sc.model_dump()["sim"], duration=n_rows * 1e-3)))
        assert slung.build(sc).world is None
        cols, own = slung.simulate(sc).columns(), slung.simulate(plain).columns()
        assert len(keys) > 70 and not any(k.startswith(("wind_", "cable1_attached")) for k in cols)
        assert cols.keys() == own.keys()
        for k in cols:
            np.testing.assert_array_equal(cols[k], own[k], err_msg=f"{name} {k}")
        only_rows = {k: ref[k] for k in ref.files if k.startswith(name + "/") and "/dist_" not in k}
        assert rows_to_rounding(cols, _Npz(only_rows), name + "/") < 1


class _Npz(dict):
    """A dict that reads like a loaded npz (``.files``)."""

    @property
    def files(self):
        return list(self)


def test_neutral_effects_match_the_plain_run():
    """The stage on with effects that change nothing physical (a vanishing drag, and a fault after
    the end of the run, detected at once, so the allocation runs on its live mask): the same rows
    to round-off. (An unlimited exact mixer is checked alone above: the configuration keeps rotor
    thrust non-negative, and paper-smooth's first torques need negative rotor thrust.)"""
    plain = _smooth(**{"sim.duration": 0.2})
    neutral = plain.updated(**{"aero.uav_drag": [0.0, 0.0, 1e-300], "faults": [
        {"agent": 2, "time": 50.0, "kind": "thrust-loss", "fraction": 0.5, "detect_delay": 0.0}]})
    assert slung.build(neutral).world is not None
    ra, rb = slung.simulate(plain), slung.simulate(neutral)
    assert ra.status == rb.status == "ok", (ra.status, rb.status)
    a, b = ra.columns(), rb.columns()
    for k in a:
        np.testing.assert_allclose(b[k], a[k], rtol=1e-9, atol=1e-11, err_msg=k)
    assert np.all(b["wind_x"] == 0) and np.all(b["uav2_alive"] == 1) and np.all(b["uav2_in_allocation"] == 1)


def test_release_zero_tension_and_momentum_continuity():
    """Agent 1's cable released at 0.1 s: its tension and impulse are exactly zero from then on, and
    the momentum of the rest (load, agents 2 and 3) is continuous: over each step after the release
    it changes by the impulse of thrust and gravity alone, to 5 % of the impulse T_1 dt (7e-4 N s)
    the cable gave the rest over a step before it (the residual left is the step's quadrature of the
    rotating thrust axis); the step before the release shows that whole cable impulse."""
    t_r, dt = 0.1, 1e-3
    sc = _smooth(**{"sim.duration": 0.2, "faults": [{"agent": 1, "time": t_r, "kind": "release",
                                                     "detect_delay": 0.0, "handover": 0.0}]})
    r = slung.simulate(sc)
    assert r.status == "ok"
    c, t = r.columns(), r.t
    after = t >= t_r - 1e-9
    assert np.all(c["cable1_tension"][after] == 0.0) and np.all(c["cable1_impulse"][after] == 0.0)
    assert np.all(c["cable1_tension"][~after] > 0.5)
    np.testing.assert_array_equal(c["cable1_attached"], (~after).astype(float))
    np.testing.assert_array_equal(c["uav1_in_allocation"], (~after).astype(float))
    s = r.log.state
    m, m_L, g = 0.5, 0.225, 9.81
    p_rest = m_L * s.v_L + m * s.v[:, 1:].sum(1)
    from slung._quaternion import body_z

    bz = np.asarray(body_z(jnp.asarray(s.q)))
    f = r.log.f[:-1, 1:, None]  # the thrust held over step k -> k + 1, along the mean body axis
    thrust = (f * 0.5 * (bz[:-1, 1:] + bz[1:, 1:])).sum(1)
    F_ext = thrust - (2 * m + m_L) * g * np.array([0, 0, 1.0])
    resid = np.linalg.norm(np.diff(p_rest, axis=0) - dt * F_ext, axis=1)  # step k -> k + 1
    k_r = int(np.argmax(after))
    cable_impulse = c["cable1_tension"][k_r - 1] * dt  # what the cable gave the rest over one step, N s
    assert resid[k_r - 1] > 0.9 * cable_impulse  # the check sees the cable while it is there
    assert resid[k_r:k_r + 5].max() < 0.05 * cable_impulse, resid[k_r:k_r + 5]
    fm = r.metrics["world"]["faults"][0]
    load_err = np.linalg.norm(s.x_L - r.log.x_Ld, axis=1)
    assert fm == {"agent": 1, "kind": "release", "time": t_r, **W.recovery(t, load_err, t_r)}


def test_falling_bodies_reach_their_drag_terminal_velocities():
    """Every cable released and every rotor dead at t = 0, in a 0.5 m/s updraft. Level UAVs keep
    their attitude (no torque) and obey m dv/dt = -m g e3 - D (v - w): v_x = v0 e^{-d_x t/m},
    v_z = (w - m g/d_z)(1 - e^{-d_z t/m}). The load obeys m_L du/dt = -m_L g + c u^2 for
    u = v_z - w < 0: u = -v_T tanh(g t / v_T + artanh(w / v_T)), v_T = sqrt(m_L g / c). Drag is held
    over each 1 ms period (first order), so the tolerance is 2e-3 relative over 1 s."""
    faults = [{"agent": i, "time": 0.0, "kind": k} for i in (1, 2, 3) for k in ("release", "thrust-loss")]
    D, cd, A, w = [0.4, 0.3, 0.5], 1.0, 0.5, 0.5
    sc = _smooth(**{"sim.duration": 1.0, "faults": faults, "wind.mean": [0.0, 0.0, w], "aero.uav_drag": D,
                    "aero.load_cd": cd, "aero.load_area": A, "team.velocity": [[0.5, 0.0, 0.0]] * 3})
    r = slung.simulate(sc)
    assert r.status == "ok"
    t, s = r.t, r.log.state
    m, m_L, g = 0.5, 0.225, 9.81
    np.testing.assert_allclose(s.q, np.tile([1.0, 0, 0, 0], s.q.shape[:2] + (1,)), atol=1e-12)
    vx = 0.5 * np.exp(-D[0] * t / m)
    vz = (w - m * g / D[2]) * (1 - np.exp(-D[2] * t / m))
    np.testing.assert_allclose(s.v[:, :, 0], np.repeat(vx[:, None], 3, 1), rtol=2e-3, atol=1e-6)
    np.testing.assert_allclose(s.v[:, :, 2], np.repeat(vz[:, None], 3, 1), rtol=2e-3, atol=1e-6)
    c = 0.5 * 1.225 * cd * A
    vT = np.sqrt(m_L * g / c)
    u = -vT * np.tanh(g * t / vT + np.arctanh(w / vT))
    np.testing.assert_allclose(s.v_L[:, 2], w + u, rtol=2e-3, atol=1e-6)
    assert abs(s.v_L[-1, 2] - (w - vT)) < 0.05 * vT  # near terminal after 1 s
    cols = r.columns()
    assert np.all(cols["uav2_alive"] == 0.0) and np.all(cols["cable3_tension"] == 0.0)


def test_seeded_runs_repeat_and_a_batch_over_seeds_matches_single_runs():
    import tomllib

    sc = slung.scenarios.get("paper-gusty").updated(**{"sim.duration": 0.05, "sim.seed": 3})
    a = slung.simulate(sc).columns()
    again = slung.simulate(validate_scenario(tomllib.loads(sc.to_toml()))).columns()
    for k in a:
        np.testing.assert_array_equal(a[k], again[k], err_msg=k)
    from slung.sim import Runner

    runner = Runner(sc)
    other = sc.updated(**{"sim.seed": 4})
    batch = runner.run_batch([sc, other], keep_rows=True)
    b0, b1 = batch[0].columns(), batch[1].columns()
    for k in ("load_x", "uav1_qx", "wind_x", "uav2_rotor3_thrust"):
        np.testing.assert_allclose(b0[k], a[k], rtol=1e-12, atol=1e-15, err_msg=k)
    assert not np.allclose(b1["wind_x"], a["wind_x"])  # another seed, other turbulence
    rotors = np.stack([a[f"uav{i}_rotor{j}_thrust"] for i in (1, 2, 3) for j in (1, 2, 3, 4)])
    cmds = np.stack([a[f"uav{i}_rotor{j}_cmd"] for i in (1, 2, 3) for j in (1, 2, 3, 4)])
    limit = 2.5 * 0.5 * 9.81 / 4
    assert rotors.min() >= 0.0 and rotors.max() <= limit and cmds.min() >= 0.0 and cmds.max() <= limit


def test_world_public_api_is_documented():
    import inspect

    missing = []
    for name in W.__all__:
        obj = getattr(W, name)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            doc = (inspect.getdoc(obj) or "").strip()
            if not doc or doc.startswith(f"{name}("):  # a NamedTuple's generated signature is not a docstring
                missing.append(name)
    assert not missing, f"undocumented: {missing}"
