r"""The fast path: `OP-Load` as a one-dimensional search over alpha.

Claim
-----
For fixed alpha, the best ellipsoid of `OP-Load` is given by the solution of one Lyapunov
equation, so `OP-Load` reduces *exactly* to minimising a smooth log-convex function of the
scalar alpha on the interval (0, alpha_max), alpha_max = 2 min_j |Re lambda_j(A~)|.

Notation: C = B~ B~', F_alpha = A~ + (alpha/2) I, c = sum_i (c1i + c2i + c3i), so that
beta = eps c.

Derivation
----------
1. *Schur complement.* The lower-right block of W_L is -eps I < 0, so W_L <= 0 holds if and
   only if  P A~ + A~' P + alpha P + eps^-1 P C P <= 0.
2. *Congruence.* Put Q = eps P^-1 > 0. Multiplying the inequality of step 1 on both sides by
   Q (a congruence, which preserves the inertia) gives eps (A~ Q + Q A~' + alpha Q + C), so

       W_L <= 0   <=>   L_alpha(Q) := F_alpha Q + Q F_alpha' + C <= 0.            (LMI-Q)

3. *Objective and eps.* tr(beta/alpha P^-1) = (eps c / alpha) tr(Q / eps) = (c / alpha) tr Q.
   (P, eps) and (t P, t eps), t > 0, give the same Q and the same objective, so eps is a
   free scale: `OP-Load` is  min_{alpha > 0, Q > 0, (LMI-Q)} (c/alpha) tr Q.  We report
   eps = 1, i.e. P = Q^-1 and beta = c.
4. *Controllability.* (A~, B~) is controllable: if w' A~ = lambda w' and w' B~ = 0 with
   w = (w_0, w_1, ..., w_n), the zeta_i columns give w_i' B = 0, so w_i = 0 for every agent
   by the PBH test for the controllable pair (A + K_i/m_i, B); the zeta_Li columns then
   give w_0' B / m_L = 0, so w_0 = 0 too.
5. *Feasible alpha.* If Q > 0 satisfies (LMI-Q) and w' F_alpha = mu w', then
   2 Re(mu) w*Qw = w*(F_alpha Q + Q F_alpha') w <= -|B~' w|^2 < 0 (step 4), so F_alpha is
   Hurwitz: A~ must be Hurwitz and 0 < alpha < alpha_max. No alpha outside that range is
   feasible.
6. *Comparison principle.* For 0 < alpha < alpha_max the Lyapunov equation L_alpha(Q) = 0
   has the unique solution Q*(alpha) = int_0^inf e^{F_alpha t} C e^{F_alpha' t} dt, which
   is positive definite by step 4. If Q satisfies (LMI-Q), D = Q - Q* solves
   F_alpha D + D F_alpha' = -S with S = -L_alpha(Q) >= 0, so D = int e^{F_alpha t} S
   e^{F_alpha' t} dt >= 0. Hence Q >= Q*(alpha) in the Loewner order: Q*(alpha) is the
   least feasible Q. It minimises tr Q, and also every diagonal entry Q_jj, hence every
   per-component bound below. At Q* the inequality W_L <= 0 holds with equality in the
   Schur complement (W_L is singular: the ellipsoid is on the boundary of the LMI).
7. *One-dimensional problem.* `OP-Load` is therefore  min_{0 < alpha < alpha_max} J(alpha),
   J(alpha) = (c/alpha) tr Q*(alpha). Since e^{F_alpha t} = e^{alpha t/2} e^{A~ t},
   tr Q*(alpha) = int_0^inf e^{alpha t} g(t) dt with g(t) = |e^{A~ t} B~|_F^2 >= 0, a Laplace
   transform of a non-negative function, which is log-convex in alpha (Hoelder's
   inequality); -log alpha is strictly convex; so log J is strictly convex (J is log-convex,
   hence convex) with a unique minimiser. J -> inf as alpha -> 0 and (the slowest mode is excited, step 4) as
   alpha -> alpha_max. log J(e^u) is unimodal in u = log alpha, which is minimised by a
   bounded Brent search (:mod:`slung.certify._search`).
8. *Component bounds.* On the ellipsoid chi' P chi <= beta/alpha, the largest |chi_j| is
   sqrt(beta/alpha (P^-1)_jj) = sqrt((c/alpha) Q_jj) (Cauchy-Schwarz, attained).

Exact reductions
----------------
a. *Axes.* Gains are diagonal, so after ordering chi and zeta by axis F_alpha and C are
   block diagonal over x, y, z; by uniqueness Q* is too, and J sums over the axes: three
   Lyapunov equations of size 3(n+1) sharing alpha.
b. *Arrow.* Per axis, F_alpha = blockdiag(F_0, F_1, ..., F_n) (3x3 blocks,
   F_b = A_b + (alpha/2) I) and C has e3 e3' blocks with weights n/m_L^2 (load-load),
   1/(m_L m_i) (load-agent i), 2/m_i^2 + L_i^2 (agent i) and 0 between distinct agents.
   Block (j, k) of L_alpha(Q) = 0 is the 3x3 Sylvester equation
   F_j Q_jk + Q_jk F_k' + C_jk = 0, uniquely solvable because F_j and -F_k' have disjoint
   spectra. Hence Q_jk = 0 for distinct agents (Q* is an "arrow"), and
       Q_00 = (n/m_L^2) X_0,   Q_ii = (2/m_i^2 + L_i^2) X_i,   Q_0i = Y_i / (m_L m_i),
   with F_b X_b + X_b F_b' + E = 0, F_0 Y_i + Y_i F_i' + E = 0, E = e3 e3': 2n + 1 small
   solves, batched.
c. *Identical agents.* Agents with the same (m_i, L_i, gains) have the same X_i and Y_i, so
   the cost is O(number of distinct agents). For n identical agents with the same bounds,
   tr Q* = n (tr X_0 / m_L^2 + (2/m^2 + L^2) tr X_1) and c = n c_1, so
   J_n(alpha) = n^2 J_1(alpha): the optimal alpha does not depend on n and the optimal
   size grows as n^2 (load bounds as n, agent bounds as sqrt(n)).
d. *Closed-form trace.* With s = alpha/2, X_b = int e^{alpha t} z z' dt where
   z = (y, y', y'') is the impulse response state of 1/(s^3 + c2 s^2 + c1 s + c0). The
   Laplace transform of e^{s t} y^(k) is (sigma - s)^k / q(sigma),
   q(sigma) = sigma^3 + a2 sigma^2 + a1 sigma + a0 with
       a2 = c2 - 3 s,  a1 = c1 - 2 c2 s + 3 s^2,  a0 = c0 - c1 s + c2 s^2 - s^3,
   and the H2 norm of (b2 sigma^2 + b1 sigma + b0)/q(sigma) is
   (b2^2 a0 a1 + (b1^2 - 2 b0 b2) a0 + b0^2 a2) / (2 a0 (a1 a2 - a0)). Summing k = 0, 1, 2:
       tr X_b = (a2 (1 + s^2 + s^4) + a0 (1 + a1 + 2 s^2)) / (2 a0 (a1 a2 - a0)),
   so each evaluation of J costs O(#distinct agents) arithmetic.

Units: Q_jj has the units of chi_j^2 per unit of c; the trace, like the paper's objective,
adds components of different units (m^2 s^2, m^2, m^2/s^2).
"""

