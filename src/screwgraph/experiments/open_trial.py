"""The paper's full-system experiment (Sec. V-C) in simulation: grasp a handle and open the front in closed loop.

Usage:
    from screwgraph.experiments.open_trial import TrialConfig, run_trial
    result = run_trial(TrialConfig(front="front_a", prior="wrong", seed=0))
    print(result.success, result.opened, result.unit, result.failure)
    result = run_trial(TrialConfig(object_file="examples/objects/door.xml", handle_site="handle",
                                   object_joint="hinge"))
    print(result.object_pose, result.success)

One trial: build the scene with the iiwa (:class:`~screwgraph.world.sim_world.SimWorld`), draw the
starting guess (:mod:`screwgraph.control.prior_source`), and let the
:class:`~screwgraph.control.opening_controller.OpeningController` approach, grasp and open the front
with the online estimator in the loop; the estimator sees only poses from encoders through forward
kinematics. With ``prior='network'`` the guess comes from the camera instead: the arm turns out of the
view, the camera captures, the simulated user clicks the handle, and the vision prior
(:mod:`~screwgraph.experiments.network_prior`) is the guess. The simulator is consulted only to place
the handle (the paper's user click), to draw priors from the truth, and to score: how far the front
opened, whether the grasp slipped or was lost, whether any joint left its range or exceeded its
datasheet speed, and the tangent similarity of the final estimate against the true joint over
``[0, target]``.

Target: hinged fronts must open at least ``min(target_rad, target_travel_fraction x range)`` (60 deg,
or 80 % of a shorter range); drawers and sliders ``min(target_m, target_travel_fraction x travel)`` (25 cm
or 80 % of the travel).

Bring your own object (``object_file``): the file's worldbody replaces the scene's cabinets and objects,
at ``object_pose`` or, without one, where :func:`~screwgraph.world.object_placement.place_object_in_reach` puts
its handle in comfortable reach. ``object_joint`` is used only to score: without it the true joint is
unknown, the prior must be ``none`` or ``network``, and the opening is the estimated one: how far the
measured grasp moved along the final estimate (the largest value reached), the target then being set by
the estimated type (``target_rad`` or ``target_m``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from screwgraph.control.opening_controller import OpeningConfig, OpeningController
from screwgraph.control.opening_schedule import measured_progress
from screwgraph.control.prior_source import DEFAULT_PRIOR_SIGMA, PRIOR_SOURCES, make_prior
from screwgraph.control.robot_kinematics import RobotKinematics
from screwgraph.errors import InputError
from screwgraph.estimator import EstimatorConfig
from screwgraph.iiwa_model import JOINT_LIMITS
from screwgraph.metrics import tangent_similarity
from screwgraph.noise_profile import MeasurementNoise
from screwgraph.online_estimator import OnlineArticulationEstimator, OnlineConfig
from screwgraph.screw import JointType
from screwgraph.world.scene import DEFAULT_SCENE, ObjectPlacement, SceneDescription
from screwgraph.world.object_placement import place_object_in_reach
from screwgraph.world.sim_world import ObjectFront, SimWorld, T_world_base_of
from screwgraph.world.validation import check_finite

FAILURES = ("unreachable", "grasp_failed", "slipped", "timeout", "no_motion", "stopped_short")


@dataclass(frozen=True)
class TrialConfig:
    """One closed-loop opening trial.

    Attributes:
        scene: the world (with ``object_file``: its camera, robot base and timestep; the object replaces
            its cabinets and objects).
        front: the front to open (None: the scene's first front; must be None with ``object_file``).
        object_file: an MJCF file whose articulated object is opened instead (see the module docstring).
        handle_site: with ``object_file``: the site to grasp, named as in the file; its z axis points out
            of the part (see docs/cli.md).
        object_joint: with ``object_file``: the joint that moves the handle, for scoring only (or None).
        object_pose: with ``object_file``: ``((x, y, z), yaw_deg)`` of the file's origin in the world, or
            None to place the handle in comfortable reach.
        prior: the starting guess, one of ``none``, ``truth``, ``wrong``, ``noisy`` (drawn from the truth by
            :func:`~screwgraph.control.prior_source.make_prior`) or ``network`` (the vision prior: the camera
            captures, the simulated user clicks the handle, the flow network and the affordance fit give the
            guess; see :mod:`screwgraph.experiments.network_prior`; on a vision failure the trial runs
            without a prior and ``TrialResult.vision`` says why).
        click_uv: with ``prior='network'``: the clicked pixel ``(u, v)``; None: where the handle projects.
        clear_view: with ``prior='network'``: turn the arm out of the camera's view before capturing (the arm
            at home hides half of the default right door); False captures at home.
        seed: seeds every random choice of the trial (prior side/tilt, encoder noise).
        time_limit_s: simulated time before the trial is called a ``timeout``.
        target_rad: opening a hinged front must reach.
        target_m, target_travel_fraction: a sliding front must reach ``min(target_m, fraction x travel)``.
        noise_angle_deg: tilt of a ``noisy`` prior.
        prior_sigma: standard deviation of the prior's isotropic covariance.
        measurement_noise: the estimator's noise model of one measured grasp pose. Encoders through
            forward kinematics are exact to 0.1 mm, but the grasp of a round bar is not rigid about the
            bar's axis: with a hinge parallel to the bar and a wrong estimate, the bar turns between the
            pads and the measured orientation lags the front by up to about 10 deg. Hence 1 mm and 5 deg
            (with the estimator's default 0.5 deg, the trials still succeed but need several costly
            re-solves: 30-45 s of CPU instead of 4-8 s for the wrong-prior door and flap).
        max_resolve_measurements: the online estimator's last scheduled batch re-solve (its
            ``OnlineConfig.max_resolve_measurements``; iSAM2 alone beyond). A batch re-solve costs about
            0.8 s of CPU at 12 measurements and 10 s at 93 with a prior (mid-2020s x86 core), all of it
            inside one control cycle here; 20 keeps a trial faster than real time.
        encoder_noise_rad: Gaussian noise added to the simulated encoders.
        controller: the opening controller's settings (stiffness, speeds, limits).
        frame_rate_hz: how often ``on_frame`` is called.
        slip_distance_m: a TCP-to-handle distance that grows by more than this during the opening
            means the grasp slipped.
        grasp_lost_time_s: both pads off the bar for this long during the opening means the grasp is lost.
    """

    scene: SceneDescription = DEFAULT_SCENE
    front: str | None = None
    object_file: str | None = None
    handle_site: str | None = None
    object_joint: str | None = None
    object_pose: tuple[tuple[float, float, float], float] | None = None
    prior: str = "none"
    click_uv: tuple[float, float] | None = None
    clear_view: bool = True
    seed: int = 0
    time_limit_s: float = 30.0
    target_rad: float = float(np.deg2rad(60.0))
    target_m: float = 0.25
    target_travel_fraction: float = 0.8
    noise_angle_deg: float = 15.0
    prior_sigma: float = DEFAULT_PRIOR_SIGMA
    measurement_noise: MeasurementNoise = field(default_factory=lambda: MeasurementNoise(1e-3, float(np.deg2rad(5.0))))
    max_resolve_measurements: int = 20
    encoder_noise_rad: float = 0.0
    controller: OpeningConfig = field(default_factory=OpeningConfig)
    frame_rate_hz: float = 25.0
    slip_distance_m: float = 0.01
    grasp_lost_time_s: float = 0.2

    def __post_init__(self):
        if not isinstance(self.scene, SceneDescription):
            raise InputError(f"TrialConfig.scene must be a SceneDescription, got {type(self.scene).__name__}")
        if self.object_file is not None:
            self._check_object()
        else:
            for name in ("handle_site", "object_joint", "object_pose"):
                if getattr(self, name) is not None:
                    raise InputError(f"TrialConfig.{name} needs object_file")
            names = self.scene.front_names()
            if not names:
                raise InputError("TrialConfig.scene has no fronts to open")
            if self.front is not None and self.front not in names:
                raise InputError(f"unknown front {self.front!r}; fronts in the scene: {', '.join(names)}")
        if self.prior not in PRIOR_SOURCES:
            raise InputError(f"unknown prior {self.prior!r}; use one of {', '.join(PRIOR_SOURCES)}")
        if not isinstance(self.clear_view, bool):
            raise InputError(f"TrialConfig.clear_view must be True or False, got {self.clear_view!r}")
        if self.click_uv is not None:
            if self.prior != "network":
                raise InputError(f"a click (TrialConfig.click_uv, --click) needs prior 'network', not {self.prior!r}")
            try:
                u, v = (float(c) for c in self.click_uv)
            except (TypeError, ValueError):
                raise InputError(f"TrialConfig.click_uv must be a pixel (u, v) of two numbers, got "
                                 f"{self.click_uv!r}") from None
            if not (np.isfinite(u) and np.isfinite(v)):
                raise InputError(f"TrialConfig.click_uv must be finite, got {self.click_uv!r}")
        for name in ("time_limit_s", "target_rad", "target_m", "frame_rate_hz", "slip_distance_m",
                     "grasp_lost_time_s", "prior_sigma"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise InputError(f"TrialConfig.{name} must be a positive number, got {value!r}")
        if isinstance(self.max_resolve_measurements, bool) or not isinstance(self.max_resolve_measurements, int) \
                or self.max_resolve_measurements < 3:
            raise InputError(f"TrialConfig.max_resolve_measurements must be an integer >= 3, got "
                             f"{self.max_resolve_measurements!r}")
        if not 0.0 < self.target_travel_fraction <= 1.0:
            raise InputError(f"TrialConfig.target_travel_fraction must be in (0, 1], got {self.target_travel_fraction!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise InputError(f"TrialConfig.seed must be an integer, got {self.seed!r}")

    def _check_object(self) -> None:
        if not isinstance(self.object_file, str) or not self.object_file:
            raise InputError(f"TrialConfig.object_file must be a path string, got {self.object_file!r}")
        if self.front is not None:
            raise InputError("TrialConfig.front must be None with object_file (the object is the front)")
        if not isinstance(self.handle_site, str) or not self.handle_site:
            raise InputError("an object needs the name of its handle site (TrialConfig.handle_site, --handle-site)")
        if self.object_joint is not None and (not isinstance(self.object_joint, str) or not self.object_joint):
            raise InputError(f"TrialConfig.object_joint must be a joint name or None, got {self.object_joint!r}")
        if self.object_joint is None and self.prior not in ("none", "network"):
            raise InputError(f"prior {self.prior!r} is drawn from the true joint; give the object's joint "
                             "(--joint NAME) or use prior 'none'")
        if self.object_pose is not None:
            try:
                (x, y, z), yaw = self.object_pose
            except (TypeError, ValueError):
                raise InputError(f"TrialConfig.object_pose must be ((x, y, z), yaw_deg), got {self.object_pose!r}") \
                    from None
            for name, value in zip(("x", "y", "z", "yaw_deg"), (x, y, z, yaw)):
                check_finite("object_pose", name, value)

    @property
    def object_name(self) -> str | None:
        """The object's name in the scene (its file's stem), which is also its front's name."""
        if self.object_file is None:
            return None
        return Path(self.object_file).stem.replace("/", "_") or "object"

    @property
    def front_name(self) -> str:
        if self.object_file is not None:
            return self.object_name
        return self.front if self.front is not None else self.scene.front_names()[0]


