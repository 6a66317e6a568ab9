"""One active-set search, many derivatives: ``plan`` + ``at`` of the constrained allocations give
the same split and the same derivatives as ``allocate``, for problems on the fast path, with an
active set, and infeasible (the least-violation fallback)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from slung import allocation_qp as aq
from test_qp_allocation import _instance, _team


def _both(kind, tm, ctx, F, dF, ddF):
    alloc = aq.QP if kind == "qp" else aq.MIN_THRUST
    ref = jnp.zeros((5, 3)).at[2].set(ctx.a_Ld)

    def orders(split):
        split_d = lambda F, dF: jax.jvp(split, (F,), (dF,))
        (t, dt), (_, ddt) = jax.jvp(split_d, (F, dF), (dF, ddF))
        return t, dt, ddt

    old = jax.jit(lambda F, dF, ddF: orders(lambda F: aq.allocate(F, tm, ctx, kind).t))(F, dF, ddF)

    def planned(F, dF, ddF):
        plan = alloc.plan(F, tm, ref)
        return orders(lambda F: alloc.at(F, tm, ref, plan))

    new = jax.jit(planned)(F, dF, ddF)
    status = int(aq.allocate(F, tm, ctx, kind).status)
    return old, new, status


@pytest.mark.parametrize("kind", ["qp", "min-thrust"])
def test_planned_split_and_derivatives_equal_the_full_solve(kind):
    rng = np.random.default_rng(2026)
    seen = set()
    for case in range(24):
        n = int(rng.integers(2, 7))
        p, F, a_Ld = _instance(rng, n)
        if case % 6 == 5:  # a team that cannot lift the load: infeasible, least-violation split
            p["f_max"] = 0.3 * p["f_max"]
        tm, ctx = _team(p), aq.Context(jnp.asarray(a_Ld))
        F = jnp.asarray(F)
        dF, ddF = (jnp.asarray(rng.normal(size=3)) * 0.05 * float(jnp.linalg.norm(F)) for _ in range(2))
        old, new, status = _both(kind, tm, ctx, F, dF, ddF)
        seen.add(status)
        for a, b in zip(old, new):
            np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(a))))
    assert 0 in seen and 1 in seen, seen
