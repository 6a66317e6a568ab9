"""Train a residual policy on paper-gusty with rejax's PPO, through slung's gymnax adapter.

    python examples/train_residual.py [--timesteps 200000] [--envs 32] [--rollout 64]
                                      [--episode 1000] [--bank 64] [--seed 0] [--out run.json]

The policy adds a correction to the hardware-fitted hierarchical controller's thrust and body
torques (``slung.env``'s ``residual`` level; a zero residual is paper-gusty's own closed loop).
The learner is rejax's PPO (``rejax.PPO``, a maintained JAX library built on gymnax's interface),
unchanged; what this example adds is the task around slung's gymnax environment
(:class:`ResidualTask`):

* the action is the flat (3 x 4) residual in [-1, 1], scaled to ``scale`` times the environment's
  bounds (+-m_i g of thrust, +-0.05 m_i g N m of torque), so that PPO's unit initial spread is a
  modest exploration around the controller;
* each episode flies one world drawn from a bank of ``bank`` paper-gusty draws (its own
  turbulence and sensor-noise seed, ``sim.seed``, and a payload mass +-20 % about the nominal,
  which the controller does not know), picked by the reset key: domain randomisation as data;
* the reward is slung's default (minus the squared load error, effort, slack, tilt and failure
  terms, ``slung.env.WEIGHTS``).

:func:`evaluate` flies a policy's mean action (no sampling) on given worlds and returns each
episode's return, status and largest load error; ``policy=None`` flies the zero residual, the
controller alone.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import spaces
from gymnax.environments.environment import Environment

import slung
import slung.env

#: paper-gusty's payload mass drawn +-20 % about its nominal (the controller keeps the nominal).
RANDOM = {"load.mass": {"dist": "uniform", "low": 0.8, "high": 1.2, "relative": True}}


@struct.dataclass
class TaskParams:
    """The worlds an episode is drawn from (a stacked ``slung.sim.Trial``) and the episode's length."""

    bank: object
    max_steps_in_episode: int = struct.field(pytree_node=False, default=1000)


@struct.dataclass
class TaskState:
    """slung's environment state and the index of the episode's world in the bank."""

    env_state: object
    world: jax.Array


class ResidualTask(Environment):
    """paper-gusty's residual level as a gymnax environment with a flat, normalised action.

    Parameters
    ----------
    scenario : str or Scenario
        The scenario (default ``paper-gusty``).
    episode : int
        Control periods per episode (1 ms each).
    bank : int
        Worlds drawn from :data:`RANDOM` (each with its own ``sim.seed``) for training.
    seed : int
        The draw's seed.
    scale : float
        The action's scale: a unit action is ``scale`` times the residual's bounds.
    """

    def __init__(self, scenario="paper-gusty", episode: int = 1000, bank: int = 64, seed: int = 0,
                 scale: float = 0.1):
        super().__init__()
        self.gym = slung.env.gymnax(scenario, action="residual", obs="global", episode_length=episode)
        self.env = self.gym.env
        self.episode = int(episode)
        self.scale = float(scale)
        self.half = jnp.asarray(self.scale * self.env.action_high)  # (n, 4), symmetric bounds
        self._params = TaskParams(self.draw(bank, seed), self.episode)

    def draw(self, worlds: int, seed: int):
        """``worlds`` paper-gusty draws of :data:`RANDOM` with ``seed`` (a stacked Trial)."""
        return jax.tree_util.tree_map(jnp.asarray, self.env.sample_params(RANDOM, worlds, seed))

    def with_bank(self, bank) -> TaskParams:
        """Params flying the worlds of ``bank`` (e.g. :meth:`draw` with a fresh seed)."""
        return TaskParams(bank, self.episode)

    @property
    def default_params(self) -> TaskParams:
        """The training bank."""
        return self._params

    def residual(self, action):
        """The physical residual (n, 4) of a flat normalised action (12,)."""
        return jnp.clip(action, -1.0, 1.0).reshape(self.env.action_shape) * self.half

    @staticmethod
    def _world(params, i):
        return jax.tree_util.tree_map(lambda x: x[i], params.bank)

    def step_env(self, key, state, action, params):
        """One control period of the episode's world, no auto-reset."""
        trial = self._world(params, state.world)
        obs, new, reward, done, info = self.gym.step_env(key, state.env_state, self.residual(action), trial)
        return obs, TaskState(new, state.world), reward, done, info

    def reset_env(self, key, params):
        """A world drawn from the bank by ``key``, at its start."""
        n = jax.tree_util.tree_leaves(params.bank)[0].shape[0]
        i = jax.random.randint(key, (), 0, n)
        obs, s = self.gym.reset_env(key, self._world(params, i))
        return obs, TaskState(s, i)

    def get_obs(self, state, params=None, key=None):
        """The global observation."""
        return self.env.observe(state.env_state, self._world(params or self._params, state.world))

    def is_terminal(self, state, params):
        """A failed status or the episode's length."""
        return self.env.terminal(state.env_state, self._world(params, state.world))

    @property
    def name(self) -> str:
        """``slung-residual-<scenario>``."""
        return f"slung-residual-{self.env.scenario.name}"

    @property
    def num_actions(self) -> int:
        """12 for three agents."""
        return int(np.prod(self.env.action_shape))

    def action_space(self, params=None):
        """``Box(-1, 1, (12,))``."""
        return spaces.Box(-1.0, 1.0, (self.num_actions,), jnp.float64)

    def observation_space(self, params=None):
        """The global observation's unbounded box."""
        return spaces.Box(-jnp.inf, jnp.inf, self.env.obs_shape, jnp.float64)


