"""The MP4 video: decoded back with ffmpeg (frame count, size, codec, content), options, faults and wind,
parallel rendering, the progress bar, and bad input."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from slung import ConfigError
from slung.cli import main

import slung.video as video
from _fixtures import failed_copy

try:  # only the tests that draw need ffmpeg: they skip (and .ci/run, which promises them, then
    import imageio_ffmpeg  # fails); the bad-input tests run everywhere
except ImportError:
    imageio_ffmpeg = None


@pytest.fixture(scope="module")
def plain_run(tmp_path_factory):
    """A 1 s run without a video (for the bad-input tests, which need no ffmpeg)."""
    d = tmp_path_factory.mktemp("video") / "plain"
    subprocess.run([sys.executable, "-m", "slung.cli", "run", "paper-smooth", "--duration", "1.0", "--no-plots",
                    "--out", str(d)], check=True, capture_output=True, env={**os.environ, "SLUNG_QUIET": "1"})
    return d


@pytest.fixture(scope="module")
def failed_run(plain_run, tmp_path_factory):
    return failed_copy(plain_run, tmp_path_factory.mktemp("video") / "failed")


@pytest.fixture(scope="module")
def scenes(failed_run, plain_run):
    """The figures of the failed run and of the run it came from, built once."""
    from slung.export import load_run

    return video._Scene(load_run(failed_run)), video._Scene(load_run(plain_run))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    if imageio_ffmpeg is None:
        pytest.skip("the 'video' extra (imageio-ffmpeg) is not installed")
    d = tmp_path_factory.mktemp("video") / "run"
    subprocess.run([sys.executable, "-m", "slung.cli", "run", "paper-smooth", "--duration", "1.0", "--no-plots",
                    "--video", "--out", str(d)], check=True, capture_output=True, env={**os.environ, "SLUNG_QUIET": "1"})
    return d


def decode(path):
    """(meta, frames as (N, 720, 1280, 3) uint8) through imageio-ffmpeg's bundled ffmpeg."""
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = np.stack([np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in gen])
    return meta, frames


@pytest.fixture(scope="module")
def single(run_dir, tmp_path_factory):
    """The run at 20 fps, drawn by one process, through the command line."""
    out = tmp_path_factory.mktemp("single") / "v.mp4"
    r = CliRunner().invoke(main, ["video", str(run_dir), "--out", str(out), "--fps", "20", "--workers", "1",
                                  "--quiet"])
    assert r.exit_code == 0, r.output
    return out


@pytest.mark.slow
def test_run_video_flag_writes_a_decodable_video_into_the_run(run_dir):
    meta, frames = decode(run_dir / "video.mp4")
    assert meta["codec"].startswith("h264") and tuple(meta["size"]) == (1280, 720)
    assert abs(len(frames) - 30) <= 1  # 1 s at the default 30 fps and speed 1
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 0.1


@pytest.mark.slow
def test_decoded_video_has_the_frames_size_codec_and_moving_content(run_dir, single):
    out = single
    meta, frames = decode(out)
    t = pq.read_table(run_dir / "trajectory.parquet").column("t").to_numpy()
    expected = int(np.floor((t[-1] - t[0]) * 20 + 1e-9)) + 1  # t_k = t0 + k/fps up to the last row
    assert len(frames) == expected == 20
    assert meta["size"] == (1280, 720) and meta["codec"].startswith("h264") and abs(meta["fps"] - 20) < 1e-6
    ffmpeg = imageio_ffmpeg.get_ffmpeg_exe()
    probe = subprocess.run([ffmpeg, "-hide_banner", "-i", str(out)], capture_output=True, text=True).stderr
    assert "Video: h264" in probe and "1280x720" in probe and "yuv420p" in probe
    # not blank: a white background with dark drawings; and the scene moves from frame to frame
    assert all(f.std() > 20 for f in frames)
    diffs = [np.abs(frames[k + 1].astype(int) - frames[k]).mean() for k in range(len(frames) - 1)]
    assert min(diffs) > 0.05, diffs
    # over the 19 frame steps the scene moves beyond one step's change: the first and last frames
    # differ by more than 2 median steps (measured on an AMD EPYC: 1.52 against a median step of
    # 0.52, 2.9 steps)
    span = np.abs(frames[-1].astype(int) - frames[0]).mean()
    assert span > 2 * np.median(diffs), (span, np.median(diffs))


