"""A measured trajectory of the grasped part: positions, and orientations where measured.

Frames: every pose is ``T_world_grasp`` at one instant, in the frame of the file or robot that
produced it (called "world" here). Quaternions are stored scalar-last, ``[qx, qy, qz, qw]`` (ROS
order), normalised.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """Grasp-point poses over time.

    Attributes:
        positions_world: (N, 3) positions in metres.
        quaternions_xyzw: (N, 4) unit quaternions, scalar last, or None for position-only data.
        times_s: (N,) time stamps in seconds, or None when the source has none.
        source: where the data came from (a file path or a description), for messages.
    """

    positions_world: np.ndarray
    quaternions_xyzw: np.ndarray | None = None
    times_s: np.ndarray | None = None
    source: str = "<memory>"

    def __len__(self) -> int:
        return int(self.positions_world.shape[0])

    @property
    def has_orientation(self) -> bool:
        return self.quaternions_xyzw is not None

    def pose(self, k: int) -> gtsam.Pose3:
        """The k-th pose ``T_world_grasp``; requires orientations."""
        if self.quaternions_xyzw is None:
            raise ValueError("this trajectory has positions only")
        qx, qy, qz, qw = self.quaternions_xyzw[k]
        return gtsam.Pose3(gtsam.Rot3.Quaternion(qw, qx, qy, qz), self.positions_world[k])

    def poses(self) -> list[gtsam.Pose3]:
        return [self.pose(k) for k in range(len(self))]

    def subset(self, indices) -> "Trajectory":
        """The measurements at ``indices`` (any integer index array), in that order."""
        idx = np.asarray(indices, dtype=int)
        return Trajectory(
            positions_world=self.positions_world[idx],
            quaternions_xyzw=None if self.quaternions_xyzw is None else self.quaternions_xyzw[idx],
            times_s=None if self.times_s is None else self.times_s[idx],
            source=self.source,
        )

    @staticmethod
    def from_poses(poses_world: list[gtsam.Pose3], times_s=None, source: str = "<memory>") -> "Trajectory":
        positions = np.array([p.translation() for p in poses_world], dtype=float).reshape(-1, 3)
        quats = []
        for p in poses_world:
            q = p.rotation().toQuaternion()
            quats.append([q.x(), q.y(), q.z(), q.w()])
        return Trajectory(
            positions_world=positions,
            quaternions_xyzw=np.array(quats, dtype=float).reshape(-1, 4),
            times_s=None if times_s is None else np.asarray(times_s, dtype=float),
            source=source,
        )
