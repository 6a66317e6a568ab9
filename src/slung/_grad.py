"""Exact derivatives of a run's scalar cost: :func:`value_and_grad`, :func:`grad`, :func:`rollout`.

A run is a pure function of its per-trial data (:class:`slung.sim.Trial`: the plant's
parameters, the controller's gains and model, the reference's parameters, the initial state,
the real-world effects' parameters). :func:`rollout` exposes it as ``trial -> rows``, built
from the simulator's own control period (:func:`slung.sim.control_period`), so the derivative
is that of the very arithmetic a run does; nothing of the simulator is rewritten here.

Forward and reverse mode
------------------------
Forward mode (:func:`jax.jacfwd`) pushes one tangent per parameter through the run together
with it: it keeps nothing for a backward pass, but its price grows with the number of
parameters (the paper's controller with three UAVs has 9 + 7 x 3 x 3 = 72 gains: 2 s of
``paper-smooth`` with all 72 ran about 70 times as long as the forward run,
``benchmarks/bench_grad.py``). Reverse mode (:func:`jax.value_and_grad`) takes one backward pass
whatever the number of parameters. The run is scanned in pieces of about sqrt(steps) steps, each
under :func:`jax.checkpoint`, so the backward pass keeps the carry at each piece's start and
recomputes one piece at a time: memory of O(steps / piece + piece) states besides the rows.
``mode="auto"`` takes reverse mode above :data:`AUTO_REVERSE_ABOVE` (40) scalar parameters,
where its run time falls below forward mode's. For 20 s of ``paper-smooth`` and all 72 gains, on
a shared 2-core machine at a load of 8 to 9: reverse mode 4.1 s (156 s to compile), forward
mode 7.3 s (32 s to compile), the forward run (:func:`slung.simulate`) 0.19 s: the gradient
costs 22 times a forward run in reverse mode and 39 times in forward mode, against a target of
10 (``benchmarks/bench_grad.py --duration 20 --repeats 1 --mode both``).

JAX transposes no ``lax.while_loop``, and three of the plant's loops are ones: the event loop of
a step, the cable LCP's pivoting (:func:`slung.dynamics._cables.pivot_lcp`) and the event
bisection. The derivative program traces the first two in transposable forms (see
:mod:`slung.dynamics._transposable`): the event loop as its fixed cap of passes, each a
``lax.cond`` on the while loop's own condition; the LCP's active set found by the same pivoting
on no derivative, then solved once more on that set, which carries the derivative. The
bisection's loop sees no derivative (the located fraction's is the implicit-function rule below,
linear in the tangents, so it transposes). The simulator's programs are traced without them and
are unchanged. Plug-ins with loops of their own are refused in reverse mode: the constrained
allocations (``qp``, ``min-thrust``), whose active-set loop is a while loop.

Taut events
-----------
When a slack cable reaches its length inside a plant step, the plant locates the instant by
bisection on the step's Hermite interpolant and applies an inelastic impulse there. The event's
time depends on the parameters; differentiated through the bisection's comparisons its
derivative would be zero and the term dt*/dp lost. The located fraction carries the
implicit-function derivative instead (``slung.dynamics._plant._located``: dth = -(dg/dp)/(dg/dth)
at the root g = r_i - L_i = 0 of the cable that comes taut), so the segment up to the event, the
impulse there and the rest of the step move with it, and the jump of the impulse map (the
saltation) follows by the chain rule. ``tests/test_grad.py`` checks the derivative against
central differences through one taut event and through six. Where a small change of the
parameters makes an event appear or vanish, the cost itself is not differentiable (it has a kink
or a jump) and no derivative is meaningful there. One such place is known in advance and refused
(a :class:`ConfigError`): the cable lengths and the initial positions and velocities when the
run starts with a pull-only cable at its length, since a change either way starts that cable
slack or stretched.
"""

from __future__ import annotations

import dataclasses
import time
from collections import OrderedDict
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ._config import Scenario
from .errors import ConfigError
from .sim import OK, STATUS, Carry, Flags, Log, Trial, build, control_period
from .dynamics._transposable import transposable
from .sim._metrics import zero_acc

