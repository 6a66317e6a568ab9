"""MCAP (Foxglove) and Rerun logs of a real run, each read back with its own library and
compared with the Parquet rows."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

import slung
from slung.cli import main

mcap_reader = pytest.importorskip("mcap.reader")
mcap_decoder = pytest.importorskip("mcap_protobuf.decoder")
rr = pytest.importorskip("rerun")

TOL = 1e-9


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.4})
    slung.simulate(sc, out=d)
    return d


@pytest.fixture(scope="module")
def rows(run_dir):
    tab = pq.read_table(run_dir / "trajectory.parquet")
    return {c: tab.column(c).to_numpy() for c in tab.column_names}


def _n(rows):
    n = 0
    while f"uav{n + 1}_x" in rows:
        n += 1
    return n


def test_mcap_reads_back_with_foxglove_schemas(run_dir, rows):
    r = CliRunner().invoke(main, ["export", str(run_dir), "--format", "mcap"])
    assert r.exit_code == 0, r.output
    path = run_dir / "trajectory.mcap"
    n, T = _n(rows), len(rows["t"])
    tf: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = mcap_reader.make_reader(fh, decoder_factories=[mcap_decoder.DecoderFactory()])
        summary = reader.get_summary()
        schemas = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        assert schemas["/tf"] == "foxglove.FrameTransform" and schemas["/scene"] == "foxglove.SceneUpdate"
        for _, ch, msg, dec in reader.iter_decoded_messages(topics=["/tf"]):
            tr, q = dec.translation, dec.rotation
            assert dec.parent_frame_id == "world"
            assert dec.timestamp.ToNanoseconds() == msg.log_time
            tf.setdefault(dec.child_frame_id, []).append((msg.log_time, tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w))
        scene = [dec for _, _, _, dec in reader.iter_decoded_messages(topics=["/scene"])]
        fh.seek(0)
        plain = mcap_reader.make_reader(fh)
        cable1 = [json.loads(m.data) for _, _, m in plain.iter_messages(topics=["/cable1"])]
    assert set(tf) == {f"uav{i}" for i in range(1, n + 1)} | {"load"}
    for i in range(1, n + 1):
        a = np.asarray(tf[f"uav{i}"])
        assert len(a) == T
        np.testing.assert_allclose(a[:, 0] * 1e-9, rows["t"], rtol=0, atol=TOL)
        want = np.column_stack([rows[f"uav{i}_{c}"] for c in ("x", "y", "z", "qx", "qy", "qz", "qw")])
        np.testing.assert_allclose(a[:, 1:], want, rtol=0, atol=TOL)
    load = np.asarray(tf["load"])
    np.testing.assert_allclose(load[:, 1:4], np.column_stack([rows[f"load_{c}"] for c in "xyz"]), rtol=0, atol=TOL)
    assert len(scene) == T
    ids = {e.id for e in scene[-1].entities}
    assert ids == {f"uav{i}" for i in range(1, n + 1)} | {f"cable{i}" for i in range(1, n + 1)} | {"load"}
    line = next(e for e in scene[-1].entities if e.id == "cable1").lines[0]
    assert [line.points[1].x, line.points[1].y, line.points[1].z] == pytest.approx(
        [rows["load_x"][-1], rows["load_y"][-1], rows["load_z"][-1]], abs=TOL)
    np.testing.assert_allclose([m["tension"] for m in cable1], rows["cable1_tension"], rtol=0, atol=TOL)
    np.testing.assert_allclose([m["tension_ref"] for m in cable1], rows["cable1_tension_ref"], rtol=0, atol=TOL)


def _rerun_series(path):
    """(entity, component) -> (times in s, values) from the .rrd's chunks, read with rerun."""
    out: dict = {}
    for ch in rr.chunk.RrdReader(str(path)).stream().to_chunks():
        if ch.is_static:
            continue
        rb = ch.to_record_batch()
        t = rb.column("sim_time").cast("int64").to_numpy() * 1e-9
        for name in rb.schema.names:
            if ":" in name:
                vals = [v for v in rb.column(name).to_pylist()]
                prev = out.get((str(ch.entity_path), name), ([], []))
                out[(str(ch.entity_path), name)] = (list(prev[0]) + list(t), prev[1] + vals)
    return out


def test_rerun_reads_back(run_dir, rows):
    r = CliRunner().invoke(main, ["export", str(run_dir), "--format", "rerun"])
    assert r.exit_code == 0, r.output
    s = _rerun_series(run_dir / "trajectory.rrd")
    n = _n(rows)
    # every logged column as a float64 series: poses and tensions to 1e-9
    for col in [f"uav{i}_{c}" for i in range(1, n + 1) for c in ("x", "y", "z", "qw", "qx", "qy", "qz")] + \
               [f"cable{i}_tension" for i in range(1, n + 1)] + ["load_x", "load_y", "load_z"]:
        t, v = s[(f"/signals/{col}", "Scalars:scalars")]
        order = np.argsort(t, kind="stable")
        np.testing.assert_allclose(np.asarray(t)[order], rows["t"], rtol=0, atol=TOL)
        np.testing.assert_allclose(np.asarray([x[0] for x in v])[order], rows[col], rtol=0, atol=TOL, err_msg=col)
    # the 3-D transforms are Rerun's float32 types: equal to float32 rounding
    t, v = s[("/world/uav1", "Transform3D:translation")]
    got = np.asarray([x[0] for x in v])[np.argsort(t, kind="stable")]
    want = np.column_stack([rows[f"uav1_{c}"] for c in "xyz"])
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


def test_unknown_format_names_the_choices(run_dir):
    r = CliRunner().invoke(main, ["export", str(run_dir), "--format", "bag"])
    assert r.exit_code == 2 and "--format: must be one of mat, csv, mcap, rerun" in r.output
