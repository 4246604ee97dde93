"""The floor as a limit of the differential IK: every moving geom of the arm stays above the world's z = 0.

Usage::

    limit = FloorLimit(kinematics.model, kinematics.T_world_base, clearance_m=0.02)
    mink.solve_ik(configuration, tasks, dt, "daqp", limits=[..., limit])

Each moving geom's lowest point is the lowest point of its surface along the world's up direction (exact
for the iiwa's capsules and the gripper's boxes:
:func:`~screwgraph.control.robot_kinematics.support_points_against`; before, the lowest corner of its
bounding box, which lay up to 4 cm below a link's capsule); for the geoms whose lowest point lies within
``detection_m`` of the clearance height, one row of ``G dq <= h`` keeps it from sinking below it:

    -(u^T J_p(q)) dq <= gain (z(q) - clearance)

with ``u`` the world's up direction in the base frame, ``J_p`` the point's translational Jacobian and
``z`` its height above the floor. Like mink's own limits, the bound shrinks as the point approaches the
clearance height (``gain`` of the remaining gap per step), so the arm slows down onto it. Geoms of the
fixed base (whose Jacobian is zero) are left out: a base mounted lower than the clearance would otherwise
make the QP infeasible.

Why: the iiwa on the mobile base stands with its base 2 cm above the floor for low fronts. Opening a low
bottom flap turns the gripper under the flap, and the forearm and wrist (links 5 and 6) met the floor: the
trial stopped at 38-45 deg as if at an end stop (campaign seed 5, trials 75, 93 and 105).
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np
from mink.limits import Constraint

from screwgraph.control.robot_kinematics import support_points_against
from screwgraph.errors import InputError

#: Geoms whose height rate (per rad) is below this cannot be moved off the floor by the joints.
_FIXED_JACOBIAN = 1e-9


class FloorLimit(mink.Limit):
    """Keep the arm's moving geoms ``clearance_m`` above the world's z = 0 (see the module docstring).

    Args:
        model: the robot-only kinematics model (its world is the robot's base).
        T_world_base: the base's pose in the world (4x4): where the floor is, seen from the base.
        clearance_m: the height above the floor the geoms keep.
        detection_m: only geoms whose lowest point is within this of the clearance height get a row.
        gain: the fraction of the remaining gap a step may close, in (0, 1].
    """

    def __init__(self, model: mujoco.MjModel, T_world_base: np.ndarray, clearance_m: float = 0.02,
                 detection_m: float = 0.15, gain: float = 0.5):
        if not (np.isfinite(clearance_m) and clearance_m >= 0.0):
            raise InputError(f"the floor clearance must be finite and >= 0 m, got {clearance_m!r}")
        if not (np.isfinite(detection_m) and detection_m > 0.0):
            raise InputError(f"the floor detection distance must be a positive number of metres, got {detection_m!r}")
        if not (np.isfinite(gain) and 0.0 < gain <= 1.0):
            raise InputError(f"the floor limit's gain must be in (0, 1], got {gain!r}")
        self.model = model
        T = np.asarray(T_world_base, dtype=float)
        self.up_base = T[:3, :3].T @ np.array([0.0, 0.0, 1.0])
        self.base_height_m = float(T[2, 3])
        self.clearance_m, self.detection_m, self.gain = float(clearance_m), float(detection_m), float(gain)
        self._geoms = np.arange(model.ngeom)
        self._jacp = np.zeros((3, model.nv))

    def lowest_points(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Each geom's lowest surface point in the base frame (n, 3) and its height above the floor (n,)."""
        corner = support_points_against(self.model, data, self.up_base, self._geoms)
        return corner, corner @ self.up_base + self.base_height_m

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> Constraint:
        del dt  # a position limit, like mink's ConfigurationLimit
        data = configuration.data
        corner, height = self.lowest_points(data)
        rows, bounds = [], []
        for g in np.flatnonzero(height < self.clearance_m + self.detection_m):
            mujoco.mj_jac(self.model, data, self._jacp, None, corner[g], int(self.model.geom_bodyid[g]))
            up_rate = self.up_base @ self._jacp
            if np.linalg.norm(up_rate) < _FIXED_JACOBIAN:
                continue
            rows.append(-up_rate)
            bounds.append(self.gain * (height[g] - self.clearance_m))
        if not rows:
            return Constraint()
        return Constraint(G=np.array(rows), h=np.array(bounds))
