"""The plant over one control period: ``substeps`` RK4 steps with the inputs held."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ..dynamics import BodyParams, step
from ..dynamics import _rigid


class Period(NamedTuple):
    """What one control period of the plant gives (per lane in a batch)."""

    state: Any  # the state at the period's end
    tension: Any  # (n,) the first sub-step's tensions (at the row's state and inputs), N
    impulse: Any  # (n,) taut impulses over the period, N s
    events: Any  # () located taut events over the period
    correction: Any  # () largest projection correction over the period, m
    lcp_ok: Any  # () bool, every cable LCP converged
    event_limit: Any  # () bool, some sub-step had more taut events than it resolves


def plant_period(s, u, pp, h, sub, stepper=None) -> Period:
    """The plant over one control period: ``sub`` steps of h s with the inputs held.

    Every sub-step runs in one loop, so the plant is compiled once whatever the number of
    sub-steps. ``stepper`` is :func:`slung.dynamics.step` (default; the rigid-body load's step for
    :class:`slung.dynamics.BodyParams`) or the lane-last step, whose
    every field has a last lane axis (``lead`` below).
    """
    if stepper is None:  # the plant of the load's kind: a point mass, or a rigid body (BodyParams)
        stepper = _rigid.step if isinstance(pp, BodyParams) else step
    if sub == 1:
        s2, info = stepper(s, u, pp, h)
        return Period(s2, info.tension, info.impulse, info.events, info.correction, info.lcp_ok, info.event_limit)

    def sub_step(j, c):
        s_, info = stepper(c.state, u, pp, h)
        return Period(s_, jnp.where(j == 0, info.tension, c.tension), c.impulse + info.impulse,
                      c.events + info.events, jnp.maximum(c.correction, info.correction), c.lcp_ok & info.lcp_ok,
                      c.event_limit | info.event_limit)

    z, lead = jnp.zeros_like(pp.L), jnp.shape(pp.m_L)
    init = Period(s, z, z, jnp.zeros(lead, int), jnp.zeros(lead), jnp.ones(lead, bool), jnp.zeros(lead, bool))
    return jax.lax.fori_loop(0, sub, sub_step, init)
