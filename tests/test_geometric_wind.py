"""The geometric law's hardware gain set in wind: it carries the team's rotor drag and a steady
wind force with the UAVs' own thrust (drag feed-forward, UAV integrals, the team's external-force
observer), where the load loop alone let the load drift metres downwind; the printed set has none
of it."""

import numpy as np
import pytest

import slung
from slung.control import _gains as G


def _geometric(**changes):
    return slung.scenarios.get("paper-gusty").updated(**{"controller.law": "geometric", **changes})


def test_the_printed_set_keeps_none_of_it():
    gp = G.resolve(_geometric(**{"gains.set": "printed"})).gains.geometric
    assert (gp.k_iq, gp.drag_feedforward, gp.observer) == (0.0, False, 0.0)
    assert G.geometric_uav_integral_limit(_geometric(**{"gains.set": "printed"})) is None


def test_the_hardware_set_bounds_them_by_the_thrust_room():
    sc = _geometric()
    d = G.design(sc)
    gh = G.resolve(sc).gains.geometric
    assert gh.drag_feedforward and gh.observer == pytest.approx(d.w_uav)
    assert gh.k_iq == pytest.approx(d.w_uav**3 / G.INTEGRAL_RATIO)
    m = float(sc.team.mass if np.isscalar(sc.team.mass) else sc.team.mass[0])
    # |m_i k_iq int e_i| <= INTEGRAL_SHARE dF_i, and the observer's force <= INTEGRAL_SHARE sum_i dF_i
    lim = G.geometric_uav_integral_limit(sc)
    assert lim.shape == (3, 3)
    np.testing.assert_allclose(m * gh.k_iq * lim, G.INTEGRAL_SHARE * d.thrust_room, rtol=1e-12)
    np.testing.assert_allclose(G.geometric_observer_limit(sc), 3 * G.INTEGRAL_SHARE * d.thrust_room, rtol=1e-12)


@pytest.mark.slow
def test_the_hardware_set_holds_a_steady_wind():
    """paper-gusty's 3 m/s mean wind without turbulence, 20 s, steady window from 10 s. Measured
    0.58 m steady max and 0.31 m steady RMS (before: 9.98 m and 8.87 m, the load downwind)."""
    r = slung.simulate(_geometric(**{"wind.turbulence": "none"}))
    assert r.status == "ok"
    steady = r.metrics["load_error"]["steady"]
    assert steady["max"] < 1.0
    assert steady["rms"] < 0.4


@pytest.mark.parametrize("key, value, message", [
    ("gains.geometric.observer", -1.0, "gains.geometric.observer: gains must be non-negative"),
    ("gains.geometric.k_iq", float("nan"), "gains.geometric.k_iq: must be finite (got NaN or inf)"),
    ("gains.geometric.observer", 1000.0, "gains.geometric.observer: 1000 rad/s must be below 1 / sim.control_dt"),
])
def test_bad_observer_and_integral_gains_are_refused_in_one_line(key, value, message):
    from slung._config import ConfigError

    with pytest.raises(ConfigError) as e:
        slung.scenarios.get("paper-smooth").updated(**{key: value})
    assert message in str(e.value) and "\n" not in str(e.value)
