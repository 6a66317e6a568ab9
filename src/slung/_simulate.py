"""Assemble a run from a :class:`Scenario` and execute it with ``lax.scan``.

The step function is built once from the configuration (reference, allocation, controller,
plant) and jitted; a step never branches on Python values. Each control period: the
controller runs on the measured state (zero-order hold), the plant advances ``substeps``
RK4 steps with cable events resolved, and the state is checked. A state that is not finite
or leaves ``sim.divergence_bound`` stops the run with status ``diverged`` and the time it
happened; everything before it is kept.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import allocation as _alloc
from ._config import Scenario, per_agent
from .control import ControlParams, Gains, Memory, make_controller, zero_memory
from .dynamics import Params, State, step
from .reference import spiral, spiral_params

STATUS = {0: "ok", 1: "diverged"}


class Built(NamedTuple):
    """Everything a run needs, as pytrees plus the assembled step function."""

    plant: Params
    control: ControlParams
    state0: State
    memory0: Memory
    controller: Callable
    dt: float
    substeps: int
    n_steps: int


def build(sc: Scenario, *, load_sign: str = "consistent") -> Built:
    """Turn a validated scenario into pytrees and a controller."""
    n = sc.team.n
    f = lambda v: jnp.asarray(np.asarray(v, dtype=float))
    x0 = np.asarray(sc.team.position, float)
    xL0 = np.asarray(sc.load.position, float)
    q0 = np.tile([1.0, 0, 0, 0], (n, 1)) if sc.team.quaternion is None else np.asarray(sc.team.quaternion)
    zeros = np.zeros((n, 3))
    state0 = State(
        f(x0),
        f(zeros if sc.team.velocity is None else sc.team.velocity),
        f(q0 / np.linalg.norm(q0, axis=1, keepdims=True)),
        f(zeros if sc.team.body_rate is None else sc.team.body_rate),
        f(xL0),
        f(sc.load.velocity),
    )
    plant = Params(f(sc.team.mass), f(sc.team.inertia), f(sc.team.cable_length), f(sc.load.mass), f(sc.sim.gravity),
                   sc.sim.cables)

    if sc.allocation.directions is not None:
        a = np.asarray(sc.allocation.directions, float)
    else:
        a = xL0 - x0
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    team = _alloc.Team(f(a), plant.m_L, plant.g, f(sc.allocation.weight))

    gl, gu, ga = sc.gains.load, sc.gains.uav, sc.gains.attitude
    gains = Gains(
        f(gl.kp), f(gl.kd), f(gl.ki),
        f(per_agent(gu.kp, n)), f(per_agent(gu.kd, n)), f(per_agent(gu.ki, n)),
        f(per_agent(ga.rho, n)), f(per_agent(ga.kd, n)), f(per_agent(ga.beta, n)), f(per_agent(ga.gamma, n)),
    )
    r = sc.reference
    climb = 0.0 if r.kind in ("circle", "hover") else r.climb_rate
    radius = 0.0 if r.kind == "hover" else r.radius
    ref = spiral_params(r.center, radius, r.period, climb, r.warp)
    control = ControlParams(gains, plant.m, plant.L, plant.m_L, plant.g, team, f(sc.sim.control_dt), ref)
    controller = make_controller(
        spiral, _alloc.METHODS[sc.allocation.method], load_sign=load_sign, rate_error=ga.rate_error
    )
    n_steps = int(round(sc.sim.duration / sc.sim.control_dt))
    return Built(plant, control, state0, zero_memory(n), controller, sc.sim.control_dt, sc.sim.substeps, n_steps)


def make_chunk(b: Built, chunk: int, bound: float):
    """A jitted function that advances ``chunk`` control steps and returns their rows."""
    dt, sub = b.dt, b.substeps
    h = dt / sub
    controller = b.controller

    def one(carry, k, pp, cp):
        s, mem, status, t_fail = carry
        t = k * dt
        u, mem2, aux = controller(t, s, cp, mem)
        # The first sub-step returns the tensions at the row's state and inputs.
        s1, info = step(s, u, pp, h)
        T_row = info.tension

        def sub_step(_, c):
            s_, P, ev, corr, ok = c
            s_, info = step(s_, u, pp, h)
            return s_, P + info.impulse, ev + info.events, jnp.maximum(corr, info.correction), ok & info.lcp_ok

        init = (s1, info.impulse, info.events, info.correction, info.lcp_ok)
        s2, P, ev, corr, ok = jax.lax.fori_loop(1, sub, sub_step, init) if sub > 1 else init

        # NaN and inf fail the comparison too, so one bound check covers them.
        biggest = jnp.max(jnp.stack([jnp.max(jnp.abs(x)) for x in jax.tree_util.tree_leaves(s2)]))
        finite = (biggest < bound) & jnp.isfinite(jnp.sum(u.f) + jnp.sum(u.tau))
        live = status == 0
        good = live & finite
        new_status = jnp.where(live & ~finite, 1, status)
        t_fail = jnp.where(live & ~finite, t + dt, t_fail)
        keep = lambda a, b_: jax.tree_util.tree_map(lambda x, y: jnp.where(good, x, y), a, b_)
        row = dict(
            t=t, valid=live, state=s, f=u.f, tau=u.tau, T=T_row, impulse=P, events=ev,
            correction=corr, lcp_ok=ok, aux=aux,
        )
        # One flat float vector per row: a single write per step instead of one per field.
        leaves, treedef = jax.tree_util.tree_flatten(row)
        layout["treedef"] = treedef
        layout["leaves"] = [(l.shape, l.dtype) for l in leaves]
        flat = jnp.concatenate([jnp.ravel(l).astype(float) for l in leaves])
        return (keep(s2, s), keep(mem2, mem), new_status, t_fail), flat

    layout: dict = {}

    @jax.jit
    def run_chunk(s, mem, status, t_fail, pp, cp, k0):
        ks = k0 + jnp.arange(chunk)
        # Parameters are closed over, not carried: loop invariants, never copied per step.
        (s, mem, status, t_fail), rows = jax.lax.scan(lambda c, k: one(c, k, pp, cp), (s, mem, status, t_fail), ks)
        return s, mem, status, t_fail, rows

    return run_chunk, layout


def unpack_rows(flat: np.ndarray, layout: dict) -> dict:
    """Split stacked flat rows (T, D) back into the row pytree with a leading time axis."""
    out, k = [], 0
    for shape, dtype in layout["leaves"]:
        size = int(np.prod(shape))
        out.append(flat[:, k : k + size].reshape((flat.shape[0],) + tuple(shape)).astype(dtype))
        k += size
    return jax.tree_util.tree_unflatten(layout["treedef"], out)


class Runner:
    """A scenario compiled once, to be run many times with different gains (same shapes).

    ``Runner(sc).run()`` is :func:`simulate`; ``run(gains=...)`` reuses the compiled step with
    other controller gains, as gain synthesis needs.
    """

    def __init__(self, sc: Scenario, *, load_sign: str = "consistent", chunks: int = 10):
        self.scenario = sc
        self.built = b = build(sc, load_sign=load_sign)
        # at most ``chunks`` pieces (progress, early stop), but never tiny ones: each costs a dispatch
        self.chunk = min(b.n_steps, max(2000, -(-b.n_steps // chunks)))
        run_chunk, self.layout = make_chunk(b, self.chunk, sc.sim.divergence_bound)
        t0 = time.perf_counter()
        args = (b.state0, b.memory0, jnp.array(0), jnp.array(jnp.nan), b.plant, b.control, jnp.asarray(0))
        self.compiled = run_chunk.lower(*args).compile()
        self.compile_time = time.perf_counter() - t0

    def run(self, *, gains=None, scenario: Scenario | None = None, progress=None):
        """Simulate; ``gains`` (a :class:`slung.control.Gains`) replaces the scenario's gains and
        ``scenario`` is what the result reports as its configuration."""
        from ._result import Result

        b = self.built
        cp = b.control if gains is None else b.control._replace(gains=gains)
        s, mem = b.state0, b.memory0
        status, t_fail = jnp.array(0), jnp.array(jnp.nan)
        rows = []
        t_start = time.perf_counter()
        for c in range(-(-b.n_steps // self.chunk)):
            s, mem, status, t_fail, r = self.compiled(s, mem, status, t_fail, b.plant, cp,
                                                      jnp.asarray(c * self.chunk))
            rows.append(np.asarray(r))
            if progress is not None:
                progress(min(1.0, (c + 1) * self.chunk / b.n_steps))
            if int(status) != 0:
                break
        wall = time.perf_counter() - t_start
        log = unpack_rows(np.concatenate(rows)[: b.n_steps], self.layout)
        valid = np.asarray(log["valid"], bool)
        log = jax.tree_util.tree_map(lambda x: x[valid], log)
        return Result(
            scenario=self.scenario if scenario is None else scenario,
            log=log,
            status=STATUS[int(status)],
            t_fail=None if int(status) == 0 else float(t_fail),
            wall_time=wall,
            compile_time=self.compile_time,
            built=b,
        )


def simulate(sc: Scenario, *, progress: Callable[[float], None] | None = None, load_sign: str = "consistent",
             chunks: int = 10):
    """Run a scenario. Returns a :class:`slung.Result` (status ``ok`` or ``diverged``)."""
    return Runner(sc, load_sign=load_sign, chunks=chunks).run(progress=progress)
