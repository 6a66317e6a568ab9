"""The plug-in roles of a run, as documented abstract bases.

A run has five plug-in roles, each chosen by a scenario field or a keyword of
:func:`slung.simulate` / :func:`slung.build`:

========================  =============================  ==========================================
base                      scenario field / keyword       what it computes
========================  =============================  ==========================================
:class:`Controller`       ``controller.law``             ``(t, state, ref, params, memory) ->
                          / ``controller=``              (Inputs, memory, ControlOut)``
:class:`Allocation`       ``allocation.method``          ``(F (3,), team) -> t (n, 3)`` N
                          / ``allocation=``
:class:`AttitudeLaw`      ``gains.attitude.law``         ``(q, w, q_d, w_d, dw_d, J, gains) ->
                          / ``attitude=``                tau (n, 3)`` N m
:class:`Reference`        ``reference=``                 ``(t, params) -> x_Ld (3,)`` m
:class:`CableModel`       ``sim.cables`` / ``cables=``   tensions, impulses and projections
========================  =============================  ==========================================

Each base names its optional hooks and gives them a default, so the simulator calls them
without asking whether they exist:

- :class:`Controller`: ``specialise(sc, allocate=..., attitude=...)`` (default: itself) and
  ``init(sc, plant) -> (params, memory)`` (default: the paper's parameters and zero memory);
- :class:`Allocation`: ``team(sc, plant, base)`` (default: ``base``) and
  ``with_context(F, team, ref) -> (t, infeasible)`` (default: ``(self(F, team), 0)``);
- :class:`AttitudeLaw`: ``specialise(sc)`` (default: itself) and ``params(sc)`` (default: None,
  the controller's own attitude gains);
- :class:`Reference`: ``derivatives(t, params) -> (5, 3)`` (default: forward-mode autodiff).

A plain function is wrapped by :func:`adapt` (one adapter per role, e.g.
:class:`FunctionAllocation`); an object that is neither an instance of the role's base nor a
plain callable is a one-line :class:`slung.ConfigError` naming the field. So is a subclass with
a method whose name is a near miss of a hook (``intit``, ``specialize``): a misspelt hook would
otherwise never be called. Every check happens at :func:`slung.build`, before anything compiles.

Instances are static parts of a compiled program (its cache key), so they must compare equal
when they compute the same thing: the built-ins are frozen dataclasses, and the adapters
compare by the function they wrap.
"""

from __future__ import annotations

import abc
import dataclasses
import difflib
import functools
import inspect
from typing import Any, Callable

from ._registry import ALLOCATIONS, ATTITUDE_LAWS, CABLE_MODELS, CONTROLLERS
from .dynamics import CableModel
from .errors import ConfigError

__all__ = ["Allocation", "AttitudeLaw", "CableModel", "Controller", "FunctionAllocation", "FunctionAttitude",
           "FunctionController", "FunctionReference", "Reference", "adapt", "check_hooks", "discover_entry_points",
           "register_allocation",
           "register_attitude", "register_cables", "register_controller"]


class Controller(abc.ABC):
    """A controller: ``controller(t, state, ref, params, memory) -> (Inputs, memory, ControlOut)``.

    ``t`` s; ``state`` a :class:`slung.dynamics.State` (as measured); ``ref`` (5, 3) x_Ld and its
    first four derivatives; ``params`` and ``memory`` the pytrees :meth:`init` made (memory is
    carried from one control period to the next). Must be pure and jit-traceable.
    """

    HOOKS = ("specialise", "init")

    @abc.abstractmethod
    def __call__(self, t, state, ref, params, memory):
        """One control period's inputs, the next memory and the logged :class:`ControlOut`."""

    def specialise(self, sc, allocate=None, attitude=None) -> "Controller":
        """This controller for scenario ``sc``, given the run's allocation and attitude law
        (default: itself, unchanged)."""
        return self

    def init(self, sc, plant):
        """``(params, memory)`` for scenario ``sc``; ``plant`` has the controller's masses
        (default: the built-in ``paper`` controller's, :func:`slung.control.paper_params` and zero
        :class:`slung.control.Memory`)."""
        return CONTROLLERS.get("paper").init(sc, plant)


