"""Turbulence that fits the mean wind (MIL-F-8785C low altitude), its altitude, its overrides,
and the refusal of what the filters cannot discretise."""

import subprocess
import sys

import jax
import numpy as np
import pytest

import slung
from slung.world import _wind as W
from slung.world._config import Wind
from slung._config import ConfigError

FT, KT = 0.3048, 0.514444


def _oracle(speed, h):
    """MIL-F-8785C by hand: W20 from the log profile (z0 = 0.15 ft), then the low-altitude sigma."""
    hf = h / FT
    w20 = speed * np.log(20 / 0.15) / np.log(hf / 0.15)
    d = 0.177 + 0.000823 * hf
    sw = 0.1 * w20
    return np.array([sw / d**0.4, sw / d**0.4, sw]), np.array([h / d**1.2, h / d**1.2, h])


@pytest.mark.parametrize("speed", [0.5, 3.0, 6.0, 10.0])
def test_intensity_fits_the_mean_wind(speed):
    """sigma grows with the mean wind, sigma_u / |mean| stays 0.229 at the 10 ft floor (and 0.172
    at 10 m), and at 3 m/s and 10 m it is the 0.515 / 0.515 / 0.272 m/s that fit a 3 m/s wind
    (the fixed ``moderate`` preset gives 2.9 m/s there, sigma_u / V = 0.97)."""
    for h, ratio in ((10 * FT, 0.229), (10.0, 0.172)):
        cfg = Wind(mean=[speed * 0.6, speed * 0.8, 0.0], turbulence="mean-wind", altitude=h)
        sigma, L = W.intensity(cfg)
        s0, L0 = _oracle(speed, h)
        np.testing.assert_allclose(sigma, s0, rtol=1e-12)
        np.testing.assert_allclose(L, L0, rtol=1e-12)
        assert abs(sigma[0] / speed - ratio) < 1e-3
    sigma, _ = W.intensity(Wind(mean=[3.0, 0, 0], turbulence="mean-wind", altitude=10.0))
    np.testing.assert_allclose(sigma, [0.515, 0.515, 0.272], atol=2e-3)
    moderate, _ = W.intensity(Wind(mean=[3.0, 0, 0], turbulence="moderate", altitude=10.0))
    assert moderate[0] / 3.0 > 0.9  # the preset is inconsistent with a 3 m/s wind


def test_simulated_turbulence_intensity_against_mean_wind():
    """The record the filters produce has the intensity of the mean-wind model: the sample sigma
    of a 40,000 s record at 50 Hz is within 5 % of it at 2 and 8 m/s (the slowest filter, L_u / V =
    11.5 s at 2 m/s, gives about 3500 correlation times: 1.7 % standard error), and the ratio of the
    two records' sigma is the ratio of the winds (4) within 7 %."""
    got = {}
    for speed in (2.0, 8.0):
        cfg = Wind(mean=[speed, 0, 0], turbulence="mean-wind")
        p = W.wind_params(cfg, 0.02, height=1.0)
        rec = np.asarray(W.turbulence_record(jax.random.PRNGKey(3), p, 2_000_000))
        sigma, _ = W.intensity(cfg, 1.0)
        np.testing.assert_allclose(rec.std(0), sigma, rtol=0.05)
        got[speed] = rec.std(0)
    np.testing.assert_allclose(got[8.0] / got[2.0], 4.0, rtol=0.07)


def test_altitude_is_the_team_height_clamped_at_10_ft():
    sc = slung.scenarios.get("paper-gusty")
    assert sc.wind.turbulence == "mean-wind" and sc.wind.altitude is None
    h = W.team_height(sc)
    assert abs(h - np.cos(np.pi / 6)) < 1e-12  # the paper's UAVs start 0.866 m up
    assert W.altitude(sc.wind, h) == 10 * FT  # clamped to the model's floor
    assert W.altitude(sc.wind, 20.0) == 20.0
    assert W.altitude(sc.wind, 5000.0) == 1000 * FT
    assert W.altitude(Wind(turbulence="light", altitude=50.0), 1.0) == 50.0  # explicit wins
    np.testing.assert_allclose(W.intensity(sc.wind, h)[0], _oracle(3.0, 10 * FT)[0], rtol=1e-12)


def test_explicit_sigma_and_scale_lengths_override():
    base = dict(mean=[4.0, 0, 0], turbulence="mean-wind", altitude=10.0)
    s0, L0 = W.intensity(Wind(**base))
    s1, L1 = W.intensity(Wind(**base, sigma=[0.1, 0.2, 0.3]))
    np.testing.assert_array_equal(s1, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(L1, L0)
    s2, L2 = W.intensity(Wind(**base, scale_length=[5.0, 6.0, 7.0]))
    np.testing.assert_array_equal(s2, s0)
    np.testing.assert_array_equal(L2, [5.0, 6.0, 7.0])
    s3, L3 = W.intensity(Wind(turbulence="custom", sigma=[1, 1, 1], scale_length=[9, 9, 9], mean=[4.0, 0, 0]))
    np.testing.assert_array_equal(s3, 1.0)
    np.testing.assert_array_equal(L3, 9.0)


def test_presets_keep_their_fixed_w20():
    sigma, L = W.intensity(Wind(turbulence="moderate", altitude=10.0))
    s0, L0 = W.preset("moderate", 10.0)
    np.testing.assert_array_equal(sigma, s0)
    np.testing.assert_array_equal(L, L0)


@pytest.mark.parametrize("key, value, field", [
    ("wind.mean", [1e6, 0.0, 0.0], "wind.mean"),
    ("wind.airspeed", 1e-300, "wind.airspeed"),
    ("wind.airspeed", 1e300, "wind.airspeed"),
    ("wind.scale_length", [1e-300, 1.0, 1.0], "wind.scale_length"),
    ("wind.scale_length", [1e-6, 1e-6, 1e-6], "wind.scale_length"),
    ("wind.scale_length", [1e300, 1.0, 1.0], "wind.scale_length"),
    ("wind.sigma", [1e300, 0.0, 0.0], "wind.sigma"),
])
def test_what_the_filters_cannot_discretise_is_refused_naming_the_field(key, value, field):
    sc = slung.scenarios.get("paper-gusty")
    with pytest.raises(ConfigError) as err:
        sc.updated(**{key: value})
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(field), msg


def test_edges_of_the_discretisable_range_build_and_keep_the_variance():
    """Just inside dt/tau = 100 and 1e-6 the filters build and the stationary variance is sigma^2."""
    from scipy.linalg import solve_discrete_lyapunov

    dt = 0.01
    for L in (5.0 * dt / 100 * 1.0001, 5.0 * dt * 0.999e6):  # tau = L / V just inside both ends
        cfg = Wind(mean=[5.0, 0, 0], turbulence="custom", sigma=[1.0, 1.0, 1.0], scale_length=[L] * 3)
        W.check(cfg, dt)
        A, B, C = W.filters(np.ones(3), np.full(3, L), 5.0)
        Phi, Qd = W.discretize(A, B, dt)
        P = solve_discrete_lyapunov(Phi, Qd)
        np.testing.assert_allclose(np.diag(C @ P @ C.T), 1.0, rtol=1e-6)


def test_cli_refuses_a_wind_beyond_the_filters_in_one_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "slung.cli", "run", "paper-gusty", "--out", str(tmp_path / "x"),
                        "--set", "wind.airspeed=1e300"], capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    err = p.stderr.strip()
    assert err.startswith("error: wind.airspeed:") and len(err.splitlines()) == 1, err
    assert not (tmp_path / "x").exists()