#: Short names for paths into the trial (``wrt``): any other dotted path into
#: :class:`slung.sim.Trial` (``plant.m``, ``state0.x_L``, ``ref.radius``, ``control.m``) works too.
ALIASES = {
    "gains": "control.gains",
    "mass": "plant.m",
    "load_mass": "plant.m_L",
    "cable_length": "plant.L",
    "drag": "world.aero.D",
    "load_drag": "world.aero.c_L",
}


#: :attr:`Gradient.status` of an ``"ok"`` run whose derivative is not finite (a function that
#: autodiff cannot differentiate at a point the run passed, such as a square root at zero).
NOT_FINITE = "derivative_not_finite"


class Gradient(NamedTuple):
    """What :func:`value_and_grad` returns (a NamedTuple; ``g.value`` and ``g.grad`` are the
    fields most read).

    Attributes
    ----------
    value : float
        the cost of the run (NaN when ``status`` is not ``"ok"``)
    grad : dict
        ``{path: derivative}``, each derivative shaped like the parameter it is taken with
        respect to (a pytree such as :class:`slung.control.Gains` for ``"gains"``); NaN when
        ``status`` is not ``"ok"``
    status : str
        the run's status (:data:`slung.STATUS`): only an ``"ok"`` run has a cost and derivative;
        ``"derivative_not_finite"`` (:data:`NOT_FINITE`) for an ok run whose derivative has a
        non-finite component (the value is then the run's, the derivative as computed)
    t_fail : float or None
        time of the first failure, s
    events : int
        located taut events in the run (the derivative includes their times' dependence on the
        parameters, see :mod:`slung._grad`)
    mode : str
        ``"forward"`` or ``"reverse"``: the mode the derivative was taken in (see
        :func:`value_and_grad`)
    compile_time : float
        seconds spent compiling the derivative program (0 when a run of the same static parts,
        duration, parameters and cost function compiled it before in this process)
    run_time : float
        seconds spent running it
    """

    value: float
    grad: dict
    status: str
    t_fail: float | None
    events: int
    compile_time: float
    run_time: float
    mode: str = "forward"


def _resolve(path: str) -> tuple[str, ...]:
    if not isinstance(path, str) or not path:
        raise ConfigError(f"wrt: expected parameter names such as 'gains' or 'plant.m' (got {path!r})")
    head, _, tail = path.partition(".")
    return tuple(ALIASES.get(head, head).split(".")) + (tuple(tail.split(".")) if tail else ())


def _get(tree, parts, name):
    node = tree
    for p in parts:
        if node is None or not hasattr(node, p) or p.startswith("_"):
            raise ConfigError(f"wrt: {name}: no such parameter in this run (see slung.sim.Trial)")
        node = getattr(node, p)
    leaves = jax.tree_util.tree_leaves(node)
    if not leaves or any(not jnp.issubdtype(jnp.result_type(x), jnp.floating) for x in leaves):
        raise ConfigError(f"wrt: {name}: not a real-valued parameter")
    return node


def _set(tree, parts, value):
    if not parts:
        return value
    child = _set(getattr(tree, parts[0]), parts[1:], value)
    if dataclasses.is_dataclass(tree):
        return dataclasses.replace(tree, **{parts[0]: child})
    return tree._replace(**{parts[0]: child})


def _carry0(b, tr: Trial) -> Carry:
    """The run's first carry for trial ``tr`` (its own initial state: a parameter like any other)."""
    flags = Flags(jnp.asarray(OK), jnp.asarray(np.nan), jnp.asarray(False))
    acc = zero_acc(b.plant.L.shape[0])
    if b.world is None:
        return Carry(tr.state0, tr.memory0, flags, acc)
    return Carry(tr.state0, tr.memory0, flags, acc._replace(world=b.world.acc0()), b.world.init(tr.state0))


