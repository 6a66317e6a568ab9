"""A learning environment: a scenario's closed loop as a vectorised JAX environment.

:func:`make` gives a functional environment (pure ``reset(key, params)`` and ``step(key, state,
action, params)``, jit- and vmap-able, auto-reset inside ``step``) built from any scenario: the
team, the payload, the real-world models and faults are the scenario's, and ``params`` is its
per-trial data (:class:`slung.sim.Trial`), so domain randomisation is another params pytree
per episode or lane (:meth:`Env.params` from scenarios, :meth:`Env.sample_params` from a sweep's
``[random]`` table, with the sweep's own per-trial streams). :func:`gymnasium` wraps one environment as a
``gymnasium.Env`` (numpy in and out).

Action levels: ``residual`` (an addition to the hierarchical controller's thrust and torques),
``ctbr`` (collective thrust and body rates through the attitude law's rate part), ``rotor``
(four rotor thrusts). Not built yet: ``attitude`` (thrust and attitude); the JaxMARL, gymnax
and PettingZoo adapters.

``gymnasium(..., num_envs=B)`` is a ``gymnasium.vector.VectorEnv`` over B lanes (same-step
autoreset). ``import slung.env`` does not import gymnasium; :func:`gymnasium` does, when called.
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


__all__ = ["ACTIONS", "Env", "EnvState", "NOT_BUILT", "OBSERVATIONS", "WEIGHTS", "gymnasium", "make"]
