"""A dead UAV on its cable, and ``jettison``: the failed agent's cable released once it is known.

* The masks: a fault with ``jettison`` detaches the agent's cable from the first control step at
  or after the time the controller knows (fault time + detect_delay), and not before; without it
  a ``thrust-loss`` leaves the cable attached for good.
* ``jettison`` needs ``detect_delay`` and a cable that can be released: one line each, naming
  ``faults[k].jettison``.
* Flight (slow), ``ring-failure`` (6 UAVs, cables L = 2 m) with agent 1 dead (thrust-loss 0) at 1 s
  and known at 1.1 s: left on its cable it falls freely from L cos 30 deg above the load to L cos 30
  deg below it, 2 L cos 30 deg = 3.46 m in sqrt(2 (3.46 m) / g) = 0.840 s, and the snatch when its
  cable comes taut throws the load (metres off within a second; the survivors hold it within 1 cm
  until then);
  jettisoned at detection, it leaves the team as a released cable does and the load stays within
  5 cm with every survivor's thrust near hover.
"""

import jax
import numpy as np
import pytest

import slung
from slung import ConfigError
from slung import world as W


def test_jettison_detaches_the_cable_once_the_fault_is_known():
    masks = jax.jit(W.masks, static_argnums=2)  # one small program instead of op-by-op dispatch
    p = W.fault_params([W.Fault(agent=2, time=1.0, kind="thrust-loss", fraction=0.0, detect_delay=0.1,
                                jettison=True),
                        W.Fault(agent=3, time=1.0, kind="thrust-loss", fraction=0.0, detect_delay=0.1)])
    for t, attached in ((0.5, [True, True, True]), (1.0, [True, True, True]), (1.099, [True, True, True]),
                        (1.1, [True, False, True]), (5.0, [True, False, True])):
        att, scale, _ = (np.asarray(a) for a in masks(t, p, 3))
        np.testing.assert_array_equal(att, attached, err_msg=str(t))
        np.testing.assert_array_equal(scale, [1.0, 0.0, 0.0] if t >= 1.0 else [1.0, 1.0, 1.0])
    # the same fault list without jettison: the dead UAVs stay on their cables
    q = W.fault_params([W.Fault(agent=2, time=1.0, kind="thrust-loss", fraction=0.0, detect_delay=0.1)])
    assert np.asarray(masks(5.0, q, 3)[0]).all()


@pytest.mark.parametrize("changes, why", [
    ({"faults": [{"agent": 1, "time": 1.0, "kind": "thrust-loss", "jettison": True}]}, "needs detect_delay"),
    ({"sim.cables": "rigid", "faults": [{"agent": 1, "time": 1.0, "kind": "thrust-loss", "jettison": True,
                                         "detect_delay": 0.1}]}, "a rigid rod cannot be released"),
])
def test_jettison_needs_detection_and_a_releasable_cable(changes, why):
    with pytest.raises(ConfigError) as err:
        slung.scenarios.get("paper-smooth").updated(**changes)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("faults[0].jettison: ") and why in msg, msg


def _dead(jettison):
    sc = slung.scenarios.get("ring-failure")
    f = {"agent": 1, "time": 1.0, "kind": "thrust-loss", "fraction": 0.0, "detect_delay": 0.1}
    if jettison:
        f["jettison"] = True
    return slung.simulate(sc.updated(**{"faults": [f], "sim.duration": 2.2}))


@pytest.mark.slow
def test_dead_uav_on_its_cable_snatches_the_load_and_jettison_holds():
    L = slung.scenarios.get("ring-failure").team.cable_length[0]
    fall = np.sqrt(2 * 2 * L * np.cos(np.pi / 6) / 9.81)  # 0.840 s for L = 2 m
    r = _dead(False)
    c = r.columns()
    t = np.asarray(r.t)
    err = np.linalg.norm(np.stack([np.asarray(c["load_" + a]) - np.asarray(c["load_ref_" + a]) for a in "xyz"], 1), axis=1)
    T1 = np.asarray(c["cable1_tension"])
    falling = (t > 1.0 + 1e-9) & (t < 1.0 + fall - 0.01)
    assert np.all(T1[falling] == 0.0)  # it falls freely past the load ...
    assert err[t < 1.0 + fall - 0.01].max() < 0.05  # ... which the survivors hold until then (8 mm)
    snatch = t[np.argmax((t > 1.0 + 1e-9) & (T1 > 1.0))]
    assert abs(snatch - (1.0 + fall)) < 0.02, (snatch, fall)  # its cable comes taut below the load
    assert err[t >= snatch].max() > 0.5  # and the snatch throws the load (0.67 m by 2.2 s)
    j = _dead(True)
    assert j.status == "ok", j.status
    fm = j.metrics["world"]["faults"][0]
    assert fm["peak_error"] < 0.05 and fm["recovery_time"] == 0.0, fm
    cj = j.columns()
    tj = np.asarray(j.t)
    assert np.all(np.asarray(cj["cable1_attached"])[tj >= 1.1 - 1e-9] == 0.0)
    assert np.all(np.asarray(cj["cable1_attached"])[tj < 1.1 - 1e-9] == 1.0)
    hover = 0.5 * 9.81 + 0.075 * 6 * 9.81 / 5  # a survivor's share of the load and its own weight
    f = np.stack([np.asarray(cj[f"uav{i}_thrust"]) for i in range(2, 7)], 1)
    assert f.max() < 1.2 * hover, f.max()
