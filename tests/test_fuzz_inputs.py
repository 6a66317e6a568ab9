"""The seeded fuzzer, extended to the real-world config sections and to sweep specs.

The same three allowed outcomes as ``tests/test_safety.py``: exit 0 with complete, finite
output; exit 3 (a diverged run) with finite rows; exit 2 with one ``error:`` line and nothing
written. A sweep has no exit 3: its trials record their own status.
"""

import json
import math
import random

import pyarrow.parquet as pq
import pytest
import tomli_w

import slung
import test_safety as S  # the config fuzzer's helpers (imported as a module: no test is collected twice)

SHORT = ["--duration", "0.05", "--no-plots"]

WORLD = {
    "wind": {"mean": [1.0, 0.0, 0.0], "turbulence": "light",
             "gusts": [{"start": 0.01, "duration": 0.02, "peak": [0.5, 0.0, 0.0]}]},
    "aero": {"uav_drag": [0.01, 0.01, 0.02], "load_cd": 0.5, "load_area": 0.01},
    "actuators": {"enabled": True, "motor_tau": 0.02},
    "sensors": {"position_noise": 0.001, "velocity_noise": 0.001, "latency": 2},
    "faults": [{"agent": 2, "time": 0.02, "kind": "thrust-loss", "fraction": 0.5}],
}
HUGE = [1e300, -1e300, 10**19, 2**62, 1e-300, 0, -1, 1e6]


def _world_leaves(cfg):
    return [(p, v) for p, v in S._leaves(cfg) if p[0] in WORLD]


def _mutate_world(rng: random.Random, cfg: dict) -> str:
    leaves = _world_leaves(cfg)
    path, value = rng.choice(leaves)
    kind = rng.choice(["bad", "huge", "huge", "scale", "scale", "delete", "extra", "short", "wrap"])
    if kind == "bad":
        S._set(cfg, path, rng.choice(S._BAD_VALUES))
    elif kind == "huge":
        v = rng.choice(HUGE)
        S._set(cfg, path, [v] * len(value) if isinstance(value, list) else v)
    elif kind == "scale":
        fl = [(p, v) for p, v in leaves if isinstance(v, float) or (isinstance(v, list) and v and
                                                                   all(isinstance(x, float) for x in v))]
        path, value = rng.choice(fl)
        f = rng.choice([0.5, 2.0, -1.0, 10.0])
        S._set(cfg, path, [x * f for x in value] if isinstance(value, list) else value * f)
    elif kind == "delete":
        node = cfg
        for k in path[:-1]:
            node = node[k]
        del node[path[-1]]
    elif kind == "extra":
        S._set(cfg, path[:-1] + ("surplus",), 1.0)
    elif kind == "short" and isinstance(value, list) and value:
        S._set(cfg, path, value[:-1])
    else:
        S._set(cfg, path, [value])
    return f"{kind} {'.'.join(map(str, path))}"


def test_fuzz_real_world_sections_end_in_a_contract_outcome(tmp_path):
    import tomllib

    rng = random.Random(20261218)
    base = tomllib.loads(slung.scenarios.get("ring", n=2).to_toml())
    base.update(json.loads(json.dumps(WORLD)))
    outcomes = {}
    for case in range(14):
        cfg = json.loads(json.dumps(base))
        what = "; ".join(_mutate_world(rng, cfg) for _ in range(rng.choice([1, 1, 2])))
        work = tmp_path / f"c{case}"
        work.mkdir()
        path = work / "s.toml"
        try:
            path.write_text(tomli_w.dumps(cfg))
        except (TypeError, ValueError, OverflowError):  # not expressible in TOML: nothing to run
            continue
        out = work / "out"
        r = S.invoke("run", path, "--out", out, *SHORT)
        outcomes[r.exit_code] = outcomes.get(r.exit_code, 0) + 1
        assert r.exception is None or isinstance(r.exception, SystemExit), (what, r.exception)
        assert "Traceback" not in r.output, (what, r.output)
        if r.exit_code == 2:
            S.one_error_line(r, ":")
            assert sorted(p.name for p in work.iterdir()) == ["s.toml"], what
        elif r.exit_code in (0, 3):
            for name in ("trajectory.parquet", "metrics.json", "config.toml"):
                assert (out / name).is_file(), (what, name)
            assert S._check_finite_rows(out), what
        else:
            pytest.fail(f"{what}: exit {r.exit_code}: {r.output}")
    assert outcomes.get(2, 0) >= 4 and outcomes.get(0, 0) + outcomes.get(3, 0) >= 1, outcomes


