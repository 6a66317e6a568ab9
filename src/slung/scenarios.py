"""Built-in scenarios: the paper's case, its smooth-start variant, and a ring (or disc) of n agents."""

from __future__ import annotations

import gc
import math

import numpy as np

from ._config import ConfigError, Scenario, validate_scenario


def _Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _paper_dict(warp: float, name: str, description: str) -> dict:
    L = 1.0
    e3 = np.array([0.0, 0.0, L])
    x = [
        _Rz(-np.pi / 4) @ _Ry(-np.pi / 6) @ e3,
        _Rz(np.pi / 4) @ _Ry(-np.pi / 6) @ e3,
        _Ry(np.pi / 6) @ e3,
    ]
    return {
        "name": name,
        "description": description,
        "load": {"mass": 0.225, "position": [0.0, 0.0, 0.0], "velocity": [0.0, 0.0, 0.0]},
        "team": {
            "n": 3,
            "mass": [0.5] * 3,
            "inertia": [[0.0232, 0.0232, 0.04]] * 3,
            "cable_length": [L] * 3,
            "position": [list(map(float, xi)) for xi in x],
        },
        "reference": {"kind": "spiral", "radius": 1.0, "period": 5.0, "climb_rate": 0.1, "warp": warp},
        "allocation": {"method": "paper"},
        "sim": {"duration": 20.0, "settle_time": 10.0},
    }


def paper() -> Scenario:
    """The paper's 3-UAV case exactly as printed: Table, spiral `eq:traj`, `eq:t1`..`eq:t3`, 20 s."""
    return validate_scenario(
        _paper_dict(0.0, "paper", "The printed 3-UAV ascending spiral (reference starts at full speed).")
    )


def paper_smooth(warp: float = 4.0) -> Scenario:
    """The paper's case with the spiral time-warped to start at rest (``warp`` seconds)."""
    return validate_scenario(
        _paper_dict(warp, "paper-smooth", f"The 3-UAV spiral, time-warped to start at rest over {warp:g} s.")
    )


#: Paper load mass (kg) for which the Table's load gains were designed, the outer cone half-angle
#: (rad) of the ring and the smallest distance between any two UAVs of the ring (m).
PAPER_LOAD_MASS = 0.225
RING_CONE = np.pi / 6
RING_SPACING = 1.0
#: Teams up to this size fly one ring (as narrow as a disc of the same size, see
#: :func:`ring_formation`); larger teams fly a disc of concentric rings.
RING_SINGLE_MAX = 12
#: The disc's pitch (m): its circles are this far apart and so are neighbours on a circle. The
#: 5 cm over RING_SPACING absorb the UAVs' tracking errors in flight (2 mm measured at n = 1000
#: for a 1 m pitch), so that no two UAVs come closer than RING_SPACING.
RING_PITCH = 1.05
#: Above this many agents the ring is assembled from a validated 3-agent ring with the same
#: scalar settings, and its per-agent lists (correct by construction) are not re-validated.
RING_VALIDATE_N = 2000
#: Above this many agents the ring's control period is 0.5 ms instead of 1 ms. Measured: at 1 kHz
#: n = 1000 flies its 20 s, while n = 3000 starts a tension oscillation of period two control
#: steps at step 18 and stops with event_limit at 0.060 s; two plant sub-steps per control step
#: give the same tensions to 3 decimals (so it is the sampled control loop, not the
#: integration), and at 2 kHz the 20 s run is ok (load error 0.14 mm RMS after 10 s). The
#: oscillation starts between n = 1400 and 1450 (benchmarks/ring_control_rate.py).
RING_FAST_N = 1000
#: Above this many agents the control period is 0.25 ms. Measured at 2 kHz (0.15 s runs): n = 5000
#: is ok (second difference of the minimum tension 6e-7 N), n = 7000 oscillates (4e-3 N, minimum
#: tension 0.011 N) and n = 10^4 stops with event_limit at 0.060 s; at 4 kHz n = 10^4 is ok (1.2e-7 N).
#: The threshold grows like 1 / control_dt^2 (about 1420 at 1 kHz, 5000-7000 at 2 kHz), so expect
#: 4 kHz to hold up to about 2 x 10^4 agents (benchmarks/ring_control_rate.py).
RING_FASTER_N = 5000


