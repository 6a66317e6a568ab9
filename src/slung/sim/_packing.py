"""Packing pytrees into single vectors for the compiled chunk program, and unpacking its rows."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._types import Log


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


