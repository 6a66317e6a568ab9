"""Plug-in points: registries, user controllers and allocations, the typed log, batching, streaming."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import slung
from slung import allocation
from slung.control import ControlOut, Hierarchical, PAPER
from slung.dynamics import Inputs

from _fixtures import rows_to_rounding

DATA = Path(__file__).parent / "data" / "rows_reference.npz"  # tests/data/record_rows.py
FIRST = Path(__file__).parent / "data" / "rows_before_plugins.npz"


def _short(name="paper-smooth", T=0.2, **changes):
    return slung.scenarios.get(name).updated(**{"sim.duration": T, **changes})


def _rows(r):
    return {**r.columns(), **{f"dist_{k}": v for k, v in r.disturbances().items()}}


@pytest.mark.parametrize("name", ["paper-smooth", "paper"])
def test_rows_match_the_recorded_reference_to_rounding(name):
    """With every option at its default, the first 200 rows (every column, and the certification
    signals) equal the recorded reference rows to rounding. The rows were recorded on an Intel
    host; XLA's CPU code, and so the rounding, differs by host and by XLA option (see
    docs/reproducibility.md). Tolerance (``_fixtures.rows_to_rounding``): 1e-12 of the quantity's
    largest value plus a floor of 1e-15 (1e-10 N s on located impulses, 1e-13 m on length
    errors). Measured on an AMD EPYC (AVX2, and with XLA_FLAGS=--xla_cpu_max_isa=SSE4_2), with and
    without slung's XLA options: at most 0.19 of it (0.22 for the rows of the first opened
    simulator, below); a rerun on one host is bit for bit (below)."""
    ref = np.load(DATA)
    r = slung.simulate(_short(name))
    recorded = [k.split("/", 1)[1] for k in ref.files if k.startswith(name + "/") and "/dist_" not in k]
    assert len(recorded) == 101 and set(recorded) == set(r.columns())
    assert rows_to_rounding(_rows(r), ref, name + "/") < 1


@pytest.mark.parametrize("name", ["paper-smooth", "paper"])
def test_a_rerun_on_this_host_is_bit_for_bit(name):
    """On one host the rows are bit for bit: a second run, compiled afresh (the in-memory programs
    dropped), equals the first in every column and every metric but the timings."""
    from slung.sim import _program as S

    a = slung.simulate(_short(name))
    programs, S._PROGRAMS = S._PROGRAMS, type(S._PROGRAMS)()
    try:
        b = slung.simulate(_short(name))
    finally:
        S._PROGRAMS = programs
    ca, cb = _rows(a), _rows(b)
    assert ca.keys() == cb.keys() and all(np.array_equal(ca[k], cb[k]) for k in ca)
    timing = ("wall_time", "compile_time", "real_time_factor", "steps_per_s")
    assert {k: v for k, v in a.metrics.items() if k not in timing} == \
        {k: v for k, v in b.metrics.items() if k not in timing}


@pytest.mark.parametrize("name", ["paper-smooth", "paper"])
def test_rows_match_the_first_opened_simulator_to_rounding(name):
    """The rows recorded before the simulator was opened up still hold to rounding. They were bit
    for bit until the projection and impulse passes of a plant step became one loop (one compiled
    LCP instead of three), which moved rounding: measured worst, 1e-13 relative in torques and
    6.6e-12 N s in ``paper``'s located taut impulses (1e-7 of their largest). Tolerance as above."""
    ref = np.load(FIRST)
    r = slung.simulate(_short(name))
    recorded = [k.split("/", 1)[1] for k in ref.files if k.startswith(name + "/") and "/dist_" not in k]
    assert len(recorded) == 100
    assert rows_to_rounding(_rows(r), ref, name + "/") < 1


def test_log_layout_comes_from_the_traced_step():
    """The row log is a typed Log whose leaves have the shapes of one traced step's row."""
    r = slung.simulate(_short(T=0.01))
    assert isinstance(r.log, slung.Log)
    assert r.log.state.x.shape == (10, 3, 3) and r.log.f.shape == (10, 3) and r.log.x_Ld.shape == (10, 3)
    assert r.log.extra.chi.shape == (10, 36)
    np.testing.assert_array_equal(r.log["state"].x_L, r.log.state.x_L)


