"""The host side of a run: :class:`Runner` compiles a scenario's program once and drives it over
the run's pieces (one host loop, :func:`_drive`, for a single run and for a batch), and
:func:`simulate` runs one scenario."""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path
from typing import Callable

import jax
import numpy as np

from .._config import Scenario
from .._result import Result
from ..errors import ConfigError
from ._build import build, carry0 as _carry0
from ._packing import _valid_rows, unpack_rows
from . import _program
from ._program import _compiled, _layout_key
from ._types import OK, STATUS, Built
from ._writing import GROUP_ROWS, write_run  # noqa: F401  (GROUP_ROWS: simulate's docstring)

_ROW_BYTES = 64 * 2**20  # rows held on the device per chunk, at most
_MIN_CHUNK = 10_000  # a longer run's piece is a multiple of it; a batched piece has at least as many (or the whole run)
#: The piece lengths that short unbatched runs share: a run of up to 1000 steps compiles the
#: 1000-step program, one of up to 10 000 the 10 000-step one (see :func:`shared_chunk`).
SHARED_CHUNKS = (1_000, _MIN_CHUNK)


def shared_chunk(n_steps: int) -> int:
    """The default piece length of an unbatched run of ``n_steps`` control steps.

    The piece length is part of the compiled program, so each distinct length would compile
    again. A short run is rounded up to the next of :data:`SHARED_CHUNKS`, a longer one to a
    multiple of the largest, so that runs of different durations share one program. The
    unbatched program stops at the run's own ``n_steps`` (``make_chunk(stop_early=True)``):
    the steps after it are never computed, so the rows and metrics are those of a piece of
    exactly ``n_steps`` bit for bit; only the piece's row buffer (zeroed on the device) is
    larger.
    """
    for c in SHARED_CHUNKS:
        if n_steps <= c:
            return c
    return -(-n_steps // _MIN_CHUNK) * _MIN_CHUNK



def _drive(prog, carry, tr, *, n_steps: int, chunk: int, lane_steps, halted: int, on_rows=None, progress=None):
    """The host loop of every run: call the compiled chunk ``prog`` on pieces of ``chunk`` steps
    from step 0 until ``n_steps``, or until every lane has halted or reached its own
    ``lane_steps`` (the packed carry holds ``Flags.halted`` at index ``halted`` of its last
    axis). ``on_rows(flat, valid)`` receives each piece's rows; ``progress`` the fraction done.
    Returns the packed carry, still on the device."""
    for c in range(-(-n_steps // chunk)):
        carry, flat, valid = prog(carry, tr, np.asarray(c * chunk))
        if on_rows is not None:
            on_rows(flat, valid)
        if progress is not None:
            progress(min(1.0, (c + 1) * chunk / n_steps))
        # numpy, not jax: indexing the device array dispatches a gather (0.07 s once per process)
        if bool(np.all((np.asarray(carry)[..., halted] != 0) | ((c + 1) * chunk >= lane_steps))):
            break
    return carry


class Runner:
    """A scenario compiled once, to be run many times (same static parts and shapes).

    ``Runner(sc).run()`` is :func:`simulate`; ``run(gains=...)`` reuses the compiled step with
    other controller gains, as gain synthesis needs; :meth:`run_batch` runs many trials in one
    ``vmap``-ed program. The keywords are those of :func:`simulate`. Programs are cached per
    process: a second Runner with the same static parts and shapes compiles nothing and reports
    a ``compile_time`` of 0.

    Parameters
    ----------
    sc : Scenario
        The scenario whose static parts and shapes the program is compiled for.
    controller, allocation, reference, cables, attitude : optional
        Plug-ins, as for :func:`simulate` (each a callable or object, or a registered name).
    chunks : int, optional
        Compiled calls a run is cut into, as for :func:`simulate`.
    """

    def __init__(self, sc: Scenario, *, controller=None, allocation=None, reference=None, cables=None,
                 attitude=None, chunks: int | None = None):
        _check_scenario(sc, "sc")
        if chunks is not None and (isinstance(chunks, bool) or not isinstance(chunks, (int, np.integer))
                                   or chunks < 1):
            raise ConfigError(f"chunks: must be a positive integer or None (got {chunks!r})")
        self.scenario = sc
        self.plugins = dict(controller=controller, allocation=allocation, reference=reference, cables=cables,
                            attitude=attitude)
        self.built = b = build(sc, **self.plugins)
        every = b.log_every
        # By default as few pieces as the rows allow: the unbatched program stops at the run's end
        # or its halt (``make_chunk(stop_early=True)``), so a long piece costs nothing after them,
        # and one piece hands its rows back without the copy that joins pieces (measured: 20 s of
        # paper-smooth in one piece, 4.1-4.6 against 4.6-4.9 us per step in two). The piece length
        # is rounded up to a shared one (shared_chunk), so that runs of different durations share
        # one compiled program (a piece's rows are zeroed on the device, so not further). Never
        # more rows on the device than _ROW_BYTES; ``chunks`` asks for that many pieces instead
        # (progress and ``sink`` come once a piece).
        if chunks is None:
            want = shared_chunk(b.n_steps)
        else:
            want = max(1, -(-b.n_steps // max(1, int(chunks))))

        def chunk_for(layout):
            chunk = want
            if layout is not None:
                row_bytes = 8 * sum(int(np.prod(s)) for s, _ in layout[1])
                chunk = min(chunk, max(1, _ROW_BYTES // row_bytes) * every)
            return -(-chunk // every) * every

        # The row layout comes from the trace that compiles the program (one trace, not two); in the
        # rare case that the rows of the wanted piece exceed _ROW_BYTES, the piece shrinks and the
        # program is traced again.
        lkey = _layout_key(b)
        self.chunk = chunk_for(_program._LAYOUTS.get(lkey))
        prog, self.compile_time = _compiled(b, self.chunk, True, None,
                                            fits=lambda layout: chunk_for(layout) == self.chunk)
        if prog is None:
            self.chunk = chunk_for(_program._LAYOUTS[lkey])
            prog, self.compile_time = _compiled(b, self.chunk, True, None)
        # A batched program scans every step of its piece (see make_chunk), so its pieces stay at
        # most a tenth of the run (of at least _MIN_CHUNK steps): early stops waste less, and a
        # batch's kept rows (B pieces) stay bounded.
        short = -(-min(b.n_steps, max(_MIN_CHUNK, -(-b.n_steps // 10))) // every) * every
        self.batch_chunk = min(self.chunk, short)
        self.compiled, self._pc, self._pt = prog
        self.layout = _program._LAYOUTS[lkey]
        # where the packed carry holds Flags.halted (checked after every chunk)
        c0 = _carry0(b)
        self._halted = self._pc.index(len(jax.tree_util.tree_leaves((c0.state, c0.memory))) + 2)
        # (width, keep_rows) -> the batched program this runner has run (a lookup in _PROGRAMS
        # reads the shapes of about 80 leaves, 3.6 ms a call)
        self._batched: dict = {}

    def batch_compiled(self, width: int, keep_rows: bool = False, shared_reference: bool = False) -> bool:
        """Whether :meth:`run_batch` of ``width`` trials has run here, so that its program is
        compiled (callers that run batches in threads start them together only then)."""
        return (width, bool(keep_rows), bool(shared_reference)) in self._batched

    def _check(self, b: Built):
        if b.static != self.built.static:
            raise ConfigError("scenario: differs from the compiled one in a static part (team size, cable model, "
                              "controller, allocation, attitude law, reference, control_dt, substeps, log_every or log_signals)")

    def run(self, *, gains=None, scenario: Scenario | None = None, progress=None, sink=None,
            keep_rows: bool = True):
        """Simulate; returns a :class:`slung.Result`.

        Parameters
        ----------
        gains : slung.control.Gains, optional
            Replaces the scenario's gains (same shapes).
        scenario : Scenario, optional
            What the result reports as its configuration; when given without ``gains``, its
            per-trial data (initial state, masses, gains, ...) is what runs (same static parts).
        progress : callable(float), optional
            Called with the fraction done after each chunk.
        sink : callable(Log), optional
            Receives each chunk's kept rows (a :class:`Log` of numpy arrays) as soon as it is done.
        keep_rows : bool
            Keep the rows in the result (``False`` bounds memory; the metrics are complete anyway).
        """
        b = self.built
        if scenario is not None and gains is None and scenario is not self.scenario:
            b = build(scenario, **self.plugins)
            self._check(b)
        cp = b.control if gains is None else b.control._replace(gains=gains)
        carry, tr = jax.device_put((self._pc.pack(_carry0(b)), self._pt.pack(b.trial(cp))))
        kept = []

        def on_rows(flat, valid):
            rows = _valid_rows(flat, valid)
            if sink is not None and len(rows):
                sink(unpack_rows(rows, self.layout))
            if keep_rows:
                kept.append(rows)

        t_start = time.perf_counter()
        carry = _drive(self.compiled, carry, tr, n_steps=b.n_steps, chunk=self.chunk, lane_steps=b.n_steps,
                       halted=self._halted, on_rows=on_rows if sink is not None or keep_rows else None,
                       progress=progress)
        carry = self._pc.unpack(np.asarray(carry))
        # The kept chunks are joined as flat (T, D) blocks (one copy) and split into fields once; a run of
        # one piece hands back the device's own buffer (no copy; its float fields are read-only views).
        log = unpack_rows(kept[0] if len(kept) == 1 else np.concatenate(kept), self.layout) \
            if keep_rows and kept else None
        wall = time.perf_counter() - t_start
        return _result(scenario or self.scenario, carry, log, wall, self.compile_time, b, Result)

    def run_batch(self, scenarios: list, *, keep_rows: bool = False, progress=None, built: list | None = None,
                  shared_reference: bool = False) -> list:
        """Run trials that share this runner's static parts in one ``vmap``-ed program.

        Parameters
        ----------
        scenarios : list of Scenario
            Trials; each may differ from the compiled scenario in any data field (see the module
            docstring), not in a static one (a :class:`ConfigError` says so).
        keep_rows : bool
            Also return each trial's rows (memory grows with batch size x duration / log_every).
        built : list, optional
            ``slung.build`` of each scenario with this runner's plug-ins, when the caller has
            them already (a sweep builds each trial once to group it; building costs about
            0.3 ms a trial).
        shared_reference : bool
            The trials share one reference trajectory (a ValueError when they do not): the
            program then computes it once a step for the whole batch instead of once a lane
            (64 lanes of paper-smooth: 0.82 against 0.91 us per lane and step,
            ``benchmarks/bench_sweep.py --program 0,64 --compare-shared``). The lanes'
            results move by rounding (about 1e-15 after 1000 steps), so a caller that wants
            results independent of how trials are batched decides it by what varies, not by
            the values at hand (a sweep: no ``reference.*`` key on its grid or random).

        Returns
        -------
        list of Result
            One per trial, in order, each with its own status and ``t_fail``: a trial that fails
            stops alone, and the others go on. ``wall_time`` is the batch's, for every trial.

        Notes
        -----
        A batch of one runs this runner's own (unbatched) program, so it equals
        :func:`simulate` bit for bit. Lanes of a larger batch run the ``vmap``-ed program, which
        XLA fuses differently (and in which the built-in plant and controller run with the lane
        index last, see :func:`_lane_last_plant`): they agree with :func:`simulate` to rounding
        (about 1e-15 relative per step; the tests check 1e-9 on a short run), not bit for bit.
        """
        if not scenarios:
            return []
        if built is not None and len(built) != len(scenarios):
            raise ValueError("built: one per scenario")
        builts = [build(sc, **self.plugins) for sc in scenarios] if built is None else list(built)
        for bi in builts:
            self._check(bi)
        B = len(builts)
        if B == 1:
            return [self.run(scenario=scenarios[0], keep_rows=keep_rows, progress=progress)]
        which = (B, bool(keep_rows), bool(shared_reference))
        entry = self._batched.get(which)
        if entry is None:
            entry, ct = _compiled(self.built, self.batch_chunk, keep_rows, B, shared_ref=shared_reference)
            self._batched[which] = entry
        else:
            ct = 0.0
        prog, pc, pt = entry
        # packed on the host, one (B, D) array each: one transfer
        tr = jax.device_put(pt.pack_many([bi.trial() for bi in builts]))
        carry = jax.device_put(pc.pack_many([_carry0(bi) for bi in builts]))
        n_steps_lane = np.array([bi.n_steps for bi in builts])
        kept = [[] for _ in range(B)]

        def on_rows(flat, valid):
            fl, v = np.asarray(flat), np.asarray(valid)
            for i in range(B):
                kept[i].append(_valid_rows(fl[i], v[i]))

        t_start = time.perf_counter()
        carry = _drive(prog, carry, tr, n_steps=int(n_steps_lane.max()), chunk=self.batch_chunk,
                       lane_steps=n_steps_lane, halted=self._halted, on_rows=on_rows if keep_rows else None,
                       progress=progress)
        carry = pc.unpack(np.asarray(carry))  # one transfer; lanes are then numpy views
        wall = time.perf_counter() - t_start
        out = []
        leaves, treedef = jax.tree_util.tree_flatten(carry)
        for i, (sc, bi) in enumerate(zip(scenarios, builts)):
            ci = jax.tree_util.tree_unflatten(treedef, [x[i] for x in leaves])
            log = unpack_rows(np.concatenate(kept[i]), self.layout) if keep_rows and kept[i] else None
            out.append(_result(sc, ci, log, wall, ct, bi, Result))
        return out


def _result(sc, carry, log, wall, compile_time, b, Result):
    fl, acc = carry.flags, carry.acc
    status = int(fl.status)
    acc = jax.tree_util.tree_map(np.asarray, acc)
    return Result(scenario=sc, log=log, status=STATUS[status], t_fail=None if status == OK else float(fl.t_fail),
                  wall_time=wall, compile_time=compile_time, built=b, acc=acc)


def simulate(sc: Scenario, *, controller=None, allocation=None, reference=None, cables=None, attitude=None,
             progress: Callable[[float], None] | None = None, sink=None, out: str | Path | None = None,
             keep_rows: bool | None = None, chunks: int | None = None, overwrite: bool = False):
    """Run a scenario. Returns a :class:`slung.Result`.

    Parameters
    ----------
    sc : Scenario
    controller : object or str, optional
        ``controller(t, state, ref, params, memory) -> (Inputs, memory, ControlOut)``, with
        optional ``init(sc, plant) -> (params, memory)`` and ``specialise(sc, allocate=...,
        attitude=...)`` hooks (see :mod:`slung.control`); default ``controller.law``.
    allocation : callable or str, optional
        ``allocate(F (3,) N, team) -> t (n, 3) N``; default ``allocation.method``.
    reference : callable or (callable, params), optional
        ``fn(t, params) -> x_Ld`` (3,) m; default the scenario's spiral.
    cables : slung.dynamics.CableModel or str, optional
        Default ``sim.cables``.
    attitude : callable or str, optional
        ``law(q, w, q_d, w_d, dw_d, J, gains) -> tau`` (n, 3) N m; default ``gains.attitude.law``.
    progress : callable(float), optional
        Called with the fraction done after each chunk.
    sink : callable(Log), optional
        Receives each chunk's rows as it finishes (streaming; see :class:`slung.TrajectoryWriter`).
    out : path, optional
        Stream the rows to ``out/trajectory.parquet`` (one row group per chunk, or per several
        chunks of fewer than :data:`GROUP_ROWS` rows together) and write
        ``metrics.json`` and ``config.toml`` there at the end; rows are then not kept in memory
        unless ``keep_rows=True``. Figures need the rows: ``Result.save`` writes them. The output
        follows the command line's rules (:mod:`slung._output`): it is written into a hidden
        staging directory beside ``out`` and renamed into place only when the run is complete,
        so a failure leaves nothing at ``out``; an existing ``out`` is an error unless
        ``overwrite=True`` (and only a directory slung wrote, or an empty one, is ever replaced).
    overwrite : bool
        Replace an existing output at ``out`` (default: refuse, naming ``out``).
    keep_rows : bool, optional
        Keep the rows in the result (default: yes, unless ``out`` is given).
    chunks : int, optional
        Compiled calls the run is cut into (progress, ``sink`` and row groups come per call).
        Default: as few as 64 MiB of rows per call allow (one call for up to about 45 000 rows
        of a 3-UAV team); a call ends early when the run ends or halts.
    """
    _check_scenario(sc, "sc")
    for name, fn in (("progress", progress), ("sink", sink)):
        if fn is not None and not callable(fn):
            raise ConfigError(f"{name}: expected a function or None, got {type(fn).__name__}")
    staged = None
    if out is not None:
        from .._output import prepare

        if not isinstance(out, (str, os.PathLike)):
            raise ConfigError(f"out: expected a path, got {type(out).__name__}")
        with _api_wording():
            staged = prepare(out, force=bool(overwrite), field="out")  # checked before anything compiles
    try:
        runner = Runner(sc, controller=controller, allocation=allocation, reference=reference, cables=cables,
                        attitude=attitude, chunks=chunks)
        if staged is None:
            return runner.run(progress=progress, sink=sink, keep_rows=True if keep_rows is None else keep_rows)
        try:
            result = write_run(runner, staged.path, progress=progress, sink=sink, keep_rows=bool(keep_rows))
        except OSError as err:
            raise ConfigError(f"out: writing the output failed ({err.strerror or err}); "
                              f"nothing was written to {staged.target}") from None
        with _api_wording():
            staged.commit("simulate")
        return result
    except BaseException:
        if staged is not None:
            staged.abort()
        raise


@contextlib.contextmanager
def _api_wording():
    """The output rules' errors in the API's terms (``overwrite=True``, not the option ``--force``)."""
    try:
        yield
    except ConfigError as e:
        raise ConfigError(str(e).replace("use --force", "pass overwrite=True")) from None


def _check_scenario(sc, argument: str) -> None:
    if not isinstance(sc, Scenario):
        hint = f" (slung.run({sc!r}) takes a name or a file)" if isinstance(sc, (str, os.PathLike)) else ""
        raise ConfigError(f"{argument}: expected a slung.Scenario, got {type(sc).__name__}{hint}")
