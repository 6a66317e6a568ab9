"""The browser replay in a real headless Chromium (Debian's package, driven by Playwright)."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from slung.cli import main
from _fixtures import failed_copy

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]

# Only the tests that open a page need Chromium and Playwright: they skip (and ``.ci/run``, which
# promises the browser tier, then fails); the bad-input test runs everywhere.


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay") / "run"
    subprocess.run([sys.executable, "-m", "slung.cli", "run", "paper-smooth", "--duration", "10.5", "--no-plots",
                    "--out", str(d)], check=True, capture_output=True, env={**os.environ, "SLUNG_QUIET": "1"})
    return d


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay") / "short"
    subprocess.run([sys.executable, "-m", "slung.cli", "run", "paper-smooth", "--duration", "0.5", "--no-plots",
                    "--out", str(d)], check=True, capture_output=True, env={**os.environ, "SLUNG_QUIET": "1"})
    return d


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.skip("no Chromium: install Debian's package (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def open_page(browser, html, errors):
    page = browser.new_page(viewport={"width": 1200, "height": 700})
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("requestfailed", lambda r: errors.append("request " + r.url))
    requests = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(html.as_uri())
    page.wait_for_function("window.slungReplay && window.slungReplay.ready", timeout=30000)
    return page, requests


@pytest.mark.browser
def test_scrub_to_10_s_matches_the_parquet_and_draws_the_scene(run_dir, browser, tmp_path):
    out = tmp_path / "r.html"
    r = CliRunner().invoke(main, ["replay", str(run_dir), "--out", str(out)])
    assert r.exit_code == 0, r.output
    text = out.read_text()
    assert not re.search(r"""<script[^>]+src=|<link[^>]+href=["']?https?:""", text)  # nothing to fetch
    errors = []
    page, requests = open_page(browser, out, errors)
    assert page.evaluate("slungReplay.webgl"), "WebGL is off in this Chromium"

    page.evaluate("slungReplay.setOrbit(false)")  # a still camera, so that only the time moves the picture
    before = page.locator("#scene canvas").screenshot(type="png")  # at t = 0
    # scrub with the slider itself, as a user drags it
    page.eval_on_selector("#slider", "s => { s.value = 10; s.dispatchEvent(new Event('input')); }")
    tab = pq.read_table(run_dir / "trajectory.parquet")
    t = tab.column("t").to_numpy()
    k = int(np.argmin(np.abs(t - 10.0)))
    assert abs(t[k] - 10.0) < 1e-9
    assert page.evaluate("slungReplay.index()") == k
    assert page.evaluate("slungReplay.time()") == pytest.approx(t[k], abs=1e-12)
    assert page.evaluate("slungReplay.shownTime()") == "t = 10.000 s"
    assert page.inner_text("#tlabel").startswith("10.000 /")
    # positions of the scene's objects against the Parquet row (stored as float32: 1e-6 m)
    shown = np.array(page.evaluate("slungReplay.uavPositions()"))
    want = np.array([[tab.column(f"uav{i}_{c}")[k].as_py() for c in "xyz"] for i in (1, 2, 3)])
    np.testing.assert_allclose(shown, want, atol=1e-6, rtol=0)
    q = np.array(page.evaluate("slungReplay.uavQuaternions()"))
    qw = np.array([[tab.column(f"uav{i}_q{c}")[k].as_py() for c in "wxyz"] for i in (1, 2, 3)])
    np.testing.assert_allclose(np.abs(np.sum(q * qw, 1)), 1.0, atol=1e-6)  # same rotation
    load = np.array(page.evaluate("slungReplay.loadPosition()"))
    np.testing.assert_allclose(load, [tab.column(f"load_{c}")[k].as_py() for c in "xyz"], atol=1e-6)
    np.testing.assert_allclose(page.evaluate("slungReplay.tensions()"),
                               [tab.column(f"cable{i}_tension")[k].as_py() for i in (1, 2, 3)], rtol=1e-6)

    # the scene is drawn: the 3-D canvas is not one flat colour, and it changed after scrubbing
    png = page.locator("#scene canvas").screenshot(type="png")
    import io

    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    assert img.shape[0] > 300 and img.shape[1] > 600
    background = np.array([0xF4, 0xF6, 0xF8])
    drawn = np.any(np.abs(img - background) > 30, axis=2).mean()
    assert 0.002 < drawn < 0.9, drawn  # team, cables, load, trail and grid, on a clear background
    assert png != before
    assert errors == [] and all(u.startswith(("file:", "data:", "blob:")) for u in requests), (errors, requests)