def _my_split(F, team):
    """Equal shares along the nominal directions plus the remainder spread evenly: sums to F."""
    n = team.a.shape[0]
    base = (team.m_L * team.g / n) * team.a
    return base + (F - jnp.sum(base, 0)) / n


def test_registered_allocation_is_a_valid_config_name(tmp_path):
    """register_allocation makes allocation.method valid in a TOML file; the run uses it, and its
    rows equal passing the function directly."""
    slung.register_allocation("test-even-remainder", _my_split, replace=True)
    sc = _short(T=0.3, **{"allocation.method": "test-even-remainder"})
    path = tmp_path / "c.toml"
    path.write_text(sc.to_toml())
    r1 = slung.simulate(slung.load_scenario(path))
    r2 = slung.simulate(_short(T=0.3), allocation=_my_split)
    np.testing.assert_array_equal(r1.log.t_d, r2.log.t_d)
    # the split differs from the paper's: agent 1 no longer holds the fixed vector
    r0 = slung.simulate(_short(T=0.3))
    assert np.abs(r1.log.t_d[-1, 0] - r0.log.t_d[-1, 0]).max() > 1e-4


@pytest.mark.parametrize("method", ["paper", "min-norm",
                                    pytest.param("qp", marks=pytest.mark.slow),
                                    pytest.param("min-thrust", marks=pytest.mark.slow)])
def test_every_allocation_sums_to_the_demanded_force_in_closed_loop(method, monkeypatch):
    """docs/howto/allocations.md: every built-in allocation gives sum t_i = F exactly, tested to 1e-12 in
    closed loop. The demanded force F = -u_L is read where the controller hands it to the
    allocation (a host callback, in a program compiled here and never kept), and compared with
    the logged desired cable forces of the same step: |sum t_i - F| <= 1e-12 max |F| on each of
    the 300 steps of paper-smooth. Measured: 5.5e-17 N (paper) and 4.4e-16 N (qp), |F| 2.2 N."""
    from slung import _program_cache
    from slung.control import _hierarchical as H
    from slung.sim import _program as S

    demanded = []
    real = H.allocation_layer

    def spy(allocate, load, team, ref=None):
        jax.debug.callback(lambda F: demanded.append(np.asarray(F)), -load.u_L, ordered=True)
        return real(allocate, load, team, ref)

    monkeypatch.setattr(H, "allocation_layer", spy)
    monkeypatch.setattr(S, "_PROGRAMS", type(S._PROGRAMS)())  # compile here, and keep nothing
    monkeypatch.setattr(S, "_LAYOUTS", {})
    monkeypatch.setattr(_program_cache, "path_for", lambda *a: None)
    r = slung.simulate(_short(T=0.3, **{"allocation.method": method}))
    assert r.status == "ok"
    F, total = np.stack(demanded), np.asarray(r.log.t_d).sum(1)
    assert F.shape == total.shape == (300, 3)
    assert np.abs(F).max() > 1.0  # a real demand (the load's weight, 2.2 N)
    assert np.abs(total - F).max() <= 1e-12 * np.abs(F).max(), np.abs(total - F).max()


def test_unknown_plugin_name_is_a_one_line_error_listing_choices():
    with pytest.raises(slung.ConfigError) as e:
        _short(**{"allocation.method": "nope"})
    msg = str(e.value)
    assert msg.startswith("allocation.method: unknown 'nope'") and "paper" in msg and "min-norm" in msg
    assert "\n" not in msg
    for field in ("controller.law", "gains.attitude.law", "sim.cables"):
        with pytest.raises(slung.ConfigError, match=f"^{field}: unknown 'zz'"):
            _short(**{field: "zz"})


