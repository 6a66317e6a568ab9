"""The wrench QP of a rigid-body load (``allocation.method = "qp"`` under the pose law): with
no inequality active it is the min-norm wrench split; with active rows it meets its KKT
conditions, agrees with cvxpy (Clarabel) on the same problem, and its split keeps the tension
bounds and the cable cone it was asked for. Every test that compiles the solver is marked slow
(its compilation alone takes 20 to 45 s on a shared 2-core host)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slung.allocation import QPTeam, WrenchArgs, neighbour_pairs, wrench_qp
from slung.allocation._wrench import wrench_problem
from slung.control import wrench_allocation

jax.config.update("jax_enable_x64", True)
G0 = 9.81


def _instance(seed, *, T_min=0.1, T_max=100.0, cone=60.0, d_min=0.0, live=None):
    rng = np.random.default_rng(seed)
    n = 5
    phi = 2 * np.pi * np.arange(n) / n + rng.normal(scale=0.2, size=n)
    rho = np.stack([0.4 * np.cos(phi), 0.25 * np.sin(phi), rng.normal(scale=0.05, size=n)], 1)
    lean = np.radians(rng.uniform(10, 30, size=n))
    out = rho * np.array([1, 1, 0]) / np.linalg.norm(rho[:, :2], axis=1, keepdims=True)
    a = -(np.sin(lean)[:, None] * out + np.cos(lean)[:, None] * np.array([0, 0, 1.0]))  # UAV towards load
    m_L = 1.0
    F = np.array([0, 0, m_L * G0]) + rng.normal(scale=1.0, size=3)  # force of the cables on the load
    M = rng.normal(scale=0.3, size=3)
    w = np.ones(n) if live is None else np.asarray(live, float)
    f0 = -a * w[:, None] * (F[2] / np.sum(-a[:, 2] * w))
    L = np.ones(n)
    x = rho - L[:, None] * a
    team = QPTeam(jnp.asarray(a), jnp.full(n, 0.5), jnp.asarray(L), jnp.asarray(m_L), jnp.asarray(G0), jnp.asarray(10.0),
                  jnp.ones(n), jnp.asarray(T_min), jnp.asarray(T_max), jnp.asarray(math.radians(cone)),
                  jnp.asarray(1e3), jnp.asarray(math.radians(40.0)), jnp.asarray(d_min),
                  jnp.asarray(neighbour_pairs(x, np.zeros(3), math.inf)), jnp.asarray(w))
    return WrenchArgs(jnp.asarray(F), jnp.asarray(M), jnp.asarray(rho), jnp.asarray(f0), team, jnp.zeros(3))


_solve = jax.jit(wrench_qp)
_problem = wrench_problem  # eager: a few hundred small operations, cheaper than compiling


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(3))
def test_with_no_active_row_it_is_the_min_norm_wrench_split(seed):
    args = _instance(seed)
    out = _solve(args)
    assert int(out.status) == 0
    mn = -np.asarray(wrench_allocation(args.F, args.M_w, args.rho, args.f0, args.team.live))
    np.testing.assert_allclose(np.asarray(out.t), mn, rtol=0, atol=1e-9)
    (H, c, A, b, G, h), _ = _problem(args)
    assert np.max(np.asarray(G) @ np.asarray(out.t).ravel() - np.asarray(h)) < -1e-3  # truly inactive


def _clarabel(H, c, A, b, G, h):
    import cvxpy as cp

    z = cp.Variable(H.size)
    prob = cp.Problem(cp.Minimize(0.5 * cp.sum(cp.multiply(H, cp.square(z))) + c @ z), [A @ z == b, G @ z <= h])
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    return prob.status, z.value


def _kkt_and_cvxpy(args, out):
    (H, c, A, b, G, h), t_mn = (jax.tree_util.tree_map(np.asarray, v) for v in _problem(args))
    x = np.asarray(out.t).ravel()
    # primal feasibility: the grasp equality to 1e-10, the rows to 1e-9 (1 + |h|)
    np.testing.assert_allclose(A @ x, b, rtol=0, atol=1e-10)
    assert np.all(G @ x - h <= 1e-9 * (1 + np.abs(h)))
    # stationarity with nonnegative multipliers on the active rows
    act = np.abs(G @ x - h) <= 1e-8 * (1 + np.abs(h))
    assert act.any()
    C = np.vstack([A, G[act]])
    lam = np.linalg.lstsq(C.T, -(H * x + c), rcond=None)[0]
    np.testing.assert_allclose(C.T @ lam, -(H * x + c), rtol=0, atol=1e-8)
    assert np.all(lam[6:] >= -1e-8), lam[6:]
    status, z = _clarabel(H, c, A, b, G, h)
    assert status == "optimal"
    np.testing.assert_allclose(x, z, rtol=0, atol=1e-6)
    return x.reshape(-1, 3)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(12))
def test_with_active_tension_bounds_it_meets_kkt_and_agrees_with_clarabel(seed):
    """Tension bounds a fifth of the way in from the min-norm split's extremes and a cone 2 deg
    inside its widest cable. Where Clarabel finds the problem feasible, the split keeps the
    bounds (1e-9; the cone is an inscribed octagon, so the true circular cone holds), meets the
    KKT conditions and agrees with Clarabel (1e-6 N); where Clarabel proves it infeasible, so
    does the solver, and its least-violation split still gives the wrench (1e-10)."""
    base = _instance(seed)
    mn = np.asarray(_solve(base).t)
    a = np.asarray(base.team.a)
    s = np.sum(a * mn, 1)
    lo, hi = s.min() + (s.mean() - s.min()) / 5, s.max() - (s.max() - s.mean()) / 5
    cone = np.degrees(np.arccos(-mn[:, 2] / np.linalg.norm(mn, axis=1))).max() - 2.0
    tm = base.team._replace(T_min=jnp.asarray(lo), T_max=jnp.asarray(hi), theta_max=jnp.asarray(math.radians(cone)))
    args = base._replace(team=tm)
    out = _solve(args)
    (H, c, A, b, G, h), _ = (jax.tree_util.tree_map(np.asarray, v) for v in _problem(args))
    status, _ = _clarabel(H, c, A, b, G, h)
    if status == "infeasible":
        assert int(out.status) == 1 and bool(out.infeasible)
        np.testing.assert_allclose(A @ np.asarray(out.t).ravel(), b, rtol=0, atol=1e-10)
        return
    assert int(out.status) == 0
    t = _kkt_and_cvxpy(args, out)
    along = np.sum(a * t, 1)
    assert np.all(along >= lo - 1e-9) and np.all(along <= hi + 1e-9)
    ang = np.degrees(np.arccos(-t[:, 2] / np.linalg.norm(t, axis=1)))
    assert np.all(ang <= cone + 1e-9)
    assert np.max(np.abs(t - mn)) > 1e-3  # the bounds moved it


@pytest.mark.slow
def test_most_bounded_instances_are_feasible():
    """The oracle above is not vacuous: at least 9 of its 12 instances are feasible."""
    feasible = 0
    for seed in range(12):
        base = _instance(seed)
        mn = np.asarray(_solve(base).t)
        s = np.sum(np.asarray(base.team.a) * mn, 1)
        lo, hi = s.min() + (s.mean() - s.min()) / 5, s.max() - (s.max() - s.mean()) / 5
        cone = np.degrees(np.arccos(-mn[:, 2] / np.linalg.norm(mn, axis=1))).max() - 2.0
        tm = base.team._replace(T_min=jnp.asarray(lo), T_max=jnp.asarray(hi),
                                theta_max=jnp.asarray(math.radians(cone)))
        feasible += int(_solve(base._replace(team=tm)).status) == 0
    assert feasible >= 9


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(3))
def test_active_separation_keeps_the_linearised_distance(seed):
    """d_min above the min-norm split's closest pair: the rows are active, KKT and Clarabel
    hold, and the linearised distance of every pair is at least d_min (1e-9)."""
    base = _instance(seed)
    mn = np.asarray(_solve(base).t)
    al = mn / np.linalg.norm(mn, axis=1, keepdims=True)
    x = np.asarray(base.rho) - al
    pairs = np.asarray(base.team.pairs)
    dmin = min(np.linalg.norm(x[i] - x[j]) for i, j in pairs)
    args = base._replace(team=base.team._replace(d_min=jnp.asarray(dmin + 0.02)))
    out = _solve(args)
    assert int(out.status) == 0
    t = _kkt_and_cvxpy(args, out)
    sep = np.asarray(_problem(args)[0][4])[-len(pairs):] @ t.ravel()
    h = np.asarray(_problem(args)[0][5])[-len(pairs):]
    assert np.all(sep <= h + 1e-9)


@pytest.mark.slow
def test_a_left_out_cable_carries_nothing_and_the_rest_keep_their_bounds():
    """Cable 1's weight 0 (a detected release): its force stays 0 (1e-6 N) and the others keep
    the wrench and the bounds."""
    args = _instance(1, T_min=1.5, T_max=6.0, cone=35.0, live=[0.0, 1.0, 1.0, 1.0, 1.0])
    out = _solve(args)
    t = np.asarray(out.t)
    assert int(out.status) == 0
    np.testing.assert_allclose(t[0], 0.0, atol=1e-6)
    np.testing.assert_allclose(t.sum(0), -np.asarray(args.F), atol=1e-9)
    np.testing.assert_allclose(np.cross(np.asarray(args.rho), t).sum(0), -np.asarray(args.M_w), atol=1e-9)
    along = np.sum(np.asarray(args.team.a) * t, 1)[1:]
    assert np.all(along >= 1.5 - 1e-9) and np.all(along <= 6.0 + 1e-9)


def test_pose_refuses_min_thrust_in_one_line():
    from slung import scenarios
    from slung.errors import ConfigError

    with pytest.raises(ConfigError) as e:
        scenarios.get("plank").updated(**{"allocation.method": "min-thrust"})
    assert str(e.value).startswith('allocation.method: the pose controller splits its wrench by "qp"')


@pytest.mark.slow
def test_plank_with_the_qp_keeps_its_uavs_apart_and_without_rows_flies_as_min_norm():
    """``plank`` with ``allocation.method = "qp"`` (5 s): status ok, never infeasible, and the
    desired UAV positions keep the 0.5 m separation the min-norm split breaks (0.4954 m in these
    5 s; measured 0.49999 m with the QP, the linearised row exact to second order); with the
    separation row off (0 m) and the default bounds inactive, every logged column equals the
    min-norm run's to 1e-9."""
    import slung
    from slung import scenarios

    sc = scenarios.get("plank").updated(**{"sim.duration": 5.0})
    mn = slung.simulate(sc)
    qp = slung.simulate(sc.updated(**{"allocation.method": "qp"}))
    free = slung.simulate(sc.updated(**{"allocation.method": "qp", "allocation.separation": 0.0}))

    def min_sep(c):
        X = np.stack([np.stack([c[f"uav{i}_ref_{k}"] for k in "xyz"], 1) for i in range(1, 5)], 1)
        return min(np.linalg.norm(X[:, i] - X[:, j], axis=1).min() for i in range(4) for j in range(i + 1, 4))

    assert qp.status == "ok" and mn.status == "ok" and free.status == "ok"
    c_mn, c_qp, c_free = mn.columns(), qp.columns(), free.columns()
    assert np.all(np.asarray(c_qp["alloc_infeasible"]) == 0)
    assert min_sep(c_mn) < 0.499
    assert min_sep(c_qp) > 0.5 - 2e-4
    for k in c_mn:
        np.testing.assert_allclose(np.asarray(c_free[k], float), np.asarray(c_mn[k], float), rtol=0, atol=1e-9,
                                   err_msg=k)
