"""The mobile base's second stance: carry the part back, let go, stand where the estimated path is reachable.

Unit tests of the motion back (a recording robot), the world moved with its parts as they are, the
estimate as a guess, the handle found from the encoders and the reasons not to stand again; the flag's
checks; and a seeded campaign trial that fails without the second stance and opens with it.
"""

import math

import numpy as np
import pytest

from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.return_and_release import ReturnAndRelease
from screwgraph.control.robot_kinematics import RobotKinematics
from screwgraph.errors import InputError
from screwgraph.robot_interface import RobotInterface
from screwgraph.robots.iiwa14 import HOME_Q_RAD
from screwgraph.screw import JointType
from screwgraph.trials.restand_step import chord_slide_guess, estimate_guess, handle_after_release, plan_second_stance


class RecordingRobot(RobotInterface):
    """Holds every commanded set point and gripper call; the encoders read the last set point."""

    def __init__(self, q0):
        self.q, self.t, self.commands, self.gripper, self.stiffness = np.array(q0, float), 0.0, [], [], []

    def joint_positions(self):
        return self.q.copy()

    def joint_velocities(self):
        return np.zeros(7)

    def command_joint_positions(self, q_desired_rad):
        self.q = np.array(q_desired_rad, float)
        self.commands.append((self.t, self.q.copy()))

    def set_stiffness(self, stiffness_nm_rad):
        self.stiffness.append((self.t, np.array(stiffness_nm_rad)))

    def set_gripper(self, closed, open_width_m=None):
        self.gripper.append((self.t, closed))

    def gripper_width_m(self):
        return 0.02

    def step(self, dt_s):
        self.t += dt_s

    def time_s(self):
        return self.t


def _setpoints():
    """Insertion 5 cycles, gripper 3, opening 10: each a distinct posture near home."""
    out = [("insert", HOME_Q_RAD + 0.001 * k) for k in range(5)]
    out += [("close_gripper", HOME_Q_RAD + 0.005)] * 3
    out += [("open", HOME_Q_RAD + 0.01 + 0.002 * k) for k in range(10)]
    return out


def test_return_and_release_retraces_the_opening_lets_go_and_backs_off():
    robot, config = RecordingRobot(HOME_Q_RAD + 0.028), OpeningConfig()
    back = ReturnAndRelease(robot, RobotKinematics(), _setpoints(), config, hold_s=0.2)
    while not back.finished:
        back.cycle()
        assert robot.t < 10.0
    q = [c[1] for c in robot.commands]
    opening = [p for phase, p in _setpoints() if phase == "open"]
    insert = [p for phase, p in _setpoints() if phase == "insert"]
    # The opening's set points in reverse, one per cycle, then held at its first ...
    np.testing.assert_allclose(q[:10], opening[::-1])
    n_hold = sum(1 for p in q if np.allclose(p, opening[0]))
    assert n_hold >= round(0.2 / config.dt_s)
    # ... the gripper opens only after the hold, with the arm at the start of the opening ...
    t_open = next(t for t, closed in robot.gripper if not closed)
    assert t_open >= 0.2 and np.allclose(q[9], opening[0])
    np.testing.assert_allclose(back.T_world_grasp_released, RobotKinematics().T_world_grasp(opening[0]))
    # ... then, stiff again, the insertion backwards: off the bar.
    assert robot.stiffness and robot.stiffness[-1][0] >= t_open + config.gripper_close_time_s - 1e-9
    np.testing.assert_allclose(q[-5:], insert[::-1])
    assert [e for _, e in back.events] == ["return", "hold", "release", "back_off", "done"]


def test_return_and_release_lets_go_as_wide_as_a_tilted_grasp_asked():
    class WidthRobot(RecordingRobot):
        def set_gripper(self, closed, open_width_m=None):
            self.gripper.append((self.t, closed, open_width_m))

    robot = WidthRobot(HOME_Q_RAD)
    back = ReturnAndRelease(robot, RobotKinematics(), _setpoints(), OpeningConfig(), hold_s=0.0, open_width_m=0.047)
    while not back.finished:
        back.cycle()
    assert robot.gripper == [(pytest.approx(robot.gripper[0][0]), False, 0.047)]


def test_return_and_release_refuses_nothing_to_retrace_and_a_bad_hold():
    robot = RecordingRobot(HOME_Q_RAD)
    with pytest.raises(InputError, match="nothing to retrace: the set points hold no cycle of the opening"):
        ReturnAndRelease(robot, RobotKinematics(), [("insert", HOME_Q_RAD)], OpeningConfig())
    with pytest.raises(InputError, match="hold_s must be a finite number of seconds of at least 0, got -1"):
        ReturnAndRelease(robot, RobotKinematics(), _setpoints(), OpeningConfig(), hold_s=-1.0)


