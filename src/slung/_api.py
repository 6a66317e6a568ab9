"""Convenience entry point: run a scenario given by name, file or object."""

from __future__ import annotations

from pathlib import Path

from ._config import ConfigError, Scenario, load_scenario


def resolve(spec: "str | Path | Scenario | None" = None, *, n: int | None = None,
            duration: float | None = None) -> Scenario:
    """A scenario from a built-in name, a TOML path or a :class:`Scenario` (default ``paper-smooth``).

    A built-in name wins over a same-named file. Any other existing path is read as a TOML file
    (a directory or an unreadable file is a one-line :class:`ConfigError`, as is bad content).
    """
    from . import scenarios

    if spec is None:
        spec = "paper-smooth"
    if isinstance(spec, Scenario):
        sc = spec
        if n is not None and n != sc.team.n:
            raise ConfigError("--n: only applies to built-in scenarios")
    elif str(spec) not in scenarios.BUILTINS and (str(spec).endswith(".toml") or Path(str(spec)).exists()):
        sc = load_scenario(spec)
        if n is not None and n != sc.team.n:
            raise ConfigError("--n: only applies to built-in scenarios (edit team in the file)")
    else:
        sc = scenarios.get(str(spec), n)
    if duration is not None:
        sc = sc.updated(**{"sim.duration": duration})
    return sc


def run(spec=None, *, n: int | None = None, duration: float | None = None, progress=None):
    """Resolve and simulate a scenario; returns a :class:`slung.Result`.

    Parameters
    ----------
    spec : str, path or Scenario, optional
        A built-in scenario's name, a scenario TOML file, or a :class:`slung.Scenario`; default
        ``paper-smooth``. A built-in name wins over a same-named file.
    n : int, optional
        Team size, for the built-in scenarios that take one (``ring``); refused for a Scenario
        of another size.
    duration : float, optional
        Simulated time, s (sets ``sim.duration``).
    progress : callable(float), optional
        Called with the fraction done after each chunk, as in :func:`slung.simulate`.
    """
    from .sim import simulate

    return simulate(resolve(spec, n=n, duration=duration), progress=progress)
