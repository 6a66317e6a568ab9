"""A small dense convex QP with a diagonal Hessian, solved inside ``jit`` with derivatives.

    minimise   1/2 x' diag(H) x + c' x
    subject to A x = b,   G x <= h                                              (QP)

``x`` (N,), ``H`` (N,) > 0, ``A`` (M, N), ``G`` (P, N). Everything is float64 and pure, so it
runs inside ``lax.scan`` and under ``vmap``.

How it is solved, and why this way:

1. **Fast path.** The equality-only solution (closed form with the diagonal H) is taken when it
   already satisfies every inequality; this is the common case in steady flight and costs one
   M x M solve. Outside ``vmap`` the ``lax.cond`` runs only the branch it takes, and with
   :func:`solve_built` the inequality data are differentiated only inside the other branch.
2. **Active set by a dual active-set method.** Otherwise Goldfarb and Idnani's dual method
   (:func:`_dual_active_set`) starts from that equality-only point and adds the most violated
   inequality one at a time, dropping a row whose multiplier would turn negative, so its
   working set always stays linearly independent and dual feasible. It ends with the exact
   active set (no interior-point tolerance to classify by), in about as many steps as there
   are active rows (measured: at most 63, mean 12, on the 2016 oracle problems with n = 3..20),
   each one N x N solve; its data are under ``stop_gradient`` (it only chooses the set). A
   row that depends on the working set with no multiplier able to fall proves the problem
   infeasible. A first version found the active set with qpax's interior-point method
   (``qpax.solve_qp``); it is no longer used: classifying rows by its multipliers at a 1e-6
   tolerance misjudged degenerate vertices (11 of 216 spot-checked problems with n >= 10 ended
   inaccurate or falsely infeasible, all 2016 are right with the dual method), and its LAPACK
   calls in the control step's loop body keep XLA from compiling that loop into one kernel.
   For the same reason every product here is element-wise and every solve up to N = SMALL_N
   is a ``fori_loop`` Cholesky (:func:`_spd_solve`), and set membership is a comparison, not a
   scatter.
3. **Polish = implicit derivative.** The solution is then recomputed from the KKT system of the
   equalities and the active inequalities (:func:`_kkt`),
       x = H^-1 (-c - C' lam),   (C H^-1 C') lam = -C H^-1 c - d,   C = [A; G_act], d = [b; h_act],
   a plain differentiable function of (H, c, A, b, G, h) with the active set held fixed (the
   set is independent, so no ridge is needed and constraints hold to round-off even at an
   ill-conditioned vertex). Its forward-mode derivatives (any order) are therefore exactly the
   implicit derivatives of the QP solution at that active set. They are exact away from
   active-set changes; at a change the solution is continuous but its derivative jumps (a QP
   solution is piecewise smooth), which is why no smoothed solution is used: it would bias the
   allocation everywhere to soften a kink that occurs on a set of measure zero.
4. **Infeasible problems.** When the dual method proves infeasibility (or stops at its
   iteration cap, or its polished point fails the check), the *least-violation* problem is
   solved by the same method (:func:`_elastic`): one slack s >= 0 relaxes every row by
   s (1 + |h|) and the objective gains rho s + s^2 / 2 with rho = 1e3, so the point returned
   has the least largest relative violation. The equalities stay hard, so ``A x = b`` holds in
   every case. The result carries ``status`` = 1 (infeasible) and the largest violation, and
   is finite.

Status codes: 0 optimal, 1 infeasible (least-violation point returned), 2 inaccurate (the dual
method did not finish but the least-violation point is feasible; it is returned).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

OPTIMAL, INFEASIBLE, INACCURATE = 0, 1, 2
STATUS = {OPTIMAL: "optimal", INFEASIBLE: "infeasible", INACCURATE: "inaccurate"}

#: Feasibility tolerance of the checks, relative to 1 + |h|.
FEAS_TOL = 1e-9
#: Exact-penalty weight and slack regularisation of the least-violation problem.
PENALTY = 1e3
SLACK_REG = 1.0
#: Dual active-set method: a row joins when violated by more than ADD_TOL (1 + |h|); a row
#: depends on the working set when its reduced curvature is below DEP_TOL of its own.
ADD_TOL = 1e-12
DEP_TOL = 1e-12
#: Largest M x M system solved by the unrolled Cholesky of :func:`_spd_solve`.
SMALL_SOLVE = 4
#: Largest N for which every product and solve is written element-wise (a ``fori_loop``
#: Cholesky); larger problems use ``dot`` and LAPACK (``jnp.linalg.solve``).
SMALL_N = 64


class QPSolution(NamedTuple):
    """The solution of (QP).

    x : (N,) the minimiser (or least-violation point)
    status : () int, 0 optimal, 1 infeasible, 2 inaccurate
    violation : () largest inequality violation max(G x - h, 0), in the units of h
    active : (P,) bool, the active set used by the polish
    """

    x: jax.Array
    status: jax.Array
    violation: jax.Array
    active: jax.Array


def _av(A, x):
    """A x as an element-wise product and a sum (fuses; a CPU ``dot`` is a library call)."""
    return jnp.sum(A * x, -1)


def _atv(A, y):
    """A' y, element-wise as :func:`_av`."""
    return jnp.sum(A * y[:, None], 0)


