"""A tilted or spinning start of a rigid-body load: a start whose taut cables would extend is
refused in one line naming the field; a consistent spinning start and a tilted start on slack
cables fly (the latter stopped with ``event_limit`` at 0.137 s when the body rocked between its
diagonal pairs of cables, each impulse leaving the other pair a micrometre slack)."""

import numpy as np
import pytest

import slung
from slung import scenarios
from slung.errors import ConfigError

#: 3 deg of pitch, body to world
TILT = [float(np.cos(np.radians(1.5))), 0.0, float(np.sin(np.radians(1.5))), 0.0]


def test_spinning_start_with_the_uavs_at_rest_is_refused_naming_body_rate():
    """The plank at rest under hovering UAVs, spinning at (0.2, -0.1, 0.3) rad/s: corner 3 moves
    away from its UAV at 0.075 m/s, which an inextensible taut cable cannot allow."""
    with pytest.raises(ConfigError) as e:
        scenarios.get("plank").updated(**{"load.body_rate": [0.2, -0.1, 0.3]})
    msg = str(e.value)
    assert msg.startswith("load.body_rate: cable 3 is taut at the start and would extend at 0.0752 m/s"), msg
    assert "\n" not in msg


def test_load_velocity_away_from_taut_cables_is_refused():
    with pytest.raises(ConfigError, match=r"^load\.velocity: cable \d is taut at the start"):
        scenarios.get("plank").updated(**{"load.velocity": [0.0, 0.0, -0.1]})


def test_rates_that_keep_the_cables_at_length_are_accepted():
    """A yaw rate moves every corner across its cable (no extension); a roll and pitch rate with
    each UAV moving with its corner keeps every cable at length."""
    scenarios.get("plank").updated(**{"load.body_rate": [0.0, 0.0, 0.3]})
    w = np.array([0.2, -0.1, 0.0])
    r = np.asarray(scenarios.get("plank").load.attachments)
    scenarios.get("plank").updated(**{"load.body_rate": w.tolist(), "team.velocity": np.cross(w, r).tolist()})
    # a slack cable may be extending: it is not at its length
    scenarios.get("plank").updated(**{"load.position": [0.0, 0.0, 0.03], "load.velocity": [0.0, 0.0, -0.1]})


@pytest.mark.slow
def test_tilted_start_on_slack_cables_and_a_consistent_spin_fly():
    """Both starts fly the pose controller for 0.5 s with status ok; the tilted plank falls 3 cm
    into its cables and every cable ends taut at its length (1e-6 m)."""
    base = scenarios.get("plank").updated(**{"sim.duration": 0.5})
    tilted = base.updated(**{"load.quaternion": TILT, "load.position": [0.0, 0.0, 0.03]})
    w = np.array([0.2, -0.1, 0.0])
    r = np.asarray(base.load.attachments)
    spin = base.updated(**{"load.body_rate": w.tolist(), "team.velocity": np.cross(w, r).tolist()})
    for sc in (tilted, spin):
        res = slung.simulate(sc)
        assert res.status == "ok", (res.status, res.metrics.get("t_fail"))
        c = res.columns()
        assert np.all(np.isfinite(c["load_z"]))
        for i in range(1, 5):
            assert abs(c[f"cable{i}_length_error"][-1]) < 1e-6