def _ppo():
    """rejax's PPO with its observation statistics in the observations' float64 (rejax makes them
    float32, which its update then promotes to float64 under JAX's x64 mode, a carry type error)."""
    from rejax import PPO
    from rejax.algos.algorithm import register_init
    from rejax.algos.mixins import RMSState

    class PPO64(PPO):
        @register_init
        def initialize_obs_rms_state(self, rng):
            shape = self.env.observation_space(self.env_params).shape
            return {"obs_rms_state": RMSState(mean=jnp.zeros(shape), var=jnp.ones(shape), count=jnp.asarray(1e-4))}

    return PPO64


def mean_action(algo, ts):
    """``act(obs) -> action``: the PPO policy's mean (normalised observations as in training)."""
    def act(obs):
        if algo.normalize_observations:
            obs = algo.normalize_obs(ts.obs_rms_state, obs)
        mean = algo.actor.apply(ts.actor_ts.params, obs[None], method=lambda m, o: m._action_dist(o).mean())
        return jnp.clip(mean[0], -1.0, 1.0)
    return act


def evaluate(task: ResidualTask, bank, act=None):
    """Fly every world of ``bank`` for one episode with ``act`` (``None``: the zero residual).

    Returns
    -------
    dict of numpy arrays, one entry per world
        ``return``, ``status`` (the last period's index into ``slung.STATUS``), ``max_error`` (the
        largest load error over the episode, m; infinite on a failed status).
    """
    env, T = task.env, task.episode
    zero = jnp.zeros(task.num_actions)

    def one(trial):
        s, obs = env.reset(jax.random.PRNGKey(0), trial)

        def body(c, _):
            s, obs, ret, emax, failed = c
            a = zero if act is None else act(obs)
            s, obs, r, done, info = env.step_raw(s, task.residual(a), trial)
            failed = failed | info["terminated"]
            live = ~failed  # periods after a failure are not counted
            return (s, obs, ret + jnp.where(live | info["terminated"], r, 0.0),
                    jnp.where(live, jnp.maximum(emax, info["load_error"]), emax), failed), info["status"]

        (s, obs, ret, emax, failed), status = jax.lax.scan(
            body, (s, obs, 0.0, 0.0, jnp.asarray(False)), None, T)
        return ret, jnp.max(status), jnp.where(failed, jnp.inf, emax)

    ret, status, emax = jax.jit(jax.vmap(one))(bank)
    return {"return": np.asarray(ret), "status": np.asarray(status), "max_error": np.asarray(emax)}