def _schur(A, Hi):
    """A diag(Hi) A' (M, M): element-wise for N <= SMALL_N, else a ``dot``."""
    if A.shape[1] > SMALL_N:
        return (A * Hi) @ A.T
    return jnp.sum(A[:, None, :] * A[None, :, :] * Hi, -1)


def _chol_solve(S, r):
    """S^-1 r for S (K, K) symmetric positive definite, by a column-by-column Cholesky in a
    ``fori_loop`` of element-wise updates and two substitutions (no LAPACK call). A pivot is
    floored at 1e-30 of the largest diagonal entry so a numerically singular S stays finite."""
    K = S.shape[0]
    ar = jnp.arange(K)
    floor = 1e-30 * jnp.max(jnp.abs(jnp.diagonal(S)))

    def factor(j, st):
        R, L = st
        col = jnp.where(ar >= j, R[:, j], 0.0) / jnp.sqrt(jnp.maximum(R[j, j], floor))
        return R - col[:, None] * col[None, :], L.at[:, j].set(col)

    _, L = jax.lax.fori_loop(0, K, factor, (S, jnp.zeros_like(S)))
    y = jax.lax.fori_loop(0, K, lambda i, y: y.at[i].set((r[i] - jnp.sum(L[i] * y)) / L[i, i]), jnp.zeros_like(r))

    def back(k, x):
        i = K - 1 - k
        return x.at[i].set((y[i] - jnp.sum(L[:, i] * x)) / L[i, i])

    return jax.lax.fori_loop(0, K, back, jnp.zeros_like(r))


def _spd_solve(S, r):
    """S^-1 r for a symmetric positive definite S (M, M), r (M,). Up to SMALL_SOLVE rows the
    Cholesky factorisation and both substitutions are unrolled into element-wise operations,
    up to SMALL_N rows :func:`_chol_solve`; larger systems use ``jnp.linalg.solve``. On a CPU
    a LAPACK call in a loop body costs several microseconds and keeps XLA from compiling the
    loop into one kernel (a ``qp`` step then cost several times a ``min-norm`` step; figures in
    benchmarks/README.md, *Behind the code*)."""
    M = S.shape[0]
    if M > SMALL_N:
        return jnp.linalg.solve(S, r)
    if M > SMALL_SOLVE:
        return _chol_solve(S, r)
    L = [[None] * M for _ in range(M)]
    for j in range(M):
        L[j][j] = jnp.sqrt(S[j, j] - sum((L[j][k] ** 2 for k in range(j)), 0.0))
        for i in range(j + 1, M):
            L[i][j] = (S[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), 0.0)) / L[j][j]
    y = [None] * M
    for i in range(M):
        y[i] = (r[i] - sum((L[i][k] * y[k] for k in range(i)), 0.0)) / L[i][i]
    x = [None] * M
    for i in reversed(range(M)):
        x[i] = (y[i] - sum((L[k][i] * x[k] for k in range(i + 1, M)), 0.0)) / L[i][i]
    return jnp.stack(x)


def _spd_solve_held(S, r):
    """S^-1 r for the polish at held active sets (:func:`solve_at`), which a controller
    differentiates to third order in forward mode: above SMALL_SOLVE rows one LAPACK solve
    (``jnp.linalg.solve``), whose derivatives of every order are further solves with its LU factors,
    instead of :func:`_chol_solve`'s ``fori_loop`` Cholesky, whose derivatives differentiate the
    factorisation's loops. Those loops, three derivative orders of them, were most of the compile
    of the geometric law with ``qp`` (XLA's small-while-loop option compiles each into the
    surrounding kernel); a LAPACK call costs a few microseconds per solve at run time instead.
    The same solution to rounding."""
    if S.shape[0] <= SMALL_SOLVE:
        return _spd_solve(S, r)
    return jnp.linalg.solve(S, r)