class Allocation(abc.ABC):
    """A force allocation: ``allocate(F (3,) N, team) -> t (n, 3) N`` with rows summing to F,
    smooth in F (the controller differentiates it twice in forward mode)."""

    HOOKS = ("team", "with_context", "start", "freeze")

    @abc.abstractmethod
    def __call__(self, F, team):
        """The split of F over the team's cables."""

    def start(self, sc):
        """The scenario a run starts from, called once per run before anything is built (default:
        ``sc`` as given; ``min-thrust`` moves the UAVs to its own hover formation)."""
        return sc

    def team(self, sc, plant, base):
        """The ``team`` this allocation receives, built once per run on the host from the
        nominal ``base`` (default: ``base``)."""
        return base

    def with_context(self, F, team, ref):
        """``(t, infeasible)`` given also the reference ``ref`` (5, 3) (a constrained allocation's
        feed-forward); ``infeasible`` is logged as ``alloc_infeasible`` (default: 0)."""
        import jax.numpy as jnp

        return self(F, team), jnp.zeros((), F.dtype)

    def freeze(self, F, team, ref):
        """A function ``split(F', ref') -> t`` equal to ``with_context(F', team, ref')[0]`` at
        ``(F, ref)``, with its derivatives there, for a controller that differentiates one split
        several times at one point (the geometric law's nested ``jvp``). A constrained allocation
        finds its active set once, at ``(F, ref)``, and ``split`` holds it fixed (default:
        ``with_context`` itself, for an allocation that has no set to choose)."""
        return lambda F_, ref_: self.with_context(F_, team, ref_)[0]


class AttitudeLaw(abc.ABC):
    """An attitude law: ``law(q (n,4), w (n,3), q_d (n,4), w_d (n,3), dw_d (n,3), J (n,3), gains)
    -> tau (n,3)`` N m."""

    HOOKS = ("specialise", "params")

    @abc.abstractmethod
    def __call__(self, q, w, q_d, w_d, dw_d, J, gains):
        """Body torques."""

    def specialise(self, sc) -> "AttitudeLaw":
        """This law for scenario ``sc`` (default: itself)."""
        return self

    def params(self, sc):
        """The law's own gains, put into the controller's ``params.attitude`` where that is None
        (default: None, the controller's gains are used)."""
        return None


class Reference(abc.ABC):
    """A reference trajectory: ``fn(t, params) -> x_Ld`` (3,) m, pure, with ``params`` a pytree."""

    HOOKS = ("derivatives",)

    @abc.abstractmethod
    def __call__(self, t, params):
        """The desired load position at t."""

    def derivatives(self, t, params):
        """[x_Ld, ..., d^4 x_Ld] at t, (5, 3) (default: forward-mode autodiff of ``__call__``)."""
        from .reference import derivatives

        return derivatives(lambda tt: self(tt, params), t, 4)


@dataclasses.dataclass(frozen=True)
class FunctionController(Controller):
    """A plain function in the :class:`Controller` role (the default hooks)."""

    fn: Callable

    def __call__(self, t, state, ref, params, memory):
        out = self.fn(t, state, ref, params, memory)
        if not (isinstance(out, tuple) and len(out) == 3):
            raise ConfigError(f"controller: {_name(self.fn)} must return (Inputs, memory, ControlOut), "
                              f"got {type(out).__name__}")
        return out


@dataclasses.dataclass(frozen=True)
class FunctionAllocation(Allocation):
    """A plain function in the :class:`Allocation` role (the default hooks)."""

    fn: Callable

    def __call__(self, F, team):
        return self.fn(F, team)


@dataclasses.dataclass(frozen=True)
class FunctionAttitude(AttitudeLaw):
    """A plain function in the :class:`AttitudeLaw` role (the default hooks)."""

    fn: Callable

    def __call__(self, q, w, q_d, w_d, dw_d, J, gains):
        return self.fn(q, w, q_d, w_d, dw_d, J, gains)