def train(timesteps: int = 200_000, envs: int = 32, rollout: int = 64, episode: int = 1000, bank: int = 64,
          seed: int = 0, eval_every: int | None = None, eval_worlds: int = 16, scale: float = 0.1,
          epochs: int = 4, minibatches: int = 4, hidden=(64, 64), learning_rate: float = 3e-4,
          gamma: float = 0.99):
    """Train rejax's PPO on :class:`ResidualTask`; return the task, the algorithm, its train state
    and the learning curve.

    The curve is the mean return of the policy's mean action over ``eval_worlds`` fixed worlds of
    the training bank, before training and every ``eval_every`` environment steps (default: every
    iteration, ``envs x rollout`` steps); its first point is the untrained policy's. The same
    program flies the zero residual on those worlds (``curve_zero``, the controller alone).

    Parameters
    ----------
    timesteps, envs, rollout : int
        PPO's total environment steps, parallel environments and steps per rollout.
    episode, bank, seed, scale
        As for :class:`ResidualTask` (``seed`` also seeds PPO).
    eval_every, eval_worlds : int
        The curve's spacing (environment steps) and its worlds.
    epochs, minibatches, hidden, learning_rate, gamma
        PPO's settings.

    Returns
    -------
    dict
        ``task``, ``algo``, ``ts`` (rejax's train state), ``steps`` and ``curve`` (numpy arrays),
        ``curve_zero`` (the zero residual's mean return on the curve's worlds), ``train_s`` (wall seconds of the jitted training, compile included).
    """
    PPO = _ppo()
    task = ResidualTask(episode=episode, bank=bank, seed=seed, scale=scale)
    eval_every = envs * rollout if eval_every is None else int(eval_every)
    algo = PPO.create(env=task, env_params=task.default_params, num_envs=envs, num_steps=rollout,
                      total_timesteps=int(timesteps), eval_freq=eval_every, num_epochs=epochs,
                      num_minibatches=minibatches, learning_rate=learning_rate, gamma=gamma,
                      max_grad_norm=0.5, normalize_observations=True, normalize_rewards=True,
                      agent_kwargs={"hidden_layer_sizes": tuple(hidden), "activation": "tanh"})
    worlds = jax.tree_util.tree_map(lambda x: x[:eval_worlds], task.default_params.bank)
    env = task.env

    def curve_point(algo, ts, rng):
        act = mean_action(algo, ts)

        def one(trial, on):  # on = 0 flies the zero residual in the same program
            s, obs = env.reset(rng, trial)

            def body(c, _):
                s, obs, ret = c
                s, obs, r, done, info = env.step_raw(s, task.residual(on * act(obs)), trial)
                return (s, obs, ret + r), None
            return jax.lax.scan(body, (s, obs, 0.0), None, task.episode)[0][2]
        both = jax.vmap(jax.vmap(one, (0, None)), (None, 0))(worlds, jnp.array([1.0, 0.0]))
        return jnp.mean(both, axis=1)  # (policy, controller alone)

    algo = algo.replace(eval_callback=curve_point)
    t0 = time.perf_counter()
    ts, curve = jax.block_until_ready(jax.jit(algo.train)(jax.random.PRNGKey(seed)))
    train_s = time.perf_counter() - t0
    curve = np.asarray(curve).reshape(-1, 2)
    steps = np.arange(len(curve)) * eval_every
    return {"task": task, "algo": algo, "ts": ts, "steps": steps, "curve": curve[:, 0],
            "curve_zero": float(curve[0, 1]), "train_s": train_s}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=200_000)
    ap.add_argument("--envs", type=int, default=32)
    ap.add_argument("--rollout", type=int, default=64)
    ap.add_argument("--episode", type=int, default=1000)
    ap.add_argument("--bank", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    r = train(a.timesteps, a.envs, a.rollout, a.episode, a.bank, a.seed)
    out = {"steps": r["steps"].tolist(), "curve": r["curve"].tolist(), "train_s": r["train_s"],
           "zero_return": r["curve_zero"]}
    print(json.dumps(out, indent=1))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
