"""Kinematic factors: the measured end-effector (grasp) pose is a noisy measurement of the part pose.

Two kinds of measurement:

* a full pose ``Z_k = T_world_ee`` (from joint encoders through forward kinematics, or a 6-D tracker):
  GTSAM's own ``PriorFactorPose3`` on ``T_world_A_k``, residual ``Log(Z_k^-1 T_world_A_k)``
  (rotation first), as in the paper;
* a position only ``z_k = p_world_ee`` (a grasp that lets the handle pivot, a marker track):
  :func:`position_measurement_factor`, residual ``t(T_world_A_k) - z_k`` in the world frame, with
  Jacobian ``[0_3x3, R_world_A]`` under GTSAM's right perturbation.

Both use :func:`kinematic_noise`, a Gaussian with the sensor's standard deviations wrapped in a Huber
kernel whose threshold is the 99 % quantile of the chi distribution of the residual's dimension, so
that measurements consistent with the noise model are weighted exactly as Gaussian ones and only
outliers (a slip, a tracking glitch) lose weight.
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

from screwgraph.estimation.chi_square import chi2_quantile

#: Probability mass of inliers that the Huber kernel leaves untouched.
HUBER_INLIER_QUANTILE = 0.99


def kinematic_noise(sigma_position_m: float, sigma_rotation_rad, robust: bool = True):
    """The noise model of a pose (``sigma_rotation_rad`` given) or position-only measurement.

    ``sigma_rotation_rad``: one number, or three about the measured frame's x, y, z (the factor's
    rotation error is ``Log(T_measured^-1 T)``, in that frame).
    """
    if sigma_rotation_rad is None:
        sigmas = np.full(3, float(sigma_position_m))
    else:
        rotation = np.broadcast_to(np.asarray(sigma_rotation_rad, dtype=float), (3,))
        sigmas = np.concatenate([rotation, np.full(3, float(sigma_position_m))])
    gaussian = gtsam.noiseModel.Diagonal.Sigmas(sigmas)
    if not robust:
        return gaussian
    k = float(np.sqrt(chi2_quantile(HUBER_INLIER_QUANTILE, sigmas.size)))
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(k), gaussian)


def pose_measurement_factor(key_a: int, T_world_ee: gtsam.Pose3, noise) -> gtsam.NonlinearFactor:
    """A measured pose of the grasped part: ``PriorFactorPose3`` on ``T_world_A_k``."""
    return gtsam.PriorFactorPose3(key_a, T_world_ee, noise)


def _position_error(p_world: np.ndarray, this: gtsam.CustomFactor, values: gtsam.Values, jacobians):
    T_world_a = values.atPose3(this.keys()[0])
    if jacobians is not None:
        jac = np.zeros((3, 6))
        jac[:, 3:] = T_world_a.rotation().matrix()
        jacobians[0] = jac
    return T_world_a.translation() - p_world


def position_measurement_factor(key_a: int, p_world_ee, noise) -> gtsam.CustomFactor:
    """A measured position of the grasped part; residual ``t(T_world_A_k) - p_world_ee``."""
    p = np.asarray(p_world_ee, dtype=float).copy()
    return gtsam.CustomFactor(noise, [key_a], partial(_position_error, p))
