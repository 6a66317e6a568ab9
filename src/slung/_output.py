"""Safe output: stage into a temporary place, then commit atomically and exclusively.

Every command that writes results (``run``, ``certify --json``, ``tune --out``, and later
ones) goes through :func:`prepare`, then :meth:`Staged.commit` or :meth:`Staged.abort`:

1. :func:`prepare` resolves the target once (``os.path.abspath``), checks everything that can
   be checked before any work (not a symbolic link, not a directory that holds the current
   directory, the parent creatable and writable, enough free space, an existing output only
   with ``force``) and makes a staging directory beside the target, named
   ``.slung-tmp.<target name>.<random>`` and holding a ``.slung-partial`` marker (pid, host,
   start time). Staged files are never mistaken for output: they are hidden, carry the
   fixed prefix and the marker.
2. The command writes into :attr:`Staged.path`.
3. :meth:`Staged.commit` puts the result in place with a rename into a path that must not
   exist (for a directory: rename(2) onto a missing or empty directory, which fails on a
   non-empty one; for files: link(2), which fails on any existing file). Without ``force``,
   a target that appeared during the work makes the commit fail: the result is kept under
   ``<target>.kept-<UTC time>`` and the error says where. With ``force`` the old output is
   renamed aside first (``.slung-old.<target name>.<random>``), the new one renamed in, and
   only then the old one deleted. Every delete is confined to the target itself and to the
   hidden staging and aside paths made for it.
4. A run killed in between leaves only those hidden paths. The next :func:`prepare` for the
   same target removes staging directories whose process is gone, restores an aside copy when
   the target is missing (an interrupted replace) and deletes it otherwise, and reports each
   of these as a note.

Only a directory that slung wrote (it holds a ``.slung-output`` marker, or, from versions
before the marker, ``config.toml`` and ``metrics.json``) or an empty one is ever replaced,
even with ``force``: ``--out ~ --force`` is refused, not obeyed. Likewise only a regular file
is ever replaced by a file output (``kind="files"``): never a symbolic link (or what it points
to), a device node (``--out /dev/null --force``), a FIFO or a socket; this is checked in
:func:`prepare` and again just before the commit.

Errors are :class:`slung.ConfigError` with a one-line message naming ``field`` (``--out``,
``--json``, ...).

Files that slung rewrites in place inside a directory it owns (a sweep's parts and marker, its
figures, a kept program) go through :func:`replace_file`, the one writer for a single file: it is
filled under a hidden temporary name beside it (``.slung-tmp.<name>.<pid>.<random>``) and renamed
onto it, so a reader sees the old file or the new one, never half of one, and a killed writer
leaves only a hidden temporary that :func:`stale_temporaries` finds.
"""

from __future__ import annotations

import datetime as _dt
import errno
import json
import os
import secrets
import shutil
import socket
import stat
from pathlib import Path

from ._config import ConfigError

TMP_PREFIX = ".slung-tmp."
OLD_PREFIX = ".slung-old."
PARTIAL_MARKER = ".slung-partial"
OUTPUT_MARKER = ".slung-output"
_CONFLICT = {errno.EEXIST, errno.ENOTEMPTY, errno.ENOTDIR, errno.EISDIR}


def replace_file(path: str | os.PathLike, write) -> Path:
    """Write one file whole: ``write(tmp)`` fills a hidden temporary file beside ``path``, which is
    then renamed onto ``path`` (``os.replace``, atomic on POSIX). If ``write`` raises, the temporary
    is removed, the old file (if any) is left as it was, and the error propagates. Returns ``path``."""
    path = Path(path)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}.{os.getpid()}.{secrets.token_hex(3)}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        raise
    return path


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """:func:`replace_file` with ``data`` as the content."""
    return replace_file(path, lambda tmp: tmp.write_bytes(data))


def stale_temporaries(directory: str | os.PathLike) -> list[Path]:
    """The temporaries that :func:`replace_file` left in ``directory`` when its writer was killed."""
    d = Path(directory)
    return sorted(p for p in d.glob(f"{TMP_PREFIX}*") if p.is_file()) if d.is_dir() else []


