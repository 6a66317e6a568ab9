"""Reverse-mode derivatives of a run's cost (slung.value_and_grad(mode="reverse")) against forward mode.

Oracle: forward mode (jax.jacfwd through the simulator's own while loops), itself checked against
central differences in tests/test_grad.py. The two modes do the same arithmetic in another order
(reverse mode runs the plant's loops in their transposable forms, see
slung.dynamics._transposable, and recomputes checkpointed pieces of the run), so they agree to
rounding: 1e-9 relative to the largest component, on a run with no event, one with one taut
event (whose derivative holds the located time's implicit-function term) and one with three.

The three runs last 0.2 s and take the derivative in the same parameters, so that they differ only
in data (the load's start) and share one forward and one reverse program (slung._grad keeps them
per process): the three tests are one unit of work under ``--dist loadgroup`` (tests/conftest.py).
"""

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree
import numpy as np
import pytest

import slung
from slung import _grad
from slung.errors import ConfigError

from test_grad import _scenario


def _flat(tree):
    return np.asarray(ravel_pytree(jax.tree_util.tree_map(np.asarray, tree))[0])


def _agree(sc, names, events):
    fwd = slung.value_and_grad("rms_load_error", sc, wrt=names, mode="forward")
    rev = slung.value_and_grad("rms_load_error", sc, wrt=names, mode="reverse")
    assert fwd.mode == "forward" and rev.mode == "reverse"
    assert fwd.status == rev.status == "ok" and fwd.events == rev.events == events
    assert abs(rev.value - fwd.value) <= 1e-12 * abs(fwd.value)
    a, b = _flat(rev.grad), _flat(fwd.grad)
    rel = float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
    assert rel < 1e-9, rel
    return rel


def test_mode_is_checked_and_forward_only_allocations_are_refused_in_reverse_mode():
    sc = _scenario(0.01)
    with pytest.raises(ConfigError, match=r"^mode: expected one of forward, reverse, auto"):
        slung.value_and_grad("rms_load_error", sc, wrt="gains.kpL", mode="sideways")
    qp = sc.updated(**{"allocation.method": "qp"})
    with pytest.raises(ConfigError, match=r"^allocation\.method: 'qp' has no reverse-mode derivative"):
        slung.value_and_grad("rms_load_error", qp, wrt="gains.kpL", mode="reverse")
    # auto: reverse above the threshold, forward at or below it and wherever reverse is refused
    assert _grad._mode("auto", _grad.AUTO_REVERSE_ABOVE + 1, "paper") == "reverse"
    assert _grad._mode("auto", _grad.AUTO_REVERSE_ABOVE, "paper") == "forward"
    assert _grad._mode("auto", 72, "qp") == "forward"


def test_checkpointed_pieces_cover_the_run():
    for n in (1, 7, 50, 97, 2000, 20000):
        c = _grad._chunk(n)
        assert 1 <= c <= n and (n % c == 0 or c == int(np.ceil(np.sqrt(n))))
        assert c <= 2 * int(np.ceil(np.sqrt(n)))
    assert _grad._chunk(20000) == 160 and _grad._chunk(97) == 10  # 97 is prime: pieces of 10 and one of 7


#: The parameters of every oracle below: all the gains, the controller's load mass and the UAVs'
#: masses (about 30 derivatives, each through the same events).
WRT = ["gains", "load_mass", "mass"]


@pytest.mark.slow
def test_reverse_equals_forward_without_events():
    # 0.2 s: 200 steps in pieces of 20 (the checkpointed scan), no cable comes taut
    _agree(_scenario(0.2), WRT, events=0)


@pytest.mark.slow
def test_reverse_equals_forward_through_one_taut_event():
    # cable 3 starts slack and comes taut alone at 32 ms: the located time's implicit term is in both
    _agree(_scenario(0.2, swing=0.05), WRT, events=1)


@pytest.mark.slow
def test_reverse_equals_forward_through_several_taut_events():
    # the load dropped 5 mm onto its cables: three events in 0.2 s, the later ones as it rebounds
    _agree(_scenario(0.2, dz=0.005), WRT, events=3)



def test_transposable_lcp_has_the_solution_and_derivative_of_the_pivoting_one():
    # a 5-cable LCP whose solution has cables on and off its active set, and one not in K
    from slung.dynamics import _transposable, solve_lcp

    rng = np.random.default_rng(3)
    alpha = rng.normal(size=(5, 3))
    alpha /= np.linalg.norm(alpha, axis=1, keepdims=True)
    m, m_L, b = rng.uniform(0.5, 2.0, 5), 0.3, np.array([2.0, -1.0, 0.5, 3.0, -0.2])
    K = np.array([True, True, True, True, False])
    w = rng.normal(size=5)

    def f(m, alpha, b):
        z, ok = solve_lcp(m, m_L, alpha, b, K)
        return jnp.sum(w * z), (z, ok)

    v0, (z0, ok0) = jax.jit(f)(m, alpha, b)
    jac = jax.jit(jax.jacfwd(lambda *a: f(*a)[0], argnums=(0, 1, 2)))(m, alpha, b)
    assert bool(ok0) and 0 < int(np.sum(np.asarray(z0) > 0)) < 4  # a proper, nontrivial active set
    # the simulator's form is the pivoting while loop, which reverse mode cannot go through
    with pytest.raises(ValueError, match="Reverse-mode differentiation does not work for lax.while_loop"):
        jax.grad(lambda b_: f(m, alpha, b_)[0])(b)
    with _transposable.transposable():
        (v1, (z1, ok1)), g = jax.jit(jax.value_and_grad(f, argnums=(0, 1, 2), has_aux=True))(m, alpha, b)
    assert not _transposable.on()
    assert bool(ok1) and abs(float(v1) - float(v0)) <= 1e-14 * float(np.sum(np.abs(w * np.asarray(z0))))
    np.testing.assert_allclose(np.asarray(z1), np.asarray(z0), rtol=1e-14, atol=0)
    for a, e in zip(g, jac):
        np.testing.assert_allclose(np.asarray(a), np.asarray(e), rtol=1e-12, atol=1e-14)