@pytest.mark.browser
def test_play_pause_speed_and_responsiveness(run_dir, short_run, browser, tmp_path):
    """Playing at 4x advances the time, never faster than 4x the wall time between the clicks (the
    page advances by at most 0.1 s of wall time per frame, so a loaded machine gives less, never
    more); paused, it stands still. The cost of a drawn frame does not grow with the run: the
    10,501-row run costs at most 3x the 501-row one plus 5 ms. Both bounds hold under any load: the
    first is an upper bound by the page's clock, the second compares two costs taken under the same
    load."""
    import time

    out = tmp_path / "r.html"
    CliRunner().invoke(main, ["replay", str(run_dir), "--out", str(out)])
    errors = []
    page, _ = open_page(browser, out, errors)
    page.evaluate("slungReplay.setTime(2.0)")
    page.select_option("#speed", "4")
    t0 = time.perf_counter()
    page.click("#play")
    page.wait_for_timeout(700)
    page.click("#play")  # pause
    wall = time.perf_counter() - t0
    t_a = page.evaluate("slungReplay.time()")
    assert 2.0 < t_a <= min(10.5, 2.0 + 4 * wall), (t_a, wall)
    page.wait_for_timeout(300)
    assert page.evaluate("slungReplay.time()") == t_a  # paused
    long_cost = page.evaluate("slungReplay.frameCost(40)")
    small = tmp_path / "s.html"
    CliRunner().invoke(main, ["replay", str(short_run), "--out", str(small)])
    page_s, _ = open_page(browser, small, errors)
    short_cost = page_s.evaluate("slungReplay.frameCost(40)")
    assert long_cost <= 3 * short_cost + 5, (long_cost, short_cost)
    assert errors == []


@pytest.mark.browser
def test_faults_and_wind_in_the_replay(run_dir, browser, tmp_path):
    tab = pq.read_table(run_dir / "trajectory.parquet")
    t = tab.column("t").to_numpy()
    rows = len(t)
    faulty = tmp_path / "faulty"
    shutil.copytree(run_dir, faulty)
    extra = {"wind_x": np.full(rows, 2.0), "wind_y": np.ones(rows), "wind_z": np.zeros(rows),
             "cable1_attached": np.ones(rows), "cable2_attached": (t < 5.0).astype(float),
             "cable3_attached": np.ones(rows)}
    for i in (1, 2, 3):
        for j in (1, 2, 3, 4):
            extra[f"uav{i}_rotor{j}_thrust"] = np.full(rows, 0.5 * j)  # N
    for k, v in extra.items():
        tab = tab.append_column(k, pa.array(v))
    pq.write_table(tab, faulty / "trajectory.parquet")
    CliRunner().invoke(main, ["replay", str(faulty), "--out", str(tmp_path / "f.html")])
    errors = []
    page, _ = open_page(browser, tmp_path / "f.html", errors)
    page.evaluate("slungReplay.setTime(4.0)")
    assert page.evaluate("slungReplay.cableVisible()") == [True, True, True]
    page.evaluate("slungReplay.setTime(6.0)")
    assert page.evaluate("slungReplay.cableVisible()") == [True, False, True]
    assert "wind       2.24 m/s" in page.inner_text("#hud")
    colours = page.evaluate("slungReplay.rotorColors()")
    assert len(colours) == 3 and len(set(colours[0])) == 4 and colours[0] == colours[1]  # by thrust
    assert errors == []


def test_replay_bad_input_and_no_overwrite(short_run, tmp_path):
    """Needs no browser, so it runs in the fast tier."""
    run_dir = short_run
    r = CliRunner().invoke(main, ["replay", str(tmp_path / "none")])
    assert r.exit_code == 2 and r.stderr.strip() == f"error: run_dir: {tmp_path / 'none'} does not exist"
    out = tmp_path / "r.html"
    out.write_text("mine")
    r = CliRunner().invoke(main, ["replay", str(run_dir), "--out", str(out)])
    assert r.exit_code == 2 and "--out:" in r.stderr and out.read_text() == "mine"
    r = CliRunner().invoke(main, ["replay", str(run_dir), "--out", str(tmp_path / "r.txt")])
    assert r.exit_code == 2 and r.stderr.startswith("error: --out: the replay is an HTML file")


