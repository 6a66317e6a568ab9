"""Assemble a run from a :class:`Scenario` and execute it with ``lax.scan``.

The step function is built once from the configuration and jitted; a step never branches on
Python values. Each control period reads top to bottom:

1. the reference plug-in gives x_Ld and four derivatives (its closed form, else forward mode);
2. the controller plug-in maps (t, measured state, reference, params, memory) to inputs
   (zero-order hold over the period) and a :class:`ControlOut`;
3. the plant advances ``sim.substeps`` RK4 steps with cable events resolved (cable model
   plug-in);
4. the step's status code is folded into the run's status, like diffrax's result codes:
   ``ok``, ``diverged`` (a state component not finite or beyond ``sim.divergence_bound``, or a
   logged value not finite), ``lcp_failed`` (a cable LCP did not converge), ``event_limit``
   (more taut events in one plant step than it resolves). The first failure and its time are
   kept. ``sim.on_failure = "stop"`` (default) freezes the run there; ``"record"`` goes on and
   only records the first failure, except a divergence, which always stops;
5. the metrics accumulators (:class:`Acc`) take every valid step; a row (:class:`Log`) is
   kept every ``sim.log_every`` steps.

``t_fail`` is the end of the control step in which the failure happened (the row's own time
when the row itself is not finite). Rows and metrics only ever see finite values.

Static and per-trial parts
--------------------------
:func:`build` splits a scenario into per-trial pytrees (:class:`Trial`: plant, controller
and reference parameters, initial state and memory, run limits), whose leaves have fixed
shapes for a given team size and model set, and the static program. What is static, and so
part of the compiled program's cache key (:attr:`Built.static`): the team size n, the cable
model (``sim.cables``), the controller (``controller.law`` with its allocation
``allocation.method`` and attitude law ``gains.attitude.law`` and ``rate_error``), the
reference function, ``sim.control_dt``, ``sim.substeps``, ``sim.log_every``, ``sim.log_signals``
and the chunk length. Everything else (masses, lengths, gains, initial state, gravity, ``controller.load_sign``,
``gains.uav.alpha_rate_term``, duration, settle time, divergence bound, ``sim.on_failure``) is
data, so trials that differ only there run in one ``vmap``-ed program
(:meth:`Runner.run_batch`).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _program_cache
from . import world as _world
from ._config import ConfigError, Scenario
from ._jaxsetup import compile_lowered, compiler_options, jax_cache_off
from ._registry import ALLOCATIONS, ATTITUDE_LAWS, CABLE_MODELS, CONTROLLERS
from .control import ControlOut, paper_params, zero_memory
from .control import _lanes as control_lanes
from .dynamics import Params, State, step
from .dynamics import _lanes as plant_lanes
from .reference import reference_derivatives
from .reference import from_scenario as _reference_from_scenario

STATUS = ("ok", "diverged", "lcp_failed", "event_limit")
OK, DIVERGED, LCP_FAILED, EVENT_LIMIT = range(4)
SLACK_TOL = 1e-9  # N: a tension at or below this counts as slack
_ROW_BYTES = 64 * 2**20  # rows held on the device per chunk, at most
_MIN_CHUNK = 10_000  # a longer run's piece is a multiple of it; a batched piece has at least as many (or the whole run)


class Log(NamedTuple):
    """The logged rows: one per kept control step (leading axis time), SI units.

    One row of the scan has the same fields without the time axis; its layout is read off the
    trace that compiles the step. Inputs are the ones applied over the step that starts at
    that row; ``T`` the tensions at the row's state and inputs.
    """

    t: Any  # (T,) s
    state: State  # plant state, each field with a leading (T,)
    f: Any  # (T, n) thrusts, N
    tau: Any  # (T, n, 3) body torques, N m
    T: Any  # (T, n) cable tensions, N
    impulse: Any  # (T, n) taut impulses during the step, N s
    events: Any  # (T,) located taut events during the step
    correction: Any  # (T,) largest projection correction during the step, m
    lcp_ok: Any  # (T,) bool, every cable LCP converged
    x_Ld: Any  # (T, 3) desired load position, m
    x_id: Any  # (T, n, 3) desired UAV positions, m
    t_d: Any  # (T, n, 3) desired cable forces T_id alpha_id, N
    T_d: Any  # (T, n) desired tensions |t_d|, N
    extra: Any  # the controller's own signals (ControlOut.extra), leading (T,)
    world: Any = None  # the real-world effects' signals (slung.world.World.act), leading (T,); None when off

    def __getitem__(self, key):
        # ``log["state"]`` reads like the older dict log
        return getattr(self, key) if isinstance(key, str) else tuple.__getitem__(self, key)


class Acc(NamedTuple):
    """Metric accumulators, updated inside the scan at every valid control step.

    Index 0 of the (2,) fields is the transient (t < ``sim.settle_time``), index 1 the steady part.
    """

    steps: Any  # () valid steps
    t_last: Any  # () time of the last valid step, s
    cnt: Any  # (2,) steps per part
    load_max: Any  # (2,) max |x_L - x_Ld|, m
    load_ss: Any  # (2,) sum of |x_L - x_Ld|^2, m^2
    uav_max: Any  # (2,) max over agents of |x_i - x_id|, m
    uav_ss: Any  # (2,) sum of (max over agents)^2, m^2
    uav_ss_agent: Any  # (n,) sum of |x_i - x_id|^2 per agent, m^2
    T_min: Any  # () N
    T_max: Any  # () N
    Td_min: Any  # () N
    Td_max: Any  # () N
    slack_prev: Any  # (n,) bool, slack at the previous valid step
    slack_onsets: Any  # () slack onsets (a cable slack at the first step counts as one)
    slack_first: Any  # () first time any cable is slack, s (inf: never)
    slack_any: Any  # () steps with any cable slack
    slack_steps: Any  # (n,) slack steps per cable
    push_steps: Any  # () steps with a cable pushing (T < -tol; rigid only)
    events: Any  # () located taut events
    impulse: Any  # () total taut impulse, N s
    f_max: Any  # () peak thrust, N
    f_min: Any  # () N
    bz_min: Any  # () min over steps and agents of the body z axis' vertical component (cos tilt)
    drift_max: Any  # () largest |length error| of a taut cable, m
    corr_max: Any  # () largest projection correction, m
    lcp_fail: Any  # () steps with an LCP that did not converge
    world: Any = None  # the real-world effects' accumulators (slung.world.World.acc0); None when off


class Flags(NamedTuple):
    """Run status carried through the scan (per lane in a batch)."""

    status: Any  # () int, index into STATUS of the first failure (0: none)
    t_fail: Any  # () s, time of the first failure (NaN: none)
    halted: Any  # () bool, the run has stopped


class SimParams(NamedTuple):
    """Per-trial run limits (data, not part of the program)."""

    n_steps: Any  # () int, control steps in the run
    bound: Any  # () divergence bound on every state component (SI)
    settle: Any  # () s, the metrics' transient / steady split
    record: Any  # () bool, ``sim.on_failure == "record"``


class Trial(NamedTuple):
    """Everything that varies between trials of one program (a pytree; stack these to batch)."""

    plant: Params
    control: Any
    ref: Any
    state0: State
    memory0: Any
    sim: SimParams
    world: Any = None  # slung.world.WorldParams, None when every effect is off


class Built(NamedTuple):
    """A scenario as per-trial pytrees plus the static parts of its program."""

    plant: Params
    control: Any  # controller params (ControlParams for the paper controller)
    ref: Any  # reference params
    state0: State
    memory0: Any
    sim: SimParams
    controller: Callable  # controller(t, state, ref, params, memory)
    reference: Callable  # reference(t, params) -> x_Ld
    dt: float
    substeps: int
    n_steps: int
    log_every: int
    world: Any = None  # slung.world.World (static), None when every effect is off
    log_signals: bool = True  # sim.log_signals: the controller's signals in the rows

    def trial(self, control=None) -> Trial:
        """The per-trial pytree, optionally with other controller params of the same structure."""
        return Trial(self.plant, self.control if control is None else control, self.ref, self.state0,
                     self.memory0, self.sim, None if self.world is None else self.world.params)

    @property
    def static(self) -> tuple:
        """What the compiled program depends on beyond array shapes (its cache key)."""
        return (self.plant.L.shape[0], self.plant.cable, self.controller, self.reference, self.dt,
                self.substeps, self.log_every, self.world, self.log_signals)


def _lookup(registry, value, default_name):
    if value is None:
        return registry.get(default_name)
    if isinstance(value, str):
        return registry.get(value)
    return value


def build(sc: Scenario, *, controller=None, allocation=None, reference=None, cables=None,
          attitude=None) -> Built:
    """Turn a validated scenario into per-trial pytrees and the static step parts.

    Parameters
    ----------
    sc : Scenario
    controller, allocation, attitude, cables : object or str, optional
        Plug-ins (or registered names) that replace ``controller.law``, ``allocation.method``,
        ``gains.attitude.law`` and ``sim.cables``.
    reference : callable or (callable, params), optional
        ``fn(t, params) -> x_Ld`` (3,) m; a bare callable receives the scenario's spiral parameters.
    """
    n = sc.team.n
    # Host (numpy) arrays: a batch builds one trial per scenario, and every jax constructor is a
    # device dispatch; the compiled program takes numpy leaves as they are.
    f = lambda v: np.asarray(v, dtype=float)
    x0 = np.asarray(sc.team.position, float)
    q0 = np.tile([1.0, 0, 0, 0], (n, 1)) if sc.team.quaternion is None else np.asarray(sc.team.quaternion)
    zeros = np.zeros((n, 3))
    state0 = State(
        f(x0),
        f(zeros if sc.team.velocity is None else sc.team.velocity),
        f(q0 / np.linalg.norm(q0, axis=1, keepdims=True)),
        f(zeros if sc.team.body_rate is None else sc.team.body_rate),
        f(sc.load.position),
        f(sc.load.velocity),
    )
    cable = _lookup(CABLE_MODELS, cables, sc.sim.cables)
    plant = Params(f(sc.team.mass), f(sc.team.inertia), f(sc.team.cable_length), f(sc.load.mass), f(sc.sim.gravity),
                   cable)

    ref_fn, ref_params = _reference_from_scenario(sc)
    if reference is not None:
        ref_fn, ref_params = reference if isinstance(reference, tuple) else (reference, ref_params)

    allocate = _lookup(ALLOCATIONS, allocation, sc.allocation.method)
    att = _lookup(ATTITUDE_LAWS, attitude, sc.gains.attitude.law)
    if hasattr(att, "specialise"):
        att = att.specialise(sc)
    ctrl = _lookup(CONTROLLERS, controller, sc.controller.law)
    if hasattr(ctrl, "specialise"):
        ctrl = ctrl.specialise(sc, allocate=allocate, attitude=att)
    model = _world.controller_plant(sc, plant)  # the controller's masses (controller.load_mass, uav_mass)
    if hasattr(ctrl, "init"):
        control, memory0 = ctrl.init(sc, model)
    else:
        control, memory0 = paper_params(sc, model), zero_memory(n)
    if hasattr(att, "params") and getattr(control, "attitude", "absent") is None:
        control = control._replace(attitude=att.params(sc))

    n_steps = int(round(sc.sim.duration / sc.sim.control_dt))
    log_every = int(getattr(sc.sim, "log_every", 1))
    sim = SimParams(np.asarray(n_steps), f(sc.sim.divergence_bound), f(sc.sim.settle_time),
                    np.asarray(sc.sim.on_failure == "record"))
    world = _world.World(sc) if _world.enabled(sc) else None
    return Built(plant, control, ref_params, state0, memory0, sim, ctrl, ref_fn, sc.sim.control_dt,
                 sc.sim.substeps, n_steps, log_every, world, sc.sim.log_signals)


# ---------------------------------------------------------------------------------- the step

def _plant_period(s, u, pp, h, sub, stepper=None):
    """The plant over one control period: ``sub`` steps of h s with the inputs held.

    Returns ``(state, T_row, impulse, events, correction, lcp_ok, event_limit)``; T_row is the
    first sub-step's tensions (at the row's state and inputs). Every sub-step runs in one loop,
    so the plant is compiled once whatever the number of sub-steps. ``stepper`` is
    :func:`slung.dynamics.step` (default) or the lane-last step, whose every field has a last
    lane axis (``lead`` below).
    """
    stepper = step if stepper is None else stepper
    if sub == 1:
        s2, info = stepper(s, u, pp, h)
        return s2, info.tension, info.impulse, info.events, info.correction, info.lcp_ok, info.event_limit

    def sub_step(j, c):
        s_, T, P, ev, corr, ok, lim = c
        s_, info = stepper(s_, u, pp, h)
        return (s_, jnp.where(j == 0, info.tension, T), P + info.impulse, ev + info.events,
                jnp.maximum(corr, info.correction), ok & info.lcp_ok, lim | info.event_limit)

    z, lead = jnp.zeros_like(pp.L), jnp.shape(pp.m_L)
    init = (s, z, z, jnp.zeros(lead, int), jnp.zeros(lead), jnp.ones(lead, bool), jnp.zeros(lead, bool))
    return jax.lax.fori_loop(0, sub, sub_step, init)


def _lane_last_plant(h, sub):
    """``plant(s, u, pp)``: :func:`_plant_period`, which under ``vmap`` runs lane-last.

    A batched program (``jax.vmap`` of the chunk) puts the lanes first, and XLA's CPU code then
    works on strided (B, n, 3) rows. This plant's batching rule moves the lanes last instead and
    runs :func:`slung.dynamics._lanes.step` (the same equations and loops, on contiguous
    B-wide rows), then moves them back: measured 0.5-0.6 against 1.0 us per lane and plant step
    at 32 and 64 lanes (``benchmarks/bench_sweep.py --plant``). Unbatched it is the plain
    :func:`_plant_period`. Only for the built-in cable models (``_lanes.supports``).
    """

    @jax.custom_batching.custom_vmap
    def plant(s, u, pp):
        return _plant_period(s, u, pp, h, sub)

    @plant.def_vmap
    def _rule(axis_size, in_batched, s, u, pp):
        full = _broadcast_lanes(axis_size, in_batched, (s, u, pp))
        out = _plant_period(*plant_lanes.to_lanes(full), h, sub, stepper=plant_lanes.step)
        out = plant_lanes.from_lanes(out)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return plant


def _broadcast_lanes(axis_size, in_batched, args):
    """A batching rule's arguments with every unbatched leaf given the batch axis (first)."""
    return jax.tree_util.tree_map(
        lambda x, bt: x if bt else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)), args, tuple(in_batched))