def trial_scene(config: TrialConfig) -> tuple[SceneDescription, tuple[ObjectFront, ...], ObjectPlacement | None]:
    """The trial's scene, the object fronts to hand to SimWorld, and the object's placement (or None).

    Raises InputError for a missing or malformed object file or an unknown handle site.
    """
    if config.object_file is None:
        return config.scene, (), None
    name = config.object_name
    if config.object_pose is None:
        placement = place_object_in_reach(config.object_file, config.handle_site, name, T_world_base_of(config.scene))
    else:
        (x, y, z), yaw = config.object_pose
        placement = ObjectPlacement(config.object_file, name, (float(x), float(y), float(z)), float(yaw))
    scene = replace(config.scene, cabinets=(), objects=(placement,))
    return scene, (ObjectFront(name, config.handle_site, config.object_joint),), placement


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
            from screwgraph.experiments.network_prior import vision_summary

            lines.append(vision_summary(self.vision))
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


def trial_target(world: SimWorld, front: str, config: TrialConfig,
                 estimated_type: JointType | None = None) -> tuple[float, str]:
    """(target opening, unit) of ``front``: see the module docstring.

    ``estimated_type`` sets the unit when the front's joint is unknown (rad unless prismatic).
    """
    joint_type = world.front_joint_type(front)
    if joint_type is None:
        return (config.target_m, "m") if estimated_type is JointType.PRISMATIC else (config.target_rad, "rad")
    travel = world.front_range(front)[1]
    if joint_type is JointType.REVOLUTE:
        return min(config.target_rad, config.target_travel_fraction * travel), "rad"
    return min(config.target_m, config.target_travel_fraction * travel), "m"


