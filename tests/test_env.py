"""The learning environment (slung.env): purity under jit and vmap, auto-reset, failure as done,
the action levels against the simulator, and the Gymnasium adapter against gymnasium's checker.

Oracles: ``slung.simulate`` of the same scenario (a zero residual is the scenario's own closed
loop, 1e-12 m: the programs are compiled apart); the rotor level fed the mixer's inverse of the
controller's own command is that command (1e-12); the attitude level fed the controller's own thrust,
desired attitude and desired rate is its closed loop (1e-12 over 0.05 s); with the cables on the centres of mass no
torque reaches a UAV but its own, so a ctbr rate command of zero from rest keeps every body rate
zero.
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


def _scenario(duration=0.05, **kw):
    return slung.scenarios.get("paper-smooth").updated(**{"sim.duration": duration, **kw})


@pytest.fixture(scope="module")
def env():
    e = slung.env.make(_scenario(), episode_length=3)
    return e, jax.jit(e.reset), jax.jit(e.step)


def test_import_does_not_import_gymnasium():
    code = "import sys, slung, slung.env; assert 'gymnasium' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_bad_arguments_are_config_errors():
    sc = _scenario()
    with pytest.raises(slung.ConfigError, match="action: unknown action level 'thrust'"):
        slung.env.make(sc, action="thrust")
    with pytest.raises(slung.ConfigError, match="action: 'attitude' needs a controller with an attitude law"):
        slung.env.make(sc.updated(**{"controller.law": "geometric"}), action="attitude")
    with pytest.raises(slung.ConfigError, match="obs: unknown"):
        slung.env.make(sc, obs="pixels")
    with pytest.raises(slung.ConfigError, match="weights.speed: unknown"):
        slung.env.make(sc, weights={"speed": 1.0})
    with pytest.raises(slung.ConfigError, match="episode_length"):
        slung.env.make(sc, episode_length=0)


@pytest.mark.slow
def test_jit_vmap_over_a_batch_of_8(env):
    e, _, _ = env
    masses = np.linspace(0.2, 0.4, 8)
    params = e.params([_scenario(**{"load.mass": float(m)}) for m in masses])
    keys = jax.random.split(KEY, 8)
    reset, step = jax.jit(jax.vmap(e.reset)), jax.jit(jax.vmap(e.step))
    s, o = reset(keys, params)
    assert o.shape == (8,) + e.obs_shape
    a = jnp.zeros((8,) + e.action_shape)
    for _ in range(2):
        s, o, r, d, info = step(keys, s, a, params)
    assert r.shape == d.shape == (8,) and np.all(np.isfinite(np.asarray(r))) and not np.any(np.asarray(d))
    assert np.all(np.asarray(info["status"]) == 0)
    # each lane flies its own load: the load's fall differs between the lanes
    zs = np.asarray(s.carry.state.x_L[:, 2])
    assert np.all(np.diff(zs) != 0)
    # a lane equals the same params run alone
    one = jax.tree_util.tree_map(lambda x: x[3], params)
    s1, _ = e.reset(keys[3], one)
    for _ in range(2):
        s1, o1, r1, _, _ = jax.jit(e.step)(keys[3], s1, a[3], one)
    np.testing.assert_allclose(np.asarray(o1), np.asarray(o[3]), rtol=0, atol=1e-12)


@pytest.mark.slow
def test_fixed_key_is_deterministic_and_done_resets(env):
    e, reset, step = env
    p = e.default_params
    a = 0.01 * jnp.ones(e.action_shape)

    def episode():
        s, o0 = reset(KEY, p)
        out = []
        for i in range(3):
            s, o, r, d, info = step(jax.random.fold_in(KEY, i), s, a, p)
            out.append((o, r, d, info["final_obs"], s.k))
        return o0, out

    o0, run1 = episode()
    _, run2 = episode()
    for x, y in zip(jax.tree_util.tree_leaves(run1), jax.tree_util.tree_leaves(run2)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    dones = [bool(d) for _, _, d, _, _ in run1]
    assert dones == [False, False, True]  # episode_length = 3
    o, _, _, final, k = run1[-1]
    assert int(k) == 0  # auto-reset: a fresh episode
    np.testing.assert_array_equal(np.asarray(o), np.asarray(o0))
    assert not np.array_equal(np.asarray(final), np.asarray(o0))  # the finished episode's last obs


@pytest.mark.slow
def test_failed_status_ends_the_episode(env):
    e, reset, step = env
    s, _ = reset(KEY, e.default_params)
    a = jnp.zeros(e.action_shape).at[:, 0].set(1e9)  # a thrust far beyond sim.divergence_bound's reach
    _, _, r, d, info = step(KEY, s, a, e.default_params)
    assert bool(d) and bool(info["terminated"]) and not bool(info["truncated"])
    assert slung.STATUS[int(info["status"])] == "diverged"
    assert np.isfinite(float(r))


@pytest.mark.slow
@pytest.mark.parametrize("name, duration", [("paper-smooth", 0.2), ("paper-gusty", 0.1)])
def test_zero_residual_is_the_scenarios_closed_loop(name, duration):
    """paper-gusty: wind, drag and the real-world stage's state carried through the env's steps."""
    sc = slung.scenarios.get(name).updated(**{"sim.duration": duration})
    e = slung.env.make(sc)
    p = e.default_params
    s, _ = e.reset(KEY, p)
    zero = jnp.zeros(e.action_shape)

    def body(st, _):
        st, _, _, _, info = e.step_raw(st, zero, p)
        return st, (st.carry.state.x_L, st.carry.state.x, info["status"])

    _, (x_L, x, status) = jax.jit(lambda st: jax.lax.scan(body, st, None, length=e.default_params.sim.n_steps - 1))(s)
    r = slung.simulate(sc)
    assert r.status == "ok" and np.all(np.asarray(status) == 0)
    # the env's state after period k is the simulator's row k + 1
    np.testing.assert_allclose(np.asarray(x_L), r.log.state.x_L[1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(x), r.log.state.x[1:], rtol=0, atol=1e-12)
    assert np.max(np.abs(r.log.state.x_L[-1] - r.log.state.x_L[0])) > 1e-4  # the load moved


@pytest.mark.slow
def test_rotor_level_reproduces_the_controllers_command():
    from slung.world._actuators import allocation_matrix

    sc = _scenario()
    res = slung.env.make(sc)
    rot = slung.env.make(sc, action="rotor")
    p = res.default_params
    s, _ = res.reset(KEY, p)
    s1, _, _, _, _ = jax.jit(res.step_raw)(s, jnp.zeros(res.action_shape), p)
    r = slung.simulate(sc)
    act = sc.actuators
    Minv = np.linalg.inv(allocation_matrix(act.arm_length, act.torque_coefficient))
    rotor = np.einsum("ij,nj->ni", Minv, np.concatenate([r.log.f[0][:, None], r.log.tau[0]], -1))
    s2, _ = rot.reset(KEY, p)
    s2, _, _, _, _ = jax.jit(rot.step_raw)(s2, jnp.asarray(rotor), p)
    for a, b in zip(jax.tree_util.tree_leaves(s1.carry.state), jax.tree_util.tree_leaves(s2.carry.state)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-12)


@pytest.mark.slow
def test_attitude_level_reproduces_the_controllers_closed_loop():
    """The thrust f_i, desired attitude q_id and desired rate w_id the hierarchical controller
    logs, fed back at the attitude level each period, give the simulator's rows (the attitude law
    is the scenario's, called as the controller calls it); without the rate feed-forward they
    do not."""
    sc = _scenario()
    e = slung.env.make(sc, action="attitude")
    assert e.action_shape == (3, 8) and np.all(e.action_low[:, 1:5] == -1)
    p = e.default_params
    r = slung.simulate(sc)
    cmd = np.concatenate([r.log.f[:, :, None], r.log.extra.q_d, r.log.extra.w_d], -1)
    step = jax.jit(e.step_raw)
    s0, _ = e.reset(KEY, p)
    s = s0
    for k in range(len(cmd) - 1):
        s, _, _, _, info = step(s, jnp.asarray(cmd[k]), p)
        assert int(info["status"]) == 0
        for f in ("x_L", "x", "v", "q", "w"):
            np.testing.assert_allclose(np.asarray(getattr(s.carry.state, f)), getattr(r.log.state, f)[k + 1],
                                       rtol=0, atol=1e-12, err_msg=f"{f}, period {k}")
    assert np.max(np.abs(r.log.state.w[-1])) > 1e-3  # the bodies turned: the loop did work
    no_ff, _, _, _, _ = step(s0, jnp.asarray(cmd[0]).at[:, 5:].set(0.0), p)
    s1, _, _, _, _ = step(s0, jnp.asarray(cmd[0]), p)
    assert np.max(np.abs(np.asarray(no_ff.carry.state.w - s1.carry.state.w))) > 1e-9
    # a quaternion of any length is its direction; a zero one is the identity
    scaled, _, _, _, _ = step(s0, jnp.asarray(cmd[0]).at[:, 1:5].multiply(3.0), p)
    np.testing.assert_allclose(np.asarray(scaled.carry.state.w), np.asarray(s1.carry.state.w), rtol=0, atol=1e-12)
    ident = jnp.asarray(cmd[0]).at[:, 1:5].set(jnp.array([1.0, 0, 0, 0])).at[:, 5:].set(0.0)
    zero = ident.at[:, 1:5].set(0.0)
    a1, _, _, _, _ = step(s0, ident, p)
    a0, _, _, _, _ = step(s0, zero, p)
    for x, y in zip(jax.tree_util.tree_leaves(a1.carry.state), jax.tree_util.tree_leaves(a0.carry.state)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.slow
def test_ctbr_tracks_body_rates():
    e = slung.env.make(_scenario(), action="ctbr")
    p = e.default_params
    hover = (np.asarray(p.plant.m) + float(p.plant.m_L) / e.n) * float(p.plant.g)
    step = jax.jit(e.step_raw)
    s0, _ = e.reset(KEY, p)
    a = jnp.stack([jnp.asarray(hover), jnp.zeros(e.n), jnp.zeros(e.n), jnp.zeros(e.n)], -1)
    s, _, _, _, info = step(s0, a, p)
    assert int(info["status"]) == 0
    np.testing.assert_allclose(np.asarray(s.carry.state.w), 0.0, atol=1e-12)
    cmd = np.array([0.5, -0.3, 0.2])
    s = s0
    for _ in range(20):
        s, _, _, _, info = step(s, a.at[:, 1:].set(cmd), p)
    w = np.asarray(s.carry.state.w)
    assert int(info["status"]) == 0 and np.all(np.sign(w) == np.sign(cmd)[None, :])
    assert np.all(np.abs(w - cmd) < np.abs(cmd))  # closer to the command than at rest


@pytest.mark.slow
def test_local_observation_per_agent():
    e = slung.env.make(_scenario(), obs="local", neighbour_radius=0.1)
    s, o = e.reset(KEY, e.default_params)
    assert o.shape == e.obs_shape == (3, 23 + 4 * 2)
    g = slung.env.make(_scenario())
    _, og = g.reset(KEY, g.default_params)
    np.testing.assert_array_equal(np.asarray(o[:, :17]).reshape(-1), np.asarray(og[6:]))
    assert np.all(np.asarray(o[:, 23:]) == 0)  # no neighbour within 0.1 m


@pytest.mark.slow
def test_gymnasium_adapter_passes_the_checker():
    gymnasium = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    env = slung.env.gymnasium(_scenario(), episode_length=5)
    assert isinstance(env, gymnasium.Env)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert obs.dtype == np.float64 and obs.shape == env.observation_space.shape
    done, steps = False, 0
    while not done:
        obs, r, term, trunc, info = env.step(np.zeros(env.action_space.shape))
        done, steps = term or trunc, steps + 1
    assert steps == 5 and trunc and not term and info["status"] == "ok"


@pytest.mark.slow
def test_observation_reads_the_reference_and_its_rate():
    e = slung.env.make(_scenario())
    p = e.default_params
    s, _ = e.reset(KEY, p)
    for _ in range(3):
        s, o, _, _, _ = e.step(KEY, s, jnp.zeros(e.action_shape), p)
    ref = e._b.reference.derivatives(3 * e.dt, p.ref)
    st = s.carry.state
    np.testing.assert_allclose(np.asarray(o[:3]), np.asarray(st.x_L - ref[0]), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(o[3:6]), np.asarray(st.v_L - ref[1]), rtol=0, atol=1e-14)
    d = np.asarray(st.x_L - st.x[1])
    np.testing.assert_allclose(np.asarray(o[6 + 17 + 13:6 + 17 + 16]), d / np.linalg.norm(d), atol=1e-14)


def test_params_drawn_from_a_sweeps_random_table():
    e = slung.env.make(_scenario())
    rnd = {"load.mass": {"dist": "uniform", "low": 0.8, "high": 1.2, "relative": True}}
    p = e.sample_params(rnd, 4, seed=3)
    m = np.asarray(p.plant.m_L)
    assert m.shape == (4,) and len(set(m.tolist())) == 4
    base = float(e.default_params.plant.m_L)
    assert np.all((m >= 0.8 * base) & (m <= 1.2 * base))
    # the sweep's own draw: trial k of the same spec and seed
    from slung.sweep._sampling import trial
    from slung.sweep._spec import load_spec

    spec = load_spec({"base": _scenario().model_dump(exclude_none=True), "random": rnd, "trials": 4, "seed": 3})
    assert m.tolist() == [trial(spec, k).scenario.load.mass for k in range(4)]
    assert np.all(np.asarray(p.sim.n_steps) == int(e.default_params.sim.n_steps))
    with pytest.raises(slung.ConfigError, match="random"):
        e.sample_params({"load.nope": {"dist": "uniform", "low": 0, "high": 1}}, 2)


@pytest.mark.slow
def test_gymnasium_vector_env_autoresets_lanes_of_their_own_worlds():
    gymnasium = pytest.importorskip("gymnasium")
    sc = _scenario()
    e = slung.env.make(sc, episode_length=3)  # params carry the episode's length (sim.n_steps)
    params = e.params([_scenario(**{"load.mass": m}) for m in (0.25, 0.35)])
    venv = slung.env.gymnasium(sc, num_envs=2, episode_length=3, params=params)
    assert isinstance(venv, gymnasium.vector.VectorEnv)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (2,) + e.obs_shape and venv.action_space.shape == (2,) + e.action_shape
    single = slung.env.gymnasium(_scenario(**{"load.mass": 0.35}), episode_length=3)
    o1, _ = single.reset(seed=0)
    zero = np.zeros(venv.action_space.shape)
    for i in range(3):
        obs, r, term, trunc, info = venv.step(zero)
        o1, *_ = single.step(zero[1])
    assert np.all(trunc) and not np.any(term) and np.all(info["_final_obs"])
    np.testing.assert_allclose(info["final_obs"][1], o1, rtol=0, atol=1e-12)  # lane 1 flies its own load
    np.testing.assert_array_equal(obs, venv.reset(seed=0)[0])  # same-step autoreset: the next episode's start
    assert not np.array_equal(info["final_obs"][0], info["final_obs"][1])
