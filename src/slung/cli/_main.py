"""Command line: ``slung run``, ``slung scenarios``, ``slung export-config``, ``slung certify``, ``slung tune``.

Bad input (a configuration, an option, an output location) ends with a one-line
``error: <field>: <problem>`` on stderr and exit status 2, with no traceback and nothing
written. A run that diverges still writes what it simulated and exits with status 3. Output
goes through :mod:`slung._output`: staged beside the target, then committed atomically, and
an existing output is replaced only with ``--force``.
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from pathlib import Path

import click

from .._config import ConfigError
from .._memory import parse_size

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3

#: Default limit on a run's trajectory output, B (raise it with --max-output or SLUNG_MAX_OUTPUT).
DEFAULT_MAX_OUTPUT = 4e9
MAX_OUTPUT_ENV = "SLUNG_MAX_OUTPUT"


def _fail(msg: str):
    click.echo(f"error: {' '.join(str(msg).split())}", err=True)
    sys.exit(EXIT_BAD_INPUT)


def _usage_message(err: click.UsageError) -> str:
    """click's own usage errors as ``<option>: <problem>``."""
    if isinstance(err, click.NoSuchOption):
        return f"{err.option_name}: no such option" + (
            f" (did you mean {', '.join(err.possibilities)}?)" if err.possibilities else "")
    if isinstance(err, click.BadOptionUsage):
        msg = err.message.replace(f"Option '{err.option_name}' ", "").replace(f"{err.option_name} ", "")
        return f"{err.option_name}: {msg}"
    if isinstance(err, click.BadParameter) and err.param is not None:
        p = err.param
        name = (p.opts[0] if p.opts else p.name) if isinstance(p, click.Option) else (p.name or "argument").upper()
        if isinstance(err, click.MissingParameter):
            return f"{name}: missing"
        return f"{name}: {err.message}"
    msg = err.format_message()
    if err.ctx is not None and err.ctx.command is not None and "command" in msg.lower():
        return f"command: {msg}"
    return f"usage: {msg}"


class _Group(click.Group):
    """Turns the product's own input errors, and click's usage errors, into one-line messages."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.UsageError as err:
            if type(err).__name__ == "NoArgsIsHelpError" and err.ctx is not None:  # plain `slung`
                click.echo(err.ctx.get_help())
                sys.exit(0)
            _fail(_usage_message(err))
        except click.Abort:
            click.echo("error: aborted", err=True)
            sys.exit(1)
        except BrokenPipeError:  # the reader went away (`slung ... | head`): stop quietly
            try:
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            except (OSError, ValueError, AttributeError):
                pass
            sys.exit(1)
        except click.ClickException as err:
            _fail(err.format_message())
        sys.exit(rv if isinstance(rv, int) else 0)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (ConfigError, *_certify_errors()) as err:
            _fail(str(err))
        except RecursionError:
            _fail("input: nested too deeply")
        except BrokenPipeError:
            raise
        except OSError as err:  # a file the command had to read or write
            where = err.filename if err.filename else "file"
            _fail(f"{where}: {err.strerror or err}")


def _certify_errors() -> tuple:
    """CertifyError when slung.certify was imported (importing it here would pull in scipy)."""
    mod = sys.modules.get("slung.certify._errors")
    return (mod.CertifyError,) if mod is not None else ()


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="slung")
def main():
    """Simulate, control and certify quadrotor teams carrying a cable-suspended load."""
    from .._jaxsetup import establish

    establish()  # float64 and slung's XLA options, before any jax computation of this process




def output_columns(n: int, law: str = "paper") -> int:
    """Columns of trajectory.parquet for n agents: t, 9 load, 20 per UAV, 10 per cable, and the paper
    controller's alloc_infeasible flag. Real-world columns (wind, rotors, faults) are not counted."""
    return 10 + 30 * n + (law == "paper")


