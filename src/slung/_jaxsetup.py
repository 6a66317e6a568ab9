"""The JAX settings that slung makes: before jax starts its backend, and at each compile.

Three things, all only defaults that the user can override:

1. **XLA flags.** slung's step is a ``lax.scan`` over small arrays, full of small ``while``
   loops (the cable LCP, the event loop). By default XLA's CPU backend runs every loop
   iteration as a sequence of separately launched kernels, and a 3-UAV step is bound by those
   launches. ``xla_cpu_small_while_loop_byte_threshold`` lets XLA compile a loop whose buffers
   are under the threshold into the surrounding kernel instead. slung sets it to
   :data:`SMALL_WHILE_LOOP_BYTES`, which covers the scan of a small team (the paper's n = 3).
   Large teams used to compile far more slowly with it; since the step holds one copy of each
   cable solve, the compile costs somewhat more for a much faster step at every team size measured
   (figures in benchmarks/README.md, *Behind the code*), so the option is on for every team
   (``SLUNG_XLA_DEFAULTS=0`` turns it off). The option is process-wide and is set before
   the first run's scenario is known, so it cannot be chosen per team size. The option is
   read when the backend starts, so it must be in ``XLA_FLAGS`` before the first jax
   computation; :func:`configure` appends it to the environment variable only when the user's
   own ``XLA_FLAGS`` does not already set it, and never changes another option.
   ``SLUNG_XLA_DEFAULTS=0`` turns this off.

2. **The persistent compilation cache.** Compiling a run's program takes seconds; a second
   invocation with the same program reads it from disk instead. The cache lives in
   ``$XDG_CACHE_HOME/slung`` (where set), else ``~/.cache/slung``. It is off when
   ``SLUNG_NO_CACHE=1`` (``slung run --no-cache`` sets that), and left alone when the user has
   configured jax's own cache (``JAX_COMPILATION_CACHE_DIR``). A corrupt or unreadable entry is
   not fatal: jax warns, compiles afresh and writes the entry again.
   A run's own chunk program is kept by :mod:`slung._program_cache` instead, which also
   spares the trace; jax's cache serves the programs that slung does not keep (plug-ins).

3. **No library fusions of reductions.** XLA's CPU backend hands reductions of a few thousand
   elements or more (in the step of a ``ring`` team: none at 300 agents, some at 600 and more) to
   YNNPACK as separate library calls, which cut the step's fused loops apart. slung compiles its own programs (a run's
   chunk program, batched or not) with the compile option ``xla_cpu_experimental_ynn_fusion_type``
   set to the empty list (:data:`COMPILER_OPTIONS`), so XLA emits those reductions itself. It
   makes the steps of rings of 1000 and more agents much faster and leaves those of up to a few
   hundred unchanged (no reduction is handed over there, nor in the paper's n = 3); measured with
   ``python benchmarks/bench_sim.py --cases "" --sizes 300,1000,3000 --baseline no-compile-options``,
   figures on the docs' Speed page and in benchmarks/README.md.
   It is a compile option, not an ``XLA_FLAGS`` entry, because an XLA that does not know it
   refuses it with an error that slung catches (the program is then compiled without it), whereas
   an unknown ``XLA_FLAGS`` entry aborts the process. It is left out when the user's ``XLA_FLAGS``
   names the option, and with ``SLUNG_XLA_DEFAULTS=0``.

Items 1 and 2 are applied by :func:`configure`, item 3 by :func:`compile_lowered` at each compile.

When these settings are made
----------------------------
``import slung`` leaves the process alone: it sets no jax option, edits no ``XLA_FLAGS`` and
starts no jax backend (no module of slung makes a jax array at import). slung's entry points
(:func:`slung.build`, and so :func:`slung.simulate`, :class:`slung.Runner`, :func:`slung.run`,
:func:`slung.sweep` and its workers, and the ``slung`` command) call :func:`establish` first,
which applies items 1 and 2 once per process and makes sure jax computes in float64:

- when ``jax_enable_x64`` is already on, it is left as it is;
- when it is off and no jax computation has run in this process yet (jax's backend has not
  started), slung turns it on, as its float64 results need: from then on the process computes
  in float64;
- when it is off and jax's backend has already started, the user's own jax code is running in
  float32 and slung does not change that under it: :class:`slung.errors.PrecisionError` says so
  in one line, with the fix (turn ``jax_enable_x64`` on before the first jax computation, or set
  ``JAX_ENABLE_X64=1``).

Why this choice rather than scoping float64 to slung's own calls (``with jax.enable_x64()``):
that override is per thread, so every thread a sweep or a user starts would need it too, and
arrays slung hands back would meet float32 code at the boundary; a process that runs slung's
programs in float64 and the user's in float32 side by side would give results that depend on
which code made an array. One precision per process, established before the first jax
computation or refused in one line, cannot silently mix the two.

When the backend had already started before :func:`establish` (the user ran jax code with
float64 on first), the XLA option cannot take effect any more; slung then runs without it
(results differ only by rounding).
"""

