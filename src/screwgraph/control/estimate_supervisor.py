"""A supervisor on the online estimator: force a batch re-solve when the estimate keeps missing the path.

Every ``mismatch_check_every`` selected measurements, the RMS distance of the measured grasp positions
from the path the current estimate predicts is computed; above ``mismatch_rms_m`` at two checks in a
row, the estimate no longer explains the motion, and the supervisor asks the estimator for a batch
re-solve (``solve_batch``), at most each time the number of measurements has grown by half and not
beyond ``max_forced_resolve_measurements``. See ``OpeningConfig.resolve_on_mismatch`` for why.
"""

from __future__ import annotations

import numpy as np

from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.opening_schedule import path_residuals_m
from screwgraph.online_estimator import OnlineArticulationEstimator


class EstimateSupervisor:
    """Call :meth:`check` after each selected measurement; it returns an event text when it re-solved."""

    def __init__(self, config: OpeningConfig):
        self.config = config
        self.forced_resolves = 0
        self._n_checked, self._n_resolved, self._mismatches = 0, 0, 0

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
        positions = estimator.trajectory().positions_world
        rms = float(np.sqrt(np.mean(path_residuals_m(xi, positions[0], positions) ** 2)))
        # The estimator re-selects the type every few measurements and sometimes corrects itself; only
        # a mismatch that survives one more check is worth a re-solve.
        self._mismatches = self._mismatches + 1 if rms > c.mismatch_rms_m else 0
        if self._mismatches < 2:
            return None
        estimator.solve_batch()
        self._n_resolved, self._mismatches = n, 0
        self.forced_resolves += 1
        return f"re-solve: the estimate misses the path by {1000 * rms:.1f} mm RMS"