def _lane_last_controller(controller):
    """``controller(t, s, ref, params, memory)``, which under ``vmap`` runs lane-last.

    For the built-in hierarchical composition (``slung.control._lanes.supports``): the batching
    rule moves the lanes last and runs :func:`slung.control._lanes.control`, the same layers on
    contiguous B-wide rows, and moves them back. Params of another layout than the built-in
    (a team with ``live`` agents) run the ``vmap``-ed controller instead.
    """

    @jax.custom_batching.custom_vmap
    def ctrl(t, s, ref, cp, mem):
        res = controller(t, s, ref, cp, mem)
        return res, _finite(res[2])

    @ctrl.def_vmap
    def _rule(axis_size, in_batched, t, s, ref, cp, mem):
        full = _broadcast_lanes(axis_size, in_batched, (t, s, ref, cp, mem))
        if full[3].team.live is not None:
            res = jax.vmap(controller)(*full)
            ok = jax.vmap(_finite)(res[2])
        else:
            res, ok = control_lanes.control(controller, *plant_lanes.to_lanes(full), finite=True)
            res = plant_lanes.from_lanes(res)
        out = (res, ok)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return ctrl


def _controller_with_check(controller):
    """``controller(t, s, ref, params, memory) -> ((u, memory, out), finite)`` for batched
    programs: ``finite`` says whether every value of ``out`` (the row's controller signals) is
    finite. The built-in controller checks its signals lane-last, inside its batching rule
    (:func:`_lane_last_controller`), so a program that keeps no rows never moves them back to
    the lanes-first layout (nor computes the ones only the row reads)."""
    if control_lanes.supports(controller):
        return _lane_last_controller(controller)

    def checked(*args):
        res = controller(*args)
        return res, _finite(res[2])

    return checked


