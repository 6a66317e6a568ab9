"""The speed settings: XLA flags that respect the user's, the persistent compilation cache
(location, opt-outs, a corrupt entry), lean imports, Parquet without pandas, and the
flagged program against the default one.

The processes these tests start use a cache directory of their own under ``tmp_path``, never
the user's.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

import slung
from slung import ConfigError, _jaxsetup
from slung.sim import Runner

OPT = "xla_cpu_small_while_loop_byte_threshold"


def _env(tmp_path, **extra):
    env = {k: v for k, v in os.environ.items()
           if k not in ("SLUNG_NO_CACHE", "JAX_COMPILATION_CACHE_DIR", "XLA_FLAGS", "SLUNG_XLA_DEFAULTS")}
    env.update(XDG_CACHE_HOME=str(tmp_path / "xdg"), **extra)
    return env


def _py(code, env):
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return p


# ------------------------------------------------------------------------------ XLA flags

def test_xla_option_added_only_where_the_user_has_not_set_it():
    assert _jaxsetup.xla_flags_with_defaults("", 7) == f"--xla_backend_extra_options={OPT}=7"
    # other flags are kept as they are, and the option goes after them
    assert _jaxsetup.xla_flags_with_defaults("--xla_force_host_platform_device_count=4", 7) == (
        f"--xla_force_host_platform_device_count=4 --xla_backend_extra_options={OPT}=7")
    # the user's own backend options are extended, not replaced (a second copy would win)
    merged = _jaxsetup.xla_flags_with_defaults("--xla_backend_extra_options=foo=1 --xla_dump_to=/tmp/d", 7)
    assert merged == f"--xla_backend_extra_options=foo=1,{OPT}=7 --xla_dump_to=/tmp/d"
    # the user's own value wins, untouched
    mine = f"--xla_backend_extra_options={OPT}=5"
    assert _jaxsetup.xla_flags_with_defaults(mine, 7) == mine


def test_import_leaves_the_process_alone(tmp_path):
    """``import slung`` sets no jax option, edits no XLA_FLAGS and starts no jax backend."""
    code = ("import os, slung, slung._jaxsetup as j, jax; "
            "print(repr(os.environ.get('XLA_FLAGS')), jax.config.jax_enable_x64, j._backend_started(), "
            "jax.config.jax_compilation_cache_dir)")
    assert _py(code, _env(tmp_path)).stdout.split() == ["None", "False", "False", "None"]


def test_a_users_float32_jax_gets_one_clear_error_and_keeps_its_setting(tmp_path):
    code = ("import jax, jax.numpy as jnp, slung; x = jnp.ones(2)\n"
            "try:\n    slung.build(slung.scenarios.get('paper-smooth'))\n"
            "except slung.PrecisionError as e:\n    print(str(e).split(':')[0], jax.config.jax_enable_x64)")
    assert _py(code, _env(tmp_path)).stdout.split() == ["jax_enable_x64", "False"]


def test_an_entry_point_sets_the_option_in_a_fresh_process_and_keeps_a_users_value(tmp_path):
    code = ("import os, slung, slung._jaxsetup as j, jax; slung.build(slung.scenarios.get('paper-smooth')); "
            "jax.devices(); print(os.environ.get('XLA_FLAGS', '')); print(j.applied['xla_option']); "
            "print(jax.config.jax_enable_x64)")
    out = _py(code, _env(tmp_path)).stdout.split("\n")
    assert out[2] == "True"
    assert out[0] == f"--xla_backend_extra_options={OPT}={_jaxsetup.SMALL_WHILE_LOOP_BYTES}"
    assert out[1] == str(_jaxsetup.SMALL_WHILE_LOOP_BYTES)
    mine = f"--xla_backend_extra_options={OPT}=5"
    out = _py(code, _env(tmp_path, XLA_FLAGS=mine)).stdout.split("\n")
    assert out[:2] == [mine, "None"]
    out = _py(code, _env(tmp_path, SLUNG_XLA_DEFAULTS="0")).stdout.split("\n")
    assert out[:2] == ["", "None"]


# ------------------------------------------------------------------------------ cache location

def test_cache_directory_follows_xdg_and_defaults_to_home(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert _jaxsetup.cache_dir() == tmp_path / "slung" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert _jaxsetup.cache_dir() == Path.home() / ".cache" / "slung" / "jax"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/path")  # not absolute: ignored, as the spec says
    assert _jaxsetup.cache_dir() == Path.home() / ".cache" / "slung" / "jax"


def test_this_test_session_does_not_use_the_users_cache():
    """The session has a compilation cache (the tests exercise it, as users get it), and it is the
    session's own directory, never the user's."""
    d = jax.config.jax_compilation_cache_dir
    assert d is not None and jax.config.jax_enable_compilation_cache
    assert Path(d).resolve().is_relative_to(Path(os.environ["SLUNG_TEST_CACHE_HOME"]).resolve())
    assert not str(d).startswith(str(Path.home() / ".cache"))


def test_slung_no_cache_turns_the_cache_off(tmp_path):
    code = ("import slung, jax; slung._jaxsetup.establish(); "
            "print(jax.config.jax_enable_compilation_cache, jax.config.jax_compilation_cache_dir)")
    assert _py(code, _env(tmp_path, SLUNG_NO_CACHE="1")).stdout.split() == ["False", "None"]
    on = _py(code, _env(tmp_path)).stdout.split()
    assert on == ["True", str(tmp_path / "xdg" / "slung" / "jax")]


# ------------------------------------------------------------------------------ the cache across runs

def _cli_run(tmp_path, out, *extra, env):
    p = subprocess.run([sys.executable, "-m", "slung.cli", "run", "paper-smooth", "--duration", "0.05",
                        "--no-plots", "--out", str(out), *extra], env=env, capture_output=True, text=True,
                       timeout=600, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads((out / "metrics.json").read_text()), p.stderr


def test_no_cache_flag_second_run_and_a_corrupt_entry(tmp_path):
    """--no-cache keeps nothing; a plain run keeps its program; after the program file is
    overwritten with garbage, the next run still succeeds with the same metrics, says so on one
    line and keeps the program again, so the run after it reads it without complaint."""
    env = _env(tmp_path)
    programs = tmp_path / "xdg" / "slung" / "programs"
    m0, _ = _cli_run(tmp_path, tmp_path / "r0", "--no-cache", env=env)
    assert not programs.exists() or not list(programs.glob("*.program"))
    m1, _ = _cli_run(tmp_path, tmp_path / "r1", env=env)
    (f,) = programs.glob("*.program")
    f.write_bytes(b"\x00not a compiled program" * 10)
    m2, err = _cli_run(tmp_path, tmp_path / "r2", env=env)
    assert "Traceback" not in err and "compiled program in the cache could not be read" in err
    assert f.stat().st_size > 10000  # kept again
    m3, err3 = _cli_run(tmp_path, tmp_path / "r3", env=env)
    assert "could not be read" not in err3
    for m in (m1, m2, m3):
        for k in ("load_error", "tension", "thrust", "status"):
            assert m[k] == m0[k], k


_PLUGIN_RUN = """
import slung
def split(F, team):  # a user's allocation: its program is left to jax's cache
    return slung.allocation.min_norm(F, team)
