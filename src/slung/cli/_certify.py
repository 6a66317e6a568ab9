"""``slung certify`` and ``slung tune``."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import click
import numpy as np

from ..certify._errors import CertifyError


def _parse_bounds(text: str):
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 3:
        raise CertifyError(f"--bounds: expected three numbers c1,c2,c3, got '{text}'")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise CertifyError(f"--bounds: '{text}' is not three numbers") from None
    for name, v in zip(("c1", "c2", "c3"), vals):
        if not math.isfinite(v) or v < 0:
            raise CertifyError(f"--bounds: {name} must be a finite non-negative number (got {v:g})")
    return tuple(vals)


def _json_text(data: dict) -> str:
    return json.dumps(data, indent=1, allow_nan=False) + "\n"


def _finite_json(x):
    """JSON has no inf or NaN: write them as null."""
    if isinstance(x, dict):
        return {k: _finite_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_json(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


@click.command()
@click.argument("scenario", required=False)
@click.option("--n", "n", type=int, default=None, help="Number of UAVs (ring).")
@click.option("--bounds", "bounds", default=None, metavar="C1,C2,C3",
              help="Bounds c1 >= |zeta_i|^2 (N^2), c2 >= |ddalpha_id|^2 (1/s^4), c3 >= |zeta_Li|^2 (N^2), "
                   "the same for every agent (default 1,1,1).")
@click.option("--bounds-from-sim", is_flag=True, help="Estimate the bounds from a simulated run.")
@click.option("--settle", type=float, default=None, help="Settling time for --bounds-from-sim, s "
              "(default sim.settle_time).")
@click.option("--method", type=click.Choice(["lyapunov", "sdp"]), default="lyapunov",
              help="lyapunov: the exact fast path; sdp: cvxpy (Clarabel, then SCS).")
@click.option("--json", "json_path", type=click.Path(path_type=Path), default=None,
              help="Where to write the certificate (default runs/<name>-certificate/certificate.json); "
                   "the figure is written beside it.")
@click.option("--force", is_flag=True, help="Replace an existing certificate and figure.")
def certify_cmd(scenario, n, bounds, bounds_from_sim, settle, method, json_path, force):
    """Certify SCENARIO with the paper's attractive ellipsoid (Theorem, OP-Load)."""
    from .._api import resolve
    from .._output import prepare
    from ..certify._certify import certify_scenario

    sc = resolve(scenario, n=n)
    if sc.load.kind == "rigid":
        click.echo('note: load.kind = "rigid": the certificate is for the point-mass model (the same mass at the '
                   'centre, no attitude)', err=True)
    if bounds is not None and bounds_from_sim:
        raise CertifyError("--bounds and --bounds-from-sim: give one of them")
    if bounds is not None and not bounds.strip():
        raise CertifyError("--bounds: empty (give c1,c2,c3, or leave the option out for 1,1,1)")
    if settle is not None:
        if not bounds_from_sim:
            raise CertifyError("--settle: applies only with --bounds-from-sim")
        if not (math.isfinite(settle) and 0 <= settle < sc.sim.duration):
            raise CertifyError(f"--settle: must be a time from 0 to sim.duration = {sc.sim.duration:g} s "
                               f"(got {settle:g})")
    c = _parse_bounds(bounds) if bounds is not None else None
    out = json_path or Path("runs") / f"{sc.name}-certificate" / "certificate.json"
    if Path(out).suffix != ".json":
        raise CertifyError(f"--json: {out} must end in .json (the figure goes beside it as .png)")
    staged = prepare(out, force=force, field="--json", kind="files",
                     names=(Path(out).name, Path(out).with_suffix(".png").name))
    for note in staged.notes:
        click.echo(f"note: {note}", err=True)
    try:
        _certify(sc, c, settle, bounds_from_sim, method, certify_scenario, staged)
    except BaseException:
        staged.abort()
        raise


