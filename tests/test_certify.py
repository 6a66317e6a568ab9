"""Attractive-ellipsoid certificates (`OP-Load`): fast path, SDP, reductions, verification, input errors."""

from __future__ import annotations

import dataclasses
import json
import os
import sys

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.optimize import minimize_scalar

from slung import certify as C
from slung.certify import _lyapunov, _sdp
from slung.certify._matrices import companion

os.environ.setdefault("MPLBACKEND", "Agg")

M_L = 0.225
KL = (9.0 * np.ones(3), 3.5 * np.ones(3), 0.2 * np.ones(3))
KU = (40.0 * np.array([1, 1, 1.5]), 10.0 * np.array([1, 1, 1.2]), 2.0 * np.array([1, 1, 2]))

#: Agreement required between the fast path and the SDP path on the optimal size.
SDP_RTOL = 1e-4


def paper(n=3, c=1.0, **kw):
    return C.certify(M_L, KL, [0.5] * n, [1.0] * n, KU, c, c, c, **kw)


def hetero(n, seed=0):
    """A team within +-20 % of the paper's numbers, and per-agent bounds."""
    rng = np.random.default_rng(seed)
    f = lambda *s: rng.uniform(0.8, 1.2, s)  # noqa: E731
    kU = tuple(k * f(n, 3) for k in KU)
    return dict(m_L=M_L, kL=KL, m=0.5 * f(n), L=f(n), kU=kU), (f(n), f(n), f(n))


def dense_lyap(team, alpha):
    """Q*(alpha) from the full dense matrices of `model:errorfullstate` (no reduction)."""
    A, B = C.matrices(team.m_L, (team.kpL, team.kdL, team.kiL), team.m, team.L, (team.kp, team.kd, team.ki))
    N = A.shape[0]
    return sla.solve_continuous_lyapunov(A + 0.5 * alpha * np.eye(N), -B @ B.T)


# ----------------------------------------------------------------------------- matrices
def test_matrices_are_the_printed_closed_loop():
    n = 2
    A, B = C.matrices(M_L, KL, [0.5, 0.4], [1.0, 0.8], KU)
    assert A.shape == (27, 27) and B.shape == (27, 18)
    rng = np.random.default_rng(1)
    chi, zeta = rng.normal(size=27), rng.normal(size=18)
    d = (A @ chi + B @ zeta).reshape(n + 1, 3, 3)  # block, kind, axis
    x = chi.reshape(n + 1, 3, 3)
    z = zeta.reshape(n, 3, 3)  # agent, (zeta_Li, zeta_i, ddalpha_id), axis
    kp, kd, ki = KL
    nuL = -(kp * x[0, 1] + kd * x[0, 2] + ki * x[0, 0])
    np.testing.assert_allclose(d[0, 0], x[0, 1])
    np.testing.assert_allclose(d[0, 1], x[0, 2])
    np.testing.assert_allclose(d[0, 2], (z[:, 0].sum(0) + nuL) / M_L)  # ddx_e = (sum zeta_Li + nu_L)/m_L
    for i, (mi, Li) in enumerate(((0.5, 1.0), (0.4, 0.8))):
        kp, kd, ki = KU
        nu = -(kp * x[i + 1, 1] + kd * x[i + 1, 2] + ki * x[i + 1, 0])
        np.testing.assert_allclose(d[i + 1, 2], (nu + z[i, 1] + z[i, 0]) / mi + Li * z[i, 2])


