"""What reads and writes run directories, against hostile and damaged input.

* the replay page runs no injected script, for hostile names, descriptions and directory names, in a
  real headless Chromium, and its Content-Security-Policy allows only the page's own inline scripts;
* ``--force`` replaces only a regular file: never a device node, a FIFO, a socket or a symbolic link;
  ``--format`` and the ``--out`` suffix must agree;
* one reader (``slung._rundir.load_run``) refuses a damaged or foreign run directory in one line that
  names the file and the column, for video, replay and export alike;
* an interrupted ``video`` leaves only a marked staging directory, which the next command cleans.
"""

import json
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import tomli_w
from click.testing import CliRunner

from slung import ConfigError
from slung.export import load_run
from slung.cli import main

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
ENV = {**os.environ, "SLUNG_QUIET": "1"}


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(r, *parts: str) -> str:
    """Exit 2 and exactly one ``error:`` line holding every one of ``parts``; no traceback."""
    assert r.exit_code == 2, (r.exit_code, r.output, r.exception)
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    for p in parts:
        assert p in lines[0], (p, lines[0])
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    return lines[0]


def listing(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.stat().st_size if p.is_file() else -1) for p in root.rglob("*")}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("hardio") / "run"
    subprocess.run([sys.executable, "-m", "slung.cli", "run", "paper-smooth", "--duration", "0.2", "--no-plots",
                    "--out", str(d)], check=True, capture_output=True, env=ENV)
    return d


def copy_run(run_dir, dest: Path) -> Path:
    dest.mkdir(parents=True)
    for f in ("trajectory.parquet", "metrics.json", "config.toml"):
        shutil.copy(run_dir / f, dest / f)
    return dest


# --------------------------------------------------------------------------- 1. the replay page

def _have_chromium():
    if not Path(CHROMIUM).exists():
        pytest.skip("no Chromium: install Debian's package (apt-get install -y chromium)")
    return pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")


@pytest.fixture(scope="module")
def browser():
    sync_api = _have_chromium()
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


# Each hostile text tries to run `window.pwned = 1` (or to set the title) in a different way.
HOSTILE = [
    "__BLOBS__<img src=x onerror=document.title='XSS';window.pwned=1>",
    "</script><script>window.pwned=1</script>",
    "</title><img src=x onerror=window.pwned=1><title>",
    "__META__ __THREE__ __TITLE__ __CSP__\"><script>window.pwned=1</script>",
    "<!--<script>window.pwned=1</script>",
    "\u2028\u2029</SCRIPT ><svg onload=window.pwned=1>",
    "&lt;img src=x onerror=window.pwned=1&gt; \" ' `${window.pwned=1}`",
]


def _page(browser, html: Path):
    errors, violations = [], []
    page = browser.new_page(viewport={"width": 1000, "height": 600})
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.add_init_script("document.addEventListener('securitypolicyviolation', "
                         "e => (window.__violations = window.__violations || []).push(e.violatedDirective))")
    page.goto(html.as_uri())
    page.wait_for_function("window.slungReplay && window.slungReplay.ready", timeout=30000)
    return page, errors, violations


def _assert_inert_and_working(browser, html: Path, name: str):
    page, errors, _ = _page(browser, html)
    try:
        page.wait_for_timeout(150)  # let any injected handler (image error, svg load) fire
        assert page.evaluate("window.pwned") is None, name
        assert page.title() == f"slung replay: {name}", (page.title(), name)
        assert page.evaluate("JSON.parse(document.getElementById('slung-meta').textContent).name") == name
        assert page.evaluate("document.querySelectorAll('img, svg, title').length") == 1  # only <title>
        assert page.evaluate("document.querySelectorAll('script:not([type])').length") == 2  # three.js + page
        # the page still works: scrubbing moves the scene
        t_end = page.evaluate("slungReplay.t1")
        page.evaluate(f"slungReplay.setTime({t_end})")
        assert page.evaluate("slungReplay.time()") == pytest.approx(t_end)
        assert page.evaluate("window.__violations || []") == []
        assert errors == [], errors
    finally:
        page.close()