def test_the_world_moved_keeps_its_parts_where_they_are():
    from dataclasses import replace

    from screwgraph.world.sim_world import SimWorld

    world = SimWorld()
    front = world.front_names[0]
    joint = world._front(front).joint_id
    world.data.qpos[world.model.jnt_qposadr[joint]] = 0.4 if world.front_joint_type(front) is JointType.REVOLUTE \
        else 0.1
    import mujoco

    mujoco.mj_forward(world.model, world.data)
    opened, time_s = world.front_opening(front), world.data.time
    assert opened > 0.05
    desc = replace(world.desc, robot_base_position_world_m=(-0.2, 0.1, world.desc.robot_base_position_world_m[2]))
    moved = world.moved_to(desc, keep_parts=True)
    try:
        assert moved.front_opening(front) == pytest.approx(opened, abs=1e-9)
        assert moved.data.time == time_s
        np.testing.assert_allclose(moved.robot.joint_positions(), HOME_Q_RAD, atol=1e-9)
        again = moved.moved_to(desc)  # without keep_parts: closed, as before
        assert again.front_opening(front) == pytest.approx(0.0, abs=1e-9)
        again.close()
    finally:
        moved.close()


def test_the_parts_state_is_carried_only_to_the_same_scene():
    from dataclasses import replace

    from screwgraph.world.sim_world import SimWorld

    world = SimWorld()
    other = replace(world.desc, cabinets=world.desc.cabinets[:0])  # no cabinet: other joints
    with pytest.raises(InputError, match="only the robot's base may differ when the parts' state is carried over"):
        world.moved_to(other, keep_parts=True)
    world.close()


class _Estimate:
    def __init__(self, joint_type, twist, covariance=None, thetas=(0.0, 0.3, 0.6), probabilities=None):
        self.joint_type, self.twist_world, self.covariance_world = joint_type, np.asarray(twist, float), covariance
        self.thetas = np.asarray(thetas)
        self.n_measurements = len(self.thetas)
        self.type_probabilities = probabilities


def test_the_estimate_becomes_a_guess_with_at_least_the_default_prior_spread():
    assert estimate_guess(None) is None
    assert estimate_guess(_Estimate(JointType.RIGID, np.zeros(6))) is None
    xi = [0.0, 0.0, 1.0, 0.5, -0.2, 0.0]
    guess = estimate_guess(_Estimate(JointType.REVOLUTE, xi))
    assert guess.joint_type is JointType.REVOLUTE and guess.kind == "estimate"
    np.testing.assert_allclose(guess.prior.covariance, np.eye(6) * 0.05**2)
    assert "revolute, 3 poses over 34 deg" in guess.description
    cov = np.diag([1e-4, 2e-4, 3e-4, 4e-4, 5e-4, 6e-4])
    guess = estimate_guess(_Estimate(JointType.PRISMATIC, [0, 0, 0, 1.0, 0, 0], cov, thetas=(0.0, 0.12)))
    np.testing.assert_allclose(guess.prior.covariance, cov + np.eye(6) * 0.05**2)
    assert "12 cm" in guess.description


def test_the_handle_moves_with_the_grasp_from_the_encoders():
    rng = np.random.default_rng(3)
    T_handle0 = np.eye(4)
    T_handle0[:3, 3] = rng.normal(size=3)
    T_grasp0 = T_handle0.copy()
    T_grasp0[:3, 3] += [0.0, 0.0, 0.05]
    np.testing.assert_allclose(handle_after_release(T_handle0, T_grasp0, T_grasp0), T_handle0, atol=1e-12)
    c, s = math.cos(0.3), math.sin(0.3)
    motion = np.array([[c, -s, 0, 0.1], [s, c, 0, -0.2], [0, 0, 1, 0.0], [0, 0, 0, 1]])
    np.testing.assert_allclose(handle_after_release(T_handle0, T_grasp0, motion @ T_grasp0), motion @ T_handle0,
                               atol=1e-12)


