"""Trajectory columns of the real-world effects, and the fault-recovery figure from rows (numpy)."""

from __future__ import annotations

import numpy as np

#: A fault's load error counts as recovered once it is back under this, m.
RECOVERY_THRESHOLD = 0.05


def columns(world: dict, n: int) -> dict[str, np.ndarray]:
    """Columns (SI units, agents and rotors numbered from 1) of the logged world signals.

    ``world`` holds per-step arrays with a leading time axis, as :meth:`World.act` logs them:
    ``wind`` (T, 3) m/s; ``rotor_cmd``, ``rotor`` (T, n, 4) N; ``alive``, ``attached``,
    ``in_allocation`` (T, n) bool and ``thrust_fraction`` (T, n). Missing keys give no columns.

    Parameters
    ----------
    world : dict
        The logged world signals, as above.
    n : int
        Number of UAVs.
    """
    cols: dict[str, np.ndarray] = {}
    if "wind" in world:
        w = np.asarray(world["wind"], float)
        for k, ax in enumerate("xyz"):
            cols[f"wind_{ax}"] = w[:, k]
    if "rotor" in world:
        cmd, thr = np.asarray(world["rotor_cmd"], float), np.asarray(world["rotor"], float)
        for i in range(n):
            for j in range(4):
                cols[f"uav{i + 1}_rotor{j + 1}_cmd"] = cmd[:, i, j]
                cols[f"uav{i + 1}_rotor{j + 1}_thrust"] = thr[:, i, j]
    if "alive" in world:
        for i in range(n):
            cols[f"uav{i + 1}_alive"] = np.asarray(world["alive"])[:, i].astype(float)
            cols[f"uav{i + 1}_thrust_fraction"] = np.asarray(world["thrust_fraction"], float)[:, i]
            cols[f"uav{i + 1}_in_allocation"] = np.asarray(world["in_allocation"], float)[:, i]
        for i in range(n):
            cols[f"cable{i + 1}_attached"] = np.asarray(world["attached"])[:, i].astype(float)
    return cols


def recovery(t: np.ndarray, load_err: np.ndarray, t_fault: float, threshold: float = RECOVERY_THRESHOLD):
    """Peak load error (m) at or after ``t_fault`` and the time (s) from the fault until the error
    is back under ``threshold`` for good (0 if it never leaves it; None if it is above at the end
    of the run or the run ends before the fault).

    Parameters
    ----------
    t : np.ndarray
        (T,) times of the rows, s.
    load_err : np.ndarray
        (T,) load error |x_L - x_Ld|, m.
    t_fault : float
        Time of the fault, s.
    threshold : float
        Error that counts as recovered, m.
    """
    after = t >= t_fault - 1e-9
    if not after.any():
        return {"peak_error": None, "recovery_time": None}
    e, ta = load_err[after], t[after]
    above = np.flatnonzero(e >= threshold)
    if above.size == 0:
        rec = 0.0
    elif above[-1] == e.size - 1:
        rec = None
    else:
        rec = float(ta[above[-1] + 1] - t_fault)
    return {"peak_error": float(e.max()), "recovery_time": rec}