def test_hostile_names_descriptions_and_directory_names_run_no_script(run_dir, browser, tmp_path):
    base = (run_dir / "config.toml").read_text()
    cases = []
    for j, evil in enumerate(HOSTILE):
        # the name itself, written by a TOML writer
        d = copy_run(run_dir, tmp_path / f"name{j}")
        (d / "config.toml").write_text(tomli_w.dumps({"name": evil, "description": evil}))
        cases.append((d, evil))
        if j >= 3:
            continue  # (each page load takes seconds: the other ways get the first three texts)
        # the reproducer: a `name = ...` line inside a multi-line description, before the real name
        d = copy_run(run_dir, tmp_path / f"desc{j}")
        text = base.replace('name = "paper-smooth"',
                            'description = """\nname = ' + json.dumps(evil) + '\n"""\nname = "paper-smooth"', 1)
        text = re.sub(r'(?m)^description = "The 3-UAV', '# description = "The 3-UAV', text, count=1)
        (d / "config.toml").write_text(text)
        cases.append((d, "paper-smooth"))
        # a directory with a hostile name and no config.toml (a file system name has no '/')
        dname = evil.replace("/", "_")
        d = tmp_path / f"dir{j}" / dname
        d.mkdir(parents=True)
        for f in ("trajectory.parquet", "metrics.json"):
            shutil.copy(run_dir / f, d / f)
        cases.append((d, dname))
    for j, (d, want) in enumerate(cases):
        out = tmp_path / f"page{j}.html"
        r = invoke("replay", d, "--out", out)
        assert r.exit_code == 0, r.output
        _assert_inert_and_working(browser, out, want)


def test_the_policy_blocks_a_handler_that_gets_in(run_dir, browser, tmp_path):
    """Even markup that reached the page some other way runs no script: the CSP allows only the
    page's own two inline scripts, by hash."""
    out = tmp_path / "p.html"
    assert invoke("replay", run_dir, "--out", out).exit_code == 0
    text = out.read_text()
    csp = re.search(r'<meta http-equiv="Content-Security-Policy" content="([^"]+)">', text).group(1)
    assert "'unsafe-inline'" not in csp.split("script-src")[1].split(";")[0] and "default-src 'none'" in csp
    page, errors, _ = _page(browser, out)
    try:
        page.evaluate("document.body.insertAdjacentHTML('beforeend', "
                      "'<img src=\"x\" onerror=\"window.pwned=1\"><div onclick=\"window.pwned=2\" id=\"evil\"></div>')")
        page.evaluate("document.getElementById('evil').click()")
        page.wait_for_timeout(200)
        assert page.evaluate("window.pwned") is None
        assert "script-src-attr" in page.evaluate("window.__violations || []") or \
            "script-src" in page.evaluate("window.__violations || []")
    finally:
        page.close()
    # a page whose own script was altered after writing does not run at all
    bad = tmp_path / "altered.html"
    bad.write_text(text.replace('"use strict";', '"use strict"; window.pwned = 3;', 1))
    page = browser.new_page()
    try:
        page.goto(bad.as_uri())
        page.wait_for_timeout(500)
        assert page.evaluate("window.pwned") is None and page.evaluate("window.slungReplay") is None
    finally:
        page.close()


def test_run_named_after_a_marker_gives_a_working_page(browser, tmp_path):
    d = tmp_path / "blobs"
    r = subprocess.run([sys.executable, "-m", "slung.cli", "run", "paper-smooth", "--duration", "0.1", "--no-plots",
                        "--set", "name=__BLOBS__", "--out", str(d)], capture_output=True, text=True, env=ENV)
    assert r.returncode == 0, r.stderr
    assert invoke("replay", d, "--out", tmp_path / "b.html").exit_code == 0
    _assert_inert_and_working(browser, tmp_path / "b.html", "__BLOBS__")


# --------------------------------------------------------------------------- 2. --force and --format

