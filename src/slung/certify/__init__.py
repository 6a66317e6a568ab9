"""Attractive-ellipsoid certificates for the load-and-team error dynamics (paper Theorem, `OP-Load`).

The closed loop `model:errorfullstate`, dchi/dt = A~ chi + B~ zeta, with disturbances bounded
as in Assumptions 1-3, is certified by an ellipsoid chi' P chi <= beta/alpha that every
trajectory enters and stays in. :func:`certify` returns the smallest such ellipsoid in the
sense of `OP-Load` (minimal tr(beta/alpha P^-1)):

    >>> from slung import certify as C
    >>> cert = C.certify(0.225, ([9]*3, [3.5]*3, [0.2]*3), [0.5]*3, [1.0]*3,
    ...                  ([40, 40, 60], [10, 10, 12], [2, 2, 4]), c1=0.1, c2=0.1, c3=0.1)
    >>> cert.status, cert.verified
    ('optimal', True)

Methods:

* ``method="lyapunov"`` (default): an exact reduction of `OP-Load` to a one-dimensional search
  over alpha with one Lyapunov solution per alpha, computed blockwise in O(#distinct agents)
  (:mod:`slung.certify._lyapunov` holds the derivation).
* ``method="sdp"``: semidefinite programs in cvxpy (the paper's W_L <= 0 for small teams, a
  chordal arrow form for large ones; :mod:`slung.certify._sdp`), needs ``pip install 'slung[sdp]'``.

Every certificate is re-checked independently with numpy (:func:`verify`).
"""

from ._certify import certify, certify_scenario, certify_team
from ._errors import CertifyError
from ._inside import Inside, inside
from ._matrices import chi_index, matrices, zeta_index
from ._modes import Mode
from ._plot import plot
from ._result import Bounds, Certificate
from ._structured import ArrowQ
from ._team import Disturbance, TeamModel, make_team, team_from_scenario
from ._verify import Verification, verify

__all__ = [
    "ArrowQ", "Bounds", "Certificate", "CertifyError", "Disturbance", "Inside", "Mode", "TeamModel",
    "Verification", "certify", "certify_scenario", "certify_team", "chi_index", "inside", "make_team",
    "matrices", "plot", "team_from_scenario", "verify", "zeta_index",
]