def _eq_only(H, c, A, b):
    """argmin 1/2 x' diag(H) x + c' x subject to A x = b (A full row rank).

    Element-wise products and sums and an unrolled small solve only, so that in a loop body
    XLA compiles it together with its surroundings."""
    Hi = 1.0 / H
    lam = _spd_solve(_schur(A, Hi), -_av(A, Hi * c) - b)
    return -Hi * (c + _atv(A, lam))


def _project_eq(H, A, b, x):
    """The H-weighted projection of x onto A x = b (restores the equalities to round-off)."""
    Hi = 1.0 / H
    return x + Hi * _atv(A, _spd_solve(_schur(A, Hi), b - _av(A, x)))


def _kkt(H, c, A, b, G, h, idx, used, solve=_spd_solve):
    """The KKT solution with the rows ``idx[used]`` of G held as equalities (the polish).

    ``idx`` (K,) names K = N - M slots, ``used`` (K,) which of them hold an active row; an
    unused slot is replaced by the identity on its multiplier, so the system has the fixed size
    N whatever P is. The rows must be independent (the dual active-set method keeps them so).
    The equalities are restored exactly by one final projection. ``solve(S, r)`` solves the
    N x N system (:func:`_spd_solve_held` where the polish is differentiated). Returns
    (x, lam (K,))."""
    M = A.shape[0]
    act = used.astype(G.dtype)
    C = jnp.concatenate([A, G[idx] * act[:, None]])
    d = jnp.concatenate([b, h[idx] * act])
    Hi = 1.0 / H
    keep = jnp.concatenate([jnp.ones(M, G.dtype), act])
    S = _schur(C, Hi) + jnp.diag(1.0 - keep)
    lam = solve(S, -_av(C, Hi * c) - d)
    x = -Hi * (c + _atv(C, lam))
    return _project_eq(H, A, b, x), jnp.where(used, lam[M:], 0.0)


def _members(idx, used, P):
    """(P,) bool: row k is in a used slot. Element-wise (K, P) comparison, not a scatter (an XLA
    CPU scatter is a separate kernel, which keeps a loop from compiling into one)."""
    return jnp.any((idx[:, None] == jnp.arange(P)) & used[:, None], 0)


