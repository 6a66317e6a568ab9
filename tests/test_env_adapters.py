"""The gymnax, JaxMARL and PettingZoo adapters of slung.env against the functional core and the
libraries' own interfaces.

Oracle: each adapter's step is :meth:`slung.env.Env.step` (or ``step_raw`` where the library has no
auto-reset) of its own functional environment for the same key and actions: observations and
rewards to 1e-12, the state's leaves to 1e-12 absolute or relative (the programs are compiled
apart; a metric's running sum reaches 3e3); the episode (3 control periods) ends on the third step and the auto-reset
returns the episode's first observation. PettingZoo's own ``parallel_api_test`` and JaxMARL's own
``LogWrapper`` (the wrapper its IPPO and MAPPO baselines put around an environment) run on the
adapters as they are. One environment per adapter per module (compile sharing).
"""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import slung
import slung.env

KEY = jax.random.PRNGKey(0)
STEPS = 4  # the episode is 3: the fourth step runs in the next episode


def _scenario(**kw):
    return slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.05, **kw})


def _close(a, b, rtol=0.0):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x, float), np.asarray(y, float), rtol=rtol, atol=1e-12)


def _same_state(a, b):
    """The states to 1e-12, relative where a metric's running sum is large (3e3 after 3 periods)."""
    _close(a, b, rtol=1e-12)


def _actions(e, k):
    """Actions inside the bounds, a different one each step."""
    u = jax.random.uniform(jax.random.fold_in(KEY, 100 + k), e.action_shape)
    return jnp.asarray(e.action_low + 0.05 * u * (e.action_high - e.action_low))


@pytest.fixture(scope="module")
def gymnax_env():
    pytest.importorskip("gymnax")
    g = slung.env.gymnax(_scenario(), episode_length=3)
    return g, jax.jit(g.env.step)


@pytest.fixture(scope="module")
def jaxmarl_env():
    pytest.importorskip("jaxmarl")
    m = slung.env.jaxmarl(_scenario(), episode_length=3)
    return m, jax.jit(m.env.step)


@pytest.fixture(scope="module")
def pettingzoo_env():
    pytest.importorskip("pettingzoo")
    return slung.env.pettingzoo(_scenario(), episode_length=3)


def test_import_does_not_import_the_adapters_libraries():
    code = ("import sys, slung, slung.env; "
            "assert not {'gymnax', 'jaxmarl', 'pettingzoo', 'gymnasium'} & set(sys.modules), sys.modules.keys()")
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.slow  # importing jaxmarl alone takes ~10 s here
def test_adapters_are_the_libraries_classes_with_per_agent_spaces(gymnax_env, jaxmarl_env, pettingzoo_env):
    from gymnax.environments.environment import Environment
    from jaxmarl.environments.multi_agent_env import MultiAgentEnv
    from pettingzoo import ParallelEnv

    g, _ = gymnax_env
    m, _ = jaxmarl_env
    pz = pettingzoo_env
    assert isinstance(g, Environment) and isinstance(m, MultiAgentEnv) and isinstance(pz, ParallelEnv)
    assert g.action_space(g.default_params).shape == (3, 4) and g.observation_space(g.default_params).shape == (57,)
    assert m.agents == pz.possible_agents == ["uav_0", "uav_1", "uav_2"] and m.num_agents == 3
    for i, a in enumerate(m.agents):
        assert m.observation_space(a).shape == pz.observation_space(a).shape == (23 + 4 * 2,)
        assert m.action_space(a).shape == pz.action_space(a).shape == (4,)
        np.testing.assert_array_equal(pz.action_space(a).high, m.env.action_high[i])
    with pytest.raises(slung.ConfigError, match="obs: "):
        slung.env.pettingzoo(_scenario(), obs="global")
    with pytest.raises(slung.ConfigError, match="action: "):
        slung.env.jaxmarl(_scenario(), action="thrust")


@pytest.mark.slow
def test_gymnax_steps_are_the_functional_cores(gymnax_env):
    g, core_step = gymnax_env
    e, p = g.env, g.default_params
    obs, st = g.reset(KEY, p)
    sc, oc = e.reset(KEY, p)
    _close(obs, oc)
    _same_state(st, sc)
    o0 = np.asarray(obs)
    ospace, aspace = g.observation_space(p), g.action_space(p)
    dones = []
    for k in range(STEPS):
        key, a = jax.random.fold_in(KEY, k), _actions(e, k)
        assert bool(aspace.contains(a))
        obs, st, r, d, info = g.step(key, st, a, p)
        sc, oc, rc, dc, _ = core_step(key, sc, a, p)
        _close((obs, r), (oc, rc))
        _same_state(st, sc)
        assert bool(d) == bool(dc) and bool(ospace.contains(obs))
        dones.append(bool(d))
        if not bool(d):
            np.testing.assert_array_equal(np.asarray(g.get_obs(st, p)), np.asarray(obs))
    assert dones == [False, False, True, False]
    assert int(st.k) == 1  # auto-reset on the third step: the fourth is the next episode's first
    assert not np.array_equal(np.asarray(obs), o0)
    assert not bool(g.is_terminal(st, p))