def _ring_capacity(k: int) -> int:
    """Most UAVs on a circle of radius k * RING_PITCH with neighbours RING_PITCH apart
    (chord 2 k p sin(pi/c) >= p, i.e. c <= pi / asin(1/(2k))): 6, 12, 18, 25, 31, ..."""
    c = int(np.floor(np.pi / np.arcsin(1.0 / (2 * k)) + 1e-9))
    while c > 1 and 2 * k * np.sin(np.pi / c) < 1.0 - 1e-12:  # guard the floor against rounding
        c -= 1
    return c


def ring_counts(n: int) -> np.ndarray:
    """UAVs on each concentric circle k = 0, 1, ..., K (radius k * RING_PITCH) of ``ring(n)``.

    n <= RING_SINGLE_MAX: one circle, ``[n]`` (its radius is :func:`ring_geometry`'s r, not k).
    Larger n: the centre (k = 0) holds 1, circles 1..K-1 are full (:func:`_ring_capacity`) and the
    outer circle K holds the rest; when the rest is a single UAV the centre is left empty and the
    outer circle holds 2, so that no circle holds exactly one UAV off the axis (every circle's
    UAVs are evenly spaced, which is what keeps the hover split vertical, see
    :func:`ring_directions`).

    Parameters
    ----------
    n : int
        Number of UAVs of the ring.
    """
    if n <= RING_SINGLE_MAX:
        return np.array([n])
    counts, left = [1], n - 1
    k = 1
    while left > 0:
        c = _ring_capacity(k)
        counts.append(min(c, left))
        left -= counts[-1]
        k += 1
    if counts[-1] == 1:
        counts[0], counts[-1] = 0, 2
    return np.array(counts)


def ring_geometry(n: int) -> tuple[float, float]:
    """Outer radius R and cable length L (m) of ``ring(n)`` (every cable has the same length).

    * n <= RING_SINGLE_MAX (12): one circle. Neighbours on a circle of radius r are
      2 r sin(pi/n) apart, so R = r = max(0.5, RING_SPACING / (2 sin(pi/n))) (r = 0.5 for n = 1).
    * n > 12: a disc of concentric circles of radius k * RING_PITCH (1.05 m), k = 0..K
      (:func:`ring_counts`), so R = K * RING_PITCH grows like 1.05 sqrt(n / pi) m (n = 1000:
      K = 18, R = 18.9 m, L = 37.8 m; n = 10^6: R = 592 m); a single circle would need
      R ~ n / (2 pi) (159 m at n = 1000).

    L = R / sin(RING_CONE): the UAVs lie on a sphere of radius L about the load, the outer circle
    on the 30-degree cone and the inner ones on steeper cones.

    Parameters
    ----------
    n : int
        Number of UAVs of the ring.
    """
    if n <= RING_SINGLE_MAX:
        r = 0.5 if n == 1 else max(0.5, RING_SPACING / (2 * np.sin(np.pi / n)))
    else:
        r = (len(ring_counts(n)) - 1) * RING_PITCH
    return float(r), float(r / np.sin(RING_CONE))