from __future__ import annotations

import numpy as np

from ._matrices import arrow_weights, companion, load_coefficients, type_coefficients
from ._structured import ArrowQ
from ._team import TeamModel

_E = np.zeros((3, 3))
_E[2, 2] = 1.0


def _shifted(c: np.ndarray, s: float):
    c0, c1, c2 = c[..., 0], c[..., 1], c[..., 2]
    a2 = c2 - 3 * s
    a1 = c1 - 2 * c2 * s + 3 * s * s
    a0 = c0 - c1 * s + c2 * s * s - s**3
    return a0, a1, a2


def gramian_diag(c: np.ndarray, s: float) -> np.ndarray:
    """Diagonal of X solving (A_c + s I) X + X (A_c + s I)' + e3 e3' = 0, closed form.

    Parameters
    ----------
    c : ndarray, shape (..., 3)
        (c0, c1, c2) of the companion matrix A_c.
    s : float
        Shift alpha/2, 1/s.

    Returns
    -------
    ndarray, shape (..., 3)
        (X_00, X_11, X_22); ``inf`` where A_c + s I is not Hurwitz.
    """
    a0, a1, a2 = _shifted(c, s)
    den = 2 * a0 * (a1 * a2 - a0)
    ok = (a0 > 0) & (a2 > 0) & (a1 * a2 > a0)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.stack([a2, a0 + s * s * a2, a0 * a1 + 2 * s * s * a0 + s**4 * a2], axis=-1) / den[..., None]
    return np.where(ok[..., None], d, np.inf)


