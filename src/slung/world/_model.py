"""Model error: the masses the controller assumes may differ from the plant's."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np


def controller_plant(sc, plant):
    """The plant parameters as the controller believes them: ``controller.load_mass`` and
    ``controller.uav_mass`` (a shared value or one per agent) replace the true masses. The same
    object comes back when neither is set, so the controller is built exactly as before. The
    simulated plant always uses the true masses.

    Parameters
    ----------
    sc : Scenario
        The scenario.
    plant : slung.dynamics.Params
        The true plant parameters.
    """
    c = sc.controller
    lm, um = getattr(c, "load_mass", None), getattr(c, "uav_mass", None)
    if lm is None and um is None:
        return plant
    changes = {}
    if lm is not None:
        changes["m_L"] = jnp.asarray(float(lm))
    if um is not None:
        changes["m"] = jnp.asarray(np.broadcast_to(np.asarray(um, float), (sc.team.n,)).copy())
    return dataclasses.replace(plant, **changes)
