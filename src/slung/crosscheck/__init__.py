"""An independent cross-check of slung's plant: the same team in MuJoCo.

``pip install 'slung[crosscheck]'`` installs MuJoCo. :func:`mjcf` writes the team and its load (a point
mass or a rigid body with its inertia tensor and attachment points) as MJCF (free bodies, pull-only
spatial tendons, thrust and torque actuators), :class:`MujocoTeam` compiles
it, :func:`replay` drives it open loop with a run's recorded inputs and :func:`closed_loop` flies it
with slung's own controller; both return a :class:`Deviation` from slung's rows. Measured figures
and the command that reproduces them: ``docs/crosscheck.md``.
"""

from ._mujoco import (
    DAMPRATIO,
    EVENT_WINDOW,
    LOAD_INERTIA,
    SOLIMP,
    STEPS_PER_PERIOD,
    Deviation,
    MujocoTeam,
    closed_loop,
    first_divergence,
    mjcf,
    replay,
)

__all__ = ["DAMPRATIO", "EVENT_WINDOW", "LOAD_INERTIA", "SOLIMP", "STEPS_PER_PERIOD", "Deviation", "MujocoTeam",
           "closed_loop", "first_divergence", "mjcf", "replay"]
