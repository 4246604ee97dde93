"""Joint-range and speed violations of the simulated arm, counted once per control cycle.

Both the opening (:class:`~screwgraph.trials.trial_scoring.TrialScorer`) and the camera step's look-away
motion (:mod:`~screwgraph.trials.network_prior`) move the arm, so both count with this one watch. A cycle
violates the speed limit when a joint, or its set point, moves faster than the datasheet allows: the set
point's speed catches a command that jumps even while the compliant joint itself lags behind.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from screwgraph.robots.iiwa14 import JOINT_LIMITS


@dataclass
class JointLimitWatch:
    """The counts so far; :meth:`observe` adds one control cycle."""

    limit_violations: int = 0
    """control cycles with a joint beyond its range"""
    velocity_violations: int = 0
    """control cycles with a joint (or its set point) faster than the datasheet"""
    max_speed_fraction: float = 0.0
    """the largest ``|qdot| / datasheet speed`` seen, of a joint or its set point"""

    def observe(self, q: np.ndarray, qdot: np.ndarray, q_cmd: np.ndarray, q_cmd_prev: np.ndarray, dt_s: float) -> None:
        """One cycle: measured joint angles ``q`` and rates ``qdot``, and the set point before and after it."""
        if np.any(q < JOINT_LIMITS.lower_rad) or np.any(q > JOINT_LIMITS.upper_rad):
            self.limit_violations += 1
        fraction = max(float(np.max(np.abs(qdot) / JOINT_LIMITS.velocity_rad_s)),
                       float(np.max(np.abs(q_cmd - q_cmd_prev) / dt_s / JOINT_LIMITS.velocity_rad_s)))
        self.max_speed_fraction = max(self.max_speed_fraction, fraction)
        self.velocity_violations += int(fraction > 1.0)

    def merged(self, other: JointLimitWatch) -> JointLimitWatch:
        """The counts of two watches together (counts add, the largest fraction wins)."""
        return JointLimitWatch(self.limit_violations + other.limit_violations,
                               self.velocity_violations + other.velocity_violations,
                               max(self.max_speed_fraction, other.max_speed_fraction))
