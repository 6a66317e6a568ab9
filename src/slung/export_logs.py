"""A run as a log that robotics tools open: MCAP for Foxglove, ``.rrd`` for Rerun.

``slung export RUN --format mcap`` writes ``RUN/trajectory.mcap``; ``--format rerun`` writes
``RUN/trajectory.rrd``. Both need ``pip install 'slung[logs]'`` (mcap, mcap-protobuf-support,
foxglove-schemas-protobuf, rerun-sdk). Each kept row of ``trajectory.parquet`` becomes one time
step; times are the run's own (``t`` in s from 0; in MCAP, log time = round(t 1e9) ns).

MCAP (protobuf encoding, Foxglove's well-known schemas; Foxglove opens the file as it is):

* ``/tf`` (``foxglove.FrameTransform``): one message per row and body, parent ``world``, child
  ``uav{i}`` (position and attitude quaternion) and ``load`` (position, identity rotation);
* ``/scene`` (``foxglove.SceneUpdate``): per row one entity per UAV (a cube, 2 x arm 0.17 m),
  the load (a sphere) and one line per cable, in the ``world`` frame;
* ``/uav{i}``, ``/cable{i}``, ``/load`` and ``/run`` (JSON encoding with a JSON schema): every
  logged signal of that body as a number field (``/uav1.thrust``, ``/cable2.tension``, ...), for
  Foxglove's Plot panel. ``/run`` carries the columns that belong to no single body.

A ROS 2 user: ``ros2 bag`` reads MCAP only with ROS 2 (CDR) message encodings, which this file
does not use (protobuf and JSON), so ``ros2 bag play`` cannot replay it. Open it in Foxglove
(which reads both) or convert the rows: the Parquet or CSV export read with pandas, or the MCAP
read with the ``mcap`` Python package, then published as ``geometry_msgs/TransformStamped``.

Rerun: entities ``world/uav{i}`` and ``world/load`` (``Transform3D`` with translation and
quaternion, a ``Points3D`` marker each), ``world/cable{i}`` (``LineStrips3D``) and a ``Scalars``
series per signal under ``signals/<column>``, on the timeline ``sim_time`` (a duration). Written
column-wise with ``rerun.send_columns``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["to_mcap", "to_rerun", "writer"]

_ARM = 0.17  # m, the drawn size of a UAV body (a figure for display only)


def _need(module: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        from ._config import ConfigError

        raise ConfigError(f"--format: needs the {module.split('.')[0]} package (pip install 'slung[logs]')") from None


def writer(fmt: str):
    """The writer of format ``fmt`` ("mcap" or "rerun"), once its packages are known to import."""
    if fmt == "mcap":
        for m in ("mcap", "mcap_protobuf", "foxglove_schemas_protobuf"):
            _need(m)
        return to_mcap
    _need("rerun")
    return to_rerun


def _groups(run) -> dict[str, list[str]]:
    """Signal columns by topic: ``uav{i}``, ``cable{i}``, ``load`` and ``run`` (the rest)."""
    import re

    groups: dict[str, list[str]] = {}
    for c in run.columns:
        if c == "t":
            continue
        m = re.match(r"^(uav\d+|cable\d+|load)_(.+)$", c)
        groups.setdefault(m.group(1) if m else "run", []).append(c)
    return groups


def _field(topic: str, column: str) -> str:
    return column[len(topic) + 1:] if topic != "run" else column


def _quat(run, i: int) -> np.ndarray:
    """Attitude quaternions of UAV i as (rows, 4) x, y, z, w; identity where not logged."""
    if run.has(f"uav{i}_qw"):
        return np.column_stack([run.table[f"uav{i}_q{c}"] for c in "xyzw"])
    q = np.zeros((len(run.t), 4))
    q[:, 3] = 1.0
    return q


def to_mcap(run, path) -> None:
    """Write ``run`` (a :class:`slung.export.RunData`) as an MCAP file at ``path``."""
    _need("mcap")
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import CompressionType, Writer

    _need("foxglove_schemas_protobuf")
    from foxglove_schemas_protobuf.Color_pb2 import Color
    from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.Point3_pb2 import Point3
    from foxglove_schemas_protobuf.Pose_pb2 import Pose
    from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
    from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
    from mcap_protobuf.schema import register_schema

    t = np.asarray(run.t, float)
    ns = np.round(t * 1e9).astype(np.int64)
    n = run.n
    pos = {f"uav{i}": np.column_stack([run.table[f"uav{i}_{a}"] for a in "xyz"]) for i in range(1, n + 1)}
    pos["load"] = np.column_stack([run.table[f"load_{a}"] for a in "xyz"])
    quat = {f"uav{i}": _quat(run, i) for i in range(1, n + 1)}
    quat["load"] = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    groups = _groups(run)
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="", library="slung")
        tf_ch = w.register_channel("/tf", MessageEncoding.Protobuf, register_schema(w, FrameTransform))
        sc_ch = w.register_channel("/scene", MessageEncoding.Protobuf, register_schema(w, SceneUpdate))
        sig_ch = {}
        for topic, cols in groups.items():
            schema = {"type": "object", "title": f"slung.{topic}",
                      "properties": {_field(topic, c): {"type": "number"} for c in cols}}
            sid = w.register_schema(f"slung.{topic}", SchemaEncoding.JSONSchema, json.dumps(schema).encode())
            sig_ch[topic] = w.register_channel(f"/{topic}", MessageEncoding.JSON, sid)
        grey, red = Color(r=0.4, g=0.4, b=0.4, a=1.0), Color(r=0.85, g=0.2, b=0.2, a=1.0)
        for k in range(len(t)):
            stamp_ns = int(ns[k])
            for child in pos:
                p, q = pos[child][k], quat[child][k]
                msg = FrameTransform(parent_frame_id="world", child_frame_id=child,
                                     translation=Vector3(x=p[0], y=p[1], z=p[2]),
                                     rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
                msg.timestamp.FromNanoseconds(stamp_ns)
                w.add_message(tf_ch, log_time=stamp_ns, publish_time=stamp_ns, data=msg.SerializeToString())
            up = SceneUpdate()
            for i in range(1, n + 1):
                p, q = pos[f"uav{i}"][k], quat[f"uav{i}"][k]
                e = up.entities.add(frame_id="world", id=f"uav{i}")
                e.timestamp.FromNanoseconds(stamp_ns)
                e.cubes.append(CubePrimitive(pose=Pose(position=Vector3(x=p[0], y=p[1], z=p[2]),
                                                       orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])),
                                             size=Vector3(x=2 * _ARM, y=2 * _ARM, z=0.03), color=red))
                c = up.entities.add(frame_id="world", id=f"cable{i}")
                c.timestamp.FromNanoseconds(stamp_ns)
                pl = pos["load"][k]
                c.lines.append(LinePrimitive(type=LinePrimitive.LINE_STRIP, thickness=0.01, color=grey,
                                             points=[Point3(x=p[0], y=p[1], z=p[2]),
                                                     Point3(x=pl[0], y=pl[1], z=pl[2])]))
            pl = pos["load"][k]
            e = up.entities.add(frame_id="world", id="load")
            e.timestamp.FromNanoseconds(stamp_ns)
            e.spheres.append(SpherePrimitive(pose=Pose(position=Vector3(x=pl[0], y=pl[1], z=pl[2]),
                                                       orientation=Quaternion(w=1.0)),
                                             size=Vector3(x=0.1, y=0.1, z=0.1), color=grey))
            w.add_message(sc_ch, log_time=stamp_ns, publish_time=stamp_ns, data=up.SerializeToString())
            for topic, cols in groups.items():
                rec = {_field(topic, c): float(run.table[c][k]) for c in cols}
                rec = {f: (v if np.isfinite(v) else None) for f, v in rec.items()}  # JSON has no NaN
                w.add_message(sig_ch[topic], log_time=stamp_ns, publish_time=stamp_ns,
                              data=json.dumps(rec).encode())
        w.finish()


def to_rerun(run, path) -> None:
    """Write ``run`` (a :class:`slung.export.RunData`) as a Rerun recording (``.rrd``) at ``path``."""
    rr = _need("rerun")

    t = np.asarray(run.t, float)
    n = run.n
    rec = rr.RecordingStream("slung", recording_id=f"slung-{Path(run.path).name}")
    rec.save(str(path))
    idx = [rr.TimeColumn("sim_time", duration=t)]
    load = np.column_stack([run.table[f"load_{a}"] for a in "xyz"])
    rec.send_columns("world/load", indexes=idx,
                     columns=rr.Transform3D.columns(translation=load, quaternion=np.tile([0, 0, 0, 1.0], (len(t), 1))))
    rec.log("world/load", rr.Points3D([[0.0, 0.0, 0.0]], radii=0.05), static=True)
    for i in range(1, n + 1):
        p = np.column_stack([run.table[f"uav{i}_{a}"] for a in "xyz"])
        rec.send_columns(f"world/uav{i}", indexes=idx,
                         columns=rr.Transform3D.columns(translation=p, quaternion=_quat(run, i)))
        rec.log(f"world/uav{i}", rr.Points3D([[0.0, 0.0, 0.0]], radii=0.08), static=True)
        strips = np.stack([p, load], axis=1)  # (rows, 2, 3): one two-point strip per row
        rec.send_columns(f"world/cable{i}", indexes=idx,
                         columns=rr.LineStrips3D.columns(strips=list(strips)).partition([1] * len(t)))
    for c in run.columns:
        if c == "t":
            continue
        rec.send_columns(f"signals/{c}", indexes=idx, columns=rr.Scalars.columns(scalars=np.asarray(run.table[c], float)))
    rec.flush()
    rec.disconnect()
