"""Small plants shared by the tests (no controller)."""

import jax.numpy as jnp
import numpy as np

from slung.dynamics import Params, State, geometry, inputs


def cone(n=3, theta=np.pi / 6, L=1.0, m=0.5, m_L=0.225, g=9.81):
    phi = 2 * np.pi * np.arange(n) / n
    x = np.stack([L * np.sin(theta) * np.cos(phi), L * np.sin(theta) * np.sin(phi), np.full(n, L * np.cos(theta))], 1)
    s = State(jnp.array(x), jnp.zeros((n, 3)), jnp.tile(jnp.array([1.0, 0, 0, 0]), (n, 1)), jnp.zeros((n, 3)),
              jnp.zeros(3), jnp.zeros(3))
    p = Params(jnp.full(n, m), jnp.tile(jnp.array([0.0232, 0.0232, 0.04]), (n, 1)), jnp.full(n, L),
               jnp.array(m_L), jnp.array(g))
    return s, p


def level_weight_thrust(p):
    """Level UAVs whose thrust balances only their own weight."""
    n = p.m.shape[0]
    return inputs(np.asarray(p.m * p.g), np.zeros((n, 3)))


def static_hover(s, p, T):
    """Thrusts and attitudes that hold the cone at rest with cable tensions T."""
    _, alpha, _, _ = geometry(s)
    vec = np.asarray(p.m)[:, None] * float(p.g) * np.array([0, 0, 1.0]) - np.asarray(T)[:, None] * np.asarray(alpha)
    f = np.linalg.norm(vec, axis=1)
    uh = vec / f[:, None]
    c = np.sqrt(2 * uh[:, 2] + 2)
    q = np.stack([0.5 * c, -uh[:, 1] / c, uh[:, 0] / c, np.zeros_like(c)], 1)
    return s._replace(q=jnp.array(q)), inputs(f, np.zeros_like(vec))
