"""The paper's full-system experiment (Sec. V-C) in simulation: grasp a handle and open the front in closed loop.

Usage:
    from screwgraph.trials.open_trial import run_trial
    from screwgraph.trials.trial_config import TrialConfig
    result = run_trial(TrialConfig(front="front_a", prior="wrong", seed=0))
    print(result.success, result.opened, result.unit, result.failure)
    result = run_trial(TrialConfig(object_file="examples/objects/door.xml", handle_site="handle",
                                   object_joint="hinge"))
    print(result.object_pose, result.success)

One trial (:func:`run_trial`, here): build the scene with the iiwa
(:class:`~screwgraph.world.sim_world.SimWorld`), draw the starting guess
(:mod:`screwgraph.control.prior_source`), and let the
:class:`~screwgraph.control.opening_controller.OpeningController` approach, grasp and open the front
with the online estimator in the loop; the estimator sees only poses from encoders through forward
kinematics. With ``prior='network'`` the guess comes from the camera instead: the arm turns out of the
view, the camera captures, the simulated user clicks the handle, and the vision prior
(:mod:`~screwgraph.trials.network_prior`) is the guess. The simulator is consulted only to place
the handle (the paper's user click), to draw priors from the truth, and to score: how far the front
opened, whether the grasp slipped or was lost, whether any joint left its range or exceeded its
datasheet speed, and the tangent similarity of the final estimate against the true joint over
``[0, target]``.

The trial's parts, each in its module (their names are re-exported here):

* :mod:`~screwgraph.trials.trial_config` -- :class:`TrialConfig`, the trial's settings, and bringing
  your own object (``object_file``);
* :mod:`~screwgraph.trials.trial_scene` -- :func:`trial_scene`, the scene and object fronts built
  from the config;
* :mod:`~screwgraph.trials.trial_scoring` -- the target opening (:func:`trial_target`), the
  estimated opening for an unknown joint (:func:`estimated_opening`), the per-cycle watch of violations
  and of the grasp, and the tangent similarity;
* :mod:`~screwgraph.trials.trial_result` -- :class:`TrialResult`, the record of a trial, its
  summary and JSON form, and :data:`FAILURES`;
* :mod:`~screwgraph.trials.base_step` and :mod:`~screwgraph.trials.restand_step` -- with the mobile
  base: where to stand before the approach, and, once, again after an opening that left the workspace
  (the part carried back and let go, the platform moved, the handle grasped again).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from screwgraph.control.opening_controller import OpeningController
from screwgraph.control.prior_source import make_prior
from screwgraph.control.robot_kinematics import RobotKinematics
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.online_estimator import (
    OnlineArticulationEstimator,
    OnlineConfig,
)
from screwgraph.screw import JointType
from screwgraph.trials.joint_limit_watch import JointLimitWatch
from screwgraph.trials.trial_config import TrialConfig
from screwgraph.trials.trial_result import TrialResult
from screwgraph.trials.trial_scene import trial_scene
from screwgraph.trials.trial_scoring import (
    TrialScorer,
    estimated_opening,
    final_tangent_similarity,
    trial_target,
)
from screwgraph.world.sim_world import SimWorld

__all__ = ["run_trial"]

#: A hinge that opens less than this (2 deg) gets a note: most likely a radian range read as degrees.
TINY_HINGE_RANGE_RAD = float(np.deg2rad(2.0))


@dataclass(frozen=True)
class _NoCameraStep:
    """What a trial without the network prior's camera step adds to the counts: nothing."""

    joint_limits: JointLimitWatch = field(default_factory=JointLimitWatch)
    events: tuple = ()


def _compass(v) -> str:
    """A direction of the object's frame in words: its largest component, e.g. '-y'."""
    k = int(np.argmax(np.abs(v)))
    return ("+" if v[k] > 0 else "-") + "xyz"[k]


