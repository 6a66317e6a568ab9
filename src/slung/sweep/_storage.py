"""The sweep directory: a marker, one parquet file per part, kept trajectories.

Layout of DIR::

    sweep.json                      marker: the spec (base scenario resolved) and its digest
    trials/part-00000.parquet       one row per trial of part 0 (trials 0 .. part_size - 1)
    trajectories/trial-0000042.parquet   kept trajectories (keep.trajectories)
    summary.json, figures/          written when the sweep completes

Every file is written by :func:`slung._output.replace_file` (a hidden temporary name, renamed into place), so a killed sweep leaves
only whole files; a part's trajectories are in place before the part itself, so a part on disk
is complete. A directory without the marker is never written into or replaced.

The marker is also the sweep's record of its parts: after part p is in place, ``sweep.json``
gains ``parts[p] = {"trials": [first, stop], "sha256": ...}`` (the part's trial range and the
SHA-256 of its file), rewritten atomically. ``--resume`` takes a part file only when its record
is there, its range is the spec's range for that part and the file's digest matches; any other
file named ``part-NNNNN.parquet`` (truncated, empty, from another spec, copied from another part,
or written after the record was lost to a kill) is recomputed and replaced, and the command says
how many. The final table is read from exactly the recorded parts.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

from .._config import ConfigError
from .._output import replace_file, stale_temporaries, write_bytes
from ._spec import Spec

MARKER = "sweep.json"
FORMAT = 1


def _atomic_bytes(path: Path, data: bytes) -> None:
    write_bytes(path, data)


def _atomic_parquet(path: Path, df) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    replace_file(path, lambda tmp: pq.write_table(table, tmp))


def part_path(out: Path, p: int) -> Path:
    return out / "trials" / f"part-{p:05d}.parquet"


def is_sweep_dir(out: Path) -> bool:
    return (out / MARKER).is_file()


def prepare(out: Path, spec: Spec, *, resume: bool, force: bool) -> set[int]:
    """Make ``out`` ready and return the parts already done (only with ``resume``)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} exists and is not a directory")
    marker = {"slung_sweep": FORMAT, "digest": spec.digest(), "spec": spec.raw}
    if out.exists() and any(out.iterdir()):
        if not is_sweep_dir(out):
            raise ConfigError(f"--out: {out} exists and is not a sweep directory (no {MARKER}); "
                              "it is never replaced")
        try:
            old = json.loads((out / MARKER).read_text())
        except (OSError, ValueError):
            old = {}
        if resume:
            if old.get("digest") != marker["digest"]:
                raise ConfigError(f"--resume: {out} holds a sweep of another spec (use another --out, or --force)")
            for stale in stale_temporaries(out / "trials") + stale_temporaries(out / "trajectories"):
                stale.unlink(missing_ok=True)  # half-written by a killed sweep
            records = old.get("parts") if isinstance(old.get("parts"), dict) else {}
            done, redo = set(), []
            for p in range(spec.n_parts):
                f = part_path(out, p)
                if not f.is_file():
                    continue
                if _part_ok(f, records.get(str(p)), spec.part_range(p)):
                    done.add(p)
                else:
                    redo.append(p)
            marker["parts"] = {str(p): records[str(p)] for p in sorted(done)}
            _atomic_bytes(out / MARKER, _marker_bytes(marker))
            if redo:
                import click

                click.echo(f"note: --resume: {len(redo)} part file(s) do not match the sweep's record (part "
                           f"{redo[0]}{' and more' if len(redo) > 1 else ''}: damaged, copied or from another "
                           "spec); they are recomputed", err=True)
            return done
        if not force:
            raise ConfigError(f"--out: {out} holds a sweep already (use --resume to continue it, "
                              "--force to replace it)")
        for name in ("trials", "trajectories", "figures"):
            shutil.rmtree(out / name, ignore_errors=True)
        for name in ("summary.json", MARKER):
            (out / name).unlink(missing_ok=True)
    (out / "trials").mkdir(parents=True, exist_ok=True)
    marker["parts"] = {}
    _atomic_bytes(out / MARKER, _marker_bytes(marker))
    return set()


def _marker_bytes(marker: dict) -> bytes:
    return (json.dumps(marker, indent=1, default=str) + "\n").encode()


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _part_ok(path: Path, record, trials: range) -> bool:
    """Part file ``path`` is the one the record names: same trial range, same digest."""
    if not isinstance(record, dict) or record.get("trials") != [trials.start, trials.stop]:
        return False
    try:
        return record.get("sha256") == _sha256(path)
    except OSError:
        return False


def write_part(out: Path, p: int, df, trajectories: dict, spec: Spec | None = None) -> None:
    """Write part ``p`` (its trajectories first), each file atomically, then record its trial range
    and digest in the marker (with ``spec``)."""
    if trajectories:
        (out / "trajectories").mkdir(exist_ok=True)
        for k, traj in trajectories.items():
            _atomic_parquet(out / "trajectories" / f"trial-{k:07d}.parquet", traj)
    path = part_path(out, p)
    _atomic_parquet(path, df)
    if spec is not None:
        marker = json.loads((out / MARKER).read_text())
        r = spec.part_range(p)
        marker.setdefault("parts", {})[str(p)] = {"trials": [r.start, r.stop], "sha256": _sha256(path)}
        _atomic_bytes(out / MARKER, _marker_bytes(marker))


def read_trials(out: Path, spec: Spec | None = None):
    """The trial table of a sweep directory, sorted by trial: with ``spec``, exactly its parts
    0 .. n_parts - 1 (a file under another name is not read); without, every part file."""
    import pandas as pd
    import pyarrow.parquet as pq

    if spec is not None:
        files = [part_path(Path(out), p) for p in range(spec.n_parts)]
        files = [f for f in files if f.is_file()]
    else:
        files = sorted((Path(out) / "trials").glob("part-*.parquet"))
    if not files:
        return pd.DataFrame()
    frames = [pq.read_table(f).to_pandas() for f in files]
    return concat(frames)


def concat(frames):
    import pandas as pd

    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame()
    df = pd.concat(frames, ignore_index=True, sort=False) if len(frames) > 1 else frames[0]
    return df.sort_values("trial", kind="stable").reset_index(drop=True)


def write_json(path: Path, data: dict) -> None:
    _atomic_bytes(path, (json.dumps(data, indent=2, default=str) + "\n").encode())