def _why(err: OSError) -> str:
    return err.strerror or str(err)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def is_slung_output(path: Path) -> bool:
    """True for a directory slung wrote: it has the marker, or config.toml and metrics.json."""
    p = Path(path)
    return p.is_dir() and not p.is_symlink() and (
        (p / OUTPUT_MARKER).is_file() or ((p / "config.toml").is_file() and (p / "metrics.json").is_file())
    )


def _regular(path: Path) -> bool:
    """True for a regular file itself (not a link to one, a device, a FIFO or a socket)."""
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _contains(outer: Path, inner: Path) -> bool:
    try:
        inner.relative_to(outer)
        return True
    except ValueError:
        return False


class Staged:
    """A staging place for one output; see the module notes.

    Attributes
    ----------
    path : Path
        Where the command writes (a directory; for ``kind="files"`` the files go inside it
        under their final names).
    target : Path
        The absolute output path (a directory, or for ``kind="files"`` the first file).
    notes : list of str
        Leftovers of interrupted runs that :func:`prepare` cleaned up or left alone.
    """

    def __init__(self, target: Path, kind: str, names: tuple[str, ...], force: bool, field: str,
                 path: Path, created: list[Path], notes: list[str]):
        self.target, self.kind, self.names, self.force, self.field = target, kind, names, force, field
        self.path, self._created, self.notes = path, created, notes
        self.done = False

    def abort(self) -> None:
        """Remove the staging directory (and parent directories :func:`prepare` created)."""
        if self.done:
            return
        self.done = True
        shutil.rmtree(self.path, ignore_errors=True)
        for d in reversed(self._created):
            try:
                d.rmdir()
            except OSError:
                break

    def commit(self, command: str = "") -> Path:
        """Move the staged result into place (see the module notes); returns the target.

        Raises
        ------
        ConfigError
            The target appeared during the work (without ``force``), or the rename failed; the
            message says where the result was kept.
        """
        if self.done:
            raise RuntimeError("output already committed or aborted")
        try:
            (self.path / PARTIAL_MARKER).unlink(missing_ok=True)
            if self.kind == "dir":
                from importlib.metadata import version

                try:
                    ver = version("slung")
                except Exception:  # pragma: no cover - not installed as a distribution
                    ver = "unknown"
                (self.path / OUTPUT_MARKER).write_text(json.dumps(
                    {"written_by": "slung", "version": ver, "command": command, "time": _now()}) + "\n")
                self._commit_dir()
            else:
                self._commit_files()
        except OSError as err:
            kept = self._keep()
            raise ConfigError(f"{self.field}: could not put the output in place at {self.target} ({_why(err)}); "
                              f"the result is kept in {kept}") from None
        self.done = True
        return self.target

    def _keep(self) -> Path:
        """Rename the staged result to a visible, named place beside the target."""
        stamp = _now()
        for k in range(100):
            kept = self.target.parent / f"{self.target.name}.kept-{stamp}{'' if k == 0 else f'-{k}'}"
            try:
                os.rename(self.path, kept)  # a directory onto a missing path
                self.done = True
                return kept
            except OSError as err:
                if err.errno not in _CONFLICT:
                    break
        self.done = True
        return self.path

    def _refuse(self, problem: str):
        kept = self._keep()
        raise ConfigError(f"{self.field}: {problem}; the result is kept in {kept}")

    def _conflict(self, what: Path):
        self._refuse(f"{what} appeared while this command ran and was left as it is (use --force to replace it)")

    def _aside(self, p: Path) -> Path:
        aside = p.parent / f"{OLD_PREFIX}{p.name}.{secrets.token_hex(4)}"
        os.rename(p, aside)
        return aside

    def _commit_dir(self) -> None:
        out = self.target
        aside = None
        if self.force and os.path.lexists(out):
            if out.is_symlink() or not out.is_dir():
                self._refuse(f"{out} is not a directory and was left as it is")
            if any(out.iterdir()) and not is_slung_output(out):
                self._refuse(f"{out} is not a slung output directory and was left as it is")
            aside = self._aside(out)
        try:
            os.rename(self.path, out)  # fails on a non-empty directory, a file or a link
        except OSError as err:
            if err.errno not in _CONFLICT:
                raise
            if aside is not None:  # someone else's output took the place: keep the old one visible too
                old = out.parent / f"{out.name}.replaced-{_now()}"
                os.rename(aside, old)
                self._refuse(f"{out} appeared while this command ran; the previous output is in {old}")
            self._conflict(out)
        if aside is not None:
            shutil.rmtree(aside, ignore_errors=True)

    def _commit_files(self) -> None:
        linked: list[Path] = []
        asides: list[tuple[Path, Path]] = []
        for name in self.names:
            dst = self.target.parent / name
            if dst.is_dir() and not dst.is_symlink():
                self._refuse(f"{dst} is a directory and was left as it is")
            if self.force and os.path.lexists(dst) and not _regular(dst):
                self._refuse(f"{dst} is not a regular file and was left as it is")
        try:
            for name in self.names:
                dst = self.target.parent / name
                if self.force and os.path.lexists(dst):
                    asides.append((self._aside(dst), dst))
                src = self.path / name
                if not src.exists():
                    continue
                try:
                    os.link(src, dst)  # exclusive: fails if dst exists
                except FileExistsError:
                    raise _Conflict(dst) from None
                except OSError as err:
                    if err.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
                        raise
                    if os.path.lexists(dst):  # no hard links here: check, then rename
                        raise _Conflict(dst) from None
                    os.rename(src, dst)
                linked.append(dst)
        except (_Conflict, OSError) as exc:  # all or nothing: take ours out, put the old files back
            for dst in linked:
                dst.unlink(missing_ok=True)
            for aside, dst in asides:
                if not os.path.lexists(dst):
                    os.rename(aside, dst)
            if isinstance(exc, _Conflict):
                self._conflict(exc.path)
            raise
        shutil.rmtree(self.path, ignore_errors=True)
        for aside, _ in asides:
            aside.unlink(missing_ok=True)


