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


def _traced_lane_steps(monkeypatch, run):
    calls = []
    real = _lanes.step
    monkeypatch.setattr(_lanes, "step", lambda *a: (calls.append(1), real(*a))[1])
    import slung._simulate as S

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
