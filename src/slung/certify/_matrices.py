"""The matrices of the closed-loop error dynamics `model:errorfullstate`, and their blocks.

State and disturbance ordering (the paper's):

    chi  = [int x_e, x_e, dx_e, int x_e1, x_e1, dx_e1, ..., int x_en, x_en, dx_en]  in R^{9(n+1)}
    zeta = [zeta_L1, zeta_1, ddalpha_1d, ..., zeta_Ln, zeta_n, ddalpha_nd]          in R^{9n}

so component ``axis`` (0, 1, 2 = x, y, z) of quantity ``kind`` (0 = integral, 1 = position
error, 2 = velocity error) of block ``b`` (0 = load, i = agent i) is chi[9 b + 3 kind + axis],
and component ``axis`` of disturbance ``j`` (0 = zeta_Li, 1 = zeta_i, 2 = ddalpha_id) of agent
i (1-based) is zeta[9 (i - 1) + 3 j + axis].

With A = [[0, I, 0], [0, 0, I], [0, 0, 0]], B = [0; 0; I] and K = [[0, 0, 0], [0, 0, 0],
[-k_i, -k_p, -k_d]] (diagonal 3x3 gain blocks),

    A~ = blockdiag(A + K_L/m_L, A + K_1/m_1, ..., A + K_n/m_n),

and B~ has (1/m_L) B in the load block row under every zeta_Li, and (1/m_i) B, (1/m_i) B,
L_i B in agent i's block row under zeta_Li, zeta_i, ddalpha_id. This is the closed loop
ddx_e = (sum_i zeta_Li + nu_L)/m_L, ddx_ei = (nu_i + zeta_i + zeta_Li)/m_i + L_i ddalpha_id.

Per axis a (gains are diagonal), block b is the 3x3 companion matrix

    A_b = [[0, 1, 0], [0, 0, 1], [-c0, -c1, -c2]],   (c0, c1, c2) = (k_i, k_p, k_d)[axis a] / m_b,

and B~ B~' restricted to axis a is the "arrow" matrix with e3 e3' blocks weighted by
    load-load  n / m_L^2,   load-agent i  1 / (m_L m_i),   agent i-agent i  2 / m_i^2 + L_i^2,
and zero between distinct agents.
"""

from __future__ import annotations

import numpy as np

from ._errors import CertifyError
from ._team import TeamModel, make_team

#: Largest team for which dense 9(n+1) x 9(n+1) matrices are built.
DENSE_LIMIT = 500


def chi_index(block, kind, axis):
    """Index in chi of component ``axis`` of ``kind`` (0 int, 1 pos, 2 vel) of ``block`` (0 load)."""
    return 9 * np.asarray(block) + 3 * np.asarray(kind) + np.asarray(axis)


def zeta_index(agent, comp, axis):
    """Index in zeta of ``axis`` of ``comp`` (0 zeta_Li, 1 zeta_i, 2 ddalpha_id) of ``agent`` (0-based)."""
    return 9 * np.asarray(agent) + 3 * np.asarray(comp) + np.asarray(axis)


def companion(c0, c1, c2) -> np.ndarray:
    """Batched companion matrices [[0,1,0],[0,0,1],[-c0,-c1,-c2]]; inputs broadcast, shape (..., 3, 3)."""
    c0, c1, c2 = np.broadcast_arrays(np.asarray(c0, float), np.asarray(c1, float), np.asarray(c2, float))
    F = np.zeros(c0.shape + (3, 3))
    F[..., 0, 1] = 1.0
    F[..., 1, 2] = 1.0
    F[..., 2, 0] = -c0
    F[..., 2, 1] = -c1
    F[..., 2, 2] = -c2
    return F


def load_coefficients(team: TeamModel) -> np.ndarray:
    """(c0, c1, c2) of the load block per axis, shape (3 axes, 3): (k_iL, k_pL, k_dL) / m_L, 1/s^3, 1/s^2, 1/s."""
    return np.stack([team.kiL, team.kpL, team.kdL], axis=-1) / team.m_L


