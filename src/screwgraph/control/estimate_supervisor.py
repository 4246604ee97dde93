"""A supervisor on the online estimator: force a batch re-solve when the estimate keeps missing the path.

Every ``mismatch_check_every`` selected measurements, the RMS distance of the measured grasp positions
from the path the current estimate predicts is computed; above ``mismatch_rms_m`` at two checks in a
row, the estimate no longer explains the motion, and the supervisor asks the estimator for a batch
re-solve (``solve_batch``), at most each time the number of measurements has grown by half and not
beyond ``max_forced_resolve_measurements``. See ``OpeningConfig.resolve_on_mismatch`` for why.
Once more when the opening ends (:meth:`EstimateSupervisor.check_before_stop`), and once when it ends
short at the workspace's edge (:meth:`EstimateSupervisor.resolve_at_workspace_edge`).
"""

from __future__ import annotations

import numpy as np

from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.opening_schedule import path_residuals_m
from screwgraph.estimation.online_estimator import OnlineArticulationEstimator
from screwgraph.screw import JointType


def path_rms_m(xi_world: np.ndarray, positions_world: np.ndarray) -> float:
    """RMS distance of the positions (N, 3) from the path the first one travels under ``xi_world``."""
    return float(np.sqrt(np.mean(path_residuals_m(xi_world, positions_world[0], positions_world) ** 2)))


class EstimateSupervisor:
    """Call :meth:`check` after each selected measurement; it returns an event text when it re-solved."""

    def __init__(self, config: OpeningConfig):
        self.config = config
        self.forced_resolves = 0
        self._n_checked, self._n_resolved, self._mismatches = 0, 0, 0
        self._checked_stop = False
        self._checked_unreachable = False

    def check(self, estimator: OnlineArticulationEstimator) -> str | None:
        c = self.config
        n = estimator.n_measurements
        if n - self._n_checked < c.mismatch_check_every or n < 1.5 * self._n_resolved \
                or n > c.max_forced_resolve_measurements:
            return None
        self._n_checked = n
        xi = estimator.twist_world()
        if xi is None:
            return None
        rms = path_rms_m(xi, estimator.trajectory().positions_world)
        # The estimator re-selects the type every few measurements and sometimes corrects itself; only
        # a mismatch that survives one more check is worth a re-solve.
        self._mismatches = self._mismatches + 1 if rms > c.mismatch_rms_m else 0
        if self._mismatches < 2:
            return None
        estimator.solve_batch()
        self._n_resolved, self._mismatches = n, 0
        self.forced_resolves += 1
        return f"re-solve: the estimate misses the path by {1000 * rms:.1f} mm RMS"

    def check_before_stop(self, estimator: OnlineArticulationEstimator, xi_world: np.ndarray) -> str | None:
        """Before the opening ends (the schedule's limit or an end stop), check once that the estimate
        explains the path; returns an event text when a re-solve changed the joint type (open on).

        A prismatic estimate of a door's arc runs its schedule to ``open_limit_m`` along the chord and
        stops short of the opening (measured: a right door at 59 deg of 60 with its revolute iSAM2 in a
        poor minimum, a top flap at 55 deg). If the measured path misses ``xi_world`` (the twist the
        controller followed) by more than ``stop_check_rms_m``, the estimator re-solves in batch. (The
        threshold is well above ``mismatch_rms_m``: a chord misses a door's arc by centimetres, while a
        re-solve of a revolute estimate that missed by 2.3 mm once returned prismatic, measured on a
        right door with the wrong prior.) Likewise an estimate whose type has a probability below
        ``stop_check_probability``, whatever its miss: a chord misses a short arc by millimetres. With
        ``close_after_opening`` the schedule ends when the front is closed again: nothing to check then.
        """
        c = self.config
        if self._checked_stop or not c.resolve_on_mismatch or c.close_after_opening:
            return None
        self._checked_stop = True
        before = estimator.estimate(covariance=False)
        if before is None or before.joint_type is JointType.RIGID:
            return None
        rms = path_rms_m(xi_world, estimator.trajectory().positions_world)
        sure = (before.type_probabilities or {}).get(before.joint_type, 1.0)
        if rms <= c.stop_check_rms_m and sure >= c.stop_check_probability:
            return None
        after = estimator.solve_batch()
        if after.joint_type is before.joint_type:
            return None
        why = f"missed the path by {1000 * rms:.1f} mm RMS" if rms > c.stop_check_rms_m else \
            f"had a probability of only {sure:.2f}"
        return (f"re-solve before stopping: the {before.joint_type.value} estimate {why}; "
                f"{after.joint_type.value} now, opening on")

    def resolve_at_workspace_edge(self, estimator: OnlineArticulationEstimator) -> str | None:
        """When the opening ends ``unreachable``, re-solve once in batch, so that what comes next (a second
        stance, a push: :mod:`screwgraph.trials.restand_step`) plans with a solve of every measurement rather
        than iSAM2's state; returns an event text when the joint type changed.

        Campaign seed 16 #254: a top flap whose handle was 12 cm from its hinge went 38 deg open, back to
        17 deg while probing, and stalled at the arm's reach; the online estimate then said prismatic at
        probability 1, a batch solve of the same 142 measurements revolute at 1 (the true axis within 1 deg),
        and the second stance, planned for the slide, stayed where it stood.
        """
        if self._checked_unreachable or not self.config.resolve_on_mismatch or estimator.n_measurements < 3:
            return None
        self._checked_unreachable = True
        before = estimator.estimate(covariance=False)
        after = estimator.solve_batch()
        if before is None or after.joint_type is before.joint_type:
            return None
        return (f"re-solve at the workspace's edge: the {before.joint_type.value} estimate is "
                f"{after.joint_type.value} now")
