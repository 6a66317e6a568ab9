r"""The structured form of a certificate: Q = eps P^-1 as an "arrow", per axis.

For diagonal gains the optimal Q = eps P^-1 of `OP-Load` has, per axis a and in the
block order (load, agent 1, ..., agent n), the arrow pattern

    Q_a = [[Q00,   Q01,  Q02, ..., Q0n],
           [Q01',  Q11,  0,   ..., 0  ],
           [Q02',  0,    Q22, ..., 0  ],
           ...
           [Q0n',  0,    0,   ..., Qnn]]      (3x3 blocks, rows/cols = integral, position, velocity)

and no coupling between axes (:mod:`slung.certify._lyapunov`, reductions a and b). Storage is
O(#distinct agents): agents with identical data share their blocks.

The matrix P of the ellipsoid chi' P chi <= beta/alpha is dense (every agent couples to
every other through the load) but is "block diagonal plus rank 3" per axis. With the Schur
complement S = Q00 - sum_i Q0i Qii^-1 Q0i' (3x3, positive definite when Q is),

    P00 = eps S^-1
    P0i = -eps S^-1 Q0i Qii^-1
    Pii = eps (Qii^-1 + Qii^-1 Q0i' S^-1 Q0i Qii^-1)
    Pij = eps Qii^-1 Q0i' S^-1 Q0j Qjj^-1          (i != j),

i.e. P_a = eps (blockdiag(0, Q11^-1, ..., Qnn^-1) + U S^-1 U'), U = [I; -Q11^-1 Q01'; ...].
Quadratic forms chi' P chi and solves with P cost O(n) through this structure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._matrices import chi_index


def _sym(M):
    return 0.5 * (M + np.swapaxes(M, -1, -2))


@dataclass(frozen=True, eq=False)
class ArrowQ:
    """Q = eps P^-1 in arrow form.

    Attributes
    ----------
    eps : float
        The eps of `OP-Load`; P = eps Q^-1.
    n : int
        Number of agents.
    Q00 : ndarray, shape (3, 3, 3)
        Load block per axis: ``Q00[a]`` is the 3x3 block of (int x_e, x_e, dx_e) along axis a.
    Q0 : ndarray, shape (3, T, 3, 3)
        Load-agent blocks per axis and agent type (rows: load, columns: agent).
    Qd : ndarray, shape (3, T, 3, 3)
        Agent blocks per axis and agent type.
    count : ndarray, shape (T,)
        Agents per type.
    index : ndarray of int, shape (n,), or None
        Type of each agent; ``None`` when all agents are identical (T = 1).
    """

    eps: float
    n: int
    Q00: np.ndarray
    Q0: np.ndarray
    Qd: np.ndarray
    count: np.ndarray
    index: np.ndarray | None

    @property
    def T(self) -> int:
        """Number of distinct agent blocks."""
        return int(self.Q0.shape[1])

    def agent_type(self) -> np.ndarray:
        """Type of every agent, shape (n,)."""
        return np.zeros(self.n, dtype=int) if self.index is None else np.asarray(self.index)

    def agent_blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """(Q0i, Qii) for every agent, each shape (3, n, 3, 3) (materialised; O(n))."""
        k = self.agent_type()
        return self.Q0[:, k], self.Qd[:, k]

    # -------------------------------------------------------------- algebra
    def schur(self) -> np.ndarray:
        """S = Q00 - sum_i Q0i Qii^-1 Q0i' per axis, shape (3, 3, 3)."""
        Z = np.linalg.solve(self.Qd, np.swapaxes(self.Q0, -1, -2))  # Qii^-1 Q0i'
        corr = np.einsum("t,atij,atjk->aik", self.count.astype(float), self.Q0, Z)
        return _sym(self.Q00 - corr)

    def trace(self) -> float:
        """tr Q (all axes), in units of chi^2 per unit of the bound sum."""
        return float(np.trace(self.Q00, axis1=-2, axis2=-1).sum()
                     + (np.trace(self.Qd, axis1=-2, axis2=-1) * self.count).sum())

    def diagonal(self) -> tuple[np.ndarray, np.ndarray]:
        """diag(Q): load (3 kinds, 3 axes) and agent types (T, 3 kinds, 3 axes)."""
        dl = np.diagonal(self.Q00, axis1=-2, axis2=-1).T  # (kind, axis)
        dt = np.moveaxis(np.diagonal(self.Qd, axis1=-2, axis2=-1), 0, -1)  # (T, kind, axis)
        return dl, dt

    def _split(self, chi: np.ndarray):
        """chi (..., 9(n+1)) -> load (..., 3 axes, 3 kinds), agents (..., 3 axes, n, 3 kinds)."""
        x = np.asarray(chi, float).reshape(chi.shape[:-1] + (self.n + 1, 3, 3))  # block, kind, axis
        x = np.moveaxis(x, -1, -3)  # (..., axis, block, kind)
        return x[..., 0, :], x[..., 1:, :]

    def solve(self, chi: np.ndarray) -> np.ndarray:
        """Q^-1 chi for chi of shape (..., 9(n+1)) in the paper's order; O(n) per vector."""
        chi = np.asarray(chi, float)
        y0, yi = self._split(chi)
        Q0, Qd = self.agent_blocks()  # (3, n, 3, 3)
        zi = np.linalg.solve(Qd, yi[..., None])[..., 0]  # Qii^-1 y_i   (..., 3, n, 3)
        S = self.schur()
        r0 = y0 - np.einsum("anij,...anj->...ai", Q0, zi)
        x0 = np.linalg.solve(S, r0[..., None])[..., 0]  # (..., 3, 3)
        xi = zi - np.linalg.solve(Qd, np.einsum("anji,...aj->...ani", Q0, x0)[..., None])[..., 0]
        out = np.concatenate([x0[..., None, :], xi], axis=-2)  # (..., axis, block, kind)
        out = np.moveaxis(out, -3, -1)  # (..., block, kind, axis)
        return out.reshape(chi.shape)

    def quad(self, chi: np.ndarray) -> np.ndarray:
        """chi' P chi = eps chi' Q^-1 chi, shape (...,)."""
        chi = np.asarray(chi, float)
        return self.eps * np.einsum("...j,...j->...", chi, self.solve(chi))

    def submatrix(self, idx) -> np.ndarray:
        """Q[idx][:, idx] for a few indices into chi (paper order)."""
        idx = np.asarray(idx, dtype=int).ravel()
        b, rem = np.divmod(idx, 9)
        k, a = np.divmod(rem, 3)
        typ = self.agent_type()
        out = np.zeros((idx.size, idx.size))
        for p in range(idx.size):
            for q in range(idx.size):
                if a[p] != a[q]:
                    continue
                ax = a[p]
                if b[p] == 0 and b[q] == 0:
                    out[p, q] = self.Q00[ax, k[p], k[q]]
                elif b[p] == 0:
                    out[p, q] = self.Q0[ax, typ[b[q] - 1], k[p], k[q]]
                elif b[q] == 0:
                    out[p, q] = self.Q0[ax, typ[b[p] - 1], k[q], k[p]]
                elif b[p] == b[q]:
                    out[p, q] = self.Qd[ax, typ[b[p] - 1], k[p], k[q]]
        return out

    # --------------------------------------------------------------- dense
    def axis_dense(self, axis: int) -> np.ndarray:
        """Dense Q_a, shape (3(n+1), 3(n+1)), block order (load, agent 1, ..., agent n)."""
        n = self.n
        Q0, Qd = self.agent_blocks()
        M = np.zeros((n + 1, 3, n + 1, 3))
        M[0, :, 0, :] = self.Q00[axis]
        M[0, :, 1:, :] = np.moveaxis(Q0[axis], 0, 1)
        M[1:, :, 0, :] = np.swapaxes(Q0[axis], -1, -2)
        ii = np.arange(n)
        M[ii + 1, :, ii + 1, :] = Qd[axis]
        return M.reshape(3 * (n + 1), 3 * (n + 1))

    def dense_Q(self) -> np.ndarray:
        """Dense Q, shape (9(n+1), 9(n+1)), in the paper's chi order."""
        N = 9 * (self.n + 1)
        out = np.zeros((N, N))
        for a in range(3):
            ci = axis_chi_index(self.n, a)
            out[np.ix_(ci, ci)] = self.axis_dense(a)
        return out

    def dense_P(self) -> np.ndarray:
        """Dense P = eps Q^-1, shape (9(n+1), 9(n+1)), in the paper's chi order."""
        N = 9 * (self.n + 1)
        out = np.zeros((N, N))
        for a in range(3):
            ci = axis_chi_index(self.n, a)
            Qa = self.axis_dense(a)
            Pa = self.eps * np.linalg.inv(Qa)
            out[np.ix_(ci, ci)] = _sym(Pa)
        return out

    def to_json_dict(self) -> dict:
        """Plain-JSON form (see :meth:`slung.certify.Certificate.to_json_dict`)."""
        return {
            "form": "arrow",
            "eps": float(self.eps),
            "n": int(self.n),
            "formula": "P = eps * inv(Q); Q has no coupling between axes or between distinct agents",
            "layout": "Q00[axis][k][l], Q0[axis][type][k][l] (rows load, cols agent), Qd[axis][type][k][l]; "
                      "k, l = 0 integral, 1 position, 2 velocity; agent i uses type index[i] "
                      "(all type 0 when index is null)",
            "Q00": self.Q00.tolist(),
            "Q0": self.Q0.tolist(),
            "Qd": self.Qd.tolist(),
            "count": [int(c) for c in self.count],
            "index": None if self.index is None else [int(i) for i in self.index],
        }


def axis_chi_index(n: int, axis: int) -> np.ndarray:
    """Indices into chi of one axis, block order (load, agent 1, ...), kinds (int, pos, vel)."""
    return chi_index(np.repeat(np.arange(n + 1), 3), np.tile(np.arange(3), n + 1), axis)
