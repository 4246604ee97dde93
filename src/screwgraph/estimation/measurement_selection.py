"""Measurement selection: which of the control loop's poses enter the graph.

The paper adds a kinematic measurement whenever the grasp has moved ``2 mm`` or turned ``0.5
degrees`` since the last one it added; poses in between carry little new information and would
only grow the graph. The first pose is always taken.
"""

from __future__ import annotations

import gtsam
import numpy as np

from screwgraph.errors import InputError


class MeasurementSelector:
    """Accepts a pose when it is far enough (translation or rotation) from the last accepted one."""

    def __init__(self, min_distance_m: float = 0.002, min_angle_rad: float = float(np.deg2rad(0.5))):
        if not (min_distance_m >= 0.0 and min_angle_rad >= 0.0):
            raise InputError(f"selection thresholds must be non-negative; got {min_distance_m}, {min_angle_rad}")
        self.min_distance_m = float(min_distance_m)
        self.min_angle_rad = float(min_angle_rad)
        self._last_position: np.ndarray | None = None
        self._last_rotation: gtsam.Rot3 | None = None

    def accept(self, p_world: np.ndarray, R_world: gtsam.Rot3 | None = None) -> bool:
        """True if this pose should become a measurement (and remember it as the last one)."""
        p_world = np.asarray(p_world, dtype=float)
        if self._last_position is not None:
            moved = np.linalg.norm(p_world - self._last_position) >= self.min_distance_m
            turned = R_world is not None and self._last_rotation is not None and (
                np.linalg.norm(gtsam.Rot3.Logmap(self._last_rotation.between(R_world))) >= self.min_angle_rad
            )
            if not (moved or turned):
                return False
        self._last_position, self._last_rotation = p_world, R_world
        return True


class MeasurementIntake:
    """How an estimator takes measured poses or positions: the input checks and the selection above, shared by
    the in-process and the background online estimators.

    A subclass sets ``selector`` (a :class:`MeasurementSelector`) and ``position_only``, and implements
    ``_take(p_world, t, q_xyzw)`` for each selected measurement (``q_xyzw`` None for a position).
    """

    selector: MeasurementSelector
    position_only: bool

    def add_pose(self, T_world_ee: gtsam.Pose3, t: float | None = None) -> bool:
        """Offer one measured grasp pose; True if it was selected (and given to the estimator)."""
        if self.position_only:
            raise InputError("this estimator was created for positions only; call add_position")
        p = np.asarray(T_world_ee.translation(), dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(T_world_ee.rotation().matrix()))):
            raise InputError(f"non-finite pose offered to the online estimator: {T_world_ee}")
        if not self.selector.accept(p, T_world_ee.rotation()):
            return False
        q = T_world_ee.rotation().toQuaternion()
        return self._take(p, t, (q.x(), q.y(), q.z(), q.w()))

    def add_position(self, p_world_ee, t: float | None = None) -> bool:
        """Offer one measured grasp position (position-only estimator)."""
        if not self.position_only:
            raise InputError("this estimator expects full poses; call add_pose or create it with position_only=True")
        p = np.asarray(p_world_ee, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            raise InputError(f"non-finite position offered to the online estimator: {p}")
        if not self.selector.accept(p):
            return False
        return self._take(p, t, None)

    def _take(self, p_world: np.ndarray, t: float | None, q_xyzw) -> bool:
        raise NotImplementedError