@pytest.mark.slow
def test_gymnax_vmaps_over_a_batch_of_worlds(gymnax_env):
    g, _ = gymnax_env
    e = g.env
    params = e.params([_scenario(), _scenario(**{"load.mass": 0.45})])
    keys = jax.random.split(KEY, 2)
    obs, st = jax.vmap(g.reset)(keys, params)
    step = jax.jit(jax.vmap(g.step))
    one_obs, one = g.reset(KEY, g.default_params)
    a = jnp.stack([_actions(e, 0)] * 2)
    for k in range(2):
        obs, st, r, d, _ = step(keys, st, a, params)
        one_obs, one, *_ = g.step(keys[0], one, a[0], g.default_params)
    _close(obs[0], one_obs)  # lane 0 is the scenario's own world
    assert np.max(np.abs(np.asarray(obs[1] - obs[0]))) > 1e-9  # lane 1 flies a heavier load


@pytest.mark.slow
def test_jaxmarl_steps_are_the_functional_cores(jaxmarl_env):
    m, core_step = jaxmarl_env
    e, p = m.env, m.params
    obs, st = m.reset(KEY)
    sc, oc = e.reset(KEY, p)
    _close([obs[a] for a in m.agents], list(oc))
    _same_state(st, sc)
    dones = []
    for k in range(STEPS):
        key, a = jax.random.fold_in(KEY, k), _actions(e, k)
        acts = {ag: a[i] for i, ag in enumerate(m.agents)}
        obs, st, rew, done, info = m.step(key, st, acts)
        sc, oc, rc, dc, _ = core_step(key, sc, a, p)
        _close([obs[ag] for ag in m.agents], list(oc))
        _same_state(st, sc)
        for ag in m.agents:
            np.testing.assert_allclose(float(rew[ag]), float(rc), rtol=0, atol=1e-12)  # the team's reward
            assert bool(done[ag]) == bool(dc) and bool(m.observation_space(ag).contains(obs[ag]))
            assert bool(m.action_space(ag).contains(acts[ag]))
        assert bool(done["__all__"]) == bool(dc)
        assert {k: v.shape for k, v in info.items()} == dict.fromkeys(info, (3,))
        dones.append(bool(done["__all__"]))
    assert dones == [False, False, True, False] and int(st.k) == 1
    w = np.asarray(m.world_state(st))
    assert w.shape == (57,)
    np.testing.assert_array_equal(w[6:23], np.asarray(obs["uav_0"][:17]))


@pytest.mark.slow
def test_jaxmarl_runs_under_the_baselines_log_wrapper(jaxmarl_env):
    """What JaxMARL's IPPO does with an environment: LogWrapper, vmap over environments, the
    per-agent info reshaped to the number of actors; the logged return is the episode's."""
    from jaxmarl.wrappers.baselines import LogWrapper

    m, core_step = jaxmarl_env
    env = LogWrapper(m)
    n_envs = 2
    keys = jax.random.split(KEY, n_envs)
    obs, st = jax.vmap(env.reset)(keys)
    step = jax.jit(jax.vmap(env.step))
    zero = {ag: jnp.zeros((n_envs, 4)) for ag in m.agents}
    sc, _ = m.env.reset(KEY, m.params)
    ret = 0.0
    for k in range(3):
        obs, st, rew, done, info = step(jax.random.split(jax.random.fold_in(KEY, k), n_envs), st, zero)
        sc, _, rc, _, _ = core_step(KEY, sc, jnp.zeros(m.env.action_shape), m.params)
        ret += float(rc)
        info = jax.tree.map(lambda x: x.reshape((n_envs * m.num_agents,)), info)  # as IPPO reshapes it
    assert bool(np.all(np.asarray(info["returned_episode"])))
    np.testing.assert_allclose(np.asarray(info["returned_episode_returns"]), ret, rtol=1e-12, atol=0)
    assert np.all(np.asarray(info["returned_episode_lengths"]) == 3)
    assert obs["uav_1"].shape == (n_envs, 31)


@pytest.mark.slow
def test_pettingzoo_passes_the_parallel_api_test(pettingzoo_env):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(pettingzoo_env, num_cycles=10)


@pytest.mark.slow
def test_pettingzoo_steps_are_the_functional_cores(pettingzoo_env, gymnax_env):
    pz = pettingzoo_env
    e, p = pz.env, pz.env.default_params
    raw = jax.jit(e.step_raw)
    obs, infos = pz.reset(seed=3)
    sc, oc = e.reset(KEY, p)
    o0 = np.stack([obs[a] for a in pz.possible_agents])
    np.testing.assert_array_equal(o0, np.asarray(oc))
    for k in range(3):
        a = np.asarray(_actions(e, k))
        obs, rew, term, trunc, infos = pz.step({ag: a[i] for i, ag in enumerate(pz.possible_agents)})
        sc, oc, rc, dc, _ = raw(sc, a, p)
        np.testing.assert_allclose(np.stack([obs[ag] for ag in pz.possible_agents]), np.asarray(oc), rtol=0,
                                   atol=1e-12)
        assert all(abs(v - float(rc)) <= 1e-12 for v in rew.values())
        assert all(pz.observation_space(ag).contains(obs[ag]) for ag in obs)
        assert all(i["status"] == "ok" for i in infos.values())
    assert all(trunc.values()) and not any(term.values()) and pz.agents == []
    g, _ = gymnax_env  # the same scenario with the global observation
    np.testing.assert_allclose(pz.state(), np.asarray(g.env.observe(sc, p)), rtol=0, atol=1e-12)
    with pytest.raises(RuntimeError, match="reset"):
        pz.step({})
    obs, _ = pz.reset()
    np.testing.assert_array_equal(np.stack([obs[a] for a in pz.possible_agents]), o0)  # the next episode's start
    with pytest.raises(ValueError, match="uav_2"):
        pz.step({"uav_0": np.zeros(4), "uav_1": np.zeros(4)})
