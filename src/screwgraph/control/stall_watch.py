"""Stall detection for the opening: has the grasp stopped gaining ground, and what does that mean?

The anchored schedule keeps the set point at most ``max_lead`` ahead of the measured progress, so a
front that resists does not wind the set point up: the opening simply stops gaining. What a stall means
depends on how far the grasp got and which way the schedule runs:

* ``explore``: little moved along the guess (less than ``explore_below_m``) while the set point leads
  (see ``OpeningConfig.explore``): the guess may be orthogonal to the true motion, so probe for a free direction
  (:mod:`screwgraph.control.exploration`).
* ``no_motion``: opening, and the grasp never moved ``no_motion_m`` in all: give up.
* ``end_stop``: opening, after real motion: the front is at its end stop; turn back (or stop).
* ``closed``: closing again, and the front stopped: it is shut.

Progress is the TCP's straight-line displacement from the grasp pose when the opening started, measured
from the encoders like everything else; it needs no estimate, so a wrong one cannot hide a stall.
"""

from __future__ import annotations

import numpy as np

from screwgraph.control.opening_config import OpeningConfig

#: What :meth:`StallWatch.check` can report (None: carry on).
STALL_VERDICTS = ("explore", "no_motion", "end_stop", "closed")


class StallWatch:
    """The best displacement so far and when it was reached, since the grasp or the last exploration.

    Args:
        T_world_grasp0: the measured grasp pose when the opening started (displacements are from it).
        t0: the time the opening started.
        config: ``stall_*``, ``no_motion_m``, ``explore*`` settings.
    """

    def __init__(self, T_world_grasp0: np.ndarray, t0: float, config: OpeningConfig):
        self.T_world_grasp0, self.config = T_world_grasp0, config
        self.best_m, self.best_t = 0.0, t0
        #: The displacement and the grasp pose when the opening (re)started.
        self.resume_m, self.T_resume = 0.0, T_world_grasp0
        #: How long the grasp had gained nothing at the last stalled check.
        self.stalled_s = 0.0

    def displacement_m(self, T_world_grasp: np.ndarray) -> float:
        return float(np.linalg.norm(T_world_grasp[:3, 3] - self.T_world_grasp0[:3, 3]))

    def check(self, t: float, T_world_grasp: np.ndarray, direction: int, leading: bool, can_explore: bool,
              on_estimate: bool) -> str | None:
        """One of :data:`STALL_VERDICTS`, or None while the grasp gains ground or has not stalled long enough.

        ``direction`` is the schedule's (1 opening, -1 closing, 0 stopped), ``leading`` whether its set
        point leads the measured progress by half the maximum lead or more, ``can_explore`` whether
        exploration is on and explorations are left, ``on_estimate`` whether the opening follows the
        estimator's twist (not a fallback guess).
        """
        c = self.config
        displacement = self.displacement_m(T_world_grasp)
        gained = displacement - self.best_m if direction >= 0 else self.best_m - displacement
        if gained > c.stall_progress_m:
            self.best_m, self.best_t = displacement, t
            return None
        self.stalled_s = t - self.best_t
        # An estimate that has explained real motion since the (re)start is not second-guessed by probing.
        little_motion = self.best_m - self.resume_m < c.explore_below_m
        if can_explore and direction == 1 and leading and self.stalled_s >= c.explore_after_s \
                and (little_motion or not on_estimate):
            return "explore"
        if self.stalled_s < c.stall_time_s or direction == 0:
            return None
        if direction == 1 and self.best_m < c.no_motion_m:
            return "no_motion"
        if direction == 1:
            self.best_t = t  # the turned-back schedule gets its own stall time
            return "end_stop"
        return "closed"

    def resume(self, t: float, T_world_grasp: np.ndarray) -> None:
        """The opening restarts (after an exploration) from the measured grasp pose at ``t``."""
        self.best_m = self.resume_m = self.displacement_m(T_world_grasp)
        self.T_resume = np.array(T_world_grasp, dtype=float)
        self.best_t = t
