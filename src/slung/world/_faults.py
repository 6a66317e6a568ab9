"""Agent failures as masks of time, for use inside the scan without Python branches.

A fault list becomes arrays of length F (agent index, time, kind, remaining fraction, time
at which the controller knows). At control time t:
* ``attached`` (n,) bool: cable i is attached (no ``release`` fault on i has happened, and no
  fault on i with ``jettison`` is known to the controller: a jettisoned cable is released at the
  first control step with t >= t_known - 1e-9 s);
* ``thrust_scale`` (n,): the product of the remaining fractions of the ``thrust-loss`` faults
  on i that have happened (it scales thrust and body torques: the rotors all lose the same share);
* ``live`` (n,): the agent's weight in the allocation, 1 until the controller is told of a fault on
  i, then down to 0 over the fault's ``handover`` time D along the quintic smooth step
  w = 1 - S(s), S(s) = 10 s^3 - 15 s^4 + 6 s^5, s = (t - t_known) / D (at once for D = 0).
  S has zero first and second derivatives at both ends, so the survivors' shares, the desired
  cable directions and hence the desired positions x_id start and stop moving with zero rate
  and zero acceleration: the demands are continuous and rate-limited (the largest rate of w is
  15 / (8 D)). The controller differentiates the allocation in F only, not in w, so the hand-over
  must be slow against the UAV loops; see :data:`HANDOVER_DEFAULT` and ``docs/faults.md``.
A fault happens at the first control step with t >= time - 1e-9 s (round-off in k dt).
A released cable is given a length of 1e9 m in the plant, so it is never at its length
and its tension, impulse and projection are exactly zero.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

RELEASED_LENGTH = 1e9  # m
_EPS_T = 1e-9  # s

#: The default hand-over time D (s) of a fault once the controller knows of it (``faults.handover``).
#: Measured on ``ring-failure`` (n = 6, agent 1's cable released at 8 s, known at 8.1 s): the share
#: moved in one step (D = 0) sends the thrust past 800 N and the load 1.8 m off; along the smooth
#: step D = 1 s still fails (``event_limit`` at 8.86 s, where the weight's rate peaks, since the
#: allocation's rates are taken in F only and miss the weight's), while D = 2 s and 3 s fly
#: (7.7 and 7.9 mm peak, thrust at most 6.18 N). The default takes 3 s: a third of the failing rate.
HANDOVER_DEFAULT = 3.0


def smooth_step(s):
    """The quintic smooth step S(s) = 10 s^3 - 15 s^4 + 6 s^5 of s clipped to [0, 1] (0 -> 0, 1 -> 1,
    zero first and second derivatives at both ends)."""
    s = jnp.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


class FaultParams(NamedTuple):
    """A fault list as arrays of length F (a pytree), built by :func:`fault_params`.

    Attributes
    ----------
    agent : jax.Array
        (F,) int, 0-based agent index
    time : jax.Array
        (F,) s
    release : jax.Array
        (F,) bool: release (True) or thrust-loss (False)
    fraction : jax.Array
        (F,) remaining thrust fraction (thrust-loss)
    known : jax.Array
        (F,) time the controller knows, s (inf = never)
    handover : jax.Array
        (F,) time over which the allocation hands the agent's share over, s
    jettison : jax.Array
        (F,) bool: the agent's cable is released once the controller knows
    """

    agent: jax.Array  # (F,) int, 0-based agent index
    time: jax.Array  # (F,) s
    release: jax.Array  # (F,) bool: release (True) or thrust-loss (False)
    fraction: jax.Array  # (F,) remaining thrust fraction (thrust-loss)
    known: jax.Array  # (F,) time the controller knows, s (inf = never)
    handover: jax.Array  # (F,) time over which the allocation hands the agent's share over, s
    jettison: jax.Array  # (F,) bool: the cable is released once the controller knows


def fault_params(faults) -> FaultParams:
    """:class:`FaultParams` from a list of ``[[faults]]`` entries.

    Parameters
    ----------
    faults : list of slung.world.Fault
        The scenario's ``[[faults]]`` entries.
    """
    f = lambda x, dt=float: jnp.asarray(np.asarray(x, dt))
    return FaultParams(
        f([x.agent - 1 for x in faults], int),
        f([x.time for x in faults]),
        f([x.kind == "release" for x in faults], bool),
        f([x.fraction if x.kind == "thrust-loss" else 1.0 for x in faults]),
        f([x.time + x.detect_delay if x.detect_delay is not None else np.inf for x in faults]),
        f([x.handover for x in faults]),
        f([bool(getattr(x, "jettison", False)) for x in faults], bool),
    )


def masks(t, p: FaultParams, n: int):
    """(attached (n,) bool, thrust_scale (n,), live (n,)) at time t (s). ``live`` is the agent's
    weight in the allocation: 1, then from the time the controller knows down to 0 over the
    fault's handover time along the smooth step of the module docstring (at once for 0).

    Parameters
    ----------
    t : float or jax.Array
        Time, s.
    p : FaultParams
        The faults (:func:`fault_params`).
    n : int
        Number of agents.
    """
    mine = p.agent[None, :] == jnp.arange(n)[:, None]  # (n, F)
    on = mine & (t >= p.time - _EPS_T)[None, :]
    known = mine & (t >= p.known - _EPS_T)[None, :]
    attached = ~jnp.any((on & p.release[None, :]) | (known & p.jettison[None, :]), axis=1)
    scale = jnp.prod(jnp.where(on & ~p.release[None, :], p.fraction[None, :], 1.0), axis=1)
    ramp = jnp.where(p.handover > 0, 1.0 - smooth_step((t - p.known) / jnp.where(p.handover > 0, p.handover, 1.0)),
                     jnp.where(t >= p.known - _EPS_T, 0.0, 1.0))
    live = jnp.prod(jnp.where(mine, ramp[None, :], 1.0), axis=1)
    return attached, scale, live


def cable_lengths(L, attached):
    """Plant cable lengths (n,) m: a released cable gets an unreachable length.

    Parameters
    ----------
    L : jax.Array
        (n,) cable lengths, m.
    attached : jax.Array
        (n,) bool: the cable is still attached.
    """
    return jnp.where(attached, L, RELEASED_LENGTH)
