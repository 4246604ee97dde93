"""The record of one trial (:func:`~screwgraph.trials.open_trial.run_trial`).

:class:`TrialResult` holds the outcome (success, or the failure: one of :data:`FAILURES`), the opening
reached against the target, the true and estimated joint, the violations counted, the timings, the
camera step's record (prior ``network``), the events and the estimator's history; with its summary for
people (:meth:`TrialResult.summary`) and its JSON form (:meth:`TrialResult.to_json_dict`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

FAILURES = ("unreachable", "grasp_failed", "slipped", "timeout", "no_motion", "stopped_short")


@dataclass(frozen=True)
class TrialResult:
    """The outcome of one trial (units: rad for hinged fronts, m for sliding ones; seconds).

    With an object whose joint is unknown, ``joint_type_true`` is ``unknown``, ``truth_twist_world`` None,
    ``tangent_similarity`` nan, and ``opened``/``opened_final`` are estimated (``opening_source``).
    """

    front: str
    front_kind: str
    success: bool
    opened: float  # the largest opening reached
    opened_final: float
    target: float
    unit: str
    joint_type_true: str  # revolute, prismatic or unknown
    truth_twist_world: list | None  # (6,) the true normalised twist [omega, v], +theta opens; None: unknown
    joint_type_est: str | None
    tangent_similarity: float  # final estimate vs truth over [0, target]; nan without an estimate
    slipped: bool
    grasp_lost: bool
    limit_violations: int  # control cycles with a joint beyond its range
    velocity_violations: int  # control cycles with a joint (or its set point) faster than the datasheet
    max_speed_fraction: float  # the largest |qdot| / datasheet speed seen
    sim_time_s: float
    wall_time_s: float
    failure: str | None
    prior: str
    prior_type: str | None
    prior_wrong: bool
    prior_description: str
    seed: int
    n_measurements: int
    cpu_time_s: float = 0.0  # CPU seconds of the whole trial (this process), robust to other load
    estimator_cpu_s: float = 0.0  # CPU seconds inside the estimator's calls
    forced_resolves: int = 0  # batch re-solves the controller's supervisor asked for
    explorations: int = 0  # compliant probings for a direction the part moves in (sliding doors)
    exploration_time_s: float = 0.0  # simulated seconds spent probing
    opening_source: str = "truth"  # 'truth': the simulator's joint; 'estimate': along the final estimate
    handle_position_world_m: list | None = None  # (3,) the handle site at the start
    object_file: str | None = None  # a bring-your-own object's MJCF file
    object_pose: list | None = None  # [x, y, z, yaw_deg] of the object's origin in the world (m, deg)
    object_placement: str | None = None  # 'automatic' (placed in reach) or 'given' (object_pose)
    notes: list = field(default_factory=list)  # remarks for people (e.g. a handle site turned round)
    vision: dict | None = None  # prior 'network': the camera step (click, mask, prior, errors, timings, failure)
    grasp: dict | None = None  # grasp 'view': the grasp from the view (shape, size) and its errors from the site
    base: dict | None = None  # base 'mobile': where it stood and why (trials/base_step.py)
    second_stance: dict | None = None  # base 'mobile': whether it stood again, where and why (trials/restand_step.py)
    push: dict | None = None  # after an unreachable opening: whether the flap was pushed on (trials/push_step.py)
    events: list = field(default_factory=list)  # (t, phase or event)
    history: list = field(default_factory=list)  # dicts: t, joint_type, twist, theta, type_probabilities,
    #                                              n_measurements, twist_source, theta_target, opened (truth)

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    @property
    def cpu_realtime_factor(self) -> float:
        """Simulated seconds per CPU second (independent of other load on the machine)."""
        return self.sim_time_s / self.cpu_time_s if self.cpu_time_s > 0 else float("inf")

    @property
    def unreachable_before_grasp(self) -> bool:
        """The arm could not reach the handle (no IK solution, or the approach did not get there)."""
        return self.failure == "unreachable" and not any(event == "open" for _, event in self.events)

    def object_pose_text(self) -> str:
        """``x,y,z,yaw_deg`` of the object, as ``--object-pose`` takes it ('' without an object)."""
        return "" if self.object_pose is None else ",".join(f"{v:.4g}" for v in self.object_pose)

    def summary(self) -> str:
        """For people: outcome, opening, estimate and speed (after a line on where an object was put)."""
        scale, unit = (180.0 / np.pi, "deg") if self.unit == "rad" else (100.0, "cm")
        outcome = "opened" if self.success else f"FAILED ({self.failure})"
        similarity = "n/a" if not np.isfinite(self.tangent_similarity) else f"{self.tangent_similarity:.3f}"
        estimated = " (estimated)" if self.opening_source == "estimate" else ""
        lines = []
        if self.object_pose is not None:
            x, y, z, yaw = self.object_pose
            lines.append(f"{self.object_file} placed at x {x:.3f}, y {y:.3f}, z {z:.3f} m, yaw {yaw:.1f} deg "
                         f"({self.object_placement}; --object-pose {self.object_pose_text()})")
        lines.extend(f"note: {note}" for note in self.notes)
        if self.vision is not None:
            from screwgraph.trials.network_prior import vision_summary

            lines.append(vision_summary(self.vision))
        if self.grasp is not None:
            g = self.grasp
            lines.append(f"grasp from the view: a {g['shape']} {100 * g['length_m']:.1f} cm long, "
                         f"{100 * g['width_m']:.1f} cm wide, {100 * g['standoff_m']:.1f} cm off the face; "
                         f"{100 * g['centre_error_m']:.1f} cm and {g['axis_error_deg']:.1f} deg from the handle site")
        if self.base is not None:
            lines.append(self.base["summary"])
        if self.second_stance is not None:
            lines.append(self.second_stance.get("summary") or f"did not stand again: {self.second_stance['reason']}")
        if self.push is not None:
            lines.append(self.push.get("summary") or f"did not push the flap on: {self.push['reason']}")
        lines.append(f"{self.front} ({self.front_kind}), prior {self.prior}: {outcome} {scale * self.opened:.1f}"
                     f"{estimated} of {scale * self.target:.1f} {unit}; estimate {self.joint_type_est} (true "
                     f"{self.joint_type_true}), tangent similarity {similarity}; {self.sim_time_s:.1f} s simulated "
                     f"in {self.wall_time_s:.1f} s")
        return "\n".join(lines)

    def to_json_dict(self) -> dict:
        out = asdict(self)
        out["events"] = [[float(t), str(e)] for t, e in self.events]
        out["tangent_similarity"] = None if not np.isfinite(self.tangent_similarity) else self.tangent_similarity
        out["realtime_factor"] = self.realtime_factor
        out["cpu_realtime_factor"] = self.cpu_realtime_factor
        return out
