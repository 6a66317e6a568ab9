"""Command line: ``slung video``, ``slung replay`` and ``slung export``, which read a run directory.

Each reads the run directory through one checked reader (``slung._rundir.load_run``), then writes one
file, staged in a hidden directory beside it and moved into place (``slung.export.atomic_output``); an
existing file is kept unless ``--force`` is given, and ``--force`` replaces only a regular file. Bad
input raises :class:`slung.ConfigError`, which the CLI prints as a one-line
``error: <field>: <problem>`` with exit status 2: the field is the option (``--out``, ``--fps``, ...)
or ``run_dir`` with the file and the column at fault.
"""

from __future__ import annotations

from pathlib import Path

import click

from ..video import _SEGMENT

_RUN_DIR = click.argument("run_dir", type=click.Path(path_type=Path))
_FORCE = click.option("--force", is_flag=True, help="Replace an existing output file.")


@click.command("video")
@_RUN_DIR
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="MP4 file to write (default RUN_DIR/video.mp4).")
# The numbers are read by slung.video (not click), so that a bad one gets the same message from the
# command line and from the Python API; the metavar says what they are.
@click.option("--fps", type=str, default="30", show_default=True, metavar="FLOAT",
              help="Frames per second, 0 < fps <= 240.")
@click.option("--speed", type=str, default="1.0", show_default=True, metavar="FLOAT",
              help="Simulated seconds per second of video.")
@click.option("--from", "t_from", type=str, default=None, metavar="SECONDS",
              help="Start of the window, s (default: the start).")
@click.option("--to", "t_to", type=str, default=None, metavar="SECONDS",
              help="End of the window, s (default: the end).")
@click.option("--workers", type=int, default=None,
              help=f"Processes drawing frames (default: one per two CPU cores available to this process, "
                   f"at most one per {_SEGMENT} frames, at least 1; so 1 on a 2-core machine).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@_FORCE
def video_cmd(run_dir, out, fps, speed, t_from, t_to, workers, quiet, force):
    """Render RUN_DIR as an H.264 MP4 video, 1280 x 720 (needs the 'video' extra)."""
    from ..video import render

    info = render(run_dir, out, fps=fps, speed=speed, t_from=t_from, t_to=t_to, quiet=quiet, force=force,
                  workers=workers)
    click.echo(f"wrote {info.path}: {info.frames} frames, {info.duration:.2f} s at {info.fps:g} fps "
               f"({info.frames_per_second:.1f} frames/s rendered, {info.workers} worker"
               f"{'s' if info.workers > 1 else ''})")


@click.command("replay")
@_RUN_DIR
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="HTML file to write (default RUN_DIR/replay.html).")
@_FORCE
def replay_cmd(run_dir, out, force):
    """Write RUN_DIR as one self-contained HTML file: a 3-D replay that works offline."""
    from ..replay import write_html

    path = write_html(run_dir, out, force=force)
    click.echo(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")


@click.command("export")
@_RUN_DIR
@click.option("--format", "fmt", type=str, required=True, metavar="[mat|csv|mcap|rerun]",
              help="mat (MATLAB, with units), csv, mcap (Foxglove) or rerun (.rrd); mcap and rerun need slung[logs].")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="File to write (default RUN_DIR/trajectory.<format>).")
@_FORCE
def export_cmd(run_dir, fmt, out, force):
    """Export RUN_DIR's trajectory as a MATLAB .mat file, CSV, MCAP (Foxglove) or a Rerun recording."""
    from ..export import export

    path = export(run_dir, fmt, out, force=force)
    click.echo(f"wrote {path}")
