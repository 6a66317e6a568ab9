"""The world stage: the real-world effects around one control period, assembled once.

Each control period k (time t = k dt) the simulator calls

1. :meth:`World.sense` before the controller: the noisy, delayed state the controller reads,
   and the mask of agents the allocation may use;
2. :meth:`World.act` between the controller and the plant: the rotor mixer and motor lag,
   thrust loss, wind and drag (as ``Inputs.F`` and ``Inputs.F_L``), released cables (as plant
   cable lengths), and the advance of the turbulence filter.

Which effects exist is fixed when the stage is built (Python flags), so a step never branches
on a Python value, and a scenario with every effect off builds no stage at all: its rows are
the same as without this package, bit for bit. Random numbers come from one ``jax.random``
key, seeded with ``sim.seed`` and carried in the scan; it is split once per step, so a rerun
or a ``vmap`` over seeds gives the same rows.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _actuators, _aero, _faults, _report, _sensors, _wind


class WorldParams(NamedTuple):
    """Parameters of the effects that are on (``None`` for the others); a pytree.

    Attributes
    ----------
    wind : _wind.WindParams | None
        wind and turbulence, or None when off
    aero : _aero.AeroParams | None
        drag, or None when off
    rotor : _actuators.RotorParams | None
        rotors and motor lag, or None when off
    sensors : _sensors.SensorParams | None
        sensor noise and latency, or None when off
    faults : _faults.FaultParams | None
        agent failures, or None when there are none
    """

    wind: _wind.WindParams | None
    aero: _aero.AeroParams | None
    rotor: _actuators.RotorParams | None
    sensors: _sensors.SensorParams | None
    faults: _faults.FaultParams | None


class WorldState(NamedTuple):
    """What the effects carry from one control period to the next.

    Attributes
    ----------
    key : jax.Array
        (2,) uint32 PRNG key
    turb : jax.Array
        (5,) Dryden filter state
    rotor : jax.Array
        (n, 4) rotor thrusts, N (motor-lag state; (n, 0) without actuators)
    buf : object
        the sensor ring buffer: the plant State with a leading (latency,) axis, or None
    """

    key: jax.Array  # (2,) uint32 PRNG key
    turb: jax.Array  # (5,) Dryden filter state
    rotor: jax.Array  # (n, 4) rotor thrusts, N (motor-lag state; (n, 0) without actuators)
    buf: object  # the sensor ring buffer: the plant State with a leading (latency,) axis, or None


class SenseContext(NamedTuple):
    """Per-step values handed from :meth:`World.sense` to :meth:`World.act`.

    Attributes
    ----------
    key_turb : jax.Array
        (2,) PRNG key of this period's turbulence draw
    live : jax.Array
        (n,) allocation weights in [0, 1]
    """

    key_turb: jax.Array
    live: jax.Array  # (n,) allocation weights in [0, 1]


def enabled(sc) -> bool:
    """Whether any real-world effect of the scenario is on.

    Parameters
    ----------
    sc : Scenario
        The scenario.
    """
    return bool(sc.wind.enabled or sc.aero.enabled or sc.actuators.enabled or sc.sensors.enabled or sc.faults)


class World:
    """The effects of one scenario, built once (see the module docstring).

    Parameters
    ----------
    sc : Scenario
        The validated scenario; its ``wind``, ``aero``, ``actuators``, ``sensors``, ``faults``
        and ``sim.seed`` are used.
    """

    def __init__(self, sc):
        self.n = n = sc.team.n
        dt = sc.sim.control_dt
        self.has_wind = sc.wind.enabled
        self.has_turb = sc.wind.turbulence != "none"
        self.has_aero = sc.aero.enabled
        self.has_rotor = sc.actuators.enabled
        self.noisy = sc.sensors.noisy
        self.latency = int(sc.sensors.latency)
        self.has_faults = bool(sc.faults)
        self.has_release = any(f.kind == "release" or f.jettison for f in sc.faults)
        self.n_faults = len(sc.faults)
        self.seed = int(sc.sim.seed)
        f = lambda x: jnp.asarray(np.asarray(x, float))
        a = sc.aero
        D = np.broadcast_to(np.asarray(a.uav_drag, float), (n, 3))
        s = sc.sensors
        self.params = WorldParams(
            _wind.wind_params(sc.wind, dt, _wind.team_height(sc)) if self.has_wind or self.has_aero else None,
            _aero.AeroParams(f(D), f(0.5 * a.air_density * a.load_cd * a.load_area)) if self.has_aero else None,
            _actuators.rotor_params(sc.actuators, dt) if self.has_rotor else None,
            _sensors.SensorParams(f([s.position_noise, s.velocity_noise, s.attitude_noise, s.rate_noise]))
            if self.noisy else None,
            _faults.fault_params(sc.faults) if self.has_faults else None,
        )

    def init(self, s0) -> WorldState:
        """The carried state at t = 0 for the plant's initial state ``s0``."""
        key = jax.random.PRNGKey(self.seed)
        key, k0 = jax.random.split(key)
        turb = _wind.turbulence_init(k0, self.params.wind) if self.has_turb else jnp.zeros(5)
        rotor = jnp.zeros((self.n, 4 if self.has_rotor else 0))
        buf = _sensors.buffer_init(s0, self.latency) if self.latency > 0 else None
        return WorldState(key, turb, rotor, buf)

    def sense(self, k, t, s, ws: WorldState, wp: WorldParams):
        """Before the controller: (measured state, allocation mask (n,) bool, context, state)."""
        key, k_sens, k_turb = jax.random.split(ws.key, 3)
        meas = _sensors.measure(s, k_sens, wp.sensors) if self.noisy else s
        if self.latency > 0:
            meas, buf = _sensors.delay(ws.buf, meas, k)
            ws = ws._replace(buf=buf)
        live = _faults.masks(t, wp.faults, self.n)[2] if self.has_faults else jnp.ones(self.n, bool)
        return meas, live, SenseContext(k_turb, live), ws._replace(key=key)

    def with_live(self, cp, live):
        """Controller params with the allocation's live weights set (unchanged without faults, or for
        a controller whose params have no allocation ``team``).

        Every built-in allocation's team (:class:`slung.allocation.Team`,
        :class:`slung.allocation_qp.QPTeam`) has a ``live`` field. A plug-in allocation whose team
        has none cannot be told of a fault: that is refused here, naming ``allocation.method``,
        rather than flown as if the controller never learned."""
        if not self.has_faults or not hasattr(cp, "team"):
            return cp
        fields = getattr(type(cp.team), "_fields", ())
        if "live" not in fields:
            raise ValueError(f"allocation.method: its team ({type(cp.team).__name__}) has no 'live' field, so it "
                             f"cannot leave a failed agent out ([[faults]] with detect_delay)")
        return cp._replace(team=cp.team._replace(live=live))

    def act(self, k, t, s, u, pp, ctx: SenseContext, ws: WorldState, wp: WorldParams):
        """Between the controller and the plant.

        Parameters
        ----------
        s : State
            The true plant state at t.
        u : Inputs
            The controller's output (f (n,) N, tau (n, 3) N m).
        pp : dynamics.Params
            The plant parameters.

        Returns
        -------
        (Inputs, Params, WorldState, dict)
            The inputs the plant receives over the period, the plant parameters for it (cable
            lengths of released cables replaced), the carried state for the next period, and
            the row's extra logged signals.
        """
        n = self.n
        row = {}
        if self.has_faults:
            attached, scale, live = _faults.masks(t, wp.faults, n)
        else:
            attached, scale = jnp.ones(n, bool), jnp.ones(n)
        f, tau = u.f, u.tau
        if self.has_rotor:
            rp = wp.rotor
            cmd, _ = _actuators.mix(f, tau, rp)
            rotor0 = jnp.where(k == 0, cmd, ws.rotor)  # the rotors start spun up at the first command
            rotor1, mean = _actuators.motor_step(rotor0, cmd, rp)
            f, tau = _actuators.wrench(mean * scale[:, None], rp)
            ws = ws._replace(rotor=rotor1)
            row.update(rotor_cmd=cmd, rotor=rotor0 * scale[:, None], rotor_limit=_actuators.at_limit(cmd, rp))
        elif self.has_faults:
            f, tau = f * scale, tau * scale[:, None]
        F, F_L = u.F, u.F_L
        if self.has_wind or self.has_aero:
            wp_w = wp.wind
            w = _wind.wind(t, ws.turb, wp_w)
            row["wind"] = w
            if self.has_aero:
                F = F + _aero.uav_drag(s.q, s.v, w, wp.aero.D)
                F_L = F_L + _aero.load_drag(s.v_L, w, wp.aero.c_L)
            if self.has_turb:
                ws = ws._replace(turb=_wind.turbulence_step(ws.turb, ctx.key_turb, wp_w))
        if self.has_faults:
            row.update(alive=scale > 0, thrust_fraction=scale, attached=attached, in_allocation=ctx.live)
        if self.has_release:
            pp = _with_lengths(pp, _faults.cable_lengths(pp.L, attached))
        return u._replace(f=f, tau=tau, F=F, F_L=F_L), pp, ws, row


    # ------------------------------------------------------------------ metrics inside the scan
    def acc0(self) -> dict:
        """Zero accumulators of the world metrics (a dict pytree; empty when nothing to measure)."""
        a = {"steps": jnp.asarray(0)}
        if self.has_rotor:
            a.update(limit_steps=jnp.zeros(self.n, int), limit_any=jnp.asarray(0))
        if self.has_wind or self.has_aero:
            a.update(wind_max=jnp.asarray(0.0), wind_ss=jnp.asarray(0.0))
        if self.has_faults:
            F = self.n_faults
            a.update(fault_peak=jnp.full(F, -jnp.inf), fault_last_above=jnp.full(F, -jnp.inf),
                     last_err=jnp.asarray(jnp.nan))
        return a

    def accumulate(self, a: dict, row: dict, t, load_err, wp: WorldParams, valid) -> dict:
        """Fold one row's world signals and load error |x_L - x_Ld| (m) into the accumulators."""
        new = dict(a, steps=a["steps"] + 1)
        if self.has_rotor:
            lim = row["rotor_limit"]
            new.update(limit_steps=a["limit_steps"] + lim, limit_any=a["limit_any"] + jnp.any(lim))
        if "wind" in row:
            sp = jnp.sqrt(jnp.sum(row["wind"] ** 2))
            new.update(wind_max=jnp.maximum(a["wind_max"], sp), wind_ss=a["wind_ss"] + sp**2)
        if self.has_faults:
            after = t >= wp.faults.time - 1e-9
            new.update(
                fault_peak=jnp.where(after, jnp.maximum(a["fault_peak"], load_err), a["fault_peak"]),
                fault_last_above=jnp.where(after & (load_err >= _report.RECOVERY_THRESHOLD), t,
                                           a["fault_last_above"]),
                last_err=load_err,
            )
        return jax.tree_util.tree_map(lambda x, y: jnp.where(valid, x, y), new, a)

    def metrics(self, a: dict, sc, t_last: float | None) -> dict:
        """The world metrics from the final accumulators (numpy); see :func:`_report.metrics`."""
        a = jax.tree_util.tree_map(np.asarray, a)
        out: dict = {}
        steps = int(a["steps"])
        dt = sc.sim.control_dt
        if self.has_rotor:
            out["rotor_saturation"] = {
                "fraction_per_agent": [float(x) / max(steps, 1) for x in a["limit_steps"]],
                "any_time": float(a["limit_any"]) * dt,
            }
        if "wind_max" in a:
            out["wind"] = {"peak_speed": float(a["wind_max"]),
                           "rms_speed": float(np.sqrt(a["wind_ss"] / max(steps, 1)))}
        if self.has_faults:
            faults = []
            for k, f in enumerate(sc.faults):
                peak, last = float(a["fault_peak"][k]), float(a["fault_last_above"][k])
                if t_last is None or not np.isfinite(peak):
                    rec = None
                    peak = None
                elif last == -np.inf:
                    rec = 0.0
                elif last >= t_last - 1e-9:
                    rec = None  # above the threshold at the end of the run
                else:
                    rec = last + dt - f.time
                faults.append({"agent": f.agent, "kind": f.kind, "time": f.time, "peak_error": peak,
                               "recovery_time": rec})
            out["faults"] = faults
        return out

    # ------------------------------------------------------------------ identity (program cache key)
    @property
    def key(self) -> tuple:
        return (self.n, self.has_wind, self.has_turb, self.has_aero, self.has_rotor, self.noisy, self.latency,
                self.has_faults, self.has_release, self.n_faults)

    def __eq__(self, other):
        return isinstance(other, World) and self.key == other.key

    def __hash__(self):
        return hash(self.key)


def _with_lengths(pp, L):
    import dataclasses

    return dataclasses.replace(pp, L=L)
