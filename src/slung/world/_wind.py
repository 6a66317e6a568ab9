"""Wind: a mean vector, Dryden turbulence and discrete 1-cosine gusts.

Dryden turbulence (MIL-F-8785C, the form MIL-HDBK-1797 also gives), one-sided PSDs per rad/s
of temporal frequency omega, for airspeed V (m/s):

    Phi_u(omega) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u omega / V)^2)
    Phi_v(omega) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v omega / V)^2) / (1 + (L_v omega / V)^2)^2
    Phi_w(omega) = the same as Phi_v with L_w, sigma_w

Each is produced by a shaping filter driven by unit-intensity white noise, tau = L / V:

    H_u(s) = sigma_u sqrt(2 tau_u) / (1 + tau_u s)
    H_v(s) = sigma_v sqrt(tau_v) (1 + sqrt(3) tau_v s) / (1 + tau_v s)^2

whose variance is exactly sigma^2. The filters' state-space form (5 states) is discretised
exactly for the control period dt once, in numpy/scipy, at build time: x_{k+1} = Phi x_k +
G xi_k with Phi = exp(A dt), xi_k ~ N(0, I_5) and G G' = Q_d = int_0^dt e^{As} B B' e^{A's} ds
(Van Loan's matrix exponential). The first state is drawn from the stationary covariance, so
the record is stationary from t = 0.

Frame: u is along the horizontal mean wind (world x when there is none), v is horizontal and
to its left, w is up. The field is uniform over the team (every UAV and the load feel the
same wind): the team spans a few metres, much less than the scale lengths at low altitude.

Low-altitude model (h in ft; MIL-F-8785C): L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2,
sigma_w = 0.1 W20, sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4, where W20 is the
wind speed at 20 ft. The presets fix W20 = 15, 30, 45 kt (light, moderate, severe). The
``mean-wind`` intensity takes W20 from the scenario's own mean wind instead, so that the
turbulence fits it: the mean wind is the wind at the team's height h, and MIL-F-8785C's
logarithmic wind-shear profile

    W(h) = W20 ln(h / z0) / ln(20 ft / z0),   z0 = 0.15 ft (its figure for Category C, the
                                              terminal flight phases near the ground)

gives W20 = |mean_horizontal| ln(20 ft / z0) / ln(h / z0). At h = 10 ft (the model's floor)
W20 = 1.165 |mean|; at 10 m, 0.908 |mean|. Then sigma_u / |mean| = 0.229 at 10 ft and
0.172 at 10 m, inside Taylor's frozen-turbulence assumption (sigma << V).

The altitude h is ``wind.altitude`` when given; otherwise the team's height, the mean initial
height of the UAVs above z = 0 (world z up, the ground at z = 0), clamped to the model's range
[10 ft, 1000 ft]. Explicit ``sigma`` and ``scale_length`` replace the derived ones (either or
both), and ``custom`` takes both from the configuration alone.

What the filters can discretise (checked when the scenario is validated, :func:`check`): each
filter time constant tau = L / V must lie in [dt / 100, 1e6 dt] for the control period dt
(within it the discrete stationary variance matches sigma^2 to 1e-9 relative; beyond dt/tau ~
700 the matrix exponential overflows, and as dt/tau -> 0 the filter's pole reaches 1 and the
stationary covariance is lost to rounding); sigma <= 100 m/s and |mean| <= 100 m/s (far
above any wind a quadrotor flies in: severe turbulence at 10 ft is sigma_u = 4.6 m/s).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

FT = 0.3048  # m
KT = 0.514444  # m/s
W20 = {"light": 15.0 * KT, "moderate": 30.0 * KT, "severe": 45.0 * KT}
Z0 = 0.15 * FT  # m, MIL-F-8785C's roughness length of the wind-shear profile (Category C)
ALT_MIN, ALT_MAX = 10.0 * FT, 1000.0 * FT  # m, the low-altitude model's range
SIGMA_MAX = 100.0  # m/s, the largest turbulence intensity accepted
MEAN_MAX = 100.0  # m/s, the largest mean wind speed accepted
DT_OVER_TAU_MAX, DT_OVER_TAU_MIN = 100.0, 1e-6  # the filters' discretisable range of dt / (L / V)


class WindParams(NamedTuple):
    """Wind model parameters (all arrays; a pytree).

    Attributes
    ----------
    mean : jax.Array
        (3,) mean wind (world), m/s
    Phi : jax.Array
        (5, 5) discrete transition of the Dryden filters over dt
    G : jax.Array
        (5, 5) square root of the discrete noise covariance, G G' = Q_d
    C : jax.Array
        (3, 5) filter output -> world wind, m/s (includes the u, v, w frame)
    P0 : jax.Array
        (5, 5) square root of the stationary covariance (initial draw)
    gust_start : jax.Array
        (G,) s
    gust_duration : jax.Array
        (G,) s
    gust_peak : jax.Array
        (G, 3) m/s
    """

    mean: jax.Array  # (3,) mean wind (world), m/s
    Phi: jax.Array  # (5, 5) discrete transition of the Dryden filters over dt
    G: jax.Array  # (5, 5) square root of the discrete noise covariance, G G' = Q_d
    C: jax.Array  # (3, 5) filter output -> world wind, m/s (includes the u, v, w frame)
    P0: jax.Array  # (5, 5) square root of the stationary covariance (initial draw)
    gust_start: jax.Array  # (G,) s
    gust_duration: jax.Array  # (G,) s
    gust_peak: jax.Array  # (G, 3) m/s


def w20_from_mean(speed: float, altitude: float) -> float:
    """The wind at 20 ft (m/s) of MIL-F-8785C's logarithmic profile whose speed at ``altitude``
    (m) is ``speed`` (m/s): W20 = speed ln(20 ft / z0) / ln(h / z0), z0 = 0.15 ft."""
    return float(speed) * np.log(20.0 * FT / Z0) / np.log(altitude / Z0)


def preset(intensity, altitude: float):
    """MIL-F-8785C low-altitude sigma (3,) m/s and scale lengths (3,) m at ``altitude`` (m).
    ``intensity`` is a preset name (light, moderate, severe) or W20 itself in m/s.

    Parameters
    ----------
    intensity : str or float
        ``"light"``, ``"moderate"`` or ``"severe"``, or the wind at 20 ft (W20), m/s.
    altitude : float
        Altitude, m.
    """
    h = altitude / FT
    den = 0.177 + 0.000823 * h
    sw = 0.1 * (W20[intensity] if isinstance(intensity, str) else float(intensity))
    su = sw / den**0.4
    Lw, Lu = h * FT, h / den**1.2 * FT
    return np.array([su, su, sw]), np.array([Lu, Lu, Lw])


def dryden_psd(omega, sigma, L, V):
    """One-sided Dryden PSDs (3, len(omega)) in (m/s)^2 per rad/s, at omega (rad/s).

    Parameters
    ----------
    omega : array_like
        Angular frequencies, rad/s.
    sigma : array_like
        (3,) turbulence intensities sigma_u, sigma_v, sigma_w, m/s.
    L : array_like
        (3,) scale lengths L_u, L_v, L_w, m.
    V : float
        Airspeed of the filters, m/s (:func:`airspeed`).
    """
    omega = np.asarray(omega, float)
    x = [np.asarray(Li) * omega / V for Li in L]
    pu = sigma[0] ** 2 * 2 * L[0] / (np.pi * V) / (1 + x[0] ** 2)
    pv = sigma[1] ** 2 * L[1] / (np.pi * V) * (1 + 3 * x[1] ** 2) / (1 + x[1] ** 2) ** 2
    pw = sigma[2] ** 2 * L[2] / (np.pi * V) * (1 + 3 * x[2] ** 2) / (1 + x[2] ** 2) ** 2
    return np.stack([pu, pv, pw])


def filters(sigma, L, V):
    """Continuous state space (A (5,5), B (5,5), C (3,5)) of the three shaping filters,
    each driven by its own unit-intensity white noise (B is diagonal in the noise inputs).

    Parameters
    ----------
    sigma : array_like
        (3,) turbulence intensities sigma_u, sigma_v, sigma_w, m/s.
    L : array_like
        (3,) scale lengths L_u, L_v, L_w, m.
    V : float
        Airspeed of the filters, m/s (:func:`airspeed`).
    """
    A, B, C = np.zeros((5, 5)), np.zeros((5, 5)), np.zeros((3, 5))
    tu = L[0] / V
    A[0, 0], B[0, 0], C[0, 0] = -1 / tu, sigma[0] * np.sqrt(2 * tu) / tu, 1.0
    for k, i in ((1, 1), (2, 3)):  # v: states 1, 2; w: states 3, 4 (controllable canonical form)
        t = L[k] / V
        A[i, i + 1] = 1.0
        A[i + 1, i], A[i + 1, i + 1] = -1 / t**2, -2 / t
        B[i + 1, i + 1] = 1.0
        K = sigma[k] * np.sqrt(t)
        C[k, i], C[k, i + 1] = K / t**2, K * np.sqrt(3) * t / t**2
    return A, B, C


def discretize(A, B, dt):
    """Exact zero-order discretisation of dx = A x dt + B dW: (Phi, Q_d) by Van Loan.

    Parameters
    ----------
    A : np.ndarray
        (m, m) drift matrix.
    B : np.ndarray
        (m, m) noise input matrix.
    dt : float
        Sample period, s.
    """
    from scipy.linalg import expm

    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, B @ B.T, A.T
    E = expm(M * dt)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


def _sqrtm_psd(Q):
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def _frame(mean):
    h = np.array([mean[0], mean[1], 0.0])
    nh = np.linalg.norm(h)
    eu = h / nh if nh > 1e-12 else np.array([1.0, 0.0, 0.0])
    ev = np.cross([0.0, 0.0, 1.0], eu)
    return np.stack([eu, ev, [0.0, 0.0, 1.0]], 1)  # columns: u, v, w directions in the world


def team_height(sc) -> float:
    """The team's height (m): the mean initial height of the UAVs above z = 0."""
    return float(np.mean(np.asarray(sc.team.position, float)[:, 2]))


