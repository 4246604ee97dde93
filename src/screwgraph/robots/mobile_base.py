"""The wheeled platform the iiwa stands on in mobile mode: where the arm is mounted and the platform's footprint.

KUKA sells the iiwa on wheeled platforms (the KMR iiwa mounts it about 0.7 m up). Measured here (the
reach study in docs/simulation.md, "The robot chooses where to stand"): with the arm's base on the floor,
front-facing handles are graspable with their pre-grasp from 0.2 to 1.1 m high; 0.3 m up, from 0.2 to
1.4 m; 0.5 m up, from 0.35 to 1.5 m. The platform here mounts the arm :data:`MOBILE_BASE` ``height_m`` =
0.3 m up, which covers the 0.2-1.4 m of most cabinets and appliances; a KMR's 0.7 m was not measured and
would lose the lowest handles.

**The lift.** One mounting height cannot open every flap: replayed on campaign seed 4 (docs/simulation.md,
"Why a lift"), the true paths of the failed bottom flaps (handles 0.25-0.44 m high) are inside the
workspace only with the arm's base at 0-0.05 m, and those of the high top flaps (1.1-1.23 m) only at
0.45-0.9 m. So the platform has a lifting column, as some mobile manipulators do (the KMR does not): the
arm's base goes to one of :data:`MOBILE_BASE` ``lift_heights_m`` (0.02, 0.3 or 0.75 m), chosen with the
base pose before the approach and held while opening. ``height_m`` is where it travels and starts.

The platform is a static box in the simulation (its drive is not simulated: the base is put at the
chosen pose before the approach and stays still while opening, the paper's set-up). Frames: the arm's
base frame, x forward; the box spans ``back_m`` behind the arm's base to ``front_m`` in front of it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MobileBase:
    """A box platform with a lift: the arm's mounting heights and the footprint around the arm's base (m)."""

    height_m: float = 0.3
    #: The heights the lift puts the arm's base at (m): the base placement tries each.
    lift_heights_m: tuple[float, ...] = (0.02, 0.3, 0.75)
    back_m: float = 0.55
    front_m: float = 0.15
    half_width_m: float = 0.3
    rgba: tuple[float, float, float, float] = (0.25, 0.27, 0.3, 1.0)


MOBILE_BASE = MobileBase()