def estimated_opening(estimate, T_world_grasp0: np.ndarray | None, poses_world: list) -> tuple[float, float]:
    """(largest, last) progress of the measured grasp poses along the estimated joint, from ``T_world_grasp0``.

    Oriented so that the pose farthest from the start has positive progress; (0, 0) without a moving
    estimate or without poses.
    """
    if estimate is None or estimate.joint_type is JointType.RIGID or T_world_grasp0 is None or not poses_world:
        return 0.0, 0.0
    xi = np.asarray(estimate.twist_world, dtype=float)
    progress = np.array([measured_progress(xi, T_world_grasp0, T) for T in poses_world])
    farthest = int(np.argmax([np.linalg.norm(T[:3, 3] - T_world_grasp0[:3, 3]) for T in poses_world]))
    if progress[farthest] < 0.0:
        progress = -progress
    return max(0.0, float(progress.max())), float(progress[-1])


class _Scorer:
    """Counts violations and watches the grasp, once per control cycle."""

    def __init__(self, world: SimWorld, front: str, config: TrialConfig):
        self.world, self.front, self.config = world, front, config
        self.truth_known = world.front_joint_type(front) is not None
        self.poses_world: list[np.ndarray] = []  # measured grasp poses while opening (for an unknown joint)
        self.limit_violations = self.velocity_violations = 0
        self.max_speed_fraction = 0.0
        self.opened = 0.0
        self.slipped = self.grasp_lost = False
        self._distance0: float | None = None
        self._off_since: float | None = None

    def update(self, controller: OpeningController, q_cmd_prev: np.ndarray) -> None:
        robot, dt = self.world.robot, controller.config.dt_s
        q, qdot = robot.joint_positions(), robot.joint_velocities()
        if np.any(q < JOINT_LIMITS.lower_rad) or np.any(q > JOINT_LIMITS.upper_rad):
            self.limit_violations += 1
        fraction = max(float(np.max(np.abs(qdot) / JOINT_LIMITS.velocity_rad_s)),
                       float(np.max(np.abs(controller.q_cmd - q_cmd_prev) / dt / JOINT_LIMITS.velocity_rad_s)))
        self.max_speed_fraction = max(self.max_speed_fraction, fraction)
        self.velocity_violations += int(fraction > 1.0)
        if self.truth_known:
            self.opened = max(self.opened, self.world.front_opening(self.front))
        elif controller.phase == "open":
            self.poses_world.append(controller.kinematics.T_world_grasp(q))
        if controller.phase in ("open", "done"):
            self._watch_grasp(robot.time_s())

    def _watch_grasp(self, t: float) -> None:
        check = self.world.grasp_check(self.front)
        if self._distance0 is None:
            self._distance0 = check.tcp_to_handle_m
        if check.tcp_to_handle_m - self._distance0 > self.config.slip_distance_m:
            self.slipped = True
        if check.both_pads_touching:
            self._off_since = None
        elif self._off_since is None:
            self._off_since = t
        elif t - self._off_since > self.config.grasp_lost_time_s:
            self.grasp_lost = True