def test_swap_one_layer_alone():
    """Replacing only the attitude law (here: the paper's law with doubled K_d, a user function)
    changes the torques and keeps tracking; the other layers are untouched at t = 0."""
    from slung.control import attitude_torque

    def stiff(q, w, q_d, w_d, dw_d, J, gains):
        return attitude_torque(q, w, q_d, w_d, gains._replace(Kd=2 * gains.Kd))

    base = slung.simulate(_short(T=0.5))
    r = slung.simulate(_short(T=0.5), attitude=stiff)
    assert r.status == "ok"
    np.testing.assert_array_equal(r.log.f[0], base.log.f[0])  # same thrust at the first row
    assert np.abs(r.log.tau[1:] - base.log.tau[1:]).max() > 0
    # bound 1.5 x the measured 1.353 mm (scripts/closed_loop_bounds.py, AMD EPYC)
    assert r.metrics["load_error"]["all"]["max"] < 2.1e-3


def test_user_controller_plain_function_hovers():
    """A user controller (plain function, the paper's params) that ignores the reference: static
    cable forces from the 3 x 3 statics sum T_i a_i = -m_L g e3, plus a PD law on each UAV. The
    UAVs start level and must tilt to their equilibrium attitudes, so the load moves a little: it
    stays within 5 mm of rest (an equal split of the weight instead moves it 3.4 cm) and every
    cable stays taut."""
    from slung.control import attitude_torque, desired_attitude

    x_home = jnp.asarray(_short().team.position)

    def hold(t, s, ref, p, mem):
        T = jnp.linalg.solve(p.team.a.T, -p.m_L * p.g * jnp.array([0, 0, 1.0]))
        t_d = T[:, None] * p.team.a
        u = p.m[:, None] * p.g * jnp.array([0, 0, 1.0]) - t_d - 8.0 * (s.x - x_home) - 4.0 * s.v
        f = jnp.linalg.norm(u, axis=-1)
        tau = attitude_torque(s.q, s.w, desired_attitude(u / f[:, None]), jnp.zeros_like(s.w), p.gains)
        return Inputs(f, tau, jnp.zeros_like(s.x), jnp.zeros(3)), mem, ControlOut(s.x_L * 0, x_home, t_d)

    r = slung.simulate(_short(T=1.0), controller=hold)
    assert r.status == "ok"
    assert np.abs(r.log.state.x_L).max() < 5e-3
    assert r.metrics["tension"]["min"] > 0.1
    with pytest.raises(ValueError, match="^controller:"):
        r.disturbances()  # certification needs the paper controller's signals


def test_registered_controller_is_selected_by_name():
    """A Hierarchical with a user load layer registered as controller.law; 'paper' is the default."""
    from slung.control import load_law

    def softer(ref, s, p, mem, accel=None, sign=1.0):
        return load_law(ref, s, p._replace(gains=p.gains._replace(kpL=0.5 * p.gains.kpL)), mem, accel, sign)

    slung.register_controller("test-softer-load", Hierarchical(load=softer), replace=True)
    r = slung.simulate(_short(T=0.3, **{"controller.law": "test-softer-load"}))
    r0 = slung.simulate(_short(T=0.3))
    assert r.status == "ok"
    assert np.abs(r.log.f[1:] - r0.log.f[1:]).max() > 0
    assert slung.build(_short()).controller == PAPER.specialise(_short(), allocate=allocation.paper,
                                                               attitude=slung.control.QUATERNION)


def test_batch_of_one_equals_simulate_bit_for_bit():
    sc = _short(T=0.3)
    r = slung.simulate(sc)
    (b,) = slung.Runner(sc).run_batch([sc], keep_rows=True)
    assert b.status == r.status
    for x, y in zip(jax.tree_util.tree_leaves(r.log), jax.tree_util.tree_leaves(b.log)):
        np.testing.assert_array_equal(x, y)
    assert b.metrics == {**r.metrics, "wall_time": b.metrics["wall_time"], "compile_time": b.metrics["compile_time"],
                         "real_time_factor": b.metrics["real_time_factor"], "steps_per_s": b.metrics["steps_per_s"]}