# ------------------------------------------------------------------------- fast path
def test_paper_certificate():
    cert = paper()
    assert cert.status == "optimal" and cert.verified and cert.method == "lyapunov"
    assert cert.P.shape == (36, 36) and np.allclose(cert.P, cert.P.T)
    # slowest mode: the load's integral mode, root of s^3 + 15.56 s^2 + 40 s + 0.889
    assert cert.slowest.block == "load"
    root = np.roots([1, 3.5 / M_L, 9 / M_L, 0.2 / M_L]).real.max()
    assert cert.alpha_max == pytest.approx(-2 * root, rel=1e-12)
    assert 0 < cert.alpha < cert.alpha_max
    assert cert.eps == 1.0 and cert.beta == pytest.approx(9.0)
    # the optimum of the full, unreduced problem (dense Lyapunov + 1-D search) is the same
    team = cert.team
    J = lambda a: 9.0 / a * np.trace(dense_lyap(team, a))  # noqa: E731
    res = minimize_scalar(J, bounds=(1e-4 * cert.alpha_max, 0.999 * cert.alpha_max), method="bounded",
                          options={"xatol": 1e-12})
    assert cert.size == pytest.approx(res.fun, rel=1e-9)
    assert cert.alpha == pytest.approx(res.x, rel=1e-4)
    # the optimum is stationary: nearby alpha are worse
    for a in (0.99 * cert.alpha, 1.01 * cert.alpha):
        assert paper(alpha_range=(a, a)).size > cert.size


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_reductions_equal_dense_problem(n):
    """Axis separation, arrow blocks and the closed-form trace equal the full dense Lyapunov problem."""
    data, (c1, c2, c3) = hetero(n, seed=n)
    team = C.make_team(**data)
    amax = C.certify(**data, c1=c1, c2=c2, c3=c3).alpha_max
    obj = _lyapunov.Objective(team, 1.0)
    for frac in (0.1, 0.5, 0.9):
        a = frac * amax
        Qd = dense_lyap(team, a)
        Qa = _lyapunov.arrow_solution(team, a)
        np.testing.assert_allclose(Qa.dense_Q(), Qd, rtol=0, atol=1e-10 * np.abs(Qd).max())
        assert obj.trace_q(a) == pytest.approx(np.trace(Qd), rel=1e-10)
        # arrow structure of the dense solution: no agent-agent coupling, no axis coupling
        blocks = Qd.reshape(n + 1, 3, 3, n + 1, 3, 3)
        for i in range(1, n + 1):
            for j in range(1, n + 1):
                if i != j:
                    assert np.abs(blocks[i, :, :, j]).max() < 1e-12 * np.abs(Qd).max()
        for ax in range(3):
            for bx in range(3):
                if ax != bx:
                    assert np.abs(blocks[:, :, ax, :, :, bx]).max() < 1e-12 * np.abs(Qd).max()


def test_closed_form_gramian():
    rng = np.random.default_rng(3)
    for _ in range(10):
        c = np.array([0.9, 40.0, 15.0]) * rng.uniform(0.5, 2, 3)
        F = companion(*c)
        s = 0.9 * -np.linalg.eigvals(F).real.max() * rng.uniform()
        E = np.zeros((3, 3))
        E[2, 2] = 1
        X = sla.solve_continuous_lyapunov(F + s * np.eye(3), -E)
        np.testing.assert_allclose(_lyapunov.gramian_diag(c, s), np.diag(X), rtol=1e-10)
        assert _lyapunov.gramian_trace(c, s) == pytest.approx(np.trace(X), rel=1e-10)
    assert np.isinf(_lyapunov.gramian_trace(np.array([0.9, 40.0, 15.0]), 1.0))  # shifted past the slowest mode


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_identical_agents_closed_form_equals_dense(n):
    cert = paper(n)
    assert cert.team.types.T == 1 and cert.Q.T == 1
    Qd = dense_lyap(cert.team, cert.alpha)
    np.testing.assert_allclose(cert.Q.dense_Q(), Qd, rtol=0, atol=1e-10 * np.abs(Qd).max())
    assert cert.size == pytest.approx(3 * n / cert.alpha * np.trace(Qd), rel=1e-10)


def test_agent_types_grouping():
    """Agents with equal data share blocks; the result equals the dense problem."""
    m = [0.5, 0.6, 0.5, 0.6, 0.5]
    cert = C.certify(M_L, KL, m, [1.0] * 5, KU, 1.0, 1.0, 1.0)
    assert cert.team.types.T == 2 and list(cert.team.types.count) == [3, 2]
    Qd = dense_lyap(cert.team, cert.alpha)
    np.testing.assert_allclose(cert.Q.dense_Q(), Qd, rtol=0, atol=1e-10 * np.abs(Qd).max())


