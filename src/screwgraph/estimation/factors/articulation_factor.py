"""The articulation factor: the moving part's pose must lie on the screw motion of the static part.

Residual (paper, "Articulation Factor"), with the twist ``xi`` expressed in the frame of the static
reference part B::

    r(xi, theta_k, T_world_B, T_world_A_k) = Log( Exp(xi * theta_k)^-1 * T_world_B^-1 * T_world_A_k )

Jacobians, with GTSAM's right perturbations ``T <- T * Exp(delta)`` on the poses and plain addition on
``xi`` and ``theta``. Write ``D = T_world_B^-1 T_world_A_k``, ``u = xi * theta``, ``E = Exp(-u) D``
and ``e = Log(E)``; ``Jr`` is the right Jacobian of Exp and ``Jr^-1(e)`` that of Log:

* d r / d T_A = Jr^-1(e)
* d r / d T_B = -Jr^-1(e) Ad(D^-1)
* d r / d xi = -Jr^-1(e) Ad(E^-1) Jr(u) * theta
* d r / d theta = -Jr^-1(e) Ad(E^-1) Jr(u) xi

(from ``Exp(-(u + du)) = Exp(-Jr(u) du) Exp(-u)`` to first order, so ``E <- E Exp(-Ad(E^-1) Jr(u) du)``).
The tests compare these with numerical derivatives at random points, near theta = 0, for pure
translations and near pi.
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

from screwgraph.estimation.joint_parameters import twist_and_jacobian
from screwgraph.screw import JointType


def articulation_error(
    model: JointType, this: gtsam.CustomFactor, values: gtsam.Values, jacobians: list | None
) -> np.ndarray:
    """Error function of the articulation factor, keys ``(joint parameters, theta, T_world_B, T_world_A)``.

    The joint parameters are the twist itself or its manifold parametrisation (``joint_parameters``);
    their Jacobian is the twist Jacobian chained with ``d xi / d parameters``.
    """
    key_xi, key_theta, key_b, key_a = this.keys()
    xi, d_xi = twist_and_jacobian(model, values, key_xi)
    theta = values.atDouble(key_theta)
    T_world_b = values.atPose3(key_b)
    T_world_a = values.atPose3(key_a)
    e = _articulation_residual(xi, theta, T_world_b, T_world_a, jacobians)
    if jacobians is not None and model != JointType.SCREW:
        jacobians[0] = jacobians[0] @ d_xi
    return e


def _articulation_residual(xi, theta, T_world_b, T_world_a, jacobians) -> np.ndarray:
    u = xi * theta
    T_b_a = T_world_b.between(T_world_a)
    T_err = gtsam.Pose3.Expmap(-u).compose(T_b_a)
    e = gtsam.Pose3.Logmap(T_err)
    if jacobians is not None:
        jr_inv = gtsam.Pose3.LogmapDerivative(e)
        jacobians[3] = jr_inv
        jacobians[2] = -jr_inv @ T_b_a.inverse().AdjointMap()
        d_u = -jr_inv @ T_err.inverse().AdjointMap() @ gtsam.Pose3.ExpmapDerivative(u)
        jacobians[0] = d_u * theta
        jacobians[1] = (d_u @ xi).reshape(6, 1)
    return e


def articulation_factor(
    key_xi: int, key_theta: int, key_b: int, key_a: int, noise: gtsam.noiseModel.Base, model: JointType = JointType.SCREW
) -> gtsam.CustomFactor:
    """The articulation factor between the joint parameters, one angle, the reference pose and one part pose.

    ``model`` says how the twist is stored under ``key_xi`` (see ``joint_parameters``); ``"screw"``
    means a plain Vector6 twist.
    """
    return gtsam.CustomFactor(noise, [key_xi, key_theta, key_b, key_a], partial(articulation_error, model))
