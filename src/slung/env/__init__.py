"""A learning environment: a scenario's closed loop as a vectorised JAX environment.

:func:`make` gives a functional environment (pure ``reset(key, params)`` and ``step(key, state,
action, params)``, jit- and vmap-able, auto-reset inside ``step``) built from any scenario: the
team, the payload, the real-world models and faults are the scenario's, and ``params`` is its
per-trial data (:class:`slung.sim.Trial`), so domain randomisation is another params pytree
per episode or lane (:meth:`Env.params` from scenarios, :meth:`Env.sample_params` from a sweep's
``[random]`` table, with the sweep's own per-trial streams). :func:`gymnasium` wraps one environment as a
``gymnasium.Env`` (numpy in and out); :func:`gymnax`, :func:`jaxmarl` and :func:`pettingzoo` wrap
it in those libraries' interfaces (gymnax's single-agent ``Environment`` and JaxMARL's
``MultiAgentEnv``, both jit- and vmap-able; PettingZoo's ``ParallelEnv``, numpy in and out).

Action levels: ``residual`` (an addition to the hierarchical controller's thrust and torques),
``ctbr`` (collective thrust and body rates through the attitude law's rate part), ``rotor``
(four rotor thrusts), ``attitude`` (collective thrust, desired attitude and desired body rates
through the scenario's attitude law, eight numbers per agent).

``gymnasium(..., num_envs=B)`` is a ``gymnasium.vector.VectorEnv`` over B lanes (same-step
autoreset). ``import slung.env`` imports none of these libraries; each adapter imports its own,
when called.
"""

from ._core import ACTIONS, NOT_BUILT, OBSERVATIONS, WEIGHTS, Env, EnvState, make


def gymnasium(scenario, action: str = "residual", obs: str = "global", *, num_envs: int | None = None, **kwargs):
    """One environment as a ``gymnasium.Env``, or ``num_envs`` lanes as a
    ``gymnasium.vector.VectorEnv`` (numpy in and out; see :mod:`slung.env._gymnasium`).

    Needs ``gymnasium`` (``pip install 'slung[env]'``). Arguments as for :func:`make`; the
    vector environment also takes ``params`` (stacked per-trial data, one lane each)."""
    if num_envs is None:
        from ._gymnasium import SlungEnv

        return SlungEnv(scenario, action=action, obs=obs, **kwargs)
    from ._gymnasium import SlungVectorEnv

    return SlungVectorEnv(scenario, num_envs, action=action, obs=obs, **kwargs)


def gymnax(scenario, action: str = "residual", obs: str = "global", **kwargs):
    """One environment as a gymnax ``Environment`` (the team as one agent; see
    :mod:`slung.env._gymnax`): ``step(key, state, action, params) -> (obs, state, reward, done,
    info)`` with gymnax's auto-reset, ``params`` slung's per-trial data.

    Needs ``gymnax`` (``pip install 'slung[env]'``). Arguments as for :func:`make`."""
    from ._gymnax import SlungGymnaxEnv

    return SlungGymnaxEnv(scenario, action=action, obs=obs, **kwargs)


def jaxmarl(scenario, action: str = "residual", *, params=None, **kwargs):
    """One environment as a JaxMARL ``MultiAgentEnv`` (agents ``uav_0`` ..; see
    :mod:`slung.env._jaxmarl`): ``reset(key) -> (obs, state)``, ``step(key, state, actions) ->
    (obs, state, rewards, dones, infos)``, dicts by agent, ``dones["__all__"]``.

    Needs ``jaxmarl`` (``pip install 'slung[env]'``). ``params`` fixes the per-trial data (default
    the scenario's own); the other arguments as for :func:`make`, the observation ``local``."""
    from ._jaxmarl import SlungMultiAgentEnv

    return SlungMultiAgentEnv(scenario, action=action, params=params, **kwargs)


def pettingzoo(scenario, action: str = "residual", *, params=None, **kwargs):
    """One environment as a PettingZoo ``ParallelEnv`` (agents ``uav_0`` .., numpy in and out; see
    :mod:`slung.env._pettingzoo`).

    Needs ``pettingzoo`` (``pip install 'slung[env]'``). ``params`` sets the per-trial data (default
    the scenario's own); the other arguments as for :func:`make`, the observation ``local``."""
    from ._pettingzoo import SlungParallelEnv

    return SlungParallelEnv(scenario, action=action, params=params, **kwargs)


__all__ = ["ACTIONS", "Env", "EnvState", "NOT_BUILT", "OBSERVATIONS", "WEIGHTS", "gymnasium", "gymnax", "jaxmarl",
           "make", "pettingzoo"]
