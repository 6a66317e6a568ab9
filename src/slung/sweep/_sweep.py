"""``slung.sweep``: run every trial of a spec, in process or on a Dask cluster, and collect them."""

from __future__ import annotations

import contextlib
import uuid
from pathlib import Path

from .._config import ConfigError
from . import _storage
from ._execute import default_batch, local_threads, run_part, run_parts
from ._spec import Spec, load_spec


def need_dask(flag: str):
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ConfigError(f"{flag}: needs Dask, which is not installed (pip install \"slung[sweep]\")") from None


@contextlib.contextmanager
def _client(workers: int | None, scheduler: str | None):
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError, TypeError) as err:
            raise ConfigError(f"--scheduler: cannot reach {scheduler} ({type(err).__name__}: {err})") from None
        try:
            yield client
        finally:
            client.close()
        return
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                           env={"SLUNG_QUIET": "1"})
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def _run_dask(spec: Spec, pending: list[int], batch, client, done):
    """One task per part; results come back to this process, which writes them.

    A worker that dies is replaced by its nanny and the scheduler reruns its task; because
    parts are written here, by part index, a rerun can never duplicate a trial.
    """
    from dask.distributed import as_completed

    from .._jaxsetup import establish, loop_option_in_effect

    establish()
    loop = loop_option_in_effect()
    token = uuid.uuid4().hex[:8]
    futures = [client.submit(_worker_part, spec, p, loop, key=f"slung-part-{p:05d}-{token}", pure=False,
                             retries=3) for p in pending]
    index = {f.key: p for f, p in zip(futures, pending)}
    for fut in as_completed(futures):
        df, trajectories = fut.result()
        done(index[fut.key], df, trajectories)
        fut.release()


def _worker_part(spec: Spec, p: int, loop: bool):
    """:func:`run_part` on a worker that compiles as the sweep's own process does (its XLA loop
    option, :func:`slung._jaxsetup.match_loop_option`), so a table is the same wherever its
    trials ran; a worker that already ran jax in the other state warns that its parts may
    differ by rounding."""
    import warnings

    from .._jaxsetup import match_loop_option

    if not match_loop_option(loop):
        warnings.warn("slung: this worker's XLA loop option differs from the sweep's process (its jax had "
                      "started); its parts may differ from a local run by rounding", RuntimeWarning, stacklevel=1)
    return run_part(spec, p, 1)


def sweep(spec, out: str | Path | None = None, *, resume: bool = False, batch: int | None = None,
          workers: int | None = None, scheduler: str | None = None, quiet: bool = True, force: bool = False,
          max_memory: str | None = None, on_start=None):
    """Run a Monte Carlo / parameter sweep and return its trial table.

    Parameters
    ----------
    spec : dict, str or Path, or Spec
        The sweep specification (see :mod:`slung.sweep._spec` and the docs page Sweeps, docs/sweeps.md).
    out : path, optional
        The sweep directory (parts, summary.json, figures). Without it nothing is written.
    resume : bool
        Skip the parts already in ``out``; the spec must be the one that wrote them.
    batch : int, optional
        Trials in flight at once in this process (default: from the free memory): consecutive
        parts run together up to this many trials, their ``tile``-wide calls spread over the
        cores. It changes memory and speed, never the table.
    workers : int, optional
        Run on a dask.distributed LocalCluster of this many worker processes.
    scheduler : str, optional
        Run on an existing Dask cluster at this address (``tcp://host:8786``).
    quiet : bool
        No progress bar (the bar is also silent off a terminal).
    force : bool
        Replace an existing sweep directory (a directory that is not a sweep is never replaced).
    max_memory : str, optional
        The memory the sweep may take in this process, e.g. ``"16GB"`` or ``"inf"`` (default the
        machine's available memory, or ``$SLUNG_MAX_MEMORY``); a sweep estimated above it is refused
        before anything is written (:mod:`slung._memory`).
    on_start : callable, optional
        Called with no argument once every check has passed and the directory is ready, before
        the first trial runs (the command line prints its start line there, so a refused sweep
        prints only its error).

    Returns
    -------
    pandas.DataFrame
        One row per trial: ``trial``, ``point``, the sampled parameters, ``status``, ``t_fail`` (s),
        ``error`` and the run metrics flattened to columns (SI units).
    """
    spec = load_spec(spec)
    if workers is not None and scheduler is not None:
        raise ConfigError("--workers: give either --workers or --scheduler, not both")
    if workers is not None:
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise ConfigError(f"--workers: must be an integer >= 1 (got {workers!r})")
        need_dask("--workers")
    if scheduler is not None:
        need_dask("--scheduler")
    if batch is not None and (not isinstance(batch, int) or isinstance(batch, bool) or batch < 1):
        raise ConfigError(f"--batch: must be an integer >= 1 (got {batch!r})")
    if resume and out is None:
        raise ConfigError("--resume: needs an output directory")
    out = None if out is None else Path(out)
    batch = default_batch(spec) if batch is None else batch
    from .._memory import check_sweep

    check_sweep(spec, batch if workers is None and scheduler is None else 1, max_memory)
    with contextlib.ExitStack() as stack:
        # everything that can refuse the sweep does so before the directory is touched: an
        # existing cluster is reached first (a bad --scheduler writes nothing)
        client = stack.enter_context(_client(None, scheduler)) if scheduler is not None else None
        already = _storage.prepare(out, spec, resume=resume, force=force) if out is not None else set()
        if workers is not None:
            client = stack.enter_context(_client(workers, None))
        if on_start is not None:
            on_start()
        return _run(spec, out, already, batch, client, quiet)


def _run(spec: Spec, out, already: set, batch: int, client, quiet: bool):
    from .._progress import progress

    pending = [p for p in range(spec.n_parts) if p not in already]
    frames = []

    with progress(spec.n_trials, "sweep", "trial", quiet) as bar:
        bar.update(sum(len(spec.part_range(p)) for p in already))

        def done(p, df, trajectories):
            if out is not None:
                _storage.write_part(out, p, df, trajectories, spec)
            else:
                frames.append(df)
            bar.update(len(df))

        if client is None:
            # consecutive parts together, up to ``batch`` trials per compiled call
            units, cur = [], []
            for p in pending:
                if cur and sum(len(spec.part_range(q)) for q in cur) + len(spec.part_range(p)) > batch:
                    units.append(cur)
                    cur = []
                cur.append(p)
            units += [cur] if cur else []
            threads = local_threads()
            for unit in units:
                for p, df, traj in run_parts(spec, unit, threads):
                    done(p, df, traj)
        else:
            _run_dask(spec, pending, batch, client, done)

    table = _storage.read_trials(out, spec) if out is not None else _storage.concat(frames)
    if out is not None:
        from ._figures import save
        from ._summary import summarize

        _storage.write_json(out / "summary.json", summarize(spec, table))
        save(spec, table, out / "figures")
    return table
