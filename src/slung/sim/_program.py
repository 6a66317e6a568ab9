"""Compiled chunk programs, kept per process (and on disk by :mod:`slung._program_cache`)."""

from __future__ import annotations

import time
from collections import OrderedDict
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .. import _program_cache
from .._jaxsetup import compile_lowered, compiler_options, jax_cache_off
from ..errors import ConfigError
from ._build import carry0 as _carry0
from ._packing import Packer, SharedRef, _layout_of
from ._step import make_chunk
from ._types import Built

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
    try:
        lowered = jax.jit(fn).lower(c_in, t_in, jnp.asarray(0))
    except ConfigError as e:  # a plug-in's contract broken as it is traced: its one line, without jax's note
        raise ConfigError(str(e).split("\n", 1)[0]) from None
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