def _row_and_step(b: Built, on_row=None, lanes: bool = False):
    """``one(carry, k, trial) -> (carry, row, flat_row, valid)``: one control period.

    ``on_row``, when given, is called with the row (a :class:`Log` of tracers) as the step is
    traced: how the compiled program tells its caller the row layout without a second trace.
    ``lanes`` (batched programs): the plant and the controller run lane-last under ``vmap``
    (:func:`_lane_last_plant`, :func:`_lane_last_controller`) when they have that form (the
    built-in cable models; the built-in hierarchical controller, on every agent), and
    the row's finiteness is checked leaf by leaf (:func:`_finite`).
    """
    dt, sub = b.dt, b.substeps
    h = dt / sub
    controller, reference = b.controller, b.reference
    world = b.world
    if lanes and plant_lanes.supports(b.plant.cable):
        plant = _lane_last_plant(h, sub)
    else:
        plant = lambda s, u, pp: _plant_period(s, u, pp, h, sub)  # noqa: E731
    if lanes:
        controller = _controller_with_check(controller)

    def one(carry, k, tr: Trial):
        s, mem, fl, acc = carry[:4]
        pp, cp, sp = tr.plant, tr.control, tr.sim
        t = k * dt
        ref = reference_derivatives(reference, t, tr.ref)  # x_Ld .. 4th derivative, (5, 3)
        # World stage before the controller: what it measures (noise, latency), whom it may allocate to.
        if world is not None:
            s_ctrl, alloc_live, wctx, ws = world.sense(k, t, s, carry[4], tr.world)
            cp = world.with_live(cp, alloc_live)
        res = controller(t, s if world is None else s_ctrl, ref, cp, mem)
        (u, mem2, out), out_finite = res if lanes else (res, None)
        # World stage after it: rotors and motor lag, thrust loss, wind and drag, released cables.
        if world is not None:
            u, pp, ws2, wrow = world.act(k, t, s, u, pp, wctx, ws, tr.world)
        s2, T_row, P, ev, corr, ok, lim = plant(s, u, pp)
        row = Log(t, s, u.f, u.tau, T_row, P, ev, corr, ok, out.x_Ld, out.x_id, out.t_d,
                  jnp.linalg.norm(out.t_d, axis=-1), out.extra if b.log_signals else _lean(out.extra),
                  None if world is None else wrow)
        if on_row is not None:
            on_row(row)
        # One flat float vector per row: a single write per step instead of one per field,
        # and one finiteness check.
        flat = _flatten(row)
        # Batched: leaf by leaf, the controller's signals checked by the controller (see
        # _controller_with_check); unbatched: the flat row, which the program returns anyway.
        row_finite = (_finite(row._replace(x_Ld=None, x_id=None, t_d=None, extra=None)) & out_finite) if lanes \
            else jnp.all(jnp.isfinite(flat))

        # NaN and inf fail the comparison too, so one bound check covers them.
        biggest = jnp.max(jnp.stack([jnp.max(jnp.abs(x)) for x in jax.tree_util.tree_leaves(s2)]))
        finite = (biggest < sp.bound) & row_finite
        code = jnp.where(~finite, DIVERGED, jnp.where(~ok, LCP_FAILED, jnp.where(lim, EVENT_LIMIT, OK)))
        live = ~fl.halted & (k < sp.n_steps)
        first = live & (fl.status == OK) & (code != OK)
        halt = live & ((code == DIVERGED) | (~sp.record & (code != OK)))
        advance = live & ~halt
        fl2 = Flags(jnp.where(first, code, fl.status), jnp.where(first, jnp.where(row_finite, t + dt, t), fl.t_fail),
                    fl.halted | halt)
        valid = live & row_finite
        keep = lambda a, b_: jax.tree_util.tree_map(lambda x, y: jnp.where(advance, x, y), a, b_)
        if world is None:
            acc2 = _accumulate(acc, row, pp, sp, valid)
            return (keep(s2, s), keep(mem2, mem), fl2, acc2), row, flat, valid
        load_err = jnp.linalg.norm(s.x_L - out.x_Ld)
        acc2 = _accumulate(acc._replace(world=None), row, pp, sp, valid)._replace(
            world=world.accumulate(acc.world, wrow, t, load_err, tr.world, valid))
        return (keep(s2, s), keep(mem2, mem), fl2, acc2, keep(ws2, ws)), row, flat, valid

    return one