def _special_files(tmp_path: Path, suffix: str):
    """(path, kind) of a FIFO, a socket, a symbolic link to a file and, as root, a character device
    that is a copy of /dev/null, each with ``suffix``."""
    import socket as socketlib

    made = []
    fifo = tmp_path / f"fifo{suffix}"
    os.mkfifo(fifo)
    made.append((fifo, "fifo"))
    sock = tmp_path / f"s{suffix}"
    s = socketlib.socket(socketlib.AF_UNIX)
    s.bind(str(sock))
    s.close()
    made.append((sock, "socket"))
    target = tmp_path / "precious.txt"
    target.write_text("precious")
    link = tmp_path / f"link{suffix}"
    link.symlink_to(target)
    made.append((link, "symlink"))
    if os.geteuid() == 0:
        dev = tmp_path / f"null{suffix}"
        os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        made.append((dev, "device"))
    return made


def _kind(p: Path) -> str:
    m = os.lstat(p).st_mode
    return {stat.S_IFIFO: "fifo", stat.S_IFSOCK: "socket", stat.S_IFLNK: "symlink",
            stat.S_IFCHR: "device"}.get(stat.S_IFMT(m), "other")


@pytest.mark.parametrize("cmd, suffix", [(["export", "{run}", "--format", "csv"], ".csv"),
                                         (["export", "{run}", "--format", "mat"], ".mat"),
                                         (["replay", "{run}"], ".html"),
                                         (["video", "{run}", "--fps", "1"], ".mp4")])
def test_force_never_replaces_a_device_fifo_socket_or_link(run_dir, tmp_path, cmd, suffix):
    if cmd[0] == "video":
        pytest.importorskip("imageio_ffmpeg")
    args = [a.format(run=run_dir) for a in cmd]
    for path, kind in _special_files(tmp_path, suffix):
        one_error_line(invoke(*args, "--out", path, "--force"), "--out", str(path))
        assert _kind(path) == kind, (path, kind)
    assert (tmp_path / "precious.txt").read_text() == "precious"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left
    # a regular file is replaced with --force
    plain = tmp_path / f"plain{suffix}"
    plain.write_text("old")
    assert invoke(*args, "--out", plain, "--force").exit_code == 0 and plain.stat().st_size > 100


def test_force_on_dev_null_is_refused(run_dir, tmp_path):
    # the exact reproducer, run only once a private copy of the device was refused above
    if os.geteuid() == 0:
        dev = tmp_path / "null.csv"
        os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        one_error_line(invoke("export", run_dir, "--format", "csv", "--out", dev, "--force"), "--out")
        assert _kind(dev) == "device"
    r = invoke("export", run_dir, "--format", "csv", "--out", "/dev/null", "--force")
    one_error_line(r, "--out")
    assert stat.S_ISCHR(os.lstat("/dev/null").st_mode)


def test_format_and_out_suffix_must_agree(run_dir, tmp_path):
    one_error_line(invoke("export", run_dir, "--format", "mat", "--out", tmp_path / "x.csv"), "--out", "x.csv")
    one_error_line(invoke("export", run_dir, "--format", "csv", "--out", tmp_path / "x.mat"), "--out", "x.mat")
    assert list(tmp_path.iterdir()) == []
    assert invoke("export", run_dir, "--format", "mat", "--out", tmp_path / "X.MAT").exit_code == 0


def test_unwritable_out_names_the_option_not_a_temporary_path(run_dir):
    for args in (["replay", run_dir, "--out", "/proc/x.html"],
                 ["export", run_dir, "--format", "csv", "--out", "/proc/x.csv"]):
        line = one_error_line(invoke(*args), "--out")
        assert not re.search(r"/\.x\.|slung-tmp", line), line


# --------------------------------------------------------------------------- 3. the one reader

def _rewrite(d: Path, fn):
    tab = pq.read_table(d / "trajectory.parquet")
    pq.write_table(fn(tab), d / "trajectory.parquet")


def _set_column(tab, name, values):
    return tab.set_column(tab.column_names.index(name), name, pa.array(values))


