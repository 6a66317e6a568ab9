"""The command line follows its own conventions: typed options say their type in ``--help``, the
video's default worker count is the one it uses, ``run --quiet``, a "compiling" phase on the progress
bar, real eigenvalues printed as real numbers, units on the sweep figures' axes, and the generated
directories ignored by git."""

import io
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from slung.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _help(*cmd) -> str:
    r = CliRunner().invoke(main, [*cmd, "--help"])
    assert r.exit_code == 0, r.output
    return r.output


def _options(helptext: str) -> dict:
    """``{--option: metavar}`` of a help page (flags map to "")."""
    out = {}
    for opt, meta in re.findall(r"^\s+(?:-\w, )?(--[a-z][a-z-]*)(?: ([^\s]+(?: RANGE)?))?", helptext, re.M):
        out[opt] = meta
    return out


def _one_error_line(r, field):
    lines = r.output.strip().splitlines()
    assert r.exit_code == 2, r.output
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}"), r.output
    assert "Traceback" not in r.output


# ------------------------------------------------------------------ 1. typed options in --help
def test_no_option_shows_text_in_help():
    """Every option of every command names its type, its choices or what its text is (SIZE, KEY=VALUE,
    ADDRESS), never click's bare TEXT."""
    for cmd in main.commands:
        opts = _options(_help(cmd))
        assert opts, cmd
        text = sorted(o for o, meta in opts.items() if meta == "TEXT")
        assert not text, (cmd, text)


@pytest.mark.parametrize("cmd, opt, meta", [
    ("video", "--fps", "FLOAT"), ("video", "--speed", "FLOAT"), ("video", "--from", "SECONDS"),
    ("video", "--to", "SECONDS"), ("video", "--workers", "INTEGER"), ("export", "--format", "[mat|csv|mcap|rerun]"),
    ("run", "--figure-format", "[png|pdf|svg]"), ("run", "--duration", "FLOAT"), ("run", "--max-output", "SIZE"),
    ("run", "--out", "PATH"), ("sweep", "--batch", "INTEGER"), ("tune", "--max-evals", "INTEGER RANGE"),
])
def test_typed_option_shows_its_type(cmd, opt, meta):
    assert _options(_help(cmd))[opt] == meta


def test_export_format_choices_are_the_formats_it_writes():
    from slung.export import FORMATS

    assert _options(_help("export"))["--format"] == "[" + "|".join(FORMATS) + "]"


def test_bad_values_keep_their_one_line_errors(tmp_path):
    """The metavars changed only the help: the messages and exit status are those of before."""
    _one_error_line(CliRunner().invoke(main, ["video", str(tmp_path), "--workers", "two"]),
                    "--workers: 'two' is not a valid integer")
    _one_error_line(CliRunner().invoke(main, ["export", str(tmp_path / "nope"), "--format", "csv"]), "run_dir:")
    _one_error_line(CliRunner().invoke(main, ["run", "--duration", "soon"]), "--duration: 'soon' is not a valid float")
    _one_error_line(CliRunner().invoke(main, ["run", "--figure-format", "gif"]), "--figure-format:")


