"""Cable-force allocation: split the load's desired cable force among the agents.

The load's virtual control only fixes the sum (`virtual:load`)
    sum_i T_id alpha_id = -u_L,
so any split is admissible. An allocation is ``allocate(F (3,) N, team) -> t (n, 3) N`` with
``sum(t, 0) == F``, smooth in F (see :class:`slung.plugins.Allocation`).

- :mod:`._nominal`: the paper's split (:func:`paper`) and the minimum-norm one (:func:`min_norm`),
  on the nominal :class:`Team`;
- :mod:`._constrained`: the ``qp`` and ``min-thrust`` allocations (:data:`QP`,
  :data:`MIN_THRUST`), which respect tension, cone, thrust and separation limits
  (:class:`QPTeam`);
- :mod:`._wrench`: a rigid-body load's wrench allocation through the grasp matrix, min-norm
  (:func:`wrench_allocation`) or the QP with the same rows (:func:`wrench_qp`);
- :mod:`._solver`: the small dense QP solver they use.

``slung.allocation_qp`` (the older import path of :mod:`._constrained`) still imports.
"""

import sys as _sys

from . import _constrained
from ._constrained import (AIR_DENSITY, DISK_AREA, MIN_THRUST, QP, AllocationContext, ConstrainedAllocation, QPTeam,
                           induced_power, neighbour_pairs, polygon_normals)
from ._nominal import LEFT_OUT_FORCE, METHODS, Team, min_norm, paper
from ._wrench import WrenchAllocated, WrenchArgs, wrench_qp

_sys.modules.setdefault(__name__.rpartition(".")[0] + ".allocation_qp", _constrained)

__all__ = ["AIR_DENSITY", "AllocationContext", "ConstrainedAllocation", "DISK_AREA", "LEFT_OUT_FORCE", "METHODS",
           "MIN_THRUST", "QP", "QPTeam", "Team", "induced_power", "min_norm", "neighbour_pairs", "paper",
           "polygon_normals", "WrenchAllocated", "WrenchArgs", "wrench_qp"]