def run_trial(config: TrialConfig = TrialConfig(),
              on_frame: Callable[[SimWorld, float], None] | None = None,
              on_vision: Callable | None = None) -> TrialResult:
    """Run one trial; ``on_frame(world, t)`` is called at ``frame_rate_hz`` (e.g. to record a video), with
    ``t`` the simulated seconds since the trial began.

    With ``prior='network'``, ``on_vision(observation)`` receives the camera step's
    :class:`~screwgraph.trials.network_prior.Observation` (frame, click, mask, flow, fit) before the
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
        t_trial0, observation, camera_step, grasp_record = world.robot.time_s(), None, None, None
        frames = _Frames(on_frame, config.frame_every, t_trial0)
        if on_frame is not None:
            on_frame(world, 0.0)
        if config.prior == "network" or config.grasp_source == "view":
            # Lazily: the camera step's module loads the flow network's torch, which other trials do without.
            from screwgraph.trials.network_prior import capture_view, grasp_from_view, observe_and_estimate
        if config.prior == "network":
            observation = observe_and_estimate(world, front, T_world_handle, truth, config, on_frame,
                                               seed=int(rng.integers(2**31)))
            camera_step, guess = observation.camera, observation.guess
            if on_vision is not None:
                on_vision(observation)
        elif config.grasp_source == "view":
            camera_step = capture_view(world, T_world_handle, config, on_frame)
        if config.grasp_source == "view":  # grasp where the view's geometry at the click says; the site only scores it
            grasp, grasp_record, part_mask = grasp_from_view(camera_step.frame, camera_step.click_uv, T_world_handle)
            T_world_handle = grasp.T_world_handle
        if config.prior != "network":
            guess = make_prior(config.prior, T_world_handle, truth, rng=rng, noise_angle_deg=config.noise_angle_deg,
                               edge_offsets_m=world.front_edge_offsets_m(front), sigma=config.prior_sigma)
        base_record, tilt, seen = None, None, None
        if config.base == "mobile":  # choose where to stand (and how to grasp) from the grasp and the guess
            from screwgraph.trials.base_step import stand_where_it_reaches, view_obstacles

            if config.grasp_source == "view" and config.clear_of_view:
                seen = view_obstacles(camera_step.frame, part_mask, T_world_handle, world.desc)
            world, base_record, tilt = stand_where_it_reaches(world, T_world_handle, guess, config,
                                                              bar=grasp if config.grasp_source == "view"
                                                              and config.tilt_flaps else None, seen=seen)
            frames.now(world)
        estimator = _estimator(config, guess)
        controller = OpeningController(world.robot, T_world_handle, RobotKinematics(world.T_world_base),
                                       estimator, guess, config.controller, grasp_tilt=tilt)
        scorer = TrialScorer(world, front, config)
        _open(world, controller, scorer, config, frames)
        T_world_handle_start = T_world_handle
        stances = [(controller, estimator)]
        second_stance, return_events = None, []
        if config.base == "mobile" and config.stand_again and controller.failure == "unreachable" \
                and controller.T_world_grasp0 is not None and not (scorer.slipped or scorer.grasp_lost):
            from screwgraph.control.return_and_release import ReturnAndRelease
            from screwgraph.trials.restand_step import handle_after_release, plan_second_stance

            plan = plan_second_stance(world.desc, estimator.estimate(), T_world_handle, config,
                                      bar=grasp if config.grasp_source == "view" else None, seen=seen)
            second_stance = plan.record
            if plan.moved_desc is not None:
                back = ReturnAndRelease(world.robot, controller.kinematics, controller.setpoints, config.controller,
                                        open_width_m=None if controller.grasp_tilt is None
                                        else controller.grasp_tilt.open_width_m)
                _run_motion(back, world, scorer, config, frames)
                return_events = back.events
                T_world_handle = handle_after_release(T_world_handle, controller.T_world_grasp0,
                                                      back.T_world_grasp_released)
                world = world.moved_to(plan.moved_desc, keep_parts=True)
                scorer.rebind(world)
                frames.now(world)
                estimator = _estimator(config, plan.guess)
                controller = OpeningController(world.robot, T_world_handle, RobotKinematics(world.T_world_base),
                                               estimator, plan.guess, config.controller, grasp_tilt=plan.tilt)
                _open(world, controller, scorer, config, frames)
                stances.append((controller, estimator))
                second_stance["summary"] = (f"stood again for {plan.guess.description}: "
                                            f"{plan.record['base']['summary']}")
        push_record, push_events = None, []
        if config.push_flaps and controller.failure == "unreachable" and controller.T_world_grasp0 is not None \
                and (second_stance is None or "summary" not in second_stance) \
                and not (scorer.slipped or scorer.grasp_lost):
            from screwgraph.trials.push_step import finish_record, part_seen_moving, plan_flap_push

            look_again, estimate = None, estimator.estimate(covariance=False)
            if seen is not None:  # look again: the part has moved, its neighbours have not
                seen, look_again = part_seen_moving(
                    seen, world.camera.capture, estimate, controller.T_world_grasp0,
                    controller.kinematics.T_world_grasp(world.robot.joint_positions()))
            push_record, push = plan_flap_push(estimate, controller, seen, config.target_rad)
            if push is not None:
                _run_motion(push, world, scorer, config, frames, time_limit_s=config.time_limit_s)
                push_record, push_events = finish_record(push_record, push), list(push.events)
                if config.base == "mobile" and push.failed_in in ("back_off", "round_edge", "over_edge", "descend"):
                    # Let go, but the way over the edge failed: press from another stance instead.
                    world, push_record, more = _push_from_elsewhere(world, controller, estimator, seen, scorer,
                                                                    config, frames, push_record, let_go_at=push.plan)
                    push_events += more
            elif config.base == "mobile" and push_record.get("out_of_reach"):
                world, push_record, push_events = _push_from_elsewhere(world, controller, estimator, seen, scorer,
                                                                       config, frames, push_record)
            if look_again is not None:
                push_record["look_again"] = look_again
        sim_time = world.robot.time_s() - t_trial0  # with the network prior's camera step, if any
        estimate = estimator.estimate(covariance=False)
        target, unit = trial_target(world, front, config, None if estimate is None else estimate.joint_type)
        if scorer.truth_known:
            opened, opened_final = scorer.opened, world.front_opening(front)
        else:
            opened, opened_final = estimated_opening(estimate, stances[-1][0].T_world_grasp0, scorer.poses_world)
        notes = ["the handle site's z axis pointed into the part; used its frame turned by 180 deg about x"] \
            if world.handle_flipped(front) else []
        if scorer.truth_known and world.front_joint_type(front) is JointType.REVOLUTE \
                and world.front_range(front)[1] < TINY_HINGE_RANGE_RAD:
            notes.append(f"the joint can open only {np.degrees(world.front_range(front)[1]):.2g} deg: MuJoCo reads "
                         "angles in degrees unless the file says <compiler angle=\"radian\"/>, which a file written "
                         "to be included in a radian model (robosuite's) leaves to that model")
        if placement is not None and placement.handle is not None:
            mark = placement.handle
            notes.append(f"the handle at the point: on body {mark.body_name or '(unnamed)'!r}, moved by joint "
                         f"{mark.joint_name!r}, a {mark.handle_shape} facing {_compass(mark.normal_obj)} in the file")
        front_kind = world.front_kind(front)
    finally:
        world.close()
    # The camera step's motions (turning out of the view and back) are watched like the opening's.
    seen = camera_step or _NoCameraStep()
    joint_limits = scorer.joint_limits.merged(seen.joint_limits)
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
        tangent_similarity=final_tangent_similarity(estimate, truth, target), slipped=scorer.slipped,
        grasp_lost=scorer.grasp_lost, limit_violations=joint_limits.limit_violations,
        velocity_violations=joint_limits.velocity_violations, max_speed_fraction=joint_limits.max_speed_fraction,
        sim_time_s=float(sim_time), wall_time_s=time.perf_counter() - wall_start, failure=failure,
        prior=config.prior, prior_type=None if guess.joint_type is None else guess.joint_type.value,
        prior_wrong=guess.wrong_type, prior_description=guess.description, seed=int(config.seed),
        n_measurements=sum(int(e.n_measurements) for _, e in stances), cpu_time_s=time.process_time() - cpu_start,
        estimator_cpu_s=sum(float(c.estimator_cpu_s) for c, _ in stances),
        forced_resolves=sum(int(c.forced_resolves) for c, _ in stances),
        explorations=sum(int(c.explorations) for c, _ in stances),
        exploration_time_s=sum(float(c.exploration_time_s) for c, _ in stances),
        opening_source="truth" if scorer.truth_known else "estimate",
        handle_position_world_m=[float(v) for v in T_world_handle_start[:3, 3]],
        object_file=config.object_file,
        object_pose=None if placement is None else [*map(float, placement.position_world_m), float(placement.yaw_deg)],
        object_placement=None if placement is None else ("given" if config.object_pose is not None else "automatic"),
        notes=notes, events=list(seen.events) + list(stances[0][0].events) + list(return_events)
        + [e for c, _ in stances[1:] for e in c.events] + list(push_events), history=[h for c, _ in stances for h in c.history],
        vision=None if observation is None else observation.record, grasp=grasp_record, base=base_record,
        second_stance=second_stance, push=push_record)


def _estimator(config: TrialConfig, guess) -> OnlineArticulationEstimator:
    return OnlineArticulationEstimator(
        OnlineConfig(estimator=EstimatorConfig(noise=config.measurement_noise),
                     max_resolve_measurements=config.max_resolve_measurements), prior=guess.prior)


class _Frames:
    """Calls ``on_frame(world, t)`` every ``every`` control cycles (``t``: simulated seconds since ``t0``)."""

    def __init__(self, on_frame, every: int, t0: float):
        self.on_frame, self.every, self.t0, self.cycles = on_frame, every, t0, 0

    def cycle(self, world: SimWorld) -> None:
        self.cycles += 1
        if self.on_frame is not None and self.cycles % self.every == 0:
            self.now(world)

    def now(self, world: SimWorld) -> None:
        if self.on_frame is not None:
            self.on_frame(world, world.robot.time_s() - self.t0)


def _push_from_elsewhere(world: SimWorld, controller: OpeningController, estimator, seen, scorer: TrialScorer,
                         config: TrialConfig, frames: _Frames, here: dict, let_go_at=None) -> tuple[SimWorld, dict, list]:
    """No push reachable from where the opening stopped (``here``, its record): let go, move the platform and
    press the flap on from there (:func:`~screwgraph.trials.push_step.plan_push_elsewhere`). With ``let_go_at``
    (the :class:`~screwgraph.control.push_finish.PushPlan` of a push from here that let go, then failed on its way
    over the edge), only move and press (:func:`~screwgraph.trials.push_step.plan_press_elsewhere`). Returns the
    world (moved or not), the push's record and its events."""
    from screwgraph.control.push_finish import PushFinish
    from screwgraph.trials.push_step import finish_record, plan_press_elsewhere, plan_push_elsewhere

    estimate = estimator.estimate(covariance=False)
    if let_go_at is None:
        record, elsewhere = plan_push_elsewhere(estimate, controller, seen, config.target_rad, world.desc)
        here_text = here["reason"]
    else:
        record, elsewhere = plan_press_elsewhere(estimate, controller.T_world_grasp0, let_go_at.T_world_grasp_now, seen,
                                                 config.target_rad, world.desc, config.controller)
        here_text = here["summary"]
    if elsewhere is None:
        return world, {**here, "reason": f"{here_text}; from another stance: {record['reason']}"}, []
    record["here"] = here_text
    t_start = world.robot.time_s()
    events = []
    if elsewhere.let_go is not None:
        _run_motion(elsewhere.let_go, world, scorer, config, frames, time_limit_s=config.time_limit_s)
        events = list(elsewhere.let_go.events)
        if elsewhere.let_go.failure is not None:
            return world, finish_record(record, elsewhere.let_go), events
    world = world.moved_to(elsewhere.moved_desc, keep_parts=True)
    scorer.rebind(world)
    frames.now(world)
    events.append((world.robot.time_s(), f"push: moved the platform to {record['stance']['position_m'][:2]} for the "
                                         "press"))
    press = PushFinish(world.robot, RobotKinematics(world.T_world_base), elsewhere.plan,
                       world.robot.joint_positions(), config.controller, elsewhere.push_config, part="press")
    if not press.feasible:  # the stance's check passed with the same kinematics: not expected
        return world, {**record, "pushed": False, "reason": f"at the new stance: {press.infeasible_reason}"}, events
    left_s = max(config.time_limit_s - (world.robot.time_s() - t_start), 1.0)
    _run_motion(press, world, scorer, config, frames, time_limit_s=left_s)
    return world, finish_record(record, press), events + list(press.events)