def rollout(scenario: Scenario, **plugins) -> tuple[Callable, Trial]:
    """A run as a pure function of its per-trial data: ``(fn, trial)``.

    ``fn(trial) -> (log, flags)``: ``log`` a :class:`slung.Log` of JAX arrays with a row for every
    control period (``n_steps`` rows, whatever ``sim.log_every``), ``flags`` the run's
    :class:`slung.sim.Flags` (status code, t_fail, halted). ``trial`` is the scenario's own
    :class:`slung.sim.Trial`; replace any of its leaves and call ``fn`` (under ``jax.jit``,
    ``jax.jvp`` or ``jax.jacfwd``). Rows after a halt hold the state at the halt.

    The step is the simulator's :func:`slung.sim.control_period`, scanned over the run; the
    rows equal those of :func:`slung.simulate` to rounding (the program is compiled apart, so
    XLA may fuse it differently; the tests check 1e-12).

    Parameters
    ----------
    scenario : Scenario
    **plugins
        ``controller``, ``allocation``, ``reference``, ``cables``, ``attitude``, as for
        :func:`slung.simulate`.
    """
    fn, tr, _ = _rollout(scenario, plugins)
    return fn, tr


def _rollout(scenario, plugins, chunk=None):
    """:func:`rollout`, with the :class:`slung.sim.Built` it was made from. With ``chunk`` (steps),
    the run is scanned in pieces of that many steps, each under :func:`jax.checkpoint`: a
    reverse-mode derivative then keeps the carry at each piece's start and recomputes one piece
    at a time, so its memory is O(steps / chunk + chunk) states, not O(steps) (the rows the cost
    reads are kept whole either way)."""
    if not isinstance(scenario, Scenario):
        raise ConfigError(f"scenario: expected a slung.Scenario (got {type(scenario).__name__})")
    b = build(scenario, **plugins)
    period = control_period(b)

    def fn(tr: Trial):
        def body(c, k):
            c, row, _, _ = period(c, k, tr)
            return c, row

        if chunk is None:
            carry, log = jax.lax.scan(body, _carry0(b, tr), jnp.arange(b.n_steps))
            return log, carry.flags
        piece = jax.checkpoint(lambda c, ks: jax.lax.scan(body, c, ks), prevent_cse=False)
        n, C = b.n_steps, min(chunk, b.n_steps)
        N = n // C
        carry, log = jax.lax.scan(piece, _carry0(b, tr), jnp.arange(N * C).reshape(N, C))
        log = jax.tree_util.tree_map(lambda x: x.reshape((N * C,) + x.shape[2:]), log)
        if n > N * C:  # the steps left after the whole pieces: one piece more
            carry, rest = piece(carry, jnp.arange(N * C, n))
            log = jax.tree_util.tree_map(lambda a, r: jnp.concatenate([a, r]), log, rest)
        return log, carry.flags

    return fn, b.trial(), b


def _chunk(n_steps: int) -> int:
    """Steps per checkpointed piece for a reverse-mode derivative of ``n_steps`` steps: the divisor
    of ``n_steps`` nearest its square root from above (within a factor 2; otherwise the root
    itself, with one shorter piece at the end), which minimises steps / chunk + chunk."""
    root = max(1, int(np.ceil(np.sqrt(n_steps))))
    for c in range(root, 2 * root + 1):
        if n_steps % c == 0:
            return c
    return root


#: Parameters that move the start off the cable constraint while the cables start at length.
_KINKED = {("plant",): "cable_length", ("plant", "L"): "cable_length", ("state0",): "state0",
           ("state0", "x"): "state0.x", ("state0", "x_L"): "state0.x_L", ("state0", "v"): "state0.v",
           ("state0", "v_L"): "state0.v_L"}


def _refuse_kinks(tr: Trial, paths: dict) -> None:
    """A ConfigError for a parameter in which the cost has a kink at the start: with a cable at
    its length, a longer cable (or a position or velocity moved along it) starts slack and a
    shorter one starts stretched (projected back), so the two one-sided derivatives differ and
    the forward-mode tangent (0 through the inactive projection) is neither."""
    from .dynamics import at_length

    if tr.plant.rigid or not np.any(np.asarray(at_length(tr.state0, tr.plant))):
        return  # a rod's length is always enforced (bilateral projection): smooth in it
    for name, parts in paths.items():
        if parts in _KINKED:
            raise ConfigError(f"wrt: {name}: the run starts with a cable at its length, where its cost is not "
                              "differentiable in this parameter (a change either way starts a cable slack or "
                              "stretched); start with the cables slack, or use another parameter")


