"""Finishing a bottom flap by pushing it from above (control/push_finish.py, trials/push_step.py)."""

import math

import numpy as np
import pytest

from screwgraph.control.opening_schedule import exp_twist_matrix
from screwgraph.control.push_finish import PushConfig, plan_push, pressing_rotation
from screwgraph.errors import InputError
from screwgraph.screw import twist_from_joint

# A bottom flap in the plane x = 1 facing -x (the robot at x < 1): hinged along y at z = 0.1, 0.4 m tall
# and 0.4 m wide, the handle 5 cm in front of the face at z = 0.4. Opening tips its top towards -x.
HINGE_POINT = np.array([1.0, 0.0, 0.1])
XI_BOTTOM = twist_from_joint("revolute", [0.0, -1.0, 0.0], HINGE_POINT)
HANDLE = np.array([0.95, 0.0, 0.4])


def _face_points(top_z=0.5, bottom_z=0.1):
    """The face (x = 1) as a camera sees it, with the handle's bar in front of it (5 cm out, 17 cm long)."""
    y, z = np.meshgrid(np.linspace(-0.2, 0.2, 21), np.linspace(bottom_z, top_z, 21))
    face = np.column_stack([np.full(y.size, 1.0), y.ravel(), z.ravel()])
    bar = np.column_stack([np.full(18, 0.95), np.zeros(18), np.linspace(0.315, 0.485, 18)])
    return np.vstack([face, bar]) if top_z > 0.45 else face


def _grasp0():
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # z into the face (+x)
    T[:3, 3] = HANDLE
    return T


def _opened(xi, theta):
    return exp_twist_matrix(xi, theta) @ _grasp0()


def test_plan_finds_the_free_edge_and_the_inner_face_turned_with_the_flap():
    theta = math.radians(45.0)
    plan = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, theta), _face_points(), math.radians(60.0))
    assert plan.contact is not None, plan.reason
    assert plan.theta_now_rad == pytest.approx(theta, abs=1e-6)
    assert plan.push_rad == pytest.approx(math.radians(60.0 + 6.0 - 45.0), abs=1e-6)
    # The free edge (z = 0.5 closed, 0.4 m from the hinge) turned by 45 deg towards -x and down.
    r = 0.4
    assert plan.edge == pytest.approx(HINGE_POINT + [-r * math.sin(theta), 0.0, r * math.cos(theta)], abs=1e-6)
    # The contact: 4 cm in from the edge, 2 cm behind the outer face (on the inner side, which looks up).
    c = PushConfig()
    inner = np.array([math.cos(theta), 0.0, math.sin(theta)])  # the inner face's normal, turned
    expected = HINGE_POINT + (r - c.edge_inset_m) * np.array([-math.sin(theta), 0.0, math.cos(theta)]) \
        + c.panel_thickness_m * inner
    assert plan.contact == pytest.approx(expected, abs=1e-6)
    assert plan.normal == pytest.approx(-inner, abs=1e-9)
    assert "push the flap 21 deg on from the estimated 45" in plan.reason


def test_a_flap_far_along_its_hinge_from_the_world_origin_is_pushed_the_same():
    # The hinge's point nearest the origin is then far from the handle (campaign seed 13 #9: 0.84 m).
    shift = np.array([0.0, 1.5, 0.0])
    xi = twist_from_joint("revolute", [0.0, -1.0, 0.0], HINGE_POINT + shift)
    T0, T = _grasp0(), _opened(XI_BOTTOM, math.radians(45.0))
    T0[:3, 3] += shift
    T[:3, 3] += shift
    near = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, math.radians(45.0)), _face_points(), math.radians(60.0))
    far = plan_push(xi, T0, T, _face_points() + shift, math.radians(60.0))
    assert far.contact is not None, far.reason
    assert far.contact == pytest.approx(near.contact + shift, abs=1e-9)


def test_the_estimate_s_sign_does_not_matter():
    theta = math.radians(40.0)
    a = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, theta), _face_points(), math.radians(60.0))
    b = plan_push(-XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, theta), _face_points(), math.radians(60.0))
    assert b.contact == pytest.approx(a.contact, abs=1e-9)
    assert b.theta_now_rad == pytest.approx(a.theta_now_rad)


