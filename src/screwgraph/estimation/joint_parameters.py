"""How each joint model's twist is parametrised in the graph, so that no stiff constraint is needed.

A hinge has four degrees of freedom (an axis line), a slide two (a direction). Writing the twist as a
free 6-vector and pinning ``|omega| = 1, omega . v = 0`` with tight penalty factors makes the cost a
narrow curved valley that Levenberg-Marquardt crawls along (it stalls far from the optimum on short
arcs). Instead each model stores its twist on a manifold GTSAM already knows:

* ``revolute``: a joint frame ``T_B_J`` (Pose3) whose z axis is the hinge;
  ``xi = Ad(T_B_J) e_z`` with ``e_z = [0, 0, 1, 0, 0, 0]``. Under ``T_B_J <- T_B_J Exp(delta)``,
  ``d xi / d delta = -Ad(T_B_J) ad(e_z)``. Rotating J about its z axis or sliding it along z leaves
  ``xi`` unchanged: that two-dimensional gauge is fixed by :func:`joint_frame_gauge_factor`.
* ``prismatic``: a direction ``d`` (Unit3); ``xi = [0, d]``, ``d xi / d delta = [0; B(d)]`` with
  ``B`` the Unit3 tangent basis.
* ``screw`` (the paper's unconstrained twist): a Vector6 with the soft scale gauge of
  ``gauge_factor``.

The scale gauge (theta vs. |xi|) disappears with the first two: ``|omega| = 1`` and ``|v| = 1`` hold
by construction.
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

from screwgraph.screw import JointType, normalize_twist

E_Z = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
#: The gauge prior is a pure gauge fix (it does not change the fitted axis), so any sigma works;
#: a loose one keeps the system well conditioned.
JOINT_FRAME_GAUGE_SIGMA = 1.0


def twist_from_joint_frame(T_ref_joint: gtsam.Pose3) -> tuple[np.ndarray, np.ndarray]:
    """The hinge twist ``Ad(T_B_J) e_z`` and its 6x6 Jacobian with respect to ``T_B_J``."""
    ad = T_ref_joint.AdjointMap()
    return ad @ E_Z, -ad @ gtsam.Pose3.adjointMap(E_Z)


def twist_from_direction(direction: gtsam.Unit3) -> tuple[np.ndarray, np.ndarray]:
    """The slide twist ``[0, d]`` and its 6x2 Jacobian with respect to the Unit3 ``d``."""
    jac = np.zeros((6, 2))
    jac[3:, :] = direction.basis()
    xi = np.zeros(6)
    xi[3:] = direction.point3()
    return xi, jac


def twist_and_jacobian(model: JointType, values: gtsam.Values, key: int) -> tuple[np.ndarray, np.ndarray]:
    """The reference-frame twist stored under ``key`` for ``model``, and d xi / d (that variable)."""
    if model == JointType.REVOLUTE:
        return twist_from_joint_frame(values.atPose3(key))
    if model == JointType.PRISMATIC:
        return twist_from_direction(values.atUnit3(key))
    return np.asarray(values.atVector(key)), np.eye(6)


def joint_parameter_value(model: JointType, xi_ref: np.ndarray):
    """The graph variable that represents the (normalised, reference-frame) twist ``xi_ref``."""
    xi_ref = np.asarray(xi_ref, dtype=float)
    if model == JointType.REVOLUTE:
        xi, _ = normalize_twist(xi_ref, JointType.REVOLUTE)
        s = xi[:3]
        q = np.cross(s, xi[3:])  # the point of the axis closest to the origin of B
        return gtsam.Pose3(_rotation_with_z(s), q)
    if model == JointType.PRISMATIC:
        return gtsam.Unit3(xi_ref[3:])
    return xi_ref / np.linalg.norm(xi_ref)


def _rotation_with_z(z: np.ndarray) -> gtsam.Rot3:
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return gtsam.Rot3(np.column_stack([x, np.cross(z, x), z]))


def insert_joint_parameter(values: gtsam.Values, key: int, model: JointType, xi_ref: np.ndarray) -> None:
    value = joint_parameter_value(model, xi_ref)
    if model == JointType.SCREW:
        values.insert(key, np.asarray(value))
    else:
        values.insert(key, value)


def read_twist(model: JointType, values: gtsam.Values, key: int) -> np.ndarray:
    return twist_and_jacobian(model, values, key)[0]


def _joint_frame_gauge_error(anchor: gtsam.Pose3, this: gtsam.CustomFactor, values: gtsam.Values, jacobians):
    local = anchor.between(values.atPose3(this.keys()[0]))
    xi = gtsam.Pose3.Logmap(local)
    if jacobians is not None:
        jacobians[0] = gtsam.Pose3.LogmapDerivative(xi)[[2, 5], :]
    return xi[[2, 5]]


def joint_frame_gauge_factor(key: int, anchor: gtsam.Pose3) -> gtsam.CustomFactor:
    """Fixes the hinge frame's free spin about, and slide along, its own axis (relative to ``anchor``).

    Residual: the z-rotation and z-translation components of ``Log(anchor^-1 T_B_J)``; Jacobian:
    rows 2 and 5 of ``Jr^-1``. Neither component changes the hinge twist.
    """
    noise = gtsam.noiseModel.Isotropic.Sigma(2, JOINT_FRAME_GAUGE_SIGMA)
    return gtsam.CustomFactor(noise, [key], partial(_joint_frame_gauge_error, anchor))


def _twist_prior_error(model: JointType, xi_tilde: np.ndarray, this, values, jacobians):
    xi, jac = twist_and_jacobian(model, values, this.keys()[0])
    if jacobians is not None:
        jacobians[0] = jac
    return xi - xi_tilde


def twist_prior_factor(model: JointType, key: int, xi_tilde_ref: np.ndarray, noise) -> gtsam.CustomFactor:
    """A prior ``xi(parameters) - xi_tilde`` on the twist, whatever its parametrisation."""
    return gtsam.CustomFactor(noise, [key], partial(_twist_prior_error, model, np.asarray(xi_tilde_ref, float).copy()))
