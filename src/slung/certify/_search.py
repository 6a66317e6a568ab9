"""The outer search over alpha.

J(alpha) = (c/alpha) tr Q*(alpha) is log-convex on (0, alpha_max)
(:mod:`slung.certify._lyapunov`, step 7), so f(u) = log J(e^u) is unimodal in u = log alpha
and a bounded Brent search (golden section with parabolic steps) on u finds its minimiser.
Searching in log alpha makes the tolerance relative: ``rtol`` bounds |delta alpha| / alpha.
The same search drives the SDP path, whose inner value equals J up to solver accuracy.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from scipy.optimize import minimize_scalar

from ._errors import CertifyError

#: Default lower end of the alpha search, as a fraction of alpha_max.
LOW_FRACTION = 1e-9


def alpha_interval(alpha_range, alpha_max: float) -> tuple[float, float]:
    """The search interval (lo, hi) within (0, alpha_max), 1/s.

    ``alpha_range=None`` searches (1e-9 alpha_max, alpha_max). A pair (lo, hi) is intersected
    with the open feasible interval; (a, a) fixes alpha = a. Raises :class:`CertifyError`
    when the range is malformed or contains no feasible alpha.
    """
    if alpha_range is None:
        return LOW_FRACTION * alpha_max, alpha_max
    try:
        lo, hi = (float(v) for v in alpha_range)
    except (TypeError, ValueError):
        raise CertifyError("alpha_range: must be a pair (lo, hi) of numbers, 1/s") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi < lo:
        raise CertifyError(f"alpha_range: must satisfy 0 <= lo <= hi < inf (got ({lo:g}, {hi:g}))")
    if hi <= 0 or lo >= alpha_max:
        raise CertifyError(
            f"alpha_range: ({lo:g}, {hi:g}) has no feasible alpha; feasible is 0 < alpha < "
            f"2 min|Re eig(A~)| = {alpha_max:.6g} 1/s"
        )
    if lo == hi:
        return lo, hi
    return max(lo, LOW_FRACTION * alpha_max), min(hi, alpha_max)


def minimise(f: Callable[[float], float], lo: float, hi: float, rtol: float = 1e-9,
             maxiter: int = 200) -> tuple[float, float]:
    """Minimise a unimodal f(alpha) > 0 over [lo, hi] by Brent's method on log alpha.

    Returns ``(alpha, f(alpha))``. Non-finite values of f (outside the feasible range) are
    treated as very large. ``lo == hi`` evaluates f once.
    """
    if lo == hi:
        return lo, f(lo)
    cache: dict[float, float] = {}

    def g(u: float) -> float:
        a = math.exp(u)
        v = f(a)
        cache[a] = v
        return math.log(v) if (np.isfinite(v) and v > 0) else 1e300

    res = minimize_scalar(g, bounds=(math.log(lo), math.log(hi)), method="bounded",
                          options={"xatol": rtol, "maxiter": maxiter})
    a = math.exp(res.x)
    if a not in cache:
        cache[a] = f(a)
    best = min(cache, key=lambda k: cache[k] if np.isfinite(cache[k]) else np.inf)
    return best, cache[best]