def test_a_top_flap_a_door_a_reached_target_and_an_unseen_part_are_not_pushed():
    theta = math.radians(40.0)
    # A top flap: hinged at its top edge (z = 0.5), opening lifts the bottom towards -x.
    xi_top = twist_from_joint("revolute", [0.0, 1.0, 0.0], [1.0, 0.0, 0.5])
    T0 = _grasp0()
    T0[2, 3] = 0.2
    top = plan_push(xi_top, T0, exp_twist_matrix(xi_top, theta) @ T0, _face_points(), math.radians(60.0))
    assert top.contact is None and "pressing down would not open it" in top.reason
    door = twist_from_joint("revolute", [0.0, 0.0, 1.0], [1.0, 0.2, 0.0])
    d = plan_push(door, _grasp0(), exp_twist_matrix(door, theta) @ _grasp0(), _face_points(), math.radians(60.0))
    assert d.contact is None and "90 deg from horizontal: not a flap" in d.reason
    done = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, math.radians(62.0)), _face_points(), math.radians(60.0))
    assert done.contact is None and "the target reached" in done.reason
    few = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, theta), _face_points()[:5], math.radians(60.0))
    assert few.contact is None and "too few points" in few.reason
    aside = _face_points() + [0.0, 1.0, 0.0]  # seen, but not beside the handle
    far = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, theta), aside, math.radians(60.0))
    assert far.contact is None and "beside the handle" in far.reason
    slider = np.array([0.0, 0.0, 0.0, -1.0, 0.0, 0.0])
    s = plan_push(slider, _grasp0(), _grasp0(), _face_points(), math.radians(60.0))
    assert s.contact is None and "not a hinge" in s.reason


