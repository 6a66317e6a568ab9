"""A large team that is physically consistent: the ring/disc formation of ``ring(n)``.

Oracles: pairwise UAV distances (brute force up to n = 1000, a k-d tree beyond), the cable
sphere |x_i - x_L| = L, the min-norm hover split (computed here with numpy, independently of
slung.allocation) against the cable directions to 1e-9, and a short closed-loop run.
"""

from __future__ import annotations

import numpy as np
import pytest

import slung
from slung import scenarios as S
from slung._config import ConfigError

SIZES = [1, 2, 3, 7, 12, 13, 19, 20, 37, 100, 1000, 2001, 10_000]


def _min_distance(x):
    n = len(x)
    if n <= 1000:
        i, j = np.triu_indices(n, 1)
        return float(np.linalg.norm(x[i] - x[j], axis=1).min())
    from scipy.spatial import cKDTree

    d, _ = cKDTree(x).query(x, k=2)
    return float(d[:, 1].min())


def _min_norm_numpy(F, a, w):
    """t_i = W_i^-1 (sum W_j^-1)^-1 F, W_i^-1 = (I - a a')/w + a a' (numpy, float64)."""
    aa = a[:, :, None] * a[:, None, :]
    Winv = (np.eye(3) - aa) / w + aa
    lam = np.linalg.solve(Winv.sum(0), F)
    return Winv @ lam


@pytest.mark.parametrize("n", SIZES)
def test_formation_spacing_sphere_and_cone(n):
    """Every pair at least 1 m apart, every UAV on the sphere of radius L above the load, the outer
    circle on the 30-degree cone and none outside it; the disc's radius grows like sqrt(n)."""
    x = S.ring_formation(n)
    R, L = S.ring_geometry(n)
    assert x.shape == (n, 3) and np.all(np.isfinite(x))
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), L, rtol=1e-12)
    assert np.all(x[:, 2] > 0)
    rho = np.hypot(x[:, 0], x[:, 1])
    assert rho.max() == pytest.approx(R, rel=1e-12) and L == pytest.approx(R / np.sin(np.pi / 6), rel=1e-12)
    assert np.arcsin(rho.max() / L) <= np.pi / 6 + 1e-12
    if n > 1:
        assert _min_distance(x) >= 1.0 - 1e-12
    if n > S.RING_SINGLE_MAX:
        p = S.RING_PITCH
        assert _min_distance(x) >= p * (1 - 1e-12)  # the disc keeps its 5 cm margin
        # concentric circles a pitch p apart hold about pi (R/p)^2 UAVs: R within p of p sqrt(n / pi)
        assert abs(R - p * np.sqrt(n / np.pi)) <= p
        # and the disc is at most a pitch-factor wider than the single ring, much narrower for large n
        single = 1.0 / (2 * np.sin(np.pi / n))
        assert R <= p * single and (n < 100 or R < single / 2)


def test_counts_fill_circles_without_a_lone_off_axis_uav():
    """ring_counts: sums to n, each circle within its chord capacity, never exactly one UAV on a
    circle off the axis (that would tilt the hover split), inner circles full."""
    for n in range(S.RING_SINGLE_MAX + 1, 400):
        c = S.ring_counts(n)
        assert c.sum() == n and c[0] in (0, 1)
        assert np.all(c[1:] >= 2)
        for k in range(1, len(c)):
            assert 2 * k * np.sin(np.pi / c[k]) >= 1.0 - 1e-12  # chord >= pitch
            if k < len(c) - 1:
                assert c[k] == S._ring_capacity(k)
    assert [S._ring_capacity(k) for k in range(1, 6)] == [6, 12, 18, 25, 31]


def test_small_rings_keep_the_single_circle():
    """n <= 12 is the single ring on the 30-degree cone, r = max(0.5, 1 / (2 sin(pi/n)))."""
    for n in range(1, S.RING_SINGLE_MAX + 1):
        x = S.ring_formation(n)
        r = 0.5 if n == 1 else max(0.5, 1 / (2 * np.sin(np.pi / n)))
        np.testing.assert_allclose(np.hypot(x[:, 0], x[:, 1]), r, rtol=1e-14)
        np.testing.assert_allclose(x[:, 2], 2 * r * np.cos(np.pi / 6), rtol=1e-14)
    sc = slung.scenarios.get("ring", 12)
    assert sc.team.cable_length[0] == pytest.approx(3.8637033, rel=1e-7)


