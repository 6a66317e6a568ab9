"""gymnax's single-agent interface over the functional environment: :class:`SlungGymnaxEnv`.

The team is one agent: the action is the whole ``(n, 4)`` action of :class:`slung.env.Env`, the
observation its ``global`` (or ``local``) observation, the reward the team's. gymnax's params are
slung's per-trial data (:class:`slung.sim.Trial`), so a batch of worlds is a ``vmap`` over stacked
params (``env.env.params([...])``, ``env.env.sample_params(...)``). gymnax's own ``step`` adds the
auto-reset around :meth:`SlungGymnaxEnv.step_env` (the functional step without it), so
``step(key, state, action, params)`` is :meth:`slung.env.Env.step`'s transition, in gymnax's order
``(obs, state, reward, done, info)``. Actions are applied as given (no clipping), as the
functional step does; ``action_space(params)`` carries the bounds.
"""

from __future__ import annotations

import jax.numpy as jnp
from gymnax.environments import spaces
from gymnax.environments.environment import Environment

from ._core import make


class SlungGymnaxEnv(Environment):
    """A slung scenario as a ``gymnax.environments.environment.Environment`` (jit- and vmap-able).

    Parameters
    ----------
    scenario : Scenario or str
        As for :func:`slung.env.make`.
    action : str
        The action level (as for :func:`slung.env.make`).
    obs : str
        ``"global"`` (default) or ``"local"``.
    **kwargs
        The other arguments of :func:`slung.env.make`.

    Attributes
    ----------
    env : slung.env.Env
        the functional environment underneath
    """

    def __init__(self, scenario, action: str = "residual", obs: str = "global", **kwargs):
        super().__init__()
        self.env = make(scenario, action, obs, **kwargs)

    @property
    def default_params(self):
        """The scenario's per-trial data (:attr:`slung.env.Env.default_params`)."""
        return self.env.default_params

    def step_env(self, key, state, action, params):
        """``(obs, state, reward, done, info)``: one control period, no auto-reset."""
        new, obs, reward, done, info = self.env.step_raw(state, action, params)
        return obs, new, reward, done, info

    def reset_env(self, key, params):
        """``(obs, state)`` at the episode's start (the params' own initial state)."""
        state, obs = self.env.reset(key, params)
        return obs, state

    def get_obs(self, state, params=None, key=None):
        """The observation of ``state``."""
        return self.env.observe(state, self.default_params if params is None else params)

    def is_terminal(self, state, params):
        """A failed run status, or the episode's length (``params.sim.n_steps``) reached."""
        return self.env.terminal(state, params)

    @property
    def name(self) -> str:
        """``slung-<scenario name>``."""
        return f"slung-{self.env.scenario.name}"

    @property
    def num_actions(self) -> int:
        """The action's size, ``n x 4`` (continuous)."""
        return int(self.env.action_shape[0] * self.env.action_shape[1])

    def action_space(self, params=None):
        """``Box(action_low, action_high, (n, 4), float64)``."""
        e = self.env
        return spaces.Box(jnp.asarray(e.action_low), jnp.asarray(e.action_high), e.action_shape, jnp.float64)

    def observation_space(self, params=None):
        """An unbounded ``Box`` of the observation's shape, float64."""
        return spaces.Box(-jnp.inf, jnp.inf, self.env.obs_shape, jnp.float64)
