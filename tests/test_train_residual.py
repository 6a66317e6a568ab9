"""The residual training example learns: rejax's PPO on paper-gusty through slung's gymnax adapter
(``examples/train_residual.py``), at reduced size.

The learning curve is the return of the policy's mean action (no sampling, so no evaluation noise)
on fixed training worlds, before training and after each PPO iteration. The test asserts that the
return improves over the first iterations by a margin that untrained updates do not give (see the
test's docstring), and that the trained task is the functional environment's own (its zero action
is the controller alone).
"""

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rejax")
pytestmark = pytest.mark.slow

import slung  # noqa: E402

sys.path.insert(0, str(Path(__file__).parents[1] / "examples"))
import train_residual as tr  # noqa: E402

#: Reduced size: 64 environments x 64 steps an iteration, 16 iterations (65,536 environment steps),
#: the curve every 4 iterations, 1 s episodes (the full run's, benchmarks/train_residual.py, less its
#: length and bank), 8 curve worlds.
SIZE = dict(timesteps=64 * 64 * 16, envs=64, rollout=64, episode=1000, bank=16, eval_every=64 * 64 * 4,
            eval_worlds=8, seed=0)


@pytest.fixture(scope="module")
def run():
    return tr.train(**SIZE)


def test_ppo_improves_the_residual_policys_return(run):
    """The last two points of the curve average above the untrained policy's return by at least
    half of the untrained policy's deficit to the controller alone (the zero residual on the same
    worlds). The untrained Gaussian policy's mean is a random affine map of the (normalised)
    observation: a residual that costs return (-30.9 against the controller's -22.4 on the full
    run's curve worlds). Closing half that gap is a change of policy, not evaluation noise: the
    curve is deterministic (the mean action, fixed worlds), and without learning (the updates
    broken) the mean action moves only with the observation statistics."""
    curve, zero = run["curve"], run["curve_zero"]
    assert np.all(np.isfinite(curve)) and len(curve) == 5, curve
    gap = zero - curve[0]
    assert gap > 0, (curve[0], zero)
    assert curve[-2:].mean() - curve[0] > 0.5 * gap, (curve.round(5).tolist(), zero)


def test_the_tasks_action_is_the_residual_scaled_to_its_bounds():
    """A unit action is ``scale`` times slung.env's residual bounds (+-m_i g of thrust, +-0.05 m_i g
    N m of torque), clipped to them, in the environment's (n, 4) layout, and zero is zero (the
    controller alone)."""
    task = tr.ResidualTask(episode=10, bank=2)
    a = np.linspace(-1.5, 1.5, task.num_actions)
    want = np.clip(a, -1, 1).reshape(task.env.action_shape) * task.scale * task.env.action_high
    np.testing.assert_allclose(np.asarray(task.residual(a)), want, rtol=1e-15, atol=0)
    assert not np.any(np.asarray(task.residual(np.zeros(task.num_actions))))
    sc = slung.scenarios.get("paper-gusty")
    np.testing.assert_allclose(task.env.action_high[:, 0], np.asarray(sc.team.mass, float) * sc.sim.gravity, rtol=1e-12)
    assert task.action_space().shape == (12,) and task.observation_space().shape == (57,)