def _cost_fn(cost) -> Callable:
    from . import costs as _costs

    if isinstance(cost, str):
        if cost not in _costs.BUILTIN:
            raise ConfigError(f"cost: unknown built-in cost {cost!r} (known: {', '.join(sorted(_costs.BUILTIN))})")
        return _costs.BUILTIN[cost]
    if not callable(cost):
        raise ConfigError(f"cost: expected a function of the rows or a built-in cost's name (got {cost!r})")
    return cost


_PROGRAMS: "OrderedDict[tuple, Any]" = OrderedDict()
_PROGRAM_CACHE = 8


#: ``mode="auto"`` takes reverse mode for more scalar parameters than this, forward mode otherwise.
AUTO_REVERSE_ABOVE = 40

#: Allocations whose loops have no transposable form yet (the constrained QPs' active-set loop).
_FORWARD_ONLY_ALLOCATIONS = ("qp", "min-thrust")

_MODES = ("forward", "reverse", "auto")


def _allocation_name(scenario, plugins) -> str:
    a = plugins.get("allocation")
    if a is None:
        return scenario.allocation.method
    return a if isinstance(a, str) else str(getattr(a, "name", type(a).__name__))


def _mode(mode, n_params, allocation) -> str:
    """The mode a derivative takes: ``"forward"`` or ``"reverse"`` (see :func:`value_and_grad`)."""
    if mode not in _MODES:
        raise ConfigError(f"mode: expected one of {', '.join(_MODES)} (got {mode!r})")
    reversible = allocation not in _FORWARD_ONLY_ALLOCATIONS
    if mode == "reverse" and not reversible:
        raise ConfigError(f"allocation.method: {allocation!r} has no reverse-mode derivative yet (its active-set "
                          "loop is differentiable in forward mode only); use mode='forward'")
    if mode == "auto":
        return "reverse" if reversible and n_params > AUTO_REVERSE_ABOVE else "forward"
    return mode


_FORWARD_ONLY_LOOP = "Reverse-mode differentiation does not work for lax.while_loop"


