"""The constrained allocations (qp, min-thrust) against cvxpy + Clarabel, their derivatives
against central differences, the sum constraint for every allocation, and the infeasible case."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slung.allocation import _solver as _qp
from slung import allocation as alloc
from slung.allocation import _constrained as aq

G0 = 9.81
K = aq.SIDES


def _instance(rng, n):
    """A random team, bounds and load command (numpy), near a hovering cone formation."""
    th = rng.uniform(np.radians(20), np.radians(40))
    phi = 2 * np.pi * np.arange(n) / n + rng.normal(0, 0.15, n)
    d = np.stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.full(n, np.cos(th))], 1)
    a = -d  # UAV towards load
    L = rng.uniform(1.0, 3.0, n)
    m = rng.uniform(0.4, 0.6, n)
    m_L = rng.uniform(0.05, 0.1) * n
    x = L[:, None] * d
    i, j = np.triu_indices(n, 1)
    spacing = np.min(np.linalg.norm(x[i] - x[j], axis=1))
    a_Ld = rng.normal(0, 1.0, 3)
    F = -(m_L * (G0 * np.array([0, 0, 1.0]) + a_Ld) + rng.normal(0, 0.3 * m_L, 3))
    T_nom = m_L * G0 / (n * np.cos(th))
    p = dict(a=a, m=m, L=L, m_L=m_L, weight=rng.uniform(2, 20), w=rng.uniform(0.5, 2, n), T_min=0.1 * T_nom,
             T_max=rng.uniform(1.05, 1.6) * T_nom, theta_max=np.radians(rng.uniform(30, 50)),
             f_max=float(np.max(m)) * G0 * rng.uniform(1.15, 1.6) + T_nom, psi_max=np.radians(rng.uniform(25, 45)),
             d_min=spacing * rng.uniform(0.8, 1.1), pairs=np.stack([i, j], 1))
    return p, F, a_Ld


def _team(p) -> aq.QPTeam:
    f = lambda v: jnp.asarray(v, float)
    return aq.QPTeam(f(p["a"]), f(p["m"]), f(p["L"]), f(p["m_L"]), f(G0), f(p["weight"]), f(p["w"]), f(p["T_min"]),
                     f(p["T_max"]), f(p["theta_max"]), f(p["f_max"]), f(p["psi_max"]), f(p["d_min"]),
                     jnp.asarray(p["pairs"], jnp.int32))


def _min_norm_np(F, a, w):
    """Independent numpy min-norm: t_i = W_i^-1 lam, W_i^-1 = (I - a a')/w + a a'."""
    aa = a[:, :, None] * a[:, None, :]
    Winv = (np.eye(3) - aa) / w + aa
    lam = np.linalg.solve(Winv.sum(0), F)
    return Winv @ lam


def _sep_rows(p, t_ref):
    """The linearised separation rows, written out per pair: g_i . t_i - g_j . t_j <= r."""
    T = np.linalg.norm(t_ref, axis=1)
    al = t_ref / T[:, None]
    x = -p["L"][:, None] * al
    i, j = p["pairs"].T
    D = np.linalg.norm(x[i] - x[j], axis=1)
    nij = (x[i] - x[j]) / D[:, None]

    def g(k):
        Pk = np.eye(3)[None] - al[k][:, :, None] * al[k][:, None, :]
        return (p["L"][k] / T[k])[:, None] * np.einsum("pab,pb->pa", Pk, nij)

    return g(i), g(j), D - p["d_min"]


class _Cvx:
    """One parametrised cvxpy problem per (n, objective), re-solved with Clarabel. It is DPP
    (disciplined parametrised: every parameter enters affinely), so cvxpy canonicalises it once
    and each solve only maps the new parameter values: the weighted objective is written as
    sum |sqrt(w_i) t_i - sqrt(w_i) t_ref,i|^2, the same function as sum w_i |t_i - t_ref,i|^2."""

    def __init__(self, n, pairs, objective):
        import cvxpy as cp

        self.cp = cp
        t = cp.Variable((n, 3))
        self.F, self.a = cp.Parameter(3), cp.Parameter((n, 3))
        # sqrt(w_i) per row and column, and sqrt(w_i) t_ref,i
        self.bff, self.sw, self.swref = cp.Parameter((n, 3)), cp.Parameter((n, 3), nonneg=True), cp.Parameter((n, 3))
        self.Tmin, self.Tmax, self.tc = cp.Parameter(), cp.Parameter(), cp.Parameter(nonneg=True)
        self.fz, self.fh = cp.Parameter(), cp.Parameter(K)
        P = pairs.shape[0]
        self.gi, self.gj, self.r = cp.Parameter((P, 3)), cp.Parameter((P, 3)), cp.Parameter(P)
        C = aq.polygon_normals()
        comp = cp.sum(cp.multiply(self.a, t), axis=1)
        u = self.bff - t
        i, j = pairs.T
        cons = [
            cp.sum(t, axis=0) == self.F,
            comp >= self.Tmin,
            comp <= self.Tmax,
            t @ C.T + self.tc * cp.reshape(t[:, 2], (n, 1), order="C") @ np.ones((1, K)) <= 0,
            u[:, 2] <= self.fz,
            u @ C.T <= np.ones((n, 1)) @ cp.reshape(self.fh, (1, K), order="C"),
            cp.sum(cp.multiply(self.gi, t[i]), axis=1) - cp.sum(cp.multiply(self.gj, t[j]), axis=1) <= self.r,
        ]
        if objective == "qp":
            obj = cp.sum_squares(cp.multiply(self.sw, t) - self.swref)
        else:
            obj = cp.sum_squares(self.bff - t)
        self.t, self.prob, self.objective = t, cp.Problem(cp.Minimize(obj), cons), objective

    def solve(self, p, F, a_Ld):
        t_ref = _min_norm_np(F, p["a"], p["weight"])
        bff = p["m"][:, None] * (G0 * np.array([0, 0, 1.0]) + a_Ld)
        gi, gj, r = _sep_rows(p, t_ref)
        sw = np.sqrt(p["w"])[:, None] * np.ones((1, 3))
        for par, v in ((self.F, F), (self.a, p["a"]), (self.bff, bff), (self.sw, sw), (self.swref, sw * t_ref),
                       (self.Tmin, p["T_min"]), (self.Tmax, p["T_max"]),
                       (self.tc, math.tan(p["theta_max"]) * math.cos(math.pi / K)),
                       (self.fz, p["f_max"] * math.cos(p["psi_max"])),
                       (self.fh, np.full(K, p["f_max"] * math.sin(p["psi_max"]) * math.cos(math.pi / K))),
                       (self.gi, gi), (self.gj, gj), (self.r, r)):
            par.value = v
        self.prob.solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12, max_iter=200)
        return self.prob.status, self.prob.value, self.t.value, (t_ref, bff, gi, gj, r)


def _objective(kind, t, p, t_ref, bff):
    if kind == "qp":
        return float(np.sum(p["w"] * np.sum((t - t_ref) ** 2, 1)))
    return float(np.sum((bff - t) ** 2))


def _violations(t, p, F, a_Ld, extra):
    """Largest violation of each constraint family, from the definitions (not from G, h)."""
    t_ref, bff, gi, gj, r = extra
    C = aq.polygon_normals()
    comp = np.sum(p["a"] * t, 1)
    u = bff - t
    i, j = p["pairs"].T
    tc = math.tan(p["theta_max"]) * math.cos(math.pi / K)
    return {
        "sum": np.max(np.abs(t.sum(0) - F)),
        "tension": max(np.max(p["T_min"] - comp), np.max(comp - p["T_max"])),
        "cone": np.max(t @ C.T + tc * t[:, 2:3]),
        "thrust": max(np.max(u[:, 2] - p["f_max"] * math.cos(p["psi_max"])),
                      np.max(u @ C.T - p["f_max"] * math.sin(p["psi_max"]) * math.cos(math.pi / K))),
        "separation": np.max(np.sum(gi * t[i], 1) - np.sum(gj * t[j], 1) - r),
    }


def _pad(pr, N, P):
    """The problem padded to N variables and P inequality rows: extra variables with cost
    1/2 x^2 and no constraint (zero at the optimum), extra rows 0 <= 1. The solution on the real
    variables is unchanged, so one compiled, vmapped solver checks every team size."""
    n0, p0 = pr.H.shape[0], pr.G.shape[0]
    H = np.concatenate([pr.H, np.ones(N - n0)])
    c = np.concatenate([pr.c, np.zeros(N - n0)])
    A = np.concatenate([pr.A, np.zeros((3, N - n0))], 1)
    G = np.zeros((P, N))
    G[:p0, :n0] = pr.G
    h = np.concatenate([pr.h, np.ones(P - p0)])
    return H, c, A, np.asarray(pr.b), G, h


@pytest.mark.slow
def test_qp_and_min_thrust_match_cvxpy_clarabel_on_1000_random_instances():
    """Objective within 1e-8 relative of Clarabel's and every constraint (re-derived from its
    definition, not from the QP matrices) within 1e-9, on 56 feasible instances for each
    n = 3..20 (1008 in all), for both objectives. The QP data come from ``problem`` (what
    ``allocate`` solves); the solver runs on problems padded to two sizes (two compilations)."""
    pytest.importorskip("cvxpy")
    rng = np.random.default_rng(7)
    per_n = 56
    build = {k: jax.jit(lambda F, tm, a, k=k: aq.problem(F, tm, aq.AllocationContext(a), k), static_argnums=()) for k in
             ("qp", "min-thrust")}
    # one compiled solve per padded size, called per instance (a vmap over all of them would hold
    # the (N, N, N) element-wise products of every lane at once)
    solve = jax.jit(_qp.solve)
    checked = active = 0
    for lo, hi in ((3, 10), (11, 20)):
        N, P = 3 * hi, hi * (2 + 2 * K + 1) + hi * (hi - 1) // 2
        cases, data = [], []
        for n in range(lo, hi + 1):
            cvx, kept = None, 0
            while kept < per_n:
                p, F, a_Ld = _instance(rng, n)
                if cvx is None:
                    cvx = {k: _Cvx(n, p["pairs"], k) for k in ("qp", "min-thrust")}
                sols = {k: c.solve(p, F, a_Ld) for k, c in cvx.items()}
                if not all(v[0] == "optimal" for v in sols.values()):
                    continue
                kept += 1
                tm = _team(p)
                for kind in ("qp", "min-thrust"):
                    pr = build[kind](jnp.asarray(F), tm, jnp.asarray(a_Ld))
                    data.append(_pad(jax.tree_util.tree_map(np.asarray, pr), N, P))
                    cases.append((n, kind, p, F, a_Ld, sols[kind]))
        for k, (n, kind, p, F, a_Ld, (status, ref_val, _, extra)) in enumerate(cases):
            out = solve(*data[k])
            assert int(out.status) == _qp.OPTIMAL, (n, k, kind, int(out.status))
            x = np.asarray(out.x)
            assert np.all(x[3 * n:] == 0.0)
            t = x[: 3 * n].reshape(n, 3)
            val = _objective(kind, t, p, extra[0], extra[1])
            # relative to f*, or for objectives near zero (a constraint just active) to 1e-4 of
            # the problem's own scale sum w |t_nom|^2, where Clarabel's own accuracy ends
            scale = max(abs(ref_val), 1e-4 * float(np.sum(p["w"] * np.sum(extra[0] ** 2, 1))))
            assert abs(val - ref_val) <= 1e-8 * scale, (n, k, kind, val, ref_val)
            v = _violations(t, p, F, a_Ld, extra)
            assert max(v.values()) <= 1e-9, (n, k, kind, v)
            checked += 1
            active += kind == "qp" and val > 1e-12
    assert checked == 2 * 18 * per_n
    # the oracle must exercise the constrained branch, not only the unconstrained min-norm one
    assert active >= 0.3 * 18 * per_n, active


def test_dual_active_set_on_degenerate_and_infeasible_problems():
    """min 1/2 |x - (2, -1, -1)|^2 subject to sum x = 0 and x_0 <= 1/2, given three times (once
    scaled), plus two rows through the solution (a degenerate vertex): the solution is
    (1/2, -1/4, -1/4) in closed form. Adding x_0 >= 1 makes it infeasible: the dual active-set
    method says so, and ``solve`` flags the least-violation point, finite, with sum x = 0."""
    H, c = jnp.ones(3), -jnp.array([2.0, -1.0, -1.0])
    A, b = jnp.ones((1, 3)), jnp.zeros(1)
    G = jnp.array([[1.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 0], [0, 0, -1.0]])
    h = jnp.array([0.5, 0.5, 1.0, -0.25, 0.25, 10.0])
    out = jax.jit(_qp.solve)(H, c, A, b, G, h)
    assert int(out.status) == _qp.OPTIMAL
    np.testing.assert_allclose(np.asarray(out.x), [0.5, -0.25, -0.25], rtol=0, atol=1e-14)
    x0 = _qp._eq_only(H, c, A, b)
    *_, flag, _ = _qp._dual_active_set(H, c, A, b, G, h, x0, max_iter=_qp.das_iter(H, A, G))
    assert int(flag) == 1
    G2, h2 = jnp.concatenate([G, -G[:1]]), jnp.concatenate([h, jnp.array([-1.0])])
    *_, flag, _ = _qp._dual_active_set(H, c, A, b, G2, h2, x0, max_iter=_qp.das_iter(H, A, G2))
    assert int(flag) == 2
    out = jax.jit(_qp.solve)(H, c, A, b, G2, h2)
    assert int(out.status) == _qp.INFEASIBLE and bool(jnp.all(jnp.isfinite(out.x)))
    assert abs(float(out.x.sum())) <= 1e-14 and 0 < float(out.violation) <= 0.5 + 1e-6


def test_vmapped_solve_matches_single_solves_and_runs_twice():
    """jit(vmap(solve)) over 12 random allocation problems (n = 5, some with active rows) equals
    the one-by-one solves to 1e-12, on a first and a second call (a compiled program is reused)."""
    rng = np.random.default_rng(13)
    data = []
    for _ in range(12):
        p, F, a_Ld = _instance(rng, 5)
        data.append(aq.problem(jnp.asarray(F), _team(p), aq.AllocationContext(jnp.asarray(a_Ld)), "qp")[:6])
    one = jax.jit(_qp.solve)
    single = [one(*d) for d in data]
    assert sum(int(s.active.sum()) > 0 for s in single) >= 3
    batched = jax.jit(jax.vmap(_qp.solve))
    stacked = [jnp.stack(z) for z in zip(*data)]
    for _ in range(2):
        out = batched(*stacked)
        np.testing.assert_allclose(np.asarray(out.x), np.stack([s.x for s in single]), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(out.status), [int(s.status) for s in single])


def _pick_instance(seed, n, kind):
    """A random instance where the allocation has an active constraint that stays active nearby."""
    rng = np.random.default_rng(seed)
    while True:
        p, F, a_Ld = _instance(rng, n)
        tm, ctx = _team(p), aq.AllocationContext(jnp.asarray(a_Ld))
        sol = aq.allocate(jnp.asarray(F), tm, ctx, kind)
        pr = aq.problem(jnp.asarray(F), tm, ctx, kind)
        full = _qp.solve(pr.H, pr.c, pr.A, pr.b, pr.G, pr.h)
        if int(sol.status) == 0 and 0 < int(full.active.sum()):
            return p, F, a_Ld, tm, ctx


@pytest.mark.parametrize("kind", ["qp", "min-thrust"])
def test_derivatives_match_central_differences_at_an_active_set(kind):
    """jax.jvp once and twice (as the controller differentiates) against central differences,
    rtol 1e-6, at instances with active constraints and the same active set at F +- h dF."""
    n = 6
    p, F, a_Ld, tm, ctx = _pick_instance(3 if kind == "qp" else 4, n, kind)
    F = jnp.asarray(F)
    rng = np.random.default_rng(11)
    dF = jnp.asarray(rng.normal(size=3)) * 0.05 * float(jnp.linalg.norm(F))
    ddF = jnp.asarray(rng.normal(size=3)) * 0.05 * float(jnp.linalg.norm(F))

    def split(F):
        return aq.allocate(F, tm, ctx, kind).t

    def split_d(F, dF):
        return jax.jvp(split, (F,), (dF,))

    (t, dt), (_, ddt) = jax.jit(lambda F, a, b: jax.jvp(split_d, (F, a), (a, b)))(F, dF, ddF)
    h = 1e-4
    act = lambda F: np.asarray(_qp.solve(*aq.problem(F, tm, ctx, kind)[:6]).active)
    assert np.array_equal(act(F + h * dF), act(F - h * dF)) and np.array_equal(act(F), act(F + h * dF))
    fd = (split(F + h * dF) - split(F - h * dF)) / (2 * h)
    np.testing.assert_allclose(dt, fd, rtol=1e-6, atol=1e-6 * float(jnp.max(jnp.abs(dt))))
    # second derivative along dF plus the first along ddF, as in the controller's nested jvp
    d1 = lambda F: jax.jvp(split, (F,), (dF,))[1]
    fd2 = (d1(F + h * dF) - d1(F - h * dF)) / (2 * h) + jax.jvp(split, (F,), (ddF,))[1]
    np.testing.assert_allclose(ddt, fd2, rtol=1e-6, atol=1e-6 * float(jnp.max(jnp.abs(ddt))))


def test_sum_equals_F_for_every_allocation():
    """sum_i t_i = F to 1e-12 (relative to |F|) for paper, min-norm, qp and min-thrust, feasible
    or not."""
    rng = np.random.default_rng(5)
    for n in (3, 7):
        for trial in range(4):
            p, F, a_Ld = _instance(rng, n)
            if trial == 3:
                p["f_max"] = 1.0  # cannot lift: infeasible
            tm, ctx = _team(p), aq.AllocationContext(jnp.asarray(a_Ld))
            F = jnp.asarray(F)
            base = alloc.Team(tm.a, tm.m_L, tm.g, tm.weight)
            outs = {"paper": alloc.paper(F, base), "min-norm": alloc.min_norm(F, base),
                    "qp": aq.qp(F, tm, ctx).t, "min-thrust": aq.min_thrust(F, tm, ctx).t}
            for name, t in outs.items():
                err = float(jnp.max(jnp.abs(jnp.sum(t, 0) - F)))
                assert err <= 1e-12 * float(jnp.linalg.norm(F)), (name, n, trial, err)


def test_qp_is_min_norm_when_no_constraint_binds():
    rng = np.random.default_rng(9)
    p, F, a_Ld = _instance(rng, 5)
    p.update(T_max=1e3, f_max=1e3, d_min=0.0, theta_max=np.radians(80), T_min=1e-3)
    tm = _team(p)
    out = aq.qp(jnp.asarray(F), tm, aq.AllocationContext(jnp.asarray(a_Ld)))
    ref = _min_norm_np(F, p["a"], p["weight"])
    np.testing.assert_allclose(np.asarray(out.t), ref, rtol=0, atol=1e-13)
    assert int(out.status) == 0


@pytest.mark.parametrize("kind", ["qp", "min-thrust"])
def test_infeasible_team_gets_flagged_least_violation_split(kind):
    """A team whose thrust limit cannot lift the load: flagged, finite, sum exact, and the
    violation is the thrust rows' least one (every UAV short by the same margin, since the load
    and the UAVs are identical and the violation is shared)."""
    n = 4
    rng = np.random.default_rng(2)
    p, F, a_Ld = _instance(rng, n)
    p.update(m=np.full(n, 0.5), f_max=3.0)
    tm, ctx = _team(p), aq.AllocationContext(jnp.asarray(a_Ld))
    out = jax.jit(lambda F: aq.allocate(F, tm, ctx, kind))(jnp.asarray(F))
    assert bool(out.infeasible) and int(out.status) == _qp.INFEASIBLE
    assert bool(jnp.all(jnp.isfinite(out.t))) and float(out.violation) > 0
    np.testing.assert_allclose(np.asarray(out.t.sum(0)), F, rtol=0, atol=1e-12 * np.linalg.norm(F))
    # derivatives stay finite too (the controller differentiates the fallback)
    _, dt = jax.jvp(lambda F: aq.allocate(F, tm, ctx, kind).t, (jnp.asarray(F),), (jnp.ones(3),))
    assert bool(jnp.all(jnp.isfinite(dt)))


@pytest.mark.slow
def test_closed_loop_ring_12_keeps_tension_bounds_and_separation():
    """ring --n 12 with qp for 0.3 s, the tension cap set inside the hover split's range so it binds:
    every desired a_i . t_id within [T_min, T_max] (1e-9), no cable slack, UAVs at least the
    separation apart, no infeasible step, and the load tracks."""
    import slung

    T_max = 0.849  # the hover split puts 0.848..0.851 N along a_i
    sc = slung.scenarios.get("ring", 12).updated(**{
        "sim.duration": 0.3, "allocation.method": "qp", "allocation.tension_max": T_max,
        "allocation.tension_min": 0.5, "allocation.separation": 0.9})
    r = slung.simulate(sc)
    assert r.status == "ok"
    a = np.asarray(r.built.control.team.a)
    comp = np.einsum("tij,ij->ti", np.asarray(r.log.t_d), a)
    assert comp.min() >= 0.5 - 1e-9 and comp.max() <= T_max + 1e-9
    assert np.mean(comp.max(1) > T_max - 1e-6) > 0.1  # the cap is active on a part of the run
    assert r.metrics["slack"]["total_time"] == 0.0 and r.metrics["alloc_infeasible"] == 0
    x = np.asarray(r.log.state.x)
    i, j = np.triu_indices(12, 1)
    assert np.linalg.norm(x[:, i] - x[:, j], axis=-1).min() >= 0.9
    # bound 1.5 x the measured 1.000 mm (scripts/closed_loop_bounds.py, AMD EPYC)
    assert r.metrics["load_error"]["all"]["max"] < 1.5e-3


@pytest.mark.parametrize("n", [1, 2, 3, 12, 1000, 5000])
def test_ring_keeps_load_poles_and_neighbour_spacing(n):
    """Load-loop poles (roots of m_L s^3 + k_d s^2 + k_p s + k_i) equal the paper's, and no two
    UAVs are closer than 1 m, for every ring size (5000 takes the unvalidated O(n) path)."""
    import slung

    sc = slung.scenarios.get("ring", n)
    paper = slung.scenarios.get("paper")
    poles = lambda s: np.sort_complex(np.roots([s.load.mass, s.gains.load.kd[0], s.gains.load.kp[0],
                                                s.gains.load.ki[0]]))
    np.testing.assert_allclose(poles(sc), poles(paper), rtol=1e-12)
    x = np.asarray(sc.team.position)
    assert len(x) == n and np.allclose(np.linalg.norm(x, axis=1), sc.team.cable_length[0])
    if n > 1:
        d = np.linalg.norm(x - np.roll(x, 1, axis=0), axis=1)
        assert d.min() >= 1.0 - 1e-12 if n > 2 else True
        if n <= 1000:
            i, j = np.triu_indices(n, 1)
            assert np.linalg.norm(x[i] - x[j], axis=1).min() >= 1.0 - 1e-12


@pytest.mark.slow
def test_certify_cli_million_agent_ring(tmp_path):
    """``slung certify ring --n 1000000`` returns a verified certificate through the command line
    (the ring's scaled load gains keep the load loop stable for every n)."""
    import json

    from click.testing import CliRunner

    from slung.cli import main

    out = tmp_path / "c.json"
    res = CliRunner().invoke(main, ["certify", "ring", "--n", "1000000", "--json", str(out)])
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    assert data["status"] == "optimal" and data["verified"] is True



@pytest.mark.slow
@pytest.mark.parametrize("kind,case", [("qp", "unconstrained"), ("qp", "active"), ("min-thrust", "active"),
                                       ("qp", "infeasible")])
def test_frozen_split_equals_the_allocation_and_its_derivatives(kind, case):
    """``ConstrainedAllocation.freeze`` (the active sets found once, then held fixed) gives the
    split of ``allocate`` at that point (to rounding: 1e-11 of its largest entry; a wrong set
    moves it by far more), and first and nested second derivatives
    (as the geometric law takes them) that match central differences of ``allocate`` (rtol 1e-6,
    where the active set is the same at F +- h dF): on the equality-only path, at an active set,
    and on the least-violation path of an infeasible team (flagged the same)."""
    n = 5
    if case == "active":
        p, F, a_Ld, tm, ctx = _pick_instance(3 if kind == "qp" else 4, n, kind)
    else:
        p, F, a_Ld = _instance(np.random.default_rng(21), n)
        if case == "unconstrained":
            p.update(T_min=0.0, T_max=1e3, theta_max=np.radians(85), f_max=1e3, d_min=0.0)
        else:
            p["f_max"] = 1.0  # the team cannot lift the load
        tm, ctx = _team(p), aq.AllocationContext(jnp.asarray(a_Ld))
    F = jnp.asarray(F)
    split = jax.jit(lambda F: aq.allocate(F, tm, ctx, kind).t)
    status = int(aq.allocate(F, tm, ctx, kind).status)
    assert status == {"unconstrained": 0, "active": 0, "infeasible": 1}[case], status
    sets = aq.working_sets(F, tm, ctx, kind)
    assert bool(sets.fast) == (case == "unconstrained")
    frozen = jax.jit(lambda F: aq.allocate_at(F, tm, ctx, kind, sets))
    assert int(frozen(F).status) == status and bool(frozen(F).infeasible) == (case == "infeasible")
    close = lambda a, b: np.testing.assert_allclose(a, b, rtol=0, atol=1e-11 * float(jnp.max(jnp.abs(b))))  # noqa: E731
    close(frozen(F).t, split(F))
    rng = np.random.default_rng(12)
    dF, ddF = (jnp.asarray(rng.normal(size=3)) * 0.05 * float(jnp.linalg.norm(F)) for _ in range(2))
    split_d = lambda F, dF: jax.jvp(lambda F: frozen(F).t, (F,), (dF,))  # noqa: E731
    (t, dt), (_, ddt) = jax.jit(lambda F, a, b: jax.jvp(split_d, (F, a), (a, b)))(F, dF, ddF)
    close(t, split(F))
    h = 1e-4
    act = lambda F: np.asarray(aq.working_sets(F, tm, ctx, kind)[1:3])  # noqa: E731
    assert all(np.array_equal(act(F), act(F + s * h * dF)) for s in (1, -1)), "the active set moves"
    fd = (split(F + h * dF) - split(F - h * dF)) / (2 * h)
    np.testing.assert_allclose(dt, fd, rtol=1e-6, atol=1e-6 * float(jnp.max(jnp.abs(dt))))
    d1 = jax.jit(lambda F, d: split_d(F, d)[1])
    fd2 = (d1(F + h * dF, dF) - d1(F - h * dF, dF)) / (2 * h) + d1(F, ddF)
    np.testing.assert_allclose(ddt, fd2, rtol=1e-6, atol=1e-6 * float(jnp.max(jnp.abs(ddt))))
    # through the plug-in hook the controllers call, with the reference's feed-forward
    ref5 = jnp.zeros((5, 3)).at[2].set(ctx.a_Ld)
    close(aq.ConstrainedAllocation(kind).freeze(F, tm, ref5)(F, ref5), split(F))