def altitude(cfg, height: float | None = None) -> float:
    """The altitude (m) of the low-altitude model: ``wind.altitude`` when given, else the team's
    ``height`` (m; None: the floor) clamped to [10 ft, 1000 ft]."""
    if cfg.altitude is not None:
        return float(cfg.altitude)
    h = ALT_MIN if height is None or not np.isfinite(height) else float(height)
    return float(np.clip(h, ALT_MIN, ALT_MAX))


def intensity(cfg, height: float | None = None):
    """Turbulence sigma (3,) m/s and scale lengths (3,) m of a ``[wind]`` section for a team at
    ``height`` (m): the preset or the mean-wind model at :func:`altitude`, then the explicit
    ``sigma`` and ``scale_length`` in their place where given. ``none``: zeros and unit lengths."""
    if cfg.turbulence == "none":
        return np.zeros(3), np.ones(3)
    if cfg.turbulence == "custom":
        return np.asarray(cfg.sigma, float), np.asarray(cfg.scale_length, float)
    h = altitude(cfg, height)
    if cfg.turbulence == "mean-wind":
        sigma, L = preset(w20_from_mean(np.linalg.norm(np.asarray(cfg.mean, float)[:2]), h), h)
    else:
        sigma, L = preset(cfg.turbulence, h)
    if cfg.sigma is not None:
        sigma = np.asarray(cfg.sigma, float)
    if cfg.scale_length is not None:
        L = np.asarray(cfg.scale_length, float)
    return sigma, L