def _similarity(estimate, truth, target: float) -> float:
    if truth is None:
        return float("nan")
    if estimate is None or estimate.joint_type is JointType.RIGID:
        return float("nan") if estimate is None else 0.0
    return tangent_similarity(estimate.twist_world, truth.grasp_position, truth.grasp_velocity, target)


@dataclass(frozen=True)
class _NoCameraStep:
    """What a trial without the network prior's camera step adds to the counts: nothing."""

    limit_violations: int = 0
    velocity_violations: int = 0
    max_speed_fraction: float = 0.0
    events: tuple = ()


def run_trial(config: TrialConfig = TrialConfig(),
              on_frame: Callable[[SimWorld, float], None] | None = None,
              on_vision: Callable | None = None) -> TrialResult:
    """Run one trial; ``on_frame(world, t)`` is called at ``frame_rate_hz`` (e.g. to record a video), with
    ``t`` the simulated seconds since the trial began.

    With ``prior='network'``, ``on_vision(observation)`` receives the camera step's
    :class:`~screwgraph.experiments.network_prior.Observation` (frame, click, mask, flow, fit) before the
    approach starts.

    Raises InputError for a bad object file, handle site or joint; an unreachable handle is a trial
    failure (``failure == 'unreachable'``, see ``TrialResult.unreachable_before_grasp``).
    """
    wall_start, cpu_start = time.perf_counter(), time.process_time()
    rng = np.random.default_rng(config.seed)
    front = config.front_name
    noise_rng = np.random.default_rng(rng.integers(2**32)) if config.encoder_noise_rad > 0 else None
    scene, object_fronts, placement = trial_scene(config)
    world = SimWorld(scene, encoder_noise_rad=config.encoder_noise_rad, rng=noise_rng, object_fronts=object_fronts)
    try:
        truth = world.front_truth(front) if world.front_joint_type(front) is not None else None
        T_world_handle = world.handle_pose_world(front)
        t_trial0, observation = world.robot.time_s(), None
        if on_frame is not None:
            on_frame(world, 0.0)
        if config.prior == "network":
            from screwgraph.experiments.network_prior import observe_and_estimate

            observation = observe_and_estimate(world, front, T_world_handle, truth, config, on_frame,
                                               seed=int(rng.integers(2**31)))
            guess = observation.guess
            if on_vision is not None:
                on_vision(observation)
        else:
            guess = make_prior(config.prior, T_world_handle, truth, rng=rng, noise_angle_deg=config.noise_angle_deg,
                               edge_offsets_m=world.front_edge_offsets_m(front), sigma=config.prior_sigma)
        estimator = OnlineArticulationEstimator(
            OnlineConfig(estimator=EstimatorConfig(noise=config.measurement_noise),
                         max_resolve_measurements=config.max_resolve_measurements), prior=guess.prior)
        controller = OpeningController(world.robot, T_world_handle, RobotKinematics(world.T_world_base),
                                       estimator, guess, config.controller)
        scorer = _Scorer(world, front, config)
        frame_every = max(1, round(config.controller.control_rate_hz / config.frame_rate_hz))
        t_start, cycles = world.robot.time_s(), 0
        while not controller.finished and world.robot.time_s() - t_start < config.time_limit_s:
            q_prev, n_logged = controller.q_cmd, len(controller.history)
            controller.cycle()
            scorer.update(controller, q_prev)
            if scorer.truth_known and len(controller.history) > n_logged:
                controller.history[-1]["opened"] = world.front_opening(front)
            cycles += 1
            if on_frame is not None and cycles % frame_every == 0:
                on_frame(world, world.robot.time_s() - t_trial0)
            if scorer.slipped or scorer.grasp_lost:
                break
        sim_time = world.robot.time_s() - t_trial0  # with the network prior's camera step, if any
        estimate = estimator.estimate(covariance=False)
        target, unit = trial_target(world, front, config, None if estimate is None else estimate.joint_type)
        if scorer.truth_known:
            opened, opened_final = scorer.opened, world.front_opening(front)
        else:
            opened, opened_final = estimated_opening(estimate, controller.T_world_grasp0, scorer.poses_world)
        notes = ["the handle site's z axis pointed into the part; used its frame turned by 180 deg about x"] \
            if world.handle_flipped(front) else []
        front_kind = world.front_kind(front)
    finally:
        world.close()
    # The camera step's motions (turning out of the view and back) are watched like the opening's.
    seen = observation if observation is not None else _NoCameraStep()
    reached = opened >= target
    success = reached and not (scorer.slipped or scorer.grasp_lost)
    failure = None
    if not success:
        if controller.failure is not None:
            failure = controller.failure
        elif scorer.slipped or scorer.grasp_lost:
            failure = "slipped"
        elif not controller.finished:
            failure = "timeout"
        else:
            failure = "stopped_short"
    return TrialResult(
        front=front, front_kind=front_kind, success=bool(success), opened=float(opened),
        opened_final=float(opened_final), target=float(target), unit=unit,
        joint_type_true="unknown" if truth is None else truth.joint_type.value,
        truth_twist_world=None if truth is None else [float(v) for v in truth.twist_world],
        joint_type_est=None if estimate is None else estimate.joint_type.value,
        tangent_similarity=_similarity(estimate, truth, target), slipped=scorer.slipped,
        grasp_lost=scorer.grasp_lost, limit_violations=scorer.limit_violations + seen.limit_violations,
        velocity_violations=scorer.velocity_violations + seen.velocity_violations,
        max_speed_fraction=max(scorer.max_speed_fraction, seen.max_speed_fraction),
        sim_time_s=float(sim_time), wall_time_s=time.perf_counter() - wall_start, failure=failure,
        prior=config.prior, prior_type=None if guess.joint_type is None else guess.joint_type.value,
        prior_wrong=guess.wrong_type, prior_description=guess.description, seed=int(config.seed),
        n_measurements=int(estimator.n_measurements), cpu_time_s=time.process_time() - cpu_start,
        estimator_cpu_s=float(controller.estimator_cpu_s),
        forced_resolves=int(controller.forced_resolves),
        explorations=int(controller.explorations), exploration_time_s=float(controller.exploration_time_s),
        opening_source="truth" if scorer.truth_known else "estimate",
        handle_position_world_m=[float(v) for v in T_world_handle[:3, 3]],
        object_file=config.object_file,
        object_pose=None if placement is None else [*map(float, placement.position_world_m), float(placement.yaw_deg)],
        object_placement=None if placement is None else ("given" if config.object_pose is not None else "automatic"),
        notes=notes, events=list(seen.events) + list(controller.events), history=controller.history,
        vision=None if observation is None else observation.record)
