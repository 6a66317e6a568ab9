"""Gain tuning over a Monte Carlo batch of a scenario's random world: :func:`tune_mc`.

``slung tune SCENARIO --method gradient`` (optax Adam on the exact derivative), ``--method
cma-es`` (the ``cma`` package's CMA-ES, the derivative-free baseline) and, for the benchmark,
Nelder-Mead on the same objective (:func:`tune_mc` with ``method="nelder-mead"``; the command's
default ``--method nelder-mead`` is the certified-size search of :mod:`slung.certify._tune`).

The choices, stated:

* **The random world.** ``trials`` trials of the scenario drawn as a sweep draws them
  (:mod:`slung.sweep._sampling`, ``SeedSequence(seed, spawn_key=(k, ...))``): each its own
  ``sim.seed`` (turbulence, gusts' noise, sensor noise) and a payload mass drawn uniformly within
  +-``mass_error`` of the nominal one, while the controller keeps the nominal mass
  (``controller.load_mass``), as in ``examples/robustness.toml``. The same trials, drawn once,
  serve every iteration and every method.
* **The gains.** Every field of the paper's controller's :class:`slung.control.Gains` (load
  kp, kd, ki; UAV kp, kd, ki; attitude rho, K_d, beta, gamma), in two groups per field: the
  horizontal axes (x, y; roll, pitch) and the vertical one (z; yaw), each group shared by every
  agent; a field that is zero in the start (``beta`` by default) is left out, as scaling cannot
  move it. The paper's default has 9 fields, 18 parameters. Each group is a factor
  g = g0 exp(theta) on the starting gains, so the gains stay positive; theta stays inside
  ``[log lo, log hi]`` of ``gain_range`` (projected after each step).
* **The start.** The gains the scenario flies (the hardware set's values when it flies that set),
  flown as a printed set: that is how the tuned TOML flies them. The printed set has no
  anti-windup clamp of the integrators (the hardware set has one), so the start is tuned without
  it too, and the report's "table" column is that printed-set run.
* **The objectives** (per trial, averaged over the trials): ``robustness``, the RMS load error over
  the steady window t >= ``sim.settle_time``, the smooth counterpart of the robustness table's
  ``load_error.steady.max``; ``rms``, the RMS load error over the whole run.
* **Failures.** A batch in which any trial does not end ``"ok"`` has cost +inf. Adam then goes
  back to the last point and halves its step; CMA-ES and Nelder-Mead see a penalty of 1e6.
* **The end.** The best point found is simulated with the nominal trial (the scenario itself),
  checked against the peak-thrust and peak-tilt limits and certified with its own simulated
  disturbance bounds, as ``slung tune`` does; the report's ``search`` section has the history.

Forward mode through the run carries one tangent per parameter (18 by default), see
:mod:`slung._grad`; the derivative of the batch is one ``vmap``-ed, ``jacfwd``-ed program.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .errors import ConfigError

METHODS = ("gradient", "cma-es", "nelder-mead")
OBJECTIVES = {
    "robustness": "RMS load error over t >= sim.settle_time, m (mean over the trials)",
    "rms": "RMS load error over the whole run, m (mean over the trials)",
}
#: What CMA-ES and Nelder-Mead see for a batch with a failed trial.
PENALTY = 1e6
#: The scenario fields of each Gains field (paper controller).
_FIELDS = {"kpL": "gains.load.kp", "kdL": "gains.load.kd", "kiL": "gains.load.ki",
           "kp": "gains.uav.kp", "kd": "gains.uav.kd", "ki": "gains.uav.ki",
           "rho": "gains.attitude.rho", "Kd": "gains.attitude.kd", "beta": "gains.attitude.beta",
           "gamma": "gains.attitude.gamma"}
_AXES = (("xy", (0, 1)), ("z", (2,)))


def printed_start(sc):
    """The scenario flying the gains it flies now, as a printed gain set."""
    from .control._gains import resolve

    if sc.controller.law != "paper":
        raise ConfigError(f"controller.law: gain tuning over trials supports the paper's controller (got "
                          f"{sc.controller.law!r})")
    return resolve(sc).updated(**{"gains.set": "printed"})


def sample_trials(sc, trials: int, seed: int, mass_error: float):
    """``trials`` scenarios of ``sc``'s random world (see the module's docstring)."""
    from .sweep._sampling import trial
    from .sweep._spec import load_spec

    base = sc.updated(**{"controller.load_mass": float(sc.load.mass)}).model_dump(exclude_none=True)
    random = {}
    if mass_error > 0:
        random["load.mass"] = {"dist": "uniform", "low": 1 - mass_error, "high": 1 + mass_error, "relative": True}
    spec = load_spec({"base": base, "random": random, "trials": int(trials), "seed": int(seed)})
    out = []
    for k in range(int(trials)):
        t = trial(spec, k)
        if t.scenario is None:
            raise ConfigError(f"trials: trial {k}: {t.error}")
        out.append(t.scenario)
    return out


def _groups(gains):
    """(names, index arrays per field) of the gain groups; fields all zero are left out."""
    names, idx = [], {}
    for f in gains._fields:
        g = np.asarray(getattr(gains, f), float)
        ix = np.full(g.shape, -1, int)
        for tag, cols in _AXES:
            if np.any(g[..., list(cols)] != 0):
                ix[..., list(cols)] = len(names)
                names.append(f"{f}.{tag}")
        idx[f] = ix
    return names, idx


class BatchObjective:
    """The objective F(theta) over a fixed batch of trials, forward and with its derivative.

    ``value(theta) -> (F, costs, failed)`` and ``value_and_grad(theta) -> (F, dF/dtheta, costs,
    failed)``; F is +inf when a trial failed. Both programs compile on first use."""

    def __init__(self, sc, *, trials: int = 16, seed: int = 0, objective: str = "robustness",
                 mass_error: float = 0.2):
        from .sim import build, control_period
        from ._grad import _carry0
        from ._jaxsetup import establish

        establish()  # float64 before the first jax computation
        if objective not in OBJECTIVES:
            raise ConfigError(f"objective: unknown {objective!r} (known: {', '.join(OBJECTIVES)})")
        if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
            raise ConfigError(f"trials: expected a whole number >= 1 (got {trials!r})")
        if not (math.isfinite(mass_error) and 0 <= mass_error < 1):
            raise ConfigError(f"mass_error: must be in [0, 1) (got {mass_error!r})")
        self.start = printed_start(sc)
        self.objective, self.n_trials, self.seed = objective, int(trials), int(seed)
        settle = float(self.start.sim.settle_time) if objective == "robustness" else 0.0
        steady = float(self.start.sim.settle_time)
        if steady >= self.start.sim.duration:
            raise ConfigError(f"sim.settle_time: {steady:g} s must come before the end of the "
                              f"run (sim.duration = {self.start.sim.duration:g} s)")
        self.scenarios = sample_trials(self.start, trials, seed, mass_error)
        b = build(self.scenarios[0])
        trs = [b.trial()]
        for i, s in enumerate(self.scenarios[1:], 1):
            bi = build(s)
            if bi.static != b.static or bi.n_steps != b.n_steps:
                raise ConfigError(f"trials: trial {i} differs from trial 0 in a static part")
            trs.append(bi.trial())
        self.sim_seconds_per_eval = self.n_trials * float(self.start.sim.duration)
        tr_in = jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(y) for y in x]), *trs)
        gains0 = trs[0].control.gains
        self.gains0 = gains0
        self.names, idx = _groups(gains0)
        g0_flat, unravel = ravel_pytree(gains0)
        idx_flat, _ = ravel_pytree({f: jnp.asarray(idx[f]) for f in gains0._fields})  # same field order
        idx_flat = np.asarray(idx_flat).astype(int)
        g0_flat = np.asarray(g0_flat)
        period = control_period(b)
        n_steps = b.n_steps
        self._idx = idx_flat

        def one(theta, tr):
            th = jnp.concatenate([theta, jnp.zeros(1)])  # index -1: a field left out, factor 1
            g = unravel(jnp.asarray(g0_flat) * jnp.exp(th[idx_flat]))
            tr = tr._replace(control=tr.control._replace(gains=g))

            def body(c, k):
                carry, acc, cnt, top = c
                carry, row, _, _ = period(carry, k, tr)
                e = row.state.x_L - row.x_Ld
                e2 = jnp.sum(e * e)
                w = row.t >= settle - 1e-12  # the objective's rows
                ws = row.t >= steady - 1e-12  # the steady window
                return (carry, acc + jnp.where(w, e2, 0.0), cnt + w, jnp.where(ws, jnp.maximum(top, e2), top)), None

            z = jnp.zeros(())
            (carry, acc, cnt, top), _ = jax.lax.scan(body, (_carry0(b, tr), z, z, z), jnp.arange(n_steps))
            # the steady max |e| (t >= sim.settle_time, the robustness table's metric) rides along
            return jnp.sqrt(acc / jnp.maximum(cnt, 1.0)), (carry.flags.status, jnp.sqrt(top))

        def F(theta, trs):
            v, (status, emax) = jax.vmap(one, in_axes=(None, 0))(theta, trs)
            return jnp.mean(v), (v, status, emax)

        self._F, self._tr = F, tr_in
        self._value = self._grad = None
        self.compile_time = {"value": 0.0, "grad": 0.0}
        self.theta0 = np.zeros(len(self.names))

    def _compiled(self, which):
        if which == "value" and self._value is None:
            t0 = time.perf_counter()
            self._value = jax.jit(self._F).lower(self.theta0, self._tr).compile()
            self.compile_time["value"] = time.perf_counter() - t0
        if which == "grad" and self._grad is None:
            t0 = time.perf_counter()
            self._grad = jax.jit(jax.jacfwd(self._F, has_aux=True)).lower(self.theta0, self._tr).compile()
            self.compile_time["grad"] = time.perf_counter() - t0
        return self._value if which == "value" else self._grad

    def value(self, theta):
        m, (v, status, _) = jax.block_until_ready(self._compiled("value")(jnp.asarray(theta, float), self._tr))
        failed = int(np.sum(np.asarray(status) != 0))
        return (math.inf if failed else float(m)), np.asarray(v), failed

    def trial_metrics(self, theta):
        """Per trial: (status codes, objective cost, steady max load error |e| over t >= sim.settle_time, m)."""
        _, (v, status, emax) = jax.block_until_ready(self._compiled("value")(jnp.asarray(theta, float), self._tr))
        return np.asarray(status), np.asarray(v), np.asarray(emax)

    def value_and_grad(self, theta):
        g, (v, status, _) = jax.block_until_ready(self._compiled("grad")(jnp.asarray(theta, float), self._tr))
        failed = int(np.sum(np.asarray(status) != 0))
        v = np.asarray(v)
        return (math.inf if failed else float(np.mean(v))), np.asarray(g), v, failed

    def scenario(self, theta, name=None):
        """The start with its gains scaled by exp(theta), as a printed gain set."""
        th = np.concatenate([np.asarray(theta, float), [0.0]])
        changes = {}
        for f in self.gains0._fields:
            g0 = np.asarray(getattr(self.gains0, f), float)
            ix = np.full(g0.shape, -1, int)
            for tag, cols in _AXES:
                key = f"{f}.{tag}"
                if key in self.names:
                    ix[..., list(cols)] = self.names.index(key)
            g = g0 * np.exp(th[ix])
            if g.ndim == 2 and np.allclose(g, g[0], rtol=0, atol=0):
                g = g[0]
            changes[_FIELDS[f]] = g.tolist()
        out = self.start.updated(**changes)
        return out if name is None else out.updated(name=name)


@dataclass
class History:
    """One row per iteration: wall seconds since the search began (compiles excluded), simulated
    seconds spent, the iteration's cost and the best cost so far."""

    rows: list = field(default_factory=list)

    def add(self, **row):
        self.rows.append({k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()})