def _dual_active_set(H, c, A, b, G, h, x0, max_iter):
    """Goldfarb and Idnani's dual active-set method from the equality-only minimiser x0.

    The working set W (at most N - M independent inequality rows, in K = N - M slots) is kept
    dual feasible: x is the minimiser of (QP) with the rows of W as equalities and their
    multipliers lam >= 0. Each step takes the most violated row p (violation relative to
    1 + |h_p|) and raises its multiplier: x moves along dx = -H^-1 (g_p + C' r), C dx = 0
    (C = [A; G_W]), the multipliers of W change by r, until p is satisfied (p joins W) or a
    multiplier of W reaches zero first (that row leaves W, and p is tried again). When g_p
    depends on W's rows and no multiplier can fall, no point satisfies p and W together: the
    problem is infeasible. Finite in exact arithmetic; ``max_iter`` bounds it in floating point.

    Returns (x, idx, used, lam, flag, iterations): the slots' rows, whether each is in W, their
    multipliers, and flag 1 (optimal), 2 (infeasible) or 3 (iteration cap).
    """
    M, N = A.shape
    P = G.shape[0]
    K = min(N - M, P)
    Hi = 1.0 / H
    hs = 1.0 + jnp.abs(h)
    big = jnp.inf

    def step(st):
        x, idx, used, lam, p, lam_p, it, flag = st
        inW = _members(idx, used, P)
        v = jnp.where(inW, -big, (_av(G, x) - h) / hs)
        q = jnp.argmax(v)
        new = p < 0
        done = new & (v[q] <= ADD_TOL)
        p = jnp.where(new, q, p)
        lam_p = jnp.where(new, 0.0, lam_p)
        g = G[p]
        C = jnp.concatenate([A, G[idx] * used[:, None]])
        keep = jnp.concatenate([jnp.ones(M, bool), used])
        S = _schur(C, Hi) + jnp.diag(jnp.where(keep, 0.0, 1.0))
        r = _spd_solve(S, -_av(C, Hi * g))
        dx = -Hi * (g + _atv(C, r))
        r = jnp.where(used, r[M:], 0.0)
        gdx = jnp.sum(g * dx)
        dependent = (-gdx <= DEP_TOL * jnp.sum(g * Hi * g)) | jnp.all(used)
        viol = jnp.sum(g * x) - h[p]
        t2 = jnp.where(dependent, big, jnp.maximum(viol, 0.0) / jnp.where(dependent, 1.0, -gdx))
        ratio = jnp.where(used & (r < 0), lam / jnp.where(r < 0, -r, 1.0), big)
        j = jnp.argmin(ratio)
        t1 = ratio[j]
        infeasible = ~done & ~jnp.isfinite(t1) & ~jnp.isfinite(t2)
        move = ~done & ~infeasible
        t = jnp.where(move, jnp.minimum(t1, t2), 0.0)
        full = move & (t2 <= t1)
        partial = move & ~full
        x = x + jnp.where(move & ~dependent, t, 0.0) * dx
        lam = jnp.where(used, lam + t * r, 0.0)
        lam_p = lam_p + t
        # p joins W in the first free slot; a row reaching zero first leaves it
        free = jnp.argmin(used)
        full = full & ~used[free]
        idx = jnp.where(full, idx.at[free].set(p), idx)
        lam = jnp.where(full, lam.at[free].set(lam_p), lam)
        used = jnp.where(full, used.at[free].set(True), used)
        used = jnp.where(partial, used.at[j].set(False), used)
        lam = jnp.where(used, jnp.maximum(lam, 0.0), 0.0)
        p = jnp.where(full, -1, p)
        flag = jnp.where(done, 1, jnp.where(infeasible, 2, jnp.where(it + 1 >= max_iter, 3, 0)))
        return x, idx, used, lam, p, lam_p, it + 1, flag

    st = (x0, jnp.zeros(K, int), jnp.zeros(K, bool), jnp.zeros(K, x0.dtype), jnp.asarray(-1),
          jnp.zeros((), x0.dtype), jnp.asarray(0), jnp.asarray(0))
    x, idx, used, lam, _, _, it, flag = jax.lax.while_loop(lambda st: st[-1] == 0, step, st)
    return x, idx, used, lam, flag, it


def das_iter(H, A, G) -> int:
    """Iteration cap of the dual active-set method: every slot filled and emptied twice."""
    K = min(H.shape[0] - A.shape[0], G.shape[0])
    return 4 * K + 8


def _violation(G, h, x):
    return jnp.max(jnp.maximum(_av(G, x) - h, 0.0) / (1.0 + jnp.abs(h)))


def _accept(G, h, x, lam):
    """The polished point is feasible to FEAS_TOL, its multipliers are non-negative, and it is finite."""
    ok = (_violation(G, h, x) <= FEAS_TOL) & jnp.all(lam >= -1e-7 * (1 + jnp.max(jnp.abs(lam))))
    return ok & jnp.all(jnp.isfinite(x))


def _active_qp(H, c, A, b, G, h, x0):
    """The dual active-set method (data under ``stop_gradient``) and the polish at its set:
    (x, active (P,), flag, accepted)."""
    sg = jax.lax.stop_gradient
    P = G.shape[0]
    _x, idx, used, _lam, flag, _it = _dual_active_set(*map(sg, (H, c, A, b, G, h, x0)), max_iter=das_iter(H, A, G))
    xp, lam = _kkt(H, c, A, b, G, h, idx, used)
    act = _members(idx, used, P)
    return xp, act, flag, (flag == 1) & _accept(G, h, xp, lam)


def _elastic_problem(H, c, A, b, G, h):
    """The data (H, c, A, b, G, h) of the least-violation problem of :func:`_elastic`."""
    P, N = G.shape
    Ha = jnp.concatenate([H, jnp.full(1, SLACK_REG)])
    ca = jnp.concatenate([c, jnp.full(1, PENALTY)])
    Aa = jnp.concatenate([A, jnp.zeros((A.shape[0], 1))], 1)
    Ga = jnp.concatenate([jnp.concatenate([G, -(1.0 + jnp.abs(h))[:, None]], 1), -jnp.eye(1, N + 1, N)])
    ha = jnp.concatenate([h, jnp.zeros(1)])
    return Ha, ca, Aa, b, Ga, ha