def check(cfg, dt: float, height: float | None = None) -> None:
    """Refuse (``ValueError`` naming the field) a ``[wind]`` section whose turbulence the filters
    cannot discretise for the control period ``dt`` (s); see the module docstring."""
    speed = float(np.linalg.norm(np.asarray(cfg.mean, float)))
    if speed > MEAN_MAX:
        raise ValueError(f"wind.mean: |mean| = {speed:.3g} m/s is more than the {MEAN_MAX:g} m/s accepted")
    if cfg.turbulence == "none":
        return
    sigma, L = intensity(cfg, height)
    if np.max(sigma) > SIGMA_MAX:
        field = "wind.sigma" if cfg.sigma is not None else "wind.mean"
        raise ValueError(f"{field}: turbulence intensity sigma = {np.max(sigma):.3g} m/s is more than the "
                         f"{SIGMA_MAX:g} m/s accepted")
    V = airspeed(cfg)
    for k, name in enumerate("uvw"):
        if sigma[k] == 0:
            continue  # a component that is off needs no filter
        r = dt / (L[k] / V)
        if DT_OVER_TAU_MIN <= r <= DT_OVER_TAU_MAX:
            continue
        field = ("wind.scale_length" if cfg.scale_length is not None else
                 "wind.airspeed" if cfg.airspeed is not None else
                 "wind.mean" if r > 1 else "sim.control_dt")
        bound = (f"shorter than dt / {DT_OVER_TAU_MAX:g}" if r > DT_OVER_TAU_MAX
                 else f"longer than {1 / DT_OVER_TAU_MIN:.0e} dt")
        raise ValueError(f"{field}: the {name} filter's time constant L_{name} / V = {L[k]:.3g} m / {V:.3g} m/s "
                         f"= {L[k] / V:.3g} s is {bound} (dt = {dt:g} s), which the turbulence filters "
                         f"cannot discretise")


