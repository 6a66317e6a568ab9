"""Entry points: certify a team (numeric data or a scenario) by the fast path or by SDP."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ._errors import CertifyError
from ._lyapunov import Objective, arrow_solution
from ._modes import spectrum
from ._result import DENSE_P_MAX_N, Bounds, Certificate
from ._search import alpha_interval, minimise
from ._structured import ArrowQ
from ._team import Disturbance, TeamModel, make_bounds, make_team, team_from_scenario
from ._verify import TOL, verify

#: Relative tolerance of the fast-path alpha search (on alpha).
LYAP_RTOL = 1e-10


def certify(m_L, kL, m, L, kU, c1, c2, c3, *, n: int | None = None, method: str = "lyapunov",
            alpha_range=None, solver: str | None = None, form: str | None = None,
            tol: float = TOL) -> Certificate:
    """The smallest attractive ellipsoid of `OP-Load` for a team.

    Parameters
    ----------
    m_L : float
        Load mass, kg.
    kL : (kpL, kdL, kiL), mapping or object with ``kp``, ``kd``, ``ki``
        Load PID gains, each shape (3,) (per axis): N/m, N s/m, N/(m s).
    m : array_like, shape (n,) or scalar
        Agent masses, kg.
    L : array_like, shape (n,) or scalar
        Cable lengths, m.
    kU : (kp, kd, ki), mapping or object with ``kp``, ``kd``, ``ki``
        Agent PID gains, each shape (3,) (shared) or (n, 3).
    c1, c2, c3 : array_like, shape (n,) or scalar
        Bounds of Assumptions 1-3: c1i >= |zeta_i|^2 (N^2), c2i >= |ddalpha_id|^2 (1/s^4),
        c3i >= |zeta_Li|^2 (N^2). Finite and non-negative.
    n : int, optional
        Number of agents, needed only when ``m`` and ``L`` are scalars and the gains shared.
    method : {"lyapunov", "sdp"}
        ``"lyapunov"``: the exact fast path (:mod:`slung.certify._lyapunov`);
        ``"sdp"``: cvxpy semidefinite programs inside the same alpha search.
    alpha_range : (lo, hi), optional
        Restrict the search to lo <= alpha <= hi (1/s); (a, a) fixes alpha = a. Intersected
        with the feasible interval (0, alpha_max); raises :class:`CertifyError` if empty.
    solver : str, optional
        cvxpy solver for ``method="sdp"`` (default CLARABEL, falling back to SCS).
    form : {"paper", "dense", "arrow"}, optional
        SDP formulation (see :mod:`slung.certify._sdp`); default "paper" for n <= 3 else "arrow".
    tol : float
        Relative tolerance of the independent verification (:func:`slung.certify.verify`).

    Returns
    -------
    Certificate
        ``status == "optimal"`` with a verified ellipsoid, or ``"unstable"`` (A~ not Hurwitz;
        the message names the block), or for the SDP path ``"infeasible"``, ``"inaccurate"``,
        ``"solver_error"`` without a certificate.

    Raises
    ------
    CertifyError
        Malformed input: non-finite or non-positive masses and lengths, non-finite gains,
        negative or NaN bounds, an ``alpha_range`` without a feasible alpha, an unknown
        method or form.
    ImportError
        ``method="sdp"`` without cvxpy or without an SDP solver.
    """
    t0 = time.perf_counter()
    team = make_team(m_L, kL, m, L, kU, n=n)
    return certify_team(team, c1, c2, c3, method=method, alpha_range=alpha_range, solver=solver,
                        form=form, tol=tol, _t0=t0)


def certify_scenario(scenario, bounds, *, method: str = "lyapunov", **kwargs) -> Certificate:
    """:func:`certify` for a :class:`slung.Scenario` (see :func:`team_from_scenario`).

    Parameters
    ----------
    scenario : slung.Scenario
    bounds : (c1, c2, c3)
        Disturbance bounds, each scalar or shape (n,).
    method, **kwargs
        As for :func:`certify`.
    """
    t0 = time.perf_counter()
    try:
        c1, c2, c3 = bounds
    except (TypeError, ValueError):
        raise CertifyError("bounds: must be (c1, c2, c3)") from None
    return certify_team(team_from_scenario(scenario), c1, c2, c3, method=method, _t0=t0, **kwargs)


def certify_team(team: TeamModel, c1, c2, c3, *, method: str = "lyapunov", alpha_range=None,
                 solver: str | None = None, form: str | None = None, tol: float = TOL,
                 _t0: float | None = None) -> Certificate:
    """:func:`certify` for a validated :class:`TeamModel`.

    Parameters
    ----------
    team : TeamModel
        The validated team (:func:`slung.certify.make_team`).
    c1, c2, c3 : array_like
        Bounds of Assumptions 1-3, as for :func:`certify`.
    method, alpha_range, solver, form, tol
        As for :func:`certify`.
    """
    t0 = time.perf_counter() if _t0 is None else _t0
    if method not in ("lyapunov", "sdp"):
        raise CertifyError(f"method: must be 'lyapunov' or 'sdp' (got {method!r})")
    if method == "lyapunov" and form not in (None, "arrow"):
        raise CertifyError(f"form: applies to method='sdp' only (got {form!r})")
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise CertifyError(f"tol: must be a positive number (got {tol!r})")
    dist = make_bounds(c1, c2, c3, team.n)
    sp = spectrum(team)
    nan = math.nan
    base = dict(method=method, alpha_max=sp.alpha_max, slowest=sp.slowest, team=team, disturbance=dist)
    if not sp.stable:
        return Certificate(status="unstable", message=sp.message, solver=None, form=None, alpha=nan, eps=nan,
                           beta=nan, size=nan, P=None, Q=None, bounds=None, verified=False, verification=None,
                           timing={"total": time.perf_counter() - t0}, **base)
    lo, hi = alpha_interval(alpha_range, sp.alpha_max)
    total = dist.total
    t1 = time.perf_counter()
    message = ""
    if method == "lyapunov":
        obj = Objective(team, total)
        alpha, _ = minimise(obj, lo, hi, rtol=LYAP_RTOL)
        nfev = obj.nfev
        if not (0 < alpha < sp.alpha_max):
            raise CertifyError(f"alpha_range: alpha = {alpha:g} is not feasible (need 0 < alpha < {sp.alpha_max:.6g})")
        if lo < hi and (alpha <= lo * (1 + 1e-6) or alpha >= hi * (1 - 1e-6)):
            message = "the best alpha lies at the end of the search interval; widen alpha_range"
        t2 = time.perf_counter()
        Q = arrow_solution(team, alpha, eps=1.0)
        P = Q.dense_P() if team.n <= DENSE_P_MAX_N else Q
        solver_name, form_name = "brent+lyapunov", "arrow"
        timing = {"search": t2 - t1}
    else:
        from ._sdp import solve_sdp

        out = solve_sdp(team, total, lo, hi, sp.alpha_max, form=form, solver=solver,
                        alpha_given=alpha_range is not None)
        nfev = out.nfev
        timing = dict(out.timing)
        t2 = time.perf_counter()
        if out.status != "optimal":
            timing["total"] = time.perf_counter() - t0
            return Certificate(status=out.status, message=out.message, solver=out.solver, form=out.form,
                               alpha=nan, eps=nan, beta=nan, size=nan, P=None, Q=None, bounds=None,
                               verified=False, verification=None, timing=timing, n_evaluations=nfev, **base)
        alpha, Q, solver_name, form_name, message = out.alpha, out.Q, out.solver, out.form, out.message
        if Q is not None:
            P = Q.dense_P() if team.n <= DENSE_P_MAX_N else Q
        else:
            P = out.P
    eps = 1.0
    beta = eps * total
    bounds, size = _bounds_and_size(team, dist, alpha, eps, P, Q)
    timing["assemble"] = time.perf_counter() - t2
    cert = Certificate(status="optimal", message=message, solver=solver_name, form=form_name, alpha=float(alpha),
                       eps=eps, beta=beta, size=size, P=P, Q=Q, bounds=bounds, verified=False,
                       verification=None, timing=timing, n_evaluations=nfev, **base)
    t3 = time.perf_counter()
    ver = verify(cert, tol)
    timing["verify"] = time.perf_counter() - t3
    timing["total"] = time.perf_counter() - t0
    return replace(cert, verified=ver.passed, verification=ver)


def _bounds_and_size(team: TeamModel, dist: Disturbance, alpha: float, eps: float, P, Q: ArrowQ | None):
    """Per-component bounds sqrt(beta/alpha (P^-1)_jj) and size tr(beta/alpha P^-1)."""
    c = dist.total
    n = team.n
    if Q is not None:
        dl, dt = Q.diagonal()  # Q = eps P^-1: (beta/alpha) (P^-1)_jj = (c/alpha) Q_jj
        load = np.sqrt(c / alpha * dl)
        at = np.sqrt(c / alpha * dt)
        agents = np.broadcast_to(at[0], (n, 3, 3)) if Q.index is None else at[Q.index]
        return Bounds(load, agents), c / alpha * Q.trace()
    Pinv = np.linalg.inv(np.asarray(P))
    d = np.diag(Pinv).reshape(n + 1, 3, 3)  # block, kind, axis
    r = eps * c / alpha
    return Bounds(np.sqrt(r * d[0]), np.sqrt(r * d[1:])), r * float(np.trace(Pinv))