def ring_formation(n: int) -> np.ndarray:
    """UAV positions (n, 3) of ``ring(n)`` relative to the load, m.

    The rule: every UAV on a circle of :func:`ring_counts` (evenly spaced, agent order circle by
    circle from the centre out), at horizontal radius rho_i, and at height sqrt(L^2 - rho_i^2) on
    the sphere of radius L of :func:`ring_geometry`. In the disc any two UAVs are at least
    RING_PITCH = 1.05 m apart: on one circle by the chord, on circles k != k' because their
    horizontal radii differ by at least the pitch (and the 3-D distance is at least the
    horizontal one). Up to 12 UAVs this is the single ring on the 30-degree cone with
    neighbours RING_SPACING = 1 m apart, as before; from 13 on the disc is about as wide
    (R = 2.1 m at n = 13, the single ring 2.09 m) and much narrower for large n.

    Parameters
    ----------
    n : int
        Number of UAVs of the ring.
    """
    r, L = ring_geometry(n)
    counts = ring_counts(n)
    if counts.size == 1:
        rho = np.full(n, r)
        phi = 2 * np.pi * np.arange(n) / n
    else:
        k = np.repeat(np.arange(counts.size), counts)
        start = np.repeat(np.cumsum(counts) - counts, counts)
        j = np.arange(n) - start
        rho = k * RING_PITCH
        phi = 2 * np.pi * j / np.maximum(counts[k], 1)
    if counts.size == 1:  # the single ring: exactly the cone (z = L cos 30deg), as before
        z = np.full(n, L * np.cos(RING_CONE))
    else:
        z = np.sqrt(L * L - rho * rho)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], 1)


def ring_directions(n: int, weight: float = 10.0, positions=None) -> np.ndarray:
    """Nominal directions a_i (n, 3) whose min-norm hover split lies along the ring's cables.

    Derivation. The min-norm split (:func:`slung.allocation.min_norm`) is t_i = W_i^-1 lambda with
    W_i^-1 = (I - a_i a_i')/w + a_i a_i' and lambda = (sum_i W_i^-1)^-1 F.
    1. lambda is vertical for a vertical F when e3 is an eigenvector of
       sum_i W_i^-1 = (n/w) I + (1 - 1/w) sum_i a_i a_i', i.e. sum_i a_iz (a_ix, a_iy) = 0. It holds
       here because every circle of :func:`ring_counts` holds 0 or >= 2 evenly spaced UAVs with
       the same a_iz, so their horizontal parts sum to zero.
    2. With lambda vertical, t_i = W_i^-1 lambda lies in the vertical plane of a_i and tilts it
       towards the vertical: tan(angle of t_i) = x (1 - 1/w) / (1 + x^2/w) for a_i at
       tan(angle) = x. For the cable's own angle, tan = k_i = rho_i / z_i (per agent: 30 degrees on
       the outer circle, less inside, 0 at the centre), the root that tends to x = k_i as
       w -> infinity is x_i = 2 k_i / ((1 - 1/w) + sqrt((1 - 1/w)^2 - 4 k_i^2 / w)), real for
       k_i <= (1 - 1/w) sqrt(w) / 2 (55 degrees at w = 10).
    So x_id(0) = x_i(0) exactly and the run starts in equilibrium whatever L (with a_i on the
    cables themselves, x_id starts L * 3.3 degrees off on the 30-degree cone: 0.2 m at n = 12).
    ``positions`` (n, 3), UAVs relative to the load, default :func:`ring_formation`.

    Parameters
    ----------
    n : int
        Number of UAVs of the ring.
    weight : float
        The min-norm allocation's weight w (``allocation.weight``).
    positions : array_like, optional
        As above.
    """
    w = float(weight)
    if positions is None and n <= RING_SINGLE_MAX:  # the single ring: every cable on the cone
        k = np.tan(RING_CONE)
        x = ((1 - 1 / w) - np.sqrt((1 - 1 / w) ** 2 - 4 * k * k / w)) / (2 * k / w)
        th = np.full(n, np.arctan(x))
        phi = 2 * np.pi * np.arange(n) / n
        return -np.stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.cos(th)], 1)
    x = ring_formation(n) if positions is None else np.asarray(positions, float)
    rho = np.hypot(x[:, 0], x[:, 1])
    k = rho / x[:, 2]
    disc = (1 - 1 / w) ** 2 - 4 * k * k / w
    if np.any(disc < 0):
        raise ConfigError(f"allocation.weight: {w:g} is too small for a cable {np.degrees(np.arctan(k.max())):.3g} "
                          f"degrees off the vertical (no min-norm direction puts the hover split along it)")
    th = np.arctan(2 * k / ((1 - 1 / w) + np.sqrt(disc)))  # the stable form of the root (k_i -> 0)
    phi = np.arctan2(x[:, 1], x[:, 0])
    return -np.stack([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.cos(th)], 1)