@pytest.mark.slow
def test_window_and_speed_set_the_frame_count(run_dir, tmp_path):
    info = video.render(run_dir, tmp_path / "w.mp4", fps=10, speed=2.0, t_from=0.2, t_to=0.8, quiet=True)
    # (0.8 - 0.2) s of simulation at 2x is 0.3 s of video: frames at 0.2, 0.4, 0.6, 0.8 s
    assert info.frames == 4 and decode(info.path)[1].shape == (4, 720, 1280, 3)
    times, rows = video.frame_times(np.arange(0, 1.0, 0.001), 10, 2.0, 0.2, 0.8)
    np.testing.assert_allclose(times, [0.2, 0.4, 0.6, 0.8], atol=1e-12)
    assert list(rows) == [200, 400, 600, 800]


@pytest.mark.slow
def test_parallel_segments_match_a_single_process(run_dir, single, tmp_path, monkeypatch):
    monkeypatch.setattr(video, "_SEGMENT", 8)  # 3 segments of a 20-frame video
    two = video.render(run_dir, tmp_path / "two.mp4", fps=20, quiet=True, workers=2)
    assert two.workers == 2 and two.frames == 20
    f1, f2 = decode(single)[1], decode(two.path)[1]
    assert f1.shape == f2.shape
    # same drawings; only the encoder's key frames differ at the joins (lossy, so not bit for bit)
    assert np.abs(f1.astype(int) - f2).mean() < 1.5
    assert not list(tmp_path.glob(".*"))  # segments and temporary names are cleaned up


@pytest.mark.slow
def test_faults_and_wind_are_drawn_when_logged(run_dir, tmp_path):
    """A released cable disappears, a wind arrow appears and rotors take their thrust's colour, from the
    optional columns."""
    tab = pq.read_table(run_dir / "trajectory.parquet")
    t = tab.column("t").to_numpy()
    rows = len(t)
    extra = {"wind_x": np.full(rows, 3.0), "wind_y": np.zeros(rows), "wind_z": np.zeros(rows),
             "cable2_attached": (t < 0.5).astype(float)}
    for i in (1, 3):
        extra[f"cable{i}_attached"] = np.ones(rows)
    for i in (1, 2, 3):
        extra[f"uav{i}_alive"] = np.ones(rows)
        for j in (1, 2, 3, 4):
            extra[f"uav{i}_rotor{j}_thrust"] = np.full(rows, 0.5 * j)  # N
    faulty = tmp_path / "faulty"
    shutil.copytree(run_dir, faulty)
    for k, v in extra.items():
        tab = tab.append_column(k, pa.array(v))
    pq.write_table(tab, faulty / "trajectory.parquet")

    from slung.export import load_run

    plain, fault = video._Scene(load_run(run_dir)), video._Scene(load_run(faulty))
    assert fault.wind_arrow is not None and plain.wind_arrow is None
    k = int(np.searchsorted(t, 0.8))
    a, b = plain.draw(k, t[k]), fault.draw(k, t[k])
    assert fault.cables[1].get_visible() is False and plain.cables[1].get_visible() is True
    assert np.abs(a.astype(int) - b).mean() > 0.05
    c1, c4 = (fault.rotors[0][j].get_color() for j in (0, 3))  # 0.5 N and 2 N rotors
    assert c1 != c4 and plain.rotors[0][0].get_color() == plain.rotors[0][3].get_color()
    early = int(np.searchsorted(t, 0.2))
    fault.draw(early, t[early])
    assert fault.cables[1].get_visible() is True
    info = video.render(faulty, tmp_path / "f.mp4", fps=5, quiet=True)
    assert info.frames == 5