def _needs(method):
    """A one-line ConfigError when the method's package (the ``tune`` extra) is missing."""
    pkg = {"gradient": "optax", "cma-es": "cma"}.get(method)
    if pkg is None:
        return
    try:
        __import__(pkg)
    except ImportError:
        raise ConfigError(f"method: {method} needs the {pkg} package (pip install 'slung[tune]')") from None


def search(problem: BatchObjective, method: str = "gradient", *, iterations: int = 20, learning_rate: float = 0.05,
           sigma0: float = 0.2, popsize: int | None = None, seed: int = 0, gain_range=(0.25, 4.0),
           budget_s: float | None = None, progress=None):
    """Minimise the problem's F over theta; ``(best theta, best F, History, info)``.

    ``iterations``: Adam steps (one derivative of the batch each, after the start's: iteration 0),
    CMA-ES generations (``popsize`` forward batches each, after the start's) or Nelder-Mead
    evaluations (one forward batch each). ``budget_s``: stop
    after the iteration that passes this many wall seconds (compiles excluded)."""
    if method not in METHODS:
        raise ConfigError(f"method: unknown {method!r} (known: {', '.join(METHODS)})")
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or iterations < 1:
        raise ConfigError(f"iterations: expected a whole number >= 1 (got {iterations!r})")
    say = progress or (lambda msg: None)
    lo, hi = math.log(gain_range[0]), math.log(gain_range[1])
    hist = History()
    best = {"f": math.inf, "theta": problem.theta0.copy()}
    clock = {"wall": 0.0, "sim": 0.0}

    def timed(fn, *a):
        t0 = time.perf_counter()
        out = fn(*a)
        clock["wall"] += time.perf_counter() - t0
        clock["sim"] += problem.sim_seconds_per_eval
        return out

    def keep(f, theta):
        if f < best["f"]:
            best.update(f=f, theta=np.array(theta, float))

    def over():
        return budget_s is not None and clock["wall"] >= budget_s

    _needs(method)
    info = {"method": method, "evaluations": 0}
    if method == "gradient":
        import optax

        problem._compiled("grad")
        opt = optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate)
        theta = problem.theta0.copy()
        state = opt.init(jnp.asarray(theta))
        last = None  # the last point that flew every trial: (theta, its optimiser state, its gradient)
        rejected = 0

        def step(theta, state, g):
            upd, state = opt.update(jnp.asarray(g), state, jnp.asarray(theta))
            return np.clip(np.asarray(optax.apply_updates(jnp.asarray(theta), upd)), lo, hi), state

        for it in range(0, iterations + 1):  # iteration 0: the start; then one per step
            f, g, _, failed = timed(problem.value_and_grad, theta)
            info["evaluations"] += 1
            if failed or not np.all(np.isfinite(g)):
                rejected += 1
                hist.add(iteration=it, wall_s=clock["wall"], sim_s=clock["sim"], cost=math.inf,
                         best=best["f"], grad_norm=None, failed=failed)
                if last is None:
                    say(f"iteration {it}: {failed} of {problem.n_trials} trials failed with the starting gains; "
                        "nothing to step from")
                    break
                # the step from the last good point again, half as long
                th_ok, st_ok, g_ok = last
                st_ok.hyperparams["learning_rate"] = st_ok.hyperparams["learning_rate"] * 0.5
                say(f"iteration {it}: {failed} of {problem.n_trials} trials failed; a half step from the last "
                    f"point (step {float(st_ok.hyperparams['learning_rate']):.3g})")
                if it == iterations or over():
                    break
                theta, state = step(th_ok, st_ok, g_ok)
                continue
            gn = float(np.linalg.norm(g))
            keep(f, theta)
            hist.add(iteration=it, wall_s=clock["wall"], sim_s=clock["sim"], cost=f, best=best["f"],
                     grad_norm=gn, failed=0)
            say(f"iteration {it}: cost {f:.6g}, gradient norm {gn:.3g}")
            if it == iterations or over():
                break
            last = (theta, state, g)
            theta, state = step(theta, state, g)
        info["rejected_steps"] = rejected
    elif method == "cma-es":
        import cma

        problem._compiled("value")
        opts = {"bounds": [lo, hi], "seed": int(seed) + 1, "verbose": -9, "maxiter": int(iterations)}
        if popsize is not None:
            opts["popsize"] = int(popsize)
        es = cma.CMAEvolutionStrategy(problem.theta0.copy(), sigma0, opts)
        info["popsize"] = int(es.popsize)
        f0, _, _ = timed(problem.value, problem.theta0)  # the start, as the gradient's first iteration sees it
        info["evaluations"] += 1
        keep(f0, problem.theta0)
        hist.add(iteration=0, wall_s=clock["wall"], sim_s=clock["sim"], cost=f0, best=best["f"], failed=0)
        for it in range(1, iterations + 1):
            xs = es.ask()
            fs = []
            for x in xs:
                f, _, failed = timed(problem.value, x)
                info["evaluations"] += 1
                keep(f, x)
                fs.append(f if math.isfinite(f) else PENALTY)
            es.tell(xs, fs)
            gen = min(fs)
            hist.add(iteration=it, wall_s=clock["wall"], sim_s=clock["sim"], cost=gen if gen < PENALTY else math.inf,
                     best=best["f"], sigma=float(es.sigma), failed=int(sum(f >= PENALTY for f in fs)))
            say(f"generation {it}: best of {len(xs)} {gen:.6g}, best so far {best['f']:.6g}, sigma {es.sigma:.3g}")
            if over():
                break
    else:
        from scipy.optimize import minimize

        problem._compiled("value")
        simplex = np.vstack([problem.theta0] + [np.eye(problem.theta0.size)[k] * 0.2
                                                 for k in range(problem.theta0.size)])
        done = [False]

        def obj(x):
            if done[0] or info["evaluations"] >= iterations:
                done[0] = True
                return PENALTY
            x = np.clip(x, lo, hi)
            f, _, failed = timed(problem.value, x)
            info["evaluations"] += 1
            keep(f, x)
            hist.add(iteration=info["evaluations"], wall_s=clock["wall"], sim_s=clock["sim"], cost=f,
                     best=best["f"], failed=failed)
            if info["evaluations"] % 10 == 0 or info["evaluations"] == 1:
                say(f"evaluation {info['evaluations']}: cost {f:.6g}, best so far {best['f']:.6g}")
            if over():
                done[0] = True
            return f if math.isfinite(f) else PENALTY

        minimize(obj, problem.theta0.copy(), method="Nelder-Mead",
                 options={"initial_simplex": simplex, "maxfev": int(iterations) + problem.theta0.size + 2,
                          "xatol": 1e-4, "fatol": 1e-9})
    info.update(wall_s=clock["wall"], sim_s=clock["sim"], compile_s=dict(problem.compile_time))
    return best["theta"], best["f"], hist, info