def test_an_edge_near_the_hinge_is_not_pushed():
    # Only 12 cm of flap seen above the hinge: the contact would be 8 cm from it.
    plan = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, math.radians(40.0)), _face_points(top_z=0.22),
                     math.radians(60.0))
    assert plan.contact is None and "too near the hinge to push" in plan.reason


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0, 60.0])
def test_the_pressing_rotation_points_down_tilted_away_from_the_arm(tilt_deg):
    hinge, away = np.array([0.0, -1.0, 0.1]), np.array([2.0, 0.5, 0.7])
    R = pressing_rotation(hinge, away, math.radians(tilt_deg))
    assert R.T @ R == pytest.approx(np.eye(3), abs=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert math.degrees(math.acos(-R[2, 2])) == pytest.approx(tilt_deg, abs=1e-9)  # from straight down
    horizontal = np.array([away[0], away[1], 0.0]) / np.linalg.norm(away[:2])
    if tilt_deg:
        assert R[:, 2] @ horizontal == pytest.approx(math.sin(math.radians(tilt_deg)))  # towards 'away'
    assert abs(R[:, 0] @ hinge) / np.linalg.norm(hinge) > 0.9  # x close to the hinge


@pytest.mark.parametrize("xi, target, match", [
    (np.zeros(5), 1.0, "xi_world must be 6 finite numbers"),
    (np.full(6, np.nan), 1.0, "xi_world must be 6 finite numbers"),
    (XI_BOTTOM, -1.0, "target_rad must be a positive angle"),
    (XI_BOTTOM, float("nan"), "target_rad must be a positive angle"),
])
def test_bad_plan_inputs_are_refused(xi, target, match):
    with pytest.raises(InputError, match=match):
        plan_push(xi, _grasp0(), _grasp0(), _face_points(), target)


@pytest.mark.parametrize("field, value, match", [
    ("press_m", -0.01, "PushConfig.press_m must be a positive number"),
    ("overshoot_rad", float("inf"), "PushConfig.overshoot_rad must be a positive number"),
    ("clearance_m", "far", "PushConfig.clearance_m must be a positive number"),
    ("min_down_fraction", 1.5, "PushConfig.min_down_fraction must be below 1"),
    ("back_offs_m", (), "PushConfig.back_offs_m must be pairs"),
    ("back_offs_m", ((0.06, 0.0), (0.04, -0.01)), "PushConfig.back_offs_m must be pairs"),
    ("back_offs_m", ((0.0, 0.0),), "not both 0"),
    ("back_offs_m", (0.06,), "PushConfig.back_offs_m must be pairs"),
    ("tilts_deg", (0.0, 95.0), "PushConfig.tilts_deg must be angles from 0 to 80 deg"),
])
def test_bad_push_settings_are_refused(field, value, match):
    with pytest.raises(InputError, match=match):
        PushConfig(**{field: value})


def test_push_flaps_is_a_bool_and_its_flag_needs_the_mobile_base(capsys):
    from screwgraph.cli import main
    from screwgraph.trials.trial_config import TrialConfig

    assert main(["open", "--no-push-flaps"]) == 2
    assert "--no-push-flaps needs --base mobile" in capsys.readouterr().err
    with pytest.raises(InputError, match="TrialConfig.push_flaps must be True or False"):
        TrialConfig(push_flaps="no")


@pytest.mark.slow
def test_a_low_bottom_flap_whose_opening_left_the_workspace_is_pushed_open():
    """Campaign seed 13, #105: a bottom flap with a horizontal bar 0.23 m up. The grasp leaves the workspace
    at about 45 of 60 deg (``unreachable``, and no base pose keeps the estimated path inside); the robot lets
    go, goes round the free edge and presses the flap on, with no joint-range or speed violation."""
    from screwgraph.experiments.campaign_trials import campaign_trial, run_campaign_trial

    spec = campaign_trial(13, 105)
    assert spec["kind"] == "bottom" and "push_flaps" not in spec
    r = run_campaign_trial(spec)
    assert r["error"] is None
    events = [e for _, e in r["events"]]
    failed_at = events.index("failed: unreachable")
    assert events[failed_at + 1:] == ["push: release", "push: back_off", "push: round_edge", "push: over_edge",
                                      "push: descend", "push: push", "push: lift", "push: done"]
    assert r["second_stance"]["reason"] == "no base pose keeps the estimated path inside"
    push = r["push"]
    assert push["pushed"] and push["failure"] is None and push["pushed_deg"] > 10.0
    assert r["success"] and r["opened"] >= r["target"] and r["failure"] is None
    assert r["limit_violations"] == 0 and r["velocity_violations"] == 0


def test_no_push_without_a_hinge_or_the_part_s_points():
    from screwgraph.screw import JointType
    from screwgraph.trials.push_step import plan_flap_push

    class _Estimate:
        def __init__(self, joint_type):
            self.joint_type, self.twist_world = joint_type, XI_BOTTOM

    record, push = plan_flap_push(_Estimate(JointType.PRISMATIC), None, object(), 1.0)
    assert push is None and record == {"pushed": False, "reason": "no hinge estimated"}
    record, push = plan_flap_push(None, None, object(), 1.0)
    assert push is None and record["reason"] == "no hinge estimated"
    class _Stopped:
        """A controller whose grasp stopped at ``theta`` along the synthetic bottom flap."""

        def __init__(self, theta):
            self.T_world_grasp0, T_now = _grasp0(), _opened(XI_BOTTOM, theta)
            self.robot = type("Robot", (), {"joint_positions": lambda _: np.zeros(7)})()
            self.kinematics = type("Kinematics", (), {"T_world_grasp": lambda _, q: T_now})()

    record, push = plan_flap_push(_Estimate(JointType.REVOLUTE), _Stopped(math.radians(40.0)), None, math.radians(60.0))
    assert push is None and "the part's points were not seen" in record["reason"]
    # Past the target, that is the reason, not the view (the demo's top flap stopped at 65 of 60 deg).
    record, push = plan_flap_push(_Estimate(JointType.REVOLUTE), _Stopped(math.radians(65.0)), None, math.radians(60.0))
    assert push is None and record["reason"] == "the estimate says it opened 65 deg, the target reached"


class _KinematicRobot:
    """A robot that is where it was told to be (no physics): for the push's phase machine."""

    def __init__(self, q):
        self.q, self.t, self.gripper, self.stiffness = np.array(q, dtype=float), 0.0, [], []

    def joint_positions(self):
        return self.q.copy()

    def command_joint_positions(self, q):
        self.q = np.array(q, dtype=float)

    def set_gripper(self, closed, open_width_m=None):
        self.gripper.append(closed)

    def set_stiffness(self, k):
        self.stiffness.append(np.array(k))

    def step(self, dt):
        self.t += dt

    def time_s(self):
        return self.t


def test_the_push_lets_go_goes_round_the_edge_and_presses_on_to_past_the_target():
    """The phase machine on an arm that tracks its set points exactly, in front of the synthetic flap at 40 deg."""
    from screwgraph.control.differential_ik import DifferentialIK
    from screwgraph.control.opening_config import OpeningConfig
    from screwgraph.control.push_finish import PushFinish
    from screwgraph.control.robot_kinematics import RobotKinematics, base_pose_world
    from screwgraph.robots.iiwa14 import HOME_Q_RAD, JOINT_LIMITS

    kinematics = RobotKinematics(base_pose_world((0.0, 0.0, 0.3), 0.0))  # 0.77 m in front of the handle
    theta, target = math.radians(40.0), math.radians(60.0)
    T_now = _opened(XI_BOTTOM, theta)
    # The pads' friction turns the gripper by about 70 % of the part (BasePlacementConfig.rotation_fraction).
    T_now[:3, :3] = exp_twist_matrix(XI_BOTTOM, 0.7 * theta)[:3, :3] @ _grasp0()[:3, :3]
    q, ok = DifferentialIK(kinematics, OpeningConfig().ik).solve(HOME_Q_RAD, T_now, max_steps=3000)
    assert ok
    plan = plan_push(XI_BOTTOM, _grasp0(), T_now, _face_points(), target)
    robot = _KinematicRobot(q)
    push = PushFinish(robot, kinematics, plan, q)
    assert push.feasible, push.infeasible_reason
    lowest = math.inf
    while not push.finished and robot.t < 30.0:
        push.cycle()
        lowest = min(lowest, kinematics.lowest_point_world_m(robot.q))
        assert np.all(robot.q >= JOINT_LIMITS.lower_rad) and np.all(robot.q <= JOINT_LIMITS.upper_rad)
    assert push.phase == "done", push.events
    assert [e for _, e in push.events] == ["push: release", "push: back_off", "push: round_edge", "push: over_edge",
                                           "push: descend", "push: push", "push: lift", "push: done"]
    assert robot.gripper == [False, True]  # let go, then closed to press
    assert push.pushed_rad >= plan.push_rad
    assert plan.theta_now_rad + push.pushed_rad >= target + 0.99 * PushConfig().overshoot_rad
    assert lowest > 0.0
    # An arm that is always where it was told to be pressed on nothing: its evidence says so.
    assert push.pressed_fraction == 0.0


def test_the_push_lets_go_only_once_the_set_point_has_come_to_the_measured_joints():
    """Seed 14 #129: letting go while the soft arm pulled 2 cm past the grasp moved the flap 13 deg."""
    from screwgraph.control.differential_ik import DifferentialIK
    from screwgraph.control.opening_config import OpeningConfig
    from screwgraph.control.push_finish import PushFinish
    from screwgraph.control.robot_kinematics import RobotKinematics, base_pose_world
    from screwgraph.robots.iiwa14 import HOME_Q_RAD

    class HeldArm(_KinematicRobot):
        """Held by the part at ``q_held`` whatever its set point, until the gripper opens."""

        def __init__(self, q_held):
            super().__init__(q_held)
            self.q_held, self.commands = np.array(q_held, dtype=float), []

        def joint_positions(self):
            return self.q_held.copy()

        def command_joint_positions(self, q):
            self.commands.append((len(self.gripper), np.array(q, dtype=float)))

    kinematics = RobotKinematics(base_pose_world((0.0, 0.0, 0.3), 0.0))
    T_now = _opened(XI_BOTTOM, math.radians(40.0))
    T_now[:3, :3] = exp_twist_matrix(XI_BOTTOM, 0.7 * math.radians(40.0))[:3, :3] @ _grasp0()[:3, :3]
    config = OpeningConfig()
    q_held, ok = DifferentialIK(kinematics, config.ik).solve(HOME_Q_RAD, T_now, max_steps=3000)
    assert ok
    q_pulling = q_held + np.array([0.03, -0.03, 0.0, 0.03, 0.0, -0.03, 0.0])  # the set point pulling on
    robot = HeldArm(q_held)
    push = PushFinish(robot, kinematics, plan_push(XI_BOTTOM, _grasp0(), T_now, _face_points(), math.radians(60.0)),
                      q_pulling, config)
    assert push.feasible, push.infeasible_reason
    while not robot.gripper and robot.t < 2.0:
        push.cycle()
    assert robot.gripper == [False] and robot.t >= PushConfig().relax_s
    before = [q for opened, q in robot.commands if opened == 0]
    np.testing.assert_allclose(before[-1], q_held, atol=1e-9)  # let go where the arm is
    steps = np.abs(np.diff([q_pulling] + before, axis=0))
    assert np.all(steps <= config.ik.max_velocity_rad_s * config.dt_s + 1e-12)  # and got there no faster than the IK


def test_a_push_whose_poses_would_go_through_the_floor_is_not_started():
    """Seed 14 #9: from a wrist on the floor, the IK's solve backed off 2.3 cm into it."""
    from screwgraph.control.differential_ik import DifferentialIK
    from screwgraph.control.opening_config import OpeningConfig
    from screwgraph.control.push_finish import PushFinish
    from screwgraph.control.robot_kinematics import RobotKinematics, base_pose_world
    from screwgraph.robots.iiwa14 import HOME_Q_RAD

    class SunkenFloor(RobotKinematics):
        """Every configuration 10 m lower: each pose through the floor."""

        def lowest_point_world_m(self, q_rad):
            return super().lowest_point_world_m(q_rad) - 10.0

    kinematics = SunkenFloor(base_pose_world((0.0, 0.0, 0.3), 0.0))
    T_now = _opened(XI_BOTTOM, math.radians(40.0))
    T_now[:3, :3] = exp_twist_matrix(XI_BOTTOM, 0.7 * math.radians(40.0))[:3, :3] @ _grasp0()[:3, :3]
    q, ok = DifferentialIK(kinematics, OpeningConfig().ik).solve(HOME_Q_RAD, T_now, max_steps=3000)
    assert ok
    push = PushFinish(_KinematicRobot(q), kinematics, plan_push(XI_BOTTOM, _grasp0(), T_now, _face_points(),
                                                                math.radians(60.0)), q)
    assert not push.feasible
    assert "the arm would go through the floor at the push's back off pose" in push.infeasible_reason


def test_a_carry_back_lets_go_that_much_earlier_on_the_arc():
    """Where no back-off is reachable, the grasp may carry the flap back first (seed 15 #141, #297)."""
    target = math.radians(60.0)
    carried = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, math.radians(45.0)), _face_points(), target,
                        carry_back_rad=math.radians(10.0))
    there = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, math.radians(35.0)), _face_points(), target)
    assert carried.contact is not None, carried.reason
    assert carried.carry_back_rad == pytest.approx(math.radians(10.0)) and there.carry_back_rad == 0.0
    assert carried.theta_now_rad == pytest.approx(math.radians(35.0), abs=1e-9)
    assert carried.push_rad == pytest.approx(there.push_rad, abs=1e-9)
    assert carried.contact == pytest.approx(there.contact, abs=1e-9)
    assert carried.T_world_grasp_now == pytest.approx(_opened(XI_BOTTOM, math.radians(35.0)), abs=1e-9)
    assert carried.reason == "carry it back 10 deg, then push the flap 31 deg on from the estimated 35"
    # Not back past where the opening started.
    short = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, math.radians(8.0)), _face_points(), target,
                      carry_back_rad=math.radians(10.0))
    assert short.contact is None
    assert short.reason == "the estimate says it opened 8 deg: too little to carry it back 10 deg"
    with pytest.raises(InputError, match="carry_back_rad must be an angle of 0 or more"):
        plan_push(XI_BOTTOM, _grasp0(), _grasp0(), _face_points(), target, carry_back_rad=-0.1)


