"""Test session set-up, and the tiers.

The tiers (markers registered in ``pyproject.toml``):

- fast (no marker): what plain ``pytest`` runs;
- ``slow``: long simulations, sweeps over processes, tuning, many compilations;
- ``browser``: the replay page in real headless Chromium;
- ``docs``: the documentation site (``mkdocs build --strict`` and the runnable blocks).

``pytest`` runs the fast tier only (``-m "not slow and not browser and not docs"`` in the
configuration); ``pytest -m "slow or browser or docs"`` runs the rest, ``pytest -m ""`` all.
``.ci/run`` runs every tier and sets ``SLUNG_TEST_NO_SKIP=1``: then a skipped test fails the run
(a missing Chromium, ffmpeg or mkdocs cannot make it green), except a skip whose reason starts
with ``HOST_SKIP`` (a property of the machine, not of the install, such as an XLA build without
YNNPACK fusions).

The tests run with slung's default XLA options, as users get them (``SLUNG_XLA_DEFAULTS`` is left
as the caller set it).
"""

import os

import pytest

HOST_SKIP = "not on this host:"

os.environ.setdefault("MPLBACKEND", "Agg")
# slung's compilation cache goes to a directory of this test session, never the user's own; the
# processes the tests start share it
if not os.environ.get("SLUNG_TEST_CACHE_HOME"):
    import atexit
    import shutil
    import tempfile

    os.environ["SLUNG_TEST_CACHE_HOME"] = tempfile.mkdtemp(prefix="slung-test-cache-")
    atexit.register(shutil.rmtree, os.environ["SLUNG_TEST_CACHE_HOME"], True)
os.environ["XDG_CACHE_HOME"] = os.environ["SLUNG_TEST_CACHE_HOME"]

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


def _no_skip():
    return os.environ.get("SLUNG_TEST_NO_SKIP", "").strip().lower() in ("1", "true", "yes", "on")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """With SLUNG_TEST_NO_SKIP=1, a skipped test is reported as failed (with its reason)."""
    outcome = yield
    rep = outcome.get_result()
    if _no_skip() and rep.skipped and not hasattr(rep, "wasxfail"):
        reason = str(rep.longrepr[2]) if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
        if HOST_SKIP not in reason:
            rep.outcome = "failed"
            rep.longrepr = f"skipped, but SLUNG_TEST_NO_SKIP=1 promises every tier: {reason}"


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    """With SLUNG_TEST_NO_SKIP=1, a module skipped at import (importorskip) fails the collection."""
    outcome = yield
    rep = outcome.get_result()
    if _no_skip() and rep.skipped:
        reason = str(rep.longrepr[2]) if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
        if HOST_SKIP not in reason:
            rep.outcome = "failed"
            rep.longrepr = f"{collector.nodeid} skipped, but SLUNG_TEST_NO_SKIP=1 promises every tier: {reason}"


DOCS_MODULES = ("test_docs.py",)  # the documentation site: mkdocs and the pages' runnable blocks


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Tier markers for whole modules (before ``-m`` deselects)."""
    for item in items:
        if item.path.name in DOCS_MODULES:
            item.add_marker(pytest.mark.docs)
