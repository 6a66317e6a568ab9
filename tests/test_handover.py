"""Faults with every allocation, and the hand-over law: the survivors' demands change smoothly.

* Every pair of allocation (paper, min-norm, qp, min-thrust) and fault kind (release,
  thrust-loss) builds and traces the control step with the allocation's live weights set
  (before, ``qp`` and ``min-thrust`` had no ``live`` field and failed to build).
* The constrained allocations leave an agent out continuously: as its weight falls from 1 to 0
  its share falls to the token force along a_i, the sum stays F, and no step of the weight moves
  a force by more than a stated share.
* The hand-over weight is the quintic smooth step (zero rate at both ends, peak rate 15 / (8 D)).
* ``ring-failure`` with its defaults (release, 0.1 s detection, the default 3 s hand-over) flies,
  and at detection no demand jumps: desired positions, desired tensions and thrust stay within
  stated per-step changes, while moving the share in one step (``handover = 0``) fails.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import slung
from slung import sim as _simulate
from slung.sim._build import carry0 as _carry0
from slung import allocation as A
from slung.allocation import _constrained as aq
from slung import world as W
from slung.world import _faults

METHODS = ["paper", "min-norm", "qp", "min-thrust"]
KINDS = ["release", "thrust-loss"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("method", METHODS)
def test_every_allocation_takes_every_fault_kind(method, kind):
    """Build and trace (no compile) two control steps of paper-smooth with a detected fault."""
    sc = slung.scenarios.get("paper-smooth").updated(**{
        "allocation.method": method, "sim.cables": "pull-only", "sim.duration": 0.05,
        "faults": [{"agent": 2, "time": 0.01, "kind": kind, "fraction": 0.5, "detect_delay": 0.01}]})
    b = _simulate.build(sc)
    assert "live" in b.control.team._fields
    run_chunk = _simulate.make_chunk(b, 2)
    carry, flat, valid = jax.eval_shape(run_chunk, _carry0(b), b.trial(), 0)
    assert flat.shape[0] == 2 and valid.shape == (2,)


def _team(n=4):
    th = np.radians(30)
    phi = 2 * np.pi * np.arange(n) / n
    d = np.stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.full(n, np.cos(th))], 1)
    x = 3.0 * d
    f = lambda v: jnp.asarray(v, float)
    m_L = 0.075 * n
    team = aq.QPTeam(f(-d), f(np.full(n, 0.5)), f(np.full(n, 3.0)), f(m_L), f(9.81), f(10.0), jnp.ones(n), f(0.1),
                     f(20.0), f(np.radians(45)), f(12.0), f(np.radians(40)), f(0.5),
                     jnp.asarray(aq.neighbour_pairs(x, np.zeros(3), np.inf)))
    return team, f([0.05, -0.02, -m_L * 9.81])


@pytest.mark.parametrize("objective", ["qp", "min-thrust"])
def test_constrained_allocation_hands_an_agent_over_continuously(objective):
    team, F = _team()
    solve = jax.jit(lambda F, team: aq.allocate(F, team, aq.AllocationContext(jnp.zeros(3)), objective))
    share = float(team.m_L * team.g) / 4
    prev = None
    for w in np.linspace(1.0, 0.0, 41):
        out = solve(F, team._replace(live=jnp.array([w, 1.0, 1.0, 1.0])))
        t = np.asarray(out.t)
        assert int(out.status) == 0, (w, int(out.status))
        np.testing.assert_allclose(t.sum(0), np.asarray(F), rtol=0, atol=1e-12)
        if prev is not None:  # steps of 0.025 in w: no force moves by more than a fifth of a share
            assert np.max(np.linalg.norm(t - prev, axis=1)) < 0.2 * share, w
        prev = t
    # left out: the token force along its nominal direction (to the penalty's 1e-9 floor)
    np.testing.assert_allclose(prev[0], A.LEFT_OUT_FORCE * np.asarray(team.a[0]), rtol=0, atol=1e-8)


def test_handover_weight_is_a_smooth_step():
    D = 2.0
    p = W.fault_params([W.Fault(agent=1, time=1.0, kind="release", detect_delay=0.5, handover=D)])
    w = lambda t: float(np.asarray(W.masks(t, p, 2)[2])[0])
    assert w(1.4) == 1.0 and w(1.5) == 1.0 and w(3.5) == 0.0 and w(9.0) == 0.0
    assert w(2.5) == pytest.approx(0.5, abs=1e-14)  # the midpoint
    h = 1e-4
    for t in (1.5 + h, 3.5 - h):  # zero rate at both ends (a linear ramp has 1/D)
        assert abs(w(t + h) - w(t - h)) / (2 * h) < 1e-6
    rate = max(abs(w(t + h) - w(t - h)) / (2 * h) for t in np.linspace(1.6, 3.4, 91))
    assert rate == pytest.approx(15 / (8 * D), rel=1e-4)
    assert W.Fault(agent=1, time=0.0, kind="release").handover == _faults.HANDOVER_DEFAULT == 3.0


def _demand_steps(r, t0, t1):
    """Largest per-step change (over t0 <= t < t1) of desired positions (m), desired tensions (N)
    and thrust (N) of every UAV, and the peak thrust (N) there."""
    c = r.columns()
    t = np.asarray(r.t)
    sel = (t >= t0) & (t < t1)
    n = r.scenario.team.n
    xd = np.stack([np.stack([c[f"uav{i}_ref_{a}"] for a in "xyz"], -1) for i in range(1, n + 1)], 1)[sel]
    Td = np.stack([c[f"cable{i}_tension_ref"] for i in range(1, n + 1)], 1)[sel]
    f = np.stack([c[f"uav{i}_thrust"] for i in range(1, n + 1)], 1)[sel]
    alive = np.stack([c[f"uav{i}_in_allocation"] for i in range(1, n + 1)], 1)[sel] > 0
    surv = alive[-1]  # the agents the allocation keeps
    dx = np.max(np.linalg.norm(np.diff(xd[:, surv], axis=0), axis=-1))
    return dx, np.max(np.abs(np.diff(Td[:, surv], axis=0))), np.max(np.abs(np.diff(f[:, surv], axis=0))), \
        np.max(f[:, surv])


def test_ring_failure_default_handover_holds_and_no_demand_jumps():
    sc = slung.scenarios.get("ring-failure").updated(**{"sim.duration": 12.0})
    assert sc.faults[0].detect_delay == 0.1 and sc.faults[0].handover == _faults.HANDOVER_DEFAULT
    r = slung.simulate(sc)
    assert r.status == "ok"
    fault = r.metrics["world"]["faults"][0]
    assert fault["peak_error"] < 0.05 and fault["recovery_time"] == 0.0
    # from just before detection (8.1 s) to after the hand-over (11.1 s): per 1 ms step the
    # survivors' desired positions move < 0.5 mm, desired tensions < 1 mN, thrust < 20 mN, and the
    # thrust stays within 20 % of a survivor's hover value (its weight and a fifth of the load's;
    # measured 0.31 mm, 0.33 mN, 2.0 mN and 6.18 N, well inside a 2.5 m g = 12.3 N rotor set)
    dx, dT, df, f_peak = _demand_steps(r, 8.05, 11.2)
    hover = 0.5 * 9.81 + 0.075 * 6 * 9.81 / 5
    assert dx < 5e-4 and dT < 1e-3 and df < 2e-2, (dx, dT, df)
    assert f_peak < 1.2 * hover, f_peak
    # the same release with the share moved in one step at detection: the demands jump and it fails
    r0 = slung.simulate(sc.updated(**{"sim.duration": 8.3,
                                      "faults": [dict(sc.faults[0].model_dump(), handover=0.0)]}))
    dx0, dT0, df0, _ = _demand_steps(r0, 8.05, 8.2)
    assert dx0 > 20 * dx and dT0 > 20 * dT