@pytest.mark.slow
def test_existing_file_is_kept_without_force(run_dir, tmp_path):
    out = tmp_path / "v.mp4"
    out.write_bytes(b"old")
    with pytest.raises(ConfigError, match="--out: .* already exists"):
        video.render(run_dir, out, fps=5, quiet=True)
    assert out.read_bytes() == b"old"
    video.render(run_dir, out, fps=5, quiet=True, force=True)
    assert decode(out)[0]["size"] == (1280, 720)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]


@pytest.mark.parametrize("args, message", [
    (["/nonexistent/run"], "error: run_dir: /nonexistent/run does not exist"),
    (["{tmp}"], "error: run_dir: {tmp} is not a run directory (no trajectory.parquet)"),
    (["{run}", "--fps", "0"], "error: --fps: must be > 0, got 0"),
    (["{run}", "--fps", "fast"], "error: --fps: expected a number, got 'fast'"),
    (["{run}", "--fps", "nan"], "error: --fps: must be finite, got nan"),
    (["{run}", "--speed", "-1"], "error: --speed: must be > 0, got -1"),
    (["{run}", "--from", "0.8", "--to", "0.2"], "error: --from: 0.8 s is after --to (0.2 s)"),
    (["{run}", "--to", "5"], "error: --to: 5 s is outside the run"),
    (["{run}", "--out", "{tmp}/v.gif"], "error: --out: the video is an MP4 file; got 'v.gif'"),
])
def test_bad_input_one_line(plain_run, tmp_path, args, message):
    args = [a.format(tmp=tmp_path, run=plain_run) for a in args]
    r = CliRunner().invoke(main, ["video", *args, "--quiet"])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message.format(tmp=tmp_path)), r.stderr
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.slow
def test_progress_bar_on_a_terminal_and_silent_otherwise(run_dir, tmp_path):
    """The bar (tqdm: rate and time left) is drawn on a terminal, not with --quiet or into a pipe."""
    import fcntl
    import pty
    import struct
    import termios

    env = {k: v for k, v in os.environ.items() if k != "SLUNG_QUIET"}
    cmd = [sys.executable, "-m", "slung.cli", "video", str(run_dir), "--fps", "10", "--to", "0.3", "--workers", "1"]

    def on_tty(out, *flags):
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # a 120-column terminal
        p = subprocess.Popen([*cmd, "--out", str(out), *flags], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                             stderr=slave, env=env)
        os.close(slave)
        chunks = []
        while True:
            try:
                b = os.read(master, 4096)
            except OSError:
                break
            if not b:
                break
            chunks.append(b)
        p.wait()
        os.close(master)
        assert p.returncode == 0
        return b"".join(chunks).decode(errors="replace")

    shown = on_tty(tmp_path / "a.mp4")
    assert "video" in shown and "frame/s" in shown and "/4" in shown and "<" in shown  # rate and ETA
    assert on_tty(tmp_path / "b.mp4", "--quiet").strip() == ""
    r = CliRunner().invoke(main, ["video", str(run_dir), "--fps", "10", "--to", "0.3", "--workers", "1", "--out",
                                  str(tmp_path / "c.mp4")], env={"SLUNG_QUIET": None})
    assert r.exit_code == 0 and r.stderr == "" and r.stdout.startswith("wrote")  # not a terminal: no bar


def test_failed_run_overlay_names_status_and_t_fail_on_every_frame(scenes):
    """Before t_fail the overlay already says how the run ended; from t_fail on it says it stopped; a run
    that ended well says ok."""
    scene, ok = scenes
    t = scene.t
    for k in (0, int(np.searchsorted(t, 0.3))):  # frames before t_fail
        scene.draw(k, t[k])
        assert scene.outcome_artist.get_text() == "run: event_limit at t = 0.4 s"
    k = len(t) - 1  # t = t_fail
    scene.draw(k, t[k])
    text = scene.outcome_artist.get_text()
    assert text.startswith("run: event_limit at t = 0.4 s") and "STOPPED" in text and "0.4 s" in text
    labels = [f.get_text() for f in scene.fig.texts]
    assert any("release UAV 2 (0.2 s)" in x and "release UAV 2 detected (0.25 s)" in x for x in labels), labels
    # the time plots carry the fault lines and the red dashed t_fail line
    xs = {round(float(ln.get_xdata()[0]), 6) for ln in scene.ax_T.get_lines() if len(ln.get_xdata()) == 2}
    assert {0.2, 0.25, 0.4} <= xs, xs
    ok.draw(0, ok.t[0])
    assert ok.outcome_artist.get_text() == "run: ok"


