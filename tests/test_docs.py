"""The documentation site: ``mkdocs build --strict``, the generated reference pages, the rendered API, and
every code block: one marked ``<!-- runnable -->`` runs in page order in one working folder, and every other
one says why it cannot run (``<!-- not run: REASON -->`` on the line before it)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
MARK = "<!-- runnable -->"
NOT_RUN = re.compile(r"^<!-- not run: (\S.*\S) -->$")
FENCE = re.compile(r"^```(\w+)\n(.*?)^```", re.S | re.M)

mkdocs = pytest.importorskip("mkdocs", reason="the 'docs' extra (mkdocs-material) is not installed")


def nav_pages():
    """Markdown pages in the order of mkdocs.yml's nav."""
    import yaml

    class _Loader(yaml.SafeLoader):
        pass

    _Loader.add_multi_constructor("tag:yaml.org,2002:python/", lambda *a: None)
    nav = yaml.load((ROOT / "mkdocs.yml").read_text(), Loader=_Loader)["nav"]
    out = []

    def walk(x):
        if isinstance(x, str):
            out.append(x)
        elif isinstance(x, list):
            for y in x:
                walk(y)
        elif isinstance(x, dict):
            for y in x.values():
                walk(y)

    walk(nav)
    return [p for p in out if (DOCS / p).exists()]


def runnable_blocks():
    blocks = []
    for page in nav_pages():
        text = (DOCS / page).read_text()
        for i, part in enumerate(re.split(rf"^{re.escape(MARK)}[ \t]*$", text, flags=re.M)[1:]):
            m = FENCE.match(part.lstrip("\n"))
            assert m, f"{page}: the {i + 1}. {MARK} marker is not followed by a fenced code block"
            blocks.append((f"{page}#{i + 1}", m.group(1), m.group(2)))
    return blocks


BLOCKS = runnable_blocks()


def test_every_code_block_runs_or_says_why():
    """A block without a marker would never run, so the documentation could drift from the code unseen."""
    silent = []
    for page in nav_pages():
        lines = (DOCS / page).read_text().splitlines()
        inside = False
        for i, line in enumerate(lines):
            if not line.lstrip().startswith("```"):
                continue
            if not inside:
                before = next((lines[j].strip() for j in range(i - 1, -1, -1) if lines[j].strip()), "")
                if before != MARK and not NOT_RUN.match(before):
                    silent.append(f"{page}:{i + 1}: {line.strip()}")
            inside = not inside
    assert not silent, "code blocks neither runnable nor marked with a reason:\n" + "\n".join(silent)


def test_every_test_the_docs_cite_exists():
    """A number the docs say a test pins names that test; the name must be a test that exists."""
    cited = set()
    for page in DOCS.rglob("*.md"):
        cited |= set(re.findall(r"`(test_[a-z0-9_]+)`", page.read_text()))
    defined = set()
    for path in (ROOT / "tests").glob("test_*.py"):
        defined |= set(re.findall(r"^\s*def (test_[a-z0-9_]+)\(", path.read_text(), re.M))
    assert len(cited) >= 20 and not cited - defined, sorted(cited - defined)


