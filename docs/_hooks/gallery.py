"""mkdocs hook: the gallery page, made from fresh runs when the site is built, so it never goes stale.

For every built-in scenario, ``slung run NAME --out DIR --quiet`` (the command a user types, its full
duration and defaults) writes a run directory; the page shows the run's outcome and key metrics from its
``metrics.json``, a still of its video at the last row (``slung.video``'s own frame), and its load
figure (``figures/01_load_position.png``). A scenario that exists to show a failure shows it.

``SLUNG_DOCS_GALLERY=0`` leaves the runs out (for a quick ``mkdocs serve``): the page then says so,
and shows no figure rather than an old one.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from mkdocs.structure.files import File

PAGE = "gallery.md"
MARKER = "<!-- generated: gallery -->"


def _still(run_dir: Path) -> bytes:
    """The video frame of the run's last row, as PNG."""
    import matplotlib.image

    from slung import video
    from slung.export import load_run

    scene = video._Scene(load_run(run_dir))
    k = len(scene.t) - 1
    buf = io.BytesIO()
    matplotlib.image.imsave(buf, scene.draw(k, float(scene.t[k])), format="png")
    return buf.getvalue()


def _mm(x) -> str:
    return "—" if x is None else (f"{x * 1e3:.3g} mm" if abs(x) < 1 else f"{x:.3g} m")


def build(tmp: Path) -> tuple[str, dict[str, bytes]]:
    """(the page's generated markdown, {site path: PNG bytes})."""
    from slung.scenarios import BUILTINS, DESCRIPTIONS

    parts, images = [], {}
    for name in BUILTINS:
        d = tmp / name
        r = subprocess.run([sys.executable, "-m", "slung.cli", "run", name, "--out", str(d), "--quiet"],
                           capture_output=True, text=True, timeout=1800)
        if not (d / "metrics.json").is_file():
            raise RuntimeError(f"gallery: slung run {name} wrote no run (exit {r.returncode}): "
                               f"{r.stderr.strip()[-300:]}")
        m = json.loads((d / "metrics.json").read_text())
        outcome = m["status"] if m.get("t_fail") is None else f"{m['status']} at t = {m['t_fail']:.3f} s"
        images[f"gallery/{name}-still.png"] = _still(d)
        images[f"gallery/{name}-load.png"] = (d / "figures" / "01_load_position.png").read_bytes()
        le = m.get("load_error", {}).get("all", {})
        parts.append("\n".join([
            f"## `{name}`",
            "",
            DESCRIPTIONS.get(name, ""),
            "",
            f"`slung run {name}` (exit {r.returncode}): **{outcome}**, {m['n']} UAVs, {m['steps']} control "
            f"steps. Load error RMS {_mm(le.get('rms'))}, max {_mm(le.get('max'))}; peak thrust "
            f"{m['thrust']['peak']:.3g} N; peak tilt {m['tilt_deg']['peak']:.1f}°; time with a cable slack "
            f"{m['slack']['total_time']:.2f} s.",
            "",
            f"![{name}: the video's last frame](gallery/{name}-still.png)",
            "",
            f"![{name}: load position and error](gallery/{name}-load.png)",
            "",
        ]))
    return "\n".join(parts), images


_made: dict = {}


def on_files(files, config):
    if os.environ.get("SLUNG_DOCS_GALLERY", "1").strip() in ("0", "false", "no", "off"):
        _made["markdown"] = ("*The gallery was not built this time (`SLUNG_DOCS_GALLERY=0`); "
                             "a full build runs every scenario.*\n")
        return files
    with tempfile.TemporaryDirectory(prefix="slung-gallery-") as tmp:
        markdown, images = build(Path(tmp))
    _made["markdown"] = markdown
    for uri, content in images.items():
        files.append(File.generated(config, uri, content=content))
    return files


def on_page_markdown(markdown, page, config, files):
    if page.file.src_uri == PAGE and MARKER in markdown:
        markdown = markdown.replace(MARKER, _made.get("markdown", ""))
    return markdown
