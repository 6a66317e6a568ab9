"""One control period, and the loop of periods that a compiled chunk runs.

:func:`control_period` reads top to bottom as the pipeline of one period:

1. the reference plug-in gives x_Ld and four derivatives;
2. the real-world stage senses (noise, latency; whom the controller may allocate to);
3. the controller plug-in maps (t, measured state, reference, params, memory) to inputs, held
   over the period, and a :class:`slung.control.ControlOut`;
4. the real-world stage acts (rotors and motor lag, thrust loss, wind and drag, released cables);
5. the plant advances ``sim.substeps`` RK4 steps with cable events resolved (:mod:`._plant`);
6. the row (:class:`Log`) is assembled and flattened;
7. the period's status code is folded into the run's status (:func:`fold_status`);
8. the metrics accumulators take the row when it is valid (:mod:`._metrics`);
9. the carry advances, or holds where the run has halted.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from ..dynamics import BodyParams
from ..dynamics import _lanes as plant_lanes
from ._batching import _controller_with_check, _finite, _lane_last_plant
from ._metrics import accumulate
from ._plant import Period, plant_period
from ._types import DIVERGED, EVENT_LIMIT, LCP_FAILED, OK, Built, Carry, Flags, Log, SimParams, Trial


def status_code(p: Period, bound, row_finite):
    """The period's status code (an index into :data:`STATUS`): ``diverged`` when a state
    component is not finite or beyond ``bound`` or the row is not finite, else ``lcp_failed``,
    else ``event_limit``, else ``ok``."""
    # NaN and inf fail the comparison too, so one bound check covers them.
    biggest = jnp.max(jnp.stack([jnp.max(jnp.abs(x)) for x in jax.tree_util.tree_leaves(p.state)]))
    finite = (biggest < bound) & row_finite
    return jnp.where(~finite, DIVERGED, jnp.where(~p.lcp_ok, LCP_FAILED, jnp.where(p.event_limit, EVENT_LIMIT, OK)))


def fold_status(flags: Flags, code, *, live, row_finite, t, dt, sp: SimParams) -> tuple[Flags, Any]:
    """Fold one period's status ``code`` into the run's :class:`Flags`; returns ``(flags, halt)``.

    The first failure and its time are kept: ``t_fail`` is the end of the period (``t + dt``), or
    the row's own time ``t`` when the row itself is not finite. ``halt`` (the run stops here) is a
    divergence, or any failure unless ``sim.on_failure = "record"`` (``sp.record``). Periods that
    are not ``live`` (after a halt, or past the run's ``n_steps``) change nothing.
    """
    first = live & (flags.status == OK) & (code != OK)
    halt = live & ((code == DIVERGED) | (~sp.record & (code != OK)))
    new = Flags(status=jnp.where(first, code, flags.status),
                t_fail=jnp.where(first, jnp.where(row_finite, t + dt, t), flags.t_fail),
                halted=flags.halted | halt)
    return new, halt


def control_period(b: Built, on_row=None, lanes: bool = False):
    """``period(carry, k, trial) -> (carry, row, flat_row, valid)``: control period ``k``.

    ``on_row``, when given, is called with the row (a :class:`Log` of tracers) as the step is
    traced: how the compiled program tells its caller the row layout without a second trace.
    ``lanes`` (batched programs): the plant and the controller run lane-last under ``vmap``
    (:func:`._batching._lane_last_plant`, :func:`._batching._lane_last_controller`) when they
    have that form (the built-in cable models; the built-in hierarchical controller, on every
    agent), and the row's finiteness is checked leaf by leaf (:func:`._batching._finite`).
    """
    dt, sub = b.dt, b.substeps
    h = dt / sub
    controller, reference = b.controller, b.reference
    world = b.world
    if lanes and plant_lanes.supports(b.plant.cable) and not isinstance(b.plant, BodyParams):
        plant = _lane_last_plant(h, sub)
    else:
        plant = lambda s, u, pp: plant_period(s, u, pp, h, sub)  # noqa: E731
    if lanes:
        controller = _controller_with_check(controller)

    def period(carry: Carry, k, tr: Trial):
        s, mem, ws = carry.state, carry.memory, carry.world
        pp, cp, sp = tr.plant, tr.control, tr.sim
        t = k * dt
        # 1. the reference: x_Ld .. its 4th derivative, (5, 3)
        ref = reference.derivatives(t, tr.ref)
        # 2. the world senses: what the controller measures, whom it may allocate to
        s_ctrl = s
        if world is not None:
            s_ctrl, alloc_live, wctx, ws = world.sense(k, t, s, ws, tr.world)
            cp = world.with_live(cp, alloc_live)
        # 3. the controller
        res = controller(t, s_ctrl, ref, cp, mem)
        (u, mem2, out), out_finite = res if lanes else (res, None)
        # 4. the world acts on the inputs and the plant's parameters
        ws2 = wrow = None
        if world is not None:
            u, pp, ws2, wrow = world.act(k, t, s, u, pp, wctx, ws, tr.world)
        # 5. the plant over the period
        p = plant(s, u, pp)
        # 6. the row, and one flat float vector of it (a single write per step instead of one
        #    per field, and one finiteness check)
        row = Log(t=t, state=s, f=u.f, tau=u.tau, T=p.tension, impulse=p.impulse, events=p.events,
                  correction=p.correction, lcp_ok=p.lcp_ok, x_Ld=out.x_Ld, x_id=out.x_id, t_d=out.t_d,
                  T_d=jnp.linalg.norm(out.t_d, axis=-1),
                  extra=out.extra if b.log_signals else _lean(out.extra), world=wrow)
        if on_row is not None:
            on_row(row)
        flat = _flatten(row)
        # Batched: leaf by leaf, the controller's signals checked by the controller (see
        # _controller_with_check); unbatched: the flat row, which the program returns anyway.
        row_finite = (_finite(row._replace(x_Ld=None, x_id=None, t_d=None, extra=None)) & out_finite) if lanes \
            else jnp.all(jnp.isfinite(flat))
        # 7. the status
        code = status_code(p, sp.bound, row_finite)
        live = ~carry.flags.halted & (k < sp.n_steps)
        flags, halt = fold_status(carry.flags, code, live=live, row_finite=row_finite, t=t, dt=dt, sp=sp)
        advance = live & ~halt
        valid = live & row_finite
        # 8. the metrics
        acc = accumulate(carry.acc._replace(world=None), row, pp, sp, valid)
        if world is not None:
            load_err = jnp.linalg.norm(s.x_L - out.x_Ld)
            acc = acc._replace(world=world.accumulate(carry.acc.world, wrow, t, load_err, tr.world, valid))
        # 9. the carry advances, or holds where the run has halted
        keep = lambda a, b_: jax.tree_util.tree_map(lambda x, y: jnp.where(advance, x, y), a, b_)  # noqa: E731
        new = Carry(state=keep(p.state, s), memory=keep(mem2, mem), flags=flags, acc=acc,
                    world=None if world is None else keep(ws2, ws))
        return new, row, flat, valid

    return period


def _lean(extra):
    """The controller's signals kept by ``sim.log_signals = false``: only ``alloc_infeasible``
    (a metric and a column), every other field None. The rows' cost is their bytes: a row padded
    with zeros to the full size cost as much as the full row, and without the hierarchical
    controller's 93 signal floats (of 185) the 3-UAV program took 2.53 against 2.88 us of CPU per
    step at best, 3.19 against 3.83 median (``benchmarks/bench_sim.py --rows-cost``)."""
    keep = ("alloc_infeasible", "q_Ld", "load_att_error")  # the last two: the rigid-body load's pose controller
    if "alloc_infeasible" in getattr(extra, "_fields", ()):
        return type(extra)(**{k: (getattr(extra, k) if k in keep else None) for k in extra._fields})
    return None


def _flatten(row):
    return jnp.concatenate([jnp.ravel(x).astype(float) for x in jax.tree_util.tree_leaves(row)])


def make_chunk(b: Built, chunk: int, *, rows: bool = True, on_row=None, stop_early: bool = False,
               lanes: bool = False):
    """A pure function advancing ``chunk`` control steps from step ``k0``.

    ``run_chunk(carry, trial, k0) -> (carry, flat_rows, valid)`` with ``carry`` a :class:`Carry`;
    ``flat_rows`` (chunk / log_every, D) are the kept rows, flattened in the
    layout of ``Runner.layout`` (the row's tree structure and leaf shapes), and ``valid`` (chunk / log_every,) marks the real ones. With
    ``rows=False`` only the carry comes back (metrics, no rows). ``on_row`` is passed to
    :func:`control_period`.

    ``stop_early`` (unbatched programs) runs the steps in a ``while_loop`` that ends when the
    run has halted or reached its ``n_steps``, instead of a ``scan`` over all ``chunk`` steps:
    a piece may then be as long as the whole run, and a run that stops, or ends inside the
    piece, computes nothing after that (its remaining rows are not ``valid``). The steps are the
    same; under ``vmap`` a per-lane loop condition would become a select over the whole carry
    at every step, so batched programs keep the ``scan``.
    """
    one = control_period(b, on_row, lanes=lanes)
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
        # (peeling the row step off the loop compiled it twice, 14 s instead of 6 s). The loop
        # carries two rows, the first step's in slot 0 and the others overwritten in slot 1,
        # instead of stacking all ``every`` rows and keeping one: ring's log_every grows with n,
        # so the stack was O(n^2) (n = 10^4: 200 rows of 4.3 MB; n = 10^5: 86 GB).
        step = jax.make_jaxpr(lambda c_, k: body(c_, k, tr), return_shape=True)
        closed, shapes = step(c, kb)
        out_tree = jax.tree_util.tree_structure(shapes)
        flat_shape = shapes[1][0]

        def one_step(st, j):
            c_, buf, va = st
            c_, (fl, v) = jax.tree_util.tree_unflatten(
                out_tree, jax.core.eval_jaxpr(closed.jaxpr, closed.consts, *jax.tree_util.tree_leaves((c_, kb + j))))
            first = j == 0
            buf = jax.lax.dynamic_update_index_in_dim(buf, fl, jnp.where(first, 0, 1), 0)
            return (c_, buf, jnp.where(first, v, va)), None

        init = (c, jnp.zeros((2,) + flat_shape.shape, flat_shape.dtype), jnp.zeros((), bool))
        (c, buf, va), _ = jax.lax.scan(one_step, init, jnp.arange(every))
        return c, (buf[0], va)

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
            return (i < R) & ~c.flags.halted & (k0 + every * i < tr.sim.n_steps)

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