r = slung.simulate(slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.05}), allocation=split)
print(r.status, repr(r.metrics["load_error"]))
"""


def test_a_corrupt_jax_cache_entry_is_removed_and_written_again(tmp_path):
    """A program slung does not keep itself (a user's allocation) goes through jax's cache: an
    entry overwritten with garbage costs one compile, a one-line warning and the entry's removal;
    the next run writes it again and reads it without complaint, with the same result."""
    env = _env(tmp_path)
    cache = tmp_path / "xdg" / "slung" / "jax"

    def run():
        p = subprocess.run([sys.executable, "-W", "always", "-c", _PLUGIN_RUN], env=env, capture_output=True,
                           text=True, timeout=600)
        assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr[-3000:]
        return p.stdout.strip().splitlines()[-1], p.stderr

    out1, _ = run()
    assert out1.startswith("ok") and len(list(cache.glob("jit_run_chunk-*-cache"))) == 1
    assert not list((tmp_path / "xdg" / "slung" / "programs").glob("*.program"))
    for p in cache.glob("*-cache"):
        p.write_bytes(b"\x00not a compiled program" * 10)
    out2, err2 = run()
    assert out2 == out1 and "could not be read; compiled afresh" in err2
    assert not list(cache.glob("jit_run_chunk-*-cache"))  # removed, to be written again
    out3, err3 = run()
    out4, err4 = run()
    assert out3 == out4 == out1 and "could not be read" not in err3 + err4
    assert len(list(cache.glob("jit_run_chunk-*-cache"))) == 1


# ------------------------------------------------------------------------------ imports and files

def test_cli_import_pulls_in_no_certify_scipy_pandas_or_matplotlib(tmp_path):
    code = ("import sys, slung.cli; print(sorted(m for m in ('slung.certify', 'scipy', 'pandas', 'matplotlib', "
            "'pyarrow') if m in sys.modules))")
    assert _py(code, _env(tmp_path)).stdout.strip() == "[]"


def test_streamed_parquet_without_pandas(tmp_path):
    """simulate(out=...) writes the Parquet file without importing pandas, and the file holds
    the result's columns exactly."""
    code = f"""
import sys, numpy as np, slung, pyarrow.parquet as pq
sc = slung.scenarios.get('paper-smooth').updated(**{{'sim.duration': 0.02}})
r = slung.simulate(sc, out={str(tmp_path / 'o')!r}, keep_rows=True)
assert 'pandas' not in sys.modules, 'pandas imported'
t = pq.read_table({str(tmp_path / 'o' / 'trajectory.parquet')!r})
cols = r.columns()
assert t.column_names == list(cols)
for k, v in cols.items():
    assert np.array_equal(t.column(k).to_numpy(), np.asarray(v, float)), k
print('ok', t.num_rows)
"""
    assert _py(code, _env(tmp_path, SLUNG_NO_CACHE="1")).stdout.split() == ["ok", "20"]


# ------------------------------------------------------------------------------ the XLA option

@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-smooth", "paper"])
def test_flagged_program_matches_the_default_to_round_off(tmp_path, name):
    """The small-while-loop option changes only rounding: 0.2 s of rows from a process with the
    option equal those of one without it to 1e-9 relative (paper is chaotic, so only a short
    span is compared). The taut impulses of paper's located events are the exception: a
    rounding-level change of the state moves the bisected event instant, and with it the
    impulse, by up to about 2e-11 N s (3e-7 of a 7e-5 N s impulse); they are held to 1e-9 N s."""
    code = f"""
import numpy as np, slung
sc = slung.scenarios.get({name!r}).updated(**{{'sim.duration': 0.2}})
r = slung.simulate(sc)
np.savez({str(tmp_path)!r} + '/' + __import__('os').environ['TAG'] + '.npz', **r.columns())
import slung._jaxsetup as j; print(j.applied['xla_option'])
"""
    on = _py(code, _env(tmp_path, SLUNG_NO_CACHE="1", TAG="on")).stdout.strip()
    off = _py(code, _env(tmp_path, SLUNG_NO_CACHE="1", TAG="off", SLUNG_XLA_DEFAULTS="0")).stdout.strip()
    assert on == str(_jaxsetup.SMALL_WHILE_LOOP_BYTES) and off == "None"
    a, b = np.load(tmp_path / "on.npz"), np.load(tmp_path / "off.npz")
    for k in a.files:
        atol = 1e-9 if k.endswith("_impulse") else 1e-12
        np.testing.assert_allclose(a[k], b[k], rtol=1e-9, atol=atol, err_msg=k)


# ------------------------------------------------------------------------------ compile options

YNN = "xla_cpu_experimental_ynn_fusion_type"


def _big_reduction():
    f = jax.jit(lambda a: jnp.sum(a * 2.0, axis=0) + jnp.sum(a * a, axis=-1).sum())
    return f, jnp.linspace(0.0, 1.0, 9000).reshape(3000, 3)


def test_compile_options_follow_the_defaults_switch_and_the_users_flags(monkeypatch):
    monkeypatch.setenv("SLUNG_XLA_DEFAULTS", "1")
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    assert _jaxsetup.compiler_options() == _jaxsetup.COMPILER_OPTIONS == {YNN: ""}
    monkeypatch.setenv("XLA_FLAGS", f"--{YNN}=reduce")  # the user's own choice wins
    assert _jaxsetup.compiler_options() == {}
    monkeypatch.delenv("XLA_FLAGS")
    monkeypatch.setenv("SLUNG_XLA_DEFAULTS", "0")
    assert _jaxsetup.compiler_options() == {}


def test_large_reductions_stay_in_xlas_own_loops(monkeypatch):
    """Without the option this XLA hands a (3000, 3) reduction to a YNNPACK library call (the
    precondition, skipped by an XLA that does not); :func:`compile_lowered` keeps it in XLA's own
    loops, with the same value to 1e-13 relative."""
    f, x = _big_reduction()
    plain = f.lower(x).compile()
    if "__ynn_fusion" not in plain.as_text():
        pytest.skip("not on this host: this XLA makes no YNNPACK fusions")
    monkeypatch.setenv("SLUNG_XLA_DEFAULTS", "1")
    monkeypatch.setitem(_jaxsetup.applied, "compiler_options", None)
    prog = _jaxsetup.compile_lowered(f.lower(x))
    assert "__ynn_fusion" not in prog.as_text()
    assert _jaxsetup.applied["compiler_options"] == {YNN: ""}
    np.testing.assert_allclose(prog(x), plain(x), rtol=1e-13)


def test_an_option_this_xla_does_not_know_is_dropped_not_fatal(monkeypatch):
    monkeypatch.setenv("SLUNG_XLA_DEFAULTS", "1")
    monkeypatch.setattr(_jaxsetup, "COMPILER_OPTIONS", {"xla_cpu_no_such_option_for_slung": "1", YNN: ""})
    monkeypatch.setattr(_jaxsetup, "_unknown_options", set())
    monkeypatch.setitem(_jaxsetup.applied, "compiler_options", None)
    f, x = _big_reduction()
    prog = _jaxsetup.compile_lowered(f.lower(x))  # the real XLA refuses the unknown option
    np.testing.assert_allclose(prog(x), f(x), rtol=1e-13)
    assert _jaxsetup.applied["compiler_options"] == {YNN: ""}
    assert _jaxsetup._unknown_options == {"xla_cpu_no_such_option_for_slung"}
    assert _jaxsetup.compiler_options() == {YNN: ""}  # and is not tried again


@pytest.mark.slow
def test_a_large_team_with_the_compile_options_matches_one_without(monkeypatch):
    """A ring of 1000 agents, where this XLA would hand reductions to YNNPACK: 0.03 s of rows with
    slung's compile options equal those without them to 1e-9 of each column's largest magnitude
    (only the summation order of the reductions differs, and its rounding reaches a small entry
    through the large ones of its column: measured 2.2e-12 N m on a 1.1e-3 N m torque whose column
    holds 9.2 N m). Each setting is its own program."""
    sc = slung.scenarios.get("ring", 1000).updated(**{"sim.duration": 0.03})
    cols, ynn = {}, {}
    for on in ("1", "0"):
        monkeypatch.setenv("SLUNG_XLA_DEFAULTS", on)
        runner = Runner(sc)
        r = runner.run()
        assert r.status == "ok"
        cols[on], ynn[on] = r.columns(), runner.compiled.as_text().count("__ynn_fusion")
    assert ynn["1"] == 0
    if ynn["0"] == 0:
        pytest.skip("not on this host: this XLA makes no YNNPACK fusions")
    assert cols["1"].keys() == cols["0"].keys()
    for k in cols["1"]:
        scale = float(np.max(np.abs(cols["0"][k]), initial=0.0))
        np.testing.assert_allclose(cols["1"][k], cols["0"][k], rtol=0, atol=1e-9 * max(scale, 1e-3), err_msg=k)


# ------------------------------------------------------------------------------ one trace per program

def test_runner_traces_the_step_once_and_a_second_runner_not_at_all(monkeypatch):
    """The row layout is read off the trace that compiles the program: a Runner traces the
    step once, and another Runner of the same program (new data) does not trace it."""
    import slung.sim._program as P
    import slung.sim._step as S

    calls = []
    real = S.control_period

    def counting(b, on_row=None, lanes=False):
        one = real(b, on_row, lanes)

        def wrapped(*a):
            calls.append(1)
            return one(*a)

        return wrapped

    monkeypatch.setattr(S, "control_period", counting)
    monkeypatch.setattr(P._program_cache, "path_for", lambda *a: None)  # trace, whatever is on disk
    # nor in this process: short runs share one program, which an earlier test may have compiled
    monkeypatch.setattr(P, "_PROGRAMS", type(P._PROGRAMS)())
    monkeypatch.setattr(P, "_LAYOUTS", {})
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.013, "load.mass": 0.3123})
    r = slung.Runner(sc)
    assert len(calls) == 1
    res = r.run()
    assert res.log.t.shape == (13,) and res.status == "ok"
    slung.Runner(sc.updated(**{"load.mass": 0.35}))
    assert len(calls) == 1