def _program(cost, scenario, wrt, plugins, mode="forward"):
    """The compiled derivative program: ``(prog, theta0, trial, unravel, compile seconds, mode)``;
    ``prog(theta, trial) -> (d cost / d theta, (cost, status, t_fail, events))``, theta the
    chosen parameters raveled into one vector (``unravel`` gives back ``{path: value}``).

    The trial is an argument, not a constant, so runs that differ only in data (other gains,
    masses, initial state) share one program, kept per process: a tuning loop compiles once
    (the compile seconds are then 0). The key is the cost function itself, the parameters, the
    scenario's static parts, its step count and the trial's shapes."""
    f = _cost_fn(cost)
    if mode not in _MODES:
        raise ConfigError(f"mode: expected one of {', '.join(_MODES)} (got {mode!r})")
    wrt = (wrt,) if isinstance(wrt, str) else tuple(wrt)
    if not wrt:
        raise ConfigError("wrt: name at least one parameter")
    batch = isinstance(scenario, (list, tuple))
    scenarios = list(scenario) if batch else [scenario]
    if not scenarios:
        raise ConfigError("scenario: an empty list of trials")
    fn, tr0, b = _rollout(scenarios[0], plugins)
    paths = {name: _resolve(name) for name in wrt}
    _refuse_kinks(tr0, paths)
    theta0, unravel = ravel_pytree({name: _get(tr0, parts, name) for name, parts in paths.items()})
    mode = _mode(mode, int(theta0.size), _allocation_name(scenarios[0], plugins))
    if mode == "reverse":
        fn = _rollout(scenarios[0], plugins, chunk=_chunk(b.n_steps))[0]
    trials = [tr0]
    for i, sc in enumerate(scenarios[1:], 1):
        _, tr_i, b_i = _rollout(sc, plugins)
        if b_i.static != b.static or b_i.n_steps != b.n_steps or \
                jax.tree_util.tree_structure(tr_i) != jax.tree_util.tree_structure(tr0):
            raise ConfigError(f"scenario: trial {i} differs from trial 0 in a static part or its duration")
        _refuse_kinks(tr_i, paths)
        th_i = ravel_pytree({name: _get(tr_i, parts, name) for name, parts in paths.items()})[0]
        if not np.array_equal(np.asarray(th_i), np.asarray(theta0)):
            raise ConfigError(f"wrt: {', '.join(wrt)}: differ between the trials; the derivative of their mean "
                              "is taken with respect to parameters they share")
        trials.append(tr_i)
    tr_in = jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(y) for y in x]), *trials) if batch else tr0
    key = (f, wrt, mode, b.static, b.n_steps, len(trials) if batch else None, jax.tree_util.tree_structure(tr0),
           tuple((np.shape(x), jnp.result_type(x)) for x in jax.tree_util.tree_leaves(tr0)))
    if key in _PROGRAMS:
        _PROGRAMS.move_to_end(key)
        return _PROGRAMS[key], theta0, tr_in, unravel, 0.0, mode

    def one(theta, tr):
        for name, value in unravel(theta).items():
            tr = _set(tr, paths[name], value)
        log, flags = fn(tr)
        v = jnp.asarray(f(log), float)
        if v.shape != ():
            raise ConfigError(f"cost: must return a scalar (got shape {v.shape})")
        return v, flags.status, flags.t_fail, jnp.sum(log.events)

    def objective(theta, tr):
        if not batch:
            v, status, t_fail, events = one(theta, tr)
            return v, (v, status, t_fail, events)
        v, status, t_fail, events = jax.vmap(one, in_axes=(None, 0))(theta, tr)
        # the first failing trial's status and time (all ok: status 0)
        first = jnp.argmax(status != OK)
        m = jnp.mean(v)
        return m, (m, status[first], t_fail[first], jnp.sum(events))

    t0 = time.perf_counter()
    if mode == "forward":
        prog = jax.jit(jax.jacfwd(objective, has_aux=True)).lower(theta0, tr_in).compile()
    else:
        def reverse(theta, tr):
            (_, aux), g = jax.value_and_grad(objective, has_aux=True)(theta, tr)
            return g, aux

        try:
            with transposable():  # the plant's loops in their transposable forms
                prog = jax.jit(reverse).lower(theta0, tr_in).compile()
        except ValueError as e:  # a plug-in's own while loop
            if _FORWARD_ONLY_LOOP not in str(e):
                raise
            raise ConfigError("mode: 'reverse': a plug-in of this run has a loop that is differentiable in forward "
                              "mode only; use mode='forward'") from None
    compile_time = time.perf_counter() - t0
    _PROGRAMS[key] = prog
    while len(_PROGRAMS) > _PROGRAM_CACHE:
        _PROGRAMS.popitem(last=False)
    return prog, theta0, tr_in, unravel, compile_time, mode


