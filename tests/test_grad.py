"""Derivatives of a run's cost (slung.value_and_grad) against central differences of the run.

Oracle: a fourth-order central difference of the same cost, through :func:`slung.rollout`
(compiled once, called at perturbed parameters), with a step of 1e-5 of each parameter (1e-5 for
one smaller than 1), 1e-4 for the initial body rates (zero). The step is bounded on both sides,
measured on the run without events: below, the run's rounding (the body rates' derivative is
5e-5 off at a step of 1e-6, 7e-6 at 1e-5, 6e-7 at 1e-4); above, the cost's curvature and, for
the reference's centre, a nearby change of regime (the load mass's derivative 1.3e-5 off at 1e-3;
the centre's 3.3e-6 at 1e-4, 3e-10 at 1e-5). A parameter whose derivative is tiny against the
cost is not a fair test at 1e-6 (the spiral's rate: 7e-7 against a cost of 0.03, 2.3e-5 off).
Tolerances: 1e-6 relative to the largest component for a run with no taut event; 1e-4 for runs
with one and with several events (measured: within 1e-9 and 5e-7).
"""

import jax
from jax.flatten_util import ravel_pytree
import numpy as np
import pytest

import slung
from slung._grad import _get, _resolve, _set
from slung.errors import ConfigError


def _scenario(duration, dz=0.0, swing=0.0):
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": duration})
    if dz:  # the load raised: every cable starts slack, and they come taut together
        sc = sc.updated(**{"load.position": [0.0, 0.0, dz]})
    if swing:  # the load moved towards UAV 3 on the cables of UAVs 1 and 2: cable 3 starts slack
        a = 0.3535533905932737  # UAVs 1 and 2 at (-a, +-a, cos 30 deg), cables 1 m
        z = 0.8660254037844387 - np.sqrt(1 - (swing + a) ** 2 - a**2)
        sc = sc.updated(**{"load.position": [swing, 0.0, float(z)]})
    return sc


def _central(cost, sc, names, step=1e-5):
    """{name: 4th-order central difference of cost(run) in each component of that parameter}."""
    fn, tr = slung.rollout(sc)
    paths = {n: _resolve(n) for n in names}
    p0 = {n: _get(tr, paths[n], n) for n in names}
    flat0, unravel = ravel_pytree(p0)
    flat0 = np.asarray(flat0)

    def tr_of(flat):
        t = tr
        for n, v in unravel(flat).items():
            t = _set(t, paths[n], v)
        return t

    f = jax.jit(lambda flat: cost(fn(tr_of(flat))[0]))
    out = np.empty_like(flat0)
    for i in range(flat0.size):
        h = step * max(1.0, abs(flat0[i]))
        e = np.zeros_like(flat0)
        e[i] = h
        fp1, fm1, fp2, fm2 = (float(f(flat0 + k * e)) for k in (1, -1, 2, -2))
        out[i] = (8 * (fp1 - fm1) - (fp2 - fm2)) / (12 * h)
    return jax.tree_util.tree_map(np.asarray, unravel(out))


def _rel(ad, fd):
    a, b = (np.concatenate([np.ravel(x) for x in jax.tree_util.tree_leaves(t)]) for t in (ad, fd))
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_bad_parameter_and_cost_are_one_line_errors():
    sc = _scenario(0.01)
    with pytest.raises(ConfigError, match=r"^wrt: gains\.nope: no such parameter"):
        slung.value_and_grad("rms_load_error", sc, wrt="gains.nope")
    with pytest.raises(ConfigError, match=r"^wrt: team: no such parameter"):
        slung.value_and_grad("rms_load_error", sc, wrt=["team"])
    with pytest.raises(ConfigError, match=r"^cost: unknown built-in cost 'rms'"):
        slung.value_and_grad("rms", sc)
    with pytest.raises(ConfigError, match=r"^wrt: name at least one parameter"):
        slung.value_and_grad("rms_load_error", sc, wrt=[])


def test_kinked_parameters_are_refused_when_cables_start_at_length():
    # the paper's start has every cable at its length: a longer cable would start slack
    sc = _scenario(0.01)
    for name in ("cable_length", "state0.x_L", "state0"):
        with pytest.raises(ConfigError, match=rf"^wrt: {name}: the run starts with a cable at its length"):
            slung.value_and_grad("rms_load_error", sc, wrt=name)


