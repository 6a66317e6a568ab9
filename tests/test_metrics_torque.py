"""The torque metrics equal what the rows give (the accumulators see every step; here every step is
a row), to 1e-12 relative."""

import numpy as np
import pytest

import slung


@pytest.mark.slow
def test_torque_metrics_match_the_rows():
    sc = slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 1.0, "sim.settle_time": 0.5})
    r = slung.simulate(sc)
    cols, m = r.columns(), r.metrics["torque"]
    t = cols["t"]
    tau = np.stack([np.linalg.norm(np.stack([cols[f"uav{i}_tau_{a}"] for a in "xyz"], -1), axis=-1)
                    for i in range(1, 4)], -1)  # (T, n)
    for part, keep in (("transient", t < 0.5), ("steady", t >= 0.5), ("all", t == t)):
        np.testing.assert_allclose(m[part]["max"], tau[keep].max(), rtol=1e-12)
        np.testing.assert_allclose(m[part]["rms"], np.sqrt(np.mean(tau[keep] ** 2)), rtol=1e-12)
    # the start's spike sets the transient max; the flight torques are two orders below it
    assert m["transient"]["max"] > 20.0 and m["steady"]["max"] < 0.3, m
