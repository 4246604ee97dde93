"""The joint ranges for a compliant arm: the measured joints, not only the set points, stay inside them.

The differential IK keeps its set points a margin ``m`` (3 deg) inside the datasheet ranges, and the
compliant arm deflects from its set point under load. When the deflection towards a range's end exceeds
the margin, the measured joint leaves the range although every set point is inside it (campaign seed 12,
#201: a heavy bottom flap loaded the wrist, and joint 6, 60-100 N m/rad soft, deflected 3.09 deg past a
set point that sat at the margin, for 13 control cycles). This limit moves the set point's bound inwards
by the measured deflection, so that the measured joint keeps ``keep_rad`` inside its range:

    q_cmd + dq <= upper - keep - d      where d = q_meas - q_cmd > 0 (deflected upwards)
    q_cmd + dq >= lower + keep - d      where d < 0

One row per joint whose deflected bound is tighter than the IK's own margin (no rows while the load is
light). Like mink's limits, a step closes ``gain`` of the remaining gap. A set point already past the
moved bound (the load grew) is walked back at no more than ``max_return`` of the speed bound per step,
so the QP stays feasible beside the velocity limit.

Usage::

    limit = DeflectionLimit(lower_rad, upper_rad, margin_rad, keep_rad, max_step_rad_s)
    limit.set_deflection(q_meas - q_cmd)        # once per control cycle
    mink.solve_ik(configuration, tasks, dt, "daqp", limits=[..., limit])
"""

from __future__ import annotations

import mink
import numpy as np
from mink.limits import Constraint

from screwgraph.errors import InputError


class DeflectionLimit(mink.Limit):
    """Keep the measured joints ``keep_rad`` inside ``[lower, upper]`` (see the module docstring).

    Args:
        lower_rad, upper_rad: the datasheet ranges (n,).
        margin_rad: the IK's own margin for its set points; rows are added only where the deflection
            needs more.
        keep_rad: the margin the measured joint keeps, in [0, margin].
        max_speed_rad_s: the IK's speed bound per joint (n,).
        gain: the fraction of the remaining gap a step may close, in (0, 1].
        max_return: the largest fraction of the speed bound a step spends walking a set point back.
    """

    def __init__(self, lower_rad: np.ndarray, upper_rad: np.ndarray, margin_rad: float, keep_rad: float,
                 max_speed_rad_s: np.ndarray, gain: float = 0.95, max_return: float = 0.5):
        self.lower = np.asarray(lower_rad, dtype=float)
        self.upper = np.asarray(upper_rad, dtype=float)
        self.max_speed = np.asarray(max_speed_rad_s, dtype=float)
        n = self.lower.shape[0]
        if self.lower.shape != (n,) or self.upper.shape != (n,) or self.max_speed.shape != (n,):
            raise InputError("DeflectionLimit needs one lower bound, upper bound and speed per joint")
        if not (np.isfinite(keep_rad) and 0.0 <= keep_rad <= margin_rad):
            raise InputError(f"the measured joints' margin must be in [0, {margin_rad!r}] rad (the IK's own), "
                             f"got {keep_rad!r}")
        if not (np.isfinite(gain) and 0.0 < gain <= 1.0):
            raise InputError(f"the deflection limit's gain must be in (0, 1], got {gain!r}")
        if not (np.isfinite(max_return) and 0.0 < max_return <= 1.0):
            raise InputError(f"the deflection limit's max_return must be in (0, 1], got {max_return!r}")
        self.margin, self.keep, self.gain, self.max_return = float(margin_rad), float(keep_rad), float(gain), \
            float(max_return)
        self.deflection = np.zeros(n)

    def set_deflection(self, deflection_rad: np.ndarray | None) -> None:
        """The measured joints minus their set points (n,), or None: no load known (no rows)."""
        if deflection_rad is None:
            self.deflection = np.zeros_like(self.lower)
            return
        d = np.asarray(deflection_rad, dtype=float)
        if d.shape != self.lower.shape or not np.all(np.isfinite(d)):
            raise InputError(f"the deflection must be {self.lower.shape[0]} finite angles (rad), got {deflection_rad!r}")
        self.deflection = d

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The set points' bounds this deflection leaves: ``(lower, upper)``, never looser than the margin."""
        d = self.deflection
        upper = self.upper - np.maximum(self.margin, self.keep + np.maximum(d, 0.0))
        lower = self.lower + np.maximum(self.margin, self.keep + np.maximum(-d, 0.0))
        return lower, upper

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> Constraint:
        q = configuration.q[:self.lower.shape[0]]
        lower, upper = self.bounds()
        back = self.max_return * self.max_speed * dt
        rows, h = [], []
        n, nv = self.lower.shape[0], configuration.model.nv
        for i in range(n):
            if self.keep + self.deflection[i] > self.margin:
                row = np.zeros(nv)
                row[i] = 1.0
                rows.append(row)
                h.append(max(self.gain * (upper[i] - q[i]), -back[i]))
            if self.keep - self.deflection[i] > self.margin:
                row = np.zeros(nv)
                row[i] = -1.0
                rows.append(row)
                h.append(max(self.gain * (q[i] - lower[i]), -back[i]))
        if not rows:
            return Constraint()
        return Constraint(G=np.array(rows), h=np.array(h))
