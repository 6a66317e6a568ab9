"""The rigid-body load in a scenario: ``load.kind``, ``load.inertia``, ``load.attachments``,
their one-line errors, the logged pose columns, and paper-smooth flown with a centred rigid body."""

import subprocess
import sys

import numpy as np
import pytest

import slung
from slung import scenarios
from slung.errors import ConfigError

J = [[0.02, 0.003, -0.001], [0.003, 0.05, 0.002], [-0.001, 0.002, 0.04]]


@pytest.mark.parametrize("changes, message", [
    ({"load.inertia": J}, 'load.inertia: only applies to load.kind = "rigid"'),
    ({"load.attachments": [[0, 0, 0]] * 3}, 'load.attachments: only applies to load.kind = "rigid"'),
    ({"load.kind": "rigid"}, 'load.inertia: required when load.kind = "rigid"'),
    ({"load.kind": "rigid", "load.inertia": [[1, 0], [0, 1]]}, "load.inertia: must be a 3 x 3 tensor"),
    ({"load.kind": "rigid", "load.inertia": [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]}, "load.inertia: must be symmetric"),
    ({"load.kind": "rigid", "load.inertia": [[1, 0, 0], [0, -1, 0], [0, 0, 1]]},
     "load.inertia: must be positive definite"),
    ({"load.kind": "rigid", "load.inertia": [[1, 0, 0], [0, 1, 0], [0, 0, 3]]},
     "load.inertia: principal moments 1, 1, 3 kg m^2 break the triangle inequality"),
    ({"load.kind": "rigid", "load.inertia": J, "load.attachments": [[0, 0, 0]]},
     "load.attachments: has 1 entries but team.n = 3"),
    ({"load.kind": "rigid", "load.inertia": J, "load.attachments": [[0, 0, 0], [0, 0], [0, 0, 0]]},
     "load.attachments: entry 1: must be a finite 3-vector"),
    ({"load.kind": "rigid", "load.inertia": J, "load.quaternion": [1, 1, 0, 0]}, "load.quaternion: must be a finite unit"),
    ({"load.kind": "rigid", "load.inertia": J, "load.attachments": [[0, 0, -0.5]] * 3},
     "team.cable_length[0]: cable 1 starts"),
    ({"load.kind": "cube"}, "load.kind: must be 'point' or 'rigid'"),
])
def test_bad_load_is_one_line_naming_the_field(changes, message):
    with pytest.raises(ConfigError) as e:
        scenarios.get("paper-smooth").updated(**changes)
    assert str(e.value).startswith(message) and "\n" not in str(e.value)


def test_cli_refuses_a_bad_inertia_with_exit_2(tmp_path):
    """``slung run`` of a file with a 2 x 2 inertia: exit 2, one line ``error: load.inertia: ...``,
    nothing written."""
    sc = scenarios.get("paper-smooth")
    path = tmp_path / "bad.toml"
    path.write_text(sc.to_toml())
    text = path.read_text()
    text = text.replace('[load]\nkind = "point"', '[load]\nkind = "rigid"\ninertia = [[1.0, 0.0], [0.0, 1.0]]', 1)
    assert 'kind = "rigid"' in text
    path.write_text(text)
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "slung.cli", "run", str(path), "--out", str(out)], capture_output=True,
                       text=True)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: load.inertia: must be a 3 x 3 tensor"), p.stderr
    assert not out.exists()


def test_default_load_kind_is_point():
    sc = scenarios.get("paper-smooth")
    assert sc.load.kind == "point" and sc.load.inertia is None and sc.load.attachments is None


@pytest.mark.slow
def test_paper_smooth_with_a_centred_rigid_body_flies_as_the_point_mass():
    """paper-smooth with ``load.kind = "rigid"``, every attachment at the centre and a full
    inertia tensor: every column the point-mass run logs agrees to 1e-9 over 3 s (measured
    7.7e-13 on the development host), the load never turns, and the run logs its pose."""
    base = scenarios.get("paper-smooth").updated(**{"sim.duration": 3.0})
    rig = base.updated(**{"load.kind": "rigid", "load.inertia": J})
    a, b = slung.simulate(base).columns(), slung.simulate(rig).columns()
    assert set(a) < set(b)
    assert set(b) - set(a) == {"load_qw", "load_qx", "load_qy", "load_qz", "load_wx", "load_wy", "load_wz",
                               "load_att_error"}
    for k in a:
        np.testing.assert_allclose(np.asarray(b[k], float), np.asarray(a[k], float), rtol=0, atol=1e-9, err_msg=k)
    np.testing.assert_allclose(b["load_qw"], 1.0, atol=1e-12)
    np.testing.assert_allclose(b["load_att_error"], 0.0, atol=1e-4)  # deg (arccos near 1: ~1e-6 deg resolution)
    for k in ("load_wx", "load_wy", "load_wz"):
        np.testing.assert_allclose(b[k], 0.0, atol=1e-12)


@pytest.mark.slow
def test_a_batch_of_rigid_trials_agrees_with_single_runs():
    """Three plank trials of different load masses in one batched (vmap-ed) program: each agrees
    with its own single run to 1e-9 in every column (measured 3.8e-13), as point-mass batches do."""
    from slung.sim import Runner, simulate

    sc = scenarios.get("plank").updated(**{"sim.duration": 2.0})
    trials = [sc, sc.updated(**{"load.mass": 1.1}), sc.updated(**{"load.mass": 0.9})]
    res = Runner(sc).run_batch(trials, keep_rows=True)
    for tr, r in zip(trials, res):
        assert r.status == "ok"
        a, b = r.columns(), simulate(tr).columns()
        for k in b:
            np.testing.assert_allclose(a[k], b[k], rtol=0, atol=1e-9, err_msg=k)
    assert res[1].metrics["load_att_error"]["all"]["max"] != res[2].metrics["load_att_error"]["all"]["max"]
