r"""The SDP path: `OP-Load` for fixed alpha as a semidefinite program (cvxpy).

For fixed alpha the problem is convex once the free scale of (P, eps) is fixed
(:mod:`slung.certify._lyapunov`, step 3): we fix eps = 1, so beta = c = sum_i (c1i + c2i + c3i),
and the inner problem is

    minimise (c/alpha) tr(P^-1)   subject to   W_L(P, alpha, eps = 1) <= 0,  P > 0,

written with an epigraph variable Z, [[Z, I], [I, P]] >= 0 (so Z >= P^-1 and P > 0), and
minimising (c/alpha) tr Z. The outer search over alpha is the bounded Brent search of
:mod:`slung.certify._search`; alpha enters the compiled problem as a cvxpy parameter, so
the problem is built once and re-solved. Without ``alpha_range`` the SDP search runs over
(1e-3 alpha_max, alpha_max); a result at an end of the interval is flagged in the message.

Formulations (``form=``):

``"paper"`` (default for n <= 3)
    The paper's W_L, with the printed A~ and B~, restricted to one axis at a time: P is taken
    block diagonal over the axes, P = blockdiag(P_x, P_y, P_z) in axis order. With diagonal
    gains W_L then splits exactly into the three per-axis LMIs (A~, B~ have no entries
    coupling axes), and the optimum lies in this set (the optimal P = Q*^-1 is block
    diagonal over the axes). Three LMIs of size 3(n+1) + 3n.
``"dense"`` (n <= 3)
    The full W_L of size 9(n+1) + 9n with a full P, no reduction at all. Costly: tens of
    seconds and most of a gigabyte per inner solve at n = 3 (one PSD cone of size 63 and one
    of size 72).
``"arrow"`` (default for n > 3; any n)
    The Q-form (LMI-Q) F Q + Q F' + B~B~' <= 0, Q = eps P^-1 > 0, minimising (c/alpha) tr Q,
    per axis, with Q restricted to the arrow pattern (no coupling between distinct agents).
    The restriction is exact because the least feasible Q*(alpha) is an arrow. The arrow
    pattern is chordal (its graph is a star over the blocks), so by the chordal
    decomposition theorem (Agler et al. 1988) an arrow matrix M is negative semidefinite
    iff M = sum_i E_i' G_i E_i with G_i <= 0 supported on the clique {load, agent i}:
    M00 = sum_i S_i and [[S_i, M0i], [M0i', Mii]] <= 0. Q >= 0 is split the same way (for
    0 < alpha < alpha_max every feasible Q is >= Q* > 0; positivity is verified). This
    gives 2n small 6x6 cones per axis instead of one cone of size 3(n+1). Identical agents
    share their cone variables (by symmetry and convexity an optimal solution is invariant
    under permuting identical agents), so the size is O(#distinct agents).

Statuses: each inner problem is solved with tight tolerances (CLARABEL: 1e-10 on feasibility
and gap). A solution is accepted as a certificate only with cvxpy status ``optimal``;
values with status ``optimal_inaccurate`` may guide the alpha search, and if the best alpha
has only such a value it is re-solved with the solver's default tolerances. Without a
confirmed optimum the result is ``"inaccurate"`` (``optimal_inaccurate``), ``"infeasible"``
(infeasible or unbounded) or ``"solver_error"`` (the solver failed), and no certificate is
returned. The default solver is CLARABEL, falling back to SCS when CLARABEL is not installed
or fails.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ._errors import CertifyError
from ._matrices import arrow_weights, axis_matrices, load_coefficients, team_matrices, type_coefficients
from ._search import minimise
from ._structured import ArrowQ
from ._team import TeamModel

#: Largest n for which each formulation is offered.
PAPER_MAX_N = 10
DENSE_MAX_N = 3
#: Default formulation switches from "paper" to "arrow" above this n.
PAPER_DEFAULT_MAX_N = 3
#: Default lower end of the SDP alpha search, as a fraction of alpha_max.
SDP_LOW_FRACTION = 1e-3
#: Relative tolerance of the SDP alpha search (on alpha).
SDP_RTOL = 1e-3

#: Solver settings: tight first (certificate-grade feasibility), then the solver's defaults.
_SOLVER_OPTS = {
    "CLARABEL": {"tol_feas": 1e-10, "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10},
    "SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 50_000},
}
_SOLVER_OPTS_DEFAULT = {"SCS": {"max_iters": 50_000}}


def _cvxpy():
    try:
        import cvxpy as cp
    except ImportError:
        raise ImportError("cvxpy is not installed: pip install 'slung[sdp]'") from None
    return cp


def _solver_list(cp, solver) -> list[str]:
    installed = set(cp.installed_solvers())
    if solver is not None:
        name = str(solver).upper()
        import cvxpy.settings as settings

        if name not in settings.SOLVERS:
            raise CertifyError(f"solver: unknown cvxpy solver {solver!r}")
        if name not in installed:
            raise ImportError(f"SDP solver {name} is not installed (installed: {', '.join(sorted(installed))})")
        return [name]
    names = [s for s in ("CLARABEL", "SCS") if s in installed]
    if not names:
        raise ImportError("no SDP solver is installed (need CLARABEL or SCS): pip install 'slung[sdp]'")
    return names


def _symm(W):
    return 0.5 * (W + W.T)


class _Problem:
    """A compiled inner problem with parameter alpha; subclasses set prob, alpha, extract()."""

    prob = None
    alpha = None

    def solve(self, cp, alpha: float, solvers: list[str], tight: bool = True) -> tuple[str, str, str]:
        """(status, solver used, detail) of one solve at ``alpha`` (tight or default tolerances)."""
        self.alpha.value = float(alpha)
        detail = ""
        used = solvers[0]
        opts = _SOLVER_OPTS if tight else _SOLVER_OPTS_DEFAULT
        for name in solvers:
            used = name
            try:
                with warnings.catch_warnings():  # the status is reported instead
                    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                    self.prob.solve(solver=name, **opts.get(name, {}))
            except cp.error.SolverError as err:
                detail = f"{name}: {str(err).splitlines()[0] if str(err) else 'failed'}"
                continue
            st = self.prob.status
            if st == cp.OPTIMAL:
                return "optimal", name, ""
            if st == cp.OPTIMAL_INACCURATE:
                return "inaccurate", name, f"{name}: optimal_inaccurate"
            if st in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE, cp.UNBOUNDED, cp.UNBOUNDED_INACCURATE):
                return "infeasible", name, f"{name}: {st}"
            detail = f"{name}: status {st}"
        return "solver_error", used, detail


class _PaperForm(_Problem):
    """Per-axis W_L of the Theorem (eps = 1) with epigraph Z >= P^-1."""

    def __init__(self, cp, team: TeamModel, dense: bool):
        self.n = team.n
        self.alpha = cp.Parameter(nonneg=True, value=1.0)
        if dense:
            A, B = team_matrices(team)
            blocks = [(A, B, np.arange(A.shape[0]))]
        else:
            blocks = [axis_matrices(team, a)[:3] for a in range(3)]
        self.blocks = []
        cons = []
        obj = 0
        for A, B, ci in blocks:
            N, k = A.shape[0], B.shape[1]
            P = cp.Variable((N, N), symmetric=True)
            Z = cp.Variable((N, N), symmetric=True)
            W = cp.bmat([[P @ A + A.T @ P + self.alpha * P, P @ B], [B.T @ P, -np.eye(k)]])
            cons.append(_symm(W) << 0)
            cons.append(cp.bmat([[Z, np.eye(N)], [np.eye(N), P]]) >> 0)
            obj = obj + cp.trace(Z)
            self.blocks.append((P, ci))
        self.prob = cp.Problem(cp.Minimize(obj), cons)

    def extract(self):
        N = 9 * (self.n + 1)
        P = np.zeros((N, N))
        for Pv, ci in self.blocks:
            P[np.ix_(ci, ci)] = Pv.value
        return 0.5 * (P + P.T), None


def _left(coef, X):
    """Entries of A X for a companion A with coefficients (c0, c1, c2) and 3x3 entries X[r][c]."""
    c0, c1, c2 = coef
    return [X[1], X[2], [-_mul(c0, X[0][j]) - _mul(c1, X[1][j]) - _mul(c2, X[2][j]) for j in range(3)]]


def _mul(c, x):
    if np.ndim(c) == 0:
        return float(c) * x
    import cvxpy as cp

    return cp.multiply(c, x)


def _T(X):
    return [[X[j][i] for j in range(3)] for i in range(3)]


class _ArrowForm(_Problem):
    """Chordal (clique-wise) Q-form over arrow Q, per axis, one cone pair per agent type."""

    def __init__(self, cp, team: TeamModel):
        self.team = team
        t = team.types
        T = t.T
        w = t.count.astype(float)
        cl = load_coefficients(team)  # (axis, 3)
        ct = type_coefficients(team)  # (T, axis, 3)
        w00, w0t, wtt = arrow_weights(team)
        self.alpha = al = cp.Parameter(nonneg=True, value=1.0)
        cons = []
        obj = 0
        self.H = []
        for a in range(3):
            G = [cp.Variable((6, 6), PSD=True) for _ in range(T)]
            H = [cp.Variable((6, 6), PSD=True) for _ in range(T)]
            self.H.append(H)
            Gh, Hh = (cp.hstack(G), cp.hstack(H)) if T > 1 else (G[0], H[0])

            def ent(X, r, c):  # (T,) entries (r, c) of every 6x6 block
                return X[r, c::6] if T > 1 else cp.reshape(X[r, c], (1,), order="C")

            q0t = [[ent(Hh, r, 3 + c) for c in range(3)] for r in range(3)]
            qtt = [[ent(Hh, 3 + r, 3 + c) for c in range(3)] for r in range(3)]
            q00 = [[ent(Hh, r, c) @ w for c in range(3)] for r in range(3)]
            c_l = tuple(cl[a])
            c_t = tuple(ct[:, a, k] for k in range(3))
            L00 = _left(c_l, q00)
            L0t = _left(c_l, q0t)
            R0t = _left(c_t, _T(q0t))  # (A_t Q0t')[c][r] = (Q0t A_t')[r][c]
            Ltt = _left(c_t, qtt)
            for r in range(3):
                for c in range(3):
                    e = 1.0 if r == c == 2 else 0.0
                    m0t = L0t[r][c] + R0t[c][r] + al * q0t[r][c] + w0t * e
                    cons.append(ent(Gh, r, 3 + c) == -m0t)
                    if c < r:
                        continue
                    m00 = L00[r][c] + L00[c][r] + al * q00[r][c] + w00 * e
                    mtt = Ltt[r][c] + Ltt[c][r] + al * qtt[r][c] + wtt * e
                    cons.append(ent(Gh, r, c) @ w == -m00)
                    cons.append(ent(Gh, 3 + r, 3 + c) == -mtt)
            obj = obj + sum(q00[k][k] + qtt[k][k] @ w for k in range(3))
        self.prob = cp.Problem(cp.Minimize(obj), cons)

    def extract(self):
        t = self.team.types
        w = t.count.astype(float)
        Hv = np.array([[h.value for h in H] for H in self.H])  # (3, T, 6, 6)
        Hv = 0.5 * (Hv + np.swapaxes(Hv, -1, -2))
        Q00 = np.einsum("t,atij->aij", w, Hv[:, :, :3, :3])
        Q0 = Hv[:, :, :3, 3:].copy()
        Qd = Hv[:, :, 3:, 3:].copy()
        Q = ArrowQ(eps=1.0, n=self.team.n, Q00=Q00, Q0=Q0, Qd=Qd, count=t.count, index=t.index)
        return None, Q


@dataclass
class SdpOutcome:
    """Result of :func:`solve_sdp`."""

    status: str
    message: str
    alpha: float
    P: np.ndarray | None
    Q: ArrowQ | None
    solver: str
    form: str
    nfev: int
    timing: dict = field(default_factory=dict)


def default_form(n: int) -> str:
    """``"paper"`` for n <= 3, else ``"arrow"``."""
    return "paper" if n <= PAPER_DEFAULT_MAX_N else "arrow"


def solve_sdp(team: TeamModel, total: float, lo: float, hi: float, alpha_max: float, form: str | None = None,
              solver: str | None = None, alpha_given: bool = False) -> SdpOutcome:
    """Outer Brent search over alpha with an SDP inner problem; see the module notes.

    Parameters
    ----------
    team : TeamModel
    total : float
        c = sum of the bounds (the shape is optimised with c = 1 when it is 0).
    lo, hi : float
        alpha search interval, 1/s (from :func:`slung.certify._search.alpha_interval`).
    alpha_max : float
        2 min |Re lambda(A~)|, 1/s.
    form : {"paper", "dense", "arrow"}, optional
    solver : str, optional
        A cvxpy solver name; default CLARABEL then SCS.
    alpha_given : bool
        Whether the user gave ``alpha_range`` (otherwise the lower end is raised to
        1e-3 alpha_max for the SDP search).
    """
    cp = _cvxpy()
    solvers = _solver_list(cp, solver)
    n = team.n
    form = default_form(n) if form is None else str(form)
    if form not in ("paper", "dense", "arrow"):
        raise CertifyError(f"form: must be 'paper', 'dense' or 'arrow' (got {form!r})")
    if form == "paper" and n > PAPER_MAX_N:
        raise CertifyError(f"form: 'paper' is offered for n <= {PAPER_MAX_N} (got n = {n}); use 'arrow'")
    if form == "dense" and n > DENSE_MAX_N:
        raise CertifyError(f"form: 'dense' is offered for n <= {DENSE_MAX_N} (got n = {n}); use 'paper' or 'arrow'")
    t0 = time.perf_counter()
    problem = _ArrowForm(cp, team) if form == "arrow" else _PaperForm(cp, team, dense=(form == "dense"))
    t_build = time.perf_counter() - t0
    scale = total if total > 0 else 1.0
    if not alpha_given and lo < hi:
        lo = max(lo, SDP_LOW_FRACTION * alpha_max)
    evals: dict[float, tuple] = {}

    def f(alpha: float) -> float:
        # "inaccurate" values still guide the search; only "optimal" ones can become certificates
        if not (0 < alpha < alpha_max):
            evals[alpha] = ("infeasible", solvers[0], "alpha outside (0, alpha_max)", None, None, math.inf)
            return math.inf
        st, used, detail = problem.solve(cp, alpha, solvers)
        value = problem.prob.value
        if st not in ("optimal", "inaccurate") or value is None or not np.isfinite(value):
            evals[alpha] = (st, used, detail, None, None, math.inf)
            return math.inf
        P, Q = problem.extract() if st == "optimal" else (None, None)
        val = scale / alpha * float(value)
        evals[alpha] = (st, used, detail, P, Q, val)
        return val

    t1 = time.perf_counter()
    minimise(f, lo, hi, rtol=SDP_RTOL)
    usable = {a: v for a, v in evals.items() if np.isfinite(v[5])}
    if usable:
        best = min(usable, key=lambda a: usable[a][5])
        if usable[best][0] != "optimal":  # re-solve the best alpha with the solver's default tolerances
            st, used, detail = problem.solve(cp, best, solvers, tight=False)
            if st == "optimal" and problem.prob.value is not None:
                P, Q = problem.extract()
                evals[best] = (st, used, detail, P, Q, scale / best * float(problem.prob.value))
            else:
                evals[best] = (st, used, detail, None, None, math.inf)
    t_search = time.perf_counter() - t1
    timing = {"build": t_build, "search": t_search}
    if not usable or evals[best][0] != "optimal":
        sts = [v[0] for v in evals.values()]
        st = next((s for s in ("inaccurate", "solver_error", "infeasible") if s in sts), "solver_error")
        det = next((v[2] for v in evals.values() if v[0] == st), "")
        msg = f"no solver-confirmed optimum at the best alpha in [{lo:.6g}, {hi:.6g}] ({det})"
        return SdpOutcome(st, msg, math.nan, None, None, evals[next(iter(evals))][1], form, len(evals), timing)
    st, used, detail, P, Q, val = evals[best]
    msg = ""
    if lo < hi and (best <= lo * (1 + 10 * SDP_RTOL) or best >= hi * (1 - 10 * SDP_RTOL)):
        msg = "the best alpha lies at the end of the search interval; widen alpha_range"
    return SdpOutcome("optimal", msg, best, P, Q, used, form, len(evals), timing)
