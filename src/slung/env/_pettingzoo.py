"""PettingZoo's ``ParallelEnv`` over the functional environment, numpy in and out:
:class:`SlungParallelEnv`, for learners outside JAX.

Agents ``uav_0 .. uav_{n-1}`` act at once. Each observes its row of the ``local`` observation
(``23 + 4 (n - 1)``, float64) and acts with its row of the action (4, clipped to its
``action_space``); every agent gets the team's reward (the task is cooperative).
``terminations`` is a failed run status, ``truncations`` the episode's length; the episode is the
team's, so all agents end together and ``agents`` is then empty until ``reset`` (PettingZoo's
semantics: no auto-reset). ``state()`` is the ``global`` observation (6 + 17 n).
``reset(options={"params": trial})`` starts an episode from other per-trial data.
"""

from __future__ import annotations

import jax
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..sim import STATUS
from ..errors import ConfigError
from ._core import make


class SlungParallelEnv(ParallelEnv):
    """A slung scenario as a ``pettingzoo.ParallelEnv``.

    Parameters
    ----------
    scenario : Scenario or str
        As for :func:`slung.env.make`.
    action : str
        The action level (each agent's row of the ``(n, 4)`` action).
    params : slung.sim.Trial, optional
        The per-trial data the episodes run (default: the scenario's own).
    **kwargs
        The other arguments of :func:`slung.env.make` (not ``obs``: the observation is ``local``).

    Attributes
    ----------
    env : slung.env.Env
        the functional environment underneath
    possible_agents, agents : list of str
        every agent, and those in the running episode
    """

    metadata = {"name": "slung_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, scenario, action: str = "residual", params=None, **kwargs):
        if "obs" in kwargs:
            raise ConfigError("obs: each agent observes its row of the 'local' observation (no other choice here)")
        self.env = e = make(scenario, action, "local", **kwargs)
        self.render_mode = None
        self.possible_agents = [f"uav_{i}" for i in range(e.n)]
        self.agents = []
        self.observation_spaces = {a: spaces.Box(-np.inf, np.inf, e.obs_shape[1:], np.float64)
                                   for a in self.possible_agents}
        self.action_spaces = {a: spaces.Box(e.action_low[i], e.action_high[i], dtype=np.float64)
                              for i, a in enumerate(self.possible_agents)}
        self._params = e.default_params if params is None else params
        self._reset = jax.jit(e.reset)
        self._step = jax.jit(e.step_raw)
        self._state = None
        self._obs = None
        self._rng = np.random.default_rng()

    def observation_space(self, agent):
        """The agent's observation space (the same object each call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent):
        """The agent's action space (the same object each call)."""
        return self.action_spaces[agent]

    def _split(self, obs):
        self._obs = np.asarray(obs, np.float64)
        return {a: self._obs[i].copy() for i, a in enumerate(self.possible_agents)}

    def reset(self, seed=None, options=None):
        """``(observations, infos)`` at an episode's start, one entry per agent."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            for i, a in enumerate(self.possible_agents):
                self.action_spaces[a].seed(seed + i)
        if options and "params" in options:
            self._params = options["params"]
        key = jax.random.PRNGKey(int(self._rng.integers(2**31)))
        self._state, obs = self._reset(key, self._params)
        self.agents = list(self.possible_agents)
        return self._split(obs), {a: {} for a in self.agents}

    def step(self, actions):
        """``(observations, rewards, terminations, truncations, infos)``, one entry per agent."""
        if self._state is None or not self.agents:
            raise RuntimeError("step: call reset first (the episode has ended)")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions: no action for {', '.join(missing)}")
        a = np.stack([np.clip(np.asarray(actions[ag], np.float64).reshape(sp.shape), sp.low, sp.high)
                      for ag, sp in ((ag, self.action_spaces[ag]) for ag in self.possible_agents)])
        self._state, obs, reward, _, info = self._step(self._state, a, self._params)
        term, trunc = bool(info["terminated"]), bool(info["truncated"])
        status = STATUS[int(info["status"])]
        load_error, t = float(info["load_error"]), float(info["t"])
        agents = self.agents
        out = (self._split(obs), {ag: float(reward) for ag in agents}, {ag: term for ag in agents},
               {ag: trunc for ag in agents},
               {ag: {"status": status, "load_error": load_error, "t": t} for ag in agents})
        if term or trunc:
            self.agents = []
        return out

    def state(self):
        """The ``global`` observation (6 + 17 n) of the running episode's last step."""
        if self._obs is None:
            raise RuntimeError("state: call reset first")
        o = self._obs
        return np.concatenate([o[0, 17:23], o[:, :17].reshape(-1)])

    def render(self):
        """Nothing: the replay and video pages render slung's runs (see ``slung replay``)."""
        return None

    def close(self):
        """Nothing to release."""
