"""Pull-only cables: the tension, impulse and projection problems, all with one matrix.

For the cables in a candidate set K, every unilateral cable problem here has the form
    find z >= 0 with  w = M z - b >= 0  and  z . w = 0,            (LCP)
    M = diag(1/m_i) + (1/m_L) A A',   A = [alpha_1; ...; alpha_n]  (n x 3),
where z is a tension (N), an impulse (N s) or a mass-weighted position correction (kg m).
M is diagonal plus rank 3, so a solve on an active set S costs O(|S|) by the Woodbury identity
    M_SS^-1 = D^-1 - D^-1 A_S (m_L I_3 + A_S' D^-1 A_S)^-1 A_S' D^-1,   D^-1 = diag(m_i).
M is symmetric positive definite, so the LCP has exactly one solution. It is found by block
principal pivoting (Judice & Pires), which switches to Murty's single-pivot rule, finite for
P-matrices, after a few block iterations.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import _transposable

_BLOCK_ITERS = 8


# Small products are written as broadcast-multiply-and-sum: XLA fuses those with their
# neighbours, whereas every `dot` is a kernel call of its own, which dominates a 3-agent step.


def colsum(z, alpha):
    """sum_i z_i alpha_i: (n,), (n, 3) -> (3,)."""
    return jnp.sum(z[:, None] * alpha, axis=0)


def rowdot(alpha, c):
    """alpha_i . c for every row: (n, 3), (3,) -> (n,)."""
    return jnp.sum(alpha * c, axis=-1)


def apply_M(m, m_L, alpha, z):
    """M z for M = diag(1/m) + alpha alpha' / m_L. m (n,), alpha (n, 3), z (n,) -> (n,).

    Parameters
    ----------
    m : jax.Array
        (n,) UAV masses, kg.
    m_L : jax.Array
        () load mass, kg.
    alpha : jax.Array
        (n, 3) unit cable directions, UAV towards load.
    z : jax.Array
        (n,) the vector M multiplies.
    """
    return z / m + rowdot(alpha, colsum(z, alpha)) / m_L


def adjugate(C):
    """The adjugate's rows and the determinant of C, read as C[i, j] (any trailing axes, such as
    lanes): ``([[A, D, G], [B, E, H], [C, F, I]], det)``, so that C^-1 = adj / det."""
    a, b, c = C[0, 0], C[0, 1], C[0, 2]
    d, e, f = C[1, 0], C[1, 1], C[1, 2]
    g, h, i = C[2, 0], C[2, 1], C[2, 2]
    A_, B_, C_ = e * i - f * h, -(d * i - f * g), d * h - e * g
    D_, E_, F_ = -(b * i - c * h), a * i - c * g, -(a * h - b * g)
    G_, H_, I_ = b * f - c * e, -(a * f - c * d), a * e - b * d
    det = a * A_ + b * B_ + c * C_
    return [[A_, D_, G_], [B_, E_, H_], [C_, F_, I_]], det


def _solve3(C, y):
    """Solve C z = y for a 3 x 3 ``C`` (..., 3, 3) and ``y`` (..., 3) by the adjugate: fuses into
    surrounding code, unlike a LAPACK call."""
    adj, det = adjugate(C)
    return jnp.sum(jnp.array(adj) * y, axis=-1) / det


def solve_active(m, m_L, alpha, b, s):
    """Solve M_SS z_S = b_S with z = 0 outside S (s is the 0/1 mask of S), in O(n).

    Parameters
    ----------
    m : jax.Array
        (n,) UAV masses, kg.
    m_L : jax.Array
        () load mass, kg.
    alpha : jax.Array
        (n, 3) unit cable directions, UAV towards load.
    b : jax.Array
        (n,) right-hand side.
    s : jax.Array
        (n,) 0/1 mask of the active set S.
    """
    ms = m * s
    y = ms * b
    C = m_L * jnp.eye(3) + jnp.sum(ms[:, None, None] * alpha[:, :, None] * alpha[:, None, :], axis=0)
    c = _solve3(C, colsum(y, alpha))
    return y - ms * rowdot(alpha, c)


def solve_lcp(m, m_L, alpha, b, K, max_iter=None, bilateral: bool = False):
    """Solve the cable LCP over the candidate set K (bool mask, shape (n,)).

    Returns ``(z, converged)``; z is zero outside K. With ``bilateral`` (rigid rods) the sign
    constraint is dropped and M_KK z_K = b_K is solved directly.

    Parameters
    ----------
    m : jax.Array
        (n,) UAV masses, kg.
    m_L : jax.Array
        () load mass, kg.
    alpha : jax.Array
        (n, 3) unit cable directions, UAV towards load.
    b : jax.Array
        (n,) right-hand side of the LCP.
    K : jax.Array
        (n,) bool: the candidate set.
    max_iter : int, optional
        Pivoting steps before it gives up (default: enough for n agents).
    bilateral : bool
        Rigid rods: drop the sign constraint and solve the equations.
    """
    Kf = K.astype(b.dtype)
    if bilateral:
        return solve_active(m, m_L, alpha, b, Kf), jnp.array(True)
    return pivot_lcp(lambda z: apply_M(m, m_L, alpha, z), lambda s: solve_active(m, m_L, alpha, b, s), b, K,
                     max_iter)


def pivot_lcp(apply, solve, b, K, max_iter=None):
    """Block principal pivoting (Judice & Pires, then Murty's rule) for the LCP
    ``z >= 0, w = M z - b >= 0, z . w = 0`` over the candidate set K, for any P-matrix M given
    as ``apply(z) = M z`` and ``solve(s)``, the solution of ``M_SS z_S = b_S`` with z = 0
    outside the 0/1 mask s. Returns ``(z, converged)``; z is zero outside K.

    Parameters
    ----------
    apply : callable
        (n,) -> (n,): z -> M z.
    solve : callable
        (n,) 0/1 mask -> (n,): the solution on that active set.
    b : jax.Array
        (n,) right-hand side.
    K : jax.Array
        (n,) bool: the candidate set.
    max_iter : int, optional
        Pivoting steps before it gives up (default: enough for n cables).
    """
    if _transposable.on():
        return pivot_lcp_transposable(apply, solve, b, K, max_iter)
    n, Kf, max_iter, infeasible = _pivoting(apply, b, K, max_iter)

    # Pass 0 solves on the first guess s0 (the candidates with b > 0); pass j > 0 pivots. The
    # guess is solved inside the loop, so the compiled program holds one copy of the solve.
    s0 = Kf * (b > 0)

    def body(carry):
        s, z, bad, it = carry
        block = jnp.where(bad, 1.0 - s, s)
        last = jnp.max(jnp.where(bad, jnp.arange(n), -1))
        murty = jnp.where(jnp.arange(n) == last, 1.0 - s, s)
        s = jnp.where(it == 0, s0, jnp.where(it <= _BLOCK_ITERS, block, murty) * Kf)
        z = solve(s)
        return s, z, infeasible(s, z), it + 1

    def cond(carry):
        _, _, bad, it = carry
        return (it == 0) | (jnp.any(bad) & (it <= max_iter))

    s, z, bad, _ = jax.lax.while_loop(cond, body, (s0, jnp.zeros_like(b), jnp.ones_like(K), 0))
    return jnp.maximum(z, 0.0) * Kf, ~jnp.any(bad)


def pivot_lcp_transposable(apply, solve, b, K, max_iter=None):
    """:func:`pivot_lcp` in a form that reverse-mode differentiation can transpose.

    The pivoting loop (the same passes, the same rule) carries only the active set, which is
    discrete and so carries no derivative; the solution is then solved once more on the final
    set, ``z = solve(s)``, and that solve carries the derivative: the LCP's solution where its
    active set does not change, as forward mode through :func:`pivot_lcp` gives. Same arguments
    and returns as :func:`pivot_lcp`.
    """
    n, Kf, max_iter, infeasible = _pivoting(apply, b, K, max_iter)

    s0 = jax.lax.stop_gradient(Kf * (b > 0))

    def body(carry):
        s, bad, it = carry
        block = jnp.where(bad, 1.0 - s, s)
        last = jnp.max(jnp.where(bad, jnp.arange(n), -1))
        murty = jnp.where(jnp.arange(n) == last, 1.0 - s, s)
        s = jax.lax.stop_gradient(jnp.where(it == 0, s0, jnp.where(it <= _BLOCK_ITERS, block, murty) * Kf))
        return s, infeasible(s, solve(s)), it + 1

    def cond(carry):
        _, bad, it = carry
        return (it == 0) | (jnp.any(bad) & (it <= max_iter))

    s, bad, _ = jax.lax.while_loop(cond, body, (s0, jnp.ones_like(K), 0))
    z = solve(jax.lax.stop_gradient(s))
    return jnp.maximum(z, 0.0) * Kf, ~jnp.any(bad)


def _pivoting(apply, b, K, max_iter):
    """What both forms of the pivoting LCP share: (n, the candidate mask as floats, the pass
    limit, and ``infeasible(s, z)``, the cables that break the complementarity conditions)."""
    n = b.shape[0]
    Kf = K.astype(b.dtype)
    tol = 1e-12 * (1.0 + jnp.max(jnp.abs(b * Kf)))
    if max_iter is None:
        max_iter = _BLOCK_ITERS + 2 * n + 2

    def infeasible(s, z):
        w = apply(z) - b
        bad_in = (s > 0) & (z < -tol)
        bad_out = (s == 0) & K & (w < -tol)
        return bad_in | bad_out

    return n, Kf, max_iter, infeasible


class CableModel:
    """What the plant asks of a cable model; chosen once when a run is built (static).

    Every method works on the cables of a candidate mask ``K`` (n,) bool, with UAV masses
    ``m`` (n,) kg, the load mass ``m_L`` () kg and unit directions ``alpha`` (n, 3), UAV to
    load. Each returns ``(z, converged)`` with z (n,) zero outside K:

    * ``tensions(m, m_L, alpha, b, K)``: tensions T, N, for the acceleration-level rows
      rdd = b - M T (``b`` in m/s^2);
    * ``impulse(m, m_L, alpha, rdot, K)``: impulses P, N s, that remove the extension rates
      ``rdot`` (m/s);
    * ``projection(m, m_L, alpha, gap, K)``: mass-weighted corrections, kg m, that remove the
      length excess ``gap`` = r - L (m);
    * ``at_length(r, L)``: which cables are at their length, (n,) bool.

    Instances compare equal by type, so a model is a valid static (hashable) field of
    :class:`slung.dynamics.Params` and part of a compiled program's cache key.
    """

    name = "abstract"
    bilateral = False  # a rod that may push (only used for reporting)

    def at_length(self, r, L):
        raise NotImplementedError

    def tensions(self, m, m_L, alpha, b, K):
        raise NotImplementedError

    def impulse(self, m, m_L, alpha, rdot, K):
        return self.tensions(m, m_L, alpha, rdot, K)

    def projection(self, m, m_L, alpha, gap, K):
        return self.tensions(m, m_L, alpha, gap, K)

    def __eq__(self, other):
        return type(self) is type(other)

    def __hash__(self):
        return hash(type(self))

    def __repr__(self):
        return f"{type(self).__name__}()"


class PullOnly(CableModel):
    """The physical cable: it pulls (T >= 0), goes slack below its length, and every problem
    is the unilateral LCP solved by :func:`solve_lcp`."""

    name = "pull-only"
    bilateral = False

    def at_length(self, r, L):
        return r >= L * (1.0 - _AT_LENGTH)

    def tensions(self, m, m_L, alpha, b, K):
        return solve_lcp(m, m_L, alpha, b, K)


class Rigid(CableModel):
    """A bilateral rod that may push, the paper's own assumption: always at its length, and
    every problem is the linear system M_KK z_K = b_K."""

    name = "rigid"
    bilateral = True

    def at_length(self, r, L):
        return jnp.ones_like(r, bool)

    def tensions(self, m, m_L, alpha, b, K):
        return solve_lcp(m, m_L, alpha, b, K, bilateral=True)


# A cable counts as "at its length" within this relative tolerance.
_AT_LENGTH = 1e-9
PULL_ONLY = PullOnly()
RIGID = Rigid()