def _run_motion(motion, world: SimWorld, scorer: TrialScorer, config: TrialConfig, frames: _Frames,
                time_limit_s: float | None = None) -> None:
    """Cycle ``motion`` (one with ``finished``, ``q_cmd`` and ``cycle()``: carrying back, a push) until it
    finishes or ``time_limit_s`` passes, the arm watched for violations every cycle."""
    t_start = world.robot.time_s()
    while not motion.finished and (time_limit_s is None or world.robot.time_s() - t_start < time_limit_s):
        q_prev = motion.q_cmd
        motion.cycle()
        scorer.watch_arm(motion.q_cmd, q_prev, config.controller.dt_s)
        frames.cycle(world)


def _open(world: SimWorld, controller: OpeningController, scorer: TrialScorer, config: TrialConfig,
          frames: _Frames) -> None:
    """Cycle ``controller`` until it finishes, the grasp slips or is lost, or ``time_limit_s`` passes."""
    t_start = world.robot.time_s()
    while not controller.finished and world.robot.time_s() - t_start < config.time_limit_s:
        q_prev, n_logged = controller.q_cmd, len(controller.history)
        controller.cycle()
        scorer.update(controller, q_prev)
        if scorer.truth_known and len(controller.history) > n_logged:
            controller.history[-1]["opened"] = world.front_opening(scorer.front)
        frames.cycle(world)
        if scorer.slipped or scorer.grasp_lost:
            break
