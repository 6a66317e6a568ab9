"""Rotor-level actuators: the X mixer, rotor limits with a priority, and first-order motor lag.

Layout (RotorPy's, body frame, z up): rotor j = 1..4 sits at
r_j = l/sqrt(2) (c_j, s_j, 0) with (c_j, s_j) = (+,+), (+,-), (-,-), (-,+) and spins in direction
sigma_j = (+1, -1, +1, -1). With rotor thrusts f_j along body z and yaw torque kappa sigma_j f_j,

    [f, tau_x, tau_y, tau_z]' = M [f_1 .. f_4]',   M = [[1 1 1 1], [y_j], [-x_j], [kappa sigma_j]]

and the mixer is M^-1 (computed once, exactly; the columns are orthogonal).

**Priority when a request is infeasible** (as PX4's mixer does): roll and pitch torque first,
then collective thrust, yaw last.
1. The roll-pitch pattern r = M^-1 [0, tau_x, tau_y, 0] is scaled down uniformly only if its
   spread max(r) - min(r) exceeds f_max - f_min (the direction of the torque is kept).
2. The collective share f/4 is moved (clipped) only as far as needed to bring every rotor
   into [f_min, f_max].
3. The yaw pattern M^-1 [0, 0, 0, tau_z] is added scaled by the largest lambda in [0, 1] that
   keeps every rotor in its limits.
A final clip guards against round-off, so no rotor thrust is ever outside its limits.

**Motor lag.** Each rotor thrust follows tau_m df_j/dt = f_j,cmd - f_j with the command held over
the control period dt, integrated exactly:

    f_j(t_k + dt) = f_cmd + (f_j(t_k) - f_cmd) e^{-dt/tau_m}

The plant receives, over the period, the mean thrust
f_cmd + (f_j(t_k) - f_cmd) tau_m/dt (1 - e^{-dt/tau_m}), which gives the exact impulse of the
rotor thrust over the period.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

SPIN = np.array([1.0, -1.0, 1.0, -1.0])
_SIGNS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])


class RotorParams(NamedTuple):
    """Mixer, rotor limits and the exact motor-lag coefficients for the control period (a pytree).

    Attributes
    ----------
    M : jax.Array
        (4, 4) allocation matrix: rotor thrusts -> [f, tau_x, tau_y, tau_z]
    Minv : jax.Array
        (4, 4) mixer
    f_min : jax.Array
        () least rotor thrust, N
    f_max : jax.Array
        () greatest rotor thrust, N (inf = unlimited)
    decay : jax.Array
        () e^{-dt/tau_m} (0 without lag)
    mean_gain : jax.Array
        () tau_m/dt (1 - e^{-dt/tau_m}) (0 without lag)
    """

    M: jax.Array  # (4, 4) allocation matrix: rotor thrusts -> [f, tau_x, tau_y, tau_z]
    Minv: jax.Array  # (4, 4) mixer
    f_min: jax.Array  # () least rotor thrust, N
    f_max: jax.Array  # () greatest rotor thrust, N (inf = unlimited)
    decay: jax.Array  # () e^{-dt/tau_m} (0 without lag)
    mean_gain: jax.Array  # () tau_m/dt (1 - e^{-dt/tau_m}) (0 without lag)


def rotor_positions(arm_length: float) -> np.ndarray:
    """Rotor positions (4, 3) in the body frame, m.

    Parameters
    ----------
    arm_length : float
        Rotor arm length, m.
    """
    xy = arm_length / np.sqrt(2.0) * _SIGNS
    return np.concatenate([xy, np.zeros((4, 1))], 1)


def allocation_matrix(arm_length: float, kappa: float) -> np.ndarray:
    """M (4, 4): rotor thrusts (N) -> [f (N), tau_x, tau_y, tau_z (N m)].

    Parameters
    ----------
    arm_length : float
        Rotor arm length, m.
    kappa : float
        Torque coefficient k_m / k_eta, m.
    """
    r = rotor_positions(arm_length)
    return np.stack([np.ones(4), r[:, 1], -r[:, 0], kappa * SPIN])


def rotor_params(cfg, dt: float) -> RotorParams:
    """:class:`RotorParams` from an ``[actuators]`` section and the control period dt (s).

    Parameters
    ----------
    cfg : slung.world.Actuators
        The scenario's ``[actuators]`` section.
    dt : float
        Control period, s.
    """
    M = allocation_matrix(cfg.arm_length, cfg.torque_coefficient)
    tau = cfg.motor_tau
    decay = float(np.exp(-dt / tau)) if tau > 0 else 0.0
    gain = tau / dt * (1.0 - decay) if tau > 0 else 0.0
    f_max = np.inf if cfg.thrust_max is None else cfg.thrust_max
    f = lambda x: jnp.asarray(np.asarray(x, float))
    return RotorParams(f(M), f(np.linalg.inv(M)), f(cfg.thrust_min), f(f_max), f(decay), f(gain))


def wrench(rotor, p: RotorParams):
    """Collective thrust (n,) N and body torques (n, 3) N m from rotor thrusts (n, 4) N.

    Parameters
    ----------
    rotor : jax.Array
        (n, 4) rotor thrusts, N.
    p : RotorParams
        The rotors' parameters (:func:`rotor_params`).
    """
    w = jnp.sum(p.M[None, :, :] * rotor[:, None, :], -1)
    return w[:, 0], w[:, 1:]


def mix(f, tau, p: RotorParams):
    """Rotor thrust commands (n, 4) N for thrust f (n,) and torques tau (n, 3), with the limits
    and priority of the module docstring. Also returns the unclipped exact allocation (n, 4).

    Parameters
    ----------
    f : jax.Array
        (n,) collective thrust requests, N.
    tau : jax.Array
        (n, 3) body torque requests, N m.
    p : RotorParams
        The rotors' parameters (:func:`rotor_params`).
    """
    cols = p.Minv  # column k: the rotor pattern of unit wrench component k
    c = f[:, None] * cols[None, :, 0]
    r = tau[:, :1] * cols[None, :, 1] + tau[:, 1:2] * cols[None, :, 2]
    y = tau[:, 2:3] * cols[None, :, 3]
    exact = c + r + y
    lo, hi = p.f_min, p.f_max
    spread = jnp.max(r, -1, keepdims=True) - jnp.min(r, -1, keepdims=True)
    r = r * jnp.minimum(1.0, (hi - lo) / jnp.maximum(spread, 1e-300))
    c = jnp.clip(c, lo - jnp.min(r, -1, keepdims=True), hi - jnp.max(r, -1, keepdims=True))
    base = c + r
    room = jnp.where(y > 0, (hi - base) / jnp.where(y > 0, y, 1.0),
                     jnp.where(y < 0, (lo - base) / jnp.where(y < 0, y, -1.0), jnp.inf))
    lam = jnp.clip(jnp.min(room, -1, keepdims=True), 0.0, 1.0)
    return jnp.clip(base + lam * y, lo, hi), exact


def motor_step(rotor, cmd, p: RotorParams):
    """Exact first-order lag over one period: (rotor thrust at the period's end (n, 4),
    mean rotor thrust over the period (n, 4)).

    Parameters
    ----------
    rotor : jax.Array
        (n, 4) rotor thrusts at the period's start, N.
    cmd : jax.Array
        (n, 4) rotor thrust commands, N.
    p : RotorParams
        The rotors' parameters (:func:`rotor_params`).
    """
    gap = rotor - cmd
    return cmd + gap * p.decay, cmd + gap * p.mean_gain


def at_limit(cmd, p: RotorParams, rtol: float = 1e-9):
    """(n,) bool: some rotor command of the agent is at f_min or f_max.

    Parameters
    ----------
    cmd : jax.Array
        (n, 4) rotor thrust commands, N.
    p : RotorParams
        The rotors' parameters (:func:`rotor_params`).
    rtol : float
        Relative tolerance of being at a limit.
    """
    tol = rtol * jnp.where(jnp.isfinite(p.f_max), p.f_max, 1.0)
    return jnp.any((cmd <= p.f_min + tol) | (cmd >= p.f_max - tol), -1)
