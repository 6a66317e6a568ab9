"""The certificate: an attractive ellipsoid chi' P chi <= beta/alpha and what it implies."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._modes import Mode
from ._structured import ArrowQ
from ._team import AXES, Disturbance, TeamModel
from ._verify import Verification

#: Teams up to this size carry P as a full matrix; larger ones carry the arrow form of Q.
DENSE_P_MAX_N = 10

KINDS = ("integral", "position", "velocity")
UNITS = {"integral": "m s", "position": "m", "velocity": "m/s"}


def _f(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


@dataclass(frozen=True, eq=False)
class Bounds:
    """Worst-case magnitude of each component of chi on the ellipsoid.

    |chi_j| <= sqrt(beta/alpha (P^-1)_jj) for every chi with chi' P chi <= beta/alpha, and
    the bound is attained on the ellipsoid.

    Attributes
    ----------
    load : ndarray, shape (3, 3)
        Rows: int x_e (m s), x_e (m), dx_e (m/s); columns: axes x, y, z.
    agents : ndarray, shape (n, 3, 3)
        The same for each agent's errors int x_ei, x_ei, dx_ei (may be a read-only
        broadcast view when all agents are identical).
    """

    load: np.ndarray
    agents: np.ndarray

    @property
    def load_integral(self) -> np.ndarray:
        """|int x_e| per axis, m s, shape (3,)."""
        return self.load[0]

    @property
    def load_position(self) -> np.ndarray:
        """|x_e| per axis, m, shape (3,)."""
        return self.load[1]

    @property
    def load_velocity(self) -> np.ndarray:
        """|dx_e| per axis, m/s, shape (3,)."""
        return self.load[2]

    @property
    def agent_integral(self) -> np.ndarray:
        """|int x_ei| per agent and axis, m s, shape (n, 3)."""
        return self.agents[:, 0]

    @property
    def agent_position(self) -> np.ndarray:
        """|x_ei| per agent and axis, m, shape (n, 3)."""
        return self.agents[:, 1]

    @property
    def agent_velocity(self) -> np.ndarray:
        """|dx_ei| per agent and axis, m/s, shape (n, 3)."""
        return self.agents[:, 2]

    def to_json_dict(self, identical: bool = False) -> dict:
        """``{"units", "load": {kind: [x, y, z]}, "agents": {kind: [[x, y, z], ...]}}``.

        With ``identical=True`` (all agents share one bound) ``agents`` holds one
        3-vector per kind and ``"identical": true``.
        """
        load = {k: [_f(v) for v in self.load[i]] for i, k in enumerate(KINDS)}
        if identical:
            agents = {"identical": True, **{k: [_f(v) for v in self.agents[0, i]] for i, k in enumerate(KINDS)}}
        else:
            agents = {k: [[_f(v) for v in row] for row in self.agents[:, i]] for i, k in enumerate(KINDS)}
        return {"units": dict(UNITS), "axes": list(AXES), "load": load, "agents": agents}


@dataclass(frozen=True, eq=False)
class Certificate:
    """An attractive-ellipsoid certificate of `OP-Load` (the paper's Theorem).

    The ellipsoid is E = {chi : chi' P chi <= beta/alpha}; every trajectory of
    `model:errorfullstate` under Assumptions 1-3 enters E and stays in it
    (d/dt chi'P chi <= -alpha chi'P chi + beta).

    Attributes
    ----------
    status : str
        ``"optimal"`` (a certificate), ``"unstable"`` (A~ not Hurwitz), ``"infeasible"``,
        ``"inaccurate"`` or ``"solver_error"`` (SDP path; no certificate is returned).
    message : str
        Human-readable detail (names the offending block when unstable).
    method : str
        ``"lyapunov"`` or ``"sdp"``.
    solver : str or None
        ``"brent+lyapunov"`` for the fast path, the cvxpy solver name for the SDP path.
    form : str or None
        SDP formulation (``"paper"``, ``"dense"``, ``"arrow"``) or ``"arrow"`` for the fast path.
    alpha : float
        Decay rate alpha, 1/s.
    alpha_max : float
        2 min |Re lambda(A~)|, 1/s: every feasible alpha lies in (0, alpha_max).
    eps : float
        eps of W_L. It is a free scale of `OP-Load`; the fast path reports eps = 1.
    beta : float
        eps * sum_i (c1i + c2i + c3i).
    size : float
        tr(beta/alpha P^-1), the objective of `OP-Load` (mixed units, as in the paper).
    P : ndarray, shape (9(n+1), 9(n+1)), or ArrowQ, or None
        The ellipsoid matrix in the paper's chi order for n <= 10; for larger teams the arrow
        form of Q = eps P^-1 (:class:`~slung.certify.ArrowQ`, P = eps Q^-1).
    Q : ArrowQ or None
        The arrow form of eps P^-1 when the method produced it (fast path, SDP ``"arrow"``).
    bounds : Bounds or None
        Worst-case |chi_j| per component, in physical units.
    slowest : Mode
        The slowest mode of A~ (or the offending mode when unstable).
    verified : bool
        Whether the independent numerical verification (:func:`~slung.certify.verify`)
        passed. ``status == "optimal"`` with ``verified == False`` means the solver confirmed
        an optimum that failed the numpy check: do not rely on it (``ok`` is False).
    verification : Verification or None
    timing : dict
        Seconds: ``"total"``, ``"search"``, ``"assemble"``, ``"verify"``.
    n_evaluations : int
        Evaluations of the inner problem in the alpha search.
    team : TeamModel
    disturbance : Disturbance
    """

    status: str
    message: str
    method: str
    solver: str | None
    form: str | None
    alpha: float
    alpha_max: float
    eps: float
    beta: float
    size: float
    P: object
    Q: ArrowQ | None
    bounds: Bounds | None
    slowest: Mode
    verified: bool
    verification: Verification | None
    team: TeamModel
    disturbance: Disturbance
    timing: dict = field(default_factory=dict)
    n_evaluations: int = 0

    @property
    def n(self) -> int:
        """Number of agents."""
        return self.team.n

    @property
    def ok(self) -> bool:
        """A verified certificate."""
        return self.status == "optimal" and self.verified

    @property
    def radius2(self) -> float:
        """beta/alpha, the level of the ellipsoid chi' P chi <= beta/alpha."""
        return self.beta / self.alpha

    def P_dense(self) -> np.ndarray:
        """P as a full matrix (from the arrow form for large teams; O(n^2) memory)."""
        if self.P is None:
            raise ValueError(f"no certificate (status {self.status})")
        return self.P.dense_P() if isinstance(self.P, ArrowQ) else np.asarray(self.P)

    def quad(self, chi) -> np.ndarray:
        """chi' P chi for chi of shape (..., 9(n+1)) in the paper's order."""
        if self.P is None:
            raise ValueError(f"no certificate (status {self.status})")
        chi = np.asarray(chi, float)
        if isinstance(self.P, ArrowQ):
            return self.P.quad(chi)
        return np.einsum("...i,ij,...j->...", chi, self.P, chi)

    def marginal(self, idx) -> np.ndarray:
        """(beta/alpha) (P^-1)[idx][:, idx]: the shape matrix of the projection of E onto chi[idx]."""
        if self.P is None:
            raise ValueError(f"no certificate (status {self.status})")
        idx = np.asarray(idx, dtype=int)
        c = self.disturbance.total
        if self.Q is not None:
            return (c / self.alpha) * self.Q.submatrix(idx)
        Pinv = np.linalg.inv(np.asarray(self.P))
        return self.radius2 * Pinv[np.ix_(idx, idx)]

    def inside(self, chi_traj, t=None):
        """See :func:`slung.certify.inside`."""
        from ._inside import inside

        return inside(self, chi_traj, t)

    def plot(self, chi_traj=None, ax=None, agent: int = 1):
        """See :func:`slung.certify.plot`."""
        from ._plot import plot

        return plot(self, chi_traj=chi_traj, ax=ax, agent=agent)

    # ------------------------------------------------------------------ output
    def to_json_dict(self) -> dict:
        """Plain-JSON dict.

        Keys: ``status``, ``message``, ``method``, ``solver``, ``form``, ``n``, ``alpha``,
        ``alpha_max``, ``eps``, ``beta``, ``size``, ``c_sum``, ``P``, ``bounds``,
        ``slowest_mode``, ``verified``, ``verification``, ``timing``, ``n_evaluations``.
        Non-finite numbers are ``null``. ``P`` is a nested list (9(n+1) rows, the paper's chi
        order) for n <= 10 and otherwise the arrow form of Q = eps P^-1
        (``{"form": "arrow", "eps", "Q00", "Q0", "Qd", "count", "index", ...}``, see
        :class:`~slung.certify.ArrowQ`); ``null`` without a certificate. ``bounds`` is
        :meth:`Bounds.to_json_dict` (agents collapsed to one row when n > 10 and all
        agents are identical).
        """
        if self.P is None:
            P = None
        elif isinstance(self.P, ArrowQ):
            P = self.P.to_json_dict()
        else:
            P = [[_f(v) for v in row] for row in np.asarray(self.P)]
        identical = self.team.types.T == 1 and self.n > DENSE_P_MAX_N
        return {
            "status": self.status,
            "message": self.message,
            "method": self.method,
            "solver": self.solver,
            "form": self.form,
            "n": self.n,
            "alpha": _f(self.alpha),
            "alpha_max": _f(self.alpha_max),
            "eps": _f(self.eps),
            "beta": _f(self.beta),
            "size": _f(self.size),
            "c_sum": _f(self.disturbance.total),
            "P": P,
            "bounds": None if self.bounds is None else self.bounds.to_json_dict(identical),
            "slowest_mode": self.slowest.to_json_dict(),
            "verified": bool(self.verified),
            "verification": None if self.verification is None else self.verification.to_json_dict(),
            "timing": {k: float(v) for k, v in self.timing.items()},
            "n_evaluations": int(self.n_evaluations),
        }

    def summary(self) -> str:
        """A readable text table of the certificate."""
        lines = []
        add = lines.append
        ver = "verified" if self.verified else "NOT verified"
        add(f"Attractive-ellipsoid certificate (OP-Load), n = {self.n} agents")
        add(f"  status       {self.status}" + (f" ({ver})" if self.status == "optimal" else ""))
        if self.message:
            add(f"  message      {self.message}")
        add(f"  method       {self.method}" + (f" / {self.form}" if self.form else "")
            + (f" [{self.solver}]" if self.solver else ""))
        sm = self.slowest
        add(f"  slowest mode {sm.eigenvalue_text()} 1/s in {sm.label()}")
        if self.status != "optimal":
            return "\n".join(lines)
        add(f"  alpha        {self.alpha:.6g} 1/s   (feasible 0 < alpha < {self.alpha_max:.6g})")
        add(f"  eps          {self.eps:.6g}")
        add(f"  beta         {self.beta:.6g}   (eps * sum c = {self.eps:g} * {self.disturbance.total:.6g})")
        add(f"  size         {self.size:.6g}   (tr(beta/alpha P^-1))")
        add(f"  ellipsoid    chi' P chi <= beta/alpha = {self.radius2:.6g}")
        if self.verification is not None:
            r = ", ".join(f"{k} {v:.2g}" for k, v in self.verification.residuals.items())
            add(f"  verification {self.verification.mode}: {r}")
        if self.bounds is not None:
            add("")
            add("  worst-case error on the ellipsoid         x            y            z")
            names = (("int x", "m s"), ("x", "m"), ("dx", "m/s"))

            def row(label, vals):
                add(f"  {label:<38s}" + "".join(f"{v:13.5g}" for v in vals))

            for k, (nm, u) in enumerate(names):
                row(f"load  |{nm}_e| ({u})", self.bounds.load[k])
            if self.n <= DENSE_P_MAX_N:
                for i in range(self.n):
                    for k, (nm, u) in enumerate(names):
                        row(f"agent {i + 1} |{nm}_e{i + 1}| ({u})", self.bounds.agents[i, k])
            else:
                worst = self.bounds.agents.max(axis=0)
                for k, (nm, u) in enumerate(names):
                    row(f"agents, max |{nm}_ei| ({u})", worst[k])
        if self.timing:
            add("")
            add("  time (s)     " + ", ".join(f"{k} {v:.4g}" for k, v in self.timing.items()))
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()