def _damage(kind: str, d: Path) -> tuple:
    """Damage run directory ``d``; returns the parts the error line must name."""
    traj, metrics, config = "trajectory.parquet", "metrics.json", "config.toml"
    if kind == "config-not-utf8":
        (d / config).write_bytes(b'name = "caf\xe9"\n')
        return config, "UTF-8"
    if kind == "config-not-toml":
        (d / config).write_text('name = "unterminated\n')
        return config, "TOML"
    if kind == "config-name-not-string":
        (d / config).write_text("name = 3\n")
        return config, "name"
    if kind == "missing-column":
        _rewrite(d, lambda t: t.drop(["uav2_qw"]))
        return traj, '"uav2_qw"'
    if kind == "missing-family-member":
        _rewrite(d, lambda t: t.drop(["cable3_tension"]))
        return traj, '"cable3_tension"'
    if kind == "all-nan-rows":
        _rewrite(d, lambda t: pa.table({c: pa.array(np.full(t.num_rows, np.nan)) if c != "t" else t.column(c)
                                         for c in t.column_names}))
        return traj, '"load_x"', "finite"
    if kind == "metrics-list":
        (d / metrics).write_text("[1, 2]")
        return metrics, "a list"
    if kind == "metrics-string":
        (d / metrics).write_text('"ok"')
        return metrics, "a string"
    if kind == "metrics-not-utf8":
        (d / metrics).write_bytes(b'{"status": "\xff"}')
        return metrics, "UTF-8"
    if kind == "metrics-status-number":
        (d / metrics).write_text('{"status": 3}')
        return metrics, "status"
    if kind == "string-column":
        _rewrite(d, lambda t: _set_column(t, "load_y", [str(v) for v in t.column("load_y").to_pylist()]))
        return traj, '"load_y"', "not numbers"
    if kind == "nan-wind":
        def add(t):
            for c in ("wind_x", "wind_y", "wind_z"):
                t = t.append_column(c, pa.array(np.full(t.num_rows, np.nan)))
            return t
        _rewrite(d, add)
        return traj, '"wind_x"', "finite"
    if kind == "decreasing-t":
        _rewrite(d, lambda t: _set_column(t, "t", t.column("t").to_numpy()[::-1].copy()))
        return traj, '"t"', "increase"
    if kind == "empty-name":
        _rewrite(d, lambda t: t.append_column("", pa.array(np.zeros(t.num_rows))))
        return traj, "empty name"
    if kind == "duplicate-name":
        _rewrite(d, lambda t: t.append_column("load_x", pa.array(np.zeros(t.num_rows))))
        return traj, '"load_x"', "more than once"
    if kind == "null-values":
        _rewrite(d, lambda t: _set_column(t, "uav1_x", [None] + t.column("uav1_x").to_pylist()[1:]))
        return traj, '"uav1_x"', "missing values"
    if kind == "no-rows":
        _rewrite(d, lambda t: t.slice(0, 0))
        return traj, "no rows"
    raise AssertionError(kind)


DAMAGE = ["config-not-utf8", "config-not-toml", "config-name-not-string", "missing-column",
          "missing-family-member", "all-nan-rows", "metrics-list", "metrics-string", "metrics-not-utf8",
          "metrics-status-number", "string-column", "nan-wind", "decreasing-t", "empty-name",
          "duplicate-name", "null-values", "no-rows"]

COMMANDS = [["export", "--format", "csv", "--out", "{o}/x.csv"], ["export", "--format", "mat", "--out", "{o}/x.mat"],
            ["replay", "--out", "{o}/x.html"], ["video", "--fps", "1", "--out", "{o}/x.mp4"]]


@pytest.mark.parametrize("kind", DAMAGE)
def test_damaged_run_directory_is_refused_in_one_line_by_every_command(run_dir, tmp_path, kind):
    d = copy_run(run_dir, tmp_path / "run")
    parts = _damage(kind, d)
    out = tmp_path / "out"
    out.mkdir()
    before = listing(tmp_path)
    for cmd in COMMANDS:
        if cmd[0] == "video" and not _has_video():
            continue
        args = [cmd[0], d] + [a.format(o=out) for a in cmd[1:]]
        one_error_line(invoke(*args), "run_dir:", *parts)
        assert listing(tmp_path) == before, cmd
    with pytest.raises(ConfigError):
        load_run(d)