@jax.custom_batching.custom_vmap
def _finite(tree):
    """Whether every value of ``tree`` is finite, leaf by leaf, for batched programs: under ``vmap``
    the flat row's join of about 40 leaves into one (B, D) block is costly, and a program that
    keeps no rows then needs no join at all (64 lanes: 1.47-1.59 against 1.58-1.92 us per lane
    and step, interleaved). The unbatched program checks its flat row, which it returns anyway
    (per leaf, its compile took 4.0-4.8 against 3.3-3.5 s). Under ``vmap`` one sum over every
    lane comes first (:func:`slung.dynamics._lanes.all_finite` over the leading axis)."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)
                              if jnp.issubdtype(jnp.result_type(x), jnp.inexact)]))


@_finite.def_vmap
def _finite_rule(axis_size, in_batched, tree):
    return plant_lanes.all_finite(_broadcast_lanes(axis_size, in_batched, (tree,))[0], axis=0), True


def _lean(extra):
    """The controller's signals kept by ``sim.log_signals = false``: only ``alloc_infeasible``
    (a metric and a column), every other field None. The rows' cost is their bytes: a row padded
    with zeros to the full size cost as much as the full row, and without the hierarchical
    controller's 93 signal floats (of 185) the 3-UAV program took 2.53 against 2.88 us of CPU per
    step at best, 3.19 against 3.83 median (``benchmarks/bench_sim.py --rows-cost``)."""
    if hasattr(extra, "_fields") and "alloc_infeasible" in extra._fields:
        return type(extra)(**{k: (getattr(extra, k) if k == "alloc_infeasible" else None) for k in extra._fields})
    return None


def _flatten(row):
    return jnp.concatenate([jnp.ravel(x).astype(float) for x in jax.tree_util.tree_leaves(row)])


def _zero_acc(n: int) -> Acc:
    # numpy, not jax: a batch builds one per trial, and each jax constructor is a device dispatch
    z, i0 = np.array(0.0), np.array(0)
    inf = np.array(np.inf)
    return Acc(i0, np.array(np.nan), np.zeros(2, int), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2),
               np.zeros(n), inf, -inf, inf, -inf, np.zeros(n, bool), i0, inf, i0, np.zeros(n, int), i0, i0, z,
               -inf, inf, inf, z, z, i0)


def _accumulate(a: Acc, r: Log, p: Params, sp: SimParams, valid) -> Acc:
    """Fold one row into the accumulators (unchanged when ``valid`` is false)."""
    s = r.state
    load_err = jnp.linalg.norm(s.x_L - r.x_Ld, axis=-1)
    uav_err_i = jnp.linalg.norm(s.x - r.x_id, axis=-1)
    uav_err = jnp.max(uav_err_i)
    part = (jnp.arange(2) == (r.t >= sp.settle).astype(int))
    slack = r.T <= SLACK_TOL
    onsets = slack & ~a.slack_prev
    taut = ~slack
    le = jnp.abs(jnp.linalg.norm(s.x_L - s.x, axis=-1) - p.L)
    bz = 1 - 2 * (s.q[:, 1] ** 2 + s.q[:, 2] ** 2)
    new = Acc(
        a.steps + 1, r.t, a.cnt + part,
        jnp.where(part, jnp.maximum(a.load_max, load_err), a.load_max), a.load_ss + part * load_err**2,
        jnp.where(part, jnp.maximum(a.uav_max, uav_err), a.uav_max), a.uav_ss + part * uav_err**2,
        a.uav_ss_agent + uav_err_i**2,
        jnp.minimum(a.T_min, jnp.min(r.T)), jnp.maximum(a.T_max, jnp.max(r.T)),
        jnp.minimum(a.Td_min, jnp.min(r.T_d)), jnp.maximum(a.Td_max, jnp.max(r.T_d)),
        slack, a.slack_onsets + jnp.sum(onsets), jnp.where(jnp.any(slack), jnp.minimum(a.slack_first, r.t),
                                                            a.slack_first),
        a.slack_any + jnp.any(slack), a.slack_steps + slack, a.push_steps + jnp.any(r.T < -SLACK_TOL),
        a.events + r.events, a.impulse + jnp.sum(r.impulse),
        jnp.maximum(a.f_max, jnp.max(r.f)), jnp.minimum(a.f_min, jnp.min(r.f)), jnp.minimum(a.bz_min, jnp.min(bz)),
        jnp.maximum(a.drift_max, jnp.max(jnp.where(taut, le, 0.0))), jnp.maximum(a.corr_max, r.correction),
        a.lcp_fail + (~r.lcp_ok),
    )
    return jax.tree_util.tree_map(lambda x, y: jnp.where(valid, x, y), new, a)


def make_chunk(b: Built, chunk: int, *, rows: bool = True, on_row=None, stop_early: bool = False,
               lanes: bool = False):
    """A pure function advancing ``chunk`` control steps from step ``k0``.

    ``run_chunk(carry, trial, k0) -> (carry, flat_rows, valid)`` with ``carry = (state, memory,
    Flags, Acc)``; ``flat_rows`` (chunk / log_every, D) are the kept rows, flattened in the
    layout of ``Runner.layout`` (the row's tree structure and leaf shapes), and ``valid`` (chunk / log_every,) marks the real ones. With
    ``rows=False`` only the carry comes back (metrics, no rows). ``on_row`` is passed to
    :func:`_row_and_step`.

    ``stop_early`` (unbatched programs) runs the steps in a ``while_loop`` that ends when the
    run has halted or reached its ``n_steps``, instead of a ``scan`` over all ``chunk`` steps:
    a piece may then be as long as the whole run, and a run that stops, or ends inside the
    piece, computes nothing after that (its remaining rows are not ``valid``). The steps are the
    same; under ``vmap`` a per-lane loop condition would become a select over the whole carry
    at every step, so batched programs keep the ``scan``.
    """
    one = _row_and_step(b, on_row, lanes=lanes)
    every = b.log_every

    def body(c, k, tr):
        c, _, flat, valid = one(c, k, tr)
        return c, ((flat, valid) if rows else None)

    def block(c, kb, tr):
        """Steps kb .. kb + every - 1; the first one's (flat row, valid) when ``rows``."""
        if every == 1:
            return body(c, kb, tr)
        if not rows:
            return jax.lax.fori_loop(0, every, lambda j, c_: body(c_, kb + j, tr)[0], c), None
        # One loop over the block's steps, keeping the first row: the step is compiled once
        # (peeling the row step off the loop compiled it twice, 14 s instead of 6 s).
        c, (fl, va) = jax.lax.scan(lambda c_, j: body(c_, kb + j, tr), c, jnp.arange(every))
        return c, (fl[0], va[0])

    R = chunk // every  # kept rows (blocks) per piece

    def run_chunk(carry, tr: Trial, k0):
        if not stop_early:
            # Parameters are closed over, not carried: loop invariants, never copied per step.
            return _split(jax.lax.scan(lambda c, kb: block(c, kb, tr), carry, k0 + every * jnp.arange(R)))
        # The block is traced once, to a jaxpr whose output shapes size the row buffers; the
        # loop body evaluates that jaxpr (a second Python trace of the step cost 0.1 s).
        traced = jax.make_jaxpr(lambda c, kb: block(c, kb, tr), return_shape=True)
        closed, shapes = traced(carry, k0)
        out_tree = jax.tree_util.tree_structure(shapes)
        run_block = lambda c, kb: jax.tree_util.tree_unflatten(
            out_tree, jax.core.eval_jaxpr(closed.jaxpr, closed.consts, *jax.tree_util.tree_leaves((c, kb))))

        def more(st):
            i, c = st[0], st[1]
            return (i < R) & ~c[2].halted & (k0 + every * i < tr.sim.n_steps)

        def advance(st):
            i, c = st[0], st[1]
            c, kept = run_block(c, k0 + every * i)
            if not rows:
                return i + 1, c
            return (i + 1, c, st[2].at[i].set(kept[0]), st[3].at[i].set(kept[1]))

        init = (jnp.asarray(0), carry)
        if rows:
            flat_shape = shapes[1][0]
            init += (jnp.zeros((R,) + flat_shape.shape, flat_shape.dtype), jnp.zeros(R, bool))
        out = jax.lax.while_loop(more, advance, init)
        return (out[1],) + ((out[2], out[3]) if rows else (None, None))

    return run_chunk


def _split(out):
    carry, ys = out
    return (carry,) + (ys if ys is not None else (None, None))


class Packer:
    """Packs a pytree (its template's structure, shapes and dtypes) into one float64 vector.

    A compiled call costs a few microseconds per argument and result buffer, and a run's
    carry and trial have about 80 leaves, so the chunk program takes and returns them as single
    vectors (batched: one row per lane). Integers (below 2**53) and booleans round-trip exactly.
    ``pack``/``unpack`` work on numpy arrays on the host and on traced arrays in the program.
    """

    def __init__(self, template):
        leaves, self.treedef = jax.tree_util.tree_flatten(template)
        self.shapes = [tuple(np.shape(x)) for x in leaves]
        self.dtypes = [jnp.result_type(x) for x in leaves]
        self.sizes = [int(np.prod(sh)) for sh in self.shapes]
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)]).astype(int)

    def pack(self, tree, xp=np):
        """(..., D) float64 from the tree; leading axes (a batch) are kept."""
        leaves = jax.tree_util.tree_leaves(tree)
        lead = np.shape(leaves[0])[: np.ndim(leaves[0]) - len(self.shapes[0])]
        if xp is np and not lead:  # one trial on the host: the same values, a third of the calls
            return np.concatenate([np.asarray(x, dtype=float).ravel() for x in leaves])
        return xp.concatenate([xp.reshape(xp.asarray(x).astype(float), lead + (-1,)) for x in leaves], axis=-1)

    def pack_many(self, trees) -> np.ndarray:
        """(B, D) float64 from B trees on the host: ``np.stack([pack(t) for t in trees])`` with
        one conversion per leaf for the whole batch instead of one per leaf and trial (about
        15 against 40 us a trial)."""
        rows = [jax.tree_util.tree_leaves(t) for t in trees]
        out = np.empty((len(rows), int(self.offsets[-1])))
        for j, (a, b) in enumerate(zip(self.offsets[:-1], self.offsets[1:])):
            out[:, a:b] = np.asarray([r[j] for r in rows], dtype=float).reshape(len(rows), b - a)
        return out

    def unpack(self, flat, xp=np):
        """The tree from (..., D), with each leaf's own dtype."""
        lead = tuple(flat.shape[:-1])
        out = [xp.reshape(flat[..., a:b], lead + sh).astype(dt)
               for a, b, sh, dt in zip(self.offsets[:-1], self.offsets[1:], self.shapes, self.dtypes)]
        return jax.tree_util.tree_unflatten(self.treedef, out)

    def index(self, path: int) -> int:
        """Offset of leaf number ``path`` (a scalar leaf) in the packed vector."""
        return int(self.offsets[path])


