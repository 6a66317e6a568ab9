"""The simulator: a :class:`slung.Scenario` assembled into a compiled program and run.

One concept per module, in pipeline order:

- :mod:`._types`: the run's types (:class:`Log`, :class:`Acc`, :class:`Flags`, :class:`Carry`,
  :class:`SimParams`, :class:`Trial`, :class:`Built`) and the statuses (:data:`STATUS`,
  :data:`STATUS_MESSAGES`);
- :mod:`._build`: a scenario as per-trial pytrees and the static parts of its program
  (:func:`build`);
- :mod:`._plant`: the plant over one control period;
- :mod:`._step`: one control period (:func:`control_period`), the status fold
  (:func:`fold_status`) and the loop of periods a compiled chunk runs (:func:`make_chunk`);
- :mod:`._metrics`: the metrics accumulators;
- :mod:`._batching`: the lane-last plant and controller of batched programs;
- :mod:`._packing`: pytrees packed into single vectors for the compiled program;
- :mod:`._program`: the compiled programs and their cache;
- :mod:`._runner`: the host loop (:class:`Runner`, :func:`simulate`);
- :mod:`._writing`: a run streamed to its output directory (:func:`write_run`).

Static and per-trial parts
--------------------------
:func:`build` splits a scenario into per-trial pytrees (:class:`Trial`: plant, controller
and reference parameters, initial state and memory, run limits), whose leaves have fixed
shapes for a given team size and model set, and the static program. What is static, and so
part of the compiled program's cache key (:attr:`Built.static`): the team size n, the cable
model (``sim.cables``), the controller (``controller.law`` with its allocation
``allocation.method`` and attitude law ``gains.attitude.law`` and ``rate_error``), the
reference function, ``sim.control_dt``, ``sim.substeps``, ``sim.log_every``,
``sim.log_signals`` and the chunk length. Everything else (masses, lengths, gains, initial
state, gravity, ``controller.load_sign``, ``gains.uav.alpha_rate_term``, duration, settle time,
divergence bound, ``sim.on_failure``) is data, so trials that differ only there run in one
``vmap``-ed program (:meth:`Runner.run_batch`).

Statuses
--------
Each period's status code is folded into the run's status, like diffrax's result codes:
``ok``, ``diverged`` (a state component not finite or beyond ``sim.divergence_bound``, or a
logged value not finite), ``lcp_failed`` (a cable LCP did not converge), ``event_limit`` (more
taut events in one plant step than it resolves). The first failure and its time are kept.
``sim.on_failure = "stop"`` (default) freezes the run there; ``"record"`` goes on and only
records the first failure, except a divergence, which always stops. ``t_fail`` is the end of
the control step in which the failure happened (the row's own time when the row itself is not
finite). Rows and metrics only ever see finite values.
"""

from ._build import build, carry0
from ._packing import Packer, SharedRef, unpack_rows
from ._runner import SHARED_CHUNKS, Runner, shared_chunk, simulate
from ._writing import write_run
from ._step import control_period, fold_status, make_chunk, status_code
from ._types import (DIVERGED, EVENT_LIMIT, LCP_FAILED, OK, STATUS, STATUS_MESSAGES, Acc, Built, Carry, Flags, Log,
                     SimParams, Trial)

__all__ = ["Acc", "Built", "Carry", "DIVERGED", "EVENT_LIMIT", "Flags", "LCP_FAILED", "Log", "OK", "Packer",
           "Runner", "SHARED_CHUNKS", "STATUS", "STATUS_MESSAGES", "SharedRef", "SimParams", "Trial", "build", "carry0",
           "control_period", "fold_status", "make_chunk", "shared_chunk", "simulate", "status_code", "unpack_rows", "write_run"]