def _has_video():
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.parametrize("name, why", [("_x", "MATLAB variable"), ("units", "'units'"), ("columns", "'columns'"),
                                       ("a" * 80, "63 characters"), ("end", "MATLAB variable"),
                                       ("sp ace", "MATLAB variable")])
def test_mat_export_refuses_names_it_would_drop_or_overwrite(run_dir, tmp_path, name, why):
    d = copy_run(run_dir, tmp_path / "run")
    _rewrite(d, lambda t: t.append_column(name, pa.array(np.arange(t.num_rows, dtype=float))))
    one_error_line(invoke("export", d, "--format", "mat", "--out", tmp_path / "x.mat"), "run_dir:",
                   "trajectory.parquet", json.dumps(name)[:40], why)
    assert not (tmp_path / "x.mat").exists()
    # CSV keeps any name, bit for bit
    assert invoke("export", d, "--format", "csv", "--out", tmp_path / "x.csv").exit_code == 0
    import csv

    with open(tmp_path / "x.csv", newline="") as f:
        assert next(csv.reader(f))[-1] == name


def test_name_is_read_by_the_toml_parser(run_dir, tmp_path):
    d = copy_run(run_dir, tmp_path / "run")
    (d / "config.toml").write_text('description = """\nname = "inside"\n"""\nname = "outside" # c\n')
    assert load_run(d).name == "outside"
    (d / "config.toml").write_text('description = "x"\n')
    assert load_run(d).name == "run"
    (d / "config.toml").unlink()
    assert load_run(d).name == "run"


# --------------------------------------------------------------------------- 4. video

def test_video_on_decreasing_t_does_not_blame_from(run_dir, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    d = copy_run(run_dir, tmp_path / "run")
    _damage("decreasing-t", d)
    line = one_error_line(invoke("video", d, "--out", tmp_path / "v.mp4"), "run_dir:", '"t"')
    assert "--from" not in line and "--to" not in line
    from slung.video import frame_times

    with pytest.raises(ConfigError, match=r"^run_dir: .*t must be"):
        frame_times(np.array([1.0, 0.5, 0.0]))


def test_video_killed_by_sigterm_leaves_only_a_marked_staging_dir_that_the_next_video_cleans(run_dir, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "v.mp4"
    p = subprocess.Popen([sys.executable, "-m", "slung.cli", "video", str(run_dir), "--out", str(out),
                          "--fps", "240", "--speed", "0.02", "--workers", "1", "--quiet"],
                         env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        # wait until frames are being encoded into the staged file
        while time.monotonic() < deadline and p.poll() is None:
            staged = [f for f in tmp_path.rglob("*.mp4") if f != out and f.stat().st_size > 0]
            if staged:
                break
            time.sleep(0.2)
        assert p.poll() is None, f"video ended (exit {p.returncode}) before it could be interrupted"
        p.send_signal(signal.SIGTERM)
        p.wait(30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    left = [x.name for x in tmp_path.iterdir()]
    assert not out.exists()
    assert len(left) == 1 and left[0].startswith(".slung-tmp.v.mp4."), left  # hidden, fixed prefix, marked
    assert (tmp_path / left[0] / ".slung-partial").is_file()
    r = invoke("video", run_dir, "--out", out, "--fps", "5", "--workers", "1", "--quiet")
    assert r.exit_code == 0, r.output
    assert "note: removed" in r.stderr and left[0] in r.stderr
    assert [x.name for x in tmp_path.iterdir()] == ["v.mp4"]


def test_directory_name_that_is_not_utf8(run_dir, tmp_path):
    d = Path(os.fsdecode(os.fsencode(tmp_path) + b"/run\xff"))
    d.mkdir()
    for f in ("trajectory.parquet", "metrics.json"):
        shutil.copy(run_dir / f, d / f)
    assert load_run(d).name == "run\ufffd"
    for args, out in ((["replay", d], "p.html"), (["export", d, "--format", "csv"], "x.csv")):
        r = invoke(*args, "--out", tmp_path / out)
        assert r.exit_code == 0, r.output
    page = (tmp_path / "p.html").read_text(encoding="utf-8")
    assert "<title>slung replay: run\ufffd</title>" in page