class SharedRef:
    """Packs batched trials whose reference is one for every lane: ``pack_many`` gives
    ``((B, D) per-lane vector, (S,) reference vector)``, and the program reads the reference
    unbatched, so that ``vmap`` computes it once a step for the whole tile instead of once a lane
    (64 lanes of paper-smooth: see :meth:`Runner.run_batch`). ``pack_many`` refuses trials whose
    references differ (a caller's promise broken: a ValueError, not wrong results)."""

    def __init__(self, template):
        self.lanes, self.ref = Packer(template._replace(ref=None)), Packer(template.ref)

    def pack_many(self, trees):
        refs = self.ref.pack_many([t.ref for t in trees])
        if not np.array_equal(refs, np.broadcast_to(refs[0], refs.shape), equal_nan=True):
            raise ValueError("shared_reference: the trials' references differ")
        return self.lanes.pack_many([t._replace(ref=None) for t in trees]), refs[0]

    def unpack(self, packed, xp=np):
        lanes, ref = packed
        return self.lanes.unpack(lanes, xp)._replace(ref=self.ref.unpack(ref, xp))


def _layout_of(row):
    leaves, treedef = jax.tree_util.tree_flatten(row)
    return treedef, [(tuple(jnp.shape(x)), jnp.result_type(x)) for x in leaves]