def test_no_second_stance_without_a_moving_estimate_or_once_the_estimate_is_past_the_target(monkeypatch):
    from screwgraph.trials import restand_step
    from screwgraph.trials.trial_config import TrialConfig

    config = TrialConfig(base="mobile")
    plan = plan_second_stance(None, None, np.eye(4), config)
    assert plan.moved_desc is None and plan.record["reason"] == "no moving estimate to stand for"
    # Past the target and its margin by the robot's own measure: standing again would close the part first.
    # (desc is never looked at: the decision comes before the base placement.)
    past = (1.0 + restand_step.DONE_MARGIN) * config.target_rad + 0.01
    done = _Estimate(JointType.REVOLUTE, [0, 0, 1.0, 0.5, 0, 0], thetas=(0.0, 0.5, past))
    plan = plan_second_stance(None, done, np.eye(4), config)
    assert plan.moved_desc is None and plan.record["reason"] == "the estimate says the part opened past the target"
    assert plan.record["estimate_opened"] == pytest.approx(past)
    slid = _Estimate(JointType.PRISMATIC, [0, 0, 0, 1.0, 0, 0],
                     thetas=(0.0, (1.0 + restand_step.DONE_MARGIN) * config.target_m))
    assert plan_second_stance(None, slid, np.eye(4), config).record["reason"] == \
        "the estimate says the part opened past the target"
    # Within the margin (the estimate overshoots the true opening by a few degrees): the base placement is
    # asked, here a stand-in that finds no pose.
    asked = []

    def no_pose(desc, T, guess, cfg, bar, seen=None):
        asked.append(guess.joint_type)
        return None, {"failure": "stand-in"}, None

    monkeypatch.setattr(restand_step, "choose_stance", no_pose)
    near = _Estimate(JointType.REVOLUTE, [0, 0, 1.0, 0.5, 0, 0], thetas=(0.0, config.target_rad + 0.02))
    plan = plan_second_stance(None, near, np.eye(4), config)
    assert asked == [JointType.REVOLUTE]
    assert plan.moved_desc is None and plan.record["reason"] == "no base pose reaches the grasp: stand-in"


def test_stand_again_is_a_bool_and_its_flag_needs_the_mobile_base(capsys):
    from screwgraph.cli import main
    from screwgraph.trials.trial_config import TrialConfig

    assert main(["open", "--no-stand-again"]) == 2
    assert "--no-stand-again needs --base mobile" in capsys.readouterr().err
    with pytest.raises(InputError, match="TrialConfig.stand_again must be True or False"):
        TrialConfig(stand_again=1)


def test_campaign_specs_name_stand_again_only_when_off():
    from screwgraph.experiments.campaign_trials import campaign_trial

    assert "stand_again" not in campaign_trial(9, 80)
    assert campaign_trial(9, 80, stand_again=False)["stand_again"] is False


@pytest.mark.slow
def test_a_top_flap_whose_opening_left_the_workspace_opens_from_a_second_stance():
    """Campaign seed 8, #74: a top flap 1.16 m up whose network prior was off by 58 deg. The first stance leaves
    the workspace at about 39 of 60 deg (``unreachable``); the part is carried back, let go, the base moves
    (the lift up) and the flap opens, with no joint-range or speed violation on the way back."""
    from screwgraph.experiments.campaign_trials import campaign_trial, run_campaign_trial

    spec = campaign_trial(8, 74)
    assert spec["kind"] == "top" and "stand_again" not in spec
    r = run_campaign_trial(spec)
    assert r["error"] is None
    events = [e for _, e in r["events"]]
    failed_at = events.index("failed: unreachable")
    assert events[failed_at + 1:failed_at + 6] == ["return", "hold", "release", "back_off", "done"]
    assert events[failed_at + 6:].count("approach") == 1 and events[-1] == "done"
    stance = r["second_stance"]
    assert stance["reason"] is None and stance["estimate_type"] == "revolute"
    assert stance["estimate_opened"] < np.radians(60.0)  # short of the target: worth standing again
    assert "prior (revolute)" in stance["base"]["inside"] and stance["base"]["moved_m"] > 0.05
    assert stance["summary"].startswith("stood again for the first stance's estimate (revolute")
    assert r["success"] and r["opened"] >= r["target"] and r["opened_final"] >= r["target"] and r["failure"] is None
    assert r["limit_violations"] == 0 and r["velocity_violations"] == 0


# A hinge 1 m from the handle, estimated over 0.1 rad (10 cm), with a slide nearly as likely: seed 15 #89's
# low slider looked like this after 8 cm.
_LONG_HINGE = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]  # about z through the origin; the handle at (1, 0, 0.3)
_UNSURE = {JointType.REVOLUTE: 0.31, JointType.PRISMATIC: 0.69, JointType.RIGID: 0.0}


def _handle_at(p):
    T = np.eye(4)
    T[:3, 3] = p
    return T


