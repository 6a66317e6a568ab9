"""A browser replay of a run directory: one self-contained HTML file that works offline.

The page draws the team in 3-D with three.js (r159, MIT; vendored minified as
``slung/_assets/three.min.js`` with its licence, and copied into every file), so nothing is fetched
from a network. It has an orbiting camera (drag to turn, wheel to zoom, auto-orbit on a tick box),
play and pause (also the space bar), a speed selector, a time slider, cables coloured by tension
(slack ones dashed grey, released ones hidden), the reference trail, a wind arrow when the run
logged wind, rotor discs coloured by thrust when it logged ``uav{i}_rotor{j}_thrust``, and a small
plot of the load error with a cursor at the current time.

Failed runs and faults. On every row the overlay (``#outcome``, under the clock) gives the run's
outcome from ``metrics.json``: ``run: ok`` or ``run: <status> at t = <t_fail> s``; from t_fail on it
says, in red, that the run stopped there. The fault events of ``config.toml``'s ``[[faults]]``
(release, thrust loss, and detection when the fault has a ``detect_delay``; the first 200) are
listed under it (``#faults``), and the load-error plot marks each with a grey line and t_fail with
a red dashed one, as the figures do (:func:`slung.plotting.run_marks`).

Rigid-body loads. When the run logged ``load_qw/_qx/_qy/_qz`` (``load.kind = "rigid"``) and
``config.toml`` gives one ``load.attachments`` point r_i per cable (default the centre), the load is
drawn as a body: the closed outline through its attachment points x_L + R(q_L) r_i, in the order of
the cables, filled translucent from x_L, with a small sphere at x_L, and each cable ends at its
attachment point instead of at the centre. The points are computed in Python by the video's rule
(:func:`slung.video._attachment_ends`) and carried as one more float32 blob (``d-ends``, (rows, n, 3)
m), with the code that draws them (``_assets/replay_body.js``, spliced in at the template's
``__BODY_*__`` markers). A point-mass run, a single-cable run, or attachments that do not give one
point per cable get neither, so their page is byte for byte the point-mass page. Such a page adds
``cableEnds()``, ``bodyOutline()`` (the outline's vertices, m), ``bodyDrawn()`` (how many vertices
are drawn; 0 when hidden) and ``setBody(on)`` to ``window.slungReplay``.

Tension colours run from 0 to the robust top of the run's tensions
(:func:`slung.plotting.color_scale`, the outlier rule of the figures), so a failed run's kN spike
does not turn every cable one colour; tensions above the top take the top colour, and the legend
gives the range in N and, when values were clipped, how many and their peak.

Why three.js: it is a small (0.67 MB), dependency-free WebGL library with meshes, quaternions and
lines, so each frame only moves a few objects; plotly's 3-D animation (3.5 MB) redraws whole traces
per frame and has no per-object quaternions.

Every logged row is in the file (nothing is decimated in the data): time in float64, states in
float32 (7 significant digits: 0.1 um at 1 m), base64-encoded. Only the display is decimated: the
reference trail keeps at most about 4,000 points and the plot one min/max bar per pixel column,
so the page's cost per frame does not grow with the run's length.

The page is a file that people share, so it runs nothing it was not written with: the template is
filled in one pass (:func:`fill`), each value escaped for its place (the name as HTML text, the
metadata by :func:`script_json`), the name is read by the TOML parser (:func:`slung._rundir.load_run`),
and a Content-Security-Policy allows only the page's own two inline scripts, by their SHA-256 hashes.

Scripting and tests use ``window.slungReplay``: ``setTime(t)``, ``time()``, ``index()``,
``shownTime()``, ``uavPositions()``, ``uavQuaternions()``, ``loadPosition()``, ``tensions()``,
``cableVisible()``, ``cableColors()``, ``rotorColors()``, ``outcome()``, ``tensionScale()``, ``play()``, ``pause()``, ``setSpeed(s)``, ``setOrbit(on)``, ``frameCost(k)``.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import re
from importlib import resources
from pathlib import Path

import numpy as np

from ._config import ConfigError
from .plotting import color_scale, outcome_text, run_marks
from .video import _attachment_ends

__all__ = ["write_html", "build_html"]

_SLACK = 1e-9  # N, as in metrics.json
_EVENTS = 200  # fault events carried into the page (a scenario may hold up to 10,000)
_DRAWN = re.compile(r"load_(ref_)?[xyz]|uav\d+_([xyz]|q[wxyz]|rotor\d+_thrust)|cable\d+_tension|wind_[xyz]")


def _asset(name: str) -> str:
    return resources.files("slung").joinpath("_assets", name).read_text(encoding="utf-8")


def _b64(a) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def build_html(run) -> str:
    """The replay page for a loaded run (:class:`slung.export.RunData`), as a string.

    Parameters
    ----------
    run : slung.export.RunData
        A run directory loaded with :func:`slung.export.load_run`.
    """
    tab, n = run.table, run.n
    f4 = float(np.finfo(np.float32).max)
    for c in run.columns:  # every drawn value is float32 in the page
        if _DRAWN.fullmatch(c) and np.abs(np.asarray(tab[c], dtype=float)).max() > f4:
            raise ConfigError(f"run_dir: {run.path / 'trajectory.parquet'}: column {json.dumps(c)} holds values "
                              f"beyond {f4:.3g}, which the replay cannot show (its values are float32)")
    t = np.asarray(run.t, dtype="<f8")
    x = run.stack("uav{i}_{c}").astype("<f4")                        # (rows, n, 3), m
    q = run.stack("uav{i}_q{c}", ("w", "x", "y", "z")).astype("<f4")  # (rows, n, 4)
    xl = np.stack([tab[f"load_{c}"] for c in "xyz"], -1)
    has_ref = run.has("load_ref_x")
    ref = np.stack([tab[f"load_ref_{c}"] for c in "xyz"], -1) if has_ref else None
    T = (np.stack([tab[f"cable{i}_tension"] for i in range(1, n + 1)], -1) if run.has("cable1_tension")
         else np.zeros((len(t), n)))
    blobs = {"t": t, "uav_pos": x, "uav_quat": q, "load": xl.astype("<f4"), "tension": T.astype("<f4")}
    if has_ref:
        blobs["ref"] = ref.astype("<f4")
        blobs["err"] = np.linalg.norm(xl - ref, axis=1).astype("<f4")
    marks = run_marks(run.metrics, run.config)  # status, t_fail and fault events, as the figures read them
    failed = marks["t_fail"] is not None and marks["status"] not in (None, "ok")
    meta = {"n": n, "rows": int(len(t)), "has_ref": has_ref, "slack": _SLACK,
            "status": marks["status"] or "unknown", "outcome": outcome_text(marks) or "status unknown (no metrics.json)",
            "t_fail": marks["t_fail"] if failed else None, "events": marks["events"][:_EVENTS]}
    for key, col in (("wind", "wind_x"), ("attached", "cable1_attached"), ("alive", "uav1_alive")):
        meta[f"has_{key}"] = run.has(col)
    if run.has("wind_x"):
        w = np.stack([tab[f"wind_{c}"] for c in "xyz"], -1)
        blobs["wind"] = w.astype("<f4")
        meta["wind_max"] = float(np.nanmax(np.linalg.norm(w, axis=1))) or 1.0
    if run.has("cable1_attached"):
        blobs["attached"] = (np.stack([tab[f"cable{i}_attached"] for i in range(1, n + 1)], -1) > 0.5).astype("u1")
    if run.has("uav1_alive"):
        blobs["alive"] = (np.stack([tab[f"uav{i}_alive"] for i in range(1, n + 1)], -1) > 0.5).astype("u1")

    meta["has_rotor"] = run.has("uav1_rotor1_thrust")
    if meta["has_rotor"]:
        rot = run.stack("uav{i}_rotor{c}_thrust", ("1", "2", "3", "4"))  # (rows, n, 4), N
        blobs["rotor"] = rot.astype("<f4")
        meta["rotor_max"] = float(np.nanmax(rot)) if np.nanmax(rot) > 0 else 1.0
    ends = _attachment_ends(run, xl)  # a rigid-body load: x_L + R(q_L) r_i, (rows, n, 3) m; else None
    if ends is not None and n < 2:
        ends = None  # one attachment point has no outline; the cable ends at it as at a point mass's centre
    pts = np.concatenate([x.reshape(-1, 3).astype(float), xl] + ([ref] if has_ref else [])
                         + ([ends.reshape(-1, 3)] if ends is not None else []))
    pts = pts[np.all(np.isfinite(pts), 1)]
    lo, hi = np.percentile(pts, 0.5, 0), np.percentile(pts, 99.5, 0)
    span = max(float(np.max(hi - lo)), 1.0)
    top, peak, clipped = color_scale(T)  # robust: a failed run's spike does not set the colours
    meta.update(center=((lo + hi) / 2).tolist(), span=span, floor=float(lo[2]) - 0.1 * span,
                arm=float(np.clip(0.05 * span, 0.12, 1.0)),
                tension_max=top, tension_peak=peak, tension_clipped=clipped)
    meta["name"] = run.name or run.path.name
    body = {k: "" for k in _BODY_PARTS}  # a point mass: the page is exactly the point-mass page
    if ends is not None:
        blobs["ends"] = ends.astype("<f4")
        body = _body_parts()
    blob_tags = "\n".join(f'<script id="d-{k}" type="application/octet-stream">{_b64(v)}</script>'
                          for k, v in blobs.items())
    return fill(_asset("replay.html"), {
        "TITLE": html.escape(meta["name"], quote=True),
        "META": script_json(meta),
        "BLOBS": blob_tags,
        "THREE": _asset("three.min.js"),
        **body,
    })


_BODY_PARTS = ("BODY_SETUP", "BODY_CABLE", "BODY_FRAME", "BODY_API")
_MARKER = re.compile(r"__(TITLE|META|BLOBS|THREE|CSP|BODY_SETUP|BODY_CABLE|BODY_FRAME|BODY_API)__")


def _body_parts() -> dict:
    """The rigid-body load's code, by marker, from ``_assets/replay_body.js`` (sections ``//@@ NAME``)."""
    parts = dict.fromkeys(_BODY_PARTS, "")
    for sec in _asset("replay_body.js").split("//@@ ")[1:]:
        name, _, code = sec.partition("\n")
        parts[name.strip()] = "\n" + code.rstrip()
    return parts