@dataclasses.dataclass(frozen=True)
class FunctionReference(Reference):
    """A plain function in the :class:`Reference` role; a ``derivatives`` attribute of the
    function (a closed form, as :func:`slung.reference.spiral` has) is used when present."""

    fn: Callable

    def __call__(self, t, params):
        return self.fn(t, params)

    def derivatives(self, t, params):
        closed = getattr(self.fn, "derivatives", None)
        if closed is not None:
            return closed(t, params)
        return super().derivatives(t, params)


_ADAPTERS = {Controller: FunctionController, Allocation: FunctionAllocation, AttitudeLaw: FunctionAttitude,
             Reference: FunctionReference}


def _name(obj) -> str:
    return getattr(obj, "__qualname__", None) or type(obj).__name__


def check_hooks(obj, base: type, field: str) -> None:
    """A one-line ConfigError when ``obj``'s class defines a public method whose name is a near
    miss of one of ``base``'s hooks (a misspelt hook would never be called)."""
    known = set(dir(base))
    for cls in type(obj).__mro__:
        if cls is base or cls is object or not issubclass(cls, base):
            continue
        for name, value in vars(cls).items():
            if name.startswith("_") or name in known or not callable(value):
                continue
            close = difflib.get_close_matches(name, base.HOOKS, n=1, cutoff=0.75)
            if close:
                raise ConfigError(f"{field}: {type(obj).__name__}.{name} is not a {base.__name__} hook "
                                  f"(did you mean {close[0]}?)")


def adapt(obj: Any, base: type, field: str):
    """``obj`` in the role of ``base``: itself when it is an instance (its hooks checked), a plain
    function wrapped by the role's adapter, anything else a one-line ConfigError naming
    ``field``. A class is an error too (pass an instance)."""
    if isinstance(obj, base):
        check_hooks(obj, base, field)
        return obj
    if base is CableModel:
        raise ConfigError(f"{field}: expected a slung.dynamics.CableModel, got {type(obj).__name__}")
    if isinstance(obj, type):
        raise ConfigError(f"{field}: {obj.__name__} is a class; pass an instance")
    if not callable(obj):
        raise ConfigError(f"{field}: expected a {base.__name__} or a function, got {type(obj).__name__}")
    stray = [] if inspect.isfunction(obj) else [h for h in base.HOOKS if h in _own_attributes(obj)]
    if stray:
        raise ConfigError(f"{field}: {type(obj).__name__} has {', '.join(stray)} but is not a slung.plugins."
                          f"{base.__name__}; subclass it so that its hooks are called")
    return _ADAPTERS[base](obj)


def _own_attributes(obj) -> set:
    """Attribute names of a callable object (its class's and its own)."""
    if inspect.isbuiltin(obj) or inspect.ismethod(obj) or isinstance(obj, functools.partial):
        return set()
    return set(dir(type(obj))) | set(getattr(obj, "__dict__", {}))


def register_allocation(name: str, fn, *, replace: bool = False):
    """Register an allocation (an :class:`Allocation` or a function ``fn(F (3,), team) -> t (n, 3)``)
    as ``allocation.method = name``; returns ``fn``. See :mod:`slung.allocation` for the contract
    (sum of rows equals F, smooth in F).

    Parameters
    ----------
    name : str
        The name a scenario file gives ``allocation.method``.
    fn : Allocation or callable
        The allocation: an :class:`Allocation` or a plain function ``fn(F, team) -> t``.
    replace : bool
        Replace an existing registration of ``name``; without it, a name taken by another object
        is a one-line :class:`ConfigError`, so that two plug-ins cannot silently shadow each other.
    """
    ALLOCATIONS.register(name, adapt(fn, Allocation, "allocation.method"), replace=replace)
    return fn


def register_controller(name: str, controller, *, replace: bool = False):
    """Register a controller (a :class:`Controller` or a function ``controller(t, state, ref,
    params, memory) -> (Inputs, memory, ControlOut)``) as ``controller.law = name``.

    Parameters
    ----------
    name : str
        The name a scenario file gives ``controller.law``.
    controller : Controller or callable
        The controller: a :class:`Controller` or a plain function with the signature above.
    replace : bool
        Replace an existing registration of ``name``; without it, a name taken by another object
        is a one-line :class:`ConfigError`, so that two plug-ins cannot silently shadow each other.
    """
    CONTROLLERS.register(name, adapt(controller, Controller, "controller.law"), replace=replace)
    return controller


