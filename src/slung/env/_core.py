"""The functional environment: a scenario's closed loop as pure ``reset`` and ``step``.

The step is the simulator's own control period (:func:`slung.sim.control_period`), the same
route :func:`slung.rollout` takes; nothing of the plant, the controller or the real-world stage
is rewritten here. The action enters through a wrapper around the scenario's controller that
reads it from the controller's memory (which the period carries through untouched by anything
else), so every action level runs the scenario's reference, sensing, real-world effects, plant,
status fold and metrics exactly as :func:`slung.simulate` does.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._config import Scenario
from .._grad import _carry0
from ..errors import ConfigError
from ..sim import OK, Carry, Trial, build, control_period

#: Action levels built, with the per-agent action's width.
ACTIONS = {"residual": 4, "ctbr": 4, "rotor": 4, "attitude": 8}
#: Action levels named by the design but not built yet (none now).
NOT_BUILT = ()
OBSERVATIONS = ("global", "local")

#: Default reward weights (see :func:`make`).
WEIGHTS = {"tracking": 1.0, "effort": 1e-3, "slack": 0.1, "tilt": 0.1, "failure": 10.0}

_SLACK_TOL = 1e-6  # a cable is slack when shorter than (1 - tol) of its length


class EnvState(NamedTuple):
    """What :meth:`Env.step` carries from one control period to the next (a pytree).

    Attributes
    ----------
    carry : slung.sim.Carry
        the simulator's carry (plant state, controller memory, status, metrics, world state)
    k : jax.Array
        () int, control periods since the episode's start
    tension : jax.Array
        (n,) cable tensions of the last period (at its start, under its inputs), N; zero at reset
    """

    carry: Carry
    k: Any
    tension: Any


@dataclasses.dataclass(frozen=True)
class _ActionController:
    """The scenario's controller with an action applied; memory is ``(inner memory, action)``.

    ``residual``: (n, 4) added to the controller's thrust (N) and body torques (N m).
    ``ctbr``: (n, 4) collective thrust (N) and body rates (rad/s), the rates tracked by the
    attitude law's rate part (``tau = -K_d s - beta sat(gamma s)``, ``s = Omega - Omega_cmd``).
    ``rotor``: (n, 4) rotor thrusts (N) through the X layout of ``[actuators]``.
    ``attitude``: (n, 8) collective thrust (N), desired attitude q_d (4, scalar first, normalised
    here; a zero quaternion is the identity) and desired body rates w_d (3, rad/s, the attitude
    loop's feed-forward) through the scenario's attitude law, ``law(q, w, q_d, w_d, 0, J, gains)``
    as the hierarchical controller calls it.
    The inner controller always runs: its reference signals are logged and its integrals kept.
    """

    inner: Callable
    level: str
    M: Any = None  # (4, 4) rotor thrusts -> [f, tau] (rotor level)
    law: Callable | None = None  # the attitude law (attitude level)

    def __call__(self, t, s, ref, p, memory):
        mem, a = memory
        u, mem2, out = self.inner(t, s, ref, p, mem)
        if self.level == "residual":
            u = u._replace(f=u.f + a[:, 0], tau=u.tau + a[:, 1:])
        elif self.level == "ctbr":
            g = p.gains
            sl = s.w - a[:, 1:]
            u = u._replace(f=a[:, 0], tau=-g.Kd * sl - g.beta * jnp.clip(g.gamma * sl, -1.0, 1.0))
        elif self.level == "attitude":
            q_d, w_d = a[:, 1:5], a[:, 5:8]
            nq = jnp.linalg.norm(q_d, axis=-1, keepdims=True)
            q_d = jnp.where(nq > 1e-12, q_d / jnp.maximum(nq, 1e-12), jnp.array([1.0, 0.0, 0.0, 0.0]))
            gains = p.gains if p.attitude is None else p.attitude
            u = u._replace(f=a[:, 0], tau=self.law(s.q, s.w, q_d, w_d, jnp.zeros_like(w_d), p.J, gains))
        else:  # rotor
            w = jnp.einsum("ij,nj->ni", self.M, a)
            u = u._replace(f=w[:, 0], tau=w[:, 1:])
        return u, (mem2, a), out


def _weights(weights: dict | None) -> dict:
    w = dict(WEIGHTS)
    for k, v in (weights or {}).items():
        if k not in WEIGHTS:
            raise ConfigError(f"weights.{k}: unknown reward weight (known: {', '.join(WEIGHTS)})")
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ConfigError(f"weights.{k}: expected a number (got {v!r})") from None
        if not np.isfinite(v) or v < 0:
            raise ConfigError(f"weights.{k}: must be a finite number >= 0 (got {v})")
        w[k] = v
    return w


def _tilt(q):
    """1 - cos(tilt) per agent: 1 - (body z axis' vertical component)."""
    return 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2)


class Env:
    """A scenario as a functional environment (built by :func:`make`; see there).

    Attributes
    ----------
    n : int
        team size (agents)
    action : str
        the action level
    obs : str
        the observation kind
    action_shape : tuple
        ``(n, 4)``, ``(n, 8)`` for ``attitude``
    obs_shape : tuple
        ``(6 + 17 n,)`` for ``global``, ``(n, 23 + 4 (n - 1))`` for ``local``
    weights : dict
        the reward weights
    default_params : slung.sim.Trial
        the scenario's own per-trial data (the episode's length is its ``sim.n_steps``)
    dt : float
        the control period, s (one environment step)
    action_low, action_high : numpy.ndarray
        (n, 4) or (n, 8) bounds a bounded action space uses (the Gymnasium adapter clips to them; the
        functional step applies any action as given)
    """

    def __init__(self, scenario: Scenario, action: str = "residual", obs: str = "global",
                 weights: dict | None = None, episode_length: int | None = None, neighbour_radius: float = 2.0,
                 lanes: bool = True, **plugins):
        if not isinstance(scenario, Scenario):
            raise ConfigError(f"scenario: expected a slung.Scenario (got {type(scenario).__name__})")
        if action not in ACTIONS:
            extra = f"; {action!r} is not built yet" if action in NOT_BUILT else ""
            raise ConfigError(f"action: unknown action level {action!r} (built: {', '.join(ACTIONS)}){extra}")
        if obs not in OBSERVATIONS:
            raise ConfigError(f"obs: unknown observation {obs!r} (known: {', '.join(OBSERVATIONS)})")
        b = build(scenario, **plugins)
        n = int(b.plant.L.shape[0])
        if episode_length is None:
            episode_length = b.n_steps
        if isinstance(episode_length, bool) or not isinstance(episode_length, (int, np.integer)) or episode_length < 1:
            raise ConfigError(f"episode_length: expected a whole number of control periods >= 1 (got {episode_length!r})")
        gains = getattr(b.control, "gains", None)
        if action == "ctbr" and not all(hasattr(gains, f) for f in ("Kd", "beta", "gamma")):
            raise ConfigError("action: 'ctbr' needs a controller whose gains have the attitude law's Kd, beta and "
                              "gamma (the hierarchical controller's)")
        law = getattr(b.controller, "attitude", None)
        has_law = callable(law) and all(hasattr(b.control, f) for f in ("gains", "J", "attitude"))
        if action == "attitude" and not has_law:
            raise ConfigError("action: 'attitude' needs a controller with an attitude law and its gains (the "
                              "hierarchical controller's)")
        M = None
        if action == "rotor":
            from ..world._actuators import allocation_matrix

            act = scenario.actuators
            M = jnp.asarray(allocation_matrix(act.arm_length, act.torque_coefficient))
        self.scenario, self.n, self.action, self.obs = scenario, n, action, obs
        self.weights = _weights(weights)
        self.neighbour_radius = float(neighbour_radius)
        self.dt = float(b.dt)
        self._static, self._plugins = b.static, plugins
        inner = b.controller
        if lanes:
            from ..control import _lanes as control_lanes
            from ..sim._batching import _lane_last_controller

            if control_lanes.supports(inner):
                fast = _lane_last_controller(inner)
                inner = lambda *args: fast(*args)[0]  # noqa: E731  (the row's check runs in control_period)
        self._b = b._replace(controller=_ActionController(inner, action, M, law if action == "attitude" else None))
        self._period = control_period(self._b, lanes=bool(lanes))
        self.lanes = bool(lanes)
        tr = b.trial()
        self.default_params: Trial = tr._replace(sim=tr.sim._replace(n_steps=np.asarray(int(episode_length))))
        self.action_shape = (n, ACTIONS[action])
        d_local = 23 + 4 * (n - 1)
        self.obs_shape = (6 + 17 * n,) if obs == "global" else (n, d_local)
        m, g = np.asarray(b.plant.m, float), float(b.plant.g)
        share = (m + float(b.plant.m_L) / n) * g  # each agent's hover thrust
        if action == "residual":
            hi = np.stack([m * g, *(0.05 * m * g,) * 3], -1)
            lo = -hi
        elif action == "ctbr":
            hi = np.stack([2.5 * share, *(np.full(n, 2 * np.pi),) * 3], -1)
            lo = np.stack([np.zeros(n), *(np.full(n, -2 * np.pi),) * 3], -1)
        elif action == "attitude":
            hi = np.concatenate([2.5 * share[:, None], np.ones((n, 4)), np.full((n, 3), 2 * np.pi)], -1)
            lo = np.concatenate([np.zeros((n, 1)), -np.ones((n, 4)), np.full((n, 3), -2 * np.pi)], -1)
        else:
            hi = np.tile((2.5 * share / 4)[:, None], (1, 4))
            lo = np.zeros((n, 4))
        self.action_low, self.action_high = lo, hi

    # -- the functional interface ------------------------------------------------------------

    def reset(self, key, params: Trial):
        """``(state, obs)`` at the episode's start: the params' initial state and memory.

        ``key`` is accepted for the interface's sake; the start is the params' own (draw another
        params pytree per episode for randomised starts)."""
        del key
        carry = _carry0(self._b, params)
        carry = carry._replace(memory=(carry.memory, jnp.zeros(self.action_shape)))
        state = EnvState(carry, jnp.asarray(0), jnp.zeros(self.n))
        return state, self._observe(state, params)[0]

    def step(self, key, state: EnvState, action, params: Trial):
        """``(state, obs, reward, done, info)``: one control period with ``action`` applied.

        When ``done`` the returned state and obs are those of a fresh episode (``reset(key,
        params)``); the finished episode's last observation is ``info["final_obs"]``."""
        new, obs, reward, done, info = self.step_raw(state, action, params)
        s0, o0 = self.reset(key, params)
        pick = lambda a, b: jnp.where(done, a, b)  # noqa: E731
        state = jax.tree_util.tree_map(pick, s0, new)
        info = dict(info, final_obs=obs)
        return state, pick(o0, obs), reward, done, info

    def step_raw(self, state: EnvState, action, params: Trial):
        """:meth:`step` without the auto-reset (what a Gymnasium-style caller wants)."""
        a = jnp.broadcast_to(jnp.asarray(action, float), self.action_shape)
        c = state.carry
        mem = c.memory[0]
        c, row, _, _ = self._period(c._replace(memory=(mem, a)), state.k, params)
        c = c._replace(memory=(c.memory[0], jnp.zeros(self.action_shape)))
        new = EnvState(c, state.k + 1, row.T)
        obs, e_L = self._observe(new, params)
        failed = c.flags.status != OK
        truncated = new.k >= params.sim.n_steps
        s = c.state
        r = jnp.linalg.norm(s.x - s.x_L[None, :], axis=-1)
        slack = jnp.sum(r < params.plant.L * (1.0 - _SLACK_TOL))
        w = self.weights
        terms = {"tracking": jnp.sum(e_L ** 2), "effort": jnp.sum(a ** 2), "slack": slack.astype(float),
                 "tilt": jnp.sum(_tilt(s.q)), "failure": failed.astype(float)}
        reward = -sum(w[k] * terms[k] for k in WEIGHTS)
        info = {"status": c.flags.status, "t": new.k * self.dt, "load_error": jnp.sqrt(terms["tracking"]),
                "terminated": failed, "truncated": truncated & ~failed, "slack_cables": slack,
                "episode_step": new.k}
        return new, obs, reward, failed | truncated, info

    def observe(self, state: EnvState, params: Trial):
        """The observation of ``state`` (what :meth:`reset` and :meth:`step` return with it)."""
        return self._observe(state, params)[0]

    def terminal(self, state: EnvState, params: Trial):
        """() bool: whether ``state`` ends its episode (a failed run status, or the episode's
        length reached), the ``done`` that :meth:`step_raw` returns with it."""
        return (state.carry.flags.status != OK) | (state.k >= params.sim.n_steps)

    def _observe(self, state: EnvState, params: Trial):
        s = state.carry.state
        t = state.k * self.dt
        # the reference and its rate alone (one tangent: its four derivatives cost as much as a step)
        fn = self._b.reference
        x_Ld, v_Ld = jax.jvp(lambda tt: fn(tt, params.ref), (jnp.asarray(t, float),), (jnp.ones((), float),))
        e_L, ev_L = s.x_L - x_Ld, s.v_L - v_Ld
        d = s.x_L[None, :] - s.x
        direction = d / jnp.maximum(jnp.linalg.norm(d, axis=-1, keepdims=True), 1e-12)
        own = jnp.concatenate([s.x - s.x_L[None, :], s.v, s.q, s.w, direction, state.tension[:, None]], -1)
        if self.obs == "global":
            return jnp.concatenate([e_L, ev_L, own.reshape(-1)]), e_L
        n = self.n
        load = jnp.concatenate([jnp.broadcast_to(e_L, (n, 3)), jnp.broadcast_to(ev_L, (n, 3))], -1)
        others = (np.arange(n)[:, None] + np.arange(1, n)[None, :]) % n  # (n, n-1): the others, in order
        x = jnp.asarray(s.x)  # (params closed over as numpy constants keep a reset state numpy)
        rel = x[others] - x[:, None, :]  # (n, n-1, 3)
        near = jnp.linalg.norm(rel, axis=-1, keepdims=True) <= self.neighbour_radius
        nb = jnp.concatenate([jnp.where(near, rel, 0.0), near.astype(float)], -1).reshape(n, -1)
        return jnp.concatenate([own, load, nb], -1), e_L

    # -- params ------------------------------------------------------------------------------

    def sample_params(self, random: dict, episodes: int, seed: int = 0) -> Trial:
        """Per-episode params drawn from a sweep's ``[random]`` distributions, stacked.

        ``random`` is the sweep spec's ``[random]`` table as a dict, e.g. ``{"load.mass":
        {"dist": "uniform", "low": 0.8, "high": 1.2, "relative": True}}``; episode k gets trial k's
        draw of a sweep of this scenario with that ``seed`` (the same numbers, from
        ``SeedSequence(seed, spawn_key=(k, 0))``). Drawn on the host, once: pass lane or episode
        ``k``'s slice to :meth:`reset` and :meth:`step` (a leading axis of ``episodes``).
        A draw the scenario schema rejects is a ConfigError naming the episode."""
        from ..sweep._sampling import trial
        from ..sweep._spec import load_spec

        if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
            raise ConfigError(f"episodes: expected a whole number >= 1 (got {episodes!r})")
        spec = load_spec({"base": self.scenario.model_dump(exclude_none=True), "random": dict(random),
                          "trials": int(episodes), "seed": seed})
        scenarios = []
        for k in range(int(episodes)):
            t = trial(spec, k)
            if t.scenario is None:
                raise ConfigError(f"random: episode {k}: {t.error}")
            scenarios.append(t.scenario)
        return self.params(scenarios)

    def params(self, scenarios) -> Trial:
        """Per-trial data of scenarios sharing this environment's static parts, stacked on a
        leading axis (one per episode or lane): domain randomisation as data.

        Each keeps this environment's episode length."""
        trials = []
        for i, sc in enumerate(scenarios):
            bi = build(sc, **self._plugins)
            if bi.static != self._static:
                raise ConfigError(f"scenarios[{i}]: differs from the environment's scenario in a static part "
                                  "(team size, models, control period, substeps)")
            tr = bi.trial()
            trials.append(tr._replace(sim=tr.sim._replace(n_steps=self.default_params.sim.n_steps)))
        if not trials:
            raise ConfigError("scenarios: empty")
        try:
            return jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(y) for y in x]), *trials)
        except ValueError:
            raise ConfigError("scenarios: their per-trial data differ in structure or shape") from None


