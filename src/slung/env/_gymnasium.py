"""A Gymnasium adapter over the functional environment: one episode at a time, numpy in and out.

Gymnasium's semantics: ``step`` returns ``(obs, reward, terminated, truncated, info)`` and does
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
