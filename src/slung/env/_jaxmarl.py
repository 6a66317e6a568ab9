"""JaxMARL's ``MultiAgentEnv`` over the functional environment: :class:`SlungMultiAgentEnv`.

Agents ``uav_0 .. uav_{n-1}``. Each observes its row of the ``local`` observation
(``23 + 4 (n - 1)``) and acts with its row of the action (4, at the environment's action level);
the task is cooperative, so every agent gets the team's reward. ``dones`` holds each agent's done
(the team's: one team, one episode) and ``"__all__"``. ``infos`` holds per-agent arrays of shape
``(n,)`` (``status``, ``load_error``, ``terminated``, ``truncated``, ``episode_step``), the shape
JaxMARL's ``LogWrapper`` and its IPPO/MAPPO baselines reshape to the number of actors.
JaxMARL's environments take no params, so the per-trial data are fixed at construction
(``params=``; default the scenario's own); ``step`` is JaxMARL's own (its auto-reset around
:meth:`SlungMultiAgentEnv.step_env`). Actions are applied as given (no clipping).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jaxmarl.environments.multi_agent_env import MultiAgentEnv
from jaxmarl.environments.spaces import Box

from ..errors import ConfigError
from ._core import make

_INFO = ("status", "load_error", "terminated", "truncated", "episode_step")


class SlungMultiAgentEnv(MultiAgentEnv):
    """A slung scenario as a ``jaxmarl.environments.multi_agent_env.MultiAgentEnv``.

    Parameters
    ----------
    scenario : Scenario or str
        As for :func:`slung.env.make`.
    action : str
        The action level (each agent's row of the ``(n, 4)`` action).
    params : slung.sim.Trial, optional
        The per-trial data every episode runs (default: the scenario's own).
    **kwargs
        The other arguments of :func:`slung.env.make` (not ``obs``: the observation is ``local``).

    Attributes
    ----------
    env : slung.env.Env
        the functional environment underneath
    params : slung.sim.Trial
        the per-trial data
    agents : list of str
        ``uav_0`` .. ``uav_{n-1}``
    num_agents : int
        n
    """

    def __init__(self, scenario, action: str = "residual", params=None, **kwargs):
        if "obs" in kwargs:
            raise ConfigError("obs: each agent observes its row of the 'local' observation (no other choice here)")
        self.env = e = make(scenario, action, "local", **kwargs)
        super().__init__(num_agents=e.n)
        self.agents = [f"uav_{i}" for i in range(e.n)]
        self.params = e.default_params if params is None else params
        self.observation_spaces = {a: Box(-jnp.inf, jnp.inf, e.obs_shape[1:], jnp.float64) for a in self.agents}
        self.action_spaces = {a: Box(jnp.asarray(e.action_low[i]), jnp.asarray(e.action_high[i]), e.action_shape[1:],
                                     jnp.float64) for i, a in enumerate(self.agents)}

    def _split(self, obs):
        return {a: obs[i] for i, a in enumerate(self.agents)}

    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key):
        """``(obs, state)`` at the episode's start."""
        state, obs = self.env.reset(key, self.params)
        return self._split(obs), state

    def step_env(self, key, state, actions):
        """``(obs, state, rewards, dones, infos)``: one control period, no auto-reset."""
        a = jnp.stack([jnp.asarray(actions[ag], float) for ag in self.agents])
        new, obs, reward, done, info = self.env.step_raw(state, a, self.params)
        n = self.num_agents
        rewards = {ag: reward for ag in self.agents}
        dones = {**{ag: done for ag in self.agents}, "__all__": done}
        infos = {k: jnp.broadcast_to(info[k], (n,)) for k in _INFO}
        return self._split(obs), new, rewards, dones, infos

    def get_obs(self, state):
        """Each agent's observation of ``state``."""
        return self._split(self.env.observe(state, self.params))

    @property
    def agent_classes(self) -> dict:
        """``{"uav": agents}``: one class of agent."""
        return {"uav": list(self.agents)}

    @property
    def name(self) -> str:
        """``slung-<scenario name>``."""
        return f"slung-{self.env.scenario.name}"

    def world_state(self, state):
        """The ``global`` observation of ``state`` (6 + 17 n), a centralised critic's input."""
        o = self.env.observe(state, self.params)
        return jnp.concatenate([o[0, 17:23], o[:, :17].reshape(-1)])
