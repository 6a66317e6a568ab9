"""Gymnasium adapters over the functional environment, numpy in and out: :class:`SlungEnv` (one
episode at a time) and :class:`SlungVectorEnv` (lanes of one jitted ``vmap``).

:class:`SlungEnv` has Gymnasium's semantics: ``step`` returns ``(obs, reward, terminated, truncated, info)`` and does
not reset; the caller calls ``reset``. ``terminated`` is a failed run status (``diverged``,
``lcp_failed``, ``event_limit``), ``truncated`` the episode's length. Actions are clipped to
``action_space`` (the bounds of :class:`slung.env.Env`), observations are float64.
``reset(options={"params": trial})`` starts an episode from other per-trial data (a
:class:`slung.sim.Trial` of the same structure, e.g. one lane of ``env.params([...])``).
"""

from __future__ import annotations

import gymnasium
import jax
import numpy as np
from gymnasium import spaces

from ..sim import STATUS
from ._core import make


class SlungEnv(gymnasium.Env):
    """A slung scenario as a ``gymnasium.Env`` (arguments as for :func:`slung.env.make`)."""

    metadata = {"render_modes": []}

    def __init__(self, scenario, action: str = "residual", obs: str = "global", **kwargs):
        self.env = make(scenario, action, obs, **kwargs)
        e = self.env
        self.action_space = spaces.Box(e.action_low, e.action_high, dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=e.obs_shape, dtype=np.float64)
        self._reset = jax.jit(e.reset)
        self._step = jax.jit(e.step_raw)
        self._params = e.default_params
        self._state = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if options and "params" in options:
            self._params = options["params"]
        key = jax.random.PRNGKey(int(self.np_random.integers(2**31)))
        self._state, obs = self._reset(key, self._params)
        return np.asarray(obs, np.float64), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("step: call reset first")
        a = np.clip(np.asarray(action, np.float64).reshape(self.action_space.shape), self.action_space.low,
                    self.action_space.high)
        self._state, obs, reward, _, info = self._step(self._state, a, self._params)
        info = {k: np.asarray(v) for k, v in info.items()}
        info["status"] = STATUS[int(info["status"])]
        return (np.asarray(obs, np.float64), float(reward), bool(info["terminated"]), bool(info["truncated"]), info)


class SlungVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` lanes of a slung scenario as a ``gymnasium.vector.VectorEnv``: one jitted
    ``vmap`` of the functional step (arguments as for :func:`slung.env.make`).

    Autoreset mode ``SAME_STEP``: a lane that ends returns its next episode's first observation,
    its last one in ``infos["final_obs"]`` (masked by ``infos["_final_obs"]``). ``params``, a
    stacked :class:`slung.sim.Trial` with a leading axis of ``num_envs`` (``env.params([...])``,
    ``env.sample_params(...)``), gives each lane its own world; default: the scenario's own on
    every lane. ``infos`` also holds ``status`` (indices into :data:`slung.STATUS`) and
    ``load_error`` (m) per lane.
    """

    metadata = {"render_modes": [], "autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP}

    def __init__(self, scenario, num_envs: int, action: str = "residual", obs: str = "global", params=None,
                 **kwargs):
        from ..errors import ConfigError

        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ConfigError(f"num_envs: expected a whole number >= 1 (got {num_envs!r})")
        self.env = e = make(scenario, action, obs, **kwargs)
        self.num_envs = int(num_envs)
        self.single_action_space = spaces.Box(e.action_low, e.action_high, dtype=np.float64)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=e.obs_shape, dtype=np.float64)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        if params is None:
            params = jax.tree_util.tree_map(
                lambda x: np.broadcast_to(np.asarray(x), (self.num_envs,) + np.shape(x)).copy(), e.default_params)
        lead = {np.shape(x)[0] if np.ndim(x) else None for x in jax.tree_util.tree_leaves(params)}
        if lead != {self.num_envs}:
            raise ConfigError(f"params: expected a leading axis of num_envs = {self.num_envs} on every leaf")
        self._params = params
        self._reset = jax.jit(jax.vmap(e.reset))
        self._step = jax.jit(jax.vmap(e.step))
        self._state = None
        self._key = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if options and "params" in options:
            self._params = options["params"]
        self._key = jax.random.PRNGKey(int(self.np_random.integers(2**31)))
        self._key, sub = jax.random.split(self._key)
        self._state, obs = self._reset(jax.random.split(sub, self.num_envs), self._params)
        return np.asarray(obs, np.float64), {}

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("step: call reset first")
        a = np.clip(np.asarray(actions, np.float64).reshape(self.action_space.shape), self.action_space.low,
                    self.action_space.high)
        self._key, sub = jax.random.split(self._key)
        self._state, obs, reward, done, info = self._step(jax.random.split(sub, self.num_envs), self._state, a,
                                                          self._params)
        done = np.asarray(done)
        infos = {"status": np.asarray(info["status"]), "load_error": np.asarray(info["load_error"]),
                 "final_obs": np.asarray(info["final_obs"], np.float64), "_final_obs": done}
        return (np.asarray(obs, np.float64), np.asarray(reward, np.float64), np.asarray(info["terminated"]),
                np.asarray(info["truncated"]), infos)
