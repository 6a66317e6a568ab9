"""A small dense convex QP with a diagonal Hessian, solved inside ``jit`` with derivatives.

    minimise   1/2 x' diag(H) x + c' x
    subject to A x = b,   G x <= h                                              (QP)

``x`` (N,), ``H`` (N,) > 0, ``A`` (M, N), ``G`` (P, N). Everything is float64 and pure, so it
runs inside ``lax.scan`` and under ``vmap``.

How it is solved, and why this way:

1. **Fast path.** The equality-only solution (closed form with the diagonal H) is taken when it
   already satisfies every inequality; this is the common case in steady flight and costs one
   M x M solve. Outside ``vmap`` the ``lax.cond`` runs only the branch it takes.
2. **Active set by a dual active-set method.** Otherwise Goldfarb and Idnani's dual method
   (:func:`_dual_active_set`) starts from that equality-only point and adds the most violated
   inequality one at a time, dropping a row whose multiplier would turn negative, so its
   working set always stays linearly independent and dual feasible. It ends with the exact
   active set (no interior-point tolerance to classify by), in about as many steps as there
   are active rows (measured: at most 63, mean 12, on the 2016 oracle problems with n = 3..20),
   each one N x N solve; its data are under ``stop_gradient`` (it only chooses the set). A
   row that depends on the working set with no multiplier able to fall proves the problem
   infeasible.
   *Fallback*: should that method stop at its iteration cap, declare infeasibility, or give a
   set whose polished point fails its check, qpax's primal-dual interior-point method
   (``qpax.solve_qp``, float64; a maintained JAX QP solver made for batched dense problems,
   used with its data under ``stop_gradient`` because its own derivatives are reverse-mode
   only) is asked instead: constraint k is taken as active when its multiplier exceeds its
   slack, z_k > s_k.
3. **Polish = implicit derivative.** The solution is then recomputed from the KKT system of the
   equalities and the active inequalities,
       x = H^-1 (-c - C' lam),   (C H^-1 C') lam = -C H^-1 c - d,   C = [A; G_act], d = [b; h_act],
   a plain differentiable function of (H, c, A, b, G, h) with the active set held fixed
   (for the dual method's independent set it is solved without a ridge, so constraints hold
   to round-off even at an ill-conditioned vertex). Its
   forward-mode derivatives (any order) are therefore exactly the implicit derivatives of the
   QP solution at that active set. They are exact away from active-set changes; at a change the
   solution is continuous but its derivative jumps (a QP solution is piecewise smooth), which
   is why no smoothed solution is used: it would bias the allocation everywhere to soften a
   kink that occurs on a set of measure zero. The polish also removes the interior-point
   method's residual (constraints hold to round-off, not to the IPM tolerance).
4. **Infeasible problems.** When neither the dual method nor the IPM gives a feasible
   polished point and the IPM does not converge to a feasible one, the *least-violation* problem is solved instead: every inequality gets a slack
   s >= 0 and the objective gains rho 1's + (1/2)|s|^2 with rho = 1e3 (an exact penalty: for rho
   above the largest multiplier it returns the QP's solution when one exists, and otherwise the
   point of least penalised violation, which the polish then makes exact for its active set). The equalities stay hard, so ``A x = b`` holds in every case.
   The result carries ``status`` = 1 (infeasible) and the largest violation, and is finite.

Status codes: 0 optimal, 1 infeasible (least-violation point returned), 2 inaccurate (both
active sets failed their checks but the IPM found a feasible point; that point, projected onto
``A x = b``, is returned).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

OPTIMAL, INFEASIBLE, INACCURATE = 0, 1, 2
STATUS = {OPTIMAL: "optimal", INFEASIBLE: "infeasible", INACCURATE: "inaccurate"}

#: Interior-point tolerance on the KKT residual (infinity norm) and its iteration cap.
IPM_TOL = 1e-6
IPM_MAX_ITER = 60
#: Feasibility tolerance of the checks, relative to 1 + |h|.
FEAS_TOL = 1e-9
#: Exact-penalty weight and slack regularisation of the least-violation problem.
PENALTY = 1e3
SLACK_REG = 1.0
#: Dual active-set method: a row joins when violated by more than ADD_TOL (1 + |h|); a row
#: depends on the working set when its reduced curvature is below DEP_TOL of its own.
ADD_TOL = 1e-12
DEP_TOL = 1e-12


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


#: Largest M x M system solved by the unrolled Cholesky of :func:`_spd_solve`.
SMALL_SOLVE = 4


def _spd_solve(S, r):
    """S^-1 r for a symmetric positive definite S (M, M), r (M,). Up to SMALL_SOLVE rows the
    Cholesky factorisation and both substitutions are unrolled into element-wise operations
    (XLA fuses them; a LAPACK call and its derivatives cost several microseconds each on a CPU);
    larger systems use ``jnp.linalg.solve``."""
    M = S.shape[0]
    if M > SMALL_SOLVE:
        return jnp.linalg.solve(S, r)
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


def _eq_only(H, c, A, b):
    """argmin 1/2 x' diag(H) x + c' x subject to A x = b (A full row rank)."""
    Hi = 1.0 / H
    S = (A * Hi) @ A.T
    lam = _spd_solve(S, -(A @ (Hi * c)) - b)
    return -Hi * (c + A.T @ lam)


def _polish(H, c, A, b, G, h, score, ridge=1e-13):
    """The KKT solution with the inequalities of positive ``score`` held as equalities.

    At most N - M inequalities can be independent and active alongside the M equalities, so the
    N - M rows of largest score are taken (the rest are inactive: lam = 0) and the system has
    the fixed size N whatever P is. Selected rows with score <= 0 are replaced by the identity
    on their multiplier. A relative 1e-13 ridge keeps a degenerate active set solvable; its
    effect on the constraints is of that order, and the equalities are restored exactly by one
    final projection. Returns (x, lam_selected, selected_index, selected_active).
    """
    M, N = A.shape
    k = min(N - M, G.shape[0])
    top, idx = jax.lax.top_k(score, k)
    act = (top > 0).astype(G.dtype)
    Gs, hs = G[idx], h[idx]
    C = jnp.concatenate([A, Gs * act[:, None]])
    d = jnp.concatenate([b, hs * act])
    Hi = 1.0 / H
    S = (C * Hi) @ C.T
    keep = jnp.concatenate([jnp.ones(M, G.dtype), act])
    ridge = ridge * jnp.max(jnp.abs(jnp.diagonal(S)))
    S = S + jnp.diag((1.0 - keep) + ridge * keep)
    lam = jnp.linalg.solve(S, -(C @ (Hi * c)) - d)
    x = -Hi * (c + C.T @ lam)
    return _project_eq(H, A, b, x), lam[M:], idx, act > 0


def _project_eq(H, A, b, x):
    """The H-weighted projection of x onto A x = b (restores the equalities to round-off)."""
    Hi = 1.0 / H
    S = (A * Hi) @ A.T
    return x + Hi * (A.T @ _spd_solve(S, b - A @ x))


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

    Returns (x, idx, used, lam, flag): the slots' rows, whether each is in W, their multipliers,
    and flag 1 (optimal), 2 (infeasible) or 3 (iteration cap).
    """
    M, N = A.shape
    P = G.shape[0]
    K = min(N - M, P)
    Hi = 1.0 / H
    hs = 1.0 + jnp.abs(h)
    big = jnp.inf

    def step(st):
        x, idx, used, lam, p, lam_p, it, flag = st
        inW = jnp.zeros(P, bool).at[idx].max(used)
        v = jnp.where(inW, -big, (G @ x - h) / hs)
        q = jnp.argmax(v)
        new = p < 0
        done = new & (v[q] <= ADD_TOL)
        p = jnp.where(new, q, p)
        lam_p = jnp.where(new, 0.0, lam_p)
        g = G[p]
        C = jnp.concatenate([A, G[idx] * used[:, None]])
        keep = jnp.concatenate([jnp.ones(M, bool), used])
        S = (C * Hi) @ C.T + jnp.diag(jnp.where(keep, 0.0, 1.0))
        r = jnp.linalg.solve(S, -(C @ (Hi * g)))
        dx = -Hi * (g + C.T @ r)
        r = jnp.where(used, r[M:], 0.0)
        gdx = g @ dx
        dependent = (-gdx <= DEP_TOL * (g @ (Hi * g))) | jnp.all(used)
        viol = g @ x - h[p]
        t2 = jnp.where(dependent, big, jnp.maximum(viol, 0.0) / jnp.where(dependent, 1.0, -gdx))
        ratio = jnp.where(used & (r < 0), lam / jnp.where(r < 0, -r, 1.0), big)
        j = jnp.argmin(ratio)
        t1 = ratio[j]
        infeasible = ~done & ~jnp.isfinite(t1) & ~jnp.isfinite(t2)
        move = ~done & ~infeasible
        t = jnp.minimum(t1, t2)
        t = jnp.where(move, t, 0.0)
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