@pytest.mark.parametrize("value", [(0.0,), (10.0, 50.0), ("far",)])
def test_bad_carry_backs_are_refused(value):
    with pytest.raises(InputError, match="PushConfig.carry_backs_deg must be angles above 0 and up to 45 deg"):
        PushConfig(carry_backs_deg=value)


def test_a_carried_back_push_carries_the_flap_back_along_the_arc_before_letting_go():
    from screwgraph.control.differential_ik import DifferentialIK
    from screwgraph.control.opening_config import OpeningConfig
    from screwgraph.control.push_finish import PushFinish
    from screwgraph.control.robot_kinematics import RobotKinematics, base_pose_world
    from screwgraph.robots.iiwa14 import HOME_Q_RAD

    kinematics = RobotKinematics(base_pose_world((0.0, 0.0, 0.3), 0.0))
    T_now = _opened(XI_BOTTOM, math.radians(45.0))
    T_now[:3, :3] = exp_twist_matrix(XI_BOTTOM, 0.7 * math.radians(45.0))[:3, :3] @ _grasp0()[:3, :3]
    q, ok = DifferentialIK(kinematics, OpeningConfig().ik).solve(HOME_Q_RAD, T_now, max_steps=3000)
    assert ok
    T_start = kinematics.T_world_grasp(q)  # within the IK's tolerance of T_now
    plan = plan_push(XI_BOTTOM, _grasp0(), T_start, _face_points(), math.radians(60.0),
                     carry_back_rad=math.radians(15.0))
    robot = _KinematicRobot(q)
    push = PushFinish(robot, kinematics, plan, q)
    assert push.feasible, push.infeasible_reason
    def angle_deg(p):  # the grasp's angle about the hinge, from where the opening started
        d, d0 = p - HINGE_POINT, HANDLE - HINGE_POINT
        return math.degrees(math.atan2(-d[0], d[2]) - math.atan2(-d0[0], d0[2]))

    angles, off_arc = [], []
    while not robot.gripper and robot.t < 10.0:
        push.cycle()
        p = kinematics.T_world_grasp(robot.q)[:3, 3]
        angles.append(angle_deg(p))
        off_arc.append(abs(np.linalg.norm((p - HINGE_POINT)[[0, 2]]) - np.linalg.norm((HANDLE - HINGE_POINT)[[0, 2]])))
    assert robot.gripper == [False]
    assert [e for _, e in push.events][:2] == ["push: carry_back", "push: release"]
    assert angles[0] == pytest.approx(45.0, abs=1.0) and angles[-1] == pytest.approx(30.0, abs=1.0)
    assert np.all(np.diff(angles) < 0.05)  # back, never on
    assert max(off_arc) < 5e-3  # along the estimated arc, within the IK's tracking
    np.testing.assert_allclose(kinematics.T_world_grasp(robot.q), plan.T_world_grasp_now, atol=5e-3)