def _elastic(H, c, A, b, G, h):
    """The least-violation problem: (QP) with one penalised slack s >= 0 on every row scaled by
    1 + |h|, G x - (1 + |h|) s <= h, and the objective plus rho s + s^2 / 2: the point of least
    largest relative violation (an exact penalty: with rho above the multipliers it is the QP's
    solution whenever one exists). Solved by the same active-set method; returns (x, accepted)."""
    N = G.shape[1]
    Ha, ca, Aa, b, Ga, ha = _elastic_problem(H, c, A, b, G, h)
    xa0 = _eq_only(Ha, ca, Aa, b)
    xa, _, _, ok = _active_qp(Ha, ca, Aa, b, Ga, ha, xa0)
    return xa[:N], ok


def solve(H, c, A, b, G, h) -> QPSolution:
    """Solve (QP); see the module docstring for the method and its derivatives.

    Parameters
    ----------
    H : (N,) positive diagonal of the Hessian
    c : (N,) linear cost
    A : (M, N) equality constraints, full row rank;  b : (M,)
    G : (P, N) inequality constraints;  h : (P,)

    Returns
    -------
    QPSolution
        Differentiable in every argument (forward and reverse mode) away from active-set changes.
    """
    data = tuple(map(jnp.asarray, (H, c, A, b, G, h)))
    return solve_built(lambda _: data, None)


def solve_built(build, args, check=None) -> QPSolution:
    """:func:`solve` for the problem ``build(args) -> (H, c, A, b, G, h)``.

    The same solution, but the inequality data enter the fast path's check only as values
    (under ``stop_gradient``), and the constrained branch calls ``build`` again on ``args``. So
    under ``jax.jvp`` the derivatives of G and h, which only that branch needs, are computed
    only when it runs: outside ``vmap`` a period with no active constraint costs the
    equality-only solution and its derivatives, plus one check (``args`` is a pytree of arrays,
    ``build`` a pure function of it). ``check(args, x) -> (G x - h, h)``, when given, computes the
    rows' residual without G (a structured problem can do that far more cheaply); the fast
    path and the reported violation then never form G.
    """
    sg = jax.lax.stop_gradient
    H, c, A, b, G, h = map(jnp.asarray, build(args))
    P = G.shape[0]
    x0 = _eq_only(H, c, A, b)
    if check is None:
        check = lambda args, x: (_av(sg(G), x) - sg(h), sg(h))

    def excess(x):  # (G x - h) / (1 + |h|) and G x - h, values only
        r, hh = check(sg(args), sg(x))
        return r / (1.0 + jnp.abs(hh)), r

    fast = jnp.max(excess(x0)[0]) <= FEAS_TOL

    def easy(_):
        return x0, jnp.zeros(P, bool), jnp.asarray(OPTIMAL)

    def hard(args):
        return _constrained(*map(jnp.asarray, build(args)))

    x, act, status = jax.lax.cond(fast, easy, hard, args)
    return QPSolution(x, status, jnp.max(jnp.maximum(excess(x)[1], 0.0)), act)


def _constrained(H, c, A, b, G, h):
    """(x, active, status) of (QP) by the dual active-set method, else the least-violation point."""
    x0 = _eq_only(H, c, A, b)
    xp, act, flag, ok = _active_qp(H, c, A, b, G, h, x0)

    def fallback(_):
        xe, _ok = _elastic(H, c, A, b, G, h)
        xe = jnp.where(jnp.all(jnp.isfinite(xe)), xe, x0)
        # a feasible least-violation point of a problem the active-set method did not finish
        status = jnp.where((flag != 2) & (_violation(G, h, xe) <= FEAS_TOL), INACCURATE, INFEASIBLE)
        return xe, act, status

    return jax.lax.cond(ok, lambda _: (xp, act, jnp.asarray(OPTIMAL)), fallback, None)


class WorkingSets(NamedTuple):
    """What one solve of (QP) chose, with no derivatives: the branch and the active sets that
    :func:`solve_at` holds fixed. From :func:`working_sets`.

    fast : () bool, the equality-only point was feasible
    idx, used : (K,) the dual active-set method's slots and which hold an active row
    ok : () bool, its polished point was accepted (else the least-violation point is used)
    elastic_idx, elastic_used : (K + 1,) the same for the least-violation problem
    status : () int, the status of the solve
    """

    fast: jax.Array
    idx: jax.Array
    used: jax.Array
    ok: jax.Array
    elastic_idx: jax.Array
    elastic_used: jax.Array
    status: jax.Array