def ring(n: int = 12) -> Scenario:
    """n UAVs on cables of one length above the load (a ring, or a disc of rings), flying a slow circle.

    * The load mass is 0.075 n kg, so each cable carries about the share of the paper's case.
    * The load's PID gains are the Table's scaled by m_L / 0.225 kg, so the load loop
      m_L s^3 + k_dL s^2 + k_pL s + k_iL keeps the paper's closed-loop poles for every n.
    * Formation (:func:`ring_formation`): up to 12 UAVs on one circle on a 30-degree cone, more on
      concentric circles 1.05 m apart (outer radius ~ 1.05 sqrt(n / pi) m) with every cable of
      length L = R / sin 30deg; any two UAVs at least 1 m apart (n = 12: r = 1.93 m, L = 3.86 m;
      n = 1000: R = 18.9 m, L = 37.8 m).
    * The allocation is min-norm (the paper's split would load agent n with all corrections),
      with nominal directions from :func:`ring_directions`, so the hover split points along the
      cables and the run starts in equilibrium.
    * The UAV gains stay the paper's. Per metre of load error the desired positions x_id move by
      about L times the change of cable direction, and the cable force per metre of UAV
      displacement falls like 1/L, so the loop gain does not depend on L; the UAV excursions do,
      and the disc keeps them small (L = 37.8 m at n = 1000; one circle would need 318 m).
    * Every agent has the same mass, cable length and gains, so a certificate reduces to one
      agent type whatever n (:mod:`slung.certify`; the formation does not enter its error
      dynamics, only the disturbance bounds).
    * Above 100 agents the trajectory keeps a row every :func:`ring_log_every` steps.
    * The control period is :func:`ring_control_dt`'s: 1 ms, 0.5 ms above RING_FAST_N agents and
      0.25 ms above RING_FASTER_N, where a slower loop starts a period-two tension oscillation.

    Parameters
    ----------
    n : int
        Number of UAVs, 1 to :data:`MAX_RING_N`.
    """
    if n < 1:
        raise ConfigError("team.n: must be at least 1")
    if n > RING_VALIDATE_N:
        return _large_ring(n)
    return validate_scenario(_ring_dict(n))


def _ring_dict(n: int, positions=None) -> dict:
    r, L = ring_geometry(n)
    if positions is None:
        positions = ring_formation(n).tolist()
    m_L = 0.075 * n
    k = m_L / PAPER_LOAD_MASS
    shape = (f"on a 30-degree cone (radius {r:.3g} m" if n <= RING_SINGLE_MAX else
             f"in a disc of {len(ring_counts(n)) - 1} rings (outer radius {r:.3g} m on a 30-degree cone")
    return {
        "name": "ring",
        "description": f"{n} UAVs {shape}, cables {L:.3g} m) carrying a 0.075 n kg load around a slow circle.",
        "load": {"mass": m_L},
        "team": {
            "n": n,
            "mass": [0.5] * n,
            "inertia": [[0.0232, 0.0232, 0.04]] * n,
            "cable_length": [L] * n,
            "position": positions,
        },
        "gains": {"load": {"kp": [9.0 * k] * 3, "kd": [3.5 * k] * 3, "ki": [0.2 * k] * 3}},
        "reference": {"kind": "circle", "radius": 0.5, "period": 10.0, "climb_rate": 0.0, "warp": 3.0},
        "allocation": {"method": "min-norm", "weight": 10.0,
                       "directions": ring_directions(n).tolist() if positions else []},
        "sim": {"duration": 20.0, "settle_time": 10.0, "control_dt": ring_control_dt(n),
                **({"log_every": ring_log_every(n)} if n > 100 else {})},
    }


def ring_control_dt(n: int) -> float:
    """The control period of ``ring(n)``, s: 1 ms up to RING_FAST_N agents, 0.5 ms up to
    RING_FASTER_N, 0.25 ms above (see there).

    Parameters
    ----------
    n : int
        Number of UAVs of the ring.
    """
    return 1e-3 if n <= RING_FAST_N else 5e-4 if n <= RING_FASTER_N else 2.5e-4