def test_the_push_step_tries_carry_backs_in_turn_when_no_back_off_is_reachable(monkeypatch):
    from screwgraph.screw import JointType
    from screwgraph.trials import push_step

    class _Estimate:
        joint_type, twist_world = JointType.REVOLUTE, XI_BOTTOM

    class _Stopped:
        def __init__(self, theta):
            self.T_world_grasp0, T_now = _grasp0(), _opened(XI_BOTTOM, theta)
            self.robot = type("Robot", (), {"joint_positions": lambda _: np.zeros(7)})()
            self.kinematics = type("Kinematics", (), {"T_world_grasp": lambda _, q: T_now})()
            self.q_cmd, self.config = np.zeros(7), None

    tried = []

    def push_finish(feasible_from_deg):
        class _Push:
            def __init__(self, robot, kinematics, plan, q_cmd, opening, config):
                tried.append(round(math.degrees(plan.carry_back_rad)))
                self.feasible = tried[-1] >= feasible_from_deg
                self.infeasible_reason = "the arm cannot reach the push's back off pose"
        return _Push

    seen = type("Seen", (), {"part_world": _face_points()})()
    monkeypatch.setattr(push_step, "PushFinish", push_finish(20))
    record, push = push_step.plan_flap_push(_Estimate(), _Stopped(math.radians(45.0)), seen, math.radians(60.0))
    assert tried == [0, 10, 20] and push is not None
    assert record == {"pushed": True, "carry_back_deg": 20.0,
                      "summary": "carry it back 20 deg, then push the flap 41 deg on from the estimated 25"}
    tried.clear()
    monkeypatch.setattr(push_step, "PushFinish", push_finish(90))
    record, push = push_step.plan_flap_push(_Estimate(), _Stopped(math.radians(45.0)), seen, math.radians(60.0))
    assert tried == [0, 10, 20] and push is None
    assert record["reason"] == ("the arm cannot reach the push's back off pose; carried back 10 deg: the arm cannot "
                                "reach the push's back off pose; carried back 20 deg: the arm cannot reach the "
                                "push's back off pose")
    tried.clear()
    # Never back to where pressing down would not open it.
    record, push = push_step.plan_flap_push(_Estimate(), _Stopped(math.radians(30.0)), seen, math.radians(60.0))
    assert tried == [0] and push is None
    assert record["reason"].endswith("carried back 10 deg: pressing down would not open it (not a bottom flap, "
                                     "or not open far enough)")


