"""A seeded fuzzer over malformed run directories, for ``export`` (CSV and MAT), ``replay`` and ``video``.

It is the run-directory counterpart of the config fuzzer in ``test_safety.py``, with that fuzzer's
contract: every outcome is exit 0 with complete output, or exit 2 with one ``error:`` line and
nothing written. (Its third outcome, exit 3 with finite rows, belongs to a run that fails
numerically; these commands do not simulate, so for them it must never occur, and a run directory
whose ``metrics.json`` says ``diverged`` is read like any other.)
"""

import base64
import hashlib
import json
import os
import random
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from slung.cli import main

ENV = {**os.environ, "SLUNG_QUIET": "1"}
NAMES = ["", "_x", "units", "columns", "a" * 80, "__BLOBS__", "</script><script>alert(1)</script>", "uav9_x",
         "cable7_tension", "wind_x", "load_ref_y", "uav2_rotor1_thrust", "t", "end", "é", "\u2028"]
VALUES = [np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0, 1e-320]


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzzrun") / "run"
    subprocess.run([sys.executable, "-m", "slung.cli", "run", "paper-smooth", "--duration", "0.1", "--no-plots",
                    "--out", str(d)], check=True, capture_output=True, env=ENV)
    return d


def _table_mutation(rng: random.Random, tab: pa.Table):
    cols = tab.column_names
    if tab.num_rows == 0:
        return "rows 0", tab
    c = rng.choice(cols)
    i = cols.index(c)
    kind = rng.choice(["drop", "string", "int", "bool", "value", "values", "null", "t-order", "rename", "add",
                       "rows", "scale"])
    if kind == "drop":
        return f"drop {c}", tab.drop([c])
    if kind == "string":
        return f"string {c}", tab.set_column(i, c, pa.array([repr(v) for v in tab.column(c).to_pylist()]))
    if kind == "int":
        return f"int {c}", tab.set_column(i, c, pa.array(np.round(tab.column(c).to_numpy()).astype(np.int64)))
    if kind == "bool":
        return f"bool {c}", tab.set_column(i, c, pa.array(tab.column(c).to_numpy() > 0))
    if kind in ("value", "values"):
        a = tab.column(c).to_numpy().astype(float).copy()
        v = rng.choice(VALUES)
        if kind == "value":
            a[rng.randrange(len(a))] = v
        else:
            a[:] = v
        return f"{kind} {c}={v}", tab.set_column(i, c, pa.array(a))
    if kind == "null":
        vals = tab.column(c).to_pylist()
        vals[rng.randrange(len(vals))] = None
        return f"null {c}", tab.set_column(i, c, pa.array(vals, pa.float64()))
    if kind == "t-order":
        t = tab.column("t").to_numpy().copy()
        how = rng.choice(["reverse", "repeat", "shuffle"])
        if how == "reverse":
            t = t[::-1].copy()
        elif how == "repeat":
            t[len(t) // 2] = t[len(t) // 2 - 1]
        else:
            rng.shuffle(t)
        return f"t {how}", tab.set_column(cols.index("t"), "t", pa.array(t))
    if kind == "rename":
        new = rng.choice(NAMES)
        return f"rename {c}->{new!r}", tab.rename_columns([new if j == i else x for j, x in enumerate(cols)])
    if kind == "add":
        new = rng.choice(NAMES)
        return f"add {new!r}", tab.append_column(new, pa.array(np.linspace(0.0, 1.0, tab.num_rows)))
    if kind == "rows":
        k = rng.choice([0, 1, 2])
        return f"rows {k}", tab.slice(0, k)
    f = rng.choice([1e-300, -1.0, 1e6, 1e30])
    return f"scale {c}*{f}", tab.set_column(i, c, pa.array(tab.column(c).to_numpy() * f))


def _file_mutation(rng: random.Random, d: Path) -> str:
    kind = rng.choice(["metrics", "metrics", "config", "config", "bytes"])
    if kind == "metrics":
        text = rng.choice(['[1, 2]', '"ok"', '3', 'null', '{"status": 3}', '{"status": "diverged", "t_fail": 0.05}',
                           '{', b'{"status": "\xff"}', "[" * 100000, "DELETE", '{"status": "</script>"}'])
        target = d / "metrics.json"
    elif kind == "config":
        text = rng.choice(['name = 3', 'name = ""', 'name = "ok"', 'name = "unterminated', b'name = "\xe9"',
                           'description = """\nname = "__BLOBS__<img src=x onerror=alert(1)>"\n"""',
                           "a = " + "[" * 5000 + "]" * 5000, "DELETE", 'name = "$\\\\frac{a}{$"'])
        target = d / "config.toml"
    else:
        raw = bytearray((d / "trajectory.parquet").read_bytes())
        how = rng.choice(["truncate", "flip", "empty"])
        if how == "truncate":
            raw = raw[: rng.randrange(len(raw))]
        elif how == "flip":
            for _ in range(8):
                raw[rng.randrange(len(raw))] ^= 0xFF
        else:
            raw = bytearray()
        (d / "trajectory.parquet").write_bytes(bytes(raw))
        return f"parquet {how}"
    if text == "DELETE":
        target.unlink()
        return f"delete {target.name}"
    target.write_bytes(text if isinstance(text, bytes) else text.encode())
    return f"{target.name} = {text[:40]!r}"


def _check_output(cmd: str, out: Path, d: Path, what: str):
    assert out.is_file() and out.stat().st_size > 0, what
    tab = pq.read_table(d / "trajectory.parquet")
    if cmd == "csv":
        import csv

        with open(out, newline="") as f:
            rows = list(csv.reader(f))
        assert rows[0] == tab.column_names and len(rows) == tab.num_rows + 1, what
    elif cmd == "mat":
        import scipy.io

        m = scipy.io.loadmat(out, simplify_cells=True)
        assert [str(x) for x in np.atleast_1d(m["columns"])] == tab.column_names, what
        for c in tab.column_names:
            np.testing.assert_array_equal(np.ravel(m[c]), tab.column(c).to_numpy().astype(float), err_msg=what)
    elif cmd == "replay":
        page = out.read_text(encoding="utf-8")
        meta = re.search(r'<script id="slung-meta" type="application/json">(.*?)</script>', page, re.S).group(1)
        json.loads(meta)  # parses (no NaN, no raw markup)
        assert "<" not in meta and ">" not in meta, what
        csp = re.search(r'http-equiv="Content-Security-Policy" content="([^"]+)"', page).group(1)
        for code in re.findall(r"<script>(.*?)</script>", page, re.S):
            h = base64.b64encode(hashlib.sha256(code.encode()).digest()).decode()
            assert f"'sha256-{h}'" in csp, what
        assert len(re.findall(r"<script>", page)) == 2, what  # only the page's own two scripts


def test_fuzz_malformed_run_directories_end_in_a_contract_outcome(base_run, tmp_path):
    try:
        import imageio_ffmpeg  # noqa: F401
        video = True
    except ImportError:
        video = False
    rng = random.Random(20261218)
    outcomes, pages = {}, []
    base_tab = pq.read_table(base_run / "trajectory.parquet")
    for case in range(40):
        work = tmp_path / f"c{case}"
        d = work / "run"
        shutil.copytree(base_run, d)
        tab, whats = base_tab, []
        for _ in range(rng.choice([1, 1, 2])):
            if rng.random() < 0.6:
                what, tab = _table_mutation(rng, tab)
            else:
                pq.write_table(tab, d / "trajectory.parquet")
                what = _file_mutation(rng, d)
                tab = None if what.startswith("parquet") else tab
            whats.append(what)
            if tab is None:
                break
        if tab is not None:
            pq.write_table(tab, d / "trajectory.parquet")
        what = f"case {case}: " + "; ".join(whats)
        cmds = [("csv", ["export", d, "--format", "csv"], "x.csv"), ("mat", ["export", d, "--format", "mat"], "x.mat"),
                ("replay", ["replay", d], "x.html")]
        if video and case % 4 == 0:
            cmds.append(("video", ["video", d, "--fps", "2", "--workers", "1", "--quiet"], "x.mp4"))
        for name, args, fname in cmds:
            out = work / fname
            before = sorted(p.name for p in work.iterdir())
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                r = CliRunner().invoke(main, [str(a) for a in args] + ["--out", str(out)])
            # (a ResourceWarning is garbage collection finding some earlier test's file, not this command)
            caught = [str(w.message) for w in caught
                      if not str(w.message).startswith("os.fork()") and w.category is not ResourceWarning]
            assert caught == [], (what, name, caught)
            outcomes[r.exit_code] = outcomes.get(r.exit_code, 0) + 1
            assert r.exception is None or isinstance(r.exception, SystemExit), (what, name, repr(r.exception))
            assert "Traceback" not in r.output, (what, name, r.output)
            if r.exit_code == 2:
                lines = r.output.strip().splitlines()
                assert len(lines) == 1 and lines[0].startswith("error: "), (what, name, r.output)
                assert sorted(p.name for p in work.iterdir()) == before, (what, name)
            elif r.exit_code == 0:
                _check_output(name, out, d, f"{what} ({name})")
                assert sorted(p.name for p in work.iterdir()) == sorted(before + [fname]), (what, name)
                if name == "replay" and len(pages) < 4:
                    pages.append((what, out.rename(tmp_path / f"page{len(pages)}.html")))
                else:
                    out.unlink()
            else:
                pytest.fail(f"{what} ({name}): exit {r.exit_code}: {r.output}")
    print(f"run-directory fuzzer: {sum(outcomes.values())} commands, outcomes by exit status {outcomes}")
    # the fuzzer reaches both outcomes, many times
    assert outcomes.get(2, 0) >= 40 and outcomes.get(0, 0) >= 10, outcomes
    _pages_work_in_chromium(pages)


def _pages_work_in_chromium(pages):
    """The first few replay pages the fuzzer wrote open and play in a real headless Chromium."""
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(chromium).exists():
        return
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return
    assert pages
    args = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run"]
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium, args=args)
        try:
            for what, html in pages:
                page = b.new_page()
                errors = []
                page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
                page.add_init_script("window.alert = () => { window.alerted = 1; }")
                page.goto(html.as_uri())
                page.wait_for_function("window.slungReplay && window.slungReplay.ready", timeout=30000)
                page.evaluate("slungReplay.setTime(slungReplay.t1)")
                assert page.evaluate("window.alerted") is None and errors == [], (what, errors)
                page.close()
        finally:
            b.close()