def test_one_piece_run_hands_back_rows_without_a_copy_and_equal_to_two_pieces():
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.05})
    one, two = slung.simulate(sc), slung.simulate(sc, chunks=2)
    for a, b in zip(jax.tree_util.tree_leaves(one.log), jax.tree_util.tree_leaves(two.log)):
        assert np.array_equal(a, b)
    assert not one.log.state.x_L.flags.writeable  # a view of the program's own output
    timing = ("wall_time", "compile_time", "real_time_factor", "steps_per_s")
    assert {k: v for k, v in one.metrics.items() if k not in timing} == \
        {k: v for k, v in two.metrics.items() if k not in timing}


def _same_run(a, b):
    for x, y in zip(jax.tree_util.tree_leaves(a.log), jax.tree_util.tree_leaves(b.log)):
        assert np.array_equal(x, y)
    timing = ("wall_time", "compile_time", "real_time_factor", "steps_per_s")
    assert {k: v for k, v in a.metrics.items() if k not in timing} == \
        {k: v for k, v in b.metrics.items() if k not in timing}
    assert (a.status, a.t_fail) == (b.status, b.t_fail)


@pytest.mark.slow
def test_a_piece_longer_than_the_run_ends_with_the_run():
    """A run longer than 10 000 steps gets one piece rounded up to a multiple of 10 000; the
    program stops at the run's last step, so its rows (a view of the program's output) and
    metrics are those of a piece of exactly the run's length, bit for bit."""
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 10.5})
    from slung.sim import Runner

    assert Runner(sc).chunk == 20_000 and Runner(sc, chunks=1).chunk == 10_500
    a, b = slung.simulate(sc), slung.simulate(sc, chunks=1)
    assert a.log.t.shape == (10_500,) and a.status == "ok"
    assert not a.log.state.x_L.flags.writeable  # the valid rows come first: a view, not a copy
    _same_run(a, b)