def test_batch_lanes_are_independent():
    """Four trials in one program (different gains, masses, duration, gravity): each lane's
    metrics equal its own simulate() run; a lane that diverges does not disturb the others."""
    base = _short(T=0.3)
    trials = [base, base.updated(**{"gains.load.kp": [4.0] * 3, "load.mass": 0.3}),
              base.updated(**{"sim.gravity": 1e300}), base.updated(**{"sim.duration": 0.2})]
    out = slung.Runner(base).run_batch(trials)
    assert [o.status for o in out] == ["ok", "ok", "diverged", "ok"]
    assert out[2].t_fail == 0.0 and out[2].log is None
    for sc, o in zip(trials, out):
        m = slung.simulate(sc).metrics
        assert o.metrics["steps"] == m["steps"] and o.status == m["status"]
        if m["steps"]:
            for key in ("load_error", "uav_error"):
                for part in ("transient", "all"):
                    for stat in ("max", "rms"):
                        np.testing.assert_allclose(o.metrics[key][part][stat], m[key][part][stat], rtol=1e-9)
            np.testing.assert_allclose(o.metrics["tension"]["min"], m["tension"]["min"], rtol=1e-9)


def test_batch_rejects_a_static_change():
    with pytest.raises(slung.ConfigError, match="^scenario: differs .* static"):
        slung.Runner(_short()).run_batch([_short(**{"sim.cables": "rigid"})])


def test_log_every_keeps_rows_and_metrics_use_every_step():
    """log_every = 7: every 7th row of the full run, bit for bit; metrics identical."""
    full = slung.simulate(_short(T=0.25))
    thin = slung.simulate(_short(T=0.25, **{"sim.log_every": 7}))
    for x, y in zip(jax.tree_util.tree_leaves(full.log), jax.tree_util.tree_leaves(thin.log)):
        np.testing.assert_array_equal(np.asarray(x)[::7], y)
    keep = lambda m: {k: v for k, v in m.items() if k not in ("wall_time", "real_time_factor", "steps_per_s",
                                                               "compile_time")}
    assert keep(full.metrics) == keep(thin.metrics)


def test_metrics_from_scan_match_rows():
    """The in-scan accumulators agree with the same figures recomputed from the rows (1e-12)."""
    r = slung.simulate(_short("paper", T=0.5))
    m, lg = r.metrics, r.log
    err = np.linalg.norm(lg.state.x_L - lg.x_Ld, axis=-1)
    np.testing.assert_allclose(m["load_error"]["all"]["max"], err.max(), rtol=1e-12)
    np.testing.assert_allclose(m["load_error"]["all"]["rms"], np.sqrt(np.mean(err**2)), rtol=1e-12)
    slack = lg.T <= 1e-9
    assert m["slack"]["events"] == int((slack[1:] & ~slack[:-1]).sum() + slack[0].sum())
    assert m["taut_events"]["count"] == int(lg.events.sum()) > 0
    np.testing.assert_allclose(m["thrust"]["peak"], lg.f.max(), rtol=0)
    np.testing.assert_allclose(m["tension"]["min"], lg.T.min(), rtol=0)


@pytest.mark.slow
def test_streamed_rows_equal_saved_rows(tmp_path):
    """simulate(out=dir) streams row groups to trajectory.parquet; the file equals Result.save's,
    and metrics.json and config.toml are written."""
    import pyarrow.parquet as pq

    sc = _short(T=4.5)
    r = slung.simulate(sc, out=tmp_path / "s", chunks=3)
    assert r.log is None
    full = slung.simulate(sc)
    full.save(tmp_path / "f", plots=False)
    a = pq.read_table(tmp_path / "s" / "trajectory.parquet")
    b = pq.read_table(tmp_path / "f" / "trajectory.parquet")
    assert a.num_rows == b.num_rows == 4500
    assert pq.ParquetFile(tmp_path / "s" / "trajectory.parquet").num_row_groups == 3  # one per chunk
    assert a.equals(b)
    assert (tmp_path / "s" / "metrics.json").is_file() and (tmp_path / "s" / "config.toml").is_file()
