"""Cable-force allocation: split the load's desired cable force among the agents.

The load's virtual control only fixes the sum (`virtual:load`)
    sum_i T_id alpha_id = -u_L,
so any split is admissible. An allocation is a pure function

    allocate(F, team) -> t      F: (3,) = -u_L (N),   t: (n, 3), t_i = T_id alpha_id (N)

with ``sum(t, 0) == F``. It must be smooth in F: the controller differentiates it (forward
mode) to get the desired cable directions' rates. A user allocation with this signature is
passed as ``slung.simulate(sc, allocation=fn)``, or registered with
``slung.register_allocation("name", fn)`` so that ``allocation.method = "name"`` selects it
in a scenario file.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..dynamics import solve3x3 as _solve3


class Team(NamedTuple):
    """What an allocation may know about the team.

    Attributes
    ----------
    a : jax.Array
        (n, 3) nominal cable directions (unit, UAV towards load)
    m_L : jax.Array
        () load mass, kg
    g : jax.Array
        () gravity, m/s^2
    weight : jax.Array
        () min-norm off-direction penalty (>= 1)
    live : jax.Array | None
        (n,) bool or weights in [0, 1]: agents the allocation may use (None: all)
    """

    a: jax.Array  # (n, 3) nominal cable directions (unit, UAV towards load)
    m_L: jax.Array  # () load mass, kg
    g: jax.Array  # () gravity, m/s^2
    weight: jax.Array  # () min-norm off-direction penalty (>= 1)
    live: jax.Array | None = None  # (n,) bool or weights in [0, 1]: agents the allocation may use (None: all)


#: Desired force (N) given to an agent left out of the allocation, along its nominal direction:
#: a token that keeps its desired cable direction, hence its desired position, defined.
LEFT_OUT_FORCE = 1e-6


def paper(F, team: Team):
    """The paper's split (`eq:t1`..`eq:t3`), for any n.

    Agents 1..n-1 hold the fixed force (m_L g / n) a_i, which for n = 3 is
    -(m_L/3) R_(z,-+pi/4) R_(y,-pi/6) g e3 as printed; agent n takes the remainder
    F - sum_{i<n} t_i.

    Parameters
    ----------
    F : jax.Array
        (3,) the total cable force to split, N (the negative of the load's virtual control).
    team : Team
        Nominal directions, load mass, gravity, the min-norm weight and the live agents.
    """
    n = team.a.shape[0]
    if team.live is not None:
        return _paper_live(F, team)
    fixed = (team.m_L * team.g / n) * team.a
    is_last = (jnp.arange(n) == n - 1)[:, None]
    rest = F - jnp.sum(jnp.where(is_last, 0.0, fixed), axis=0)
    return jnp.where(is_last, rest, fixed)


def _paper_live(F, team: Team):
    # the paper's split over the live agents: each but the last live one holds m_L g / n_live along
    # a_i, the last live one takes the remainder; a left-out agent gets the token LEFT_OUT_FORCE
    # (a weight in (0, 1) hands an agent's share over gradually: it holds w_i of a share)
    w = jnp.asarray(team.live, float)
    n = team.a.shape[0]
    idx = jnp.arange(n)
    is_last = (idx == jnp.max(jnp.where(w > 0, idx, -1)))[:, None]
    share = team.m_L * team.g / jnp.maximum(jnp.sum(w), 1)
    fixed = (w * share + (1 - w) * LEFT_OUT_FORCE)[:, None] * team.a
    rest = F - jnp.sum(jnp.where(is_last, 0.0, fixed), axis=0)
    return jnp.where(is_last, rest, fixed)


def min_norm(F, team: Team):
    """Weighted minimum-norm split that keeps each cable near its nominal direction.

    Minimises sum_i w |(I - a_i a_i') t_i|^2 + (a_i . t_i)^2 subject to sum_i t_i = F.
    The optimum is t_i = W_i^-1 lambda with W_i^-1 = (I - a_i a_i')/w + a_i a_i' and
    lambda = (sum_i W_i^-1)^-1 F: O(n) with one 3 x 3 solve. w = 1 gives the equal split
    F/n, which minimises sum |t_i|^2 but gives every cable the same direction, so every
    desired UAV position x_id is the same point above the load: a degenerate formation
    (the ring's cables then go slack). Large w loads each cable along its a_i and keeps
    the formation; the default is 10.

    Parameters
    ----------
    F : jax.Array
        (3,) the total cable force to split, N (the negative of the load's virtual control).
    team : Team
        Nominal directions, load mass, gravity, the min-norm weight and the live agents.
    """
    a = team.a
    aa = a[:, :, None] * a[:, None, :]
    Winv = (jnp.eye(3) - aa) / team.weight + aa
    if team.live is not None:
        # over the live agents only; a left-out agent gets the token LEFT_OUT_FORCE along a_i
        # (a weight w_i in (0, 1) scales its W_i^-1: its share is handed over gradually)
        w = jnp.asarray(team.live, float)
        Winv = w[:, None, None] * Winv
        token = ((1 - w) * LEFT_OUT_FORCE)[:, None] * a
        lam = _solve3(jnp.sum(Winv, axis=0), F - jnp.sum(token, axis=0))
        return jnp.sum(Winv * lam, axis=-1) + token
    lam = _solve3(jnp.sum(Winv, axis=0), F)
    return jnp.sum(Winv * lam, axis=-1)


METHODS = {"paper": paper, "min-norm": min_norm}  # the built-in entries of the registry