def test_every_page_in_the_nav_and_blocks_found():
    pages = {str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")}
    assert pages <= set(nav_pages()), pages - set(nav_pages())
    langs = {lang for _, lang, _ in BLOCKS}
    assert {"bash", "python"} <= langs and len(BLOCKS) >= 6


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("docs")


@pytest.mark.parametrize("name, lang, code", BLOCKS, ids=[b[0] for b in BLOCKS])
def test_runnable_block(name, lang, code, workdir):
    """Blocks run in nav order in one folder, so a later page uses the run an earlier one made."""
    env = {**os.environ, "SLUNG_QUIET": "1", "MPLBACKEND": "Agg",
           "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])}
    if lang == "bash":
        cmd = ["bash", "-euo", "pipefail", "-c", code]
    elif lang == "python":
        cmd = [sys.executable, "-c", code]
    else:
        pytest.fail(f"{name}: runnable blocks are bash or python, not {lang}")
    p = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, f"{name} failed:\n{code}\n--- stdout\n{p.stdout}\n--- stderr\n{p.stderr}"


def _load_hook():
    import importlib.util

    spec = importlib.util.spec_from_file_location("slung_docs_hook", DOCS / "_hooks" / "generate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_config_reference_lists_every_key_of_an_exported_scenario():
    """Independent of the generator's walk: every key that export-config writes is documented."""
    import tomllib

    import slung

    ref = _load_hook().config_reference()
    for name in ("paper-smooth", "ring"):
        data = tomllib.loads(slung.scenarios.get(name).to_toml())

        def keys(d, prefix=""):
            for k, v in d.items():
                if isinstance(v, dict):
                    yield from keys(v, f"{prefix}{k}.")
                else:
                    yield prefix + k

        missing = [k for k in keys(data) if f"| `{k}` |" not in ref]
        assert not missing, missing
    assert "| `load.mass` | float | load mass m_L, kg | `0.225` | -1: must be a positive finite number |" in ref


def test_cli_reference_lists_every_command_and_option():
    from click.testing import CliRunner

    from slung.cli import main

    ref = _load_hook().cli_reference()
    for cmd in ("run", "scenarios", "export-config", "certify", "tune", "video", "replay", "export"):
        assert f"## `slung {cmd}`" in ref, cmd
        helptext = CliRunner().invoke(main, [cmd, "--help"]).output
        for opt in re.findall(r"^\s+(--[a-z][a-z-]*)", helptext, re.M):
            if opt != "--help":
                assert opt in ref, (cmd, opt)


def _check_gallery(site):
    """The gallery holds, for every built-in scenario, its fresh outcome and two real PNG images (the
    video's last frame, 1280 x 720, and the load figure); paper shows its failure."""
    import struct

    from slung.scenarios import BUILTINS

    page = (site / "gallery/index.html").read_text()
    for name in BUILTINS:
        assert f"slung run {name}" in page, name
        for kind in ("still", "load"):
            png = (site / "gallery" / f"{name}-{kind}.png").read_bytes()
            assert png[:8] == b"\x89PNG\r\n\x1a\n" and f"{name}-{kind}.png\"" in page, (name, kind)
            if kind == "still":
                assert struct.unpack(">II", png[16:24]) == (1280, 720), name
    text = re.sub(r"<[^>]+>", "", page)
    assert re.search(r"slung run paper \(exit 3\): event_limit at t = \d", text), "paper's failure is not shown"
    assert re.search(r"slung run paper-smooth \(exit 0\): ok", text)


@pytest.mark.xdist_group("mkdocs-build")  # shares nothing with the blocks: its own unit of work in CI
def test_mkdocs_build_strict(tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    p = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    assert p.returncode == 0, p.stdout + p.stderr
    site = tmp_path / "site"
    _check_gallery(site)
    for page in ("reference/config/index.html", "reference/cli/index.html", "reference/api/index.html",
                 "howto/video/index.html", "scenarios/index.html"):
        assert (site / page).is_file(), page
    api = (site / "reference/api/index.html").read_text()
    for name in ("slung.run", "slung.simulate", "slung.Runner", "slung.Result", "slung.scenarios.get",
                 "slung.register_controller", "slung.register_allocation", "slung.register_attitude",
                 "slung.register_cables", "slung.control.load_law", "slung.control.allocation_layer",
                 "slung.control.uav_law", "slung.allocation.min_norm", "slung.reference.spiral",
                 "slung.dynamics.CableModel", "slung.sweep.sweep", "slung.video.render", "slung.video.VideoInfo"):
        assert f'id="{name}"' in api, name  # mkdocstrings' heading anchor: the object is rendered
    assert "doc-section-title" in api  # numpydoc sections (Parameters, Returns) are parsed, not shown as text
    literal = []
    for page in site.rglob("*.html"):
        text = re.sub(r"<[^>]+>", "", page.read_text())
        literal += [f"{page.relative_to(site)}: {m}" for m in
                    re.findall(r":(?:py:)?(?:class|func|meth|attr|mod|data|obj|exc):`?[\w.~]+", text)]
    assert not literal, literal  # a Sphinx role printed as text instead of a name in code
    assert "paper-smooth" in (site / "scenarios/index.html").read_text()
    assert "--fps" in (site / "reference/cli/index.html").read_text()
