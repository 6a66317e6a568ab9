"""The metrics accumulators, folded inside the scan at every valid control step."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..dynamics import BodyParams, Params
from ..dynamics import _rigid
from ._types import Acc, Log, SimParams

SLACK_TOL = 1e-9  # N: a tension at or below this counts as slack


def zero_acc(n: int) -> Acc:
    # numpy, not jax: a batch builds one per trial, and each jax constructor is a device dispatch
    z, i0 = np.array(0.0), np.array(0)
    inf = np.array(np.inf)
    return Acc(steps=i0, t_last=np.array(np.nan), cnt=np.zeros(2, int), load_max=np.zeros(2),
               load_ss=np.zeros(2), uav_max=np.zeros(2), uav_ss=np.zeros(2), uav_ss_agent=np.zeros(n),
               T_min=inf, T_max=-inf, Td_min=inf, Td_max=-inf, slack_prev=np.zeros(n, bool), slack_onsets=i0,
               slack_first=inf, slack_any=i0, slack_steps=np.zeros(n, int), push_steps=i0, events=i0,
               impulse=z, f_max=-inf, f_min=inf, bz_min=inf, drift_max=z, corr_max=z, lcp_fail=i0,
               tau_max=np.zeros(2), tau_ss=np.zeros(2))


def accumulate(a: Acc, r: Log, p: Params, sp: SimParams, valid) -> Acc:
    """Fold one row into the accumulators (unchanged when ``valid`` is false)."""
    s = r.state
    load_err = jnp.linalg.norm(s.x_L - r.x_Ld, axis=-1)
    uav_err_i = jnp.linalg.norm(s.x - r.x_id, axis=-1)
    uav_err = jnp.max(uav_err_i)
    part = (jnp.arange(2) == (r.t >= sp.settle).astype(int))
    slack = r.T <= SLACK_TOL
    onsets = slack & ~a.slack_prev
    taut = ~slack
    if isinstance(p, BodyParams):  # a rigid body: each cable ends at its attachment point
        le = jnp.abs(_rigid.geometry(s, p)[0] - p.L)
    else:
        le = jnp.abs(jnp.linalg.norm(s.x_L - s.x, axis=-1) - p.L)
    bz = 1 - 2 * (s.q[:, 1] ** 2 + s.q[:, 2] ** 2)
    tau2 = jnp.sum(r.tau**2, axis=-1)  # (n,) |tau_i|^2
    new = Acc(
        steps=a.steps + 1,
        t_last=r.t,
        cnt=a.cnt + part,
        load_max=jnp.where(part, jnp.maximum(a.load_max, load_err), a.load_max),
        load_ss=a.load_ss + part * load_err**2,
        uav_max=jnp.where(part, jnp.maximum(a.uav_max, uav_err), a.uav_max),
        uav_ss=a.uav_ss + part * uav_err**2,
        uav_ss_agent=a.uav_ss_agent + uav_err_i**2,
        T_min=jnp.minimum(a.T_min, jnp.min(r.T)),
        T_max=jnp.maximum(a.T_max, jnp.max(r.T)),
        Td_min=jnp.minimum(a.Td_min, jnp.min(r.T_d)),
        Td_max=jnp.maximum(a.Td_max, jnp.max(r.T_d)),
        slack_prev=slack,
        slack_onsets=a.slack_onsets + jnp.sum(onsets),
        slack_first=jnp.where(jnp.any(slack), jnp.minimum(a.slack_first, r.t), a.slack_first),
        slack_any=a.slack_any + jnp.any(slack),
        slack_steps=a.slack_steps + slack,
        push_steps=a.push_steps + jnp.any(r.T < -SLACK_TOL),
        events=a.events + r.events,
        impulse=a.impulse + jnp.sum(r.impulse),
        f_max=jnp.maximum(a.f_max, jnp.max(r.f)),
        f_min=jnp.minimum(a.f_min, jnp.min(r.f)),
        bz_min=jnp.minimum(a.bz_min, jnp.min(bz)),
        drift_max=jnp.maximum(a.drift_max, jnp.max(jnp.where(taut, le, 0.0))),
        corr_max=jnp.maximum(a.corr_max, r.correction),
        lcp_fail=a.lcp_fail + (~r.lcp_ok),
        tau_max=jnp.where(part, jnp.maximum(a.tau_max, jnp.sqrt(jnp.max(tau2))), a.tau_max),
        tau_ss=a.tau_ss + part * jnp.sum(tau2),
    )
    if a.pose is not None:  # the rigid-body load's attitude error (deg) against its desired attitude
        err = load_attitude_error(s.q_L, getattr(r.extra, "q_Ld", None))
        new = new._replace(pose=(jnp.where(part, jnp.maximum(a.pose[0], err), a.pose[0]), a.pose[1] + part * err**2))
    return jax.tree_util.tree_map(lambda x, y: jnp.where(valid, x, y), new, a)


def load_attitude_error(q_L, q_Ld=None):
    """The rigid-body load's attitude error, deg: the angle of R_d' R_L, with R_d the
    controller's desired attitude (its ``q_Ld`` signal) or, for a controller without one, level
    with zero yaw (the identity). Works on numpy and jax arrays, with leading axes."""
    from .._quaternion import qconj, qmul

    if q_Ld is None:
        w = q_L[..., 0]
    else:
        w = qmul(qconj(q_Ld), q_L)[..., 0]
    return jnp.degrees(2 * jnp.arccos(jnp.clip(jnp.abs(w), 0.0, 1.0)))