def _certify(sc, c, settle, bounds_from_sim, method, certify_scenario, staged):
    result = None
    if bounds_from_sim:
        from ..sim import simulate

        click.echo(f"simulating {sc.name} ({sc.sim.duration:g} s) for the disturbance bounds ...", err=True)
        result = simulate(sc)
        after = sc.sim.settle_time if settle is None else settle
        if result.status != "ok":
            click.echo(f"note: the run diverged at t = {result.t_fail:.3f} s; bounds come from what was simulated",
                       err=True)
        try:
            c = result.disturbance_bounds(after)
        except ValueError as err:
            raise CertifyError(f"--settle: {err}") from None
        source = f"simulation of {sc.name}, sup over t >= {after:g} s"
    else:
        source = "given" if c is not None else "default unit bounds (the size scales linearly with them)"
        c = c if c is not None else (1.0, 1.0, 1.0)
    cert = certify_scenario(sc, c, method=method)
    good = cert.status == "optimal" and cert.verified
    click.echo(cert.summary())
    data = cert.to_json_dict()
    data["scenario"] = sc.name
    data["bounds_source"] = source
    cvals = [np.atleast_1d(np.asarray(x, float)).tolist() for x in c]
    data["disturbance_bounds"] = {"c1": cvals[0], "c2": cvals[1], "c3": cvals[2]}
    chi = None
    if result is not None and good:
        d = result.disturbances()
        chi = d["chi"]
        ins = cert.inside(chi, d["t"])
        after = sc.sim.settle_time if settle is None else settle
        data["validation"] = {
            "t_enter": ins.t_enter,
            "stays_inside": bool(ins.stays_inside),
            "max_ratio_after_settle": float(np.max(ins.ratio[d["t"] >= after])),
            "ratio_at_end": float(ins.ratio[-1]),
        }
        # Assumptions 1-3 hold with these bounds only after the settling time: say where not.
        viol = {}
        for key, name, cb in (("zeta", "c1", c[0]), ("ddalpha", "c2", c[1]), ("zeta_L", "c3", c[2])):
            over = np.sum(d[key] ** 2, -1) > np.asarray(cb)[None, ...] * (1 + 1e-12)
            viol[name] = float(over.any(axis=1).sum() * sc.sim.control_dt)
        data["validation"]["time_bounds_exceeded_s"] = viol
        if any(v > 0 for v in viol.values()):
            click.echo("note: before t = %g s the simulated disturbances exceed these bounds for %s s "
                       "(c1, c2, c3): the Theorem's assumptions hold only after the settling time"
                       % (after, ", ".join(f"{viol[k]:.3g}" for k in ("c1", "c2", "c3"))))
        enter = "never" if ins.t_enter is None else f"at t = {ins.t_enter:.3f} s"
        click.echo(f"\nsimulated chi(t) enters the ellipsoid {enter}; "
                   f"{'stays inside afterwards' if ins.stays_inside else 'does NOT stay inside'} "
                   f"(chi'P chi / (beta/alpha) at the end: {ins.ratio[-1]:.3g})")
    json_name, png_name = staged.names
    (staged.path / json_name).write_text(_json_text(_finite_json(data)))
    if good:  # an unverified (or infinite) ellipsoid is not drawn
        fig = cert.plot(chi_traj=chi)
        fig.savefig(staged.path / png_name, dpi=110)
    staged.commit("certify")
    out = staged.target
    if good:
        click.echo(f"wrote {out} and {out.with_suffix('.png')}")
    else:
        click.echo(f"wrote {out}")
    if not good:
        sys.exit(4)


@click.command()
@click.argument("scenario", required=False)
@click.option("--bounds", "bounds", default=None, metavar="C1,C2,C3",
              help="Fixed disturbance bounds for the search (default: from the scenario's own run).")
@click.option("--max-thrust", type=float, default=10.0, show_default=True, help="Peak thrust limit per UAV, N.")
@click.option("--max-tilt", type=float, default=30.0, show_default=True, help="Peak tilt limit, degrees.")
@click.option("--gain-range", default="0.25,4", show_default=True, metavar="LO,HI",
              help="Each gain stays within [LO, HI] times its starting value.")
@click.option("--max-evals", type=click.IntRange(1, 10000), default=60, show_default=True,
              help="Simulations the search may spend.")
@click.option("--out", "out", type=click.Path(path_type=Path), default=None,
              help="Tuned scenario TOML (default runs/<name>-tuned.toml); a JSON report is written beside it.")
@click.option("--force", is_flag=True, help="Replace an existing tuned TOML and report.")
@click.option("--method", type=click.Choice(["nelder-mead", "gradient", "cma-es"]), default="nelder-mead",
              show_default=True,
              help="nelder-mead: shrink the certified ellipsoid (six gain factors, one run per evaluation); "
                   "gradient (optax Adam on the exact derivative) or cma-es: minimise the expected cost over "
                   "a Monte Carlo batch of the scenario's random world, then certify the result.")
@click.option("--trials", type=int, default=None, help="gradient, cma-es: trials of the random world [16].")
@click.option("--objective", type=click.Choice(["robustness", "rms"]), default=None,
              help="gradient, cma-es: robustness (steady RMS load error, t >= sim.settle_time) or rms "
                   "(whole run) [robustness].")
@click.option("--iterations", type=int, default=None,
              help="gradient: Adam steps; cma-es: generations [20].")
@click.option("--seed", type=int, default=None, help="gradient, cma-es: seed of the trials' draws [0].")
@click.option("--mass-error", type=float, default=None,
              help="gradient, cma-es: payload mass drawn within +-this fraction of the nominal [0.2].")
@click.option("--learning-rate", type=float, default=None,
              help="gradient: Adam's step in log-gain [0.05].")