def ring_log_every(n: int) -> int:
    """Control steps per trajectory row of ``ring(n)``: every step up to n = 100, then one row
    every 10^ceil(log10(n / 100)) ms (n = 1000: 10 steps, rows at 100 Hz) at the control period
    of :func:`ring_control_dt`. This keeps the 20 s trajectory (about 30 n columns) near 0.5 GB,
    inside the default output budget; the metrics still use every step.

    Parameters
    ----------
    n : int
        Number of UAVs of the ring.
    """
    if n <= 100:
        return 1
    row_ms = 10 ** math.ceil(math.log10(n / 100) - 1e-12)
    return int(round(row_ms * 1e-3 / ring_control_dt(n)))


def _large_ring(n: int) -> Scenario:
    """``ring(n)`` without validating n-long lists one element at a time (O(n) numpy instead).

    The scalar settings are validated on a 3-agent team whose load, gains, reference,
    allocation and simulation settings are replaced by the n-agent ones; the per-agent lists
    (equal masses, inertias and lengths, positions of :func:`ring_formation`) hold by
    construction and are checked here with numpy: finite, on the sphere of radius L above the
    load, and no two UAVs closer than RING_PITCH (each circle's chord, circles a pitch apart).
    """
    d = _ring_dict(n, positions=[])
    small = _ring_dict(3)
    small.update({k: d[k] for k in ("description", "load", "gains", "reference", "allocation", "sim")})
    r, L = ring_geometry(n)
    x = ring_formation(n)
    counts = ring_counts(n)
    if not (np.all(np.isfinite(x)) and np.allclose(np.linalg.norm(x, axis=1), L, rtol=1e-12)
            and np.all(x[:, 2] > 0)):
        raise ConfigError(f"team.position: the {n}-agent formation is not on its cable sphere")
    rho = np.arange(counts.size) * RING_PITCH
    chord = np.where(counts > 1, 2 * rho * np.sin(np.pi / np.maximum(counts, 1)), np.inf)
    if chord.min() < RING_PITCH * (1 - 1e-12):
        raise ConfigError(f"team.position: neighbours of the {n}-agent formation are closer than {RING_PITCH:g} m")
    pick = [0, n // 3, 2 * n // 3]
    small["team"]["cable_length"] = [L] * 3
    small["team"]["position"] = x[pick].tolist()
    a = ring_directions(n, positions=x)
    small["allocation"] = dict(d["allocation"], directions=a[pick].tolist())
    base = validate_scenario(small)
    # 2 n three-float lists: the cyclic garbage collector would sweep them again and again while
    # they are built (most of the build at n = 10^6) and finds nothing in them, so it pauses meanwhile
    paused = gc.isenabled()
    gc.disable()
    try:
        a_list, x_list = a.tolist(), x.tolist()
    finally:
        if paused:
            gc.enable()
    alloc = base.allocation.model_copy(update={"directions": a_list})
    team = base.team.model_copy(update={"n": n, "mass": d["team"]["mass"], "inertia": d["team"]["inertia"],
                                        "cable_length": d["team"]["cable_length"], "position": x_list})
    return base.model_copy(update={"team": team, "allocation": alloc})


def paper_gusty() -> Scenario:
    """paper-smooth in wind, with drag, rotor limits, motor lag, sensor noise and latency.

    Figures for a 0.5 kg quadrotor, the AscTec Hummingbird of RotorPy's
    ``hummingbird_params.py`` (Folk et al., RotorPy, 2023), unless stated:
    * wind: 3 m/s mean along x, with MIL-F-8785C low-altitude turbulence that fits it (``mean-wind``:
      W20 from the mean wind through the standard's log profile) at the team's height, clamped to the
      model's 10 ft floor: sigma = 0.69, 0.69, 0.35 m/s, L = 23.1, 23.1, 3.05 m;
    * rotor drag d_x = d_y = 4 k_d omega_h = 0.223 N s/m (k_d = 1.19e-4 kg/rad, hover rotor speed
      omega_h = sqrt(m g / (4 k_eta)) = 469 rad/s with k_eta = 5.57e-6 N/(rad/s)^2; Faessler et al.,
      RA-L 2018, identified 0.43-0.46 1/s per unit mass, 0.22 N s/m at 0.5 kg) and
      d_z = 4 k_z omega_h = 0.436 N s/m (induced inflow, k_z = 2.32e-4 kg/rad);
    * the load: a 10 cm sphere, C_d = 0.47 (subcritical, Re ~ 2e4), A = 7.854e-3 m^2, rho = 1.225 kg/m^3;
    * rotors: arm 0.17 m, yaw torque per thrust k_m / k_eta = 1.36e-7 / 5.57e-6 = 0.0244 m, thrust in
      [0, 2.5 m g / 4] = [0, 3.066] N per rotor, motor time constant 20 ms (RotorPy's Hummingbird has
      5 ms; 20 ms is a typical figure for hobby brushless motors with 8-10 inch propellers);
    * sensing: motion capture with 1 mm, 1 mm/s and 0.5 deg (per axis) noise; a gyro with
      0.0055 rad/s noise (the BMI088's 0.014 deg/s/sqrt(Hz) over a 500 Hz band); one control
      period of latency.
    """
    d = _paper_dict(4.0, "paper-gusty",
                    "paper-smooth in a 3 m/s wind with turbulence that fits it, drag, rotor limits, motor lag, "
                    "sensor noise and one period of latency.")
    d.update(
        wind={"mean": [3.0, 0.0, 0.0], "turbulence": "mean-wind"},
        aero={"uav_drag": [0.223, 0.223, 0.436], "load_cd": 0.47, "load_area": 7.854e-3, "air_density": 1.225},
        actuators={"enabled": True, "arm_length": 0.17, "torque_coefficient": 0.0244, "thrust_min": 0.0,
                   "thrust_max": 2.5 * 0.5 * 9.81 / 4, "motor_tau": 0.02},
        sensors={"position_noise": 1e-3, "velocity_noise": 1e-3, "attitude_noise": float(np.radians(0.5)),
                 "rate_noise": 0.0055, "latency": 1},
    )
    return validate_scenario(d)


def ring_failure(n: int = 6) -> Scenario:
    """``ring`` with n agents (default 6); agent 1's cable is released at 8 s and the controller
    knows 0.1 s later, when the allocation hands its share over to the live agents along the
    default hand-over (a smooth step over ``faults.handover`` = 3 s; see ``docs/faults.md``).

    Parameters
    ----------
    n : int
        Number of UAVs of the ring.
    """
    d = ring(n).model_dump(exclude_none=True)
    d.update(name="ring-failure",
             description=f"ring of {n} with agent 1's cable released at 8 s, detected 0.1 s later.",
             faults=[{"agent": 1, "time": 8.0, "kind": "release", "detect_delay": 0.1}])
    return validate_scenario(d)


def crazyflie_trio() -> Scenario:
    """Three Crazyflie 2.1s carrying a 10 g payload on 0.5 m cables (the col-trans set-up's scale).

    The choices, stated: the rotor model is on with the preset's limits (0.088 N per rotor, so
    hover takes about 85 % of the thrust of each vehicle with its third of the load); the cables
    hang on a 30 deg cone; the reference is a gentle climbing circle (0.3 m radius, 8 s period,
    4 s smooth start); the printed gain set is the paper's scaled by the mass ratios (UAV and load
    position gains by m / 0.5 kg and m_L / 0.225 kg, attitude damping by J / 0.0232 kg m^2); with
    the rotor model on, ``gains.set = "auto"`` flies the hardware set instead."""
    import numpy as np

    from .presets import PRESETS

    cf = PRESETS["crazyflie-2.1"]
    L, m_L = 0.5, 0.010
    e3 = np.array([0.0, 0.0, L])
    x = [_Rz(2 * np.pi * k / 3) @ _Ry(-np.pi / 6) @ e3 for k in range(3)]
    ru, rl, rj = cf.mass / 0.5, m_L / 0.225, cf.inertia[0] / 0.0232
    d = {
        "name": "crazyflie-trio",
        "description": "Three Crazyflie 2.1s (preset) carrying a 10 g payload on 0.5 m cables around a slow circle.",
        "load": {"mass": m_L},
        "team": {"n": 3, "preset": "crazyflie-2.1", "cable_length": [L] * 3,
                 "position": [list(map(float, xi)) for xi in x]},
        "gains": {"load": {"kp": [9.0 * rl] * 3, "kd": [3.5 * rl] * 3, "ki": [0.2 * rl] * 3},
                  "uav": {"kp": [40.0 * ru, 40.0 * ru, 60.0 * ru], "kd": [10.0 * ru, 10.0 * ru, 12.0 * ru],
                          "ki": [2.0 * ru, 2.0 * ru, 4.0 * ru]},
                  "attitude": {"kd": [16.0 * rj] * 3}},
        "reference": {"kind": "circle", "radius": 0.3, "period": 8.0, "warp": 4.0},
        "actuators": {"enabled": True},
        "sim": {"duration": 12.0, "settle_time": 6.0},
    }
    return validate_scenario(d)


def plank() -> Scenario:
    """4 UAVs carry a 1 kg, 1.0 x 0.3 x 0.05 m plank (a rigid body) by cables at its corners along
    a smooth circle, with a 45 deg yaw turn of the plank, flown by the pose controller."""
    a, b, c, m_L, L = 1.0, 0.3, 0.05, 1.0, 1.0
    corners = np.array([[a / 2, b / 2, 0.0], [-a / 2, b / 2, 0.0], [-a / 2, -b / 2, 0.0], [a / 2, -b / 2, 0.0]])
    out = corners / np.linalg.norm(corners, axis=1, keepdims=True)
    tilt = np.radians(20.0)  # each cable leans outwards from its corner
    x = corners + L * (np.sin(tilt) * out + np.cos(tilt) * np.array([0.0, 0.0, 1.0]))
    J = m_L / 12 * np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    d = {
        "name": "plank",
        "description": "4 UAVs carry a 1 kg, 1.0 x 0.3 x 0.05 m plank by its corners around a smooth circle, "
                       "turning it 45 deg in yaw.",
        "load": {"kind": "rigid", "mass": m_L, "position": [0.0, 0.0, 0.0], "velocity": [0.0, 0.0, 0.0],
                 "inertia": J.tolist(), "attachments": corners.tolist(),
                 "pose": {"yaw": 45.0, "yaw_start": 6.0, "yaw_duration": 4.0}},
        "team": {
            "n": 4,
            "mass": [0.5] * 4,
            "inertia": [[0.0232, 0.0232, 0.04]] * 4,
            "cable_length": [L] * 4,
            "position": [list(map(float, xi)) for xi in x],
        },
        "reference": {"kind": "circle", "radius": 0.5, "period": 10.0, "warp": 4.0},
        "controller": {"law": "pose"},
        "sim": {"duration": 14.0, "settle_time": 4.0},
    }
    return validate_scenario(d)


def box_failure() -> Scenario:
    """6 UAVs carry a 1.5 kg, 0.6 x 0.4 x 0.3 m box (a rigid body) by cables at the four top
    corners and the middles of the two long top edges around a slow circle, flown by the pose
    controller; agent 1's cable is released at 8 s and the controller knows 0.1 s later, when the
    wrench allocation hands its share over to the five survivors (``faults.handover``)."""
    a, b, c, m_L, L = 0.6, 0.4, 0.3, 1.5, 1.0
    top = c / 2
    r = np.array([[a / 2, b / 2, top], [0.0, b / 2, top], [-a / 2, b / 2, top],
                  [-a / 2, -b / 2, top], [0.0, -b / 2, top], [a / 2, -b / 2, top]])
    out = r * np.array([1.0, 1.0, 0.0])
    out = out / np.linalg.norm(out, axis=1, keepdims=True)
    tilt = np.radians(25.0)
    x = r + L * (np.sin(tilt) * out + np.cos(tilt) * np.array([0.0, 0.0, 1.0]))
    J = m_L / 12 * np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    d = {
        "name": "box-failure",
        "description": "6 UAVs carry a 1.5 kg box around a slow circle; agent 1's cable is released at 8 s.",
        "load": {"kind": "rigid", "mass": m_L, "position": [0.0, 0.0, 0.0], "velocity": [0.0, 0.0, 0.0],
                 "inertia": J.tolist(), "attachments": r.tolist()},
        "team": {
            "n": 6,
            "mass": [0.5] * 6,
            "inertia": [[0.0232, 0.0232, 0.04]] * 6,
            "cable_length": [L] * 6,
            "position": [list(map(float, xi)) for xi in x],
        },
        "reference": {"kind": "circle", "radius": 0.3, "period": 10.0, "warp": 4.0},
        "controller": {"law": "pose"},
        "faults": [{"agent": 1, "time": 8.0, "kind": "release", "detect_delay": 0.1}],
        "sim": {"duration": 16.0, "settle_time": 4.0},
    }
    return validate_scenario(d)


BUILTINS = {"paper": paper, "paper-smooth": paper_smooth, "ring": ring, "paper-gusty": paper_gusty,
            "ring-failure": ring_failure, "crazyflie-trio": crazyflie_trio, "plank": plank,
            "box-failure": box_failure}


DESCRIPTIONS = {
    "paper": "the paper's 3-UAV spiral exactly as printed (20 s); fails on a pull-only cable (event_limit "
             "at about 4 s), kept to show the printed case as it is",
    "paper-smooth": "the same spiral, time-warped to start at rest (default)",
    "ring": "n UAVs on a cone (a disc of rings above 12) around a slow circle (--n N, default 12)",
    "paper-gusty": "paper-smooth with wind, turbulence, drag, rotor limits, motor lag, sensor noise and latency",
    "ring-failure": "ring of 6 (--n N) with agent 1's cable released at 8 s, detected 0.1 s later",
    "crazyflie-trio": "three Crazyflie 2.1s (preset, rotor limits on, hardware gains) carrying a 10 g "
                      "payload around a slow circle (12 s)",
    "plank": "4 UAVs carry a 1 kg plank (a rigid body) by its corners around a smooth circle with a 45 deg "
             "yaw turn, flown by the pose controller (14 s)",
    "box-failure": "6 UAVs carry a 1.5 kg box (a rigid body) around a slow circle; agent 1's cable is released "
                   "at 8 s and the pose controller's wrench allocation hands its share to the survivors (16 s)",
}


#: The largest team the built-in ring builds (its lists are held in memory as TOML would be).
MAX_RING_N = 1_000_000


def get(name: str, n: int | None = None) -> Scenario:
    """A built-in scenario by name; ``n`` applies to ``ring`` (the paper's team is fixed at 3).

    Parameters
    ----------
    name : str
        One of :data:`DESCRIPTIONS` (``slung scenarios`` lists them); an unknown name is a
        one-line :class:`ConfigError` listing the choices.
    n : int, optional
        Team size for ``ring`` and ``ring-failure`` (default 12 and 6).
    """
    if not isinstance(name, str) or name not in BUILTINS:
        raise ConfigError(f"scenario: unknown built-in {name!r} (choose from {', '.join(BUILTINS)})")
    if n is not None:
        if isinstance(n, np.integer):
            n = int(n)
        if isinstance(n, bool) or not isinstance(n, int):
            raise ConfigError(f"team.n: must be an integer (got {n!r})")
        if not 1 <= n <= MAX_RING_N:
            raise ConfigError(f"team.n: must be from 1 to {MAX_RING_N} (got {n})")
    if name == "ring":
        return ring(12 if n is None else n)
    if name == "ring-failure":
        return ring_failure(6 if n is None else n)
    if n is not None and n != 3:
        raise ConfigError(f"--n: scenario '{name}' has a fixed team of 3 UAVs (use 'ring' for other n)")
    return BUILTINS[name]()
