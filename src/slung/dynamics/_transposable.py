"""Whether the plant is being traced for a reverse-mode derivative.

JAX differentiates a ``lax.while_loop`` in forward mode only. The plant's loops whose trip count
depends on the state (the event loop of a step, the cable LCP's pivoting) therefore have a second,
transposable form, traced only inside :func:`transposable` (the reverse-mode derivative program
of :func:`slung.value_and_grad`):

* the event loop runs its fixed cap of passes (``2 * _MAX_EVENTS + 2``), each a ``lax.cond`` on
  the while loop's own condition, so a pass that the while loop would not run computes nothing
  and changes nothing (:func:`slung.dynamics._plant.event_loop`);
* the LCP finds its active set with the same pivoting loop, on no derivative (the set is
  discrete), and then solves on that set once more, which carries the derivative
  (:func:`slung.dynamics._cables.pivot_lcp_transposable`): the derivative of the LCP's solution
  where its active set does not change, which is what forward mode through the loop gives.

The event bisection needs no second form: its loop sees no derivative, and the located fraction's
derivative is the implicit-function rule of ``_plant._located``, which is linear in the tangents
and so transposes. The flag is read when a program is traced, so the simulator's own programs,
traced outside it, are unchanged.
"""

from __future__ import annotations

import contextlib

_ON = [False]


def on() -> bool:
    """Whether the plant is traced in its transposable form (inside :func:`transposable`)."""
    return _ON[0]


@contextlib.contextmanager
def transposable():
    """Trace the plant's loops in their transposable forms while inside this block."""
    prev = _ON[0]
    _ON[0] = True
    try:
        yield
    finally:
        _ON[0] = prev