class _Conflict(Exception):
    def __init__(self, path: Path):
        self.path = path


def _tidy(target: Path, notes: list[str]) -> None:
    """Deal with what interrupted runs left for ``target`` (see the module notes)."""
    parent = target.parent
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    host = socket.gethostname()
    names = {target.name}
    for e in entries:
        n = e.name
        for prefix in (TMP_PREFIX, OLD_PREFIX):
            if n.startswith(prefix) and n[len(prefix):].rsplit(".", 1)[0] in names:
                break
        else:
            continue
        if n.startswith(TMP_PREFIX):
            marker = e / PARTIAL_MARKER
            try:
                info = json.loads(marker.read_text())
                pid, owner = int(info["pid"]), str(info["host"])
            except (OSError, ValueError, KeyError, TypeError):
                notes.append(f"left {e} alone: it has the staging prefix but no readable {PARTIAL_MARKER} marker")
                continue
            if owner == host and not _pid_alive(pid):
                shutil.rmtree(e, ignore_errors=True)
                notes.append(f"removed {e}, left unfinished by an interrupted run (pid {pid})")
        else:
            dst = parent / n[len(OLD_PREFIX):].rsplit(".", 1)[0]
            if not os.path.lexists(dst):
                os.rename(e, dst)
                notes.append(f"restored {dst} from {e.name}: a replacement of it was interrupted")
            else:
                if e.is_dir() and not e.is_symlink():
                    shutil.rmtree(e, ignore_errors=True)
                else:
                    e.unlink(missing_ok=True)
                notes.append(f"removed {e}, the old copy of {dst} that an interrupted replacement left")


