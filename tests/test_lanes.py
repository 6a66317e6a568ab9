"""The lane-last plant of batched programs (slung.dynamics._lanes) against the vmap-ed step.

Oracle: ``jax.vmap(slung.dynamics.step)``, the step every unbatched run uses, on the same
states; the two differ only in how XLA orders the arithmetic, so every float field agrees to
1e-12 of its largest value and every count and flag exactly. The states come from the printed
``paper`` case, whose rows include located taut events, slack cables and taut impulses.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import slung
from slung.dynamics import Inputs, Params, State, _lanes, step
from slung.dynamics._cables import PullOnly


@pytest.fixture(scope="module")
def paper_rows():
    sc = slung.scenarios.get("paper").updated(**{"sim.duration": 1.5})
    res = slung.simulate(sc)
    return sc, res.log


def _batch(sc, log, cables):
    ev = np.asarray(log.events)
    idx = np.concatenate([np.nonzero(ev > 0)[0][:24], np.linspace(0, len(ev) - 1, 16).astype(int)])
    B = len(idx)
    S = State(*[np.asarray(getattr(log.state, f))[idx] for f in State._fields])
    rng = np.random.default_rng(3)
    U = Inputs(np.asarray(log.f)[idx], np.asarray(log.tau)[idx], 0.1 * rng.standard_normal((B, 3, 3)),
               0.1 * rng.standard_normal((B, 3)))
    p = slung.build(sc).plant
    P = Params(np.asarray(p.m)[None] * (1 + 0.02 * rng.standard_normal((B, 3))), np.broadcast_to(p.J, (B, 3, 3)),
               np.broadcast_to(p.L, (B, 3)), np.full(B, float(p.m_L)), np.full(B, float(p.g)), cables)
    return S, U, P, int((ev[idx] > 0).sum())


@pytest.mark.parametrize("cables", ["pull-only", "rigid"])
def test_lane_last_step_equals_the_vmapped_step(paper_rows, cables):
    sc, log = paper_rows
    S, U, P, with_events = _batch(sc, log, cables)
    assert with_events >= 10  # the batch exercises the event loop and its bisection
    h = slung.build(sc).dt
    want = jax.jit(jax.vmap(lambda s, u, p: step(s, u, p, h)))(S, U, P)
    got = jax.jit(lambda s, u, p: _lanes.from_lanes(_lanes.step(*_lanes.to_lanes((s, u, p)), h)))(S, U, P)
    for a, b in zip(jax.tree_util.tree_leaves(want), jax.tree_util.tree_leaves(got)):
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape and a.dtype == b.dtype
        if a.dtype.kind in "bi":
            np.testing.assert_array_equal(a, b)
        else:
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * max(1.0, float(np.max(np.abs(a)))))
    if cables == "pull-only":
        assert int(np.sum(np.asarray(want[1].events))) >= 10


def assert_same_outputs(want, got):
    """The lane-last controller's outputs ``got`` equal the vmap-ed controller's ``want``: the same
    tree and shapes, every leaf within 1e-12 of its largest value (rounding)."""
    assert jax.tree_util.tree_structure(want) == jax.tree_util.tree_structure(got)
    for a, c in zip(jax.tree_util.tree_leaves(want), jax.tree_util.tree_leaves(got)):
        a, c = np.asarray(a), np.asarray(c)
        assert a.shape == c.shape
        np.testing.assert_allclose(c, a, rtol=0, atol=1e-12 * max(1.0, float(np.max(np.abs(a)))))


def _traced_lane_steps(monkeypatch, run):
    calls = []
    real = _lanes.step
    monkeypatch.setattr(_lanes, "step", lambda *a: (calls.append(1), real(*a))[1])
    import slung.sim._program as S

    monkeypatch.setattr(S, "_PROGRAMS", type(S._PROGRAMS)())  # compile here, whatever ran before
    monkeypatch.setattr(S._program_cache, "path_for", lambda *a: None)
    run()
    return len(calls)


def test_batched_programs_run_the_plant_lane_last_and_single_runs_do_not(monkeypatch):
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.02, "load.mass": 0.2311})
    r = slung.Runner(sc)
    assert _traced_lane_steps(monkeypatch, lambda: slung.simulate(sc)) == 0
    out = []
    assert _traced_lane_steps(monkeypatch, lambda: out.extend(r.run_batch([sc, sc.updated(**{"load.mass": 0.25})])))
    single = slung.simulate(sc)
    assert [o.status for o in out] == ["ok", "ok"]
    np.testing.assert_allclose(out[0].metrics["load_error"]["all"]["max"], single.metrics["load_error"]["all"]["max"],
                               rtol=1e-9)


class _Stiff(PullOnly):
    """A user's cable model (here the pull-only one under another type): no lane-last form."""

    name = "user-pull-only"