def register_attitude(name: str, law, *, replace: bool = False):
    """Register an attitude law (an :class:`AttitudeLaw` or a function ``law(q (n,4), w (n,3),
    q_d (n,4), w_d (n,3), dw_d (n,3), J (n,3), gains) -> tau (n,3)`` N m) as
    ``gains.attitude.law = name``; see :func:`slung.control.attitude_torque`.

    Parameters
    ----------
    name : str
        The name a scenario file gives ``gains.attitude.law``.
    law : AttitudeLaw or callable
        The attitude law: an :class:`AttitudeLaw` or a plain function with the signature above.
    replace : bool
        Replace an existing registration of ``name``; without it, a name taken by another object
        is a one-line :class:`ConfigError`, so that two plug-ins cannot silently shadow each other.
    """
    ATTITUDE_LAWS.register(name, adapt(law, AttitudeLaw, "gains.attitude.law"), replace=replace)
    return law


def register_cables(name: str, model, *, replace: bool = False):
    """Register a cable model (a :class:`CableModel` instance) as ``sim.cables = name``.

    Parameters
    ----------
    name : str
        The name a scenario file gives ``sim.cables``.
    model : CableModel
        The cable model (an instance).
    replace : bool
        Replace an existing registration of ``name``; without it, a name taken by another object
        is a one-line :class:`ConfigError`, so that two plug-ins cannot silently shadow each other.
    """
    CABLE_MODELS.register(name, adapt(model, CableModel, "sim.cables"), replace=replace)
    return model


#: The entry point group through which installed packages add plug-ins.
ENTRY_POINT_GROUP = "slung.plugins"
#: Entry point name prefix -> (table, base, field).
_ROLES = {"allocation": (ALLOCATIONS, Allocation, "allocation.method"),
          "controller": (CONTROLLERS, Controller, "controller.law"),
          "attitude": (ATTITUDE_LAWS, AttitudeLaw, "gains.attitude.law"),
          "cables": (CABLE_MODELS, CableModel, "sim.cables")}
_discovered = False


def discover_entry_points() -> list[str]:
    """Register the plug-ins of every installed package (once per process); returns their names.

    A package declares each plug-in as an entry point of the group ``slung.plugins`` named
    ``<role>.<name>``, where role is ``allocation``, ``controller``, ``attitude`` or ``cables``,
    e.g. in its ``pyproject.toml``::

        [project.entry-points."slung.plugins"]
        "allocation.even" = "slung_even:even"

    It is registered as ``"<distribution>:<name>"`` (here ``"slung-even:even"``), the value a
    scenario file names (``allocation.method = "slung-even:even"``): a configuration names a
    package and a plug-in, never a module or a path to import, and it reruns wherever that
    package is installed. Where it is not, the name is a one-line error naming the package.
    An entry point that fails to load, or whose object does not fit its role, is an error too.
    """
    global _discovered
    if _discovered:
        return []
    _discovered = True
    from importlib.metadata import entry_points

    names = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        role, _, name = ep.name.partition(".")
        dist = ep.dist.name if ep.dist is not None else "unknown"
        if role not in _ROLES or not name:
            raise ConfigError(f"{ENTRY_POINT_GROUP}: the entry point '{ep.name}' of {dist} must be named "
                              f"<role>.<name> with role one of {', '.join(_ROLES)}")
        table, base, field = _ROLES[role]
        try:
            obj = ep.load()
        except Exception as e:  # noqa: BLE001 - whatever the package raised, in one line
            raise ConfigError(f"{field}: the plug-in '{ep.name}' of {dist} does not load "
                              f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None
        qualified = f"{dist}:{name}"
        table.register(qualified, adapt(obj, base, field), replace=True)
        names.append(qualified)
    return names


def missing_package(dist: str) -> str | None:
    """Why plug-ins of the distribution ``dist`` are unavailable, or None when it is installed."""
    from importlib.metadata import PackageNotFoundError, distribution

    try:
        distribution(dist)
    except PackageNotFoundError:
        return f"comes from the package {dist}, which is not installed (pip install {dist})"
    return None
