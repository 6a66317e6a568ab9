"""``slung sweep``: Monte Carlo and parameter sweeps from a TOML spec."""

from __future__ import annotations

from pathlib import Path

import click

from .._config import ConfigError


@click.command("sweep")
@click.argument("spec", required=False, type=click.Path(path_type=Path))
@click.option("--out", "out", type=click.Path(path_type=Path), default=None,
              help="Sweep directory (default runs/sweep-<spec file name>).")
@click.option("--resume", is_flag=True, help="Skip the parts already in --out (same spec).")
@click.option("--batch", "batch", type=int, default=None, help="Trials per compiled call (default: from memory).")
@click.option("--workers", "workers", type=int, default=None,
              help="Run on a local Dask cluster of N worker processes (needs slung[sweep]).")
@click.option("--scheduler", "scheduler", default=None, metavar="ADDRESS",
              help="Run on an existing Dask cluster, e.g. tcp://host:8786 (needs slung[sweep]).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--force", is_flag=True, help="Replace an existing sweep directory (never any other directory).")
@click.option("--max-memory", default=None, metavar="SIZE",
              help="Memory the sweep may take in this process, e.g. 16GB or inf (default: the available "
                   "memory, or $SLUNG_MAX_MEMORY); refused before anything is written when estimated above it.")
@click.option("--example", is_flag=True, help="Print a commented spec to start from, and exit.")
def sweep_cmd(spec, out, resume, batch, workers, scheduler, quiet, force, max_memory, example):
    """Run every trial of SPEC.toml and write DIR/trials/part-*.parquet, summary.json and figures/."""
    from ..sweep import EXAMPLE

    if example:
        click.echo(EXAMPLE, nl=False)
        return
    if spec is None:
        raise ConfigError("spec: give a spec file (slung sweep --example prints one to start from)")
    if batch is not None and batch < 1:
        raise ConfigError(f"--batch: must be an integer >= 1 (got {batch})")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers: must be an integer >= 1 (got {workers})")
    from ..sweep import load_spec, sweep
    from ..sweep._summary import summarize
    from ..sweep._sweep import need_dask

    if workers is not None:
        need_dask("--workers")
    if scheduler is not None:
        need_dask("--scheduler")
    s = load_spec(spec)
    out = Path("runs") / f"sweep-{spec.stem}" if out is None else out
    from ..sweep._spec import describe

    start = (f"slung sweep: {s.n_points} grid point(s) x {s.trials} trial(s) = {s.n_trials} trials "
             f"in {s.n_parts} part(s), base {s.base_name}; {describe(s.estimate())}")
    df = sweep(s, out, resume=resume, batch=batch, workers=workers, scheduler=scheduler, quiet=quiet, force=force,
               max_memory=max_memory, on_start=lambda: click.echo(start, err=True))
    summ = summarize(s, df)
    st = ", ".join(f"{k} {v}" for k, v in sorted(summ["status"].items()))
    su = summ["success"]
    rate = "n/a" if su["rate"] is None else f"{su['rate']:.3f}"
    click.echo(f"trials: {summ['trials']} ({st})")
    click.echo(f"success ({su['metric']} < {su['threshold']:g}): {su['successes']}/{su['n']} = {rate} "
               f"[95 % CI {su['low']:.3f} .. {su['high']:.3f}]")
    for key, rows in summ["axes"].items():
        cells = "; ".join(f"{r['value']}: {r['successes']}/{r['n']}" for r in rows)
        click.echo(f"  {key}: {cells}")
    click.echo(f"wrote {out}/")