def test_a_users_cable_model_runs_batched_under_vmap(monkeypatch):
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.02, "load.mass": 0.2313})
    assert not _lanes.supports(_Stiff())
    r = slung.Runner(sc, cables=_Stiff())
    out = []
    assert _traced_lane_steps(monkeypatch, lambda: out.extend(r.run_batch([sc, sc.updated(**{"load.mass": 0.25})])))\
        == 0
    ref = slung.Runner(sc).run_batch([sc, sc.updated(**{"load.mass": 0.25})])
    for a, b in zip(out, ref):
        assert a.status == b.status == "ok"
        np.testing.assert_allclose(a.metrics["load_error"]["all"]["max"], b.metrics["load_error"]["all"]["max"],
                                   rtol=1e-9)


# ------------------------------------------------------------------------------ the controller
@pytest.mark.slow
@pytest.mark.parametrize("changes", [
    {},
    {"allocation.method": "min-norm"},
    {"gains.attitude.rate_error": "frame-consistent", "controller.load_sign": "printed",
     "gains.uav.alpha_rate_term": False},
    {"gains.uav.feedforward": "uav", "gains.uav.drag_feedforward": True, "aero.uav_drag": [0.2, 0.3, 0.4]},
    {"gains.uav.feedforward": "uav", "gains.uav.alpha_rate_term": False},
])
def test_lane_last_controller_equals_the_vmapped_one(changes):
    """Every output of the lane-last hierarchical controller (inputs, memory, the logged signals)
    equals the vmap-ed controller to 1e-12 of its largest value, on states of a run, per-lane
    masses and integrator memories."""
    from slung.control import _lanes as lanes_control
    from slung.reference import reference_derivatives

    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.3, **changes})
    log = slung.simulate(sc).log
    b = slung.build(sc)
    tr = b.trial()
    assert lanes_control.supports(b.controller)
    idx = np.arange(0, 300, 10)
    B = len(idx)
    S = jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], log.state)
    rng = np.random.default_rng(5)
    bc = lambda x: np.broadcast_to(np.asarray(x), (B,) + np.shape(x)).copy()  # noqa: E731
    cp = jax.tree_util.tree_map(bc, tr.control)
    cp = cp._replace(m=cp.m * (1 + 0.02 * rng.standard_normal(cp.m.shape)))
    mem = jax.tree_util.tree_map(lambda x: 0.01 * rng.standard_normal((B,) + np.shape(x)), b.memory0)
    t = idx * b.dt
    ref = jax.vmap(lambda t_, r: reference_derivatives(b.reference, t_, r))(t, jax.tree_util.tree_map(bc, tr.ref))
    want = jax.jit(jax.vmap(b.controller))(t, S, ref, cp, mem)
    got = jax.jit(lambda *a: _lanes.from_lanes(lanes_control.control(b.controller, *_lanes.to_lanes(a))))(
        t, S, ref, cp, mem)
    assert_same_outputs(want, got)

    # The finiteness flag of the logged signals, per lane: a NaN integrator memory in lane 4 reaches
    # them (through the error state chi), an infinite body rate in lane 7 only the torque.
    mem, S = mem._replace(int_e=np.array(mem.int_e)), S._replace(w=np.array(S.w))
    mem.int_e[4, 1, 2] = np.nan
    S.w[7, 0, 1] = np.inf
    want = jax.jit(jax.vmap(b.controller))(t, S, ref, cp, mem)
    (_, _, out), ok = jax.jit(lambda *a: _lanes.from_lanes(
        lanes_control.control(b.controller, *_lanes.to_lanes(a), finite=True)))(t, S, ref, cp, mem)
    expect = [all(np.isfinite(np.asarray(x)[i]).all() for x in jax.tree_util.tree_leaves(want[2])) for i in range(B)]
    assert not expect[4] and expect[7] and sum(expect) == B - 1
    np.testing.assert_array_equal(np.asarray(ok), expect)