def prepare(target: str | os.PathLike, *, force: bool = False, field: str = "--out", kind: str = "dir",
            names: tuple[str, ...] | None = None, need_bytes: int = 0) -> Staged:
    """Check an output location and make its staging directory (see the module notes).

    Parameters
    ----------
    target : path
        The output directory (``kind="dir"``) or the first output file (``kind="files"``).
    force : bool
        Replace an existing output (only one slung wrote, or an empty directory).
    field : str
        The option named in error messages, e.g. ``"--out"`` or ``"--json"``.
    kind : {"dir", "files"}
        One output directory, or a set of files in one directory.
    names : tuple of str, optional
        For ``kind="files"``: the file names written beside each other (default the target's).
    need_bytes : int
        The expected output size, B; refused when the file system has less free space.

    Returns
    -------
    Staged

    Raises
    ------
    ConfigError
        One line naming ``field``: a symbolic link, a file where a directory is expected (or the
        reverse), an existing output without ``force``, a directory that is not slung output, a
        location that holds the current directory, a parent that cannot be created or written,
        too little free space.
    """
    if kind not in ("dir", "files"):
        raise ValueError(f"kind: must be 'dir' or 'files' (got {kind!r})")
    raw = os.fspath(target)
    if not raw or "\0" in raw:
        raise ConfigError(f"{field}: not a usable path ({raw!r})")
    out = Path(os.path.abspath(raw))
    if out.parent == out:
        raise ConfigError(f"{field}: {out} is the root of the file system")
    names = tuple(names) if names else (out.name,)
    if kind == "files" and names[0] != out.name:
        names = (out.name,) + tuple(n for n in names if n != out.name)
    targets = [out] if kind == "dir" else [out.parent / n for n in names]
    cwd = Path(os.path.abspath(os.getcwd()))
    for t in targets:
        if t.is_symlink():
            raise ConfigError(f"{field}: {t} is a symbolic link; give the path it points to, or another one")
        if _contains(t, cwd) or _contains(Path(os.path.realpath(t)), Path(os.path.realpath(cwd))):
            raise ConfigError(f"{field}: {t} holds the current directory; it is never replaced")
        if kind == "dir":
            if os.path.lexists(t) and not t.is_dir():
                raise ConfigError(f"{field}: {t} exists and is not a directory")
            if t.is_dir():
                try:
                    empty = not any(t.iterdir())
                except OSError as err:
                    raise ConfigError(f"{field}: cannot read {t} ({_why(err)})") from None
                if not empty and not force:
                    raise ConfigError(f"{field}: {t} already exists and is not empty (use --force to replace it)")
                if not empty and not is_slung_output(t):
                    raise ConfigError(f"{field}: {t} is not a slung output directory (no {OUTPUT_MARKER}); "
                                      f"it is never replaced, remove it yourself or choose another path")
        else:
            if t.is_dir():
                raise ConfigError(f"{field}: {t} is a directory, not a file")
            if os.path.lexists(t) and not force:
                raise ConfigError(f"{field}: {t} already exists (use --force to replace it)")
            if os.path.lexists(t) and not _regular(t):
                raise ConfigError(f"{field}: {t} exists and is not a regular file (a device, FIFO or "
                                  f"socket is never replaced, even with --force)")
    # the parent: create what is missing (remembered, so that abort removes it again)
    created: list[Path] = []
    missing = []
    p = out.parent
    while not os.path.lexists(p):
        missing.append(p)
        p = p.parent
    if not p.is_dir():
        raise ConfigError(f"{field}: {p} is not a directory, so {out} cannot be made")
    for d in reversed(missing):
        try:
            d.mkdir()
        except OSError as err:
            _undo(created)
            raise ConfigError(f"{field}: cannot create {d} ({_why(err)})") from None
        created.append(d)
    notes: list[str] = []
    _tidy(out, notes)
    if kind == "files":
        for n in names[1:]:
            _tidy(out.parent / n, notes)
    try:
        tmp = out.parent / f"{TMP_PREFIX}{out.name}.{secrets.token_hex(4)}"
        tmp.mkdir()
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o777 & ~umask)
        (tmp / PARTIAL_MARKER).write_text(json.dumps(
            {"pid": os.getpid(), "host": socket.gethostname(), "target": str(out), "started": _now()}) + "\n")
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        _undo(created)
        raise ConfigError(f"{field}: cannot write in {out.parent} ({_why(err)})") from None
    if need_bytes > 0:
        try:
            free = shutil.disk_usage(out.parent).free
        except OSError:
            free = None
        if free is not None and free < need_bytes:
            shutil.rmtree(tmp, ignore_errors=True)
            _undo(created)
            raise ConfigError(f"{field}: the output needs about {need_bytes / 1e6:.4g} MB but only "
                              f"{free / 1e6:.4g} MB is free at {out.parent}")
    return Staged(out, kind, names, force, field, tmp, created, notes)


def _undo(created: list[Path]) -> None:
    for d in reversed(created):
        try:
            d.rmdir()
        except OSError:
            break
