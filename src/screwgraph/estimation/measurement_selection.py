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