def _ipm(H, c, A, b, G, h, tol=IPM_TOL):
    import qpax

    x, s, z, y, converged, _ = qpax.solve_qp(jnp.diag(H), c, A, b, G, h, solver_tol=tol, max_iter=IPM_MAX_ITER)
    return x, s, z, converged == 1


def _violation(G, h, x):
    return jnp.max(jnp.maximum(G @ x - h, 0.0) / (1.0 + jnp.abs(h)))


def _elastic(H, c, A, b, G, h):
    """The least-violation problem: (QP) with a penalised slack on every inequality."""
    P = G.shape[0]
    N = H.shape[0]
    Ha = jnp.concatenate([H, jnp.full(P, SLACK_REG)])
    ca = jnp.concatenate([c, jnp.full(P, PENALTY)])
    Aa = jnp.concatenate([A, jnp.zeros((A.shape[0], P))], 1)
    eye = jnp.eye(P)
    Ga = jnp.concatenate([jnp.concatenate([G, -eye], 1), jnp.concatenate([jnp.zeros((P, N)), -eye], 1)])
    ha = jnp.concatenate([h, jnp.zeros(P)])
    sg = jax.lax.stop_gradient
    # qpax floors s and z at sqrt(eps), so its absolute KKT residual scales with the penalty
    xa, s, z, _ = _ipm(*map(sg, (Ha, ca, Aa, b, Ga, ha)), tol=IPM_TOL * (1 + PENALTY))
    xp, *_ = _polish(Ha, ca, Aa, b, Ga, ha, z - s)
    return xp[:N]


