"""The memory a run or a sweep will take, estimated before anything is compiled, and the check
that refuses one the machine cannot hold.

The model (bytes of peak resident memory of the process)::

    peak = BASE + PER_AGENT * n                          the program, its compile and its state
         + (rows_on_device + 2 * rows_held) * row_bytes   a piece's rows on the device; a row group's on
                                                          the host and as written columns
         + META_BYTES * columns * groups                  what the Parquet writer keeps per column and
                                                          row group until it closes the file
         + 2 * rows_total * row_bytes   (figures only)     every row kept in memory for the plots
         + 3 * latency * state_bytes                      the sensor ring buffer (in, out, packed carry)

with ``row_bytes = 8 * (60 n + 40)`` (a row with the controller's signals; half without),
``state_bytes = 8 * (13 n + 6)``, ``rows_on_device`` the rows of one piece (at most about
64 MiB of them, or one row when a row is larger), ``rows_held`` those of one row group (whole
pieces, at least GROUP_ROWS rows or the run's rest; see ``slung.sim.write_run``),
``columns = 30 n + 11`` and ``groups`` the run's row groups. Every term is linear in n for a
given number of rows (the rows of a piece fall like 1 / n, which is why groups join pieces).
A sweep holds ``lanes`` trials at once (``--batch``, rounded up to whole tiles) with the
per-agent, row and buffer terms per lane (its trials write no trajectory).

BASE and PER_AGENT were fitted to the peak RSS (``/usr/bin/time -f %M``) of
``slung run ring --n N --duration 0.05 --no-plots`` (no compilation cache) on an AMD EPYC, 2 cores,
jax CPU; see ``docs/memory.md`` for the measurements and the model's error there.

The check compares the estimate with the memory available now (``MemAvailable`` of
``/proc/meminfo``, the cgroup's limit when one is set, and the process's own ``ulimit -v`` /
``ulimit -d`` less what it has mapped but not resident). ``--max-memory SIZE`` or
``$SLUNG_MAX_MEMORY`` replaces that figure (``inf`` turns the check off).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from ._config import ConfigError

MAX_MEMORY_ENV = "SLUNG_MAX_MEMORY"

#: Peak RSS measured (B) of ``slung run ring --n N --duration 0.05 --no-plots``, no compilation
#: cache, AMD EPYC (2 cores, shared with other work, load average 7 to 11), jax CPU.
CALIBRATION = {100: 558848 * 1024, 1000: 658104 * 1024, 3000: 934788 * 1024, 10_000: 1690360 * 1024}
#: Measured after the fit, to check its extrapolation (D = 0.002 s, 8 control steps): +4.2 %.
VALIDATION = {30_000: 3834004 * 1024}
#: The default 20 s run, measured after the fit (``slung run ring --n 10000 --no-plots``: 80 000
#: control steps, 200 rows in 4 row groups): +1.0 %.
VALIDATION_FULL = {10_000: 3031332 * 1024}
#: ``slung run ring --n 100000 --duration 0.001 --no-plots`` (4 control steps, one row of 3 x 10^6
#: columns), measured after the fit: +5.8 %.
VALIDATION_LARGE = {100_000: 11364544 * 1024}
#: Fitted constants of the model (module docstring; least squares on CALIBRATION less the rows,
#: writer and latency terms), B and B per agent. No n^2 term: every array of the program is O(n).
BASE = 5.66e8
PER_AGENT = 9.2e4
#: The model's largest relative error on CALIBRATION (measured: -4.1 % .. +2.3 %), rounded up.
MODEL_ERROR = 0.10
#: Address space a jax process maps but does not touch, B (VmSize - VmRSS, measured on 2 cores:
#: 1.29 GB once its CPU client has started, 1.30 GB while compiling ring --n 100000); a
#: ``ulimit -v`` counts it, the estimate (resident memory) does not.
UNRESIDENT = 1.3e9
#: Rows held on the device per piece, at most (slung.sim._runner._ROW_BYTES).
ROW_BYTES_ON_DEVICE = 64 * 2**20
#: A run's pieces are multiples of this many control steps (slung.sim._runner._MIN_CHUNK).
MIN_CHUNK = 10_000
#: The fewest rows of a written row group (slung.sim._writing.GROUP_ROWS).
GROUP_ROWS = 64
#: What pyarrow's Parquet writer keeps per column and row group until it closes the file, B
#: (measured: 35-45 MB more peak RSS per row group of 5 x 10^4 columns, and its footer at close).
META_BYTES = 800


def row_bytes(n: int, signals: bool = True) -> int:
    """Bytes of one kept row on the device for n agents (with or without the controller's signals)."""
    return 8 * ((60 if signals else 30) * n + 40)


def state_bytes(n: int) -> int:
    """Bytes of one plant state (13 per UAV, 6 for the load)."""
    return 8 * (13 * n + 6)


def columns(n: int) -> int:
    """Columns of the trajectory table of n agents (30 per UAV, 11 for the time and the load)."""
    return 30 * n + 11


def terms(sc, lanes: int = 1, keep_rows: bool = False, writes: bool = True) -> dict[str, float]:
    """The model's terms for a scenario, B: ``program`` (base and per agent), ``rows`` (one piece's
    rows, a row group's, and every row when ``keep_rows``), ``writer`` (the Parquet writer's
    metadata; ``writes``: the run writes its trajectory, as ``slung run`` does), ``latency`` (the
    sensor buffer). ``lanes`` trials at once (a sweep's, which write no trajectory)."""
    n = sc.team.n
    steps = max(1, round(sc.sim.duration / sc.sim.control_dt))
    every = max(1, min(int(sc.sim.log_every), steps))
    rb = row_bytes(n, bool(sc.sim.log_signals))
    total_rows = -(-steps // every)
    piece_rows = min(total_rows, -(-min(steps, MIN_CHUNK) // every) if steps > MIN_CHUNK else total_rows)
    piece_rows = max(1, min(piece_rows, ROW_BYTES_ON_DEVICE // rb))
    held = min(total_rows, piece_rows * -(-GROUP_ROWS // piece_rows)) if writes else piece_rows
    rows = (piece_rows + 2 * held) * rb + (2 * total_rows * rb if keep_rows else 0)
    writer = META_BYTES * columns(n) * -(-total_rows // held) if writes else 0.0
    latency = 3 * int(sc.sensors.latency) * state_bytes(n)
    return {"program": BASE + lanes * PER_AGENT * n, "rows": lanes * rows, "writer": writer,
            "latency": lanes * latency}


def estimate(sc, lanes: int = 1, keep_rows: bool = False) -> float:
    """The estimated peak resident memory of running ``sc`` (module docstring), B."""
    return sum(terms(sc, lanes, keep_rows).values())


def estimate_agents(n: int) -> float:
    """A lower bound of any run of n agents, B (the program's term alone): what ``--n`` needs
    before the scenario is even built (building 10^6 agents takes a minute)."""
    return BASE + PER_AGENT * n


def available() -> tuple[float, str]:
    """(bytes this process may still take, where that figure comes from)."""
    avail, src = math.inf, "the machine's available memory"
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = float(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    try:  # a container's limit (cgroup v2)
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        used = Path("/sys/fs/cgroup/memory.current").read_text().strip()
        if limit != "max" and float(limit) - float(used) < avail:
            avail, src = float(limit) - float(used), "the memory left under this container's limit"
    except (OSError, ValueError):
        pass
    if not math.isfinite(avail):
        try:
            avail = float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):
            pass
    room, what = _rlimit_room()
    if room < avail:
        avail, src = room, what
    return avail, src


def _rlimit_room() -> tuple[float, str]:
    """(the resident memory this process's own limits leave, B, their name): ``ulimit -v``
    (RLIMIT_AS, the address space) and ``ulimit -d`` (RLIMIT_DATA). The estimate is of resident
    memory, so the part of the address space mapped but not resident now (thread stacks, the
    reserved heaps of the XLA runtime: UNRESIDENT at least, or what is unresident now if more)
    is taken off the limit; beyond a limit an allocation fails, and XLA then aborts
    (``std::bad_alloc``, exit 134)."""
    try:
        import resource
    except ImportError:  # not POSIX
        return math.inf, ""
    size = rss = 0.0
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmSize:"):
                size = float(line.split()[1]) * 1024
            elif line.startswith("VmRSS:"):
                rss = float(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    room, what = math.inf, ""
    for res, name in ((resource.RLIMIT_AS, "ulimit -v"), (getattr(resource, "RLIMIT_DATA", None), "ulimit -d")):
        if res is None:
            continue
        soft = resource.getrlimit(res)[0]
        if soft != resource.RLIM_INFINITY and soft - max(UNRESIDENT, size - rss) < room:
            room, what = soft - max(UNRESIDENT, size - rss), f"this process's limit ({name})"
    return room, what


def limit(max_memory: str | None) -> tuple[float, str]:
    """(the memory a run may take, B, and what set it): ``--max-memory``, ``$SLUNG_MAX_MEMORY``, or
    the available memory."""

    if max_memory is not None:
        return parse_size(max_memory, "--max-memory"), "--max-memory"
    if os.environ.get(MAX_MEMORY_ENV):
        return parse_size(os.environ[MAX_MEMORY_ENV], MAX_MEMORY_ENV), MAX_MEMORY_ENV
    return available()


def _gb(b: float) -> str:
    return f"{b / 1e9:.3g} GB"


def _refuse(field: str, need: float, budget: float, src: str, what: str, advice: str):
    raise ConfigError(f"{field}: {what} would need about {_gb(need)} of memory (estimated before compiling), "
                      f"more than the {_gb(budget)} of {src}; {advice}, or raise --max-memory / "
                      f"{MAX_MEMORY_ENV} (inf turns the check off)")


def check_agents(n: int, max_memory: str | None) -> None:
    """Refuse ``--n`` at once when even the program's own memory exceeds the limit."""
    budget, src = limit(max_memory)
    need = estimate_agents(n)
    if need > budget:
        _refuse("--n", need, budget, src, f"a run of {n} agents", "use fewer agents")


def _field(t: dict, sc) -> tuple[str, str]:
    """The field to name for the largest term, and what to do about it."""
    big = max(t, key=t.get)
    if big == "latency":
        return "sensors.latency", "shorten sensors.latency"
    if big in ("rows", "writer"):
        return "sim.log_every", "raise sim.log_every or shorten sim.duration"
    return "team.n", "use fewer agents"


def check_run(sc, max_memory: str | None, keep_rows: bool = False) -> float:
    """Refuse a run whose estimated memory exceeds the limit (one line naming the field); returns
    the estimate, B."""
    budget, src = limit(max_memory)
    t = terms(sc, 1, keep_rows)
    need = sum(t.values())
    if need > budget:
        field, advice = _field(t, sc)
        _refuse(field, need, budget, src, f"this run (n = {sc.team.n})", advice)
    return need


def check_sweep(spec, lanes: int, max_memory: str | None) -> float:
    """Refuse a sweep whose trials in flight at once (``lanes``, rounded up to whole tiles) would
    exceed the limit; returns the estimate, B. Trials that keep their rows (certificates) count them."""
    budget, src = limit(max_memory)
    tile = max(1, int(spec.tile))
    lanes = max(tile, -(-max(1, int(lanes)) // tile) * tile)
    lanes = min(lanes, -(-spec.n_trials // tile) * tile)
    t = terms(spec.base, lanes, keep_rows=bool(spec.certify), writes=False)
    need = sum(t.values())
    if need > budget:
        field, advice = _field(t, spec.base)
        _refuse(field, need, budget, src,
                f"this sweep ({lanes} trials at once, n = {spec.base.team.n})", advice + " (or a smaller --batch)")
    return need

def parse_size(text: str, field: str) -> float:
    """A byte count such as ``4GB``, ``500MB``, ``1.5e9`` or ``inf`` (decimal units), B."""
    t = str(text).strip().upper().removesuffix("B")
    scale = 1.0
    for suffix, mult in (("K", 1e3), ("M", 1e6), ("G", 1e9), ("T", 1e12)):
        if t.endswith(suffix):
            t, scale = t[:-1], mult
            break
    try:
        v = float(t) * scale
    except ValueError:
        raise ConfigError(f"{field}: expected a size such as 4GB or 500MB, got {text!r}") from None
    if not v > 0:
        raise ConfigError(f"{field}: must be positive (got {text!r})")
    return v