def test_size_scales_linearly_with_bounds():
    data, (c1, c2, c3) = hetero(3)
    base = C.certify(**data, c1=c1, c2=c2, c3=c3)
    for k in (0.01, 3.0, 1e4):
        sc = C.certify(**data, c1=k * c1, c2=k * c2, c3=k * c3)
        assert sc.size == pytest.approx(k * base.size, rel=1e-9)
        assert sc.alpha == pytest.approx(base.alpha, rel=1e-6)
        np.testing.assert_allclose(sc.bounds.load, np.sqrt(k) * base.bounds.load, rtol=1e-6)
    zero = C.certify(**data, c1=0.0, c2=0.0, c3=0.0)
    assert zero.status == "optimal" and zero.size == 0 and np.all(zero.bounds.load == 0) and zero.verified


def test_size_in_n_for_identical_agents():
    """size(n) = n^2 size(1): both beta = eps n c and tr P^-1 (load block ~ n) grow with n,
    so size/n is linear in n; alpha* does not depend on n."""
    ns = np.array([1, 2, 3, 4, 7, 50, 1000, 10**6])
    certs = [C.certify(M_L, KL, 0.5, 1.0, KU, 1.0, 1.0, 1.0, n=int(n)) for n in ns]
    s = np.array([c.size for c in certs])
    np.testing.assert_allclose(s / ns**2, s[0], rtol=1e-9)
    slope, icpt = np.polyfit(ns[:5], s[:5] / ns[:5], 1)
    assert slope == pytest.approx(s[0], rel=1e-9) and abs(icpt) < 1e-6 * s[0]
    np.testing.assert_allclose([c.alpha for c in certs], certs[0].alpha, rtol=1e-6)
    # the load bound grows as n, the agent bounds as sqrt(n)
    np.testing.assert_allclose(certs[-1].bounds.load, 1e6 * certs[0].bounds.load, rtol=1e-6)
    np.testing.assert_allclose(certs[-1].bounds.agents[5], 1e3 * certs[0].bounds.agents[0], rtol=1e-6)
    # and the dense unreduced problem agrees for small n
    for c in certs[:4]:
        assert c.size == pytest.approx(3 * c.n / c.alpha * np.trace(dense_lyap(c.team, c.alpha)), rel=1e-9)


