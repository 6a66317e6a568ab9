"""The rigid-body load's pose controller: the wrench allocation's oracles, its refusals, and the
``plank`` scenario's tracking figures."""

import json
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

from slung import scenarios
from slung.control import wrench_allocation, yaw_profile
from slung.errors import ConfigError


def _grasp(rho):
    n = len(rho)
    G = np.zeros((6, 3 * n))
    for i, r in enumerate(rho):
        G[:3, 3 * i:3 * i + 3] = np.eye(3)
        G[3:, 3 * i:3 * i + 3] = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    return G


@pytest.mark.parametrize("seed", range(4))
def test_wrench_allocation_gives_the_wrench_nearest_the_nominal(seed):
    """The forces give the asked wrench (sum f_i = F, sum rho_i x f_i = M, 1e-10) and are the
    dense least-squares nearest point to the nominal f0 on that affine set (1e-10)."""
    rng = np.random.default_rng(seed)
    n = 4 + seed
    rho = rng.normal(scale=0.5, size=(n, 3))
    f0 = rng.normal(size=(n, 3))
    F, M = rng.normal(size=3) * 5, rng.normal(size=3)
    f = np.asarray(wrench_allocation(jnp.array(F), jnp.array(M), jnp.array(rho), jnp.array(f0)))
    np.testing.assert_allclose(f.sum(0), F, atol=1e-10)
    np.testing.assert_allclose(np.cross(rho, f).sum(0), M, atol=1e-10)
    G = _grasp(rho)
    dense = f0.ravel() + np.linalg.pinv(G) @ (np.r_[F, M] - G @ f0.ravel())
    np.testing.assert_allclose(f.ravel(), dense, atol=1e-10)


def test_yaw_profile_is_a_smooth_turn():
    """0 before the start, the full angle after it, half way at the middle, flat at both ends."""
    yaw = jnp.array([np.pi / 4, 6.0, 4.0])
    assert float(yaw_profile(5.0, yaw)) == 0.0
    np.testing.assert_allclose(float(yaw_profile(8.0, yaw)), np.pi / 8, rtol=1e-14)
    np.testing.assert_allclose(float(yaw_profile(11.0, yaw)), np.pi / 4, rtol=1e-14)


def test_pose_controller_refuses_a_point_mass():
    from slung.sim import simulate

    sc = scenarios.get("paper-smooth").updated(**{"controller.law": "pose", "sim.duration": 0.01})
    with pytest.raises(ConfigError, match=r'^controller.law: "pose" flies a rigid-body load'):
        simulate(sc)


def test_pose_controller_refuses_centred_attachments():
    from slung.sim import simulate

    line = [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0], [-0.25, 0.0, 0.0], [0.25, 0.0, 0.0]]  # all on the x axis
    above = [[r[0], r[1] + 0.1 * (-1) ** i, 0.99] for i, r in enumerate(line)]
    sc = scenarios.get("plank").updated(**{"load.attachments": line, "team.position": above, "sim.duration": 0.01})
    with pytest.raises(ConfigError, match=r"^load.attachments: the pose controller needs attachment points"):
        simulate(sc)


@pytest.mark.slow
def test_slung_run_plank_tracks_position_and_attitude(tmp_path):
    """``slung run plank`` exits 0; after the smooth start (sim.settle_time = 4 s) the load's
    position error stays under 1 cm and its attitude error under 2 deg through the 45 deg yaw
    turn (measured on the development host: 0.44 mm and 0.95 deg), with no slack cable; the
    trajectory carries the pose columns."""
    out = tmp_path / "plank"
    p = subprocess.run([sys.executable, "-m", "slung.cli", "run", "plank", "--out", str(out)], capture_output=True,
                       text=True)
    assert p.returncode == 0, p.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok"
    assert m["load_error"]["steady"]["max"] < 0.01
    assert m["load_att_error"]["steady"]["max"] < 2.0
    assert m["slack"]["events"] == 0
    import pyarrow.parquet as pq

    cols = pq.read_schema(out / "trajectory.parquet").names
    for c in ("load_qw", "load_qx", "load_qy", "load_qz", "load_wx", "load_wy", "load_wz", "load_att_error"):
        assert c in cols
    t = pq.read_table(out / "trajectory.parquet", columns=["t", "load_qw", "load_qz"]).to_pandas()
    yaw = np.degrees(2 * np.arctan2(t["load_qz"].to_numpy(), t["load_qw"].to_numpy()))
    assert abs(yaw[-1] - 45.0) < 2.0  # the plank did turn
    # the video draws each cable to its attachment point: every drawn cable is 1 m long (1e-6)
    from slung._rundir import load_run
    from slung.video import _attachment_ends

    run = load_run(out)
    xL = np.stack([run.table[f"load_{c}"] for c in "xyz"], -1)
    ends = _attachment_ends(run, xL)
    x = np.stack([np.stack([run.table[f"uav{i}_{c}"] for c in "xyz"], -1) for i in range(1, 5)], 1)
    np.testing.assert_allclose(np.linalg.norm(ends - x, axis=-1), 1.0, atol=1e-6)


@pytest.mark.slow
def test_certify_on_a_rigid_scenario_says_it_is_for_the_point_mass(tmp_path):
    """``slung certify plank`` certifies and says, in one line, that the certificate is the
    point-mass model's."""
    p = subprocess.run([sys.executable, "-m", "slung.cli", "certify", "plank", "--json", str(tmp_path / "c.json")],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    notes = [ln for ln in p.stderr.splitlines() if "point-mass model" in ln]
    assert notes == ['note: load.kind = "rigid": the certificate is for the point-mass model (the same mass at '
                     'the centre, no attitude)']


@pytest.mark.slow
def test_box_failure_survivors_keep_the_pose():
    """``box-failure``: a 6-cable box loses cable 1 at 8 s (detected at 8.1 s). Measured on the
    development host: before the release 0.1 mm and 0.01 deg; after it a transient of 5.2 cm and
    9.3 deg; over the last 3 s 1.2 cm and 2.2 deg; the allocation never flags the pose as
    infeasible. Asserted: status ok; before the release under 1 mm and 0.1 deg; the released
    cable carries nothing after 8 s; the last 3 s under 2 cm and 3 deg; no infeasible step."""
    from slung.sim import simulate

    r = simulate(scenarios.get("box-failure"))
    assert r.status == "ok"
    c = r.columns()
    t = c["t"]
    e = np.linalg.norm(np.stack([c[f"load_{a}"] - c[f"load_ref_{a}"] for a in "xyz"], -1), axis=-1)
    before, late = (t >= 4) & (t < 8), t >= 13
    assert e[before].max() < 1e-3 and c["load_att_error"][before].max() < 0.1
    assert np.all(c["cable1_tension"][t > 8.0] == 0.0)
    assert e[late].max() < 0.02 and c["load_att_error"][late].max() < 3.0
    assert not np.any(c["alloc_infeasible"] > 0.5)