# ---------------------------------------------------------------------- sweep specs
SPEC = {
    "base": "paper-smooth", "trials": 2, "seed": 1, "part_size": 2, "tile": 1,
    "set": {"sim.duration": 0.05, "sim.settle_time": 0.02},
    "grid": {"load.mass": [0.2, 0.25]},
    "random": {"team.mass": {"dist": "uniform", "low": 0.9, "high": 1.1, "relative": True},
               "load.mass": {"dist": "lognormal", "mean": 1.0, "std": 0.1, "relative": True}},
    "keep": {"trajectories": "none", "every": 10},
    "success": {"metric": "load_error.all.max", "threshold": 0.05},
}
SPEC_BAD = [0, -1, 10**15, 10**7 + 1, 2**70, 1e300, -1e300, float("inf"), float("nan"), "x", True, [], {}, [1.0],
            {"dist": "cauchy"}, 1.5, "nonexistent.metric", "all", 4097]


def _spec_leaves(d, path=()):
    for k, v in d.items():
        if isinstance(v, dict) and v:
            yield from _spec_leaves(v, path + (k,))
        else:
            yield path + (k,), v


def _mutate_spec(rng: random.Random, spec: dict) -> str:
    path, value = rng.choice(list(_spec_leaves(spec)))
    kind = rng.choice(["bad", "bad", "bad", "delete", "extra", "scale"])
    node = spec
    for k in path[:-1]:
        node = node[k]
    if kind == "bad":
        node[path[-1]] = rng.choice(SPEC_BAD)
    elif kind == "delete":
        del node[path[-1]]
    elif kind == "extra":
        node["surplus"] = 1
    else:
        v = node[path[-1]]
        f = rng.choice([0.5, 2.0, -1.0, 1e300])
        if isinstance(v, float):
            node[path[-1]] = v * f
        elif isinstance(v, list) and all(isinstance(x, float) for x in v):
            node[path[-1]] = [x * f for x in v]
    return f"{kind} {'.'.join(path)}"


def test_fuzz_sweep_specs_end_in_a_contract_outcome(tmp_path):
    rng = random.Random(4242)
    outcomes = {}
    for case in range(16):
        spec = json.loads(json.dumps(SPEC))
        what = _mutate_spec(rng, spec)
        work = tmp_path / f"s{case}"
        work.mkdir()
        path = work / "spec.toml"
        try:
            path.write_text(tomli_w.dumps(spec))
        except (TypeError, ValueError, OverflowError):
            continue
        out = work / "sw"
        r = S.invoke("sweep", path, "--out", out, "--quiet")
        outcomes[r.exit_code] = outcomes.get(r.exit_code, 0) + 1
        assert r.exception is None or isinstance(r.exception, SystemExit), (what, r.exception)
        assert "Traceback" not in r.output, (what, r.output)
        if r.exit_code == 2:
            S.one_error_line(r, ":")
            assert sorted(p.name for p in work.iterdir()) == ["spec.toml"], what
        elif r.exit_code == 0:
            summary = json.loads((out / "summary.json").read_text())
            marker = json.loads((out / "sweep.json").read_text())
            parts = sorted((out / "trials").glob("part-*.parquet"))
            assert len(parts) == len(marker["parts"]), what
            rows = sum(pq.read_metadata(p).num_rows for p in parts)
            assert rows == summary["trials"] == summary["expected_trials"], what
            for p in parts:
                t = pq.read_table(p).to_pandas()
                ok = t[t["status"] == "ok"]
                for c in ("load_error.all.max", "tension.min"):
                    if c in ok:
                        assert all(math.isfinite(x) for x in ok[c]), (what, c)
        else:
            pytest.fail(f"{what}: exit {r.exit_code}: {r.output}")
    assert outcomes.get(2, 0) >= 5 and outcomes.get(0, 0) >= 1, outcomes
