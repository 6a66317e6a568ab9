"""What a benchmark ran on: figures from different hosts are not comparable, so every speed
result records the CPU (model and the vector extensions XLA's code may use), the core count,
the XLA flags and the time it was measured."""

from __future__ import annotations

import os
import platform
import sys
import time


def cpu() -> dict:
    """The host CPU from /proc/cpuinfo (Linux): model name and number, and AVX-512/AMX support."""
    info: dict = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                k, _, v = line.partition(":")
                k, v = k.strip(), v.strip()
                if k in ("model name", "model", "cpu family", "flags") and k not in info:
                    info[k] = v
    except OSError:
        return {"model_name": platform.processor()}
    flags = set(info.get("flags", "").split())
    return {"model_name": info.get("model name"), "family": info.get("cpu family"), "model": info.get("model"),
            "avx512f": "avx512f" in flags, "amx_tile": "amx_tile" in flags}


def machine(**extra) -> dict:
    setup = sys.modules.get("slung._jaxsetup")  # the compile options of slung's own programs
    return {"time": time.strftime("%Y-%m-%d %H:%M:%S"), "cpus": os.cpu_count(), "cpu": cpu(),
            "platform": platform.platform(), "python": sys.version.split()[0],
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "slung_compiler_options": None if setup is None else setup.compiler_options(), **extra}