def test_tension_colours_stay_readable_on_a_failed_run(scenes):
    """A 2.6 kN spike at the end does not set the colour scale: the scale's top is that of the flight's
    tensions (as the ok run's), the spike takes the top colour, the cables of a flight frame differ in
    colour, and the bar says values were clipped."""
    scene, ok = scenes
    lo, top, peak, clipped = scene.tension_scale
    assert lo == 0.0 and np.isfinite(top) and 0 < top < 10.0 and peak == 2600.0 and clipped == 5
    assert scene.norm.vmax == top and abs(top - ok.tension_scale[1]) < 0.5
    k = int(np.searchsorted(scene.t, 0.3))
    scene.draw(k, scene.t[k])
    colors = [c.get_color() for c in scene.cables]
    assert colors[0] != colors[2], colors  # 0.7 N against 1.1 N: two colours, not one
    scene.draw(len(scene.t) - 1, scene.t[-1])
    assert scene.cables[0].get_color() == scene.cmap(1.0)  # the spike is clipped to the top colour
    scale = scene.scale_text.get_text()
    assert f"0 to {top:.3g} N" in scale and "5 values above" in scale and "2.6e+03 N" in scale
    assert "clipped" not in ok.scale_text.get_text()


@pytest.mark.slow
def test_decoded_video_of_a_failed_run_shows_its_outcome_before_t_fail(failed_run, tmp_path):
    """Decoded frames: the outcome line is drawn on the first frame (long before t_fail), and it differs
    from the same run's first frame when its metrics say ok."""
    import json

    if imageio_ffmpeg is None:
        pytest.skip("the 'video' extra (imageio-ffmpeg) is not installed")
    good = tmp_path / "good"
    shutil.copytree(failed_run, good)
    m = json.loads((good / "metrics.json").read_text())
    m.update(status="ok", t_fail=None)
    (good / "metrics.json").write_text(json.dumps(m))
    a = video.render(failed_run, tmp_path / "a.mp4", fps=5, quiet=True, workers=1)
    b = video.render(good, tmp_path / "b.mp4", fps=5, quiet=True, workers=1)
    fa, fb = decode(a.path)[1], decode(b.path)[1]
    assert len(fa) == len(fb) == 3  # 0, 0.2 and 0.4 s
    band = (slice(138, 160), slice(0, 620))  # the outcome line (y = 0.80 of the frame, from the top)
    diff = np.abs(fa[0][band].astype(int) - fb[0][band]).mean()
    assert diff > 1.0, diff
    red = fa[0][band]
    assert ((red[..., 0] > 150) & (red[..., 1] < 110) & (red[..., 2] < 110)).sum() > 50  # the failed run's red


def test_run_marks_read_a_config_as_the_figures_marks_do():
    """The video and the replay read status, t_fail and faults from the run directory's files; they get
    what the figures get from the scenario itself, and a malformed entry is left out, not raised."""
    from slung import scenarios
    from slung.plotting import marks, outcome_text, run_marks

    sc = scenarios.get("ring-failure")
    toml = sc.to_toml()
    m = run_marks({"status": "diverged", "t_fail": 9.25}, toml)
    assert m == marks("diverged", 9.25, sc.faults) and len(m["events"]) == 2
    assert outcome_text(m) == "diverged at t = 9.25 s"
    assert outcome_text(run_marks({"status": "ok", "t_fail": None}, toml)) == "ok"
    bad = toml + '\n[[faults]]\nagent = "one"\ntime = 1.0\nkind = "release"\n'
    assert run_marks({"status": "ok"}, bad)["events"] == m["events"]
    assert run_marks({"status": 3, "t_fail": "soon"}, "not = [toml") == {"status": None, "t_fail": None, "events": []}
    assert outcome_text(run_marks({}, "")) == ""