from __future__ import annotations

import contextlib
import os
import shlex
import sys
from pathlib import Path

#: Byte threshold for XLA:CPU's small-while-loop inlining.
#: The scan of a chunk holds its stacked rows; 2000 rows of a 3-UAV run are about 3 MB. The
#: option makes the step several times faster for small teams and still faster at n = 300, for a
#: somewhat longer compile (figures in benchmarks/README.md, *Behind the code*).
SMALL_WHILE_LOOP_BYTES = 32 * 2**20

_OPTION = "xla_cpu_small_while_loop_byte_threshold"
_EXTRA = "--xla_backend_extra_options"

#: Compile options for slung's own programs (item 3 of the module docstring): no YNNPACK fusions.
COMPILER_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}

#: What :func:`configure` did (for ``slung`` diagnostics and the tests); ``compiler_options`` is
#: what :func:`compile_lowered` last passed (None before its first compile).
applied: dict = {"xla_option": None, "cache_dir": None, "compiler_options": None}
_unknown_options: set = set()  # compile options this XLA refused


def _truthy(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no", "off")


def cache_disabled() -> bool:
    """Whether the persistent compilation cache is turned off (``SLUNG_NO_CACHE``)."""
    return _truthy("SLUNG_NO_CACHE")


def cache_dir() -> Path:
    """slung's compilation cache directory: ``$XDG_CACHE_HOME/slung`` or ``~/.cache/slung``."""
    base = os.environ.get("XDG_CACHE_HOME", "").strip()
    root = Path(base) if base and Path(base).is_absolute() else Path.home() / ".cache"
    return root / "slung" / "jax"


def xla_flags_with_defaults(flags: str, threshold: int = SMALL_WHILE_LOOP_BYTES) -> str:
    """``flags`` (an ``XLA_FLAGS`` value) with slung's backend option added unless already set.

    ``--xla_backend_extra_options`` takes a comma-separated ``key=value`` list; the option is
    added to the user's list when there is one (a later copy of the flag would replace it), and
    nothing is added when the user names ``xla_cpu_small_while_loop_byte_threshold`` anywhere.
    """
    if _OPTION in flags:
        return flags
    words = shlex.split(flags) if flags.strip() else []
    for i, w in enumerate(words):
        if w.startswith(_EXTRA + "="):
            value = w.split("=", 1)[1]
            words[i] = f"{_EXTRA}={value + ',' if value else ''}{_OPTION}={threshold}"
            return " ".join(shlex.quote(x) for x in words)
    return " ".join([*(shlex.quote(x) for x in words), f"{_EXTRA}={_OPTION}={threshold}"])


def _xla_defaults_wanted() -> bool:
    return "SLUNG_XLA_DEFAULTS" not in os.environ or _truthy("SLUNG_XLA_DEFAULTS")


def _backend_started() -> bool:
    xb = sys.modules.get("jax._src.xla_bridge")
    return bool(xb is not None and getattr(xb, "_backends", None))


_no_loop_option = False  # set by match_loop_option(False): this process mirrors one without it


def loop_option_in_effect() -> bool:
    """Whether this process's ``XLA_FLAGS`` carries the small-while-loop option (item 1), as set by
    :func:`configure` or by the user. A process whose backend started before :func:`establish`
    runs without it (its results then differ from another process's by rounding)."""
    return _OPTION in os.environ.get("XLA_FLAGS", "")


def match_loop_option(wanted: bool) -> bool:
    """Make this process compile like one whose loop option is ``wanted`` (a sweep's workers mirror
    the process that started the sweep, so a table does not depend on where a trial ran), then
    :func:`establish`. Returns whether they now match: they cannot where this process's backend
    had already started in the other state."""
    global _no_loop_option
    if not _backend_started() and not _established:
        _no_loop_option = not wanted
    establish()
    return loop_option_in_effect() == wanted


def configure() -> None:
    """Apply slung's XLA option and compilation cache defaults (see the module docstring)."""
    if _xla_defaults_wanted() and not _no_loop_option and not _backend_started():
        new = xla_flags_with_defaults(os.environ.get("XLA_FLAGS", ""))
        if new != os.environ.get("XLA_FLAGS", ""):
            os.environ["XLA_FLAGS"] = new
            applied["xla_option"] = SMALL_WHILE_LOOP_BYTES
    configure_cache()


_established = False


def establish() -> None:
    """Make this process ready for slung's programs (see "When these settings are made" above):
    the XLA option and compilation cache once, and float64 or a one-line PrecisionError."""
    global _established
    import jax

    if not jax.config.jax_enable_x64:
        if _backend_started():
            from .errors import PrecisionError

            raise PrecisionError(
                "jax_enable_x64: slung computes in float64, but this process's jax already runs with it off; "
                "turn it on before the first jax computation (jax.config.update('jax_enable_x64', True) "
                "or JAX_ENABLE_X64=1)")
        if not _established:
            configure()
        jax.config.update("jax_enable_x64", True)
    elif not _established:
        configure()
    _established = True


def configure_cache() -> None:
    """Turn jax's persistent compilation cache on in :func:`cache_dir`, or off (``SLUNG_NO_CACHE``)."""
    import jax

    if cache_disabled():
        if applied["cache_dir"] is not None:
            jax.config.update("jax_compilation_cache_dir", None)
            applied["cache_dir"] = None
        jax.config.update("jax_enable_compilation_cache", False)
        _reset_jax_cache()
        return
    if os.environ.get("JAX_COMPILATION_CACHE_DIR") and applied["cache_dir"] is None:
        return  # the user's own jax cache
    d = cache_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # an unwritable cache location only costs the compile
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", str(d))
    # slung's programs compile in seconds; the small helper programs are not worth a file each
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    applied["cache_dir"] = str(d)
    _reset_jax_cache()


def _reset_jax_cache() -> None:
    # jax decides once, at its first compile, whether the cache is in use; a later change of
    # these settings (``slung run --no-cache`` after import) needs that decision taken again
    try:
        from jax._src import compilation_cache

        compilation_cache.reset_cache()
    except (ImportError, AttributeError):  # pragma: no cover - a jax without it
        pass


@contextlib.contextmanager
def jax_cache_off():
    """Compile without jax's persistent cache inside the block (restored after it).

    For programs that slung keeps itself (:mod:`slung._program_cache`): an executable that jax
    read from its cache does not serialise whole (measured: the re-loaded program failed at run
    time with ``NOT_FOUND: Function ... not found``), so slung keeps only fresh compiles.
    """
    import jax

    if not jax.config.jax_enable_compilation_cache:
        yield
        return
    jax.config.update("jax_enable_compilation_cache", False)
    _reset_jax_cache()
    try:
        yield
    finally:
        jax.config.update("jax_enable_compilation_cache", True)
        _reset_jax_cache()


def compiler_options() -> dict:
    """The compile options :func:`compile_lowered` passes: :data:`COMPILER_OPTIONS` less any that
    the user's ``XLA_FLAGS`` names or this XLA refused; none with ``SLUNG_XLA_DEFAULTS=0``."""
    if not _xla_defaults_wanted():
        return {}
    flags = os.environ.get("XLA_FLAGS", "")
    return {k: v for k, v in COMPILER_OPTIONS.items() if k not in flags and k not in _unknown_options}


def _compile_with_options(lowered):
    opts = compiler_options()
    while True:
        try:
            prog = lowered.compile(compiler_options=opts) if opts else lowered.compile()
        except Exception as e:  # noqa: BLE001 - jax's runtime error type moved between versions
            bad = [k for k in opts if k in str(e) and ("No such compile option" in str(e) or "valid" in str(e))]
            if not bad:
                raise
            _unknown_options.update(bad)  # an XLA without the option: compile without it
            opts = {k: v for k, v in opts.items() if k not in bad}
            continue
        applied["compiler_options"] = dict(opts)
        return prog


def cpuinfo(*keys: str) -> str:
    """The value of the first ``/proc/cpuinfo`` line that starts with one of ``keys`` ("" where there
    is none, or no such file)."""
    try:
        with open("/proc/cpuinfo") as f:
            return next((ln.split(":", 1)[-1].strip() for ln in f if ln.startswith(keys)), "")
    except OSError:
        return ""


def environment() -> dict:
    """What a run's timings depend on, for ``metrics.json``: slung, jax and jaxlib versions, Python,
    the host (platform, CPU model), jax's device, float64, ``XLA_FLAGS`` (with slung's loop option
    where it added it), the compile options slung gives its programs (:func:`compiler_options`, also
    the key of a kept program), and whether the compilation cache is on."""
    import platform

    import jax
    import jaxlib

    from ._version import __version__

    dev = jax.devices()[0]
    return {"slung": __version__, "jax": jax.__version__, "jaxlib": jaxlib.__version__,
            "python": platform.python_version(), "platform": platform.platform(),
            "cpu": cpuinfo("model name") or platform.processor(),
            "device": f"{dev.platform}:{dev.device_kind}", "x64": bool(jax.config.jax_enable_x64),
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "compiler_options": compiler_options(), "compilation_cache": applied["cache_dir"] is not None}


class CacheWarning(UserWarning):
    """A compilation cache entry could not be used (never fatal)."""


def compile_lowered(lowered):
    """``lowered.compile()``, removing cache entries that jax could not read.

    jax treats an unreadable persistent-cache entry as a miss (it warns and compiles), but it
    never replaces an existing entry, so a corrupt one would cost a compile on every later
    run. The entries of that program that fail to decompress (or, when none does, all entries
    of that program's name) are deleted, so the next run writes them afresh.
    """
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        prog = _compile_with_options(lowered)
    for w in caught:
        msg = str(w.message)
        if msg.startswith("Error reading persistent compilation cache entry for '"):
            name = msg.split("'", 2)[1]
            removed = _remove_bad_entries(name)
            warnings.warn(f"slung: a compilation cache entry of {name} could not be read; compiled afresh "
                          f"and removed {removed} unreadable entr{'y' if removed == 1 else 'ies'}", CacheWarning,
                          stacklevel=2)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return prog


def _remove_bad_entries(module_name: str) -> int:
    d = applied["cache_dir"]
    if d is None:
        return 0
    from jax._src import compilation_cache as cc

    entries = sorted(Path(d).glob(f"{module_name}-*-cache"))
    bad = []
    for p in entries:
        try:
            cc.extract_executable_and_time(cc.decompress_executable(p.read_bytes()))
        except Exception:  # noqa: BLE001 - any failure to read is a bad entry
            bad.append(p)
    for p in bad or entries:
        for q in (p, p.with_name(p.name.removesuffix("-cache") + "-atime")):
            try:
                q.unlink()
            except OSError:
                pass
    return len(bad or entries)