@pytest.mark.parametrize("n", [3, 12, 13, 20, 100, 1000, 10_000])
def test_hover_split_lies_along_every_cable(n):
    """The run starts in equilibrium: the min-norm split of F = -m_L g e3 over the scenario's
    nominal directions points along every cable to 1e-9, all tensions positive, sum t_i = F to
    1e-12, so x_id(0) = x_L - L alpha_id equals x_i(0) to 1e-9 L."""
    sc = slung.scenarios.get("ring", n)
    x = np.asarray(sc.team.position)
    a = np.asarray(sc.allocation.directions)
    L = np.asarray(sc.team.cable_length)
    F = np.array([0.0, 0.0, -sc.load.mass * 9.81])
    t = _min_norm_numpy(F, a, sc.allocation.weight)
    T = np.linalg.norm(t, axis=1)
    cable = -x / np.linalg.norm(x, axis=1, keepdims=True)  # UAV towards the load (at the origin)
    assert np.abs(t / T[:, None] - cable).max() <= 1e-9
    assert T.min() > 0.5  # N: every cable taut with margin (about 0.6..0.95 N)
    np.testing.assert_allclose(t.sum(0), F, rtol=0, atol=1e-12 * abs(F[2]))
    x_id = -L[:, None] * t / T[:, None]
    assert np.abs(x_id - x).max() <= 1e-9 * L[0]


def test_hover_split_along_cables_with_slung_allocation():
    """The same through slung.allocation.min_norm (JAX), n = 20 (its centre is empty)."""
    import jax.numpy as jnp

    from slung.allocation import Team, min_norm

    sc = slung.scenarios.get("ring", 20)
    assert S.ring_counts(20)[0] == 0
    x = np.asarray(sc.team.position)
    team = Team(jnp.asarray(sc.allocation.directions), jnp.asarray(sc.load.mass), jnp.asarray(9.81),
                jnp.asarray(sc.allocation.weight))
    t = np.asarray(min_norm(jnp.array([0.0, 0.0, -sc.load.mass * 9.81]), team))
    cable = -x / np.linalg.norm(x, axis=1, keepdims=True)
    assert np.abs(t / np.linalg.norm(t, axis=1, keepdims=True) - cable).max() <= 1e-9


def test_directions_reject_a_weight_too_small_for_the_cone():
    with pytest.raises(ConfigError, match="allocation.weight"):
        S.ring_directions(100, weight=1.2)


def test_large_rings_share_one_agent_type_for_the_certificate():
    """Equal masses, cable lengths and gains: the certificate's team has one type for a disc, and
    certifying it equals certifying n identical agents given directly."""
    from slung.certify._team import make_team, team_from_scenario

    for n in (100, 20_000):
        sc = slung.scenarios.get("ring", n)
        tm = team_from_scenario(sc)
        assert tm.n == n and tm.types.T == 1 and int(tm.types.count[0]) == n
        g = sc.gains
        ref = make_team(sc.load.mass, (g.load.kp, g.load.kd, g.load.ki), 0.5, sc.team.cable_length[0],
                        (g.uav.kp, g.uav.kd, g.uav.ki), n=n)
        assert ref.types.T == 1 and float(ref.L[0]) == float(tm.L[0])


@pytest.mark.slow
def test_closed_loop_disc_of_100_stays_taut_and_apart():
    """ring --n 100 (a disc of 6 circles, cables 12.6 m) for 0.5 s: status ok, no cable slack at any
    time, every tension at least 0.5 N, UAVs at least 0.99 m apart, load error under 0.56 mm, and the
    desired positions start on the UAVs (equilibrium start, 1e-9 m)."""
    sc = slung.scenarios.get("ring", 100).updated(**{"sim.duration": 0.5})
    r = slung.simulate(sc)
    assert r.status == "ok"
    m = r.metrics
    assert m["slack"]["total_time"] == 0.0 and m["slack"]["events"] == 0
    T = np.asarray(r.log.T)
    assert np.all(np.isfinite(T)) and T.min() >= 0.5
    x = np.asarray(r.log.state.x)
    assert np.abs(np.asarray(r.log.x_id)[0] - x[0]).max() <= 1e-9
    i, j = np.triu_indices(100, 1)
    assert np.linalg.norm(x[:, i] - x[:, j], axis=-1).min() >= 0.99
    # bound 1.5 x the measured 0.368 mm (scripts/closed_loop_bounds.py, AMD EPYC)
    assert m["load_error"]["all"]["max"] < 5.6e-4


