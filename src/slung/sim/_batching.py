"""Batched programs: the plant and the built-in controller run lane-last under ``vmap``, and the
rows' finiteness is checked leaf by leaf."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..control import _lanes as control_lanes
from ..dynamics import _lanes as plant_lanes
from ._plant import plant_period as _plant_period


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


