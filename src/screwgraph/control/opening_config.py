"""Settings of the opening controller (:class:`OpeningConfig`) and the arm's two joint impedances.

Compliance: the approach runs stiff (``approach_stiffness_nm_rad``, the robot's defaults) for accurate
positioning; the opening runs soft (``opening_stiffness_nm_rad``, about a third). See
:mod:`screwgraph.control.compliant_opening` for why, and :mod:`screwgraph.control.exploration` for the
probing that the ``explore*`` / ``probe_*`` settings govern.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from screwgraph.control.differential_ik import IKConfig
from screwgraph.errors import InputError

#: Rotations of the set point that follow the measured TCP instead of the plan (``OpeningConfig.free_rotation``).
FREE_ROTATIONS = ("none", "bar", "bar_and_closing")
#: The robot's default joint impedance (KUKA examples: a few hundred to a thousand N m/rad).
APPROACH_STIFFNESS_NM_RAD = (1000.0, 1000.0, 800.0, 800.0, 500.0, 300.0, 200.0)
#: Softer for the opening: see :mod:`screwgraph.control.compliant_opening`.
OPENING_STIFFNESS_NM_RAD = (400.0, 400.0, 300.0, 300.0, 150.0, 100.0, 60.0)


@dataclass(frozen=True)
class OpeningConfig:
    """Settings of the opening controller (SI units; angles in radians).

    Attributes:
        control_rate_hz: rate of the control loop (the paper's iiwa loop: 100 Hz here).
        pregrasp_distance_m: pre-grasp standoff in front of the handle, along its z (the largest IK
            reaches up to this; at least ``min_pregrasp_distance_m``, or the handle is unreachable).
        min_pregrasp_distance_m: see above; the open fingers' tips clear the bar from 4 cm.
        approach_speed_rad_s: peak TCP rotation speed moving onto the bar.
        insert_speed_m_s: peak TCP speed moving onto the bar.
        reach_tolerance_m, reach_tolerance_rad: how close the measured TCP must get to a pose.
        reach_timeout_s: extra time after a motion to get within tolerance before ``unreachable``.
        gripper_close_time_s: time given to the gripper to close (or open): at its 150 mm/s, 0.43 s from the
            full stroke onto a 2 cm bar and 0.1 s more for the full squeeze.
        grip_width_range_m: plausible gripper widths around the bar after closing; outside: grasp failed.
        approach_stiffness_nm_rad, opening_stiffness_nm_rad: joint impedance of the two stages.
        stiffen_within_rad: a soft end stop in the impedance. Within this of a datasheet range's end, a
            measured joint's stiffness rises linearly from the opening's to the approach's, reached at the
            IK's margin (``ik.limit_margin_rad``). Why: a part that pulls the grasp along (a heavy bottom
            flap falling open past the target) drags the soft wrist past its set point and into its range's
            end (campaign seed 12, #201: joint 6, 100 N m/rad, 9 deg past a set point held at the margin).
        stiffen_before_end_stop: at the first stall of a hinge after real motion, short of 80 % of
            ``open_limit_rad`` (``compliant_opening.STIFFEN_BELOW_FRACTION``), before it is taken for the
            part's end stop, the opening goes on at the approach's stiffness (about 2.5 times the opening's)
            for another ``stall_time_s``; only a second stall is the end stop. Why: a heavy top flap the
            soft arm cannot lift stalls half-way and was taken for its end stop (campaign seed 13 #98,
            ``stopped_short`` at 47 deg). Not for a slide: drawers and sliders often end before the
            schedule's turn-back (``open_limit_m``), and pressing their end stops harder risks the grasp.
        tcp_speed_m_s: speed of the grasp point along the estimated path, sets ``g_v``.
        max_rate_rad_s: cap on ``g_v`` for hinges whose axis passes close to the grasp.
        max_lead_m: the most the set point may lead the measured progress, along the path.
        open_limit_rad, open_limit_m: where the schedule turns back (hinges, slides).
        close_after_opening: close the object again after reaching the limit (the paper's reversal).
        free_rotation: which rotations of the opening's set point follow the measured TCP instead of the
            plan, as passive joints in software (``planned_rotation_fraction`` gives the per-axis split):
            ``none``; ``bar`` (about the bar axis, TCP x); or ``bar_and_closing`` (default: about TCP x
            fully, about the closing axis y except for ``closing_planned_fraction`` of the plan; the
            rotation about the approach axis z is commanded). Parallel pads hold a round bar against
            turning about its axis only by friction (at most 2 mu F r = 4 N m here, about 2 N m measured
            while the pads also pull), and against turning about the closing axis only by the pads'
            torsional friction. With a wrong estimate, the arm's impedance turns the gripper about those
            axes by more than the part does, the bar turns between the pads, and the measured orientation
            shows a rotation the part never made: with a wrong vertical-hinge prior on a drawer with a
            horizontal bar and ``bar``, the wrist yawed with the plan and the estimator, seeing the yaw,
            kept the hinge (measured: ``unreachable`` after 9 cm; with ``bar_and_closing`` the same trial
            opens 30 cm, typed prismatic). Following the measurement fully is zero stiffness: the set
            point chases the arm's own deflection and drifts; about the closing axis that drift wound the
            wrist up on examples/objects/drawer.xml (``unreachable`` at 18 cm with fraction 0, opened 30 cm
            with 0.3). The impedance's damping and the coupling of the joint springs at the TCP remain
            (measured on the default left door with ``bar``: the gripper turned only 2 deg while the door
            turned 12 deg), which is why the trials also model the rotation measurement as noisy (5 deg).
        closing_planned_fraction: see ``free_rotation``.
        stall_time_s, stall_progress_m: an opening that gains less than ``stall_progress_m`` of TCP
            displacement in ``stall_time_s`` has reached an end stop (turn back) or, below
            ``no_motion_m`` in total, does not move at all (``no_motion``).
        no_motion_m: see above.
        end_stop_tracking_m: a stall while the IK set point is farther than this from its target is the
            arm at the edge of its workspace (``unreachable``), not the part at its end stop.
        tracking_limit_m: IK set point farther than this from its target for ``tracking_timeout_s``
            means the path leaves the arm's workspace (``unreachable``).
        tracking_timeout_s: see above.
        history_period_s: how often the estimate is logged to :attr:`OpeningController.history`.
        resolve_on_mismatch: a supervisor on the estimator. Every ``mismatch_check_every`` selected
            measurements, the RMS distance of the measured grasp positions from the path the current
            estimate predicts is computed; above ``mismatch_rms_m`` at two checks in a row, the estimate
            no longer explains the motion, and the controller asks the estimator for a batch re-solve
            (``solve_batch``), at most each time the number of measurements has grown by half and not
            beyond ``max_forced_resolve_measurements``. It was built for the online estimator before issue 12
            (iSAM2 per model, only the chosen one updated, re-solves stopped at 20 measurements), and fired in
            9 of the 200 trials of campaign seeds 18 and 19 with the marginalised models. Replayed on
            main with and without it, 8 of them (the ninth was fixed otherwise): it fired again in one,
            which failed either way, and the other 7 opened alike (docs/campaign.md, "Fourteenth round"). (With the iSAM2 estimator, after the last
            scheduled re-solve a model chosen on a
            short arc can stay chosen while the other model's iSAM2 sits in a poor minimum: a
            prismatic estimate then follows the chord of a door's arc. Measured on a top flap with the
            wrong prior: the revolute model's iSAM2 had put new angles on the wrong branch, its data
            error was 1e6 per observation, and prismatic stayed chosen to 55 deg, where the schedule
            reached ``open_limit_m`` along the chord; the controller then re-solves once more before
            stopping (see ``EstimateSupervisor.check_before_stop``), which typed it revolute.)
        mismatch_rms_m, mismatch_check_every, max_forced_resolve_measurements: see above.
        stop_check_rms_m: before stopping at the schedule's limit, an estimate whose path misses the
            measured one by more than this is re-solved once (``EstimateSupervisor.check_before_stop``).
        stop_check_probability: so is one whose joint type has a probability below this: an online model
            can stay chosen from a short motion while the other's iSAM2 lags (campaign seed 15 #345: a
            bottom flap whose handle was 13 cm from the hinge stayed prismatic at 0.53 from 3.4 cm to 5.5 cm
            of travel, and its stall was taken for the end stop at 24 deg; a batch fit of the same 27
            measurements says revolute at 0.994, and the chord missed the arc by less than 5 mm).
        explore: when the opening makes no progress along the current guess, probe compliantly for a
            direction the part can move in (:mod:`screwgraph.control.exploration`) instead of giving up
            (``no_motion``). It starts when the grasp has gained less than ``stall_progress_m`` for
            ``explore_after_s`` while the set point leads (the anchored schedule), and either the grasp
            has moved less than ``explore_below_m`` since the grasp (or since the last exploration), or the
            controller still follows its fallback guess (no estimate, or the estimator says rigid).
            Each exploration probes the directions of ``probe_directions`` with out-and-back strokes of
            ``probe_distance_m`` at ``probe_speed_m_s`` (peak), resting ``probe_dwell_s`` at the far end;
            the first along which the measured grasp follows by ``probe_success_m`` becomes the fallback
            guess (a translation along it, until the estimator, which saw the motion, has an estimate),
            and the opening resumes from there. At most ``max_explorations`` per opening; after that, or
            when no direction moved, the no-motion rule above applies.
        explore_after_s, probe_distance_m, probe_speed_m_s, probe_success_m, probe_dwell_s,
            max_explorations: see above.
        resolve_after_probing_m: when an exploration finds no direction but the grasp had moved this far
            since the opening started, the estimate is re-solved in batch once, and the opening goes on if it
            now gives another joint type or a direction at the grasp more than 30 deg from the stalled one
            (``CompliantOpening._resolve_after_probing``); otherwise the opening ends ``no_motion``.
        explore_below_m: a stall before the grasp has moved this far is probed, not taken for an end stop:
            a wrong guess drags a part a little before it jams. Measured in the campaign's tuning trials
            (seed 0, trials 0-82, network prior): two sliding doors guessed as hinges moved 1 and 3 cm, then
            stopped (``stopped_short``) with the old rule, ``no_motion_m``.
        ik: the differential IK's settings.
    """

    control_rate_hz: float = 100.0
    pregrasp_distance_m: float = 0.11
    min_pregrasp_distance_m: float = 0.05
    approach_speed_rad_s: float = 1.2
    insert_speed_m_s: float = 0.08
    reach_tolerance_m: float = 0.005
    reach_tolerance_rad: float = float(np.deg2rad(3.0))
    reach_timeout_s: float = 2.0
    gripper_close_time_s: float = 0.8
    grip_width_range_m: tuple[float, float] = (0.008, 0.05)
    approach_stiffness_nm_rad: tuple[float, ...] = APPROACH_STIFFNESS_NM_RAD
    opening_stiffness_nm_rad: tuple[float, ...] = OPENING_STIFFNESS_NM_RAD
    stiffen_within_rad: float = float(np.deg2rad(8.0))
    stiffen_before_end_stop: bool = True
    tcp_speed_m_s: float = 0.06
    max_rate_rad_s: float = 0.4
    max_lead_m: float = 0.03
    open_limit_rad: float = float(np.deg2rad(70.0))
    open_limit_m: float = 0.30
    close_after_opening: bool = False
    free_rotation: str = "bar_and_closing"
    closing_planned_fraction: float = 0.3
    stall_time_s: float = 2.0
    stall_progress_m: float = 0.003
    no_motion_m: float = 0.01
    tracking_limit_m: float = 0.02
    tracking_timeout_s: float = 1.0
    end_stop_tracking_m: float = 0.005
    history_period_s: float = 0.1
    resolve_on_mismatch: bool = True
    mismatch_rms_m: float = 0.002
    mismatch_check_every: int = 10
    max_forced_resolve_measurements: int = 100
    stop_check_rms_m: float = 0.005
    stop_check_probability: float = 0.9
    explore: bool = True
    explore_after_s: float = 1.0
    explore_below_m: float = 0.05
    resolve_after_probing_m: float = 0.02
    probe_distance_m: float = 0.025
    probe_speed_m_s: float = 0.06
    probe_success_m: float = 0.012
    probe_dwell_s: float = 0.25
    max_explorations: int = 2
    ik: IKConfig = field(default_factory=IKConfig)

    def __post_init__(self):
        positive = ("control_rate_hz", "pregrasp_distance_m", "min_pregrasp_distance_m", "approach_speed_rad_s",
                    "insert_speed_m_s", "reach_tolerance_m", "reach_tolerance_rad", "reach_timeout_s",
                    "gripper_close_time_s", "tcp_speed_m_s", "max_rate_rad_s", "max_lead_m", "open_limit_rad",
                    "open_limit_m", "stall_time_s", "stall_progress_m", "no_motion_m", "tracking_limit_m",
                    "end_stop_tracking_m",
                    "tracking_timeout_s", "history_period_s", "mismatch_rms_m", "mismatch_check_every",
                    "max_forced_resolve_measurements", "stop_check_rms_m", "explore_after_s", "explore_below_m",
                    "resolve_after_probing_m",
                    "probe_distance_m", "probe_speed_m_s", "probe_success_m")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise InputError(f"OpeningConfig.{name} must be a positive number, got {value!r}")
        for name in ("approach_stiffness_nm_rad", "opening_stiffness_nm_rad"):
            k = np.asarray(getattr(self, name), dtype=float)
            if k.shape != (7,) or not np.all(np.isfinite(k)) or np.any(k < 0):
                raise InputError(f"OpeningConfig.{name} must be 7 non-negative stiffnesses in N m/rad, got {k}")
        if not (isinstance(self.stiffen_within_rad, (int, float)) and np.isfinite(self.stiffen_within_rad)
                and self.ik.limit_margin_rad < self.stiffen_within_rad < np.pi):
            raise InputError(f"OpeningConfig.stiffen_within_rad must be more than the IK's margin "
                             f"({self.ik.limit_margin_rad!r} rad) and less than pi, got {self.stiffen_within_rad!r}")
        if not (isinstance(self.stop_check_probability, (int, float)) and 0.0 <= self.stop_check_probability <= 1.0):
            raise InputError(f"OpeningConfig.stop_check_probability must be a probability from 0 to 1, got "
                             f"{self.stop_check_probability!r}")
        if not (isinstance(self.probe_dwell_s, (int, float)) and np.isfinite(self.probe_dwell_s)
                and self.probe_dwell_s >= 0):
            raise InputError(f"OpeningConfig.probe_dwell_s must be a non-negative number, got {self.probe_dwell_s!r}")
        if isinstance(self.max_explorations, bool) or not isinstance(self.max_explorations, int) \
                or self.max_explorations < 0:
            raise InputError(f"OpeningConfig.max_explorations must be a non-negative integer, got "
                             f"{self.max_explorations!r}")
        if self.probe_success_m >= self.probe_distance_m:
            raise InputError("OpeningConfig.probe_success_m must be less than probe_distance_m")
        if not isinstance(self.stiffen_before_end_stop, bool):
            raise InputError(f"OpeningConfig.stiffen_before_end_stop must be True or False, got "
                             f"{self.stiffen_before_end_stop!r}")
        if self.free_rotation not in FREE_ROTATIONS:
            raise InputError(f"OpeningConfig.free_rotation must be one of {', '.join(FREE_ROTATIONS)}, "
                             f"got {self.free_rotation!r}")
        if not (isinstance(self.closing_planned_fraction, (int, float))
                and 0.0 <= self.closing_planned_fraction <= 1.0):
            raise InputError(f"OpeningConfig.closing_planned_fraction must be in [0, 1], got "
                             f"{self.closing_planned_fraction!r}")
        low, high = self.grip_width_range_m
        if not 0.0 <= low < high:
            raise InputError("OpeningConfig.grip_width_range_m must be (low, high) with 0 <= low < high")

    @property
    def planned_rotation_fraction(self) -> tuple[float, float, float]:
        """How much of the planned rotation the set point commands about TCP (x, y, z); see ``free_rotation``."""
        return {"none": (1.0, 1.0, 1.0), "bar": (0.0, 1.0, 1.0),
                "bar_and_closing": (0.0, float(self.closing_planned_fraction), 1.0)}[self.free_rotation]

    @property
    def dt_s(self) -> float:
        return 1.0 / self.control_rate_hz
