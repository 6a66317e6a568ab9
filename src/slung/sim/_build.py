"""A validated scenario as per-trial pytrees and the static parts of its program."""

from __future__ import annotations

import numpy as np

from .. import world as _world
from .._jaxsetup import establish
from .._config import Scenario
from .._registry import ALLOCATIONS, ATTITUDE_LAWS, CABLE_MODELS, CONTROLLERS
from ..dynamics import BodyParams, BodyState, Params, State
from ..errors import ConfigError
from ..plugins import Allocation, AttitudeLaw, CableModel, Controller, Reference, adapt
from ..reference import from_scenario as _reference_from_scenario
from ._metrics import zero_acc
from ._types import OK, Built, Carry, Flags, SimParams


def _lookup(registry, value, default_name, base, argument):
    """The plug-in ``value`` (an object or a registered name; None: the scenario's ``default_name``)
    in the role of ``base``; a bad value is a ConfigError naming ``argument``."""
    if value is None:
        return registry.get(default_name)
    if isinstance(value, str):
        return registry.get(value)
    return adapt(value, base, argument)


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
    establish()  # float64 and slung's XLA options (see slung._jaxsetup); no-op once done
    # Every plug-in in its role's base (slung.plugins): the hooks have defaults, so none is probed.
    allocate = _lookup(ALLOCATIONS, allocation, sc.allocation.method, Allocation, "allocation")
    sc = allocate.start(sc)  # an allocation may start from its own hover formation (min-thrust)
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
    cable = _lookup(CABLE_MODELS, cables, sc.sim.cables, CableModel, "cables")
    plant = Params(f(sc.team.mass), f(sc.team.inertia), f(sc.team.cable_length), f(sc.load.mass), f(sc.sim.gravity),
                   cable)
    if sc.load.kind == "rigid":  # the load's pose joins the state, its inertia and attachments the parameters
        qL = np.array([1.0, 0, 0, 0]) if sc.load.quaternion is None else np.asarray(sc.load.quaternion, float)
        state0 = BodyState(*state0, f(qL / np.linalg.norm(qL)),
                           f(np.zeros(3) if sc.load.body_rate is None else sc.load.body_rate))
        plant = BodyParams(plant.m, plant.J, plant.L, plant.m_L, plant.g, f(sc.load.inertia),
                           f(sc.load.attachment_points(n)), cable)

    ref_fn, ref_params = _reference_from_scenario(sc)
    if reference is not None:
        if isinstance(reference, tuple):
            if len(reference) != 2:
                raise ConfigError("reference: expected a function or a (function, params) pair")
            ref_fn, ref_params = reference
        else:
            ref_fn = reference
    ref_fn = adapt(ref_fn, Reference, "reference")

    att = _lookup(ATTITUDE_LAWS, attitude, sc.gains.attitude.law, AttitudeLaw, "attitude").specialise(sc)
    ctrl = _lookup(CONTROLLERS, controller, sc.controller.law, Controller, "controller")
    ctrl = adapt(ctrl.specialise(sc, allocate=allocate, attitude=att), Controller, "controller")
    model = _world.controller_plant(sc, plant)  # the controller's masses (controller.load_mass, uav_mass)
    control, memory0 = ctrl.init(sc, model)
    att_params = att.params(sc)
    if att_params is not None and getattr(control, "attitude", "absent") is None:
        control = control._replace(attitude=att_params)

    n_steps = int(round(sc.sim.duration / sc.sim.control_dt))
    # a row every log_every steps from step 0: beyond the run's length that is its first row alone,
    # which log_every = n_steps also keeps (so a piece's length never exceeds the run's rounding)
    log_every = min(int(sc.sim.log_every), max(1, n_steps))
    sim = SimParams(np.asarray(n_steps), f(sc.sim.divergence_bound), f(sc.sim.settle_time),
                    np.asarray(sc.sim.on_failure == "record"))
    world = _world.World(sc) if _world.enabled(sc) else None
    return Built(plant, control, ref_params, state0, memory0, sim, ctrl, ref_fn, sc.sim.control_dt,
                 sc.sim.substeps, n_steps, log_every, world, sc.sim.log_signals)


def carry0(b: Built) -> Carry:
    """The carry at the run's start: the initial state and memory, status ok, empty metrics."""
    flags = Flags(np.asarray(OK), np.asarray(np.nan), np.asarray(False))
    acc = zero_acc(b.plant.L.shape[0])
    if isinstance(b.plant, BodyParams):
        acc = acc._replace(pose=(np.zeros(2), np.zeros(2)))
    if b.world is None:
        return Carry(b.state0, b.memory0, flags, acc)
    return Carry(b.state0, b.memory0, flags, acc._replace(world=b.world.acc0()), b.world.init(b.state0))
