"""Vehicle presets fill a scenario's masses, inertias and rotor figures from published sources;
the crazyflie-trio scenario is listed, and says truthfully whether it flies."""

from __future__ import annotations

import math
import tomllib

import pytest
from click.testing import CliRunner

import slung
from slung import presets
from slung.cli import main


def _bare(preset, n=3, **team):
    d = slung.scenarios.get("paper").model_dump(exclude_none=True)
    d["team"] = {"n": n, "preset": preset, "cable_length": [1.0] * n,
                 "position": [[0.5 * math.cos(2 * math.pi * k / n), 0.5 * math.sin(2 * math.pi * k / n),
                               math.sqrt(0.75)] for k in range(n)], **team}
    d.pop("actuators", None)
    return d


@pytest.mark.parametrize("name", list(presets.PRESETS))
def test_preset_fills_what_is_left_out(name):
    p = presets.PRESETS[name]
    sc = slung.validate_scenario(_bare(name, n=2))
    assert sc.team.mass == [p.mass] * 2
    assert sc.team.inertia == [list(p.inertia)] * 2
    for k, v in p.actuators.items():
        assert getattr(sc.actuators, k) == v, k
    assert not sc.actuators.enabled  # a preset never switches the rotor model on
    assert set(p.sources) >= {"mass", "inertia"} | set(k for k in p.actuators if k != "thrust_min")
    # the TOML of the resolved scenario reads back the same
    assert slung.Scenario.model_validate(tomllib.loads(sc.to_toml())) == sc


def test_published_figures():
    cf, hb = presets.PRESETS["crazyflie-2.1"], presets.PRESETS["hummingbird"]
    assert cf.mass == 0.027 and cf.actuators["arm_length"] == 0.046
    assert cf.actuators["thrust_max"] == pytest.approx(0.08786, abs=1e-5)  # 1.28192e-8 * 2618^2 N
    assert hb.mass == 0.716 and hb.actuators["thrust_max"] == pytest.approx(6.003, abs=1e-3)  # 8.54858e-6 * 838^2
    assert presets.PRESETS["paper"].inertia == (0.0232, 0.0232, 0.04)


def test_stated_values_win():
    sc = slung.validate_scenario({**_bare("hummingbird"), "actuators": {"motor_tau": 0.03}}
                                 | {"team": {**_bare("hummingbird")["team"], "mass": [1.0, 1.1, 1.2]}})
    assert sc.team.mass == [1.0, 1.1, 1.2] and sc.team.inertia[0] == [0.007, 0.007, 0.012]
    assert sc.actuators.motor_tau == 0.03 and sc.actuators.arm_length == 0.17


def test_apply_preset_replaces_and_unknown_names_fail():
    sc = presets.apply_preset(slung.scenarios.get("paper"), "crazyflie-2.1")
    assert sc.team.preset == "crazyflie-2.1" and sc.team.mass == [0.027] * 3
    assert sc.actuators.torque_coefficient == 5.964552e-3
    with pytest.raises(slung.ConfigError, match="^team.preset: unknown preset 'x'"):
        presets.apply_preset(sc, "x")
    with pytest.raises(slung.ConfigError, match="team.preset"):
        slung.validate_scenario(_bare("tello"))


def test_crazyflie_trio_is_listed_and_built():
    sc = slung.scenarios.get("crazyflie-trio")
    assert sc.team.n == 3 and sc.load.mass == 0.010 and sc.team.mass == [0.027] * 3
    assert sc.actuators.enabled
    out = CliRunner().invoke(main, ["scenarios"])
    assert out.exit_code == 0 and "crazyflie-trio" in out.output


def test_crazyflie_trio_description_tells_the_truth():
    """The listing says the trio fails with event_limit today; this runs it and checks. When it
    flies, this test fails until the listing says so."""
    text = slung.scenarios.DESCRIPTIONS["crazyflie-trio"]
    r = slung.simulate(slung.scenarios.get("crazyflie-trio").updated(**{"sim.duration": 4.0}), keep_rows=False)
    if "fails" in text:
        assert r.status != "ok" and r.status in text
        assert f"{r.t_fail:.1f} s" in text
    else:
        assert r.status == "ok"
