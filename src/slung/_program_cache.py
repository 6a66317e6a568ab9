"""Compiled programs on disk, found without tracing the step.

jax's persistent compilation cache (see :mod:`slung._jaxsetup`) spares the XLA compile, but
its key is the lowered program, so every process still traces and lowers the step first
(a large part of a second for a 3-UAV step). This cache keys a compiled chunk program by what determines it
before any trace: slung's own source files, the jax and jaxlib versions, ``XLA_FLAGS``, the
host CPU, and the program's static parts, chunk length and argument shapes. A hit loads the
serialised executable and its row layout and traces nothing. A program that
slung keeps is compiled without jax's cache (an executable that jax read from its cache does
not serialise whole), so jax's cache serves only the programs that slung does not keep.

Only programs built from slung's own parts are kept: a static part that is a user's function
or object (a plug-in controller, allocation, reference or cable model) cannot be identified by
slung's source, so such a program always traces (and still uses jax's cache). The cache is on
exactly when slung manages jax's cache (not with ``SLUNG_NO_CACHE=1``, ``slung run
--no-cache``, or a user's own ``JAX_COMPILATION_CACHE_DIR``). It lives beside jax's, in
``$XDG_CACHE_HOME/slung/programs``. An entry that cannot be read is removed with a
:class:`slung._jaxsetup.CacheWarning`, and the program is traced and compiled afresh.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import pickle
import platform
import types
import warnings
from pathlib import Path

import numpy as np

from . import _jaxsetup
from ._output import write_bytes

_FORMAT = 1


class _Foreign(Exception):
    """A static part that slung's source does not determine."""


def _ours(module) -> bool:
    return isinstance(module, str) and (module == "slung" or module.startswith("slung."))


def _ident(x) -> str:
    """A text that names ``x`` as a static program part; raises :class:`_Foreign` for a part that
    is not slung's own (its meaning would not follow from slung's source)."""
    if x is None or isinstance(x, (bool, int, float, str, complex)):
        return repr(x)
    if isinstance(x, (tuple, list)):
        inner = "(" + ",".join(_ident(v) for v in x) + ")"
        if type(x) in (tuple, list):
            return inner
        if not _ours(type(x).__module__):  # a user's NamedTuple
            raise _Foreign(type(x).__qualname__)
        return f"{type(x).__module__}.{type(x).__qualname__}{inner}"
    if isinstance(x, dict):
        return "{" + ",".join(f"{_ident(k)}:{_ident(v)}" for k, v in sorted(x.items(), key=lambda kv: repr(kv[0]))) + "}"
    if isinstance(x, (np.ndarray, np.generic)) or type(x).__module__.startswith("jax"):
        try:
            a = np.asarray(x)
        except Exception as e:  # noqa: BLE001 - a tracer or other non-array
            raise _Foreign(type(x).__name__) from e
        if a.dtype == object:  # not an array of numbers (a function, a container of objects)
            raise _Foreign(type(x).__name__)
        return f"array({a.dtype},{a.shape},{hashlib.sha256(a.tobytes()).hexdigest()})"
    if isinstance(x, functools.partial):
        return f"partial({_ident(x.func)},{_ident(x.args)},{_ident(x.keywords)})"
    if isinstance(x, types.FunctionType):
        if not _ours(x.__module__) or "<lambda>" in x.__qualname__:
            raise _Foreign(x.__qualname__)
        cells = tuple(c.cell_contents for c in (x.__closure__ or ()))
        return f"fn({x.__module__}.{x.__qualname__},{_ident(cells)},{_ident(x.__defaults__)},{_ident(x.__kwdefaults__)})"
    if isinstance(x, type):
        if not _ours(x.__module__):
            raise _Foreign(x.__qualname__)
        return f"type({x.__module__}.{x.__qualname__})"
    cls = type(x)
    if not _ours(cls.__module__):
        raise _Foreign(cls.__qualname__)
    name = f"{cls.__module__}.{cls.__qualname__}"
    if hasattr(x, "model_dump_json"):  # a pydantic model: its whole configuration
        return f"{name}({x.model_dump_json()})"
    if dataclasses.is_dataclass(x):
        return f"{name}({_ident({f.name: getattr(x, f.name) for f in dataclasses.fields(x)})})"
    return f"{name}({_ident(dict(vars(x)))})"


@functools.lru_cache(maxsize=1)
def _environment() -> str:
    """slung's source, jax, jaxlib, XLA flags, x64 and the host CPU, as one digest."""
    import jax
    import jaxlib

    h = hashlib.sha256()
    root = Path(__file__).parent
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    cpu = _jaxsetup.cpuinfo("flags", "Features")
    dev = jax.devices()[0]
    for part in (jax.__version__, jaxlib.__version__, os.environ.get("XLA_FLAGS", ""),
                 str(jax.config.jax_enable_x64), dev.platform, dev.device_kind, platform.machine(),
                 platform.processor(), cpu, str(_FORMAT)):
        h.update(b"\0" + part.encode())
    return h.hexdigest()


def directory() -> Path | None:
    """Where programs are kept, or None when slung's compilation cache is off."""
    d = _jaxsetup.applied.get("cache_dir")
    return None if d is None else Path(d).parent / "programs"


def path_for(static, chunk: int, rows: bool, batch, struct, shapes) -> Path | None:
    """The file of this program, or None (cache off, or a static part that is not slung's)."""
    d = directory()
    if d is None:
        return None
    try:
        text = _ident(static)
    except (_Foreign, RecursionError, TypeError, ValueError):
        return None
    key = "\0".join([_environment(), repr(sorted(_jaxsetup.compiler_options().items())), text, repr(chunk),
                     repr(rows), repr(batch), str(struct),
                     repr([(tuple(s), str(t)) for s, t in shapes])])
    return d / (hashlib.sha256(key.encode()).hexdigest() + ".program")


def load(path: Path | None):
    """``(compiled program, row layout)`` from ``path``, or None when there is none or it is unreadable."""
    if path is None or not path.exists():
        return None
    try:
        from jax.experimental import serialize_executable

        fmt, payload, in_tree, out_tree, layout = pickle.loads(path.read_bytes())
        if fmt != _FORMAT:
            raise ValueError(f"format {fmt}")
        return serialize_executable.deserialize_and_load(payload, in_tree, out_tree), layout
    except Exception as e:  # noqa: BLE001 - any unreadable entry is dropped, never fatal
        try:
            path.unlink()
        except OSError:
            pass
        warnings.warn(f"slung: a compiled program in the cache could not be read ({type(e).__name__}); "
                      f"it was removed and the program is compiled afresh", _jaxsetup.CacheWarning, stacklevel=3)
        return None


def save(path: Path | None, program, layout) -> None:
    """Keep ``program`` and its row layout at ``path`` (written whole by :func:`slung._output.write_bytes`)."""
    if path is None:
        return
    try:
        from jax.experimental import serialize_executable

        payload, in_tree, out_tree = serialize_executable.serialize(program)
        blob = pickle.dumps((_FORMAT, payload, in_tree, out_tree, layout))
        path.parent.mkdir(parents=True, exist_ok=True)
        write_bytes(path, blob)
    except Exception:  # noqa: BLE001 - a program that cannot be kept only costs the next trace
        pass