def unpack_rows(flat: np.ndarray, layout) -> Log:
    """Split stacked flat rows (T, D) back into a :class:`Log` with a leading time axis.

    Float fields are views into ``flat`` (no copy); integer and boolean fields are converted.
    """
    treedef, leaves = layout
    out, k = [], 0
    for shape, dtype in leaves:
        size = int(np.prod(shape))
        out.append(flat[:, k : k + size].reshape((flat.shape[0],) + tuple(shape)).astype(dtype, copy=False))
        k += size
    return jax.tree_util.tree_unflatten(treedef, out)


def _valid_rows(flat, valid) -> np.ndarray:
    """The real rows of one chunk's output, (T, D), without a copy when they come first (a run's
    rows are valid up to its end or halt, and not after)."""
    flat, v = np.asarray(flat), np.asarray(valid)
    m = int(np.count_nonzero(v))
    return flat[:m] if v[:m].all() else flat[v]


def _carry0(b: Built):
    carry = (b.state0, b.memory0, Flags(np.asarray(OK), np.asarray(np.nan), np.asarray(False)),
             _zero_acc(b.plant.L.shape[0]))
    if b.world is None:
        return carry
    return carry[:3] + (carry[3]._replace(world=b.world.acc0()), b.world.init(b.state0))


# ---------------------------------------------------------------------------------- programs

_PROGRAMS: "OrderedDict[tuple, Any]" = OrderedDict()
_PROGRAM_CACHE = 16
# Row layouts by static parts and shapes: tracing a 3-UAV step costs about 0.6 s, so a layout
# is read off the trace that compiles the program, never traced again.
_LAYOUTS: dict = {}


def _layout_key(b: Built, tree=None):
    """The key of ``b``'s row layout; ``tree`` is ``(_carry0(b), b.trial())`` when already built."""
    tree = (_carry0(b), b.trial()) if tree is None else tree
    return (b.static, jax.tree_util.tree_structure(tree),
            tuple((np.shape(x), jnp.result_type(x)) for x in jax.tree_util.tree_leaves(tree)))


def _compiled(b: Built, chunk: int, rows: bool, batch: int | None, fits=None, shared_ref: bool = False):
    """The compiled chunk program, shared by every run with the same static parts and shapes.

    Returns ``((program, carry packer, trial packer), compile seconds)``. ``fits(layout)``, when
    given, is asked after the trace whether ``chunk`` suits the row layout; if not, nothing is
    compiled and ``(None, 0.0)`` comes back (the layout is then in ``_LAYOUTS``).
    ``shared_ref`` (batched only): the lanes share one reference, which the program takes
    unbatched; the trial packer is then a :class:`SharedRef`.
    """
    shared_ref = bool(shared_ref) and batch is not None
    carry, tr = _carry0(b), b.trial()
    lkey = _layout_key(b, (carry, tr))
    # The key is read off the unbatched leaves (a batch adds a leading axis to each): a lookup
    # makes no array, which for a vmap-ed call was 80 device dispatches, about 12 ms a call.
    lead = () if batch is None else (batch,)
    struct = jax.tree_util.tree_structure((carry, tr))
    shapes = tuple((lead + tuple(np.shape(x)), jnp.result_type(x)) for x in jax.tree_util.tree_leaves((carry, tr)))
    key = (b.static, chunk, rows, batch, struct, shapes, shared_ref, tuple(sorted(compiler_options().items())))
    if key in _PROGRAMS:
        _PROGRAMS.move_to_end(key)
        return _PROGRAMS[key], 0.0
    pc, pt = Packer(carry), (SharedRef(tr) if shared_ref else Packer(tr))
    t0 = time.perf_counter()
    disk = _program_cache.path_for(b.static, chunk, rows, (batch, "shared reference") if shared_ref else batch,
                                   struct, shapes)
    hit = _program_cache.load(disk)
    if hit is not None:  # compiled before, in this or another process: nothing is traced
        _LAYOUTS.setdefault(lkey, hit[1])
        if fits is not None and not fits(_LAYOUTS[lkey]):
            return None, 0.0
        return _keep(key, (hit[0], pc, pt)), time.perf_counter() - t0
    seen = []
    chunk_fn = make_chunk(b, chunk, rows=rows, on_row=seen.append, stop_early=batch is None,
                          lanes=batch is not None)

    def run_chunk(c, t, k0):  # the name is the persistent cache entry's
        c2, flat, valid = chunk_fn(pc.unpack(c, jnp), pt.unpack(t, jnp), k0)
        return pc.pack(c2, jnp), flat, valid

    c_in = np.broadcast_to(pc.pack(carry), lead + (int(pc.offsets[-1]),))
    if shared_ref:  # the trial is (per-lane vector, reference vector); only the first is batched
        fn = jax.vmap(run_chunk, in_axes=(0, (0, None), None))
        t_in = pt.pack_many([tr] * batch)
    else:
        fn = run_chunk if batch is None else jax.vmap(run_chunk, in_axes=(0, 0, None))
        t_in = np.broadcast_to(pt.pack(tr), lead + (int(pt.offsets[-1]),))
    lowered = jax.jit(fn).lower(c_in, t_in, jnp.asarray(0))
    _LAYOUTS.setdefault(lkey, _layout_of(seen[0]))
    if fits is not None and not fits(_LAYOUTS[lkey]):
        return None, 0.0
    if disk is None:
        prog = compile_lowered(lowered)
    else:  # a program slung keeps is compiled afresh (see _jaxsetup.jax_cache_off)
        with jax_cache_off():
            prog = compile_lowered(lowered)
    dt = time.perf_counter() - t0
    _program_cache.save(disk, prog, _LAYOUTS[lkey])
    return _keep(key, (prog, pc, pt)), dt


def _keep(key, entry):
    _PROGRAMS[key] = entry
    while len(_PROGRAMS) > _PROGRAM_CACHE:
        _PROGRAMS.popitem(last=False)
    return entry