@pytest.mark.slow
def test_a_run_that_halts_inside_its_piece_equals_one_cut_in_pieces():
    """The printed case stops (event_limit) after 4 s (4.024 s on the hosts measured): in one
    6000-step piece, the program ends at the halt; in three pieces the halt falls in the third.
    Same rows, metrics, status and time, bit for bit. The printed case is chaotic once its cables
    go slack, so the halt time itself moves with a host's rounding: it is asserted only to lie in
    the third piece (4 to 6 s), which is what the test is about."""
    sc = slung.scenarios.get("paper").updated(**{"sim.duration": 6.0})
    a, b = slung.simulate(sc), slung.simulate(sc, chunks=3)
    assert a.status == "event_limit" and 4.0 < a.t_fail < 6.0, a.t_fail
    _same_run(a, b)


@pytest.mark.slow
@pytest.mark.parametrize("changes", [{}, {"sim.substeps": 3}, {"sim.log_every": 7}])
def test_the_program_holds_one_plant_step_and_two_cable_solves(monkeypatch, changes):
    """The compiled program traces the plant step once (sub-steps and the steps between kept
    rows run in loops, not as peeled copies), and the step solves its cable problems with two
    copies of the active-set solve: the vector field's tension LCP, and one LCP shared by the
    projection passes and the impulse (each copy cost about 0.5 s of XLA compile)."""
    import slung.sim._plant as Pl
    import slung.sim._program as S
    from slung.dynamics import _cables

    steps, solves = [], []
    real_step, real_solve = Pl.step, _cables.solve_active
    monkeypatch.setattr(Pl, "step", lambda *a: (steps.append(1), real_step(*a))[1])
    monkeypatch.setattr(_cables, "solve_active", lambda *a: (solves.append(1), real_solve(*a))[1])
    monkeypatch.setattr(S, "_PROGRAMS", type(S._PROGRAMS)())  # compile here, whatever ran before
    monkeypatch.setattr(S, "_LAYOUTS", {})
    monkeypatch.setattr(S._program_cache, "path_for", lambda *a: None)
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.021, "load.mass": 0.2917, **changes})
    r = slung.Runner(sc)
    assert (len(steps), len(solves)) == (1, 2)
    res = r.run()
    assert res.status == "ok" and res.log.t.shape == (21 // changes.get("sim.log_every", 1),)



# ------------------------------------------------------------------------------ programs without a trace

_TRACED = """
import json, sys
import numpy as np
import slung, slung.sim._step as S
calls = []
real = S.control_period
S.control_period = lambda b, on_row=None, lanes=False: (calls.append(1), real(b, on_row, lanes))[1]
r = slung.simulate(slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.031}))
np.savez(sys.argv[1], **{k: np.asarray(v) for k, v in r.columns().items()})
print(json.dumps({"traces": len(calls), "compile": r.metrics["compile_time"], "status": r.status}))
"""


def _traced_run(tmp_path, name, env):
    p = subprocess.run([sys.executable, "-c", _TRACED, str(tmp_path / name)], env=env, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1]), np.load(tmp_path / f"{name}.npz"), p.stderr


