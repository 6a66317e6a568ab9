"""The team force observer of the paper's hierarchical law (``gains.uav.observer``, opt-in): it
estimates the team's external force from the team's momentum, in which the cable tensions cancel,
and feeds it forward; off by default, where nothing changes."""

import pytest

import slung
from slung._config import ConfigError
from slung.control import _lanes
from slung.allocation import paper
from slung.control._hierarchical import QUATERNION, Hierarchical

HOVER = {"reference.radius": 1e-9, "reference.climb_rate": 0.0}


def test_off_by_default_and_the_lane_form_with_it_or_without():
    sc = slung.scenarios.get("paper-gusty")
    assert sc.gains.uav.observer == 0.0
    build = lambda s: Hierarchical().specialise(s, allocate=paper, attitude=QUATERNION)
    assert build(sc).observer == 0.0
    on = build(sc.updated(**{"gains.uav.observer": 2.5}))
    assert on.observer == 2.5
    assert _lanes.supports(build(sc)) and _lanes.supports(on)  # both take the lane-last batched path


@pytest.mark.parametrize("value, message", [
    (-1.0, "gains.uav.observer: gains must be non-negative"),
    (1000.0, "gains.uav.observer: 1000 rad/s must be below 1 / sim.control_dt"),
])
def test_a_bad_bandwidth_is_refused_in_one_line(value, message):
    with pytest.raises(ConfigError) as e:
        slung.scenarios.get("paper-gusty").updated(**{"gains.uav.observer": value})
    assert message in str(e.value) and "\n" not in str(e.value)


@pytest.mark.slow
def test_it_rejects_the_gusts_of_a_3_m_s_wind_in_hover():
    """paper-gusty's hardware set holding the load still in its 3 m/s wind with turbulence (seed 0,
    20 s, steady window from 10 s): measured 5.2 cm steady max with the observer at the UAV loop's
    2.52 rad/s, 14.1 cm without it."""
    sc = slung.scenarios.get("paper-gusty").updated(**{**HOVER, "gains.uav.observer": 2.5177})
    r = slung.simulate(sc)
    assert r.status == "ok"
    assert r.metrics["load_error"]["steady"]["max"] < 0.07
