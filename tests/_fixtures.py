"""Small plants shared by the tests (no controller)."""

import jax.numpy as jnp
import numpy as np

from slung.dynamics import Params, State, geometry, inputs


def cone(n=3, theta=np.pi / 6, L=1.0, m=0.5, m_L=0.225, g=9.81):
    phi = 2 * np.pi * np.arange(n) / n
    x = np.stack([L * np.sin(theta) * np.cos(phi), L * np.sin(theta) * np.sin(phi), np.full(n, L * np.cos(theta))], 1)
    s = State(jnp.array(x), jnp.zeros((n, 3)), jnp.tile(jnp.array([1.0, 0, 0, 0]), (n, 1)), jnp.zeros((n, 3)),
              jnp.zeros(3), jnp.zeros(3))
    p = Params(jnp.full(n, m), jnp.tile(jnp.array([0.0232, 0.0232, 0.04]), (n, 1)), jnp.full(n, L),
               jnp.array(m_L), jnp.array(g))
    return s, p


def level_weight_thrust(p):
    """Level UAVs whose thrust balances only their own weight."""
    n = p.m.shape[0]
    return inputs(np.asarray(p.m * p.g), np.zeros((n, 3)))


def static_hover(s, p, T):
    """Thrusts and attitudes that hold the cone at rest with cable tensions T."""
    _, alpha, _, _ = geometry(s)
    vec = np.asarray(p.m)[:, None] * float(p.g) * np.array([0, 0, 1.0]) - np.asarray(T)[:, None] * np.asarray(alpha)
    f = np.linalg.norm(vec, axis=1)
    uh = vec / f[:, None]
    c = np.sqrt(2 * uh[:, 2] + 2)
    q = np.stack([0.5 * c, -uh[:, 1] / c, uh[:, 0] / c, np.zeros_like(c)], 1)
    return s._replace(q=jnp.array(q)), inputs(f, np.zeros_like(vec))


# ------------------------------------------------------------------ recorded rows, across hosts

import re  # noqa: E402

ROUNDING_RTOL = 1e-12


def rounding_atol(column):
    """The absolute floor of a column's rounding tolerance: 1e-10 N s on a located taut impulse
    (the impact's time is located by a root find, so its rounding is that of the impulse's size
    over a step, 1e-7 of the largest), 1e-13 m on a cable's length error (the rounding of a 1 m
    cable, about 450 units in the last place), 1e-15 elsewhere."""
    if column.endswith("_impulse"):
        return 1e-10
    if column.endswith("_length_error"):
        return 1e-13
    return 1e-15


def _group(column):
    """Columns of one quantity share a scale: ``uav2_tau_z`` is compared to 1e-12 of the largest
    torque component of any UAV, not of its own (nearly zero) yaw torque."""
    g = re.sub(r"^(dist_)?(uav|cable)\d+_", r"\1", column)
    return re.sub(r"_[xyz]$", "", g)


def rows_to_rounding(cols, ref, prefix, n_rows=None):
    """Every recorded column ``{prefix}{name}`` of ``ref`` (an npz) against ``cols[name]``: each
    difference within ROUNDING_RTOL of its quantity's largest recorded value plus
    :func:`rounding_atol`. Returns the largest fraction of its tolerance any column used."""
    names = [k[len(prefix):] for k in ref.files if k.startswith(prefix)]
    scale = {}
    for k in names:
        g = _group(k)
        scale[g] = max(scale.get(g, 0.0), float(np.max(np.abs(ref[prefix + k].astype(float)))))
    worst = 0.0
    for k in names:
        b = ref[prefix + k].astype(float)
        a = np.asarray(cols[k])[: len(b) if n_rows is None else n_rows].astype(float)
        assert a.shape == b.shape, (k, a.shape, b.shape)
        tol = ROUNDING_RTOL * scale[_group(k)] + rounding_atol(k)
        d = float(np.max(np.abs(a - b))) if b.size else 0.0
        assert np.all(np.isfinite(a)) and d <= tol, (k, d, tol)
        worst = max(worst, d / tol)
    return worst


def failed_copy(src, dst, t_fail=0.4, spike=2600.0):
    """``src`` as a run that ended with ``event_limit`` at ``t_fail``: its rows up to t_fail, cable 1's
    tension jumping to ``spike`` N in the last 5 ms (as a failing run's does), metrics.json saying so,
    and a release of UAV 2 at 0.2 s, detected at 0.25 s, in config.toml's [[faults]]."""
    import json
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    shutil.copytree(src, dst)
    tab = pq.read_table(dst / "trajectory.parquet")
    t = tab.column("t").to_numpy()
    tab = tab.filter(pa.array(t <= t_fail + 1e-9))
    t = tab.column("t").to_numpy()
    T1 = tab.column("cable1_tension").to_numpy().copy()
    T1[t > t_fail - 0.005] = spike
    tab = tab.set_column(tab.column_names.index("cable1_tension"), "cable1_tension", pa.array(T1))
    pq.write_table(tab, dst / "trajectory.parquet")
    m = json.loads((dst / "metrics.json").read_text())
    m.update(status="event_limit", t_fail=t_fail)
    (dst / "metrics.json").write_text(json.dumps(m))
    cfg = (dst / "config.toml").read_text().replace("faults = []", "")
    (dst / "config.toml").write_text(cfg + '\n[[faults]]\nagent = 2\ntime = 0.2\nkind = "release"\n'
                                           'detect_delay = 0.05\n')
    return dst