def test_an_unsure_hinge_estimate_has_a_slide_along_its_chord_as_alternative():
    estimate = _Estimate(JointType.REVOLUTE, _LONG_HINGE, thetas=(0.0, 0.05, 0.1), probabilities=_UNSURE)
    guess = chord_slide_guess(estimate, [1.0, 0.0, 0.3])
    assert guess.joint_type is JointType.PRISMATIC and guess.kind == "estimate"
    chord = np.array([math.cos(0.1) - 1.0, math.sin(0.1), 0.0])
    np.testing.assert_allclose(guess.twist_world, np.r_[np.zeros(3), chord / np.linalg.norm(chord)], atol=1e-12)
    np.testing.assert_allclose(guess.prior.covariance, np.eye(6) * 0.05**2)
    assert guess.description == ("a slide along the chord of the first stance's hinge estimate (10 cm; a slide's "
                                 "probability 0.69)")
    # The chord follows the estimate's sign: the same motion with the twist and the angles negated.
    flipped = _Estimate(JointType.REVOLUTE, -np.asarray(_LONG_HINGE), thetas=(0.0, -0.05, -0.1), probabilities=_UNSURE)
    np.testing.assert_allclose(chord_slide_guess(flipped, [1.0, 0.0, 0.3]).twist_world, guess.twist_world, atol=1e-12)


def test_no_slide_alternative_for_a_sure_hinge_a_slide_or_nothing_moved():
    sure = {JointType.REVOLUTE: 0.9, JointType.PRISMATIC: 0.1, JointType.RIGID: 0.0}
    assert chord_slide_guess(_Estimate(JointType.REVOLUTE, _LONG_HINGE, probabilities=sure), [1, 0, 0]) is None
    assert chord_slide_guess(_Estimate(JointType.REVOLUTE, _LONG_HINGE), [1, 0, 0]) is None  # no probabilities
    assert chord_slide_guess(_Estimate(JointType.PRISMATIC, [0, 0, 0, 1.0, 0, 0], probabilities=_UNSURE),
                             [1, 0, 0]) is None
    still = _Estimate(JointType.REVOLUTE, _LONG_HINGE, thetas=(0.0, 0.0), probabilities=_UNSURE)
    assert chord_slide_guess(still, [1, 0, 0]) is None
    assert chord_slide_guess(None, [1, 0, 0]) is None


def test_a_second_stance_stands_for_the_slide_when_no_pose_keeps_the_hinge_estimate_s_path_inside(monkeypatch):
    from types import SimpleNamespace

    from screwgraph.trials import restand_step
    from screwgraph.trials.trial_config import TrialConfig

    config = TrialConfig(base="mobile")
    here = SimpleNamespace(robot_base_position_world_m=(0.0, 0.0, 0.3), robot_base_yaw_deg=0.0)
    there = SimpleNamespace(robot_base_position_world_m=(0.2, 0.3, 0.3), robot_base_yaw_deg=30.0)
    asked = []

    def stance(inside_for):
        def choose(desc, T, guess, cfg, bar, seen=None):
            asked.append(guess.joint_type)
            inside = ["drawer"] + ([f"prior ({guess.joint_type.value})"] if guess.joint_type in inside_for else [])
            return there, {"inside": inside, "joint_type": guess.joint_type.value}, None
        return choose

    estimate = _Estimate(JointType.REVOLUTE, _LONG_HINGE, thetas=(0.0, 0.05, 0.1), probabilities=_UNSURE)
    monkeypatch.setattr(restand_step, "choose_stance", stance({JointType.PRISMATIC}))
    plan = plan_second_stance(here, estimate, _handle_at([1.0, 0.0, 0.3]), config)
    assert asked == [JointType.REVOLUTE, JointType.PRISMATIC]
    assert plan.moved_desc is there and plan.record["reason"] is None
    assert plan.guess.joint_type is JointType.PRISMATIC and plan.record["guess"] == "slide along the chord"
    assert plan.record["base"]["joint_type"] == "prismatic" and plan.record["estimate_base"]["joint_type"] == "revolute"
    assert plan.record["estimate_type"] == "revolute"  # what the estimator said
    # Neither path inside: no second stance, and the reason says both were tried.
    asked.clear()
    monkeypatch.setattr(restand_step, "choose_stance", stance(set()))
    plan = plan_second_stance(here, estimate, _handle_at([1.0, 0.0, 0.3]), config)
    assert asked == [JointType.REVOLUTE, JointType.PRISMATIC] and plan.moved_desc is None
    assert plan.record["reason"] == ("no base pose keeps the estimated path inside, nor that of a slide along its "
                                     "chord")
    # A sure hinge is not traded for a slide.
    asked.clear()
    sure = _Estimate(JointType.REVOLUTE, _LONG_HINGE, thetas=(0.0, 0.05, 0.1),
                     probabilities={JointType.REVOLUTE: 0.95, JointType.PRISMATIC: 0.05, JointType.RIGID: 0.0})
    plan = plan_second_stance(here, sure, _handle_at([1.0, 0.0, 0.3]), config)
    assert asked == [JointType.REVOLUTE] and plan.record["reason"] == "no base pose keeps the estimated path inside"
