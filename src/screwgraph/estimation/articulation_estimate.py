"""The estimator's answer: joint type, twist, axis, angles, covariance -- and its JSON form."""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from screwgraph.screw import (
    JointType,
    closest_point_on_axis,
    screw_parameters_from_twist,
)


@dataclass(frozen=True)
class ArticulationEstimate:
    """An articulation estimate in the measurements' frame ("world").

    Attributes:
        joint_type: revolute, prismatic or rigid.
        twist_world: (6,) spatial twist ``[omega, v]``, normalised (revolute ``|omega| = 1``,
            prismatic ``omega = 0, |v| = 1``; zeros if rigid) and oriented so that theta grows from
            the first measurement towards the farthest one.
        axis_direction: (3,) unit axis (zeros if rigid).
        axis_point: (3,) the point of the axis closest to the first position; None unless revolute.
        thetas: (N,) angle (rad) or travel (m) of each fitted measurement, ``thetas[0] == 0``.
        covariance_world: (6, 6) marginal covariance of ``twist_world``, or None.
        type_probabilities: joint type -> probability (evidence and BIC rules), or None (paper rule).
        T_world_ref: the estimated pose of the grasp at theta = 0 (the static part's frame B).
        pitch: metres per radian along the axis (0 for a hinge; inf if prismatic).
    """

    joint_type: JointType
    twist_world: np.ndarray
    axis_direction: np.ndarray
    axis_point: np.ndarray | None
    thetas: np.ndarray
    covariance_world: np.ndarray | None
    type_probabilities: dict[JointType, float] | None
    T_world_ref: gtsam.Pose3
    pitch: float = 0.0
    diagnostics: dict = field(default_factory=dict)

    @property
    def n_measurements(self) -> int:
        return int(self.thetas.size)

    def to_json_dict(self, thetas=None) -> dict:
        """The stable JSON object of ``screwgraph estimate --json`` (see docs/cli.md)."""
        thetas = self.thetas if thetas is None else np.asarray(thetas)
        return {
            "joint_type": self.joint_type.value,
            "axis_direction": _list(self.axis_direction),
            "axis_point": None if self.axis_point is None else _list(self.axis_point),
            "twist": _list(self.twist_world),
            "theta": _list(thetas),
            "theta_unit": "m" if self.joint_type is JointType.PRISMATIC else "rad",
            "n_measurements": int(thetas.size),
            "covariance": None if self.covariance_world is None else [_list(r) for r in self.covariance_world],
            "type_probabilities": None if self.type_probabilities is None
            else {joint_type.value: float(p) for joint_type, p in self.type_probabilities.items()},
        }


def _list(x) -> list[float]:
    return [float(v) for v in np.asarray(x, dtype=float).ravel()]


def estimate_from_twist(
    joint_type: JointType,
    xi_world: np.ndarray,
    thetas: np.ndarray,
    T_world_ref: gtsam.Pose3,
    first_position: np.ndarray,
    covariance_world: np.ndarray | None = None,
    type_probabilities: dict[JointType, float] | None = None,
    diagnostics: dict | None = None,
    far_index: int | None = None,
) -> ArticulationEstimate:
    """Normalise and orient a fitted twist (any scale, any sign) into an :class:`ArticulationEstimate`.

    Oriented so that theta is positive at measurement ``far_index`` (the one farthest from the first, as the
    CLI's JSON promises), or where it is largest in size when that is None or its theta is 0.
    """
    xi = np.asarray(xi_world, dtype=float)
    thetas = np.asarray(thetas, dtype=float)
    if joint_type is JointType.RIGID:
        return ArticulationEstimate(joint_type, np.zeros(6), np.zeros(3), None, np.zeros_like(thetas), None,
                                    type_probabilities, T_world_ref, 0.0, diagnostics or {})
    if joint_type is JointType.PRISMATIC:
        scale = np.linalg.norm(xi[3:])
        xi = np.r_[np.zeros(3), xi[3:] / scale]
    else:
        scale = np.linalg.norm(xi[:3])
        xi = xi / scale
    thetas = thetas * scale
    far = int(np.argmax(np.abs(thetas))) if thetas.size else 0
    if far_index is not None and thetas.size and thetas[far_index] != 0.0:
        far = far_index
    if thetas.size and thetas[far] < 0:
        xi, thetas = -xi, -thetas
    cov = None if covariance_world is None else covariance_world / scale**2
    params = screw_parameters_from_twist(xi, omega_zero_tol=0.0) if joint_type is JointType.REVOLUTE else None
    axis_dir = params.axis_direction if params is not None else xi[3:]
    axis_point = closest_point_on_axis(params, first_position) if params is not None else None
    pitch = params.pitch if params is not None else float("inf")
    return ArticulationEstimate(joint_type, xi, axis_dir, axis_point, thetas, cov, type_probabilities,
                                T_world_ref, pitch, diagnostics or {})