def _stopped_at(theta_deg, base=(0.0, 0.0, 0.3)):
    """The arm at ``base`` holding the synthetic flap's handle at ``theta_deg`` (the gripper turned by 70 % of the
    part, as the pads' friction turns it), and the kinematics."""
    from screwgraph.control.differential_ik import DifferentialIK
    from screwgraph.control.opening_config import OpeningConfig
    from screwgraph.control.robot_kinematics import RobotKinematics, base_pose_world
    from screwgraph.robots.iiwa14 import HOME_Q_RAD

    kinematics = RobotKinematics(base_pose_world(base, 0.0))
    theta = math.radians(theta_deg)
    T_now = _opened(XI_BOTTOM, theta)
    T_now[:3, :3] = exp_twist_matrix(XI_BOTTOM, 0.7 * theta)[:3, :3] @ _grasp0()[:3, :3]
    q, ok = DifferentialIK(kinematics, OpeningConfig().ik).solve(HOME_Q_RAD, T_now, max_steps=3000)
    assert ok
    return kinematics, q


def test_letting_go_alone_releases_backs_off_and_ends_there():
    from screwgraph.control.push_finish import PushFinish

    kinematics, q = _stopped_at(40.0)
    plan = plan_push(XI_BOTTOM, _grasp0(), kinematics.T_world_grasp(q), _face_points(), math.radians(60.0))
    robot = _KinematicRobot(q)
    let_go = PushFinish(robot, kinematics, plan, q, part="let_go")
    assert let_go.feasible, let_go.infeasible_reason
    while not let_go.finished and robot.t < 10.0:
        let_go.cycle()
    assert [e for _, e in let_go.events] == ["push: release", "push: back_off", "push: done"]
    assert robot.gripper == [False] and let_go.failure is None
    back = kinematics.T_world_grasp(robot.q)
    assert np.linalg.norm(back[:3, 3] - plan.T_world_grasp_now[:3, 3]) == pytest.approx(PushConfig().back_offs_m[0][0],
                                                                                         abs=5e-3)


def test_the_press_alone_goes_from_home_over_the_edge_and_presses_the_flap_past_the_target():
    """The second half of a push from another stance: the arm at home with its gripper open, nearer the flap."""
    from screwgraph.control.push_finish import PushFinish
    from screwgraph.control.robot_kinematics import RobotKinematics, base_pose_world
    from screwgraph.robots.iiwa14 import HOME_Q_RAD, JOINT_LIMITS

    theta, target = math.radians(40.0), math.radians(60.0)
    plan = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, theta), _face_points(), target)
    kinematics = RobotKinematics(base_pose_world((0.2, 0.0, 0.3), 0.0))
    robot = _KinematicRobot(HOME_Q_RAD)
    press = PushFinish(robot, kinematics, plan, HOME_Q_RAD, part="press")
    assert press.feasible, press.infeasible_reason
    while not press.finished and robot.t < 30.0:
        press.cycle()
        assert np.all(robot.q >= JOINT_LIMITS.lower_rad) and np.all(robot.q <= JOINT_LIMITS.upper_rad)
    assert [e for _, e in press.events] == ["push: over_edge", "push: descend", "push: push", "push: lift", "push: done"]
    assert robot.gripper == [True]  # closed to press; it never held anything
    assert plan.theta_now_rad + press.pushed_rad >= target + 0.99 * PushConfig().overshoot_rad


