"""The geometric controller for a rigid-body load (``controller.law = "geometric-rigid"``, Lee 2018):
its refusals, the hover equilibrium in closed form, its reduction to the point-mass geometric
controller with every attachment at the centre, and ``plank`` flown with it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import slung
from slung import scenarios
from slung.errors import ConfigError
from slung.sim import build

LAW = {"controller.law": "geometric-rigid"}
J = [[0.02, 0.003, -0.001], [0.003, 0.05, 0.002], [-0.001, 0.002, 0.04]]


def test_refuses_a_point_mass():
    sc = scenarios.get("paper-smooth").updated(**LAW, **{"sim.duration": 0.01})
    with pytest.raises(ConfigError, match=r'^controller.law: "geometric-rigid" flies a rigid-body load'):
        slung.simulate(sc)


def test_refuses_a_constrained_allocation():
    sc = scenarios.get("plank").updated(**LAW, **{"allocation.method": "qp", "sim.duration": 0.01})
    with pytest.raises(ConfigError, match=r'^allocation.method: the geometric-rigid controller takes'):
        slung.simulate(sc)


def test_refuses_attachments_on_a_line():
    line = [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0], [-0.25, 0.0, 0.0], [0.25, 0.0, 0.0]]
    above = [[r[0], r[1] + 0.1 * (-1) ** i, 0.99] for i, r in enumerate(line)]
    sc = scenarios.get("plank").updated(**LAW, **{"load.attachments": line, "team.position": above,
                                                  "sim.duration": 0.01})
    with pytest.raises(ConfigError, match=r"^load.attachments: the geometric-rigid controller needs"):
        slung.simulate(sc)


@pytest.mark.parametrize("field, value, message", [
    ("gains.geometric_rigid.k_q", -1.0, "gains.geometric_rigid.k_q: gains must be non-negative"),
    ("gains.geometric_rigid.k_R", [1.0, float("nan"), 1.0], "gains.geometric_rigid.k_R: must be finite"),
    ("gains.geometric_rigid.k_x", [1.0, 1.0], "gains.geometric_rigid.k_x: must be a 3-vector"),
    ("gains.geometric_rigid.spread", "equal", "gains.geometric_rigid.spread: "),
])
def test_gains_are_validated_in_one_line(field, value, message):
    with pytest.raises(ConfigError) as err:
        scenarios.get("plank").updated(**{field: value})
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


@pytest.mark.parametrize("seed", range(3))
def test_grasp_pinv_is_the_min_norm_wrench_split(seed):
    """f0 + P' (P P')^-1 (W - P f0) with :func:`slung.control.grasp_pinv` is
    :func:`slung.control.wrench_allocation`'s split (1e-12 N), and P' (P P')^-1 is numpy's
    pseudo-inverse of the grasp matrix (1e-12)."""
    from slung.control import grasp_pinv, wrench_allocation

    rng = np.random.default_rng(seed)
    n = 5  # one shape: one compiled program for every seed
    r, f0 = rng.normal(scale=0.5, size=(n, 3)), rng.normal(size=(n, 3))
    F, M = rng.normal(size=3) * 5, rng.normal(size=3)
    Pp = grasp_pinv(r)
    P = np.zeros((6, 3 * n))
    for i, ri in enumerate(r):
        P[:3, 3 * i:3 * i + 3] = np.eye(3)
        P[3:, 3 * i:3 * i + 3] = [[0, -ri[2], ri[1]], [ri[2], 0, -ri[0]], [-ri[1], ri[0], 0]]
    np.testing.assert_allclose(Pp, np.linalg.pinv(P), rtol=0, atol=1e-12)
    f = f0 + (Pp @ (np.r_[F, M] - P @ f0.ravel())).reshape(n, 3)
    ref = np.asarray(jax.jit(wrench_allocation)(jnp.array(F), jnp.array(M), jnp.array(r), jnp.array(f0)))
    np.testing.assert_allclose(f, ref, rtol=0, atol=1e-12)


def _hover(spread):
    return scenarios.get("plank").updated(**LAW, **{
        "reference.kind": "hover", "reference.warp": 0.0, "load.pose": {"yaw": 0.0},
        "gains.geometric_rigid.spread": spread, "allocation.method": "min-norm", "allocation.weight": 1e9,
        "sim.duration": 0.01})


def _at_start(sc, method="desired_wrench"):
    """The controller (or its wrench steps) at the scenario's start, t = 0, jitted."""
    b = build(sc)
    ref = b.reference.derivatives(jnp.asarray(0.0), b.ref)
    fn = getattr(b.controller, method) if method else b.controller
    return jax.tree_util.tree_map(np.asarray, jax.jit(fn)(jnp.asarray(0.0), b.state0, ref, b.control, b.memory0))


def _closed_form_split(sc):
    """The point-mass min-norm split of weight w along the start's directions a_i at hover:
    t_i = lambda [(e3 - a_iz a_i)/w + a_iz a_i], lambda = -m_L g / sum_i [(1 - a_iz^2)/w + a_iz^2]."""
    x, r = np.asarray(sc.team.position), np.asarray(sc.load.attachments)
    a = (r - x) / np.linalg.norm(r - x, axis=1, keepdims=True)
    w, az, g = float(sc.allocation.weight), a[:, 2:3], float(sc.sim.gravity)
    lam = -sc.load.mass * g / np.sum((1 - az**2) / w + az**2)
    return lam * ((np.array([0, 0, 1.0]) - az * a) / w + az * a)


@pytest.mark.parametrize("spread", ["min-norm", "allocation"])
def test_hover_with_zero_error_balances_the_weight_in_closed_form(spread):
    """plank at hover, level, at rest, cables at their initial directions a_i: the desired cable
    forces on the load f_i sum to m_L g e3 and their moments about the centre to zero (1e-12 N,
    N m), the desired moment is zero, and each force is the closed form. ``min-norm`` (the
    paper's): f_i = m_L g e3 / n (the corners are symmetric about the centre). ``allocation``
    with the point-mass min-norm split (:func:`_closed_form_split`), whose moments cancel by the
    rectangle's mirror symmetry, so the grasp matrix leaves it alone."""
    sc = _hover(spread)
    F_d, M_d, f = _at_start(sc)
    g, n = float(sc.sim.gravity), 4
    r = np.asarray(sc.load.attachments)
    np.testing.assert_allclose(F_d, [0.0, 0.0, g], rtol=0, atol=1e-12)
    np.testing.assert_allclose(M_d, 0.0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(f.sum(0), [0.0, 0.0, g], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.cross(r, f).sum(0), 0.0, rtol=0, atol=1e-12)
    expect = np.tile([0.0, 0.0, g / n], (n, 1)) if spread == "min-norm" else -_closed_form_split(sc)
    np.testing.assert_allclose(f, expect, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_hover_thrust_holds_each_uav_and_its_cable():
    """The whole law at the same hover (``allocation`` spread, weight 1e9, so each cable keeps
    its direction to 1e-9 rad): the cable direction error is zero and each UAV's thrust vector
    holds its own weight and its cable's pull, u_i = m_i g e3 - t_i (1e-7 N: the 1e-9 direction
    error times the cable gain's m_i l_i k_q = 50 N), f_i = |u_i| for a UAV at R_d(u_i)."""
    sc = _hover("allocation")
    u, _, out = _at_start(sc, None)
    t = _closed_form_split(sc)
    np.testing.assert_allclose(out.t_d, t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.extra.e_q, 0.0, atol=1e-8)
    np.testing.assert_allclose(out.extra.u, 0.5 * float(sc.sim.gravity) * np.array([0, 0, 1.0]) - t, rtol=0,
                               atol=1e-7)


def _centred(sc):
    return sc.updated(**{"load.kind": "rigid", "load.inertia": J})


@pytest.mark.slow
def test_with_every_attachment_at_the_centre_it_is_the_point_mass_geometric_controller():
    """paper-smooth, 1 s: the point-mass geometric controller on the point mass against this
    controller on a rigid body with every attachment at the centre and a full inertia tensor. The
    grasp matrix then has no moment rows, the split is the point-mass one, and every attachment
    acceleration is the load's, so the two laws are the same expressions in a different order of
    operations; the plants agree to 1e-9 (``tests/test_rigid_config.py``). Every column the
    point-mass run logs agrees to 1e-9 (positions m, forces N, torques N m; measured
    3.5e-12 on the development host), a tolerance a wrong feed-forward term would exceed by orders."""
    base = scenarios.get("paper-smooth").updated(**{"sim.duration": 1.0})
    a = slung.simulate(base.updated(**{"controller.law": "geometric"})).columns()
    b = slung.simulate(_centred(base).updated(**LAW)).columns()
    assert set(a) < set(b)
    for k in a:
        np.testing.assert_allclose(np.asarray(b[k], float), np.asarray(a[k], float), rtol=0, atol=1e-9, err_msg=k)
    np.testing.assert_allclose(b["load_qw"], 1.0, atol=1e-12)


@pytest.mark.slow
def test_plank_tracks_position_and_attitude():
    """``plank`` (14 s: a 0.5 m circle after a 4 s smooth start, a 45 deg yaw turn from 6 to
    10 s) flown by this controller: status ok, no slack cable, no desired cable pointing up; after
    the smooth start the position error stays under 1 cm and the attitude error under 2 deg
    (measured on the development host: 6.3 um and 0.050 deg, against 0.44 mm and 0.95 deg for the
    pose controller), and the plank did turn 45 deg."""
    r = slung.simulate(scenarios.get("plank").updated(**LAW))
    m = r.metrics
    assert r.status == "ok"
    assert m["slack"]["events"] == 0 and m["alloc_infeasible"] == 0
    assert m["load_error"]["steady"]["max"] < 0.01
    assert m["load_att_error"]["steady"]["max"] < 2.0
    c = r.columns()
    yaw = np.degrees(2 * np.arctan2(c["load_qz"][-1], c["load_qw"][-1]))
    assert abs(yaw - 45.0) < 2.0
    assert isinstance(r.log.extra, slung.control.RigidGeometricSignals)
