"""The run's types: the rows (:class:`Log`), the metric accumulators (:class:`Acc`), the status
(:class:`Flags`), the per-trial pytrees (:class:`Trial`, :class:`SimParams`), what the scan
carries from one control period to the next (:class:`Carry`) and a built scenario
(:class:`Built`)."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

from ..dynamics import Params, State

STATUS = ("ok", "diverged", "lcp_failed", "event_limit")
OK, DIVERGED, LCP_FAILED, EVENT_LIMIT = range(4)
STATUS_MESSAGES = {
    "ok": "the run reached its duration",
    "diverged": "a state component was not finite or beyond sim.divergence_bound, or a logged value was not finite",
    "lcp_failed": "a cable LCP did not converge",
    "event_limit": "more taut cable events in one plant step than it resolves",
}
"""What each status means (``Result.status`` is one of :data:`STATUS`)."""


class Log(NamedTuple):
    """The logged rows: one per kept control step (leading axis time), SI units.

    One row of the scan has the same fields without the time axis; its layout is read off the
    trace that compiles the step. Inputs are the ones applied over the step that starts at
    that row; ``T`` the tensions at the row's state and inputs.

    Attributes
    ----------
    t : Any
        (T,) s
    state : State
        plant state, each field with a leading (T,)
    f : Any
        (T, n) thrusts, N
    tau : Any
        (T, n, 3) body torques, N m
    T : Any
        (T, n) cable tensions, N
    impulse : Any
        (T, n) taut impulses during the step, N s
    events : Any
        (T,) located taut events during the step
    correction : Any
        (T,) largest projection correction during the step, m
    lcp_ok : Any
        (T,) bool, every cable LCP converged
    x_Ld : Any
        (T, 3) desired load position, m
    x_id : Any
        (T, n, 3) desired UAV positions, m
    t_d : Any
        (T, n, 3) desired cable forces T_id alpha_id, N
    T_d : Any
        (T, n) desired tensions |t_d|, N
    extra : Any
        the controller's own signals (ControlOut.extra), leading (T,)
    world : Any
        the real-world effects' signals (slung.world.World.act), leading (T,); None when off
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

    Attributes
    ----------
    steps : Any
        () valid steps
    t_last : Any
        () time of the last valid step, s
    cnt : Any
        (2,) steps per part
    load_max : Any
        (2,) max |x_L - x_Ld|, m
    load_ss : Any
        (2,) sum of |x_L - x_Ld|^2, m^2
    uav_max : Any
        (2,) max over agents of |x_i - x_id|, m
    uav_ss : Any
        (2,) sum of (max over agents)^2, m^2
    uav_ss_agent : Any
        (n,) sum of |x_i - x_id|^2 per agent, m^2
    T_min : Any
        () N
    T_max : Any
        () N
    Td_min : Any
        () N
    Td_max : Any
        () N
    slack_prev : Any
        (n,) bool, slack at the previous valid step
    slack_onsets : Any
        () slack onsets (a cable slack at the first step counts as one)
    slack_first : Any
        () first time any cable is slack, s (inf: never)
    slack_any : Any
        () steps with any cable slack
    slack_steps : Any
        (n,) slack steps per cable
    push_steps : Any
        () steps with a cable pushing (T < -tol; rigid only)
    events : Any
        () located taut events
    impulse : Any
        () total taut impulse, N s
    f_max : Any
        () peak thrust, N
    f_min : Any
        () N
    bz_min : Any
        () min over steps and agents of the body z axis' vertical component (cos tilt)
    drift_max : Any
        () largest |length error| of a taut cable, m
    corr_max : Any
        () largest projection correction, m
    lcp_fail : Any
        () steps with an LCP that did not converge
    tau_max : Any
        (2,) max over agents of |tau_i| per part (transient, steady), N m
    tau_ss : Any
        (2,) sum over steps and agents of |tau_i|^2 per part, N^2 m^2
    world : Any
        the real-world effects' accumulators (slung.world.World.acc0); None when off
    pose : Any
        rigid-body load: ((2,) max attitude error per part, deg; (2,) sum of its squares, deg^2);
        None for a point mass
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
    tau_max: Any  # (2,) max over agents of |tau_i| per part (transient, steady), N m
    tau_ss: Any  # (2,) sum over steps and agents of |tau_i|^2 per part, N^2 m^2
    world: Any = None  # the real-world effects' accumulators (slung.world.World.acc0); None when off
    pose: Any = None  # rigid-body load: ((2,) max attitude error per part, deg; (2,) sum of its squares); None for a point mass


class Flags(NamedTuple):
    """Run status carried through the scan (per lane in a batch)."""

    status: Any  # () int, index into STATUS of the first failure (0: none)
    t_fail: Any  # () s, time of the first failure (NaN: none)
    halted: Any  # () bool, the run has stopped


class Carry(NamedTuple):
    """What the scan carries from one control period to the next (per lane in a batch)."""

    state: State  # the plant state
    memory: Any  # the controller's memory
    flags: Flags  # the run's status
    acc: "Acc"  # the metrics accumulators
    world: Any = None  # the real-world effects' state (slung.world.World.init); None when off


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
        return (self.plant.L.shape[0], self.plant.cable, type(self.plant).__name__, self.controller, self.reference, self.dt,
                self.substeps, self.log_every, self.world, self.log_signals)

