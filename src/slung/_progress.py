"""Progress bars for long work: one library (tqdm) for every command.

A bar shows the rate and the time left. It is silent when ``quiet`` is set, when the stream is not a
terminal (CI logs and pipes stay clean), or when ``SLUNG_QUIET`` is set in the environment.

Work that takes time before its first unit (building and compiling a program) runs inside
``bar.phase("compiling")``: the bar then reads ``compiling: 00:07`` with the seconds ticking, so
that it never sits at 0 % without saying why; when the phase ends, the bar starts counting its
units from 0, and its rate and time left count from there.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading

#: Seconds between redraws of a phase's elapsed time.
PHASE_REFRESH_S = 0.5


class _Silent:
    """The bar's interface, doing nothing."""

    n = 0

    def update(self, k=1):
        self.n += k

    def set_postfix_str(self, *_a, **_k):
        pass

    @contextlib.contextmanager
    def phase(self, desc: str):
        yield self

    def close(self):
        pass


def enabled(quiet: bool = False, file=None) -> bool:
    """Whether a bar would be drawn: not quiet, ``SLUNG_QUIET`` unset, and the stream a terminal."""
    f = sys.stderr if file is None else file
    return not quiet and not os.environ.get("SLUNG_QUIET") and hasattr(f, "isatty") and f.isatty()


@contextlib.contextmanager
def _phase(bar, desc: str, interval: float = PHASE_REFRESH_S):
    """Show ``desc`` and the time it has taken (redrawn every ``interval`` s) instead of the bar."""
    old_desc, old_format = bar.desc, bar.bar_format
    bar.set_description_str(desc, refresh=False)
    bar.bar_format = "{desc}: {elapsed}"
    bar.reset()  # the phase's own clock (reset redraws)
    stop = threading.Event()

    def tick():
        while not stop.wait(interval):
            bar.refresh()

    th = threading.Thread(target=tick, name="slung-progress-phase", daemon=True)
    th.start()
    try:
        yield bar
    finally:
        stop.set()
        th.join()
        bar.bar_format = old_format
        bar.set_description_str(old_desc, refresh=False)
        bar.reset()  # units, rate and time left count from the end of the phase


@contextlib.contextmanager
def progress(total: float, desc: str, unit: str = "it", quiet: bool = False, file=None):
    """A progress bar over ``total`` units; ``bar.update(k)`` advances it by k.

    Yields an object with ``update(k)``, ``set_postfix_str(s)``, ``n`` (units done so far) and
    ``phase(desc)``, a context manager for work before the first unit (see the module docstring).
    """
    if not enabled(quiet, file):
        yield _Silent()
        return
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr if file is None else file,
               dynamic_ncols=True, leave=False)
    bar.phase = lambda d, interval=PHASE_REFRESH_S: _phase(bar, d, interval)
    try:
        yield bar
    finally:
        bar.close()
