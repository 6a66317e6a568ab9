"""Measure the closed-loop values that the tests' "it tracks" bounds are set from.

    python scripts/closed_loop_bounds.py [--json out.json]

Each entry runs the configuration of one test and prints the measured value next to the
bound the test asserts (1.5 x the measured value, rounded up). Run it again after a change that
moves tracking, and set the bounds from its output.
"""

import argparse
import json
import time

import jax.numpy as jnp
import numpy as np

import slung


def _paper_smooth_20s():
    m = slung.run("paper-smooth").metrics
    return {"test_control.py::test_paper_smooth_tracks_with_taut_cables load_error.all.max": m["load_error"]["all"]["max"],
            "test_control.py::test_paper_smooth_tracks_with_taut_cables load_error.steady.rms": m["load_error"]["steady"]["rms"],
            "test_control.py::test_paper_smooth_tracks_with_taut_cables tension.min": m["tension"]["min"],
            "test_control.py::test_paper_smooth_tracks_with_taut_cables max_length_error_taut":
                m["constraint_drift"]["max_length_error_taut"]}


def _paper_smooth_3s():
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 3.0})
    return {"test_control.py::test_printed_load_sign_drops_the_load good load_error.all.max":
            slung.simulate(sc).metrics["load_error"]["all"]["max"]}


def _qp_ring_12():
    sc = slung.scenarios.get("ring", 12).updated(**{
        "sim.duration": 0.3, "allocation.method": "qp", "allocation.tension_max": 0.849,
        "allocation.tension_min": 0.5, "allocation.separation": 0.9})
    return {"test_qp_allocation.py::test_closed_loop_ring_12_keeps_tension_bounds_and_separation load_error.all.max":
            slung.simulate(sc).metrics["load_error"]["all"]["max"]}


def _disc_100():
    r = slung.simulate(slung.scenarios.get("ring", 100).updated(**{"sim.duration": 0.5}))
    return {"test_large_team.py::test_closed_loop_disc_of_100_stays_taut_and_apart load_error.all.max":
            r.metrics["load_error"]["all"]["max"]}


def _swap_one_layer():
    from slung.control import attitude_torque

    def stiff(q, w, q_d, w_d, dw_d, J, gains):
        return attitude_torque(q, w, q_d, w_d, gains._replace(Kd=2 * gains.Kd))

    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.5})
    r = slung.simulate(sc, attitude=stiff)
    return {"test_plugins.py::test_swap_one_layer_alone load_error.all.max": r.metrics["load_error"]["all"]["max"]}


def _geometric_3s():
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 3.0, "controller.law": "geometric"})
    r = slung.simulate(sc)
    err = np.linalg.norm(np.asarray(r.log.state.x_L) - np.asarray(r.log.x_Ld), axis=1)
    return {"test_geometric.py::test_geometric_tracks_paper_smooth_through_the_registry max error": float(err.max()),
            "test_geometric.py::test_geometric_tracks_paper_smooth_through_the_registry max error, last 0.5 s":
                float(err[-500:].max())}


def _user_controller_example():
    import os
    import runpy
    import tempfile
    from pathlib import Path

    here = os.getcwd()
    with tempfile.TemporaryDirectory() as d:
        os.chdir(d)
        try:
            mod = runpy.run_path(str(Path(__file__).parents[1] / "examples" / "user_controller.py"))
            mine, _ = mod["main"](duration=3.0)
        finally:
            os.chdir(here)
    return {"test_examples.py::_user_controller load_error.all.max": mine.metrics["load_error"]["all"]["max"]}


MEASURES = [_paper_smooth_3s, _swap_one_layer, _qp_ring_12, _disc_100, _geometric_3s, _user_controller_example,
            _paper_smooth_20s]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    ap.add_argument("--only", nargs="*", help="names of the measures to run (default: all)")
    a = ap.parse_args()
    out = {}
    for f in MEASURES:
        if a.only and f.__name__.strip("_") not in a.only:
            continue
        t0 = time.perf_counter()
        vals = f()
        for k, v in vals.items():
            out[k] = v
            print(f"{k}: {v:.4g}   ({time.perf_counter() - t0:.0f} s)", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
