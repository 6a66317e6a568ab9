"""Stability of A~ and its slowest mode.

A~ is block diagonal, and with diagonal gains each 9x9 block splits into three 3x3
companion blocks, one per axis, with characteristic polynomial s^3 + c2 s^2 + c1 s + c0,
(c0, c1, c2) = (k_i, k_p, k_d)/m. A block is Hurwitz exactly when (Routh-Hurwitz)

    c2 > 0,   c0 > 0,   c1 c2 > c0.

The ellipsoid of `OP-Load` exists only if alpha/2 is below the decay rate of every mode
(see :mod:`slung.certify._lyapunov`), so

    alpha_max = 2 min_j |Re lambda_j(A~)|,

set by the slowest mode of A~.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._matrices import companion, load_coefficients, type_coefficients
from ._team import AXES, TeamModel


#: An eigenvalue whose imaginary part is at most this fraction of its modulus is printed as the
#: real number it is (numpy returns the real roots of a block with complex ones as ``x+0j``).
REAL_RTOL = 1e-9


def format_eigenvalue(lam: complex, digits: int = 6) -> str:
    """``lam`` for people: its real part when ``|Im lam| <= REAL_RTOL * |lam|``, otherwise the
    conjugate pair ``re ± |im|j`` (A~ is real, so its complex eigenvalues come in pairs)."""
    lam = complex(lam)
    re, im = lam.real, lam.imag
    if abs(im) <= REAL_RTOL * abs(lam):
        return f"{re + 0.0:.{digits}g}"  # + 0.0: no "-0"
    return f"{re + 0.0:.{digits}g} ± {abs(im):.{digits}g}j"


@dataclass(frozen=True)
class Mode:
    """One eigenvalue of A~ and where it lives.

    Attributes
    ----------
    rate : float
        |Re lambda|, 1/s (the decay rate of the mode when A~ is Hurwitz).
    eigenvalue : complex
        lambda, 1/s.
    block : str
        ``"load"`` or ``"agent i"`` (1-based, the first agent of its type).
    axis : str
        ``"x"``, ``"y"`` or ``"z"``.
    shared_by : int
        Number of agents with this same block (0 for the load).
    """

    rate: float
    eigenvalue: complex
    block: str
    axis: str
    shared_by: int

    def eigenvalue_text(self, digits: int = 6) -> str:
        """The eigenvalue as :func:`format_eigenvalue` prints it."""
        return format_eigenvalue(self.eigenvalue, digits)

    def label(self) -> str:
        extra = f" (and {self.shared_by - 1} identical agents)" if self.shared_by > 1 else ""
        return f"{self.block}, axis {self.axis}{extra}"

    def to_json_dict(self) -> dict:
        return {"rate": float(self.rate), "eigenvalue": [float(self.eigenvalue.real), float(self.eigenvalue.imag)],
                "block": self.block, "axis": self.axis, "shared_by": int(self.shared_by)}


@dataclass(frozen=True)
class Spectrum:
    """Stability verdict and slowest mode of A~.

    Attributes
    ----------
    stable : bool
        Whether every block is Hurwitz (Routh-Hurwitz test).
    slowest : Mode
        The stable mode with the smallest |Re lambda| when ``stable``; otherwise the first
        offending block's eigenvalue with the largest real part.
    alpha_max : float
        2 min |Re lambda(A~)| (1/s); 0 when not stable.
    message : str
        Empty when stable, else names the offending block(s).
    """

    stable: bool
    slowest: Mode
    alpha_max: float
    message: str


def _hurwitz(c: np.ndarray) -> np.ndarray:
    c0, c1, c2 = c[..., 0], c[..., 1], c[..., 2]
    return (c2 > 0) & (c0 > 0) & (c1 * c2 > c0)


def spectrum(team: TeamModel) -> Spectrum:
    """Routh-Hurwitz test and slowest mode of A~, per block and axis; O(#types)."""
    types = team.types
    cl = load_coefficients(team)  # (3, 3)
    ct = type_coefficients(team)  # (T, 3, 3)
    coef = np.concatenate([cl[None], ct], axis=0)  # (1 + T, 3 axes, 3)
    ok = _hurwitz(coef)
    eig = np.linalg.eigvals(companion(coef[..., 0], coef[..., 1], coef[..., 2]))  # (1+T, 3, 3)
    re_max = eig.real.max(axis=-1)  # (1+T, 3)
    # blocks in the paper's order: load, then agents by first index
    first = np.concatenate([[-1], types.first])
    count = np.concatenate([[0], types.count])

    def mode(b: int, a: int) -> Mode:
        ev = eig[b, a]
        j = int(np.argmax(ev.real))
        name = "load" if b == 0 else f"agent {int(first[b]) + 1}"
        lam = complex(ev[j])
        return Mode(abs(lam.real), lam, name, AXES[a], int(count[b]))

    if not ok.all():
        bad = np.argwhere(~ok)
        bad = bad[np.lexsort((bad[:, 1], first[bad[:, 0]]))]
        b, a = (int(v) for v in bad[0])
        md = mode(b, a)
        nbad = int(sum(count[b_] if b_ else 1 for b_, _ in bad))
        more = f" (and {nbad - 1} more blocks)" if nbad > 1 else ""
        msg = (f"A~ is not Hurwitz: {md.label()}{more} has eigenvalue "
               f"{md.eigenvalue_text()} with Re >= 0 - check its gains")
        return Spectrum(False, md, 0.0, msg)
    # the slowest mode; on ties, the block that comes first in the paper's order
    rates = -re_max
    tied = np.argwhere(rates <= rates.min() * (1 + 1e-12))
    tied = tied[np.lexsort((tied[:, 1], first[tied[:, 0]]))]
    b, a = (int(v) for v in tied[0])
    md = mode(b, a)
    return Spectrum(True, md, 2.0 * md.rate, "")