def value_and_grad(cost, scenario: "Scenario | list[Scenario]", wrt=("gains",), mode: str = "auto",
                   **plugins) -> Gradient:
    """A run's scalar cost and its exact derivative with respect to chosen parameters.

    In forward mode (:func:`jax.jacfwd`, one tangent per scalar parameter, pushed through the run
    together with it) or in reverse mode (:func:`jax.value_and_grad`, one backward pass over
    checkpointed pieces of the run, whatever the number of parameters); see :mod:`slung._grad`
    for the two modes and how taut events are differentiated.

    Parameters
    ----------
    cost : callable or str
        ``cost(log) -> scalar``, a JAX function of the rows (a :class:`slung.Log` of arrays with
        a leading axis of one row per control period; e.g. ``log.state.x_L``, ``log.x_Ld``,
        ``log.f``), or the name of a built-in cost in :mod:`slung.costs`
        (``"rms_load_error"``, ``"thrust_penalty"``, ...).
    scenario : Scenario or list of Scenario
        The run (its duration sets the rows' count); or trials that share their static parts and
        duration (wind seeds, mass errors: a Monte Carlo batch), whose mean cost is taken, run
        together in one ``vmap``-ed program. The named parameters must then be equal in every
        trial (the derivative is with respect to what they share), and the status is that of the
        first trial that failed.
    wrt : str or sequence of str
        The parameters: ``"gains"`` (every gain of the controller), a field of them
        (``"gains.kpL"``), the plant's ``"plant.m"``, ``"plant.L"``, ``"plant.m_L"``,
        ``"plant.J"`` (aliases ``"mass"``, ``"cable_length"``, ``"load_mass"``), the drag
        ``"drag"`` and ``"load_drag"`` (when ``[aero]`` is on), the initial state
        ``"state0"`` or a field of it (``"state0.x_L"``), the reference's parameters ``"ref"``
        or a field (``"ref.radius"``), the controller's own model ``"control.m"``; any dotted
        path into :class:`slung.sim.Trial`. The plant's and the controller's masses are
        separate: ``"plant.m"`` perturbs the true masses with the controller's model held.
    mode : {"auto", "forward", "reverse"}
        ``"forward"``: a tangent per scalar parameter, so its cost grows with their number and its
        memory does not grow with the run's length. ``"reverse"``: one backward pass, whose cost
        does not grow with the number of parameters, with memory of O(steps / chunk + chunk)
        states (pieces of about sqrt(steps) steps, each recomputed in the backward pass) besides
        the rows; refused with a :class:`ConfigError` for the constrained allocations (``qp``,
        ``min-thrust``), whose active-set loop has no transposable form yet. ``"auto"`` (the
        default): reverse mode for more than :data:`AUTO_REVERSE_ABOVE` (40) scalar parameters
        where it is offered, forward mode otherwise. 40 is where the two modes' run times cross:
        for 20 s of ``paper-smooth`` a backward pass ran as long as about 40 tangents (4.1 s
        against 7.3 s for 72 tangents, ``benchmarks/bench_grad.py --mode both``); reverse mode's
        program also compiled about 5 times as long (156 s against 32 s), which favours forward
        mode for a derivative taken only once. The two modes agree to
        rounding (the tests check 1e-9).
    **plugins
        ``controller``, ``allocation``, ``reference``, ``cables``, ``attitude``, as for
        :func:`slung.simulate`.

    Returns
    -------
    Gradient
        ``value``, ``grad`` (``{path: derivative}``, each shaped like its parameter), the run's
        ``status``, ``t_fail`` and ``events``, and the compile and run seconds. A run that does
        not end ``"ok"`` has a NaN value and derivative, with its status saying why.
    """
    prog, theta0, tr0, unravel, compile_time, mode = _program(cost, scenario, wrt, plugins, mode)
    t0 = time.perf_counter()
    g, (v, status, t_fail, events) = jax.block_until_ready(prog(theta0, tr0))
    run_time = time.perf_counter() - t0
    status = int(status)
    g = np.asarray(g)
    value = float(v)
    name = STATUS[status]
    if status != OK:
        value, g = float("nan"), np.full_like(g, np.nan)
    elif not np.all(np.isfinite(g)):  # an ok run through a point autodiff cannot differentiate
        name = NOT_FINITE
    return Gradient(value=value, grad=jax.tree_util.tree_map(np.asarray, unravel(g)), status=name,
                    t_fail=None if status == OK else float(t_fail), events=int(events),
                    compile_time=compile_time, run_time=run_time, mode=mode)


def grad(cost, scenario: Scenario, wrt=("gains",), mode: str = "auto", **plugins) -> dict:
    """The derivative of a run's cost, ``{path: derivative}``: :func:`value_and_grad`'s ``grad``.

    Raises a RuntimeError naming the status when the run does not end ``"ok"`` or its derivative
    is not finite; :func:`value_and_grad` returns the status instead.

    Parameters
    ----------
    cost : callable or str
        ``cost(log) -> scalar``, or a built-in cost's name, as for :func:`value_and_grad`.
    scenario : Scenario or list of Scenario
        The run, or trials whose mean cost is taken, as for :func:`value_and_grad`.
    wrt : str or sequence of str
        The parameters, as for :func:`value_and_grad`.
    mode : {"auto", "forward", "reverse"}
        The mode, as for :func:`value_and_grad`.
    **plugins
        ``controller``, ``allocation``, ``reference``, ``cables``, ``attitude``, as for
        :func:`slung.simulate`.
    """
    out = value_and_grad(cost, scenario, wrt, mode, **plugins)
    if out.status != "ok":
        raise RuntimeError(f"run: ended {out.status!r} (t_fail = {out.t_fail} s): no finite derivative")
    return out.grad
