"""The scale gauge of the unconstrained screw twist (the paper's model).

``Exp(xi * theta)`` is unchanged when ``xi`` is scaled by ``s`` and every ``theta_k`` by ``1/s``:
without a constraint the scale of ``xi`` is a free direction of the cost and the normal equations are
singular. For the paper's free 6-vector twist, a soft unary factor fixes it:
``r = |xi| - 1`` with Jacobian ``xi^T / |xi|`` (``xi`` in the reference frame B).

Being a pure gauge, its sigma does not change the fitted motion; it is loose enough not to make the
cost a stiff curved valley. The revolute and prismatic models need no such factor (their
parametrisations have unit scale built in, see ``joint_parameters``); the other gauge, where theta is
measured from, is fixed by theta_0 = 0 (see ``articulation_graph``).
"""

from __future__ import annotations

import gtsam
import numpy as np

SCREW_GAUGE_SIGMA = 1e-2


def screw_gauge_residual(xi: np.ndarray, jacobians) -> np.ndarray:
    """``|xi| - 1``; a zero twist (legal mid-optimisation) gets an arbitrary unit gradient."""
    n = max(float(np.linalg.norm(xi)), 1e-12)
    if jacobians is not None:
        jacobians[0] = (xi / n).reshape(1, 6)
    return np.array([n - 1.0])


def _screw_gauge_error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians):
    return screw_gauge_residual(values.atVector(this.keys()[0]), jacobians)


def screw_gauge_factor(key_xi: int, sigma: float = SCREW_GAUGE_SIGMA) -> gtsam.CustomFactor:
    """The unit-norm gauge on a free twist variable."""
    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(1, sigma), [key_xi], _screw_gauge_error)