@pytest.mark.slow
def test_a_second_process_loads_the_program_without_tracing(tmp_path):
    """The first process traces and compiles and keeps the program; the next one traces nothing,
    and its rows equal the first one's bit for bit. After the program file is overwritten with
    garbage, a run says so on one line, traces again with the same rows and writes the file
    again; with SLUNG_NO_CACHE=1 nothing is kept."""
    env = _env(tmp_path)
    programs = tmp_path / "xdg" / "slung" / "programs"
    a, rows_a, _ = _traced_run(tmp_path, "a", env)
    assert a["traces"] == 1 and a["status"] == "ok" and len(list(programs.glob("*.program"))) == 1
    b, rows_b, _ = _traced_run(tmp_path, "b", env)
    # no trace is the evidence that nothing compiled (load-independent, unlike comparing times)
    assert b["traces"] == 0 and b["status"] == "ok"
    for k in rows_a.files:
        assert np.array_equal(rows_a[k], rows_b[k]), k
    (f,) = programs.glob("*.program")
    f.write_bytes(b"\x00not a program" * 100)
    c, rows_c, err = _traced_run(tmp_path, "c", env)
    assert c["traces"] == 1 and "compiled program in the cache could not be read" in err and "Traceback" not in err
    assert all(np.array_equal(rows_a[k], rows_c[k]) for k in rows_a.files)
    d, _, err_d = _traced_run(tmp_path, "d", env)
    assert d["traces"] == 0 and "could not be read" not in err_d
    env_off = _env(tmp_path / "off", SLUNG_NO_CACHE="1")
    e, _, _ = _traced_run(tmp_path, "e", env_off)
    assert e["traces"] == 1 and not (tmp_path / "off" / "xdg" / "slung" / "programs").exists()