# ------------------------------------------------------------------ 2. the video's default worker count
def test_video_help_states_the_default_worker_count_it_uses():
    from slung.video import _SEGMENT, default_workers

    helptext = " ".join(_help("video").split())
    assert "one per core" not in helptext
    assert (f"default: one per two CPU cores available to this process, at most one per {_SEGMENT} frames, "
            "at least 1; so 1 on a 2-core machine") in helptext
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    for frames in (1, _SEGMENT - 1, _SEGMENT, 3 * _SEGMENT, 10 ** 6):  # the stated rule, against the code
        assert default_workers(frames) == max(1, min(cpus // 2, frames // _SEGMENT)), frames


# ------------------------------------------------------------------ 3. run --quiet
def test_run_has_quiet():
    assert "--quiet" in _options(_help("run"))


def test_quiet_bad_input_still_prints_its_error(tmp_path):
    r = CliRunner().invoke(main, ["run", "--quiet", "--duration", "-1", "--out", str(tmp_path / "o")])
    _one_error_line(r, "--duration: must be a positive finite number")
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_quiet_run_prints_nothing_and_a_failure_only_its_status(tmp_path):
    r = CliRunner().invoke(main, ["run", "paper-smooth", "--duration", "0.05", "--no-plots", "--quiet",
                                  "--out", str(tmp_path / "ok")])
    assert r.exit_code == 0, r.output
    assert r.stdout == "" and r.stderr == "", r.output
    assert (tmp_path / "ok" / "metrics.json").is_file()
    # the same run without --quiet prints its start line and summary: what --quiet leaves out
    r = CliRunner().invoke(main, ["run", "paper-smooth", "--duration", "0.05", "--no-plots",
                                  "--out", str(tmp_path / "loud")])
    assert r.exit_code == 0 and r.stdout.startswith("status: ok\n") and r.stderr.startswith("slung: paper-smooth"), \
        r.output
    r = CliRunner().invoke(main, ["run", "paper-smooth", "--duration", "0.05", "--no-plots", "--quiet",
                                  "--set", "sim.gravity=1e300", "--out", str(tmp_path / "bad")])
    assert r.exit_code == 3, r.output
    assert r.stdout == "" and r.stderr.startswith("status: diverged at t = 0.000 s"), r.output
    assert len(r.stderr.splitlines()) == 1, r.output


# ------------------------------------------------------------------ 4. the "compiling" phase
class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_phase_shows_compiling_with_the_time_then_the_bar():
    from slung._progress import progress

    f = _Tty()
    with progress(100, "simulating", "step", file=f) as bar:
        with bar.phase("compiling", interval=0.05):
            time.sleep(0.3)
            during = f.getvalue()
        bar.update(40)
        bar.refresh()
    frames = [x for x in re.split(r"[\r\n]", during) if x.strip()]
    assert frames[-1].strip() == "compiling: 00:00", frames
    assert sum(x.strip().startswith("compiling: ") for x in frames) >= 3  # redrawn while it lasts
    after = f.getvalue()[len(during):]
    assert "simulating:  40%" in after and "40/100" in after, after
    assert not [t for t in threading.enumerate() if t.name == "slung-progress-phase"]


def test_silent_progress_has_the_phase_too():
    from slung._progress import progress

    with progress(10, "simulating", quiet=True) as bar, bar.phase("compiling"):
        bar.update(3)
    assert bar.n == 3


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_run_on_a_terminal_shows_compiling_before_simulating(tmp_path):
    """`slung run` with stderr on a terminal: the bar says "compiling" before any step is simulated."""
    import fcntl
    import struct
    import termios

    master, slave = os.openpty()
    # a terminal 100 columns wide (a new pseudo-terminal has 0, and tqdm draws nothing in 0 columns)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    env.pop("SLUNG_QUIET", None)
    p = subprocess.Popen([sys.executable, "-m", "slung.cli", "run", "paper-smooth", "--duration", "0.2",
                          "--no-plots", "--out", str(tmp_path / "o")], stdin=subprocess.DEVNULL,
                         stdout=subprocess.PIPE, stderr=slave, env=env)
    os.close(slave)
    chunks = []
    while True:
        try:
            b = os.read(master, 4096)
        except OSError:  # the other end closed
            break
        if not b:
            break
        chunks.append(b)
    out = p.communicate(timeout=300)[0].decode()
    os.close(master)
    err = b"".join(chunks).decode(errors="replace")
    assert p.returncode == 0, err + out
    assert "compiling: 00:" in err, err
    assert err.index("compiling: ") < err.rindex("simulating"), err
    assert "status: ok" in out


# ------------------------------------------------------------------ 5. certify prints real numbers
def test_eigenvalues_print_as_real_numbers_when_real():
    from slung.certify._modes import REAL_RTOL, format_eigenvalue

    assert format_eigenvalue(complex(-0.0224174, 0.0)) == "-0.0224174"
    assert format_eigenvalue(complex(-0.0224174, 0.0224174 * REAL_RTOL / 2)) == "-0.0224174"
    assert format_eigenvalue(complex(-0.0224174, 0.0224174 * REAL_RTOL * 10)) != "-0.0224174"
    assert format_eigenvalue(complex(-0.5, -1.25)) == "-0.5 ± 1.25j"
    assert format_eigenvalue(complex(-0.0, 0.0)) == "0"


def test_certify_summary_has_no_complex_numbers():
    import slung
    from slung.certify._certify import certify_scenario

    cert = certify_scenario(slung.scenarios.get("paper-smooth"), (1.0, 1.0, 1.0))
    text = cert.summary()
    assert "j)" not in text and "+0j" not in text and not re.search(r"\dj\b", text), text
    line = next(x for x in text.splitlines() if "slowest mode" in x)
    assert re.fullmatch(r"\s*slowest mode -0\.0224\d* 1/s in load, axis x", line), line


# ------------------------------------------------------------------ 6. units on the sweep figures
def _sweep_figures():
    import numpy as np
    import pandas as pd

    from slung.sweep import load_spec
    from slung.sweep._figures import figures

    spec = load_spec({"base": "paper-smooth", "trials": 2, "grid": {
        "wind.mean": [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]], "load.mass": [0.2, 0.25], "controller.law": ["paper"],
        "sim.substeps": [1, 2]}, "success": {"metric": "load_error.steady.max", "threshold": 0.05}})
    n = spec.n_trials
    df = pd.DataFrame({"point": np.repeat(np.arange(spec.n_points), spec.trials), "status": ["ok"] * n,
                       "load_error.steady.max": np.linspace(0.01, 0.1, n)})
    return figures(spec, df)


def test_sweep_axes_carry_their_units():
    figs = _sweep_figures()
    xlabel = {k: f.axes[0].get_xlabel() for k, f in figs.items()}
    assert xlabel["success_vs_wind.mean"] == "|wind.mean| (m/s)"
    assert xlabel["success_vs_load.mass"] == "load.mass (kg)"
    assert xlabel["success_vs_controller.law"] == "controller.law"  # its values are the tick labels
    assert xlabel["success_vs_sim.substeps"] == "sim.substeps"  # a count: no unit
    assert xlabel["error_cdf"] == "load_error.steady.max (m)"
    assert not [k for k, f in figs.items() for ax in f.axes
                for lab in (ax.get_xlabel(), ax.get_ylabel()) if "SI units" in lab]


@pytest.mark.parametrize("key, unit", [
    ("wind.mean", "m/s"), ("load.mass", "kg"), ("team.mass", "kg"), ("team.cable_length", "m"),
    ("controller.load_mass", "kg"), ("sim.duration", "s"), ("sim.control_dt", "s"), ("sim.gravity", "m/s^2"),
    ("gains.load.kp", "N/m"), ("aero.uav_drag", "N s/m"), ("allocation.cone_deg", "deg"),
    ("wind.airspeed", "m/s"), ("actuators.thrust_max", "N"),
    # no unit rather than a false one: counts, names, dimensionless figures, mass-scaled gains, unknown keys
    ("team.n", ""), ("sim.substeps", ""), ("sensors.latency", ""), ("controller.law", ""), ("aero.load_cd", ""),
    ("allocation.weight", ""), ("gains.geometric.k_x", ""), ("sim.divergence_bound", ""), ("no.such.key", ""),
    ("team.quaternion", ""),
])
def test_parameter_units_come_from_the_schema(key, unit):
    from slung.sweep._figures import parameter_unit

    assert parameter_unit(key) == unit


@pytest.mark.parametrize("name, unit", [
    ("load_error.steady.max", "m"), ("uav_error.all.rms", "m"), ("tension.min", "N"), ("thrust.peak", "N"),
    ("tilt_deg.peak", "deg"), ("slack.total_time", "s"), ("taut_events.total_impulse", "N s"),
    ("taut_events.count", ""), ("lcp_failures", ""), ("slack.events", ""), ("made.up", ""),
])
def test_metric_units(name, unit):
    from slung.sweep._figures import metric_unit

    assert metric_unit(name) == unit


# ------------------------------------------------------------------ 7. generated directories ignored
@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs a git checkout")
def test_site_and_runs_are_ignored():
    for path in ("site/index.html", "runs/paper-smooth/metrics.json"):
        r = subprocess.run(["git", "check-ignore", "-q", path], cwd=ROOT)
        assert r.returncode == 0, path
    r = subprocess.run(["git", "check-ignore", "-q", "src/slung/cli/_main.py"], cwd=ROOT)
    assert r.returncode == 1  # and the sources are not