@pytest.mark.browser
def test_failed_run_shows_its_outcome_from_row_0_and_a_readable_tension_scale(short_run, browser, tmp_path):
    """At row 0 the overlay already says how the run ended; from t_fail on it says it stopped; the fault
    events are listed; the tension colours run from 0 to the flight's tensions, not to the 2.6 kN spike,
    which is clipped to the top colour, and the legend says so."""
    failed = failed_copy(short_run, tmp_path / "failed")
    r = CliRunner().invoke(main, ["replay", str(failed), "--out", str(tmp_path / "f.html")])
    assert r.exit_code == 0, r.output
    errors = []
    page, _ = open_page(browser, tmp_path / "f.html", errors)
    assert page.evaluate("slungReplay.index()") == 0
    assert page.inner_text("#outcome") == "run: event_limit at t = 0.4 s"
    assert page.evaluate("slungReplay.outcome()") == "run: event_limit at t = 0.4 s"
    assert page.get_attribute("#outcome", "class") == "failed"
    faults = page.inner_text("#faults")
    assert "release UAV 2 (0.2 s)" in faults and "release UAV 2 detected (0.25 s)" in faults
    scale = page.evaluate("slungReplay.tensionScale()")
    assert scale["lo"] == 0 and np.isfinite(scale["hi"]) and 0 < scale["hi"] < 10 < 2600 == scale["peak"]
    assert scale["clipped"] == 5
    assert float(page.inner_text("#tmax")) == pytest.approx(scale["hi"], rel=1e-2)
    assert "5 values above" in page.inner_text("#tclip") and "(peak 2600 N)" in page.inner_text("#tclip")
    page.evaluate("slungReplay.setTime(0.3)")
    colours = page.evaluate("slungReplay.cableColors()")
    assert colours[0] != colours[2], colours  # 0.7 N against 1.1 N: two colours, not one
    assert "STOPPED" not in page.inner_text("#outcome")
    page.evaluate("slungReplay.setTime(0.4)")
    assert page.evaluate("slungReplay.cableColors()")[0] == 0xFDE725  # the spike: the top colour
    text = page.inner_text("#outcome")
    assert text.startswith("run: event_limit at t = 0.4 s") and "STOPPED" in text
    assert page.get_attribute("#outcome", "class") == "stopped"
    # a run that ended well says so, and clips nothing
    CliRunner().invoke(main, ["replay", str(short_run), "--out", str(tmp_path / "ok.html")])
    ok, _ = open_page(browser, tmp_path / "ok.html", errors)
    assert ok.inner_text("#outcome") == "run: ok" and ok.inner_text("#faults") == ""
    assert ok.inner_text("#tclip") == "" and ok.evaluate("slungReplay.tensionScale()")["clipped"] == 0
    assert errors == []


@pytest.fixture(scope="module")
def plank_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay") / "plank"
    subprocess.run([sys.executable, "-m", "slung.cli", "run", "plank", "--duration", "0.2", "--no-plots",
                    "--out", str(d)], check=True, capture_output=True, env={**os.environ, "SLUNG_QUIET": "1"})
    return d


def _blob(text, name, dtype):
    import base64

    m = re.search(rf'<script id="d-{name}" type="application/octet-stream">([^<]*)</script>', text)
    return None if m is None else np.frombuffer(base64.b64decode(m.group(1)), dtype=dtype)