_SCRIPT = re.compile(r"<script>(.*?)</script>", re.S)  # the page's own code: plain <script> elements


def script_json(value) -> str:
    """``value`` as JSON that is safe inside a ``<script type="application/json">`` element.

    ``<``, ``>`` and ``&`` are written as ``\\u003c``, ``\\u003e`` and ``\\u0026`` (so no text can
    close the element or open a comment), every non-ASCII character as a ``\\u`` escape (U+2028 and
    U+2029 included), and a non-finite number is an error rather than JSON that ``JSON.parse``
    rejects.
    """
    text = json.dumps(value, ensure_ascii=True, allow_nan=False, separators=(",", ":"))
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def fill(template: str, values: dict) -> str:
    """Fill the page's markers in one pass, then add its Content-Security-Policy.

    Each ``__KEY__`` of the template is replaced by ``values[KEY]``, already escaped for its place;
    a value's own text is never scanned for markers, so a name that contains ``__BLOBS__`` stays text.
    ``__CSP__`` becomes a policy that allows nothing but the page's own inline scripts, by their
    SHA-256 hashes: no other script, no inline event handler, no eval, no network request, no
    plugin; inline styles and ``data:``/``blob:`` images are allowed, as the page uses them.
    """
    def one(m):
        key = m.group(1)
        return "__CSP__" if key == "CSP" else values[key]

    page = _MARKER.sub(one, template)
    hashes = " ".join("'sha256-" + base64.b64encode(hashlib.sha256(code.encode("utf-8")).digest()).decode("ascii") + "'"
                      for code in _SCRIPT.findall(page))
    csp = (f"default-src 'none'; script-src {hashes}; style-src 'unsafe-inline'; img-src data: blob:; "
           "connect-src 'none'; object-src 'none'; base-uri 'none'; form-action 'none'")
    head, sep, rest = page.partition("__CSP__")  # the one in the template's <head>, before any value
    if not sep:
        raise RuntimeError("the replay template has no __CSP__ marker")
    return head + csp + rest


def write_html(run_dir, out=None, force: bool = False) -> Path:
    """Write the replay of a run directory as one self-contained HTML file.

    Parameters
    ----------
    run_dir : str or Path
        A run directory written by ``slung run`` (see :func:`slung.export.load_run`).
    out : str or Path, optional
        The HTML file (default ``RUN_DIR/replay.html``); written to a temporary name and moved into
        place. An existing file is an error unless ``force``.
    force : bool
        Replace an existing ``out``.

    Returns
    -------
    Path
        The file written.
    """
    from .export import atomic_output, load_run

    run = load_run(run_dir)
    out = Path(run_dir) / "replay.html" if out is None else Path(out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise ConfigError(f"--out: the replay is an HTML file; got '{out.name}'")
    try:
        text = build_html(run)
    except ValueError as err:  # a value JSON cannot carry; the run directory was checked already
        raise ConfigError(f"run_dir: {run.path}: cannot be shown ({err})") from None
    with atomic_output(out, force) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return out