def test_large_heterogeneous_team_structured():
    data, (c1, c2, c3) = hetero(16, seed=7)
    cert = C.certify(**data, c1=c1, c2=c2, c3=c3)
    assert cert.ok and isinstance(cert.P, C.ArrowQ) and cert.verification.mode == "structured"
    Qd = dense_lyap(cert.team, cert.alpha)
    Pd = np.linalg.inv(Qd)
    rng = np.random.default_rng(0)
    chi = rng.normal(size=(4, Qd.shape[0]))
    np.testing.assert_allclose(cert.P.solve(chi), np.linalg.solve(Qd, chi.T).T, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(cert.quad(chi), np.einsum("ti,ij,tj->t", chi, Pd, chi), rtol=1e-8)
    np.testing.assert_allclose(cert.P.dense_P(), Pd, rtol=1e-7, atol=1e-9 * np.abs(Pd).max())


# ------------------------------------------------------------------------------- SDP
@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_sdp_paper_lmi_matches_fast_path(n):
    """The paper's W_L <= 0 in (P, eps), solved by an SDP, has the fast path's optimal size.

    The SDP value at the fast path's alpha* equals the fast path's size, and is larger at
    alpha* (1 +- 3 %); the SDP value function of alpha is the log-convex J(alpha), so alpha*
    is its minimiser too. (The full SDP search over alpha is tested below for n = 2.)
    """
    data, (c1, c2, c3) = hetero(n, seed=10 + n)
    fast = C.certify(**data, c1=c1, c2=c2, c3=c3)
    a = fast.alpha
    sdp = {}
    for k in (0.97, 1.0, 1.03):
        sdp[k] = C.certify(**data, c1=c1, c2=c2, c3=c3, method="sdp", form="paper", alpha_range=(k * a, k * a))
        assert sdp[k].status == "optimal" and sdp[k].verified, sdp[k].summary()
    best = sdp[1.0]
    assert best.method == "sdp" and best.form == "paper" and best.P.shape == (9 * (n + 1),) * 2
    assert abs(best.size - fast.size) <= SDP_RTOL * fast.size
    assert sdp[0.97].size > best.size and sdp[1.03].size > best.size
    for k in (0.97, 1.03):  # and equals J off the optimum too
        J = C.certify(**data, c1=c1, c2=c2, c3=c3, alpha_range=(k * a, k * a)).size
        assert abs(sdp[k].size - J) <= SDP_RTOL * J


@pytest.mark.slow
@pytest.mark.parametrize("identical", [False, True])
def test_sdp_paper_lmi_full_alpha_search(identical):
    if identical:
        data, (c1, c2, c3) = dict(m_L=M_L, kL=KL, m=[0.5] * 2, L=[1.0] * 2, kU=KU), (1.0, 1.0, 1.0)
    else:
        data, (c1, c2, c3) = hetero(2, seed=5)
    fast = C.certify(**data, c1=c1, c2=c2, c3=c3)
    sdp = C.certify(**data, c1=c1, c2=c2, c3=c3, method="sdp")
    assert sdp.form == "paper" and sdp.ok and sdp.n_evaluations > 3
    assert abs(sdp.size - fast.size) <= SDP_RTOL * fast.size
    assert sdp.alpha == pytest.approx(fast.alpha, rel=2e-2)


def test_sdp_dense_unreduced_lmi_matches_fast_path():
    """n = 1 with the full 18 x 18 P and the full 27 x 27 W_L, no reduction at all."""
    fast = paper(1)
    sdp = paper(1, method="sdp", form="dense", alpha_range=(fast.alpha, fast.alpha))
    assert sdp.status == "optimal" and sdp.verified
    assert abs(sdp.size - fast.size) <= SDP_RTOL * fast.size


@pytest.mark.parametrize("n", [1, 2, 3, 4, 12])
def test_sdp_arrow_form_matches_fast_path(n):
    data, (c1, c2, c3) = hetero(n, seed=20 + n)
    fast = C.certify(**data, c1=c1, c2=c2, c3=c3)
    sdp = C.certify(**data, c1=c1, c2=c2, c3=c3, method="sdp", form="arrow")
    assert sdp.status == "optimal" and sdp.verified, sdp.summary()
    assert abs(sdp.size - fast.size) <= SDP_RTOL * fast.size
    assert (sdp.verification.mode == "dense") == (n <= 10)


def test_sdp_identical_agents_share_cones():
    fast = paper(200)
    sdp = paper(200, method="sdp")
    assert sdp.form == "arrow" and sdp.Q.T == 1 and sdp.ok
    assert abs(sdp.size - fast.size) <= SDP_RTOL * fast.size


def test_sdp_reports_infeasible_beyond_alpha_max():
    cp = pytest.importorskip("cvxpy")
    team = paper(2).team
    amax = paper(2).alpha_max
    # the Q-form is strongly infeasible beyond alpha_max (a dual certificate exists)
    prob = _sdp._ArrowForm(cp, team)
    assert prob.solve(cp, 0.5 * amax, ["CLARABEL"])[0] == "optimal"
    st, _, detail = prob.solve(cp, 1.2 * amax, ["CLARABEL"])
    assert st == "infeasible", detail
    # the P-form is only weakly infeasible there (P > 0 is needed, P >= 0 would do):
    # the solver may fail instead of proving infeasibility; it never reports "optimal"
    prob = _sdp._PaperForm(cp, team, dense=False)
    assert prob.solve(cp, 0.5 * amax, ["CLARABEL"])[0] == "optimal"
    assert prob.solve(cp, 1.2 * amax, ["CLARABEL"])[0] in ("infeasible", "solver_error", "inaccurate")


def test_sdp_unconfirmed_solution_is_not_returned(monkeypatch):
    monkeypatch.setattr(_sdp._Problem, "solve", lambda self, cp, a, s, **kw: ("inaccurate", "CLARABEL", "mock"))
    cert = paper(2, method="sdp")
    assert cert.status == "inaccurate" and cert.P is None and not cert.verified
    assert "mock" in cert.message
    monkeypatch.setattr(_sdp._Problem, "solve", lambda self, cp, a, s, **kw: ("solver_error", "SCS", "boom"))
    assert paper(2, method="sdp").status == "solver_error"


def test_sdp_without_cvxpy(monkeypatch):
    monkeypatch.setitem(sys.modules, "cvxpy", None)
    with pytest.raises(ImportError, match="cvxpy is not installed"):
        paper(2, method="sdp")
    assert paper(2).ok  # the fast path needs no cvxpy


def test_sdp_unknown_or_missing_solver():
    pytest.importorskip("cvxpy")
    with pytest.raises(C.CertifyError, match="solver"):
        paper(2, method="sdp", solver="NOPE")


# ----------------------------------------------------------------------- verification
def test_verification_dense_and_tampering():
    cert = paper()
    v = C.verify(cert)
    assert v.passed and v.mode == "dense" and v.residuals["W_L_max_eig_rel"] <= v.tol
    P = cert.P.copy()
    assert P[3, 6] != 0  # load x_e, dx_e along x
    P[3, 6] += 1e-3 * abs(P[3, 6])
    P[6, 3] = P[3, 6]
    bad = C.verify(dataclasses.replace(cert, P=P))
    assert not bad.passed and any("W_L" in f for f in bad.failures)
    assert not C.verify(dataclasses.replace(cert, P=0.5 * cert.P)).passed  # size no longer matches
    assert not C.verify(dataclasses.replace(cert, size=0.9 * cert.size)).passed
    assert not C.verify(dataclasses.replace(cert, alpha=1.01 * cert.alpha)).passed
    P = cert.P.copy()
    P[0, 1] += 1.0
    assert any("symmetric" in f for f in C.verify(dataclasses.replace(cert, P=P)).failures)
    assert not C.verify(dataclasses.replace(cert, P=-cert.P)).passed


def test_verification_structured_and_tampering():
    data, (c1, c2, c3) = hetero(30, seed=4)
    cert = C.certify(**data, c1=c1, c2=c2, c3=c3)
    assert cert.ok and cert.verification.mode == "structured"
    Q = cert.P
    Q0 = Q.Q0.copy()
    Q0[1, 5, 2, 1] *= 1.001
    assert not C.verify(dataclasses.replace(cert, P=dataclasses.replace(Q, Q0=Q0))).passed
    Qd = Q.Qd.copy()
    Qd[0, 3] *= 0.999
    assert not C.verify(dataclasses.replace(cert, P=dataclasses.replace(Q, Qd=Qd))).passed
    assert not C.verify(dataclasses.replace(cert, alpha=1.001 * cert.alpha)).passed
    # blocks shared by agents whose data differ are rejected
    shared = dataclasses.replace(Q, Q0=Q.Q0[:, :1], Qd=Q.Qd[:, :1], count=np.array([30]), index=None)
    assert not C.verify(dataclasses.replace(cert, P=shared)).passed
    big = C.certify(M_L, KL, 0.5, 1.0, KU, 1.0, 1.0, 1.0, n=10**5)
    assert big.ok and big.verification.mode == "structured"


# ----------------------------------------------------------------------- bad input
def test_unstable_gains_name_the_block():
    kd = np.tile(KU[1], (3, 1))
    kd[1, 2] = -1.0
    cert = C.certify(M_L, KL, [0.5] * 3, [1.0] * 3, (KU[0], kd, KU[2]), 1.0, 1.0, 1.0)
    assert cert.status == "unstable" and "agent 2, axis z" in cert.message
    assert cert.P is None and not cert.verified and "unstable" in cert.summary()
    ki = KL[2].copy()
    ki[0] = 0.0  # an integrator with no integral gain: marginal, not Hurwitz
    cert = C.certify(M_L, (KL[0], KL[1], ki), [0.5] * 3, [1.0] * 3, KU, 1.0, 1.0, 1.0)
    assert cert.status == "unstable" and "load, axis x" in cert.message
    json.dumps(cert.to_json_dict())


@pytest.mark.parametrize("bounds, field", [
    ((-1.0, 1.0, 1.0), "c1"),
    ((1.0, np.nan, 1.0), "c2"),
    ((1.0, 1.0, [1.0, -2.0, 1.0]), r"c3\[1\]"),
    ((1.0, 1.0, [1.0, 1.0]), "c3"),
    ((1.0, np.inf, 1.0), "c2"),
])
def test_bad_bounds_raise(bounds, field):
    with pytest.raises(C.CertifyError, match=field):
        C.certify(M_L, KL, [0.5] * 3, [1.0] * 3, KU, *bounds)


def test_bad_team_data_raise():
    cases = [
        (dict(m_L=-0.2), "m_L"),
        (dict(m=[0.5, np.nan, 0.5]), r"m\[1\]"),
        (dict(L=[1.0, 0.0, 1.0]), r"L\[1\]"),
        (dict(kU=(KU[0], np.full((3, 3), np.nan), KU[2])), "kU.kd"),
        (dict(kL=(KL[0], KL[1])), "kL"),
        (dict(m=[0.5] * 4), "L"),
    ]
    base = dict(m_L=M_L, kL=KL, m=[0.5] * 3, L=[1.0] * 3, kU=KU)
    for change, field in cases:
        with pytest.raises(C.CertifyError, match=field):
            C.certify(**{**base, **change}, c1=1.0, c2=1.0, c3=1.0)
    with pytest.raises(C.CertifyError, match="method"):
        paper(method="newton")


def test_alpha_range():
    cert = paper()
    amax = cert.alpha_max
    with pytest.raises(C.CertifyError, match="alpha_range"):
        paper(alpha_range=(1.1 * amax, 2 * amax))
    with pytest.raises(C.CertifyError, match="alpha_range"):
        paper(alpha_range=(0.5, 0.1))
    with pytest.raises(C.CertifyError, match="alpha_range"):
        paper(alpha_range=(amax, amax))
    fixed = paper(alpha_range=(0.5 * amax, 0.5 * amax))
    assert fixed.alpha == 0.5 * amax and fixed.ok and fixed.size > cert.size
    part = paper(alpha_range=(0.1 * amax, 0.3 * amax))  # optimum (about 0.67 alpha_max) outside: ends at hi
    assert part.alpha == pytest.approx(0.3 * amax, rel=1e-6) and part.ok


# ------------------------------------------------------------------------ outputs
def test_json_and_summary():
    cert = paper()
    d = cert.to_json_dict()
    for k in ("status", "alpha", "eps", "beta", "size", "P", "bounds", "slowest_mode", "verified"):
        assert k in d
    assert len(d["P"]) == 36 and len(d["P"][0]) == 36
    assert d["bounds"]["load"]["position"] == pytest.approx(list(cert.bounds.load_position))
    assert len(d["bounds"]["agents"]["velocity"]) == 3
    json.dumps(d)
    s = cert.summary()
    assert "alpha" in s and "load  |x_e| (m)" in s and "agent 3" in s
    big = paper(20)
    d = big.to_json_dict()
    assert d["P"]["form"] == "arrow" and d["bounds"]["agents"]["identical"] is True
    assert np.array(d["P"]["Q0"]).shape == (3, 1, 3, 3)
    json.dumps(d)
    assert "agents, max" in big.summary()


@pytest.mark.slow
def test_bounds_are_worst_case_on_the_ellipsoid():
    cert = paper()
    P, r2 = cert.P, cert.radius2
    Pinv = np.linalg.inv(P)
    for j in (3, 4, 5, 13, 14):  # load x_e, dx_e; agent 1 position
        v = Pinv[:, j] / np.sqrt(Pinv[j, j]) * np.sqrt(r2)  # the maximiser of chi_j on the ellipsoid
        assert v @ P @ v == pytest.approx(r2, rel=1e-9)
        b, k, a = j // 9, (j % 9) // 3, j % 3
        val = cert.bounds.load[k, a] if b == 0 else cert.bounds.agents[b - 1, k, a]
        assert v[j] == pytest.approx(val, rel=1e-9)


def _simulate(cert, chi0, T=300.0, dt=0.05, seed=0):
    """Exact ZOH discretisation of d chi/dt = A~ chi + B~ zeta with |zeta| within the bounds."""
    A, B = C.matrices(cert.team.m_L, (cert.team.kpL, cert.team.kdL, cert.team.kiL), cert.team.m, cert.team.L,
                      (cert.team.kp, cert.team.kd, cert.team.ki))
    N, k = B.shape
    M = sla.expm(np.block([[A, B], [np.zeros((k, N + k))]]) * dt)
    Phi, Gam = M[:N, :N], M[:N, N:]
    rng = np.random.default_rng(seed)
    steps = int(T / dt)
    t = np.arange(steps + 1) * dt
    w = rng.uniform(0.2, 2.0, k)
    ph = rng.uniform(0, 2 * np.pi, k)
    c = np.concatenate([[cert.disturbance.c3[i], cert.disturbance.c1[i], cert.disturbance.c2[i]]
                        for i in range(cert.n)])
    chi = np.empty((steps + 1, N))
    chi[0] = chi0
    for s in range(steps):
        z = np.sin(w * t[s] + ph).reshape(-1, 3)
        z = z / np.linalg.norm(z, axis=1, keepdims=True) * np.sqrt(c)[:, None]  # |zeta_j|^2 = c_j
        chi[s + 1] = Phi @ chi[s] + Gam @ z.ravel()
    return t, chi


def test_trajectory_enters_and_stays_inside():
    cert = paper(c=0.5)
    N = 36
    chi0 = np.zeros(N)
    chi0[3:6] = 3 * cert.bounds.load_position  # start well outside
    t, chi = _simulate(cert, chi0)
    res = C.inside(cert, chi, t)
    assert res.ratio[0] > 1 and res.t_enter is not None and res.stays_inside
    # V = chi'P chi obeys dV/dt <= -alpha V + beta: it never exceeds the comparison solution
    V, r2 = res.ratio * cert.radius2, cert.radius2
    bound = r2 + (V[0] - r2) * np.exp(-cert.alpha * t)
    assert np.all(V <= bound * (1 + 1e-6))
    # the ratio and the entry time, computed here from P alone (independent of cert.quad)
    P = np.asarray(cert.P)
    direct = np.einsum("ti,ij,tj->t", chi, P, chi) / cert.radius2
    np.testing.assert_allclose(res.ratio, direct, rtol=1e-10, atol=1e-14)
    k = int(np.argmax(direct <= 1 + 1e-9))
    assert direct[0] > 1 and res.t_enter == t[k] and np.all(direct[k:] <= 1 + 1e-9)
    never = C.inside(cert, np.tile(chi0, (5, 1)))
    assert never.t_enter is None and not never.stays_inside


def test_plot(tmp_path):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    cert = paper(c=0.5)
    chi0 = np.zeros(36)
    chi0[3:6] = 2 * cert.bounds.load_position
    t, chi = _simulate(cert, chi0, T=60.0, dt=0.1)
    fig = cert.plot(chi)
    assert len(fig.axes) == 6
    fig.savefig(tmp_path / "ellipsoid.png")
    assert (tmp_path / "ellipsoid.png").stat().st_size > 1000
    import matplotlib.pyplot as plt

    fig2, axs = plt.subplots(2, 3)
    assert C.plot(paper(20), ax=axs, agent=7) is fig2
    plt.close("all")


# ------------------------------------------------------------------- scenario adapter
def test_certify_scenario_matches_numeric():
    from slung import scenarios

    sc = scenarios.get("paper") if hasattr(scenarios, "get") else scenarios.paper()
    team = C.team_from_scenario(sc)
    assert team.n == 3 and team.m_L == M_L
    np.testing.assert_allclose(team.kp, np.tile(KU[0], (3, 1)))
    a = C.certify_scenario(sc, bounds=(1.0, 1.0, 1.0))
    b = paper()
    assert a.ok and a.size == pytest.approx(b.size, rel=1e-12) and a.alpha == pytest.approx(b.alpha, rel=1e-12)
    with pytest.raises(C.CertifyError, match="bounds"):
        C.certify_scenario(sc, bounds=1.0)