def make(scenario, action: str = "residual", obs: str = "global", *, weights: dict | None = None,
         episode_length: int | None = None, neighbour_radius: float = 2.0, lanes: bool = True,
         **plugins) -> Env:
    """A functional environment for ``scenario``: pure ``reset`` and ``step``, jit- and vmap-able.

    ``env.reset(key, params) -> (state, obs)``;
    ``env.step(key, state, action, params) -> (state, obs, reward, done, info)``, with auto-reset
    when ``done``. ``params`` is a :class:`slung.sim.Trial` (``env.default_params``, or
    ``env.params([scenario, ...])`` stacked for a batch). One step is one control period.

    Parameters
    ----------
    scenario : Scenario or str
        A :class:`slung.Scenario` or a built-in scenario's name.
    action : str
        ``"residual"`` (default): (n, 4) per agent, added to the hierarchical controller's
        thrust (N) and body torques (N m); a zero action is the scenario's own closed loop.
        ``"ctbr"``: (n, 4) collective thrust (N) and body rates (rad/s), the rates tracked by the
        attitude law's rate part. ``"rotor"``: (n, 4) rotor thrusts (N) in the X layout of the
        scenario's ``[actuators]`` (arm length, torque coefficient). ``"attitude"``: (n, 8)
        collective thrust (N), desired attitude quaternion (4, scalar first, normalised) and
        desired body rates (3, rad/s; zero for a plain attitude set-point) through the scenario's
        attitude law (the hierarchical controller's attitude loop).
    obs : str
        ``"global"`` (default): one vector, the load's position and velocity error against the
        reference (6), then per agent its position relative to the load, velocity, quaternion,
        body rates, unit cable direction (UAV to load) and the last period's tension (17 each).
        ``"local"``: (n, 23 + 4 (n - 1)), per agent its own 17, the load's errors (6) and every
        other agent's relative position with a flag, zeroed beyond ``neighbour_radius`` m.
    weights : dict, optional
        Reward weights; the reward is minus the sum of ``tracking`` x |x_L - x_Ld|^2 (m^2),
        ``effort`` x |action|^2 (the action in its SI units), ``slack`` x the number of slack
        cables (shorter than their length), ``tilt`` x sum of (1 - cos tilt), ``failure`` x 1 on a
        failed status; each at the period's end. Defaults: :data:`WEIGHTS`.
    episode_length : int, optional
        Control periods per episode (default: the scenario's ``sim.duration / sim.control_dt``).
        An episode also ends on a failed run status (``diverged``, ``lcp_failed``,
        ``event_limit``): ``info["terminated"]``; the time limit is ``info["truncated"]``.
    neighbour_radius : float
        m, for ``obs="local"``.
    lanes : bool
        Under ``vmap``, run the plant and the built-in hierarchical controller lane-last, as
        the simulator's batched programs do (the same equations on contiguous lanes; default).
        ``False``: the plain ``vmap`` of the unbatched step. Unbatched the two are one program.
    **plugins
        ``controller``, ``allocation``, ``reference``, ``cables``, ``attitude``, as for
        :func:`slung.simulate`.
    """
    if isinstance(scenario, str):
        from .. import scenarios as _scenarios

        scenario = _scenarios.get(scenario)
    return Env(scenario, action, obs, weights, episode_length, neighbour_radius, lanes, **plugins)