def _user_allocation(F, team):
    return slung.allocation.min_norm(F, team)


def test_program_files_name_slungs_own_parts_only():
    """A program is kept under a name that changes with every static part, and only when every
    static part is slung's own: a user's allocation (its code is not slung's) is never kept."""
    from slung import _program_cache as pcache
    from slung.sim import build

    sc = slung.scenarios.get("paper-smooth")
    assert pcache.directory() is not None  # this session's own cache directory

    def name(b):
        return pcache.path_for(b.static, 100, True, None, "tree", [((3,), "float64")])

    base = name(build(sc))
    assert base is not None and base == name(build(sc.updated(**{"load.mass": 0.3})))  # data is not static
    assert name(build(sc.updated(**{"allocation.method": "min-norm"}))) not in (None, base)
    assert name(build(sc.updated(**{"sim.control_dt": 0.002}))) not in (None, base)
    assert name(build(sc, allocation=_user_allocation)) is None
    assert pcache.path_for((3, jax.jit(_user_allocation)), 100, True, None, "tree", []) is None  # jax's own object
    def worlds():  # scenarios with a world stage, built afresh: the same names each time
        return [pcache._ident(build(slung.scenarios.get(n)).static) for n in ("paper-gusty", "ring-failure")]

    assert worlds() == worlds()
    assert pcache.path_for(build(sc).static, 200, True, None, "tree", [((3,), "float64")]) != base