def type_coefficients(team: TeamModel) -> np.ndarray:
    """(c0, c1, c2) of each agent type per axis, shape (T, 3 axes, 3)."""
    t = team.types
    return np.stack([t.ki, t.kp, t.kd], axis=-1) / t.m[:, None, None]


def arrow_weights(team: TeamModel) -> tuple[float, np.ndarray, np.ndarray]:
    """Weights of the e3 e3' blocks of B~ B~' (the same on every axis).

    Returns ``(n / m_L^2, 1 / (m_L m_t), 2 / m_t^2 + L_t^2)``: load-load (float), load-agent
    and agent-agent (each shape (T,), per agent type).
    """
    t = team.types
    return team.n / team.m_L**2, 1.0 / (team.m_L * t.m), 2.0 / t.m**2 + t.L**2


def team_matrices(team: TeamModel) -> tuple[np.ndarray, np.ndarray]:
    """Dense A~ (9(n+1), 9(n+1)) and B~ (9(n+1), 9n) of `model:errorfullstate`, built as printed."""
    n = team.n
    if n > DENSE_LIMIT:
        raise CertifyError(f"n: dense A~, B~ are built for n <= {DENSE_LIMIT} (got {n}); use the structured form")
    I3, Z3 = np.eye(3), np.zeros((3, 3))
    A = np.block([[Z3, I3, Z3], [Z3, Z3, I3], [Z3, Z3, Z3]])
    B = np.vstack([Z3, Z3, I3])

    def K(kp, kd, ki):
        return np.block([[Z3, Z3, Z3], [Z3, Z3, Z3], [-np.diag(ki), -np.diag(kp), -np.diag(kd)]])

    N = 9 * (n + 1)
    At = np.zeros((N, N))
    Bt = np.zeros((N, 9 * n))
    At[0:9, 0:9] = A + K(team.kpL, team.kdL, team.kiL) / team.m_L
    for i in range(n):
        r = 9 * (i + 1)
        At[r:r + 9, r:r + 9] = A + K(team.kp[i], team.kd[i], team.ki[i]) / team.m[i]
        c = 9 * i
        Bt[0:9, c:c + 3] = B / team.m_L
        Bt[r:r + 9, c:c + 3] = B / team.m[i]
        Bt[r:r + 9, c + 3:c + 6] = B / team.m[i]
        Bt[r:r + 9, c + 6:c + 9] = team.L[i] * B
    return At, Bt


def axis_matrices(team: TeamModel, axis: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A~ and B~ restricted to one axis: rows/columns of chi and zeta for that axis.

    Returns ``(A_a, B_a, chi_idx, zeta_idx)`` with A_a (3(n+1), 3(n+1)), B_a (3(n+1), 3n),
    and the index arrays into chi and zeta. Since the gains are diagonal, A~ and B~ have no
    entries coupling different axes, so (after a permutation) A~ = blockdiag(A_x, A_y, A_z)
    and B~ = blockdiag(B_x, B_y, B_z) exactly.
    """
    At, Bt = team_matrices(team)
    n = team.n
    ci = chi_index(np.repeat(np.arange(n + 1), 3), np.tile(np.arange(3), n + 1), axis)
    zi = zeta_index(np.repeat(np.arange(n), 3), np.tile(np.arange(3), n), axis)
    return At[np.ix_(ci, ci)], Bt[np.ix_(ci, zi)], ci, zi


def matrices(m_L, kL, m, L, kU, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The matrices A~ and B~ of `model:errorfullstate`, dense and in the paper's order.

    Parameters
    ----------
    m_L : float
        Load mass, kg.
    kL : (kpL, kdL, kiL)
        Load gains, each shape (3,).
    m, L : array_like, shape (n,)
        Agent masses (kg) and cable lengths (m).
    kU : (kp, kd, ki)
        Agent gains, each shape (3,) or (n, 3).
    n : int, optional
        Number of agents when ``m`` and ``L`` are scalars.

    Returns
    -------
    A_tilde : ndarray, shape (9(n+1), 9(n+1))
    B_tilde : ndarray, shape (9(n+1), 9n)
    """
    return team_matrices(make_team(m_L, kL, m, L, kU, n=n))