def working_sets(build, args, check=None) -> WorkingSets:
    """The choices :func:`solve_built` makes for ``build(args)``, computed once and with no
    derivatives (every input under ``stop_gradient``).

    :func:`solve_at` with these sets gives :func:`solve_built`'s solution at ``args``, and its
    derivatives at ``args`` are the implicit ones at that active set, of any order, with no
    loop in them. A controller that differentiates one split several times (the geometric law's
    nested ``jvp``) then runs the active-set method once per period instead of once per
    derivative, and its program holds one copy of the method's loops instead of one per call.
    """
    sg = jax.lax.stop_gradient
    args = jax.tree_util.tree_map(sg, args)
    H, c, A, b, G, h = map(jnp.asarray, build(args))
    M, N = A.shape
    K = min(N - M, G.shape[0])
    Ke = min(N + 1 - M, G.shape[0] + 1)
    x0 = _eq_only(H, c, A, b)
    if check is None:
        check = lambda args, x: (_av(G, x) - h, h)
    r, hh = check(args, x0)
    fast = jnp.max(r / (1.0 + jnp.abs(hh))) <= FEAS_TOL
    none_e = (jnp.zeros(Ke, int), jnp.zeros(Ke, bool))

    def easy(_):
        return jnp.zeros(K, int), jnp.zeros(K, bool), jnp.asarray(False), *none_e, jnp.asarray(OPTIMAL)

    def hard(args):
        H, c, A, b, G, h = map(jnp.asarray, build(args))
        x0 = _eq_only(H, c, A, b)
        _x, idx, used, _lam, flag, _it = _dual_active_set(H, c, A, b, G, h, x0, max_iter=das_iter(H, A, G))
        xp, lam = _kkt(H, c, A, b, G, h, idx, used)
        ok = (flag == 1) & _accept(G, h, xp, lam)

        def fallback(_):
            Ha, ca, Aa, ba, Ga, ha = _elastic_problem(H, c, A, b, G, h)
            xa0 = _eq_only(Ha, ca, Aa, ba)
            _xa, e_idx, e_used, _, _, _ = _dual_active_set(Ha, ca, Aa, ba, Ga, ha, xa0, max_iter=das_iter(Ha, Aa, Ga))
            xe = _kkt(Ha, ca, Aa, ba, Ga, ha, e_idx, e_used)[0][:N]
            xe = jnp.where(jnp.all(jnp.isfinite(xe)), xe, x0)
            status = jnp.where((flag != 2) & (_violation(G, h, xe) <= FEAS_TOL), INACCURATE, INFEASIBLE)
            return e_idx, e_used, status

        e = jax.lax.cond(ok, lambda _: (*none_e, jnp.asarray(OPTIMAL)), fallback, None)
        return idx, used, ok, *e

    return WorkingSets(fast, *jax.lax.cond(fast, easy, hard, args))


def solve_at(build, args, sets: WorkingSets, check=None) -> QPSolution:
    """:func:`solve_built`'s solution of ``build(args)`` with the choices ``sets`` (from
    :func:`working_sets`) held fixed: the same values at the point the sets were found, and the
    polish's implicit derivatives there (see the module docstring), with no loop to trace: its
    N x N solves are :func:`_spd_solve_held`'s, equal to :func:`solve_built`'s to rounding."""
    sg = jax.lax.stop_gradient
    H, c, A, b, G, h = map(jnp.asarray, build(args))
    P, N = G.shape
    x0 = _eq_only(H, c, A, b)
    if check is None:
        check = lambda args, x: (_av(sg(G), x) - sg(h), sg(h))

    def easy(_):
        return x0, jnp.zeros(P, bool), jnp.asarray(OPTIMAL)

    def hard(args):
        H, c, A, b, G, h = map(jnp.asarray, build(args))
        x0 = _eq_only(H, c, A, b)
        xp, _lam = _kkt(H, c, A, b, G, h, sets.idx, sets.used, solve=_spd_solve_held)
        act = _members(sets.idx, sets.used, P)

        def fallback(_):
            xa, _ = _kkt(*_elastic_problem(H, c, A, b, G, h), sets.elastic_idx, sets.elastic_used,
                         solve=_spd_solve_held)
            xe = xa[:N]
            return jnp.where(jnp.all(jnp.isfinite(xe)), xe, x0), act, sets.status

        return jax.lax.cond(sets.ok, lambda _: (xp, act, jnp.asarray(OPTIMAL)), fallback, None)

    x, act, status = jax.lax.cond(sets.fast, easy, hard, args)
    r = check(sg(args), sg(x))[0]
    return QPSolution(x, status, jnp.max(jnp.maximum(r, 0.0)), act)
