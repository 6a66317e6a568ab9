"""Sweeps: seeded sampling, batched groups against single runs, parts and resume, Dask, bad specs.

Every sweep here is paper-smooth cut to 0.3 s (300 control steps) so that one compiled program
serves most tests; real subprocesses, a real Dask LocalCluster and real SIGKILLs, no mocks.
"""

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import slung
from slung._config import ConfigError
from slung.sweep import load_spec, run_group, trial, wilson
from slung.sweep._execute import flatten

DUR = 0.3


def _spec(**kw):
    spec = {
        "base": "paper-smooth",
        "trials": 3,
        "seed": 7,
        "part_size": 4,
        "tile": 4,
        "set": {"sim.duration": DUR, "sim.settle_time": 0.1},
        "grid": {"load.mass": [0.2, 0.25]},
        "random": {"team.mass": {"dist": "uniform", "low": 0.9, "high": 1.1, "relative": True}},
    }
    spec.update(kw)
    return spec


def _same_table(a: pd.DataFrame, b: pd.DataFrame):
    assert list(a.columns) == list(b.columns)
    pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True), check_exact=True)


@pytest.fixture(scope="module")
def jax_cache(tmp_path_factory):
    """A persistent JAX compilation cache for the processes these tests start (subprocesses, Dask
    workers), so each compiles the shared program once per session, not once per process.
    This process is left as it is."""
    d = tmp_path_factory.mktemp("jaxcache")
    env = {"JAX_COMPILATION_CACHE_DIR": str(d), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
           "SLUNG_QUIET": "1"}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    yield env
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def _cli(*args):
    """The command line in this process (click's runner): exit code, stdout, stderr."""
    from click.testing import CliRunner

    from slung.cli import main

    return CliRunner().invoke(main, list(args), catch_exceptions=False)


# ---------------------------------------------------------------------- sampling
def test_trial_numbers_depend_on_seed_and_index_only():
    spec = load_spec(_spec())
    ks = list(range(spec.n_trials))
    forward = [trial(spec, k).params for k in ks]
    backward = [trial(spec, k).params for k in reversed(ks)][::-1]
    assert forward == backward
    # the stream of trial k is SeedSequence(seed).spawn(k + 1)[k]'s first child
    ss = np.random.SeedSequence(7).spawn(5)[4].spawn(1)[0]
    u = np.random.default_rng(ss).uniform(0.9, 1.1, 3)
    assert [trial(spec, 4).params[f"team.mass[{i}]"] for i in range(3)] == pytest.approx(0.5 * u, abs=0)
    assert trial(spec, 4).point == 1 and trial(spec, 4).params["load.mass"] == 0.25
    other = load_spec(_spec(seed=8))
    assert trial(other, 4).params != trial(spec, 4).params


@pytest.mark.parametrize("dist, a, b, mean, std", [
    ("uniform", 2.0, 5.0, 3.5, 3.0 / math.sqrt(12)),
    ("normal", 1.5, 0.3, 1.5, 0.3),
    ("lognormal", 2.0, 0.5, 2.0, 0.5),  # parameters are the variable's own mean and std
])
def test_distributions_have_the_stated_moments(dist, a, b, mean, std):
    from slung.sweep._sampling import draw
    from slung.sweep._spec import Random

    names = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("mean", "std")}[dist]
    load_spec(_spec(random={"load.mass": {"dist": dist, names[0]: a, names[1]: b}}))  # accepted
    x = np.asarray(draw(Random("k", dist, a, b), [0.0] * 200_000, np.random.default_rng(0)))
    # 5 standard errors of the mean and of the standard deviation
    assert abs(x.mean() - mean) < 5 * std / math.sqrt(x.size)
    assert abs(x.std() - std) < 5 * std / math.sqrt(x.size) * 2
    rel = np.asarray(draw(Random("k", dist, a, b, relative=True), [0.5, 2.0], np.random.default_rng(0)))
    np.testing.assert_array_equal(rel, np.array([0.5, 2.0]) * np.asarray(
        draw(Random("k", dist, a, b), [0.0, 0.0], np.random.default_rng(0))))


