"""Gain synthesis: PID gains that minimise the certified ellipsoid, within the user's limits.

The certified size depends on the gains twice: through A~ (the fast path sees that) and
through the disturbance bounds c1..c3, which the gains change too (stiffer UAV loops make
larger attitude errors zeta_i). Minimising the size with the bounds held fixed drives the
gains to the top of their box, where the simulated run breaks its limits or diverges. So
the search here is an outer search around the simulator and the exact fast path:

1. Parametrise the gains by six factors, g = g0 * exp(theta): load kp, kd, ki and agent
   kp, kd, ki, each applied to every axis (and every agent), inside the box ``gain_range``.
2. Objective of theta: simulate the scenario with those gains (compiled once, reused); if it
   diverges or breaks the peak-thrust or peak-tilt limit, theta is infeasible; otherwise
   estimate c1..c3 from the run after ``sim.settle_time`` and return the certified size
   tr(beta/alpha P^-1) for those gains and those bounds ("own bounds").
3. Minimise it by Nelder-Mead from theta = 0 (the scenario's gains) within ``max_evals``
   simulations, and keep the best feasible point found.

The report compares the starting and tuned gains: size with the starting run's bounds, size
with each run's own bounds, the slowest mode, the simulated load error, peak thrust and tilt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._errors import CertifyError

KINDS = ("kp", "kd", "ki")


@dataclass
class TuneLimits:
    """What the tuned gains must respect. Thrust in N per UAV, tilt in degrees."""

    max_thrust: float = 10.0
    max_tilt_deg: float = 30.0
    gain_range: tuple[float, float] = (0.25, 4.0)

    def check(self) -> None:
        lo, hi = self.gain_range
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= 1 <= hi):
            raise CertifyError("gain_range: must satisfy 0 < lo <= 1 <= hi")
        if not (math.isfinite(self.max_thrust) and self.max_thrust > 0):
            raise CertifyError("max_thrust: must be a positive number of newtons")
        if not (math.isfinite(self.max_tilt_deg) and 0 < self.max_tilt_deg <= 180):
            raise CertifyError("max_tilt: must be in (0, 180] degrees")


@dataclass
class TuneResult:
    """Table-gain and tuned-gain figures side by side (see :meth:`table`)."""

    scenario: object  # the tuned slung.Scenario
    rows: dict  # {"table": {...}, "tuned": {...}}
    bounds: tuple  # the (c1, c2, c3) the search used, each (n,)
    limits: TuneLimits
    notes: list = field(default_factory=list)
    search: dict | None = None  # the search over trials (``--method gradient`` / ``cma-es``): method, history

    def table(self) -> str:
        keys = [
            ("size (fixed bounds)", "size", "{:.4g}"),
            ("size (own bounds)", "size_own", "{:.4g}"),
            ("slowest mode (1/s)", "slowest", "{:.4g}"),
            ("load RMS error (m)", "rms", "{:.3e}"),
            ("load max error (m)", "max_err", "{:.3e}"),
            ("peak thrust (N)", "thrust", "{:.3f}"),
            ("peak tilt (deg)", "tilt", "{:.2f}"),
            ("status", "status", "{}"),
        ]
        w = max(len(k[0]) for k in keys)
        lines = [f"{'':{w}}  {'Table gains':>14}  {'tuned gains':>14}"]
        for label, key, fmt in keys:
            a, b = self.rows["table"].get(key), self.rows["tuned"].get(key)
            fa = "n/a" if a is None else fmt.format(a)
            fb = "n/a" if b is None else fmt.format(b)
            lines.append(f"{label:{w}}  {fa:>14}  {fb:>14}")
        return "\n".join(lines)

    def to_json_dict(self) -> dict:
        return {"rows": self.rows, "notes": self.notes,
                "limits": {"max_thrust": self.limits.max_thrust, "max_tilt_deg": self.limits.max_tilt_deg,
                           "gain_range": list(self.limits.gain_range)},
                "bounds": {"c1": list(map(float, self.bounds[0])), "c2": list(map(float, self.bounds[1])),
                           "c3": list(map(float, self.bounds[2]))},
                **({} if self.search is None else {"search": self.search})}


def _base_gains(sc):
    from .._config import per_agent

    n = sc.team.n
    gl, gu = sc.gains.load, sc.gains.uav
    load = np.array([gl.kp, gl.kd, gl.ki], float)  # (3 kinds, 3 axes)
    uav = np.stack([per_agent(getattr(gu, k), n) for k in KINDS])  # (3 kinds, n, 3 axes)
    return load, uav


def _apply(sc, theta):
    """The scenario with its gains scaled by exp(theta); theta: (6,) = load kp, kd, ki, agent kp, kd, ki."""
    load, uav = _base_gains(sc)
    f = np.exp(np.asarray(theta, float))
    changes = {}
    for k, kind in enumerate(KINDS):
        changes[f"gains.load.{kind}"] = (load[k] * f[k]).tolist()
        g = uav[k] * f[3 + k]
        changes[f"gains.uav.{kind}"] = g[0].tolist() if np.allclose(g, g[0]) else g.tolist()
    return sc.updated(**changes)


def _sim_row(runner, sc, certify_fn, bounds):
    from ..sim import build

    r = runner.run(gains=build(sc).control.gains, scenario=sc)
    m = r.metrics
    row = {
        "status": r.status,
        "rms": m.get("load_error", {}).get("all", {}).get("rms"),
        "max_err": m.get("load_error", {}).get("all", {}).get("max"),
        "thrust": m.get("thrust", {}).get("peak"),
        "tilt": m.get("tilt_deg", {}).get("peak"),
    }
    cert = certify_fn(sc, bounds)
    row["size"] = cert.size if cert.status == "optimal" else None
    row["slowest"] = cert.slowest.rate if hasattr(cert.slowest, "rate") else None
    row["verified"] = bool(cert.verified)
    own = None
    if r.status == "ok" and r.t.size and r.t[-1] >= sc.sim.settle_time:
        ob = r.disturbance_bounds()
        c_own = certify_fn(sc, ob)
        own = c_own.size if c_own.status == "optimal" else None
    row["size_own"] = own
    return row, r


def tune(sc, *, bounds=None, limits: TuneLimits | None = None, max_evals: int = 60, progress=None) -> TuneResult:
    """Tune the scenario's PID gains (load and agents) to shrink the certified ellipsoid.

    Parameters
    ----------
    sc : slung.Scenario
        The starting point; its gains are the "Table" row of the report.
    bounds : (c1, c2, c3), optional
        Bounds for the "fixed bounds" column of the report; by default those of the starting
        run. The search itself always certifies each candidate with its own simulated bounds.
    limits : TuneLimits, optional
        Gain box and the simulated peak-thrust and peak-tilt limits.
    max_evals : int
        Simulations the search may spend.
    """
    from scipy.optimize import minimize

    from ..sim import Runner, build
    from ._certify import certify_scenario

    limits = limits or TuneLimits()
    limits.check()
    say = progress or (lambda msg: None)
    runner = Runner(sc)
    say(f"compiled the scenario in {runner.compile_time:.1f} s")
    base = runner.run()
    if base.status != "ok":
        raise CertifyError(f"scenario: the run with its own gains diverged at t = {base.t_fail:.3f} s; "
                           "nothing to tune from")
    n = sc.team.n
    own0 = base.disturbance_bounds()
    fixed = own0 if bounds is None else tuple(np.broadcast_to(np.asarray(c, float), (n,)).copy() for c in bounds)
    lo, hi = np.log(limits.gain_range[0]), np.log(limits.gain_range[1])
    best = {"f": math.inf, "theta": np.zeros(6)}
    evals = [0]

    def objective(theta):
        theta = np.clip(theta, lo, hi)
        if evals[0] >= max_evals:
            return math.inf
        evals[0] += 1
        cand = _apply(sc, theta)
        r = runner.run(gains=build(cand).control.gains, scenario=cand)
        m = r.metrics
        if (r.status != "ok" or m["thrust"]["peak"] > limits.max_thrust
                or m["tilt_deg"]["peak"] > limits.max_tilt_deg):
            return math.inf
        cert = certify_scenario(cand, r.disturbance_bounds())
        f = cert.size if cert.status == "optimal" and cert.verified else math.inf
        if f < best["f"]:
            best.update(f=f, theta=theta)
            say(f"  evaluation {evals[0]}: size {f:.4g} (own bounds)")
        return f

    f0 = objective(np.zeros(6))
    say(f"starting gains: certified size {f0:.4g} with their own bounds")
    simplex = np.vstack([np.zeros(6)] + [np.eye(6)[k] * 0.4 for k in range(6)])
    minimize(objective, np.zeros(6), method="Nelder-Mead",
             options={"initial_simplex": simplex, "maxfev": max_evals, "xatol": 1e-3, "fatol": 1e-6})
    notes = [f"{evals[0]} simulations"]
    if not best["theta"].any():
        notes.append("no feasible gains improved on the starting ones")
    tuned = _apply(sc, best["theta"]).updated(
        name=f"{sc.name}-tuned",
        description=f"{sc.name} with gains tuned by `slung tune` to shrink the certified ellipsoid")
    row_t, _ = _sim_row(runner, sc, certify_scenario, fixed)
    row_n, _ = _sim_row(runner, tuned, certify_scenario, fixed)
    return TuneResult(tuned, {"table": row_t, "tuned": row_n}, fixed, limits, notes)