def tune_mc(sc, *, method: str = "gradient", trials: int = 16, seed: int = 0, objective: str = "robustness",
            iterations: int = 20, mass_error: float = 0.2, learning_rate: float = 0.05, sigma0: float = 0.2,
            popsize: int | None = None, limits=None, budget_s: float | None = None, progress=None):
    """Tune the scenario's gains for the expected cost over a batch of its random world.

    Returns a :class:`slung.certify._tune.TuneResult` (the table and tuned rows of ``slung
    tune``, certificate included) whose JSON has a ``search`` section: the method, objective,
    trials, seed, the parameter names, the start and best costs, the history and the best
    theta. See the module's docstring for the choices."""
    from .certify._certify import certify_scenario
    from .certify._errors import CertifyError
    from .certify._tune import TuneLimits, TuneResult, _sim_row
    from .sim import Runner

    limits = limits or TuneLimits()
    limits.check()
    if not (math.isfinite(learning_rate) and learning_rate > 0):
        raise ConfigError(f"learning_rate: must be a positive number (got {learning_rate!r})")
    say = progress or (lambda msg: None)
    if method not in METHODS:
        raise ConfigError(f"method: unknown {method!r} (known: {', '.join(METHODS)})")
    _needs(method)
    problem = BatchObjective(sc, trials=trials, seed=seed, objective=objective, mass_error=mass_error)
    say(f"{method}: {len(problem.names)} gain factors ({', '.join(problem.names)}), {problem.n_trials} trials, "
        f"objective {objective}")
    theta, f_best, hist, info = search(problem, method, iterations=iterations, learning_rate=learning_rate,
                                       sigma0=sigma0, popsize=popsize, seed=seed, gain_range=limits.gain_range,
                                       budget_s=budget_s, progress=say)
    f_start = hist.rows[0]["cost"] if hist.rows else None
    start = problem.start
    tuned = problem.scenario(theta).updated(
        name=f"{sc.name}-tuned",
        description=f"{sc.name} with gains tuned by `slung tune --method {method}` for the {objective} "
                    f"objective over {problem.n_trials} trials")
    runner = Runner(start)
    base = runner.run()
    if base.status != "ok":
        raise CertifyError(f"scenario: the run with its own gains diverged at t = {base.t_fail:.3f} s; "
                           "nothing to compare with")
    fixed = base.disturbance_bounds()
    row_t, _ = _sim_row(runner, start, certify_scenario, fixed)
    row_n, _ = _sim_row(runner, tuned, certify_scenario, fixed)
    notes = [f"{info['evaluations']} batch evaluations of {problem.n_trials} trials "
             f"({info['sim_s']:g} simulated seconds, {info['wall_s']:.1f} s wall, compiles apart)"]
    from .control._gains import chosen

    if chosen(sc) != "printed":
        notes.append("the starting gains are the scenario's gain set flown as a printed set (no anti-windup "
                     "clamp of the integrators), as the tuned TOML flies")
    if not np.any(theta):
        notes.append("no gains improved on the starting ones")
    if row_n["status"] != "ok":
        notes.append(f"the tuned gains' nominal run ended {row_n['status']!r}")
    else:
        if row_n["thrust"] is not None and row_n["thrust"] > limits.max_thrust:
            notes.append(f"the tuned gains break the peak-thrust limit ({row_n['thrust']:.3f} N > "
                         f"{limits.max_thrust:g} N)")
        if row_n["tilt"] is not None and row_n["tilt"] > limits.max_tilt_deg:
            notes.append(f"the tuned gains break the peak-tilt limit ({row_n['tilt']:.2f} deg > "
                         f"{limits.max_tilt_deg:g} deg)")
    if not row_n.get("verified") or row_n.get("size_own") is None:
        notes.append("the certificate of the tuned gains is not verified with their own bounds")
    searched = {"method": method, "objective": objective, "objective_meaning": OBJECTIVES[objective],
                "trials": problem.n_trials, "seed": problem.seed, "mass_error": mass_error,
                "parameters": problem.names, "cost_start": f_start,
                "cost_best": f_best if math.isfinite(f_best) else None,
                "theta_best": [float(x) for x in theta], "history": hist.rows,
                **{k: v for k, v in info.items() if k != "method"}}
    return TuneResult(tuned, {"table": row_t, "tuned": row_n}, fixed, limits, notes, search=searched)