def test_the_press_alone_is_refused_where_the_arm_would_hit_what_was_seen():
    from screwgraph.control.push_finish import PushFinish
    from screwgraph.control.robot_kinematics import RobotKinematics, base_pose_world
    from screwgraph.robots.iiwa14 import HOME_Q_RAD

    plan = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, math.radians(40.0)), _face_points(), math.radians(60.0))
    kinematics = RobotKinematics(base_pose_world((0.2, 0.0, 0.3), 0.0))
    # A wall of points where the elbow goes (above the arm's base, in front of the flap).
    y, z = np.meshgrid(np.linspace(-0.6, 0.6, 25), np.linspace(0.3, 1.4, 23))
    wall = np.column_stack([np.full(y.size, 0.5), y.ravel(), z.ravel()])
    press = PushFinish(None, kinematics, plan, HOME_Q_RAD, part="press", q_start=HOME_Q_RAD, clear_of=(wall, np.zeros((0, 3)), 0.02))
    assert not press.feasible
    assert "the arm would hit what was seen" in press.infeasible_reason


@pytest.mark.parametrize("kwargs, match", [
    ({"part": "half"}, "part must be one of all, let_go, press"),
    ({"robot": None}, "without a robot, give q_start"),
])
def test_bad_push_parts_are_refused(kwargs, match):
    from screwgraph.control.push_finish import PushFinish
    from screwgraph.control.robot_kinematics import RobotKinematics
    from screwgraph.robots.iiwa14 import HOME_Q_RAD

    plan = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, math.radians(40.0)), _face_points(), math.radians(60.0))
    args = {"robot": _KinematicRobot(HOME_Q_RAD), **kwargs}
    with pytest.raises(InputError, match=match):
        PushFinish(args.pop("robot"), RobotKinematics(), plan, HOME_Q_RAD, **args)
    carried = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, math.radians(40.0)), _face_points(),
                        math.radians(60.0), carry_back_rad=math.radians(10.0))
    with pytest.raises(InputError, match="a press alone cannot carry the flap back"):
        PushFinish(_KinematicRobot(HOME_Q_RAD), RobotKinematics(), carried, HOME_Q_RAD, part="press")


def test_a_push_stance_is_chosen_clear_of_the_open_flap_from_which_the_press_is_reachable():
    """Seed 16 #9 and #273: no push was reachable from the stance that suited the pull."""
    from screwgraph.control.base_placement import BasePlacementConfig, _platform_clear
    from screwgraph.control.push_finish import PushFinish
    from screwgraph.control.push_stance import choose_push_stance, flap_points
    from screwgraph.control.robot_kinematics import RobotKinematics
    from screwgraph.robots.iiwa14 import HOME_Q_RAD

    plan = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, math.radians(40.0)), _face_points(), math.radians(60.0))
    stance = choose_push_stance(plan, _grasp0(), (0.02, 0.3), _face_points())
    assert stance.T_world_base is not None, stance.reason
    assert stance.n_checked >= 1 and stance.tilt_deg in PushConfig().tilts_deg
    x, y, _ = stance.position_world_m
    assert x < 1.0 - 0.3  # in front of the part
    swept = flap_points(plan, _face_points(), np.linspace(plan.theta_now_rad, plan.theta_now_rad + plan.push_rad, 4))
    assert _platform_clear(stance.T_world_base, swept, HANDLE, -_grasp0()[:3, 2], BasePlacementConfig())  # out of the face
    press = PushFinish(None, RobotKinematics(stance.T_world_base), plan, HOME_Q_RAD, part="press", q_start=HOME_Q_RAD)
    assert press.feasible, press.infeasible_reason
    # Nothing seen of the part: no stance, and why.
    assert choose_push_stance(plan, _grasp0(), (0.3,), np.zeros((0, 3))).reason == "the part's points were not seen"


def test_the_flap_s_points_turn_along_the_estimated_arc():
    from screwgraph.control.push_stance import flap_points

    plan = plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, math.radians(40.0)), _face_points(), math.radians(60.0))
    top = np.array([[1.0, 0.0, 0.5]])  # the free edge, closed: 0.4 m above the hinge
    turned = flap_points(plan, top, [0.0, math.radians(90.0)])
    assert turned == pytest.approx(np.array([[1.0, 0.0, 0.5], [0.6, 0.0, 0.1]]), abs=1e-9)
    assert len(flap_points(plan, _face_points(), [0.0], max_points=50)) == 50


_CAMERA = np.array([-0.5, 0.0, 0.45])  # level with the gap between the flap and the front above