def test_all_finite_is_exact_per_lane_and_survives_overflow():
    """``all_finite`` (one sum first, lanes one by one only when it is not finite) gives each
    lane's own answer: a NaN or an infinity fails only its lane, and values whose sum overflows
    are still finite."""
    rng = np.random.default_rng(1)
    tree = {"a": rng.standard_normal((3, 3, 8)), "b": rng.standard_normal((8,)), "c": np.arange(8)}
    f = jax.jit(_lanes.all_finite)
    np.testing.assert_array_equal(f(tree), np.ones(8, bool))
    tree["a"][2, 1, 3], tree["b"][5] = np.nan, -np.inf
    np.testing.assert_array_equal(f(tree), [i not in (3, 5) for i in range(8)])
    big = {"a": np.full((3, 3, 8), 1e308), "b": np.full(8, 1e308)}
    np.testing.assert_array_equal(f(big), np.ones(8, bool))


def test_only_the_built_in_composition_has_a_lane_last_controller():
    from slung.control import _hierarchical as H
    from slung.control import _lanes as lanes_control

    assert lanes_control.supports(H.Hierarchical(allocate=slung.allocation.paper, attitude=H.QuaternionAttitude()))
    assert not lanes_control.supports(H.Hierarchical(allocate=lambda F, team: slung.allocation.paper(F, team),
                                                     attitude=H.QuaternionAttitude()))
    assert not lanes_control.supports(H.Hierarchical(allocate=slung.allocation.paper,
                                                     attitude=lambda *a: jnp.zeros((3, 3))))
    qp = slung.build(slung.scenarios.get("paper-smooth").updated(**{"allocation.method": "qp"})).controller
    assert not lanes_control.supports(qp)


def test_batched_programs_run_the_controller_lane_last_unless_agents_can_fail(monkeypatch):
    from slung.control import _lanes as lanes_control

    calls = []
    real = lanes_control.control
    monkeypatch.setattr(lanes_control, "control", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    base = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.02, "load.mass": 0.2319})
    trials = [base, base.updated(**{"load.mass": 0.26})]
    assert _traced_lane_steps(monkeypatch, lambda: slung.Runner(base).run_batch(trials)) > 0 and calls
    calls.clear()
    windy = base.updated(**{"wind.mean": [2.0, 0.0, 0.0]})
    out = []
    assert _traced_lane_steps(monkeypatch, lambda: out.extend(slung.Runner(windy).run_batch([windy, windy])))
    assert calls and [o.status for o in out] == ["ok", "ok"]
    for o in out:  # the lanes equal the single run
        np.testing.assert_allclose(o.metrics["load_error"]["all"]["max"],
                                   slung.simulate(windy).metrics["load_error"]["all"]["max"], rtol=1e-9)
    calls.clear()
    # a fault gives the allocation a live mask, which only the vmap-ed controller takes
    failing = base.updated(**{"faults": [{"agent": 2, "time": 0.01, "kind": "release"}]})
    out = []
    assert _traced_lane_steps(monkeypatch, lambda: out.extend(slung.Runner(failing).run_batch([failing, failing])))
    assert not calls and len(out) == 2
    single = slung.simulate(failing)
    assert [o.status for o in out] == [single.status] * 2


@pytest.mark.slow
@pytest.mark.parametrize("changes", [{"sim.substeps": 2}, {"sim.cables": "rigid"}, {"sim.log_every": 5}])
def test_batched_rows_equal_single_runs_to_rounding(changes):
    """The printed case (taut events) in a 2-lane batch with rows kept: every lane's rows equal its
    own simulate() run to 1e-12 of each column's largest value (located taut impulses to 1e-9 N s, as
    in test_speed_paths: the bisected event time turns a 1e-15 state difference into about 1e-11 N s),
    and the statuses match."""
    sc = slung.scenarios.get("paper").updated(**{"sim.duration": 0.25, **changes})
    trials = [sc, sc.updated(**{"load.mass": 0.25})]
    for t, o in zip(trials, slung.Runner(sc).run_batch(trials, keep_rows=True)):
        r = slung.simulate(t)
        assert o.status == r.status == "ok"
        a, b = o.columns(), r.columns()
        assert a.keys() == b.keys()
        for k in a:
            x, y = np.asarray(a[k], float), np.asarray(b[k], float)
            assert x.shape == y.shape
            atol = 1e-9 if k.endswith("_impulse") else 1e-12 * max(1.0, float(np.max(np.abs(y))))
            np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=k)
