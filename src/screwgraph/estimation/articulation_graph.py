"""The articulation factor graph of one joint model (paper, "Factor Graph Formulation").

Variables: the twist ``xi`` (in the frame of the static part B), the static part's pose
``T_world_B``, and per measurement k the part pose ``T_world_A_k`` and the angle ``theta_k``.

Factors, for measurements ``Z_0 .. Z_{N-1}``:

* kinematic factor on every ``T_world_A_k`` (``kinematic_factor``);
* articulation factor ``Log(Exp(xi theta_k)^-1 T_world_B^-1 T_world_A_k)`` for k >= 1
  (``articulation_factor``); for k = 0 the angle is fixed, ``theta_0 = 0``, so the factor reduces to
  a ``BetweenFactorPose3(B, A_0, identity)`` and no ``theta_0`` variable exists;
* the twist is stored as the joint model's parameters (``joint_parameters``): a hinge frame, a
  direction, or (paper's model) a free 6-vector with its scale gauge (``gauge_factor``);
* optionally the affordance factor ``xi - xi_tilde`` (``affordance_factor``);
* a very weak prior on ``xi`` (sigma 10) that keeps the normal equations regular while the data do
  not yet determine every direction of ``xi`` (two positions fix no axis); it moves a converged
  estimate by less than 1e-6 of its uncertainty;
* position-only data: a prior on the rotation of ``T_world_B``, which is otherwise a gauge freedom
  (rotating B and counter-rotating ``xi`` leaves every position unchanged).

``T_world_B`` is a latent variable estimated from *all* measurements; it is not the first measured
pose, so the noise of the first pose is averaged out like that of any other.

Articulation factors use a standard deviation ``model_sigma_ratio`` times the measurement's, so the
estimate is, to within that ratio, the maximum-likelihood screw motion through the measurements.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import A, B, T, X

from screwgraph.estimation.factors.articulation_factor import articulation_factor
from screwgraph.estimation.factors.gauge_factor import screw_gauge_factor
from screwgraph.estimation.factors.kinematic_factor import (
    kinematic_noise,
    pose_measurement_factor,
    position_measurement_factor,
)
from screwgraph.estimation.joint_parameters import (
    joint_frame_gauge_factor,
    joint_parameter_value,
)
from screwgraph.noise_profile import MeasurementNoise
from screwgraph.screw import JointType
from screwgraph.trajectory import Trajectory

KEY_XI = X(0)
KEY_REF = B(0)
REGULARISER_SIGMA = 10.0
#: Standard deviation (rad) of the position-only gauge prior on the rotation of T_world_B.
ROTATION_GAUGE_SIGMA = 0.1
#: The free parameters of each joint model besides the angles and the reference pose.
MODEL_DOF = {JointType.REVOLUTE: 4, JointType.PRISMATIC: 2, JointType.SCREW: 5}
JOINT_MODELS = tuple(MODEL_DOF)


def key_part(k: int) -> int:
    return A(k)


def key_theta(k: int) -> int:
    return T(k)


@dataclass(frozen=True)
class GraphSettings:
    """How measurements enter the graph."""

    noise: MeasurementNoise
    position_only: bool
    robust: bool = True
    model_sigma_ratio: float = 0.1

    def kinematic_noise(self):
        return _kinematic_noise(self)

    def articulation_noise(self):
        return _articulation_noise(self)


# Noise models are immutable; building them (the Huber threshold needs a chi-square quantile) costs more
# than an incremental update, so each settings value builds them once.
@functools.lru_cache(maxsize=64)
def _kinematic_noise(settings: GraphSettings):
    rot = None if settings.position_only else settings.noise.sigma_rotation_rad
    return kinematic_noise(settings.noise.sigma_position_m, rot, settings.robust)


@functools.lru_cache(maxsize=64)
def _articulation_noise(settings: GraphSettings):
    r = settings.model_sigma_ratio
    # The model's constraint is tight about every axis: a tenth of the smallest measurement sigma.
    rotation = float(np.min(settings.noise.rotation_sigmas_rad))
    sigmas = np.r_[np.full(3, rotation * r), np.full(3, settings.noise.sigma_position_m * r)]
    return gtsam.noiseModel.Diagonal.Sigmas(sigmas)


def measurement_factor(settings: GraphSettings, trajectory: Trajectory, k: int, noise=None, key: int | None = None):
    """The kinematic factor of measurement k on ``T_world_A_k`` (or on the pose ``key``)."""
    noise = settings.kinematic_noise() if noise is None else noise
    key = key_part(k) if key is None else key
    if settings.position_only:
        return position_measurement_factor(key, trajectory.positions_world[k], noise)
    return pose_measurement_factor(key, trajectory.pose(k), noise)


def data_factors(model: JointType, settings: GraphSettings, trajectory: Trajectory, indices) -> gtsam.NonlinearFactorGraph:
    """Kinematic and articulation factors of the measurements ``indices`` (0 must come first)."""
    graph = gtsam.NonlinearFactorGraph()
    kin, art = settings.kinematic_noise(), settings.articulation_noise()
    for k in indices:
        graph.add(measurement_factor(settings, trajectory, k, kin))
        if k == 0:
            graph.add(gtsam.BetweenFactorPose3(KEY_REF, key_part(0), gtsam.Pose3(), art))
        else:
            graph.add(articulation_factor(KEY_XI, key_theta(k), KEY_REF, key_part(k), art, model))
    return graph


def rotation_gauge_prior(T_world_ref_init: gtsam.Pose3) -> gtsam.NonlinearFactor:
    """Position-only data: pins the otherwise free rotation of ``T_world_B`` (translation left free)."""
    sigmas = np.r_[np.full(3, ROTATION_GAUGE_SIGMA), np.full(3, 1e3)]
    return gtsam.PriorFactorPose3(KEY_REF, T_world_ref_init, gtsam.noiseModel.Diagonal.Sigmas(sigmas))


def model_factors(
    model: JointType,
    settings: GraphSettings,
    xi_center_ref: np.ndarray,
    T_world_ref_init: gtsam.Pose3,
    affordance: gtsam.NonlinearFactor | None = None,
) -> gtsam.NonlinearFactorGraph:
    """Gauge fixes, the weak regulariser centred on ``xi_center_ref``, the optional affordance factor."""
    graph = gtsam.NonlinearFactorGraph()
    center = joint_parameter_value(model, xi_center_ref)
    if model == JointType.REVOLUTE:
        graph.add(joint_frame_gauge_factor(KEY_XI, center))
        graph.add(gtsam.PriorFactorPose3(KEY_XI, center, gtsam.noiseModel.Isotropic.Sigma(6, REGULARISER_SIGMA)))
    elif model == JointType.PRISMATIC:
        graph.add(gtsam.PriorFactorUnit3(KEY_XI, center, gtsam.noiseModel.Isotropic.Sigma(2, REGULARISER_SIGMA)))
    else:
        graph.add(screw_gauge_factor(KEY_XI))
        graph.add(gtsam.PriorFactorVector(KEY_XI, center, gtsam.noiseModel.Isotropic.Sigma(6, REGULARISER_SIGMA)))
    if affordance is not None:
        graph.add(affordance)
    if settings.position_only:
        graph.add(rotation_gauge_prior(T_world_ref_init))
    return graph


def predicted_part_pose(T_world_ref: gtsam.Pose3, xi_ref: np.ndarray, theta: float) -> gtsam.Pose3:
    """``T_world_B Exp(xi theta)``: where the model puts the part at angle theta."""
    return T_world_ref.compose(gtsam.Pose3.Expmap(xi_ref * theta))


def initial_part_pose(settings: GraphSettings, trajectory: Trajectory, k: int, T_world_ref, xi_ref, theta):
    """Initial value of ``T_world_A_k``: the measured pose, or the model's rotation at the measured position."""
    if not settings.position_only:
        return trajectory.pose(k)
    predicted = predicted_part_pose(T_world_ref, xi_ref, theta)
    return gtsam.Pose3(predicted.rotation(), trajectory.positions_world[k])


def insert_measurement_values(values, settings, trajectory, k, T_world_ref, xi_ref, theta) -> None:
    """Insert the initial ``T_world_A_k`` (and ``theta_k`` for k >= 1) into ``values``."""
    values.insert(key_part(k), initial_part_pose(settings, trajectory, k, T_world_ref, xi_ref, theta))
    if k != 0:
        values.insert(key_theta(k), float(theta))


def data_dimension(settings: GraphSettings) -> int:
    """Number of scalar observations in one measurement."""
    return 3 if settings.position_only else 6