@pytest.mark.parametrize("n", [12, 100, 101, 1000, 10_000, 1_000_000])
def test_default_run_fits_the_output_budget(n):
    """`slung run ring --n N` (20 s) is not refused by the default 4 GB output budget: rows every
    ring_log_every(n) steps (1 up to n = 100, 10 at n = 1000, twice 10^k above it, where the
    control period halves, four times 10^k above RING_FASTER_N, where it halves again) keep it
    under about 0.5 GB; n <= 100 keeps every row."""
    from slung.cli import DEFAULT_MAX_OUTPUT, output_bytes

    sc = slung.scenarios.get("ring", n)
    rate = 4 if n > S.RING_FASTER_N else 2 if n > S.RING_FAST_N else 1  # kHz
    assert sc.sim.control_dt == S.ring_control_dt(n) == 1e-3 / rate
    assert sc.sim.log_every == S.ring_log_every(n) == \
        (1 if n <= 100 else 10 ** int(np.ceil(np.log10(n / 100))) * rate)
    # rows keep their rate: one every 10^k ms
    assert sc.sim.log_every * sc.sim.control_dt == pytest.approx(1e-3 * (1 if n <= 100 else
                                                                         10 ** int(np.ceil(np.log10(n / 100)))))
    assert output_bytes(sc) <= min(DEFAULT_MAX_OUTPUT, 0.5e9 * 1.01)


def _largest_intermediate(jaxpr) -> int:
    """Elements of the largest array any equation of ``jaxpr`` (and its sub-jaxprs) makes."""
    import jax

    big = 0
    for e in jaxpr.eqns:
        for v in e.outvars:
            big = max(big, int(np.prod(getattr(v.aval, "shape", ()))))
        for p in e.params.values():
            for s in (p if isinstance(p, (list, tuple)) else [p]):
                inner = getattr(s, "jaxpr", s)
                if isinstance(inner, jax.extend.core.Jaxpr):
                    big = max(big, _largest_intermediate(inner))
    return big


@pytest.mark.parametrize("batched", [False, True])
def test_a_piece_holds_no_array_of_every_row_of_a_block(batched):
    """A piece of 2 kept rows with a row every 100 steps: no array of the traced program holds
    more than 3 rows' floats (the two-row buffer of a block, the piece's own two rows), whatever
    log_every, so the program's memory is linear in n (ring's log_every grows with n; stacking a
    block's rows made it O(n^2): 200 rows of 4.3 MB at n = 10^4)."""
    import jax
    import jax.extend  # noqa: F401
    import jax.numpy as jnp

    from slung.sim._build import build, carry0
    from slung.sim._step import make_chunk

    every = 100
    for n in (20, 40):
        sc = S.get("ring", n).updated(**{"sim.duration": 0.5, "sim.log_every": every})
        b = build(sc)
        seen = []
        fn = make_chunk(b, 2 * every, on_row=seen.append, stop_early=not batched, lanes=batched)
        c, tr = carry0(b), b.trial()
        if batched:
            lane = lambda x: jnp.stack([jnp.asarray(x)] * 2)  # noqa: E731
            c, tr = jax.tree_util.tree_map(lane, c), jax.tree_util.tree_map(lane, tr)
            fn = jax.vmap(fn, in_axes=(0, 0, None))
        jx = jax.make_jaxpr(fn)(c, tr, jnp.asarray(0))
        row = sum(int(np.prod(np.shape(x))) for x in jax.tree_util.tree_leaves(seen[0]))
        lanes = 2 if batched else 1
        assert row > 30 * n  # the row is O(n) itself (60 n + 40 floats with the signals)
        assert _largest_intermediate(jx.jaxpr) <= 3 * lanes * row, (n, _largest_intermediate(jx.jaxpr), row)


def test_small_pieces_are_written_as_row_groups_of_at_least_group_rows(tmp_path):
    """Pieces of fewer than GROUP_ROWS rows are joined into one row group (a group costs about
    40 us per column whatever its rows, and a large team's piece holds few rows): 10 pieces of 20
    rows make groups of 80, 80 and 40 rows, and the file equals the one written from memory."""
    import pyarrow.parquet as pq

    from slung.sim._writing import GROUP_ROWS

    assert GROUP_ROWS == 64
    sc = S.get("paper-smooth").updated(**{"sim.duration": 0.2})
    r = slung.simulate(sc, out=tmp_path / "s", chunks=10)
    assert r.log is None and r.status == "ok"
    full = slung.simulate(sc)
    full.save(tmp_path / "f", plots=False)
    f = pq.ParquetFile(tmp_path / "s" / "trajectory.parquet")
    assert [f.metadata.row_group(i).num_rows for i in range(f.num_row_groups)] == [80, 80, 40]
    assert f.read().equals(pq.read_table(tmp_path / "f" / "trajectory.parquet"))