def gramian_trace(c: np.ndarray, s: float) -> np.ndarray:
    """tr X for X of :func:`gramian_diag`, shape (...,); ``inf`` where not Hurwitz."""
    a0, a1, a2 = _shifted(c, s)
    ok = (a0 > 0) & (a2 > 0) & (a1 * a2 > a0)
    s2 = s * s
    with np.errstate(divide="ignore", invalid="ignore"):
        tr = (a2 * (1 + s2 + s2 * s2) + a0 * (1 + a1 + 2 * s2)) / (2 * a0 * (a1 * a2 - a0))
    return np.where(ok, tr, np.inf)


def sylvester3(F: np.ndarray, G: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Batched solution X of F X + X G' + C = 0 for 3x3 blocks; F, G, C broadcast, shape (..., 3, 3).

    Row-major vectorisation: vec(F X + X G') = (F kron I + I kron G) vec(X).
    """
    F, G, C = np.broadcast_arrays(F, G, C)
    I = np.eye(3)
    K = np.einsum("...ij,kl->...ikjl", F, I) + np.einsum("ij,...kl->...ikjl", I, G)
    K = K.reshape(F.shape[:-2] + (9, 9))
    x = np.linalg.solve(K, -C.reshape(C.shape[:-2] + (9, 1)))
    return x.reshape(C.shape)


class Objective:
    """J(alpha) = (c/alpha) tr Q*(alpha), evaluated in closed form, O(#distinct agents).

    Parameters
    ----------
    team : TeamModel
    total : float
        c = sum_i (c1i + c2i + c3i). When 0, the shape is optimised with c = 1 (the size is
        then 0 for every alpha).
    """

    def __init__(self, team: TeamModel, total: float):
        self.cl = load_coefficients(team)  # (3, 3)
        self.ct = type_coefficients(team)  # (T, 3, 3)
        w00, _, wtt = arrow_weights(team)
        self.w00 = w00
        self.wt = wtt * team.types.count  # (T,)
        self.total = total
        self.scale = total if total > 0 else 1.0
        self.nfev = 0

    def trace_q(self, alpha: float) -> float:
        """tr Q*(alpha) summed over the three axes; inf outside (0, alpha_max)."""
        s = 0.5 * alpha
        load = gramian_trace(self.cl, s).sum()
        agents = (gramian_trace(self.ct, s).sum(axis=-1) * self.wt).sum()
        return float(self.w00 * load + agents)

    def __call__(self, alpha: float) -> float:
        """J(alpha) with the shape scale (c, or 1 when c = 0)."""
        self.nfev += 1
        if not alpha > 0:
            return np.inf
        return self.scale / alpha * self.trace_q(alpha)


def arrow_solution(team: TeamModel, alpha: float, eps: float = 1.0) -> ArrowQ:
    """Q*(alpha) in arrow form: all blocks of reduction (b), batched over axes and agent types.

    Parameters
    ----------
    team : TeamModel
    alpha : float
        Decay rate, 0 < alpha < alpha_max, 1/s.
    eps : float
        The reported eps of `OP-Load`; P = eps Q^-1.
    """
    s = 0.5 * alpha
    I = np.eye(3)
    cl = load_coefficients(team)
    ct = type_coefficients(team)
    F0 = companion(cl[..., 0], cl[..., 1], cl[..., 2]) + s * I  # (3, 3, 3)   axis
    Ft = companion(ct[..., 0], ct[..., 1], ct[..., 2]) + s * I  # (T, 3, 3, 3) type, axis
    Ft = np.swapaxes(Ft, 0, 1)  # (3, T, 3, 3) axis, type
    w00, w0t, wtt = arrow_weights(team)
    X0 = sylvester3(F0, F0, _E)
    Xt = sylvester3(Ft, Ft, _E)
    Yt = sylvester3(F0[:, None], Ft, _E)
    Q00 = w00 * X0
    Qd = wtt[None, :, None, None] * Xt
    Q0 = w0t[None, :, None, None] * Yt
    sym = lambda M: 0.5 * (M + np.swapaxes(M, -1, -2))  # noqa: E731
    t = team.types
    return ArrowQ(eps=float(eps), n=team.n, Q00=sym(Q00), Q0=Q0, Qd=sym(Qd), count=t.count, index=t.index)
