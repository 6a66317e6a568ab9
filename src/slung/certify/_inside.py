"""Whether a trajectory chi(t) enters the certified ellipsoid and stays in it."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: Relative slack on the level 1 when deciding "inside".
INSIDE_RTOL = 1e-9


class Inside(NamedTuple):
    """Result of :func:`inside`.

    Attributes
    ----------
    ratio : ndarray, shape (T,)
        chi' P chi / (beta/alpha) per time step (<= 1 inside the ellipsoid).
    t_enter : float or None
        First time (s) with ratio <= 1, or ``None`` if never.
    index : int or None
        Its time-step index.
    stays_inside : bool
        Whether ratio <= 1 at every step from ``t_enter`` on (False if it never enters).
    """

    ratio: np.ndarray
    t_enter: float | None
    index: int | None
    stays_inside: bool


def inside(cert, chi_traj, t=None) -> Inside:
    """chi' P chi / (beta/alpha) along a trajectory, and when it enters the ellipsoid.

    Parameters
    ----------
    cert : Certificate
        A certificate with status ``"optimal"``.
    chi_traj : array_like, shape (T, 9(n+1))
        chi(t) in the paper's order: [int x_e, x_e, dx_e, int x_e1, x_e1, dx_e1, ...]
        (m s, m, m/s).
    t : array_like, shape (T,), optional
        Sample times, s (default 0, 1, 2, ...).

    Returns
    -------
    Inside
    """
    chi = np.atleast_2d(np.asarray(chi_traj, float))
    N = 9 * (cert.n + 1)
    if chi.shape[-1] != N:
        raise ValueError(f"chi_traj: has {chi.shape[-1]} columns, expected 9(n+1) = {N}")
    t = np.arange(chi.shape[0], dtype=float) if t is None else np.asarray(t, float)
    if t.shape != (chi.shape[0],):
        raise ValueError(f"t: has shape {t.shape}, expected ({chi.shape[0]},)")
    level = cert.radius2
    q = cert.quad(chi)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(q == 0, 0.0, q / level) if level > 0 else np.where(q == 0, 0.0, np.inf)
    ins = ratio <= 1 + INSIDE_RTOL
    if not ins.any():
        return Inside(ratio, None, None, False)
    k = int(np.argmax(ins))
    return Inside(ratio, float(t[k]), k, bool(ins[k:].all()))