def test_lean_rows_drop_only_the_controllers_signals():
    """``sim.log_signals = false`` keeps every row field but the controller's own signals (of
    those, only ``alloc_infeasible``, a metric and a column): the rest of the rows, the Parquet
    columns and the metrics are the same bits without slung's XLA loop option
    (``SLUNG_XLA_DEFAULTS=0``); with it, as users get it, the two programs are different loops
    and agree to rounding (1e-12 of each leaf's largest value plus 1e-15), a row is less than
    half as wide, and certification, which needs the signals, names the field in one line."""
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.1})
    full = slung.simulate(sc)
    lean_sc = sc.updated(**{"sim.log_signals": False})
    lean = slung.simulate(lean_sc)
    exact = _jaxsetup._OPTION not in os.environ.get("XLA_FLAGS", "")

    def same(x, y):
        x, y = np.asarray(x), np.asarray(y)
        if exact or not np.issubdtype(x.dtype, np.floating):
            return np.array_equal(x, y)
        return x.shape == y.shape and bool(np.all(np.abs(x - y) <= 1e-12 * np.max(np.abs(y), initial=0) + 1e-15))

    assert lean.log.extra.chi is None and lean.log.extra.q_d is None and lean.log.extra.u_d is None
    np.testing.assert_array_equal(lean.log.extra.alloc_infeasible, full.log.extra.alloc_infeasible)
    for x, y in zip(jax.tree_util.tree_leaves(full.log._replace(extra=None)),
                    jax.tree_util.tree_leaves(lean.log._replace(extra=None))):
        assert same(x, y)
    cf, cl = full.columns(), lean.columns()
    assert cf.keys() == cl.keys() and all(same(cf[k], cl[k]) for k in cf), [k for k in cf if not same(cf[k], cl[k])]
    timing = ("wall_time", "compile_time", "real_time_factor", "steps_per_s")
    mf = {k: v for k, v in full.metrics.items() if k not in timing}
    ml = {k: v for k, v in lean.metrics.items() if k not in timing}
    flat_f, flat_l = pd.json_normalize(mf).iloc[0].to_dict(), pd.json_normalize(ml).iloc[0].to_dict()
    assert flat_f.keys() == flat_l.keys()
    for k in flat_f:
        a, b = flat_f[k], flat_l[k]
        if isinstance(a, float) and isinstance(b, float):
            assert same(a, b), (k, a, b)
        else:
            assert a == b, (k, a, b)
    width = lambda r: sum(int(np.prod(s)) for s, _ in r.layout[1])  # noqa: E731
    assert 2 * width(Runner(lean_sc)) < width(Runner(sc))
    full.disturbances()  # the full rows have what certification needs
    with pytest.raises(ConfigError, match=r"^sim\.log_signals: is false, so the run kept none of the controller's"):
        lean.disturbances()