def test_wilson_interval_matches_scipy():
    from scipy.stats import binomtest

    for s, n in [(0, 10), (3, 10), (10, 10), (47, 120), (1, 1)]:
        p, lo, hi = wilson(s, n)
        ci = binomtest(s, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert p == s / n
        assert lo == pytest.approx(ci.low, abs=1e-12) and hi == pytest.approx(ci.high, abs=1e-12)


# ---------------------------------------------------------------------- batched groups
def test_batch_of_one_equals_simulate():
    spec = load_spec(_spec())
    scs = [trial(spec, k).scenario for k in range(4)]
    ref = slung.simulate(scs[1], keep_rows=False)  # a sweep keeps no rows, so no row-derived metrics
    want = {"status": ref.status, "t_fail": ref.t_fail, **flatten(ref.metrics)}
    assert run_group([scs[1]], tile=1)[0] == want  # exact: the unbatched program on the same inputs
    # in a 4-lane vmap-ed program XLA rounds differently: within 1e-11 relative. Measured ~1e-14 on
    # most metrics; on an AMD EPYC host torque.steady.max differs by 1.5e-12 relative, since the
    # steady torque is a small difference of attitude terms about a hundred times larger.
    got = run_group(scs, tile=4)[1]
    assert got["status"] == "ok" and got.keys() == want.keys()
    for k, v in want.items():
        if isinstance(v, float):
            assert got[k] == pytest.approx(v, rel=1e-11, abs=1e-15), k  # abs: roundoff-level metrics (m, N s)
        else:
            assert got[k] == v, k


def test_run_batch_with_the_callers_builds_gives_the_same_results():
    """A sweep hands run_batch the builds it made to group the trials; the results are the same
    bits, a wrong number of builds is refused, and the runner remembers the width it compiled."""
    from slung.sweep._execute import _runner, program_key

    spec = load_spec(_spec())
    scs = [trial(spec, k).scenario for k in range(4)]
    runner = _runner(program_key(scs[0]), scs[0])
    plain = runner.run_batch(scs)
    given = runner.run_batch(scs, built=[slung.build(sc) for sc in scs])
    text = lambda rs: [json.dumps(flatten(r.metrics), sort_keys=True) for r in rs]  # noqa: E731 (NaN-safe)
    assert text(given) == text(plain) and len(set(text(plain))) == 4  # four different trials
    assert runner.batch_compiled(4) and not runner.batch_compiled(4, keep_rows=True)
    assert not runner.batch_compiled(5)
    with pytest.raises(ValueError, match="built: one per scenario"):
        runner.run_batch(scs, built=[slung.build(sc) for sc in scs[:3]])


def test_a_shared_reference_moves_results_by_rounding_only_and_is_refused_when_they_differ():
    """Tiles whose trials follow one reference compute it once a step (the program takes it
    unbatched): every metric as without (to rounding); a sweep shares it exactly when no
    ``reference.*`` key varies, and a batch whose references differ is refused."""
    from slung.sweep._execute import _runner, program_key, run_parts, varies_reference

    spec = load_spec(_spec())
    scs = [trial(spec, k).scenario for k in range(4)]
    runner = _runner(program_key(scs[0]), scs[0])
    plain, shared = runner.run_batch(scs), runner.run_batch(scs, shared_reference=True)
    assert runner.batch_compiled(4, shared_reference=True)
    for a, b in zip(plain, shared):
        assert b.status == a.status == "ok"
        fa, fb = flatten(a.metrics), flatten(b.metrics)
        assert fa.keys() == fb.keys()
        for k, v in fa.items():
            if isinstance(v, float) and math.isfinite(v):
                assert fb[k] == pytest.approx(v, rel=1e-12, abs=1e-15), k
    other = scs[1].model_copy(update={"reference": scs[1].reference.model_copy(update={"radius": 1.5})})
    with pytest.raises(ValueError, match="references differ"):
        runner.run_batch([scs[0], other, scs[2], scs[3]], shared_reference=True)

    assert not varies_reference(spec)
    assert varies_reference(load_spec(_spec(grid={"reference.radius": [1.0, 1.5]})))
    assert varies_reference(load_spec(_spec(random={"reference.period": {"dist": "uniform", "low": 4.0,
                                                                         "high": 6.0}})))
    # a sweep's part runs the shared program, and each trial equals its own lane run that way
    (_, table, _), = run_parts(spec, [0])
    alone = run_group([scs[2]], ks=[2], tile=4, shared_reference=True)[0]
    assert alone["load_error.all.max"] == table.iloc[2]["load_error.all.max"]


def test_a_diverging_trial_does_not_disturb_its_batch():
    # K_d dt / J_xx = 60 * 1e-3 / 0.0232 = 2.6 > 2: the discrete attitude loop is unstable
    spec = load_spec(_spec(grid={"gains.attitude.kd": [[16.0] * 3, [60.0] * 3]}, random={}, trials=1))
    good, bad = trial(spec, 0).scenario, trial(spec, 1).scenario
    together = run_group([good, bad, good], tile=4)
    assert together[1]["status"] == "diverged" and 0 < together[1]["t_fail"] <= DUR
    for lane in (0, 2):  # the same lane of the same program, without the diverging neighbour
        assert together[lane] == run_group([good], ks=[lane], tile=4)[0]
    assert all(v is None or not (isinstance(v, float) and math.isnan(v)) for v in together[1].values())


def test_programs_split_on_static_choices_and_are_shared_across_data():
    from slung.scenarios import get
    from slung.sweep import program_groups, program_key

    # wind off (zero mean) against on; the load mass and the attitude gains are data
    spec = load_spec(_spec(grid={"wind.mean": [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [5.0, 0.0, 0.0]]}, trials=2,
                           random={"load.mass": {"dist": "uniform", "low": 0.8, "high": 1.2, "relative": True},
                                   "gains.attitude.kd": {"dist": "uniform", "low": 0.9, "high": 1.1,
                                                         "relative": True}}))
    scs = [trial(spec, k).scenario for k in range(spec.n_trials)]
    assert len({sc.load.mass for sc in scs}) == 6 and scs[2].wind.mean != scs[4].wind.mean
    assert program_groups(scs) == [[0, 1], [2, 3, 4, 5]]
    keys = [program_key(sc) for sc in scs]
    assert keys[0] == keys[1] and len(set(keys[2:])) == 1 and keys[0] != keys[2]
    # a static choice (the allocation) and a shape (the team size) split too
    other = scs[2].model_copy(update={"allocation": scs[2].allocation.model_copy(update={"method": "min-norm"})})
    assert program_groups([scs[2], other, scs[3]]) == [[0, 2], [1]]
    assert len({program_key(get("ring", n=n)) for n in (4, 4, 5)}) == 2
    # a string the program does not depend on (the name, the description) splits nothing
    named = scs[2].model_copy(update={"name": "another", "description": "the same program"})
    assert program_key(named) == keys[2] and program_groups([scs[2], named]) == [[0, 1]]

    # a real sweep: the two programs' trials in one table, the wind acting (through rotor drag) on the windy ones
    windy_spec = _spec(grid={"wind.mean": [[0.0, 0.0, 0.0], [4.0, 0.0, 0.0]]}, trials=2, tile=1, part_size=4,
                       set={"sim.duration": DUR, "sim.settle_time": 0.1, "aero.uav_drag": [0.223, 0.223, 0.436]},
                       random={"load.mass": {"dist": "uniform", "low": 0.8, "high": 1.2, "relative": True}})
    df = slung.sweep(windy_spec)
    assert list(df["trial"]) == [0, 1, 2, 3] and list(df["point"]) == [0, 0, 1, 1]
    assert set(df["status"]) == {"ok"}
    assert list(df["wind.mean[0]"]) == [0.0, 0.0, 4.0, 4.0]
    assert df["load.mass"].nunique() == 4
    # the windy trial run alone gives its row
    windy = run_group([trial(load_spec(windy_spec), 3).scenario], tile=1)[0]
    assert windy["load_error.all.max"] == df["load_error.all.max"].iloc[3]
    calm, gusty = df["load_error.all.max"].iloc[:2], df["load_error.all.max"].iloc[2:]
    assert gusty.min() > calm.max()  # 4 m/s of wind pushes the load further off than none


@pytest.mark.slow
def test_tables_identical_across_batch_sizes_and_dask(jax_cache):
    spec = _spec()
    b1 = slung.sweep(spec, batch=1)
    b7 = slung.sweep(spec, batch=7)
    assert len(b1) == 6 and list(b1["trial"]) == list(range(6))
    assert set(b1["status"]) == {"ok"}
    _same_table(b1, b7)
    dask = slung.sweep(spec, workers=2)
    _same_table(b1, dask)


@pytest.mark.slow
def test_workers_mirror_a_process_whose_jax_started_before_slung(tmp_path, jax_cache):
    """A process that ran jax before slung runs without slung's XLA loop option; its sweep's Dask
    workers compile the same way, so their table equals the local one bit for bit."""
    script = tmp_path / "first_jax.py"
    script.write_text(f"""
import jax
import pandas as pd


def main():
    jax.config.update("jax_enable_x64", True)
    jax.numpy.zeros(1).block_until_ready()  # the user's own jax code, before slung
    import slung
    from slung import _jaxsetup
    spec = {_spec()!r}
    local = slung.sweep(spec, batch=1)
    assert not _jaxsetup.loop_option_in_effect()
    dask = slung.sweep(spec, workers=2)
    assert list(local.columns) == list(dask.columns)
    pd.testing.assert_frame_equal(local.reset_index(drop=True), dask.reset_index(drop=True), check_exact=True)
    print("same", len(local))


if __name__ == "__main__":  # the workers are spawned processes that import this file
    main()
""")
    env = {**os.environ, "XLA_FLAGS": ""}  # not this process's flags, which carry the option
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().endswith("same 6"), r.stdout


@pytest.mark.slow
def test_two_programs_in_one_part_give_the_same_results_with_threads_or_without():
    """A part whose trials alternate between two programs (wind off and on, the grid's inner axis)
    gives the same table with a pool of threads or without, and each trial equals its own run in
    its lane alone (the tile's other lanes change nothing)."""
    from slung.sweep._execute import run_parts

    spec = load_spec(_spec(grid={"load.mass": [0.2, 0.25], "wind.mean": [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]},
                           trials=3, part_size=12, set={"sim.duration": 0.1, "sim.settle_time": 0.05,
                                                        "aero.uav_drag": [0.223, 0.223, 0.436]}))
    (_, pooled, _), = run_parts(spec, [0], threads=3)
    (_, serial, _), = run_parts(spec, [0], threads=1)
    _same_table(pooled, serial)
    assert list(pooled["trial"]) == list(range(12)) and set(pooled["status"]) == {"ok"}
    for k in (2, 5, 10):
        alone = run_group([trial(spec, k).scenario], ks=[k], tile=4, shared_reference=True)[0]  # as the sweep
        row = pooled.iloc[k]
        assert alone["load_error.all.max"] == row["load_error.all.max"]


@pytest.mark.slow
def test_sweep_directory_parts_summary_and_figures(tmp_path):
    out = tmp_path / "sw"
    spec = _spec(keep={"trajectories": "all", "every": 50}, certify=True)
    df = slung.sweep(spec, out)
    parts = sorted(p.name for p in (out / "trials").iterdir())
    assert parts == ["part-00000.parquet", "part-00001.parquet"]  # 6 trials, 4 per part
    summ = json.loads((out / "summary.json").read_text())
    assert summ["trials"] == 6 and summ["success"]["n"] == 6
    assert [r["n"] for r in summ["axes"]["load.mass"]] == [3, 3]
    assert {p.name for p in (out / "figures").iterdir()} >= {"success_vs_load.mass.png", "error_cdf.png",
                                                             "certified_vs_simulated.png"}
    traj = pd.read_parquet(out / "trajectories" / "trial-0000002.parquet")
    assert len(traj) == 6 and traj["t"].iloc[1] == pytest.approx(0.05)  # 300 steps, every 50th
    # the certified bound holds for the run it was certified from
    ok = df["cert.status"] == "optimal"
    assert ok.all()
    assert (df["load_error.steady.max"] <= df["cert.load_bound"]).all()


# ---------------------------------------------------------------------- faults
@pytest.mark.slow
def test_sigkill_then_resume_gives_the_uninterrupted_table(tmp_path, jax_cache):
    spec = _spec(trials=12, part_size=2, set={"sim.duration": 1.0, "sim.settle_time": 0.5})
    path = tmp_path / "spec.toml"
    import tomli_w

    path.write_text(tomli_w.dumps(spec))
    out = tmp_path / "sw"
    proc = subprocess.Popen([sys.executable, "-m", "slung.cli", "sweep", str(path), "--out", str(out), "--quiet",
                             "--batch", "3"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if out.is_dir() and any((out / "trials").glob("part-*.parquet")):
            break
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read()
    done = sorted((out / "trials").glob("part-*.parquet"))
    assert 1 <= len(done) < 12, "the sweep finished before it could be killed"
    assert not (out / "summary.json").exists()
    r = subprocess.run([sys.executable, "-m", "slung.cli", "sweep", str(path), "--out", str(out), "--resume",
                        "--batch", "5", "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (out / "trials").iterdir()) == [f"part-{p:05d}.parquet" for p in range(12)]
    resumed = slung.sweep(spec, out, resume=True)  # everything on disk: nothing runs, the table is read
    _same_table(resumed, slung.sweep(spec))


@pytest.mark.slow
def test_killed_dask_worker_is_replaced_and_no_trial_repeats(tmp_path, jax_cache):
    from dask.distributed import LocalCluster

    spec = _spec(trials=10, part_size=2)
    out = tmp_path / "sw"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        pids = [w.process.pid for w in cluster.workers.values()]
        box = {}
        th = threading.Thread(target=lambda: box.setdefault("df", slung.sweep(
            spec, out, scheduler=cluster.scheduler_address)))
        th.start()
        deadline = time.time() + 120
        while time.time() < deadline and not any(out.glob("trials/part-*.parquet")):
            time.sleep(0.01)
        n_before = len(list(out.glob("trials/part-*.parquet")))
        os.kill(pids[0], signal.SIGKILL)
        th.join(timeout=240)
        assert not th.is_alive()
    assert n_before < 10
    df = box["df"]
    assert sorted(df["trial"]) == list(range(20))
    _same_table(df, slung.sweep(spec))


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize("change, message", [
    ({"grid": {"load.masss": [1.0]}}, "grid.load.masss: unknown key"),
    ({"grid": {"load.mass": []}}, "grid.load.mass: is an empty list"),
    ({"grid": {}}, "grid: is empty"),
    ({"grid": {"load.mass": [0.2, -1.0]}}, "grid.load.mass[1]: load.mass: must be a positive"),
    ({"random": {"load.mass": {"dist": "uniform", "low": 2.0, "high": 1.0}}}, "random.load.mass.high: must be"),
    ({"random": {"load.mass": {"dist": "normal", "mean": 1.0, "std": -1.0}}}, "random.load.mass.std: must be >= 0"),
    ({"random": {"load.mass": {"dist": "cauchy", "low": 1.0}}}, "random.load.mass.dist: must be one of"),
    ({"random": {"load.mass": {"dist": "normal", "mean": 1.0}}}, "random.load.mass.std: missing"),
    ({"random": {"allocation.method": {"dist": "normal", "mean": 1.0, "std": 1.0}}},
     "random.allocation.method: only numeric keys"),
    ({"random": {"team": {"dist": "normal", "mean": 1.0, "std": 1.0}}}, "random.team: is a whole section"),
    ({"trials": 0}, "trials: must be an integer >= 1"),
    ({"sede": 1}, "sede: unknown key"),
    ({"base": "no-such-scenario"}, "base: 'no-such-scenario' is neither"),
    ({"keep": {"trajectories": "some"}}, "keep.trajectories: must be one of"),
    ({"certify": True, "set": {"sim.duration": DUR, "sim.log_signals": False}},
     "certify: needs the controller's signals"),
    ({"certify": True, "grid": {"sim.log_signals": [True, False]}}, "certify: needs the controller's signals"),
])
def test_bad_specs_name_the_field(change, message):
    with pytest.raises(ConfigError) as err:
        load_spec(_spec(**change))
    assert str(err.value).startswith(message), str(err.value)
    assert "\n" not in str(err.value)


def test_cli_bad_spec_is_one_line_and_writes_nothing(tmp_path):
    import tomli_w

    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(_spec(grid={"load.mass": []})))
    r = subprocess.run([sys.executable, "-m", "slung.cli", "sweep", str(path), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert r.stderr.strip() == "error: grid.load.mass: is an empty list"
    assert not (tmp_path / "o").exists()


def test_output_directory_rules(tmp_path):
    spec = _spec(trials=1, grid={"load.mass": [0.2]}, random={})
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    for force in (False, True):
        with pytest.raises(ConfigError, match="is not a sweep directory"):
            slung.sweep(spec, other, force=force)
    assert (other / "keep.txt").read_text() == "mine" and len(list(other.iterdir())) == 1
    out = tmp_path / "sw"
    slung.sweep(spec, out)
    with pytest.raises(ConfigError, match="holds a sweep already"):
        slung.sweep(spec, out)
    with pytest.raises(ConfigError, match="another spec"):
        slung.sweep(_spec(trials=2, grid={"load.mass": [0.2]}, random={}), out, resume=True)
    assert len(slung.sweep(spec, out, force=True)) == 1


def test_cli_example_spec_parses_and_dask_flags_say_what_they_need(tmp_path):
    r = _cli("sweep", "--example")
    assert r.exit_code == 0
    import tomllib

    data = tomllib.loads(r.stdout)
    assert {"base", "trials", "seed", "grid", "random"} <= set(data)
    spec = load_spec(data)
    assert spec.n_trials == 48
    r = _cli("sweep", "x.toml", "--workers", "0")
    assert r.exit_code == 2 and r.stderr.strip() == "error: --workers: must be an integer >= 1 (got 0)"


def test_without_dask_the_dask_flags_say_so_in_one_line(tmp_path):
    # a fresh interpreter in which the distributed package cannot be imported
    code = ("import sys; sys.modules['distributed'] = None\n"
            "from slung.cli import main\n"
            "main(['sweep', sys.argv[1], '--workers', '2'])")
    spec = tmp_path / "tiny.toml"
    spec.write_text('base = "paper-smooth"\n')
    r = subprocess.run([sys.executable, "-c", code, str(spec)], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, SLUNG_QUIET="1"))
    assert r.returncode == 2
    assert r.stderr.strip() == 'error: --workers: needs Dask, which is not installed (pip install "slung[sweep]")'


def test_trials_built_from_one_shared_base_dump_equal_the_plain_ones_and_leave_it_unchanged():
    """run_parts builds every trial from one dump of the base (updated_dump copies only the tables
    on a changed path): the scenarios equal Scenario.updated's, and the dump is not modified."""
    import copy

    spec = load_spec(_spec(grid={"load.mass": [0.2, 0.25], "gains.load.kp": [[1.0, 1.0, 2.0], [2.0, 2.0, 3.0]]},
                           random={"team.mass": {"dist": "uniform", "low": 0.9, "high": 1.1, "relative": True},
                                   "gains.uav.kd": {"dist": "normal", "mean": 1.0, "std": 0.1,
                                                    "relative": True}}))
    base = spec.base.model_dump(exclude_none=True)
    before = copy.deepcopy(base)
    points = spec.points
    for k in range(spec.n_trials):
        a, b = trial(spec, k, points, base), trial(spec, k)
        assert a.params == b.params and a.scenario == b.scenario and a.scenario is not None
    assert base == before
    with pytest.raises(ConfigError, match="^load.mass.x: load.mass is a value"):
        slung._config.updated_dump(base, {"load.mass.x": 1.0})
    assert base == before