class Runner:
    """A scenario compiled once, to be run many times (same static parts and shapes).

    ``Runner(sc).run()`` is :func:`simulate`; ``run(gains=...)`` reuses the compiled step with
    other controller gains, as gain synthesis needs; :meth:`run_batch` runs many trials in one
    ``vmap``-ed program. The keywords are those of :func:`simulate`. Programs are cached per
    process: a second Runner with the same static parts and shapes compiles nothing and reports
    a ``compile_time`` of 0.
    """

    def __init__(self, sc: Scenario, *, controller=None, allocation=None, reference=None, cables=None,
                 attitude=None, chunks: int | None = None):
        self.scenario = sc
        self.plugins = dict(controller=controller, allocation=allocation, reference=reference, cables=cables,
                            attitude=attitude)
        self.built = b = build(sc, **self.plugins)
        every = b.log_every
        # By default as few pieces as the rows allow: the unbatched program stops at the run's end
        # or its halt (``make_chunk(stop_early=True)``), so a long piece costs nothing after them,
        # and one piece hands its rows back without the copy that joins pieces (measured: 20 s of
        # paper-smooth in one piece, 4.1-4.6 against 4.6-4.9 us per step in two). A run longer than
        # _MIN_CHUNK steps is rounded up to a multiple of it, so that runs of similar lengths share
        # one compiled program (a piece's rows are zeroed on the device, so not further). Never
        # more rows on the device than _ROW_BYTES; ``chunks`` asks for that many pieces instead
        # (progress and ``sink`` come once a piece).
        if chunks is None:
            want = b.n_steps if b.n_steps <= _MIN_CHUNK else -(-b.n_steps // _MIN_CHUNK) * _MIN_CHUNK
        else:
            want = max(1, -(-b.n_steps // max(1, int(chunks))))

        def chunk_for(layout):
            chunk = want
            if layout is not None:
                row_bytes = 8 * sum(int(np.prod(s)) for s, _ in layout[1])
                chunk = min(chunk, max(1, _ROW_BYTES // row_bytes) * every)
            return -(-chunk // every) * every

        # The row layout comes from the trace that compiles the program (one trace, not two); in the
        # rare case that the rows of the wanted piece exceed _ROW_BYTES, the piece shrinks and the
        # program is traced again.
        lkey = _layout_key(b)
        self.chunk = chunk_for(_LAYOUTS.get(lkey))
        prog, self.compile_time = _compiled(b, self.chunk, True, None,
                                            fits=lambda layout: chunk_for(layout) == self.chunk)
        if prog is None:
            self.chunk = chunk_for(_LAYOUTS[lkey])
            prog, self.compile_time = _compiled(b, self.chunk, True, None)
        # A batched program scans every step of its piece (see make_chunk), so its pieces stay at
        # most a tenth of the run (of at least _MIN_CHUNK steps): early stops waste less, and a
        # batch's kept rows (B pieces) stay bounded.
        short = -(-min(b.n_steps, max(_MIN_CHUNK, -(-b.n_steps // 10))) // every) * every
        self.batch_chunk = min(self.chunk, short)
        self.compiled, self._pc, self._pt = prog
        self.layout = _LAYOUTS[lkey]
        # where the packed carry holds Flags.halted (checked after every chunk)
        self._halted = self._pc.index(len(jax.tree_util.tree_leaves(_carry0(b)[:2])) + 2)
        # (width, keep_rows) -> the batched program this runner has run (a lookup in _PROGRAMS
        # reads the shapes of about 80 leaves, 3.6 ms a call)
        self._batched: dict = {}

    def batch_compiled(self, width: int, keep_rows: bool = False, shared_reference: bool = False) -> bool:
        """Whether :meth:`run_batch` of ``width`` trials has run here, so that its program is
        compiled (callers that run batches in threads start them together only then)."""
        return (width, bool(keep_rows), bool(shared_reference)) in self._batched

    def _check(self, b: Built):
        if b.static != self.built.static:
            raise ConfigError("scenario: differs from the compiled one in a static part (team size, cable model, "
                              "controller, allocation, attitude law, reference, control_dt, substeps, log_every or log_signals)")

    def run(self, *, gains=None, scenario: Scenario | None = None, progress=None, sink=None,
            keep_rows: bool = True):
        """Simulate; returns a :class:`slung.Result`.

        Parameters
        ----------
        gains : slung.control.Gains, optional
            Replaces the scenario's gains (same shapes).
        scenario : Scenario, optional
            What the result reports as its configuration; when given without ``gains``, its
            per-trial data (initial state, masses, gains, ...) is what runs (same static parts).
        progress : callable(float), optional
            Called with the fraction done after each chunk.
        sink : callable(Log), optional
            Receives each chunk's kept rows (a :class:`Log` of numpy arrays) as soon as it is done.
        keep_rows : bool
            Keep the rows in the result (``False`` bounds memory; the metrics are complete anyway).
        """
        from ._result import Result

        b = self.built
        if scenario is not None and gains is None and scenario is not self.scenario:
            b = build(scenario, **self.plugins)
            self._check(b)
        cp = b.control if gains is None else b.control._replace(gains=gains)
        carry, tr = jax.device_put((self._pc.pack(_carry0(b)), self._pt.pack(b.trial(cp))))
        kept = []
        t_start = time.perf_counter()
        n_chunks = -(-b.n_steps // self.chunk)
        for c in range(n_chunks):
            carry, flat, valid = self.compiled(carry, tr, np.asarray(c * self.chunk))
            if sink is not None or keep_rows:
                rows = _valid_rows(flat, valid)
                if sink is not None and len(rows):
                    sink(unpack_rows(rows, self.layout))
                if keep_rows:
                    kept.append(rows)
            if progress is not None:
                progress(min(1.0, (c + 1) * self.chunk / b.n_steps))
            # numpy, not jax: indexing the device array would compile a gather (0.07 s once per process)
            if np.asarray(carry)[self._halted] != 0:
                break
        carry = self._pc.unpack(np.asarray(carry))
        # The kept chunks are joined as flat (T, D) blocks (one copy) and split into fields once; a run of
        # one piece hands back the device's own buffer (no copy; its float fields are read-only views).
        log = unpack_rows(kept[0] if len(kept) == 1 else np.concatenate(kept), self.layout) \
            if keep_rows and kept else None
        wall = time.perf_counter() - t_start
        return _result(scenario or self.scenario, carry, log, wall, self.compile_time, b, Result)

    def run_batch(self, scenarios: list, *, keep_rows: bool = False, progress=None, built: list | None = None,
                  shared_reference: bool = False) -> list:
        """Run trials that share this runner's static parts in one ``vmap``-ed program.

        Parameters
        ----------
        scenarios : list of Scenario
            Trials; each may differ from the compiled scenario in any data field (see the module
            docstring), not in a static one (a :class:`ConfigError` says so).
        keep_rows : bool
            Also return each trial's rows (memory grows with batch size x duration / log_every).
        built : list, optional
            ``slung.build`` of each scenario with this runner's plug-ins, when the caller has
            them already (a sweep builds each trial once to group it; building costs about
            0.3 ms a trial).
        shared_reference : bool
            The trials share one reference trajectory (a ValueError when they do not): the
            program then computes it once a step for the whole batch instead of once a lane
            (64 lanes of paper-smooth: 0.82 against 0.91 us per lane and step,
            ``benchmarks/bench_sweep.py --program 0,64 --compare-shared``). The lanes'
            results move by rounding (about 1e-15 after 1000 steps), so a caller that wants
            results independent of how trials are batched decides it by what varies, not by
            the values at hand (a sweep: no ``reference.*`` key on its grid or random).

        Returns
        -------
        list of Result
            One per trial, in order, each with its own status and ``t_fail``: a trial that fails
            stops alone, and the others go on. ``wall_time`` is the batch's, for every trial.

        Notes
        -----
        A batch of one runs this runner's own (unbatched) program, so it equals
        :func:`simulate` bit for bit. Lanes of a larger batch run the ``vmap``-ed program, which
        XLA fuses differently (and in which the built-in plant and controller run with the lane
        index last, see :func:`_lane_last_plant`): they agree with :func:`simulate` to rounding
        (about 1e-15 relative per step; the tests check 1e-9 on a short run), not bit for bit.
        """
        from ._result import Result

        if not scenarios:
            return []
        if built is not None and len(built) != len(scenarios):
            raise ValueError("built: one per scenario")
        builts = [build(sc, **self.plugins) for sc in scenarios] if built is None else list(built)
        for bi in builts:
            self._check(bi)
        B = len(builts)
        if B == 1:
            return [self.run(scenario=scenarios[0], keep_rows=keep_rows, progress=progress)]
        which = (B, bool(keep_rows), bool(shared_reference))
        entry = self._batched.get(which)
        if entry is None:
            entry, ct = _compiled(self.built, self.batch_chunk, keep_rows, B, shared_ref=shared_reference)
            self._batched[which] = entry
        else:
            ct = 0.0
        prog, pc, pt = entry
        # packed on the host, one (B, D) array each: one transfer
        tr = jax.device_put(pt.pack_many([bi.trial() for bi in builts]))
        carry = jax.device_put(pc.pack_many([_carry0(bi) for bi in builts]))
        n_steps = max(bi.n_steps for bi in builts)
        n_steps_lane = np.array([bi.n_steps for bi in builts])
        kept = [[] for _ in range(B)]
        t_start = time.perf_counter()
        n_chunks = -(-n_steps // self.batch_chunk)
        for c in range(n_chunks):
            carry, flat, valid = prog(carry, tr, np.asarray(c * self.batch_chunk))
            if keep_rows:
                fl, v = np.asarray(flat), np.asarray(valid)
                for i in range(B):
                    kept[i].append(_valid_rows(fl[i], v[i]))
            if progress is not None:
                progress(min(1.0, (c + 1) * self.batch_chunk / n_steps))
            # numpy, not jax: indexing the device array dispatches a gather (about 9 ms a call)
            if bool(np.all((np.asarray(carry)[:, self._halted] != 0) | ((c + 1) * self.batch_chunk >= n_steps_lane))):
                break
        carry = pc.unpack(np.asarray(carry))  # one transfer; lanes are then numpy views
        wall = time.perf_counter() - t_start
        out = []
        leaves, treedef = jax.tree_util.tree_flatten(carry)
        for i, (sc, bi) in enumerate(zip(scenarios, builts)):
            ci = jax.tree_util.tree_unflatten(treedef, [x[i] for x in leaves])
            log = unpack_rows(np.concatenate(kept[i]), self.layout) if keep_rows and kept[i] else None
            out.append(_result(sc, ci, log, wall, ct, bi, Result))
        return out


def _result(sc, carry, log, wall, compile_time, b, Result):
    fl, acc = carry[2], carry[3]
    status = int(fl.status)
    acc = jax.tree_util.tree_map(np.asarray, acc)
    return Result(scenario=sc, log=log, status=STATUS[status], t_fail=None if status == OK else float(fl.t_fail),
                  wall_time=wall, compile_time=compile_time, built=b, acc=acc)


def simulate(sc: Scenario, *, controller=None, allocation=None, reference=None, cables=None, attitude=None,
             progress: Callable[[float], None] | None = None, sink=None, out: str | Path | None = None,
             keep_rows: bool | None = None, chunks: int | None = None):
    """Run a scenario. Returns a :class:`slung.Result`.

    Parameters
    ----------
    sc : Scenario
    controller : object or str, optional
        ``controller(t, state, ref, params, memory) -> (Inputs, memory, ControlOut)``, with
        optional ``init(sc, plant) -> (params, memory)`` and ``specialise(sc, allocate=...,
        attitude=...)`` hooks (see :mod:`slung.control`); default ``controller.law``.
    allocation : callable or str, optional
        ``allocate(F (3,) N, team) -> t (n, 3) N``; default ``allocation.method``.
    reference : callable or (callable, params), optional
        ``fn(t, params) -> x_Ld`` (3,) m; default the scenario's spiral.
    cables : slung.dynamics.CableModel or str, optional
        Default ``sim.cables``.
    attitude : callable or str, optional
        ``law(q, w, q_d, w_d, dw_d, J, gains) -> tau`` (n, 3) N m; default ``gains.attitude.law``.
    progress : callable(float), optional
        Called with the fraction done after each chunk.
    sink : callable(Log), optional
        Receives each chunk's rows as it finishes (streaming; see :class:`slung.TrajectoryWriter`).
    out : path, optional
        Stream the rows to ``out/trajectory.parquet`` (one row group per chunk) and write
        ``metrics.json`` and ``config.toml`` there at the end; rows are then not kept in memory
        unless ``keep_rows=True``. Figures need the rows: ``Result.save`` writes them.
    keep_rows : bool, optional
        Keep the rows in the result (default: yes, unless ``out`` is given).
    chunks : int, optional
        Compiled calls the run is cut into (progress, ``sink`` and row groups come per call).
        Default: as few as 64 MiB of rows per call allow (one call for up to about 45 000 rows
        of a 3-UAV team); a call ends early when the run ends or halts.
    """
    runner = Runner(sc, controller=controller, allocation=allocation, reference=reference, cables=cables,
                    attitude=attitude, chunks=chunks)
    if out is None:
        return runner.run(progress=progress, sink=sink, keep_rows=True if keep_rows is None else keep_rows)
    from ._result import TrajectoryWriter

    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    with TrajectoryWriter(outdir / "trajectory.parquet", sc) as writer:
        def both(log):
            writer(log)
            if sink is not None:
                sink(log)

        result = runner.run(progress=progress, sink=both, keep_rows=bool(keep_rows))
    result.save(outdir, plots=False, trajectory=False)
    return result
