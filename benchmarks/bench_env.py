"""Environment steps per second of slung.env at a few batch sizes, compile time apart.

    python benchmarks/bench_env.py [--scenario paper-smooth] [--batch 1 64 1024 4096] [--steps 200] [--repeats 3]
                                   [--action residual] [--lanes both] [--no-mujoco] [--mujoco-steps 10]
                                   [--out benchmarks/results/env.json]

For each batch size B: ``--steps`` calls of ``env.step`` (auto-reset included, a zero action)
inside one jitted ``lax.scan`` of a ``vmap`` over B lanes, the way a JAX learner collects a
rollout; compiled once (``compile_s``), run ``--repeats`` times (median wall seconds, min, max).
``env_steps_per_s`` = B x steps / wall; ``agent_steps_per_s`` multiplies by the team size.
The episode is the scenario's own length (its ``sim.duration``), so resets happen when
``--steps`` exceeds it. Each batch size runs with the lane-last batched plant and controller
(``make(lanes=True)``, the default) and with the plain ``vmap`` of the unbatched step. The
persistent compile caches are off.

In the same run (``--mujoco``, on by default) the same team as a MuJoCo model
(:class:`slung.crosscheck.MujocoTeam`: three quadrotors as free rigid bodies and the point-mass load
on pull-only tendons, MuJoCo's soft unilateral limits, 10 RK4 steps of 0.1 ms per 1 ms control
period, the crosscheck's settings) is stepped on the CPU with ``mujoco.rollout`` at the same batch
sizes: one ``rollout`` call per control period (its 10 steps), the thrusts held at hover (open loop:
no controller, no sensing, no world models, no observation or reward), with one MjData per CPU
thread and a persistent thread pool; ``--mujoco-steps`` periods, ``--repeats`` times (median).
``env_steps_per_s`` is then control periods x B per second.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

os.environ.setdefault("SLUNG_NO_CACHE", "1")  # every compile a first compile
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-smooth")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 64, 1024, 4096])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--action", default="residual")
    ap.add_argument("--lanes", default="both", choices=["both", "on", "off"],
                    help="lane-last batched plant and controller (make(lanes=True)), the plain vmap, or both")
    ap.add_argument("--mujoco", default=True, action=argparse.BooleanOptionalAction,
                    help="also step the MuJoCo model of the same team with mujoco.rollout")
    ap.add_argument("--mujoco-steps", type=int, default=10,
                    help="control periods per MuJoCo run (its rate does not depend on the length; 10 keeps "
                         "batch 4,096 to about half a minute a repeat on two cores)")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np

    import slung
    import slung.env
    from _machine import machine

    envs = {lanes: slung.env.make(a.scenario, action=a.action, lanes=lanes)
            for lanes in {"both": (True, False), "on": (True,), "off": (False,)}[a.lanes]}
    env = next(iter(envs.values()))
    out = {"scenario": a.scenario, "action": a.action, "agents": env.n, "steps": a.steps, "repeats": a.repeats,
           "episode_length": int(env.default_params.sim.n_steps), "machine": machine(), "rows": []}
    for lanes, B in ((lanes, B) for B in a.batch for lanes in envs):
        env = envs[lanes]
        params = jax.tree_util.tree_map(lambda x: np.broadcast_to(np.asarray(x), (B,) + np.shape(x)).copy(),
                                        env.default_params)
        keys = jax.random.split(jax.random.PRNGKey(0), B)
        state, _ = jax.jit(jax.vmap(env.reset))(keys, params)
        zero = jnp.zeros((B,) + env.action_shape)
        vstep = jax.vmap(env.step)

        def collect(state, keys, params):
            def body(c, i):
                s, r = c
                s, _, rew, done, _ = vstep(jax.vmap(jax.random.fold_in, (0, None))(keys, i), s, zero, params)
                return (s, r + rew), done
            (state, ret), dones = jax.lax.scan(body, (state, jnp.zeros(B)), jnp.arange(a.steps))
            return state, ret, jnp.sum(dones)

        t0 = time.perf_counter()
        prog = jax.jit(collect).lower(state, keys, params).compile()
        compile_s = time.perf_counter() - t0
        walls = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            _, ret, resets = jax.block_until_ready(prog(state, keys, params))
            walls.append(time.perf_counter() - t0)
        med = statistics.median(walls)
        row = {"batch": B, "lanes": lanes, "compile_s": compile_s, "run_s": {"median": med, "min": min(walls), "max": max(walls)},
               "env_steps_per_s": B * a.steps / med, "agent_steps_per_s": B * a.steps * env.n / med,
               "resets": int(resets), "return_finite": bool(np.all(np.isfinite(np.asarray(ret))))}
        out["rows"].append(row)
        print(f"batch {B:5d}, lanes {'on ' if lanes else 'off'}: compile {compile_s:6.2f} s, {row['env_steps_per_s']:12.0f} env-steps/s, "
              f"{row['agent_steps_per_s']:12.0f} agent-steps/s (median of {a.repeats}, {a.steps} steps)", flush=True)
    if a.mujoco:
        out["mujoco"] = mujoco_rows(a)
    print(json.dumps(out, indent=1))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)
    return out


#: What each plant models, for the JSON.
PLANTS = {
    "slung": "slung.env's step: the scenario's reference, sensing, hierarchical controller (plus the action), "
             "real-world stage, plant with slack/taut cables and located inelastic taut impulses, status and "
             "reward/observation, one jitted XLA program (float64)",
    "mujoco": "MuJoCo 3-D rigid bodies (three UAVs, the load a point mass with a 1e-9 kg m^2 inertia) on spatial "
              "tendons limited to [0, L]: soft pull-only constraints (solreflimit 2h, damping ratio 5), RK4 at "
              "h = 0.1 ms, Newton solver; open-loop hover thrusts, no controller, no world models",
}


def mujoco_rows(a) -> dict:
    """Control periods per second of the scenario's team as a MuJoCo model under ``mujoco.rollout``."""
    import mujoco
    import numpy as np
    from mujoco import rollout

    import slung
    from slung.crosscheck import MujocoTeam

    sc = slung.scenarios.get(a.scenario)
    team = MujocoTeam(sc)
    model, spp = team.model, team.steps_per_period
    threads = os.cpu_count() or 1
    datas = [mujoco.MjData(model) for _ in range(threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x0 = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, team.data, x0, spec)
    g, n = sc.sim.gravity, sc.team.n
    hover = np.zeros((n, 4))
    hover[:, 0] = (np.asarray(sc.team.mass, float) + sc.load.mass / n) * g
    ctrl = hover.ravel()
    rows = []
    for B in a.batch:
        state0 = np.tile(x0, (B, 1))
        control = np.broadcast_to(ctrl, (B, spp, ctrl.size)).copy()
        out_state = np.zeros((B, spp, x0.size))
        out_sensor = np.zeros((B, spp, model.nsensordata))

        def run():
            s = state0
            for _ in range(a.mujoco_steps):
                rollout.rollout(model, datas, s, control, nstep=spp, state=out_state, sensordata=out_sensor,
                                persistent_pool=True)
                s = out_state[:, -1].copy()
            return s

        run() if B <= 64 else None  # warm the pool (large batches warm in their own first repeat)
        walls = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            s = run()
            walls.append(time.perf_counter() - t0)
        med = statistics.median(walls)
        row = {"batch": B, "periods": a.mujoco_steps, "run_s": {"median": med, "min": min(walls), "max": max(walls)},
               "env_steps_per_s": B * a.mujoco_steps / med, "agent_steps_per_s": B * a.mujoco_steps * n / med,
               "mujoco_steps_per_s": B * a.mujoco_steps * spp / med, "state_finite": bool(np.all(np.isfinite(s)))}
        rows.append(row)
        print(f"mujoco batch {B:5d}: {row['env_steps_per_s']:12.0f} periods/s, {row['agent_steps_per_s']:12.0f} "
              f"agent-steps/s, {row['mujoco_steps_per_s']:12.0f} MuJoCo steps/s (median of {a.repeats}, "
              f"{a.mujoco_steps} periods of {spp} steps, {threads} threads)", flush=True)
    rollout.shutdown_persistent_pool()
    return {"version": mujoco.__version__, "threads": threads, "steps_per_period": spp,
            "timestep_s": float(model.opt.timestep), "plants": PLANTS, "rows": rows}


if __name__ == "__main__":
    main()