def tune_cmd(scenario, bounds, max_thrust, max_tilt, gain_range, max_evals, out, force, method, trials,
             objective, iterations, seed, mass_error, learning_rate):
    """Tune SCENARIO's PID gains (default paper-smooth) to shrink the certified ellipsoid
    (--method nelder-mead) or to cut the expected load error over its random world
    (--method gradient, cma-es)."""
    from .._api import resolve
    from .._config import NAME_RE
    from .._output import prepare
    from ..certify._tune import TuneLimits, tune

    mc = {"--trials": trials, "--objective": objective, "--iterations": iterations, "--seed": seed,
          "--mass-error": mass_error, "--learning-rate": learning_rate}
    if method == "nelder-mead":
        for name, v in mc.items():
            if v is not None:
                raise CertifyError(f"{name}: applies to --method gradient or cma-es, not nelder-mead")
    else:
        from .._tune_mc import OBJECTIVES

        from click.core import ParameterSource

        given = click.get_current_context().get_parameter_source("max_evals") != ParameterSource.DEFAULT
        for name, v in (("--bounds", bounds), ("--max-evals", max_evals if given else None)):
            if v is not None:
                raise CertifyError(f"{name}: applies to --method nelder-mead only (use --iterations)")
        if method == "cma-es" and learning_rate is not None:
            raise CertifyError("--learning-rate: applies to --method gradient only")
        for name, v in (("--trials", trials), ("--iterations", iterations)):
            if v is not None and not 1 <= v <= 100000:
                raise CertifyError(f"{name}: must be a whole number from 1 to 100000 (got {v})")
        if objective is not None and objective not in OBJECTIVES:
            raise CertifyError(f"--objective: unknown '{objective}' (known: {', '.join(OBJECTIVES)})")
        if mass_error is not None and not (math.isfinite(mass_error) and 0 <= mass_error < 1):
            raise CertifyError(f"--mass-error: must be a fraction in [0, 1) (got {mass_error:g})")
        if learning_rate is not None and not (math.isfinite(learning_rate) and learning_rate > 0):
            raise CertifyError(f"--learning-rate: must be a positive finite number (got {learning_rate:g})")
        if seed is not None and seed < 0:
            raise CertifyError(f"--seed: must be a non-negative integer (got {seed})")

    sc = resolve(scenario or "paper-smooth")
    if not NAME_RE.fullmatch(f"{sc.name}-tuned"):
        raise CertifyError(f"name: '{sc.name}' is too long to take the suffix '-tuned' (64 characters at most)")
    for name, v in (("--max-thrust", max_thrust), ("--max-tilt", max_tilt)):
        if not (math.isfinite(v) and v > 0):
            raise CertifyError(f"{name}: must be a positive finite number (got {v:g})")
    if bounds is not None and not bounds.strip():
        raise CertifyError("--bounds: empty (give c1,c2,c3, or leave the option out for the run's own bounds)")
    try:
        lo, hi = (float(x) for x in gain_range.split(","))
    except ValueError:
        raise CertifyError(f"--gain-range: expected LO,HI, got '{gain_range}'") from None
    limits = TuneLimits(max_thrust=max_thrust, max_tilt_deg=max_tilt, gain_range=(lo, hi))
    c = _parse_bounds(bounds) if bounds is not None else None
    out = out or Path("runs") / f"{sc.name}-tuned.toml"
    if Path(out).suffix != ".toml":
        raise CertifyError(f"--out: {out} must end in .toml (the report goes beside it as .json)")
    staged = prepare(out, force=force, field="--out", kind="files",
                     names=(Path(out).name, Path(out).with_suffix(".json").name))
    for note in staged.notes:
        click.echo(f"note: {note}", err=True)
    try:
        say = lambda m: click.echo(m, err=True)  # noqa: E731
        if method == "nelder-mead":
            res = tune(sc, bounds=c, limits=limits, max_evals=max_evals, progress=say)
        else:
            from .._tune_mc import tune_mc

            kw = {"trials": trials, "objective": objective, "iterations": iterations, "seed": seed,
                  "mass_error": mass_error, "learning_rate": learning_rate}
            res = tune_mc(sc, method=method, limits=limits, progress=say,
                          **{k: v for k, v in kw.items() if v is not None})
        click.echo(res.table())
        for note in res.notes:
            click.echo(f"note: {note}")
        toml_name, json_name = staged.names
        (staged.path / toml_name).write_text(res.scenario.to_toml())
        (staged.path / json_name).write_text(_json_text(_finite_json(res.to_json_dict())))
        staged.commit("tune")
    except BaseException:
        staged.abort()
        raise
    out = staged.target
    click.echo(f"wrote {out} (run it with `slung run {out}`) and {out.with_suffix('.json')}")