def _frame_of(points_world, extra_world=None):
    """A camera 1.5 m in front of the synthetic face (x = 1), level with z = 0.45, looking along +x, whose depth image holds
    ``points_world`` (and ``extra_world``), each splatted on a 3 x 3 patch, the nearest winning."""
    from screwgraph.robot_interface import RGBDFrame

    K = np.array([[400.0, 0.0, 160.0], [0.0, 400.0, 120.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # x right, y down, z along +x
    T[:3, 3] = _CAMERA
    depth = np.zeros((240, 320), dtype=np.float32)
    pts = np.vstack([points_world, np.zeros((0, 3)) if extra_world is None else extra_world])
    cam = (pts - T[:3, 3]) @ T[:3, :3]
    for (x, y, z) in cam:
        u, v = int(round(K[0, 0] * x / z + K[0, 2])), int(round(K[1, 1] * y / z + K[1, 2]))
        if not (0 <= u < 320 and 0 <= v < 240):
            continue
        patch = depth[max(v - 1, 0):v + 2, max(u - 1, 0):u + 2]
        patch[(patch == 0) | (patch > z)] = z
    return RGBDFrame(rgb=np.zeros((240, 320, 3), np.uint8), depth_m=depth, K=K, T_world_cam=T)


def test_a_new_view_tells_the_points_that_stayed_from_those_seen_past_and_those_hidden():
    from screwgraph.perception.moved_part import HIDDEN, IN_PLACE, SEEN_PAST, view_change

    points = np.array([[1.0, 0.0, 0.3], [1.0, 0.1, 0.4], [1.0, -0.1, 0.2]])
    wall_behind = _CAMERA + 1.2 * (points[1:2] - _CAMERA)  # the second point has gone: the view sees past it
    arm_in_front = _CAMERA + 0.8 * (points[2:3] - _CAMERA)  # the third is behind something nearer now
    frame = _frame_of(points[:1], np.vstack([wall_behind, arm_in_front]))
    assert view_change(points, frame).tolist() == [IN_PLACE, SEEN_PAST, HIDDEN]
    out_of_view = np.array([[1.0, 5.0, 0.3]])
    assert view_change(out_of_view, frame).tolist() == [HIDDEN]
    with pytest.raises(InputError, match=r"points_world must be \(n, 3\)"):
        view_change(np.zeros((3, 2)), frame)
    with pytest.raises(InputError, match="tolerance_m must be a positive number of metres"):
        view_change(points, frame, tolerance_m=0.0)


def test_looking_again_cuts_a_mask_that_ran_over_the_front_above_to_the_flap_that_moved():
    """Seed 16 #9 and #273: the click's mask went on over the coplanar front above the flap."""
    from types import SimpleNamespace

    from screwgraph.screw import JointType
    from screwgraph.trials.push_step import part_seen_moving

    flap = _face_points(top_z=0.45)  # the flap, 0.35 m tall (its hinge at z = 0.1)
    above = _face_points(top_z=0.8, bottom_z=0.46)  # the front above it, which stayed
    theta = math.radians(40.0)
    moved_flap = flap @ exp_twist_matrix(XI_BOTTOM, theta)[:3, :3].T + exp_twist_matrix(XI_BOTTOM, theta)[:3, 3]
    behind = _CAMERA + 1.3 * (flap - _CAMERA)  # where the flap was, the view now sees into the cabinet
    frame = _frame_of(above, np.vstack([behind, moved_flap]))
    estimate = SimpleNamespace(joint_type=JointType.REVOLUTE, twist_world=XI_BOTTOM)
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Seen:
        part_world: np.ndarray
        obstacles_world: np.ndarray

    seen = Seen(np.vstack([flap, above]), np.zeros((0, 3)))
    cut, record = part_seen_moving(seen, lambda: frame, estimate, _grasp0(), _opened(XI_BOTTOM, theta))
    assert record["used"] and record["points_before"] == len(flap) + len(above)
    assert cut.part_world[:, 2].max() <= 0.45 + 1e-9  # only the flap ...
    assert record["points_moved"] >= 0.5 * len(flap)  # ... half of it or more (the rest hidden by itself, turned nearer)
    assert len(cut.obstacles_world) == len(flap) + len(above) - record["points_moved"]  # the rest: obstacles
    # Its free edge is the flap's again: 0.35 m from the hinge, not the front above's 0.7.
    assert plan_push(XI_BOTTOM, _grasp0(), _opened(XI_BOTTOM, theta), cut.part_world, math.radians(60.0)).edge == \
        pytest.approx(HINGE_POINT + 0.35 * np.array([-math.sin(theta), 0.0, math.cos(theta)]), abs=0.02)
    # Opened too little to tell: the view is left as it was.
    small = math.radians(10.0)
    same, record = part_seen_moving(seen, lambda: frame, estimate, _grasp0(), _opened(XI_BOTTOM, small))
    assert same is seen and not record["used"]
