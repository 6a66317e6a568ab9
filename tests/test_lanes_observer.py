"""The team force observer (``gains.uav.observer``) on the lane-last controller of batched programs.

Oracles: the ``vmap``-ed controller and single ``simulate()`` runs. The two layouts differ only in
how XLA orders the arithmetic, so every controller output (inputs, memory with the observer's
integral, logged signals) agrees to 1e-12 of its largest value, and a lane's metrics equal its
single run's to rtol 1e-9, the tolerances of ``tests/test_lanes.py``.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

import slung
from slung.control import _lanes as lanes_control
from slung.dynamics import _lanes
from test_lanes import _traced_lane_steps, assert_same_outputs

# The hardware set (drag feed-forward, UAV integrals with anti-windup) with the observer, in a 2 m/s wind.
CHANGES = {"sim.duration": 0.3, "gains.set": "hardware", "gains.uav.observer": 2.5177,
           "wind.mean": [2.0, 0.0, 0.0]}


@pytest.fixture(scope="module")
def observed():
    sc = slung.scenarios.get("paper-smooth").updated(**CHANGES)
    return sc, slung.simulate(sc)


@pytest.mark.slow
def test_lane_last_controller_with_the_observer_equals_the_vmapped_one(observed):
    """Every output equals the vmap-ed controller's to 1e-12 of its largest value, on states of a
    run, per-lane masses and memories, with the observer started in some lanes and not in others."""
    from slung.reference import reference_derivatives

    sc, single = observed
    b = slung.build(sc)
    tr = b.trial()
    assert b.controller.observer > 0 and tr.control.drag is not None and tr.control.int_limits is not None
    assert lanes_control.supports(b.controller)
    idx = np.arange(0, 300, 15)
    B = len(idx)
    S = jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], single.log.state)
    rng = np.random.default_rng(7)
    bc = lambda x: np.broadcast_to(np.asarray(x), (B,) + np.shape(x)).copy()  # noqa: E731
    cp = jax.tree_util.tree_map(bc, tr.control)
    cp = cp._replace(m=cp.m * (1 + 0.02 * rng.standard_normal(cp.m.shape)))
    mem = jax.tree_util.tree_map(lambda x: 0.01 * rng.standard_normal((B,) + np.shape(x)), b.memory0)
    mem = mem._replace(xi=rng.standard_normal((B, 3)), started=(np.arange(B) % 3 > 0).astype(float))
    t = idx * b.dt
    ref = jax.vmap(lambda t_, r: reference_derivatives(b.reference, t_, r))(t, jax.tree_util.tree_map(bc, tr.ref))
    want = jax.jit(jax.vmap(b.controller))(t, S, ref, cp, mem)
    got = jax.jit(lambda *a: _lanes.from_lanes(lanes_control.control(b.controller, *_lanes.to_lanes(a))))(
        t, S, ref, cp, mem)
    assert_same_outputs(want, got)
    # the observer acts: its integral moved, and started lanes feed a force the others do not
    assert np.all(np.asarray(got[1].started) == 1)
    assert not np.allclose(np.asarray(got[1].xi), mem.xi)


@pytest.mark.slow
def test_batched_runs_with_the_observer_run_lane_last_and_equal_single_runs(monkeypatch, observed):
    sc, single = observed
    calls = []
    real = lanes_control.control
    monkeypatch.setattr(lanes_control, "control", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    heavier = sc.updated(**{"load.mass": 0.25})
    out = []
    assert _traced_lane_steps(monkeypatch, lambda: out.extend(slung.Runner(sc).run_batch([sc, heavier])))
    assert calls  # the lane-last controller, not the vmap-ed one
    assert [o.status for o in out] == ["ok", "ok"] and single.status == "ok"
    for o, r in zip(out, [single, slung.simulate(heavier)]):
        for k in ("max", "rms"):
            np.testing.assert_allclose(o.metrics["load_error"]["all"][k], r.metrics["load_error"]["all"][k],
                                       rtol=1e-9)
