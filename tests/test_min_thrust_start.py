"""``min-thrust`` starts from its own hover formation, so ``ring --n 12`` flies with it and keeps
its separation (before, the run started in the min-norm formation, the desired positions were
pulled 1.28 m inward at once and the QP was infeasible from step 8: ``event_limit`` at 0.165 s)."""

import numpy as np

import slung
from slung import allocation as A
from slung.allocation import _constrained as aq


def _ring12_min_thrust():
    return slung.scenarios.get("ring", n=12).updated(**{"allocation.method": "min-thrust"})


def _min_distance(x):
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    return d[~np.eye(x.shape[0], dtype=bool)].min()


def test_hover_formation_of_the_ring_is_the_separation_limited_ring():
    sc = _ring12_min_thrust()
    x, a = aq.hover_formation(sc)
    X = x - np.asarray(sc.load.position)
    L = sc.team.cable_length[0]
    np.testing.assert_allclose(np.linalg.norm(X, axis=1), L, rtol=1e-12)  # on the cable sphere
    # closed form: 12 evenly spaced UAVs whose neighbours are exactly d_min = 0.5 m apart
    r = 0.25 / np.sin(np.pi / 12)
    np.testing.assert_allclose(np.hypot(X[:, 0], X[:, 1]), r, rtol=1e-8)
    assert abs(_min_distance(x) - 0.5) < 1e-8
    # the nominal directions put the min-norm reference split along the new cables
    F = np.array([0.0, 0.0, -sc.load.mass * sc.sim.gravity])
    t = np.asarray(A.min_norm(F, A.Team(a, 0.0, 0.0, 10.0)))
    np.testing.assert_allclose(t / np.linalg.norm(t, axis=1, keepdims=True), -X / L, atol=1e-9)
    # min-norm and qp keep the given formation: only min-thrust moves it
    assert aq.QP.start(sc.updated(**{"allocation.method": "qp"})).team.position == sc.team.position
    moved = aq.MIN_THRUST.start(sc)
    np.testing.assert_array_equal(np.asarray(moved.team.position), x)


def test_ring_12_flies_with_min_thrust_and_keeps_its_separation():
    sc = _ring12_min_thrust().updated(**{"sim.duration": 3.0})
    r = slung.simulate(sc)
    assert r.status == "ok"
    assert r.metrics["load_error"]["all"]["max"] < 0.02
    c = r.columns()
    x = np.stack([np.stack([c[f"uav{i}_{a}"] for a in "xyz"], -1) for i in range(1, 13)], 1)  # (T, n, 3)
    xd = np.stack([np.stack([c[f"uav{i}_ref_{a}"] for a in "xyz"], -1) for i in range(1, 13)], 1)
    sep = min(_min_distance(x[k]) for k in range(0, x.shape[0], 10))
    sep_d = min(_min_distance(xd[k]) for k in range(0, xd.shape[0], 10))
    # desired positions keep d_min = 0.5 m to the linearisation's second order; the UAVs track them
    assert sep_d > 0.5 - 5e-3 and sep > 0.5 - 2e-2, (sep_d, sep)
    infeasible = np.asarray(c.get("alloc_infeasible", np.zeros(1)))
    assert not infeasible.any()