def wind_params(cfg, dt: float, height: float | None = None) -> WindParams:
    """Build :class:`WindParams` from a ``[wind]`` section for control period ``dt`` (s) and a
    team at ``height`` (m; see :func:`altitude`).

    Parameters
    ----------
    cfg : slung.world.Wind
        The scenario's ``[wind]`` section.
    dt : float
        Control period, s.
    height : float, optional
        The team's height, m (None: the model's 10 ft floor).
    """
    from scipy.linalg import solve_discrete_lyapunov

    mean = np.asarray(cfg.mean, float)
    sigma, L = intensity(cfg, height)
    V = airspeed(cfg) if cfg.turbulence != "none" else 1.0  # no turbulence: the (zero) filters' V is moot
    A, B, C = filters(sigma, L, V)
    Phi, Qd = discretize(A, B, dt)
    Pinf = solve_discrete_lyapunov(Phi, Qd)
    g = cfg.gusts
    f = lambda x: jnp.asarray(np.asarray(x, float))
    return WindParams(
        f(mean), f(Phi), f(_sqrtm_psd(Qd)), f(_frame(mean) @ C), f(_sqrtm_psd(Pinf)),
        f([x.start for x in g]), f([x.duration for x in g]), f(np.reshape([x.peak for x in g], (-1, 3))),
    )


def airspeed(cfg) -> float:
    """Airspeed V (m/s) of the Dryden filters: ``wind.airspeed`` or max(|mean|, 1 m/s).

    Parameters
    ----------
    cfg : slung.world.Wind
        The scenario's ``[wind]`` section.
    """
    return float(cfg.airspeed) if cfg.airspeed is not None else max(float(np.linalg.norm(cfg.mean)), 1.0)


def turbulence_init(key, p: WindParams):
    """A draw of the filter state from its stationary distribution, (5,).

    Parameters
    ----------
    key : jax.Array
        A ``jax.random`` key.
    p : WindParams
        The wind's parameters (:func:`wind_params`).
    """
    return p.P0 @ jax.random.normal(key, (5,))


def turbulence_step(x, key, p: WindParams):
    """Advance the filter state (5,) by one control period with a fresh key.

    Parameters
    ----------
    x : jax.Array
        (5,) filter state.
    key : jax.Array
        A ``jax.random`` key.
    p : WindParams
        The wind's parameters (:func:`wind_params`).
    """
    return p.Phi @ x + p.G @ jax.random.normal(key, (5,))


def gusts(t, p: WindParams):
    """Sum of the 1-cosine gusts at time t (s), (3,) m/s.

    Parameters
    ----------
    t : float or jax.Array
        Time, s.
    p : WindParams
        The wind's parameters (:func:`wind_params`).
    """
    tau = (t - p.gust_start) / p.gust_duration
    on = (tau >= 0) & (tau <= 1)
    shape = jnp.where(on, 0.5 * (1 - jnp.cos(2 * jnp.pi * tau)), 0.0)
    return jnp.sum(shape[:, None] * p.gust_peak, axis=0)


def wind(t, x, p: WindParams):
    """Air velocity (world, m/s), (3,): mean + turbulence C x + gusts.

    Parameters
    ----------
    t : float or jax.Array
        Time, s.
    x : jax.Array
        (5,) turbulence filter state.
    p : WindParams
        The wind's parameters (:func:`wind_params`).
    """
    return p.mean + p.C @ x + gusts(t, p)


def turbulence_record(key, p: WindParams, steps: int):
    """A (steps, 3) record of the turbulence alone (world frame), jitted; for tests and plots.

    Parameters
    ----------
    key : jax.Array
        A ``jax.random`` key.
    p : WindParams
        The wind's parameters (:func:`wind_params`).
    steps : int
        Control periods to record.
    """

    @jax.jit
    def run(key):
        k0, key = jax.random.split(key)

        def body(c, _):
            x, k = c
            k, sub = jax.random.split(k)
            return (turbulence_step(x, sub, p), k), p.C @ x

        _, ys = jax.lax.scan(body, (turbulence_init(k0, p), key), None, length=steps)
        return ys

    return run(key)
