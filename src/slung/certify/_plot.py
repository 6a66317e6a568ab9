"""Figures of a certificate: 2-D projections of the ellipsoid, optionally with a trajectory."""

from __future__ import annotations

import numpy as np

from ._matrices import chi_index
from ._team import AXES


def _ellipse(S: np.ndarray, k: int = 200) -> np.ndarray:
    """Boundary of {y : y' S^-1 y <= 1} for a 2x2 S >= 0, shape (k, 2)."""
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    th = np.linspace(0, 2 * np.pi, k)
    return (V * np.sqrt(np.maximum(w, 0))) @ np.stack([np.cos(th), np.sin(th)])  # (2, k)


def plot(cert, chi_traj=None, ax=None, agent: int = 1):
    """Projections of the ellipsoid onto (position error, velocity error) planes.

    The projection of {chi : chi' P chi <= beta/alpha} onto two coordinates (i, j) is the
    ellipse y' S^-1 y <= 1 with S = (beta/alpha) (P^-1)[(i, j), (i, j)].

    Parameters
    ----------
    cert : Certificate
        A certificate with status ``"optimal"``.
    chi_traj : array_like, shape (T, 9(n+1)), optional
        A trajectory of chi in the paper's order, drawn over the ellipses.
    ax : array of 6 matplotlib Axes, optional
        Axes to draw in (row-major: load x, y, z; then agent x, y, z). A new 2 x 3 figure
        is made when omitted.
    agent : int
        Which agent (1-based) the second row shows.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    if cert.P is None:
        raise ValueError(f"no certificate to plot (status {cert.status})")
    if not 1 <= agent <= cert.n:
        raise ValueError(f"agent: must be in 1..{cert.n} (got {agent})")
    if ax is None:
        fig = Figure(figsize=(12, 7), layout="constrained")
        axs = fig.subplots(2, 3)
    else:
        axs = np.asarray(ax, dtype=object).reshape(2, 3)
        fig = axs[0, 0].figure
    traj = None if chi_traj is None else np.atleast_2d(np.asarray(chi_traj, float))
    if traj is not None and traj.shape[1] != 9 * (cert.n + 1):
        raise ValueError(f"chi_traj: has {traj.shape[1]} columns, expected 9(n+1) = {9 * (cert.n + 1)}")
    for row, (block, name) in enumerate(((0, "load"), (agent, f"agent {agent}"))):
        sub = "e" if block == 0 else f"e{block}"
        for a in range(3):
            axh = axs[row, a]
            idx = [int(chi_index(block, 1, a)), int(chi_index(block, 2, a))]
            S = cert.marginal(idx)
            e = _ellipse(S)
            axh.fill(e[0], e[1], alpha=0.15, color="C0", label="certified ellipsoid")
            axh.plot(e[0], e[1], color="C0", lw=1.5)
            if traj is not None:
                tx, ty = traj[:, idx[0]], traj[:, idx[1]]
                axh.plot(tx, ty, color="C3", lw=1.0, label="trajectory")
                axh.plot(tx[0], ty[0], "o", color="C3", ms=4)
                span = max(np.ptp(tx) / max(np.ptp(e[0]), 1e-300), np.ptp(ty) / max(np.ptp(e[1]), 1e-300))
                if 0 < span < 0.1:  # too small to see at the ellipse's scale: add a zoomed inset
                    ins = axh.inset_axes([0.63, 0.07, 0.35, 0.35])
                    ins.plot(tx, ty, color="C3", lw=0.8)
                    ins.plot(tx[0], ty[0], "o", color="C3", ms=3)
                    ins.set_title(f"trajectory, zoom x{1 / span:.0f}", fontsize=7)
                    ins.tick_params(labelsize=6)
                    ins.grid(True, alpha=0.3)
            axh.set_xlabel(f"$x_{{{sub}}}$ {AXES[a]} (m)")
            axh.set_ylabel(f"$\\dot x_{{{sub}}}$ {AXES[a]} (m/s)")
            axh.set_title(f"{name}, axis {AXES[a]}")
            axh.grid(True, alpha=0.3)
    axs[0, 0].legend(loc="upper left", fontsize=8)
    fig.suptitle(f"Attractive ellipsoid (alpha = {cert.alpha:.4g} 1/s, size = {cert.size:.4g})")
    return fig