@pytest.mark.slow
def test_rollout_rows_equal_the_simulators():
    sc = _scenario(0.2)
    fn, tr = slung.rollout(sc)
    log, flags = jax.jit(fn)(tr)
    r = slung.simulate(sc)
    assert int(flags.status) == 0 and r.status == "ok"
    for a, b in ((log.state.x_L, r.log.state.x_L), (log.state.x, r.log.state.x), (log.f, r.log.f),
                 (log.x_Ld, r.log.x_Ld), (log.T, r.log.T)):
        np.testing.assert_allclose(np.asarray(a), b, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_derivative_without_events_matches_central_differences():
    sc = _scenario(0.5)
    cost = lambda log: slung.costs.rms_load_error(log) + 1e-4 * slung.costs.thrust_penalty(log)  # noqa: E731
    names = ["gains", "load_mass", "mass", "state0.w", "ref.center"]
    g = slung.value_and_grad(cost, sc, wrt=names, mode="forward")  # reverse mode: tests/test_grad_reverse.py
    assert g.status == "ok" and g.events == 0 and np.isfinite(g.value)
    assert set(g.grad) == set(names) and type(g.grad["gains"]).__name__ == "Gains"
    fd = _central(cost, sc, [n for n in names if n != "state0.w"])
    fd.update(_central(cost, sc, ["state0.w"], step=1e-4))
    for n in names:
        assert _rel(g.grad[n], fd[n]) < 1e-6, (n, _rel(g.grad[n], fd[n]))


@pytest.mark.slow
def test_event_time_independent_of_the_parameter_matches_central_differences():
    # One taut event (all three cables together, at about 48 ms). Before it the load falls
    # freely, so the event time does not depend on the load's mass: the derivative held here even
    # while the event time's dependence was dropped.
    sc = _scenario(0.1, dz=0.02)
    g = slung.value_and_grad("rms_load_error", sc, wrt=["load_mass"])
    assert g.status == "ok" and g.events == 1
    fd = _central(slung.costs.rms_load_error, sc, ["load_mass"])
    assert _rel(g.grad["load_mass"], fd["load_mass"]) < 1e-4


@pytest.mark.slow
def test_derivative_through_one_taut_event_matches_central_differences():
    # Cable 3 starts slack and comes taut alone at 32 ms, as the load swings back: one event.
    # Through the bisection alone (the event time's dependence dropped) the kdL derivative was
    # 0.49 off and the kpL one 0.18; with the located time's implicit derivative, 1e-9.
    sc = _scenario(0.2, swing=0.05)
    names = ["gains.kpL", "gains.kdL", "load_mass"]
    g = slung.value_and_grad("rms_load_error", sc, wrt=names)
    assert g.status == "ok" and g.events == 1
    fd = _central(slung.costs.rms_load_error, sc, names)
    assert max(_rel(g.grad[n], fd[n]) for n in names) < 1e-4, {n: _rel(g.grad[n], fd[n]) for n in names}


@pytest.mark.slow
def test_derivative_through_several_taut_events_matches_central_differences():
    # The load dropped onto its cables 2 cm: six events in 0.5 s (all three cables at once, then
    # again as the load rebounds). Through the bisection alone the kpL derivative was 4.3 off.
    sc = _scenario(0.5, dz=0.02)
    names = ["gains.kpL", "gains.kdL", "load_mass"]
    g = slung.value_and_grad("rms_load_error", sc, wrt=names)
    assert g.status == "ok" and g.events == 6
    fd = _central(slung.costs.rms_load_error, sc, names)
    assert max(_rel(g.grad[n], fd[n]) for n in names) < 1e-4, {n: _rel(g.grad[n], fd[n]) for n in names}


@pytest.mark.slow
def test_runs_that_differ_in_data_share_one_derivative_program():
    from slung import _grad

    cost = slung.costs.rms_load_error  # the program is kept per cost function, parameters and static parts
    sc_a = _scenario(0.1)
    sc_b = sc_a.updated(**{"load.mass": 0.25})
    g_a = slung.value_and_grad(cost, sc_a, wrt=["gains.kpL", "load_mass"])
    g_b = slung.value_and_grad(cost, sc_b, wrt=["gains.kpL", "load_mass"])
    assert g_b.compile_time == 0.0 and g_b.value != g_a.value
    _grad._PROGRAMS.clear()
    g_fresh = slung.value_and_grad(cost, sc_b, wrt=["gains.kpL", "load_mass"])
    assert g_fresh.compile_time > 0
    assert abs(g_fresh.value - g_b.value) <= 1e-12 * abs(g_b.value)
    for n in g_b.grad:
        np.testing.assert_allclose(g_b.grad[n], g_fresh.grad[n], rtol=1e-12, atol=0)


@pytest.mark.slow
def test_drag_derivatives_are_finite_and_match_central_differences():
    # The load starts at rest in still air, where its quadratic drag c_L |v| v has the derivative
    # 0 but a plain sqrt(|v|^2) has none: its forward-mode derivative was NaN, and with it every
    # other parameter's. Measured against central differences: the UAVs' linear drag within 8e-7,
    # the load's drag coefficient within 2.6e-4 (|v| v is once, not twice, differentiable at rest,
    # which slows the central difference).
    sc = _scenario(0.5).updated(**{"aero.uav_drag": [0.1, 0.1, 0.05], "aero.load_cd": 1.0, "aero.load_area": 0.05})
    names = ["drag", "load_drag"]
    g = slung.value_and_grad("rms_load_error", sc, wrt=names)
    assert g.status == "ok" and g.events == 0
    assert all(np.isfinite(g.grad[n]).all() for n in names)
    fd = _central(slung.costs.rms_load_error, sc, names)
    assert _rel(g.grad["drag"], fd["drag"]) < 1e-6 and _rel(g.grad["load_drag"], fd["load_drag"]) < 1e-3


@pytest.mark.slow
def test_mean_over_trials_is_the_mean_of_their_derivatives():
    cost = slung.costs.rms_load_error
    trials = [_scenario(0.1), _scenario(0.1).updated(**{"load.mass": 0.3})]
    names = ["gains.kpL", "gains.kdL"]
    g = slung.value_and_grad(cost, trials, wrt=names)
    each = [slung.value_and_grad(cost, sc, wrt=names) for sc in trials]
    assert g.status == "ok" and each[0].value != each[1].value
    # the batched program is fused apart from the single one: rounding, not bits
    assert abs(g.value - np.mean([e.value for e in each])) <= 1e-9 * abs(g.value)
    for n in names:
        np.testing.assert_allclose(g.grad[n], np.mean([e.grad[n] for e in each], axis=0), rtol=1e-9, atol=1e-15)
    with pytest.raises(ConfigError, match=r"^wrt: load_mass: differ between the trials"):
        slung.value_and_grad(cost, trials, wrt="load_mass")