def das_iter(H, A, G) -> int:
    """Iteration cap of the dual active-set method: every slot filled and emptied twice."""
    K = min(H.shape[0] - A.shape[0], G.shape[0])
    return 4 * K + 8


def _accept(G, h, x, lam, sel):
    """The polished point is feasible to FEAS_TOL, its multipliers are non-negative, and it is finite."""
    ok = (_violation(G, h, x) <= FEAS_TOL) & jnp.all(jnp.where(sel, lam, 0.0) >= -1e-7 * (1 + jnp.max(jnp.abs(lam))))
    return ok & jnp.all(jnp.isfinite(x))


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


def solve_built(build, args) -> QPSolution:
    """:func:`solve` for the problem ``build(args) -> (H, c, A, b, G, h)``.

    The same solution, but the inequality data enter the fast path's check only as values
    (under ``stop_gradient``), and the constrained branch calls ``build`` again on ``args``. So
    under ``jax.jvp`` the derivatives of G and h, which only that branch needs, are computed
    only when it runs: outside ``vmap`` a period with no active constraint costs the
    equality-only solution and its derivatives, plus one check (``args`` is a pytree of arrays,
    ``build`` a pure function of it).
    """
    sg = jax.lax.stop_gradient
    H, c, A, b, G, h = map(jnp.asarray, build(args))
    P = G.shape[0]
    x0 = _eq_only(H, c, A, b)
    fast = _violation(sg(G), sg(h), sg(x0)) <= FEAS_TOL

    def easy(_):
        return x0, jnp.zeros(P, bool), jnp.asarray(OPTIMAL)

    def hard(args):
        return _constrained(*map(jnp.asarray, build(args)))

    x, act, status = jax.lax.cond(fast, easy, hard, args)
    return QPSolution(x, status, jnp.max(jnp.maximum(sg(G) @ sg(x) - sg(h), 0.0)), act)


def _constrained(H, c, A, b, G, h):
    """(x, active, status) of (QP) by the dual active-set method, else the IPM (module docstring)."""
    sg = jax.lax.stop_gradient
    P = G.shape[0]
    x0 = _eq_only(H, c, A, b)

    def ipm(_):
        x_ipm, s, z, conv = _ipm(*map(sg, (H, c, A, b, G, h)))
        xp, lam, idx, sel = _polish(H, c, A, b, G, h, z - s)
        act = jnp.zeros(P, bool).at[idx].set(sel)
        ok = _accept(G, h, xp, lam, sel)
        feasible = conv & (_violation(G, h, x_ipm) <= 1e-6)

        def good(_):
            return xp, act, jnp.asarray(OPTIMAL)

        def bad(_):
            def infeasible(_):
                xe = _elastic(H, c, A, b, G, h)
                return xe, act, jnp.asarray(INFEASIBLE)

            def inaccurate(_):
                return _project_eq(H, A, b, sg(x_ipm)), act, jnp.asarray(INACCURATE)

            return jax.lax.cond(feasible, inaccurate, infeasible, None)

        return jax.lax.cond(ok & feasible, good, bad, None)

    _x, idx, used, _lam, flag, _it = _dual_active_set(*map(sg, (H, c, A, b, G, h, x0)), max_iter=das_iter(H, A, G))
    score = jnp.full(P, -1.0, H.dtype).at[idx].max(jnp.where(used, 1.0, -1.0))
    xp, lam, sidx, sel = _polish(H, c, A, b, G, h, score, ridge=0.0)
    act = jnp.zeros(P, bool).at[sidx].set(sel)
    ok = (flag == 1) & _accept(G, h, xp, lam, sel)
    return jax.lax.cond(ok, lambda _: (xp, act, jnp.asarray(OPTIMAL)), ipm, None)