def _plank_ends(run_dir):
    """The attachment points x_L + R(q_L) r_i from the Parquet and config.toml, computed here."""
    import tomllib

    tab = pq.read_table(run_dir / "trajectory.parquet")
    r = np.asarray(tomllib.loads((run_dir / "config.toml").read_text())["load"]["attachments"], float)
    xl = np.stack([tab.column(f"load_{c}").to_numpy() for c in "xyz"], -1)
    q = np.stack([tab.column(f"load_q{c}").to_numpy() for c in "wxyz"], -1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, v = q[:, :1, None], q[:, None, 1:]                      # R(q) r = r + 2w (v x r) + 2 v x (v x r)
    vr = np.cross(v, r[None])
    return xl[:, None] + r[None] + 2 * w * vr + 2 * np.cross(v, vr)


def test_blob_holds_the_cable_ends_for_a_rigid_load_only(short_run, tmp_path):
    """A rigid-body run's page carries the attachment points x_L + R(q_L) r_i, row by row in float32, and
    the code that draws them; a point-mass run's page carries neither. The rigid run is the short
    point-mass run given a load turning about z at 1 rad/s and three attachment points, so the ends
    have a closed form: x_L + Rz(t) r_i."""
    from slung.export import load_run
    from slung.replay import build_html

    point = build_html(load_run(short_run))
    assert _blob(point, "ends", "<f4") is None and "ENDS" not in point and "__BODY_" not in point
    rigid = tmp_path / "rigid"
    shutil.copytree(short_run, rigid)
    tab = pq.read_table(rigid / "trajectory.parquet")
    t = tab.column("t").to_numpy()
    for name, v in zip(("load_qw", "load_qx", "load_qy", "load_qz"),
                       (np.cos(t / 2), 0 * t, 0 * t, np.sin(t / 2))):
        tab = tab.append_column(name, pa.array(v))
    pq.write_table(tab, rigid / "trajectory.parquet")
    r = np.array([[0.5, 0.0, 0.0], [0.0, 0.3, 0.0], [-0.4, -0.2, 0.1]])
    cfg = (rigid / "config.toml").read_text()
    assert "attachments" not in cfg and "\n[load]\n" in cfg
    cfg = cfg.replace("\n[load]\n", "\n[load]\nattachments = " + json.dumps(r.tolist()) + "\n", 1)
    (rigid / "config.toml").write_text(cfg)
    text = build_html(load_run(rigid))
    ends = _blob(text, "ends", "<f4").reshape(len(t), 3, 3)
    xl = np.stack([tab.column(f"load_{c}").to_numpy() for c in "xyz"], -1)
    c, s = np.cos(t)[:, None], np.sin(t)[:, None]
    want = xl[:, None] + np.stack([c * r[:, 0] - s * r[:, 1], s * r[:, 0] + c * r[:, 1], 0 * c + r[:, 2]], -1)
    np.testing.assert_allclose(ends, want, atol=1e-6, rtol=0)  # float32 of metres near 1 m
    assert "const ENDS" in text and "__BODY_" not in text


@pytest.mark.browser
def test_rigid_load_is_drawn_as_its_outline_with_the_cables_at_its_attachment_points(plank_run, browser, tmp_path):
    out = tmp_path / "plank.html"
    r = CliRunner().invoke(main, ["replay", str(plank_run), "--out", str(out)])
    assert r.exit_code == 0, r.output
    errors, console = [], []
    page = browser.new_page(viewport={"width": 1200, "height": 700})
    page.on("console", lambda m: console.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(out.as_uri())
    page.wait_for_function("window.slungReplay && window.slungReplay.ready", timeout=30000)
    assert page.evaluate("slungReplay.webgl"), "WebGL is off in this Chromium"
    want = _plank_ends(plank_run)
    t = pq.read_table(plank_run / "trajectory.parquet").column("t").to_numpy()
    for j in (0, len(t) // 2, len(t) - 1):
        page.evaluate(f"slungReplay.setTime({float(t[j])!r})")
        k = page.evaluate("slungReplay.index()")
        assert k == j
        np.testing.assert_allclose(page.evaluate("slungReplay.cableEnds()"), want[k], atol=1e-6, rtol=0)
        np.testing.assert_allclose(page.evaluate("slungReplay.bodyOutline()"), want[k], atol=1e-6, rtol=0)
    assert page.evaluate("slungReplay.bodyDrawn()") == 4
    # the outline is on the screen: hiding it changes the picture
    import io

    from PIL import Image

    page.evaluate("slungReplay.setOrbit(false)")
    page.wait_for_timeout(100)
    shot = lambda: np.asarray(Image.open(io.BytesIO(page.locator("#scene canvas").screenshot(type="png"))).convert("RGB")).astype(int)
    with_body = shot()
    page.evaluate("slungReplay.setBody(false)")
    assert page.evaluate("slungReplay.bodyDrawn()") == 0
    without = shot()
    changed = np.any(np.abs(with_body - without) > 30, axis=2).sum()
    assert changed > 200, changed  # pixels of the outline and its translucent fill
    assert errors == [] and console == [], (errors, console)
