"""The twist an opening cycle follows, and the units its schedule runs in.

Paper ("Online Motion Generation"): the robot follows the *latest* estimate ``xi``. Before the estimator
has one, or while it says rigid (nothing has moved enough to tell), the opening needs a guess to move at
all, and the guess it follows is named by its source: ``prior`` (the starting guess's twist), ``pull_back``
(no prior: straight back along the handle normal, :func:`~screwgraph.control.prior_source.pull_back_twist_world`)
or ``explored`` (a translation along the direction that exploration found the grasp to follow).

The estimator orients ``theta`` from its first measurement towards the farthest one, i.e. opening, but on
a short arc that orientation can flip; a set point that followed a flipped estimate would push the front
shut, so once the grasp has moved the estimate is turned to agree with the measured motion.

After an exploration the estimate rests on the probe's centimetre of motion, and there it can point
anywhere: on campaign seed 12, #227 (a slider; the probe found its true direction to 1 deg), the estimate
that followed was a hinge whose axis jumped from cycle to cycle and then a slide tilted 16 deg upwards;
the grasp gained nothing for 1.2 s, the next exploration found nothing, and the trial ended
``no_motion``. So the explored direction stays the guess while the estimate's direction at the grasp
disagrees with it by more than :data:`EXPLORED_AGREEMENT_DEG`, until the grasp has moved
:data:`EXPLORED_TRUST_M` from where the exploration ended.
"""

from __future__ import annotations

import numpy as np

from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.opening_schedule import hinge_lever_m, measured_progress, twist_joint_type
from screwgraph.control.prior_source import PriorGuess, pull_back_twist_world
from screwgraph.estimation.online_estimator import OnlineArticulationEstimator
from screwgraph.screw import JointType, point_velocity

#: Only beyond this TCP displacement from the grasp does the measured motion say which way is opening.
ORIENTATION_CHECK_M = 0.01
#: After an exploration, an estimate whose direction at the grasp is farther than this from the explored
#: direction is not followed ...
EXPLORED_AGREEMENT_DEG = 30.0
#: ... until the grasp has moved this far from where the exploration ended.
EXPLORED_TRUST_M = 0.03
#: Two twists differ when their joint types do, or their directions at the grasp by more than this.
DIFFERENT_DIRECTION_DEG = 30.0


class TwistChoice:
    """The estimator's twist, oriented to open; the fallback guess before an estimate or while it says rigid.

    Args:
        fallback_twist: the guess to follow without an estimate (spatial twist, world frame).
        fallback_source: its name (``prior``, ``pull_back``, ``explored``).
    """

    def __init__(self, fallback_twist: np.ndarray, fallback_source: str):
        self.fallback_twist, self.fallback_source = fallback_twist, fallback_source
        #: Where the grasp was when the exploration ended (``explored`` fallback only).
        self.explored_from: np.ndarray | None = None

    @classmethod
    def from_prior(cls, prior: PriorGuess | None, T_world_handle: np.ndarray) -> TwistChoice:
        """The starting guess's twist if it has one, else the pull-back along the handle normal."""
        prior_twist = None if prior is None else prior.twist_world
        fallback = pull_back_twist_world(T_world_handle) if prior_twist is None else prior_twist
        return cls(fallback, "prior" if prior is not None and prior.prior is not None else "pull_back")

    def follow_explored(self, direction_world: np.ndarray, p_world_from: np.ndarray) -> None:
        """Fall back to a translation along ``direction_world`` (unit), the direction exploration found
        free, with the grasp at ``p_world_from`` when the exploration ended."""
        self.fallback_twist, self.fallback_source = np.concatenate([np.zeros(3), direction_world]), "explored"
        self.explored_from = np.array(p_world_from, dtype=float)

    def choose(self, estimator: OnlineArticulationEstimator, T_world_grasp0: np.ndarray,
               T_world_grasp: np.ndarray) -> tuple[np.ndarray, str]:
        """The twist to follow now and its source (``estimate`` or the fallback's), given the grasp pose
        when the opening started (``T_world_grasp0``) and the measured one."""
        xi = estimator.twist_world()
        if xi is None or twist_joint_type(xi) is JointType.RIGID:
            return self.fallback_twist, self.fallback_source
        if np.linalg.norm(T_world_grasp[:3, 3] - T_world_grasp0[:3, 3]) > ORIENTATION_CHECK_M and \
                measured_progress(xi, T_world_grasp0, T_world_grasp) < 0.0:
            xi = -xi
        if self._estimate_contradicts_exploration(xi, T_world_grasp[:3, 3]):
            return self.fallback_twist, self.fallback_source
        return xi, "estimate"

    def _estimate_contradicts_exploration(self, xi: np.ndarray, p_world: np.ndarray) -> bool:
        """After an exploration, before the grasp has moved ``EXPLORED_TRUST_M``: does the estimate's direction
        at the grasp disagree with the explored one by more than ``EXPLORED_AGREEMENT_DEG``?"""
        if self.fallback_source != "explored" or self.explored_from is None:
            return False
        if np.linalg.norm(p_world - self.explored_from) >= EXPLORED_TRUST_M:
            return False
        return directions_disagree(point_velocity(xi, p_world), self.fallback_twist[3:], EXPLORED_AGREEMENT_DEG)


def directions_disagree(v_a: np.ndarray, v_b: np.ndarray, max_angle_deg: float) -> bool:
    """Whether two velocities point more than ``max_angle_deg`` apart (a zero one agrees with nothing)."""
    norms = float(np.linalg.norm(v_a) * np.linalg.norm(v_b))
    return norms == 0.0 or float(v_a @ v_b) / norms < np.cos(np.deg2rad(max_angle_deg))


def twist_directions_differ(xi_a: np.ndarray, xi_b: np.ndarray, p_world: np.ndarray) -> bool:
    """Whether the grasp at ``p_world`` would follow different paths: the types differ, or the directions of
    its velocity under the two twists by more than :data:`DIFFERENT_DIRECTION_DEG`."""
    if twist_joint_type(xi_a) is not twist_joint_type(xi_b):
        return True
    return directions_disagree(point_velocity(xi_a, p_world), point_velocity(xi_b, p_world), DIFFERENT_DIRECTION_DEG)


def schedule_units(xi_world: np.ndarray, p_world: np.ndarray, config: OpeningConfig) -> tuple[float, float, float]:
    """(g_v, limit, max_lead) of the schedule for twist ``xi_world`` in its own unit (rad or m).

    The settings are TCP speeds and distances; about a hinge they become angles at the lever of the grasp
    point ``p_world``, which is kept long enough that ``g_v`` stays within ``max_rate_rad_s``.
    """
    c = config
    if twist_joint_type(xi_world) is JointType.PRISMATIC:
        return c.tcp_speed_m_s, c.open_limit_m, c.max_lead_m
    lever = max(hinge_lever_m(xi_world, p_world), c.tcp_speed_m_s / c.max_rate_rad_s)
    return c.tcp_speed_m_s / lever, c.open_limit_rad, c.max_lead_m / lever