def output_bytes(sc) -> int:
    """The trajectory's size estimate, B: rows = steps / sim.log_every, 8 bytes per value."""
    steps = int(round(sc.sim.duration / sc.sim.control_dt))
    rows = -(-steps // sc.sim.log_every)
    return rows * output_columns(sc.team.n, sc.controller.law) * 8


def check_budget(sc, max_output: str | None) -> int:
    """Refuse a run whose trajectory would exceed the output budget; returns the estimate, B."""
    if max_output is not None:
        budget, src = parse_size(max_output, "--max-output"), "--max-output"
    elif os.environ.get(MAX_OUTPUT_ENV):
        budget, src = parse_size(os.environ[MAX_OUTPUT_ENV], MAX_OUTPUT_ENV), MAX_OUTPUT_ENV
    else:
        budget, src = DEFAULT_MAX_OUTPUT, "the default"
    need = output_bytes(sc)
    if need > budget:
        steps = int(round(sc.sim.duration / sc.sim.control_dt))
        raise ConfigError(
            f"sim.duration: {sc.sim.duration:g} s is {steps} steps; with sim.log_every = {sc.sim.log_every} the "
            f"trajectory would be about {need / 1e9:.3g} GB ({-(-steps // sc.sim.log_every)} rows x "
            f"{output_columns(sc.team.n, sc.controller.law)} columns x 8 B), over the {budget / 1e9:.3g} GB budget ({src}); shorten "
            f"sim.duration, raise sim.log_every, or raise --max-output / {MAX_OUTPUT_ENV}")
    return need


@main.command()
@click.argument("scenario", required=False)
@click.option("--out", "out", type=click.Path(path_type=Path), default=None,
              help="Output directory (default runs/<scenario name>).")
@click.option("--duration", type=float, default=None, help="Simulated time, s.")
@click.option("--n", "n", type=int, default=None, help="Number of UAVs (ring).")
@click.option("--dt", "dt", type=float, default=None, help="Control period, s.")
@click.option("--no-plots", is_flag=True, help="Skip the figures.")
@click.option("--force", is_flag=True, help="Replace an existing output directory (only one slung wrote).")
@click.option("--max-output", default=None, metavar="SIZE",
              help=f"Largest trajectory to write, e.g. 20GB (default 4GB, or ${MAX_OUTPUT_ENV}).")
@click.option("--max-memory", default=None, metavar="SIZE",
              help="Memory the run may take, e.g. 16GB or inf (default: the available memory, or "
                   "$SLUNG_MAX_MEMORY); a run estimated above it is refused before compiling.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override a configuration field, e.g. --set sim.cables=rigid (TOML value syntax).")
@click.option("--no-cache", is_flag=True,
              help="Do not read or write the compilation cache (also SLUNG_NO_CACHE=1).")
@click.option("--video", is_flag=True, help="Also render video.mp4 into the output (needs slung[video]).")
@click.option("--figure-format", type=click.Choice(["png", "pdf", "svg"]), default="png", show_default=True,
              help="File format of the figures (pdf and svg are vector graphics).")
@click.option("--quiet", is_flag=True,
              help="No progress bar and no summary; errors, notes and a failed run's status still print "
                   "(on stderr), and the exit status is the same.")
def run(scenario, out, duration, n, dt, no_plots, force, max_output, max_memory, sets, no_cache, video,
        figure_format, quiet):
    """Run SCENARIO (a built-in name or a .toml file; default paper-smooth) and write its outputs."""
    if no_cache:
        from .._jaxsetup import configure_cache

        os.environ["SLUNG_NO_CACHE"] = "1"
        configure_cache()
    from .._api import resolve
    from .._output import prepare
    from .._progress import progress

    for name, v in (("--duration", duration), ("--dt", dt)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ConfigError(f"{name}: must be a positive finite number (got {v:g})")
    from .. import _memory

    if n is not None:  # before building the team: 10^6 agents take a minute to build
        from .._config import MAX_AGENTS

        if not 1 <= n <= MAX_AGENTS:
            raise ConfigError(f"--n: must be an integer from 1 to {MAX_AGENTS:.0e} (got {n})")
        _memory.check_agents(n, max_memory)
    sc = resolve(scenario, n=n, duration=duration)
    if dt is not None:
        sc = sc.updated(**{"sim.control_dt": dt})
    if sets:
        sc = sc.updated(**dict(_parse_set(x) for x in sets))
    need = check_budget(sc, max_output)
    _memory.check_run(sc, max_memory, keep_rows=not no_plots)
    staged = prepare(Path("runs") / sc.name if out is None else out, force=force, field="--out",
                     need_bytes=need)
    out = staged.target
    for note in staged.notes:
        click.echo(f"note: {note}", err=True)
    worker = None
    try:
        from ..sim import Runner, write_run

        if not no_plots:
            from ..plotting import FigureWorker

            # started now, so that its imports overlap the compile and the run; without it (a
            # process that cannot start) this process draws every figure
            try:
                worker = FigureWorker()
            except OSError:
                worker = None
        steps = int(round(sc.sim.duration / sc.sim.control_dt))
        if not quiet:
            click.echo(f"slung: {sc.name}, n = {sc.team.n}, {sc.sim.duration:g} s at "
                       f"{1 / sc.sim.control_dt:g} Hz ({steps} steps)", err=True)
        with warnings.catch_warnings():
            # numbers of a diverged run are reported as status and data, not as numpy warnings
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                with progress(steps, "simulating", "step", quiet=quiet) as bar:
                    def on_progress(frac):
                        bar.update(int(frac * steps) - bar.n)

                    # building and compiling the program takes seconds before the first step: the bar
                    # says so, with the time it has taken, instead of sitting at 0 %
                    with bar.phase("compiling"):
                        runner = Runner(sc)
                    # rows stream into the staging directory chunk by chunk; the figures need them in memory
                    result = write_run(runner, staged.path, progress=on_progress, keep_rows=not no_plots)
                if not no_plots:
                    result.save(staged.path, plots=True, trajectory=False, figure_worker=worker,
                                figure_format=figure_format)
                if video:
                    from ..video import render

                    render(staged.path, staged.path / "video.mp4", quiet=quiet)
            except OSError as err:
                raise ConfigError(f"--out: writing the output failed ({err.strerror or err}); "
                                  f"nothing was written to {out}") from None
        staged.commit("run")
    except BaseException:
        staged.abort()
        raise
    finally:
        if worker is not None:
            worker.close()
    if not quiet:
        _summary(result, out)
    elif result.status != "ok":  # a failure is never silent
        click.echo(_status_line(result.metrics), err=True)
    if result.status != "ok":
        sys.exit(EXIT_DIVERGED)


def _parse_set(item: str):
    import tomllib

    if "=" not in item:
        raise ConfigError(f"--set: expected KEY=VALUE, got '{item}'")
    key, value = (x.strip() for x in item.split("=", 1))
    if not key or not all(k.strip() for k in key.split(".")):
        raise ConfigError(f"--set: '{item}' has no field name before '=' (e.g. --set sim.duration=5)")
    try:
        return key, tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value  # a bare word is a string
    except RecursionError:
        raise ConfigError(f"--set {key}: the value is nested too deeply") from None


def _status_line(m: dict) -> str:
    return f"status: {m['status']}" + (f" at t = {m['t_fail']:.3f} s" if m.get("t_fail") is not None else "")


def _summary(result, out):
    m = result.metrics
    e = m.get("load_error", {})
    lines = [_status_line(m)]
    if e and e["all"]["max"] is not None:
        lines += [
            f"load error: max {e['all']['max']:.4g} m, RMS {e['all']['rms']:.4g} m "
            f"(steady RMS {'n/a' if e['steady']['rms'] is None else format(e['steady']['rms'], '.4g') + ' m'})",
            f"slack: {m['slack']['events']} events, {m['slack']['total_time']:.3f} s with a cable slack; "
            f"{m['taut_events']['count']} taut impacts",
            f"tension: {m['tension']['min']:.3g} .. {m['tension']['max']:.3g} N; peak thrust "
            f"{m['thrust']['peak']:.3g} N; peak tilt {m['tilt_deg']['peak']:.1f} deg",
            f"time: compile {m['compile_time']:.2f} s, run {m['wall_time']:.3f} s "
            f"({m['real_time_factor']:.3g}x real time)",
        ]
    lines.append(f"wrote {out}/")
    click.echo("\n".join(lines))


@main.command()
def scenarios():
    """List the built-in scenarios."""
    from ..scenarios import DESCRIPTIONS

    for name, text in DESCRIPTIONS.items():
        click.echo(f"{name:14s} {text}")


@main.command("export-config")
@click.argument("scenario")
@click.option("--n", "n", type=int, default=None, help="Number of UAVs (ring).")
def export_config(scenario, n):
    """Print SCENARIO as editable TOML (run it back with `slung run FILE.toml`)."""
    from .._api import resolve

    click.echo(resolve(scenario, n=n).to_toml(), nl=False)


# Commands that live in other modules, imported only when invoked (start-up stays fast).
# name -> "module:attribute" of a click command.
LAZY_COMMANDS = {
    "certify": "slung.cli._certify:certify_cmd",
    "tune": "slung.cli._certify:tune_cmd",
    "video": "slung.cli._view:video_cmd",
    "replay": "slung.cli._view:replay_cmd",
    "export": "slung.cli._view:export_cmd",
    "sweep": "slung.cli._sweep:sweep_cmd",
}


def _lazy(name: str, target: str) -> click.Command:
    modname, attr = target.split(":")

    class _LazyCommand(click.Command):
        def _real(self):
            import importlib

            return getattr(importlib.import_module(modname), attr)

        def get_short_help_str(self, limit=45):
            return self._real().get_short_help_str(limit)

        def get_help(self, ctx):
            return self._real().get_help(ctx)

        def make_context(self, info_name, args, parent=None, **extra):
            return self._real().make_context(info_name, args, parent=parent, **extra)

        def invoke(self, ctx):
            return self._real().invoke(ctx)

        def main(self, *a, **k):  # pragma: no cover - used only when called as a program
            return self._real().main(*a, **k)

    return _LazyCommand(name)


for _name, _target in LAZY_COMMANDS.items():
    main.add_command(_lazy(_name, _target), _name)

if __name__ == "__main__":  # pragma: no cover
    main()
