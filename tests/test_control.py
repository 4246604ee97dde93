"""Tests of the control layer: kinematics, differential IK, opening schedule, priors, controller helpers."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import gtsam
import mink
import mujoco
import numpy as np
import pytest

from screwgraph.control.compliant_opening import CompliantOpening
from screwgraph.control.cpu_stopwatch import CpuStopwatch
from screwgraph.control.differential_ik import DifferentialIK, IKConfig, pose_error
from screwgraph.control.exploration import CompliantProbe, Exploration, probe_directions
from screwgraph.control.grasp_motions import (
    follow_measured_rotation,
    grasp_candidates,
    offset_along_approach,
)
from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.opening_controller import OpeningController
from screwgraph.control.opening_schedule import (
    OpeningSchedule,
    exp_twist_matrix,
    measured_progress,
    path_residuals_m,
    target_pose,
)
from screwgraph.control.prior_source import (
    PRIOR_KINDS,
    make_prior,
    pull_back_twist_world,
)
from screwgraph.control.robot_kinematics import RobotKinematics, base_pose_world
from screwgraph.errors import InputError
from screwgraph.metrics import axis_angle_error
from screwgraph.robots.iiwa14 import HOME_Q_RAD, JOINT_LIMITS
from screwgraph.screw import (
    JointType,
    point_velocity,
    screw_parameters_from_twist,
    twist_from_joint,
)
from screwgraph.synthetic import JointTruth
from screwgraph.world.scene import DEFAULT_SCENE, SceneDescription
from screwgraph.world.sim_world import SimWorld

CONTROL_DIR = Path(__file__).resolve().parents[1] / "src" / "screwgraph" / "control"


def _random_q(rng: np.random.Generator, shrink: float = 0.9) -> np.ndarray:
    return rng.uniform(shrink * JOINT_LIMITS.lower_rad, shrink * JOINT_LIMITS.upper_rad)


def _random_pose(rng: np.random.Generator, centre, spread_m: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = gtsam.Rot3.Expmap(rng.normal(size=3)).matrix()
    T[:3, 3] = np.asarray(centre) + rng.uniform(-spread_m, spread_m, 3)
    return T


# --- the control package is simulator-free ---------------------------------------------------------


def test_control_package_never_imports_the_simulator():
    for path in CONTROL_DIR.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            assert not any(n.startswith("screwgraph.world") for n in names), f"{path.name} imports {names}"


# --- forward kinematics ----------------------------------------------------------------------------


def test_forward_kinematics_matches_the_simulators_tcp_site_for_a_moved_and_turned_base():
    desc = SceneDescription(cabinets=DEFAULT_SCENE.cabinets, robot_base_position_world_m=(0.1, -0.2, 0.05),
                            robot_base_yaw_deg=30.0)
    world = SimWorld(desc)
    kinematics = RobotKinematics(base_pose_world((0.1, -0.2, 0.05), math.radians(30.0)))
    np.testing.assert_allclose(kinematics.T_world_base, world.T_world_base, atol=1e-12)
    rng = np.random.default_rng(1)
    qadr = [world.model.jnt_qposadr[world.model.joint(f"robot/joint{i}").id] for i in range(1, 8)]
    for _ in range(20):
        q = _random_q(rng)
        world.data.qpos[qadr] = q
        mujoco.mj_kinematics(world.model, world.data)
        # Same model description, same arithmetic: agreement to round-off.
        np.testing.assert_allclose(kinematics.T_world_grasp(q), world.tcp_pose_world(), atol=1e-9)


def test_tcp_jacobian_matches_finite_differences():
    kinematics = RobotKinematics(base_pose_world((0.3, 0.1, 0.0), 0.7))
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = _random_q(rng, 0.8)
        J = kinematics.jacobian_world(q)
        T = kinematics.T_world_grasp(q)
        h = 1e-6
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = h
            T2 = kinematics.T_world_grasp(q + dq)
            omega = np.asarray(gtsam.Rot3.Logmap(gtsam.Rot3(T2[:3, :3] @ T[:3, :3].T))) / h
            v = (T2[:3, 3] - T[:3, 3]) / h
            # First-order finite differences with h = 1e-6: errors of order h x curvature (< 1e-5).
            np.testing.assert_allclose(J[:, j], np.concatenate([omega, v]), atol=1e-5)


def test_kinematics_rejects_bad_joint_vectors_and_base_poses():
    kinematics = RobotKinematics()
    with pytest.raises(InputError, match="7 finite joint angles"):
        kinematics.T_world_grasp(np.zeros(6))
    with pytest.raises(InputError, match="rigid transform"):
        RobotKinematics(np.diag([2.0, 1.0, 1.0, 1.0]))


# --- differential IK -------------------------------------------------------------------------------


def test_ik_reaches_reachable_targets_within_1mm_and_1deg():
    kinematics = RobotKinematics()
    ik = DifferentialIK(kinematics)
    rng = np.random.default_rng(3)
    for _ in range(15):
        # Targets that some configuration inside the IK's range (datasheet minus margin) reaches.
        q_goal = np.clip(HOME_Q_RAD + rng.uniform(-0.4, 0.4, 7), ik.config.lower_rad + 0.1, ik.config.upper_rad - 0.1)
        T_target = kinematics.T_world_grasp(q_goal)
        q, converged = ik.solve(HOME_Q_RAD, T_target, max_steps=1500, tolerance_m=1e-3, tolerance_rad=np.deg2rad(1.0))
        distance, angle = pose_error(kinematics.T_world_grasp(q), T_target)
        assert converged, (distance, angle)
        assert distance <= 1e-3 and angle <= np.deg2rad(1.0)


def test_ik_steps_never_exceed_position_or_velocity_bounds_even_for_unreachable_targets():
    kinematics = RobotKinematics()
    config = IKConfig()
    ik = DifferentialIK(kinematics, config)
    rng = np.random.default_rng(4)
    dt = 0.01
    # The QP's solution meets its bounds to ~1e-9 and the step is clipped to them, so 1e-12 is plenty.
    max_step = config.max_velocity_rad_s * dt + 1e-12
    for trial in range(12):
        q = _random_q(rng, 0.98)
        # Half of the targets lie 2-3 m away (far outside the 0.82 m reach), the rest near the arm.
        far = trial % 2 == 0
        T_target = _random_pose(rng, (2.5, 0.0, 0.5) if far else (0.5, 0.0, 0.6), 0.5 if far else 0.3)
        for _ in range(150):
            q_next = ik.step(q, T_target, dt)
            assert np.all(q_next >= JOINT_LIMITS.lower_rad) and np.all(q_next <= JOINT_LIMITS.upper_rad)
            assert np.all(np.abs(q_next - q) <= max_step)
            q = q_next


def test_ik_keeps_the_margin_to_the_joint_limits_when_starting_inside_it():
    ik = DifferentialIK(RobotKinematics())
    q = HOME_Q_RAD.copy()
    T_far = _random_pose(np.random.default_rng(5), (3.0, 3.0, 3.0), 0.1)
    for _ in range(800):
        q = ik.step(q, T_far, 0.01)
    assert np.all(q >= ik.config.lower_rad - 1e-9) and np.all(q <= ik.config.upper_rad + 1e-9)


def test_ik_rejects_a_linearisation_point_outside_the_joint_ranges():
    ik = DifferentialIK(RobotKinematics())
    q = HOME_Q_RAD.copy()
    q[1] = 3.0
    with pytest.raises(InputError, match="outside the joint ranges"):
        ik.step(q, np.eye(4), 0.01)


# --- opening schedule ------------------------------------------------------------------------------

REVOLUTE_XI = twist_from_joint(JointType.REVOLUTE, [0.0, 0.0, -1.0], [0.8, 0.4, 0.4])
PRISMATIC_XI = twist_from_joint(JointType.PRISMATIC, [-1.0, 0.0, 0.0])
T_GRASP0 = np.array([[0.0, 0.0, 1.0, 0.735], [0.0, 1.0, 0.0, 0.06], [-1.0, 0.0, 0.0, 0.425], [0, 0, 0, 1.0]])


def test_schedule_advances_at_g_v_reverses_at_the_limit_and_finishes_closed():
    schedule = OpeningSchedule(rate=0.2, limit=1.0, max_lead=0.1, reverse=True)
    theta_measured, thetas = 0.0, []
    for _ in range(2000):
        theta = schedule.step(theta_measured, 0.01)
        thetas.append(theta)
        theta_measured = theta  # a perfectly tracking arm
        if schedule.finished:
            break
    thetas = np.array(thetas)
    assert schedule.finished
    # It turns back once the measured progress is within the tolerance of the limit (and of 0).
    assert 1.0 - schedule.tolerance <= thetas.max() <= 1.0
    assert thetas[-1] <= schedule.tolerance + 0.002
    np.testing.assert_allclose(thetas[1:50] - thetas[:49], 0.002, atol=1e-12)  # g_v dt
    peak = int(np.argmax(thetas))
    assert np.all(np.diff(thetas[:peak + 1]) >= 0) and np.all(np.diff(thetas[peak:]) <= 1e-12)


def test_schedule_stops_at_the_limit_without_reversal():
    schedule = OpeningSchedule(rate=0.5, limit=0.3, max_lead=0.05, reverse=False)
    theta = 0.0
    for _ in range(200):
        theta = schedule.step(theta, 0.01)
    assert schedule.finished and 0.3 - schedule.tolerance <= theta <= 0.3


def test_schedule_is_anchored_to_the_measured_progress_and_cannot_wind_up():
    schedule = OpeningSchedule(rate=0.2, limit=1.5, max_lead=0.05)
    for _ in range(1000):  # the object does not move at all
        theta = schedule.step(0.0, 0.01)
        assert theta <= 0.05 + 1e-12
    # Once the object gives way, the set point leads the measured progress by at most max_lead.
    for measured in np.linspace(0.0, 0.6, 300):
        theta = schedule.step(float(measured), 0.01)
        assert measured - 1e-12 <= theta <= measured + 0.05 + 1e-12


def test_schedule_rebase_restarts_from_the_measured_progress():
    schedule = OpeningSchedule(rate=0.2, limit=1.0, max_lead=0.1, theta=0.5)
    schedule.reconfigure(0.05, 0.3, 0.03)
    schedule.rebase(0.12)
    assert schedule.step(0.12, 0.01) == pytest.approx(0.12 + 0.0005)


def test_schedule_rejects_non_positive_settings():
    with pytest.raises(InputError, match="rate"):
        OpeningSchedule(rate=0.0, limit=1.0, max_lead=0.1)


@pytest.mark.parametrize("xi", [REVOLUTE_XI, PRISMATIC_XI, twist_from_joint(JointType.REVOLUTE, [0, 1, 0], [0.8, 0, 0.95])])
@pytest.mark.parametrize("theta", [0.0, 1e-6, 0.3, 1.2])
def test_target_pose_follows_the_twist_and_its_progress_is_recovered(xi, theta):
    T = target_pose(xi, theta, T_GRASP0)
    expected = gtsam.Pose3.Expmap(np.asarray(xi) * theta).compose(gtsam.Pose3(T_GRASP0)).matrix()
    np.testing.assert_allclose(T, expected, atol=1e-12)
    assert measured_progress(xi, T_GRASP0, T) == pytest.approx(theta, abs=1e-9)


def test_progress_near_the_axis_is_read_from_the_orientation():
    xi = twist_from_joint(JointType.REVOLUTE, [0.0, 0.0, 1.0], T_GRASP0[:3, 3] + [0.0, 0.01, 0.0])
    T = target_pose(xi, 0.4, T_GRASP0)
    assert measured_progress(xi, T_GRASP0, T) == pytest.approx(0.4, abs=1e-9)


def test_exp_twist_matrix_matches_gtsam_for_a_screw_with_pitch():
    xi = np.array([0.0, 0.6, 0.8, 0.3, -0.2, 0.5])
    np.testing.assert_allclose(exp_twist_matrix(xi, 0.7), gtsam.Pose3.Expmap(xi * 0.7).matrix(), atol=1e-12)


def test_path_residuals_vanish_on_the_path_and_measure_the_distance_off_it():
    for xi in (REVOLUTE_XI, PRISMATIC_XI):
        points = np.array([target_pose(xi, th, T_GRASP0)[:3, 3] for th in np.linspace(0, 0.5, 20)])
        np.testing.assert_allclose(path_residuals_m(xi, points[0], points), 0.0, atol=1e-12)
        off = points + [0.0, 0.0, 0.01]  # both paths lie in a horizontal plane
        np.testing.assert_allclose(path_residuals_m(xi, points[0], off)[1:], 0.01, atol=1e-12)


# --- priors ----------------------------------------------------------------------------------------


def _door_truth() -> JointTruth:
    return JointTruth(JointType.REVOLUTE, REVOLUTE_XI, gtsam.Pose3(T_GRASP0), 0.34)


def _drawer_truth() -> JointTruth:
    return JointTruth(JointType.PRISMATIC, PRISMATIC_XI, gtsam.Pose3(T_GRASP0))


T_HANDLE = np.array([[0.0, 0.0, -1.0, 0.735], [0.0, 1.0, 0.0, 0.06], [1.0, 0.0, 0.0, 0.425], [0, 0, 0, 1.0]])


def test_no_prior_and_the_pull_back_guess_along_the_handle_normal():
    guess = make_prior("none", T_HANDLE)
    assert guess.prior is None and guess.joint_type is None
    np.testing.assert_allclose(pull_back_twist_world(T_HANDLE), [0, 0, 0, -1, 0, 0], atol=1e-12)


@pytest.mark.parametrize("truth", [_door_truth(), _drawer_truth()])
def test_truth_prior_equals_the_truth(truth):
    guess = make_prior("truth", T_HANDLE, truth)
    np.testing.assert_array_equal(guess.twist_world, truth.twist_world)
    assert guess.joint_type is truth.joint_type and not guess.wrong_type


def test_wrong_prior_of_a_door_is_a_prismatic_pull_along_the_handle_normal():
    guess = make_prior("wrong", T_HANDLE, _door_truth(), rng=np.random.default_rng(0))
    assert guess.joint_type is JointType.PRISMATIC and guess.wrong_type
    np.testing.assert_allclose(guess.twist_world, [0, 0, 0, -1, 0, 0], atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_wrong_prior_of_a_drawer_is_a_vertical_hinge_at_a_panel_edge_that_pulls_the_handle_out(seed):
    guess = make_prior("wrong", T_HANDLE, _drawer_truth(), rng=np.random.default_rng(seed), edge_offsets_m=(0.2, 0.25))
    assert guess.joint_type is JointType.REVOLUTE and guess.wrong_type
    params = screw_parameters_from_twist(guess.twist_world)
    assert abs(params.axis_direction[2]) == pytest.approx(1.0)
    # The hinge lies 0.2 m (left edge, +y seen from the robot) or 0.25 m (right edge) beside the handle.
    assert abs(params.axis_point[1] - T_HANDLE[1, 3]) in (pytest.approx(0.2), pytest.approx(0.25))
    assert point_velocity(guess.twist_world, T_HANDLE[:3, 3]) @ T_HANDLE[:3, 2] > 0


@pytest.mark.parametrize("angle_deg", [10.0, 20.0])
@pytest.mark.parametrize("truth", [_door_truth(), _drawer_truth()])
def test_noisy_prior_is_off_by_the_requested_angle(truth, angle_deg):
    guess = make_prior("noisy", T_HANDLE, truth, rng=np.random.default_rng(7), noise_angle_deg=angle_deg)
    assert guess.joint_type is truth.joint_type
    true_axis = screw_parameters_from_twist(truth.twist_world).axis_direction
    guessed = screw_parameters_from_twist(guess.twist_world)
    assert axis_angle_error(guessed.axis_direction, true_axis) == pytest.approx(np.deg2rad(angle_deg), abs=1e-9)
    p = T_HANDLE[:3, 3]
    assert point_velocity(guess.twist_world, p) @ point_velocity(truth.twist_world, p) > 0
    if truth.joint_type is JointType.REVOLUTE:  # the tilted hinge still passes where the true one does
        true_params = screw_parameters_from_twist(truth.twist_world)
        q_true = true_params.axis_point + true_axis * (true_axis @ (p - true_params.axis_point))
        d = q_true - guessed.axis_point
        assert np.linalg.norm(d - (d @ guessed.axis_direction) * guessed.axis_direction) < 1e-9


def test_prior_sources_validate_their_input():
    with pytest.raises(InputError, match="none, truth, wrong, noisy"):
        make_prior("flowbot", T_HANDLE)
    with pytest.raises(InputError, match="needs the true joint"):
        make_prior("truth", T_HANDLE)
    with pytest.raises(InputError, match="needs rng"):
        make_prior("noisy", T_HANDLE, _door_truth())
    assert PRIOR_KINDS == ("none", "truth", "wrong", "noisy")


# --- controller helpers ----------------------------------------------------------------------------


def test_grasp_candidates_approach_into_the_panel_and_close_across_the_bar():
    for T in grasp_candidates(T_HANDLE):
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], -T_HANDLE[:3, 2], atol=1e-12)  # approach = -handle z
        assert abs(R[:, 1] @ T_HANDLE[:3, 0]) < 1e-12  # closing direction perpendicular to the bar
        np.testing.assert_allclose(T[:3, 3], T_HANDLE[:3, 3])
    pre = offset_along_approach(grasp_candidates(T_HANDLE)[0], 0.1)
    np.testing.assert_allclose(pre[:3, 3], T_HANDLE[:3, 3] + 0.1 * T_HANDLE[:3, 2], atol=1e-12)


@pytest.mark.parametrize("fraction", [(0.0, 1.0, 1.0), (0.0, 0.3, 1.0), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)])
def test_follow_measured_rotation_commands_the_planned_fraction_of_the_rotation_per_tcp_axis(fraction):
    T_meas = grasp_candidates(T_HANDLE)[0]
    planned_from_meas = np.array([0.3, -0.2, 0.4])
    T_target = T_meas.copy()
    T_target[:3, :3] = T_meas[:3, :3] @ gtsam.Rot3.Expmap(planned_from_meas).matrix()
    T_target[:3, 3] += 0.02
    T = follow_measured_rotation(T_target, T_meas, fraction)
    np.testing.assert_allclose(T[:3, 3], T_target[:3, 3])
    rotvec = gtsam.Rot3.Logmap(gtsam.Rot3(T_meas[:3, :3].T @ T[:3, :3]))
    np.testing.assert_allclose(rotvec, np.asarray(fraction) * planned_from_meas, atol=1e-9)


def test_opening_config_splits_the_planned_rotation_by_free_rotation_mode():
    assert OpeningConfig(free_rotation="none").planned_rotation_fraction == (1.0, 1.0, 1.0)
    assert OpeningConfig(free_rotation="bar").planned_rotation_fraction == (0.0, 1.0, 1.0)
    assert OpeningConfig(closing_planned_fraction=0.25).planned_rotation_fraction == (0.0, 0.25, 1.0)
    with pytest.raises(InputError, match="closing_planned_fraction must be in \\[0, 1\\], got 1.5"):
        OpeningConfig(closing_planned_fraction=1.5)


def test_opening_config_rejects_an_unknown_free_rotation():
    with pytest.raises(InputError, match="free_rotation must be one of none, bar, bar_and_closing"):
        OpeningConfig(free_rotation="wrist")


def test_controller_fails_unreachable_for_a_handle_out_of_reach():
    world = SimWorld()
    T_far = T_HANDLE.copy()
    T_far[:3, 3] = [2.5, 0.0, 0.5]
    controller = OpeningController(world.robot, T_far, RobotKinematics(world.T_world_base))
    assert controller.finished and controller.failure == "unreachable"


def test_opening_config_validates_its_fields():
    with pytest.raises(InputError, match="tcp_speed_m_s"):
        OpeningConfig(tcp_speed_m_s=-1.0)
    with pytest.raises(InputError, match="opening_stiffness_nm_rad"):
        OpeningConfig(opening_stiffness_nm_rad=(1.0, 2.0))
    with pytest.raises(InputError, match="max_explorations"):
        OpeningConfig(max_explorations=-1)
    with pytest.raises(InputError, match="probe_success_m must be less than probe_distance_m"):
        OpeningConfig(probe_distance_m=0.01, probe_success_m=0.02)
    with pytest.raises(InputError, match="probe_dwell_s"):
        OpeningConfig(probe_dwell_s=-0.1)


# --- exploration -----------------------------------------------------------------------------------

BAR, ACROSS, NORMAL = T_HANDLE[:3, 0], T_HANDLE[:3, 1], T_HANDLE[:3, 2]


def test_probe_directions_of_a_stalled_pull_are_the_four_front_plane_directions_across_the_bar_first():
    directions = probe_directions(0.06 * NORMAL, BAR, ACROSS, NORMAL)
    np.testing.assert_allclose(directions, [ACROSS, -ACROSS, BAR, -BAR], atol=1e-12)
    # A wrong hinge just beside the handle pulls out of the panel and sideways: if that moved nothing,
    # the side it pulled towards is likely the closing one; a hinge farther away pulls too little sideways.
    directions = probe_directions(NORMAL + 1.0 * ACROSS, BAR, ACROSS, NORMAL)
    np.testing.assert_allclose(directions, [-ACROSS, BAR, -BAR, NORMAL, ACROSS], atol=1e-12)  # tried: last
    directions = probe_directions(NORMAL + 0.3 * ACROSS, BAR, ACROSS, NORMAL)
    np.testing.assert_allclose(directions, [ACROSS, -ACROSS, BAR, -BAR], atol=1e-12)
    # One that pulls mostly sideways leaves that side out (tried), but adds the pull out of the panel.
    directions = probe_directions(NORMAL + 3.0 * ACROSS, BAR, ACROSS, NORMAL)
    np.testing.assert_allclose(directions, [-ACROSS, BAR, -BAR, NORMAL], atol=1e-12)


def test_probe_directions_of_an_in_plane_guess_add_the_pull_out_and_the_guess_reversed_first():
    directions = probe_directions(-0.05 * ACROSS, BAR, ACROSS, NORMAL)
    np.testing.assert_allclose(directions, [ACROSS, BAR, -BAR, NORMAL], atol=1e-12)
    with pytest.raises(InputError, match="finite 3-vectors"):
        probe_directions(NORMAL, np.zeros(3), ACROSS, NORMAL)


def test_compliant_probe_releases_then_strokes_out_and_back_and_stops_where_the_grasp_follows():
    p0 = np.array([0.7, 0.1, 0.5])
    lead = 0.03 * NORMAL
    probe = CompliantProbe(p0, [ACROSS, -ACROSS], distance_m=0.025, speed_m_s=0.05, success_m=0.012, dwell_s=0.2,
                           t0=1.0, p_setpoint_world=p0 + lead)
    assert probe.release_s == pytest.approx(1.5 * 0.03 / 0.05) and probe.stroke_s == pytest.approx(0.75)
    assert probe.duration_s == pytest.approx(probe.release_s + 2 * (2 * 0.75 + 0.2))
    np.testing.assert_allclose(probe.offset(1.0), lead, atol=1e-12)  # starts at the set point
    t1 = 1.0 + probe.release_s  # released: the first stroke starts
    np.testing.assert_allclose(probe.offset(t1), 0.0, atol=1e-12)
    np.testing.assert_allclose(probe.offset(t1 + 0.75 + 0.1), 0.025 * ACROSS, atol=1e-12)  # dwell at the far end
    np.testing.assert_allclose(probe.offset(t1 + 1.7 - 1e-9), 0.0, atol=1e-9)  # back
    np.testing.assert_allclose(probe.offset(t1 + 1.7 + 0.75), -0.025 * ACROSS, atol=1e-12)  # second stroke
    ts = np.arange(1.0, 1.0 + probe.duration_s, 0.01)
    assert max(np.linalg.norm(probe.offset(t) - lead * (t <= 1.0)) for t in ts) <= 0.03 + 1e-9
    # A blocked first direction (the grasp gives 3 mm), a free second one (it follows the set point).
    for t in ts:
        offset = probe.offset(t)
        measured = p0 + (0.1 * offset if probe.index(t) == 0 else offset if probe.index(t) == 1 else 0.0)
        state = probe.update(t, measured)
        if state != "probing":
            break
    assert state == "moved" and probe.found_index == 1
    np.testing.assert_allclose(probe.found, -ACROSS)
    assert probe.best_progress_m[0] == pytest.approx(0.0025, abs=1e-6) and probe.best_progress_m[1] >= 0.012


def test_compliant_probe_takes_the_direction_the_grasp_moved_in_not_the_stroke_s():
    """A stroke at an angle to the part's rails moves the grasp along the rails (campaign seed 12, #29)."""
    p0 = np.zeros(3)
    rails = _unit_vector(np.cos(np.deg2rad(60.0)) * ACROSS + np.sin(np.deg2rad(60.0)) * BAR)  # 60 deg off the stroke
    probe = CompliantProbe(p0, [ACROSS, BAR], distance_m=0.025, speed_m_s=0.05, success_m=0.012, dwell_s=0.2, t0=0.0)
    state = "probing"
    for t in np.arange(0.0, probe.duration_s, 0.01):
        offset = probe.offset(t)
        # the part moves only along its rails, by the stroke's component along them, times 1.5 (the arm's
        # posture couples the stroke into the rails): along the stroke itself the grasp gains < 12 mm
        measured = p0 + 1.5 * (offset @ rails) * rails
        state = probe.update(t, measured)
        if state != "probing":
            break
    assert state == "moved" and probe.found_index == 0
    np.testing.assert_allclose(probe.found, rails, atol=1e-9)
    assert probe.best_progress_m[0] >= 0.012
    assert probe.best_progress_m[0] * (rails @ ACROSS) < 0.012  # along the stroke, it would not have counted


def _unit_vector(x):
    return np.asarray(x, dtype=float) / np.linalg.norm(x)


def test_compliant_probe_is_exhausted_when_nothing_moves():
    p0 = np.zeros(3)
    probe = CompliantProbe(p0, [ACROSS, BAR], 0.02, 0.05, 0.01, 0.0, t0=0.0)
    ts = np.arange(0.0, probe.duration_s + 0.05, 0.01)
    states = np.array([probe.update(t, p0 + 0.002 * ACROSS) for t in ts])
    assert set(states[ts < probe.duration_s - 1e-9]) == {"probing"}
    assert set(states[ts > probe.duration_s]) == {"exhausted"}
    assert probe.found is None and max(probe.best_progress_m) == pytest.approx(0.002)
    with pytest.raises(InputError, match="distance_m"):
        CompliantProbe(p0, [ACROSS], 0.0, 0.05, 0.01, 0.0, t0=0.0)


def test_exploration_releases_the_lead_rotation_and_keeps_the_measured_orientation_while_probing():
    T_meas = grasp_candidates(T_HANDLE)[0]
    T_set = T_meas.copy()
    T_set[:3, :3] = gtsam.Rot3.Rz(0.2).matrix() @ T_meas[:3, :3]
    T_set[:3, 3] += 0.03 * NORMAL
    exploration = Exploration(T_meas, T_set, NORMAL, OpeningConfig(), t0=0.0)
    assert len(exploration.directions) == 4
    np.testing.assert_allclose(exploration.target(0.0), T_set, atol=1e-9)
    t1 = exploration.probe.release_s
    T = exploration.target(t1 + exploration.probe.stroke_s)
    np.testing.assert_allclose(T[:3, :3], T_meas[:3, :3], atol=1e-12)
    assert np.linalg.norm(T[:3, 3] - T_meas[:3, 3]) == pytest.approx(OpeningConfig().probe_distance_m)



class _FakeEstimator:
    """Says ``before`` until a batch re-solve, then ``after``; positions along a quarter circle of 0.3 m."""

    def __init__(self, before: JointType, after: JointType):
        self.type, self.after, self.resolves = before, after, 0
        angles = np.linspace(0.0, np.pi / 3, 30)
        self.positions = np.column_stack([0.3 * np.sin(angles), 0.3 * (1 - np.cos(angles)), np.zeros(30)])

    def estimate(self, covariance=False):
        return type("Estimate", (), {"joint_type": self.type, "type_probabilities": None})()

    def trajectory(self):
        return type("Trajectory", (), {"positions_world": self.positions})()

    def solve_batch(self):
        self.resolves += 1
        self.type = self.after
        return self.estimate()


def _stopping_controller(estimator, xi_world, config=OpeningConfig()):
    from types import SimpleNamespace

    from screwgraph.control.estimate_supervisor import EstimateSupervisor

    schedule = SimpleNamespace(direction=0)
    return SimpleNamespace(config=config, estimator=estimator, xi_world=xi_world, events=[],
                           estimator_cpu=CpuStopwatch(), supervisor=EstimateSupervisor(config), _schedule=schedule)


def test_stopping_on_a_chord_re_solves_once_and_opens_on_when_the_type_changes():
    chord = np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]  # a prismatic estimate along x: misses the arc by centimetres
    estimator = _FakeEstimator(JointType.PRISMATIC, JointType.REVOLUTE)
    controller = _stopping_controller(estimator, chord)
    assert CompliantOpening._type_changes_on_resolve(controller, 5.0)
    assert estimator.resolves == 1 and controller._schedule.direction == 1
    assert "prismatic estimate missed the path" in controller.events[-1][1]
    # Only once per opening.
    controller._schedule.direction = 0
    assert not CompliantOpening._type_changes_on_resolve(controller, 6.0)
    assert estimator.resolves == 1


def test_no_re_solve_when_the_schedule_finishes_by_closing_the_front_again():
    chord = np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    estimator = _FakeEstimator(JointType.PRISMATIC, JointType.REVOLUTE)
    controller = _stopping_controller(estimator, chord, OpeningConfig(close_after_opening=True))
    assert not CompliantOpening._type_changes_on_resolve(controller, 5.0)
    assert estimator.resolves == 0 and controller._schedule.direction == 0


def test_stopping_keeps_stopping_when_the_re_solve_agrees_or_the_estimate_fits_the_path():
    chord = np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    agreeing = _FakeEstimator(JointType.PRISMATIC, JointType.PRISMATIC)
    controller = _stopping_controller(agreeing, chord)
    assert not CompliantOpening._type_changes_on_resolve(controller, 5.0)
    assert agreeing.resolves == 1 and controller._schedule.direction == 0
    # A hinge about z through (0, 0.3, 0) explains the arc exactly: no re-solve at all.
    hinge = np.r_[0.0, 0.0, 1.0, np.cross([0.0, 0.3, 0.0], [0.0, 0.0, 1.0])]
    fitting = _FakeEstimator(JointType.REVOLUTE, JointType.PRISMATIC)
    controller = _stopping_controller(fitting, hinge)
    assert not CompliantOpening._type_changes_on_resolve(controller, 5.0)
    assert fitting.resolves == 0


def test_ik_solve_reaches_a_far_grasp_that_the_posture_task_alone_leaves_short():
    """The posture task pulls a converged solution ~0.3 mm off a grasp far from home; solve polishes it."""
    T_handle = np.array([[-0.042, 0.0, -0.999, 0.756], [-0.999, 0.0, 0.042, 0.212], [0.0, 1.0, 0.0, 0.947],
                         [0.0, 0.0, 0.0, 1.0]])
    T_handle[:3, :3] = np.linalg.qr(T_handle[:3, :3])[0] * np.sign(np.diag(np.linalg.qr(T_handle[:3, :3])[1]))
    ik = DifferentialIK(RobotKinematics())
    T_grasp = grasp_candidates(T_handle)[0]
    q = HOME_Q_RAD.copy()
    for _ in range(800):  # the posture task throughout, as solve did before
        q = ik.step(q, T_grasp, 0.01)
    stuck, _ = pose_error(ik.kinematics.T_world_grasp(q), T_grasp)
    assert stuck > 2e-4  # the premise: short of solve's tolerance
    q_solved, ok = ik.solve(HOME_Q_RAD, T_grasp, max_steps=800, tolerance_m=2e-4, tolerance_rad=2e-3)
    assert ok and pose_error(ik.kinematics.T_world_grasp(q_solved), T_grasp)[0] <= 2e-4
    assert np.all(q_solved >= JOINT_LIMITS.lower_rad) and np.all(q_solved <= JOINT_LIMITS.upper_rad)


def _stalled_controller(tracking_error_m: float):
    from types import SimpleNamespace

    turned = []
    schedule = SimpleNamespace(direction=1, theta=0.5, turn_back=lambda: turned.append(True))
    stall = SimpleNamespace(check=lambda *args, **kwargs: "end_stop")
    controller = SimpleNamespace(config=OpeningConfig(), _stall=stall, _schedule=schedule, theta_measured=0.45,
                                 explorations=0, twist_source="estimate", events=[], _outcome=None,
                                 tracking_error_m=tracking_error_m, stiffened_for_stall=False,
                                 xi_world=np.array([0.0, 0.0, 1.0, 0.0, -0.5, 0.0]),
                                 _base_stiffness=np.asarray(OpeningConfig().opening_stiffness_nm_rad))
    controller._end_unreachable = lambda t: setattr(controller, "_outcome", "unreachable")
    stall.best_m = 0.12
    return controller, turned


def test_a_stall_while_the_arm_lags_its_set_point_is_the_workspace_edge_not_an_end_stop():
    # Campaign seed 4, top flaps 74 and 86: the elbow straight, the IK's own pose 1-2 cm short of its
    # set point, the grasp stalled: that was reported as an end stop ('stopped short').
    lagging, turned = _stalled_controller(0.015)
    CompliantOpening._check_stall(lagging, 5.0, np.eye(4), 0.1)
    assert lagging._outcome == "unreachable" and not turned
    assert "1.5 cm short of its set point: the path leaves the workspace" in lagging.events[-1][1]
    # The part at its end stop: the set point itself is reached, the part holds the grasp back.
    # First it pushes at the approach's stiffness (a heavy flap the soft arm cannot lift stalls too) ...
    held, turned = _stalled_controller(0.0005)
    CompliantOpening._check_stall(held, 5.0, np.eye(4), 0.1)
    assert held._outcome is None and not turned and held.stiffened_for_stall
    assert held._base_stiffness == pytest.approx(OpeningConfig().approach_stiffness_nm_rad)
    assert held.events[-1][1] == ("stalled after 12 cm: pushing at the approach's stiffness before taking it for "
                                  "the end stop")
    # ... and only a second stall is the end stop.
    CompliantOpening._check_stall(held, 8.0, np.eye(4), 0.1)
    assert held._outcome is None and turned == [True] and held.events[-1][1] == "end stop"
    # Switched off, the first stall is the end stop.
    once, turned = _stalled_controller(0.0005)
    once.config = OpeningConfig(stiffen_before_end_stop=False)
    CompliantOpening._check_stall(once, 5.0, np.eye(4), 0.1)
    assert turned == [True] and once.events[-1][1] == "end stop" and not once.stiffened_for_stall
    # A slide's first stall is its end stop: drawers often end before the turn-back.
    slide, turned = _stalled_controller(0.0005)
    slide.xi_world = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    CompliantOpening._check_stall(slide, 5.0, np.eye(4), 0.1)
    assert turned == [True] and slide.events[-1][1] == "end stop" and not slide.stiffened_for_stall
    # A hinge stalled near the turn-back (past 80 % of open_limit_rad) is at its end stop.
    near, turned = _stalled_controller(0.0005)
    near.theta_measured = 0.81 * near.config.open_limit_rad
    CompliantOpening._check_stall(near, 5.0, np.eye(4), 0.1)
    assert turned == [True] and near.events[-1][1] == "end stop" and not near.stiffened_for_stall


def test_stiffen_before_end_stop_is_a_bool():
    with pytest.raises(InputError, match="OpeningConfig.stiffen_before_end_stop must be True or False, got 1"):
        OpeningConfig(stiffen_before_end_stop=1)


def test_the_soft_end_stop_rises_from_the_given_base_stiffness():
    from screwgraph.control.compliant_opening import stiffness_near_range_ends

    config = OpeningConfig()
    mid = np.zeros(7)
    assert stiffness_near_range_ends(mid, config) == pytest.approx(config.opening_stiffness_nm_rad)
    assert stiffness_near_range_ends(mid, config, soft=config.approach_stiffness_nm_rad) == \
        pytest.approx(config.approach_stiffness_nm_rad)


def test_the_end_stop_tracking_threshold_must_be_positive():
    with pytest.raises(InputError, match="OpeningConfig.end_stop_tracking_m must be a positive number, got 0"):
        OpeningConfig(end_stop_tracking_m=0)


def test_a_grasp_that_moved_before_the_stall_is_probed_onwards_first_and_back_last():
    """A slide door ajar by 6 mm, pulled along a hinge guess that dragged it 6 mm further open (-ACROSS)
    before stalling (campaign seed 5, trial 87): the pull's strong -ACROSS component alone would make
    -ACROSS the likely closing side and put +ACROSS (shut) first; the measured motion puts -ACROSS first
    and +ACROSS last."""
    pull = NORMAL - 1.0 * ACROSS
    assert np.allclose(probe_directions(pull, BAR, ACROSS, NORMAL)[0], ACROSS)
    directions = probe_directions(pull, BAR, ACROSS, NORMAL, moved_world=-0.006 * ACROSS + 0.01 * NORMAL)
    assert np.allclose(directions[0], -ACROSS) and np.allclose(directions[-1], ACROSS)
    # Motion out of the panel (a drawer's, or the arm's give) says nothing about the front plane.
    same = probe_directions(pull, BAR, ACROSS, NORMAL, moved_world=0.02 * NORMAL)
    assert all(np.allclose(a, b) for a, b in zip(same, probe_directions(pull, BAR, ACROSS, NORMAL)))
    # Less than MOVED_EVIDENCE_M in the plane is noise, not evidence.
    small = probe_directions(pull, BAR, ACROSS, NORMAL, moved_world=-0.002 * ACROSS)
    assert np.allclose(small[0], ACROSS)
    with pytest.raises(InputError, match="finite 3-vector for the grasp's displacement"):
        probe_directions(pull, BAR, ACROSS, NORMAL, moved_world=np.array([np.nan, 0.0, 0.0]))


# --- the floor as an IK limit ------------------------------------------------------------------------------


def test_floor_limit_rows_are_the_height_rates_of_the_lowest_points():
    """Each row of G dq <= h is minus the rate of a geom's lowest surface point's height, checked against
    central differences of the heights (a box corner that switches under the step would break the check,
    so the steps are small)."""
    from screwgraph.control.floor_limit import FloorLimit

    kinematics = RobotKinematics(base_pose_world((0.4, -0.2, 0.02), 0.6))
    limit = FloorLimit(kinematics.model, kinematics.T_world_base, clearance_m=0.02, detection_m=2.0)
    configuration = mink.Configuration(kinematics.model)
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = np.clip(HOME_Q_RAD + rng.uniform(-1.0, 1.0, 7), JOINT_LIMITS.lower_rad, JOINT_LIMITS.upper_rad)
        configuration.update(q)
        G, h = limit.compute_qp_inequalities(configuration, 0.01)
        _, height = limit.lowest_points(configuration.data)
        eps, rates = 1e-6, np.zeros((kinematics.model.ngeom, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = eps
            heights = []
            for sign in (1.0, -1.0):
                configuration.update(q + sign * dq)
                heights.append(limit.lowest_points(configuration.data)[1])
            rates[:, i] = (heights[0] - heights[1]) / (2 * eps)
        # Rows for the geoms whose height the joints change (not the fixed base, nor link 1 turning about z).
        moving = np.flatnonzero(np.linalg.norm(rates, axis=1) > 1e-6)
        names = [kinematics.model.geom(g).name for g in moving]
        assert "base_geom" not in names and "link1_geom" not in names and "link7_geom" in names
        assert G.shape == (len(moving), 7)
        np.testing.assert_allclose(-G, rates[moving], atol=1e-5)
        np.testing.assert_allclose(h, limit.gain * (height[moving] - 0.02))
        configuration.update(q)


def test_ik_keeps_the_arm_above_the_floor_on_its_way_to_a_target_at_the_floor():
    """A TCP target 4 cm above the floor, 0.7 m in front of a base 2 cm up: without the limit the wrist
    sinks below the floor; with it every moving geom stays above it, at the clearance to within the
    linearised bound's 2 mm (a surface point's height is not linear in the joint angles)."""
    kinematics = RobotKinematics(base_pose_world((0.0, 0.0, 0.02)))
    T_target = np.eye(4)
    T_target[:3, :3] = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]  # approach along +x
    T_target[:3, 3] = [0.7, 0.0, 0.04]
    lowest = {}
    for clearance in (None, 0.02):
        ik = DifferentialIK(kinematics, IKConfig(floor_clearance_m=clearance))
        q, low = HOME_Q_RAD.copy(), np.inf
        for _ in range(600):
            q = ik.step(q, T_target, 0.01)
            low = min(low, kinematics.lowest_point_world_m(q))
        lowest[clearance] = low
    assert lowest[None] < 0.0, lowest  # the target's posture puts the wrist through the floor
    assert lowest[0.02] >= 0.02 - 2e-3, lowest


@pytest.mark.parametrize("keywords, message", [
    ({"clearance_m": -0.01}, "floor clearance must be finite and >= 0 m"),
    ({"detection_m": 0.0}, "floor detection distance must be a positive number of metres"),
    ({"gain": 1.5}, r"floor limit's gain must be in \(0, 1\]"),
])
def test_floor_limit_rejects_bad_settings_with_what_was_wrong(keywords, message):
    from screwgraph.control.floor_limit import FloorLimit

    with pytest.raises(InputError, match=message):
        FloorLimit(RobotKinematics().model, np.eye(4), **keywords)
    if "clearance_m" in keywords:
        with pytest.raises(InputError, match=r"IKConfig.floor_clearance_m must be None or in \[0, 1\) m"):
            IKConfig(floor_clearance_m=keywords["clearance_m"])


# --- the joint ranges for the measured (deflected) arm ---------------------------------------------

def test_ik_given_the_deflection_keeps_the_measured_joints_inside_their_ranges():
    """A loaded compliant arm deflects past its set point: the set point's bound moves in by that much."""
    kinematics = RobotKinematics()
    ik = DifferentialIK(kinematics, IKConfig(floor_clearance_m=None))
    keep, margin = ik.config.measured_margin_rad, ik.config.limit_margin_rad
    for joint, sign in ((5, 1.0), (5, -1.0)):  # joint 6, the wrist of campaign seed 12 #201
        # a target whose posture has this joint 1 deg from its range's end
        q_goal = HOME_Q_RAD.copy()
        q_goal[joint] = (JOINT_LIMITS.upper_rad if sign > 0 else JOINT_LIMITS.lower_rad)[joint] - sign * np.deg2rad(1.0)
        T_target = kinematics.T_world_grasp(q_goal)
        deflection = np.zeros(7)
        deflection[joint] = sign * np.deg2rad(3.5)  # more than the 3 deg margin
        q_start = q_goal.copy()
        q_start[joint] -= sign * np.deg2rad(15.0)  # 15 deg back from the goal
        q_plain, q = q_start.copy(), q_start.copy()
        for _ in range(600):
            q_plain = ik.step(q_plain, T_target, 0.01)
            q_next = ik.step(q, T_target, 0.01, q_measured=q + deflection)
            assert np.all(np.abs(q_next - q) <= ik.config.max_velocity_rad_s * 0.01 + 1e-12)
            q = q_next
        end = (JOINT_LIMITS.upper_rad if sign > 0 else JOINT_LIMITS.lower_rad)[joint]
        # without the measurement the set point ends at the IK's margin: deflected, the joint is past its end
        assert abs(end - q_plain[joint]) == pytest.approx(margin, abs=np.deg2rad(0.05)), np.degrees(q_plain)
        assert sign * (q_plain[joint] + deflection[joint] - end) > 0.0
        # with it the measured joint ends at the measured margin, inside
        measured = q + deflection
        assert abs(end - measured[joint]) == pytest.approx(keep, abs=np.deg2rad(0.05)), np.degrees(q)
        assert np.all(measured <= JOINT_LIMITS.upper_rad) and np.all(measured >= JOINT_LIMITS.lower_rad)


def test_deflection_limit_walks_a_set_point_back_within_the_speed_bound():
    from screwgraph.control.deflection_limit import DeflectionLimit

    speed = np.full(7, 1.0)
    limit = DeflectionLimit(JOINT_LIMITS.lower_rad, JOINT_LIMITS.upper_rad, np.deg2rad(3.0), np.deg2rad(0.5), speed)
    configuration = mink.Configuration(RobotKinematics().model)
    q = HOME_Q_RAD.copy()
    q[5] = JOINT_LIMITS.upper_rad[5] - np.deg2rad(3.0)  # at the IK's margin
    configuration.update(q)
    assert limit.compute_qp_inequalities(configuration, 0.01).G is None  # no load: no rows
    d = np.zeros(7)
    d[5] = np.deg2rad(10.0)  # the load grew: the set point is 7.5 deg past its moved bound
    limit.set_deflection(d)
    constraint = limit.compute_qp_inequalities(configuration, 0.01)
    assert constraint.G.shape == (1, 7) and constraint.G[0, 5] == 1.0
    assert constraint.h[0] == pytest.approx(-0.5 * 1.0 * 0.01)  # back at half the speed bound, no faster
    lower, upper = limit.bounds()
    assert upper[5] == pytest.approx(JOINT_LIMITS.upper_rad[5] - np.deg2rad(10.5))
    assert lower[5] == pytest.approx(JOINT_LIMITS.lower_rad[5] + np.deg2rad(3.0))  # never looser than the margin


@pytest.mark.parametrize("keywords, message", [
    ({"keep_rad": 0.1}, r"measured joints' margin must be in \[0, "),
    ({"keep_rad": -0.01}, r"measured joints' margin must be in \[0, "),
    ({"gain": 0.0}, r"deflection limit's gain must be in \(0, 1\]"),
    ({"max_return": 2.0}, r"deflection limit's max_return must be in \(0, 1\]"),
    ({"max_speed_rad_s": np.ones(6)}, "one lower bound, upper bound and speed per joint"),
])
def test_deflection_limit_rejects_bad_settings_with_what_was_wrong(keywords, message):
    from screwgraph.control.deflection_limit import DeflectionLimit

    arguments = {"lower_rad": JOINT_LIMITS.lower_rad, "upper_rad": JOINT_LIMITS.upper_rad,
                 "margin_rad": np.deg2rad(3.0), "keep_rad": np.deg2rad(0.5), "max_speed_rad_s": np.ones(7)}
    with pytest.raises(InputError, match=message):
        DeflectionLimit(**(arguments | keywords))


def test_ik_rejects_a_bad_measurement_or_measured_margin_with_what_was_wrong():
    ik = DifferentialIK(RobotKinematics())
    with pytest.raises(InputError, match="q_measured must be 7 finite joint angles"):
        ik.step(HOME_Q_RAD, np.eye(4), 0.01, q_measured=np.full(7, np.nan))
    with pytest.raises(InputError, match="q_measured must be 7 finite joint angles"):
        ik.step(HOME_Q_RAD, np.eye(4), 0.01, q_measured=np.zeros(6))
    with pytest.raises(InputError, match=r"IKConfig.measured_margin_rad must be in \[0, limit_margin_rad"):
        IKConfig(measured_margin_rad=np.deg2rad(4.0))


def test_the_opening_stiffens_a_joint_near_its_range_end_and_only_there():
    from screwgraph.control.compliant_opening import stiffness_near_range_ends

    config = OpeningConfig()
    soft, stiff = np.array(config.opening_stiffness_nm_rad), np.array(config.approach_stiffness_nm_rad)
    q = np.zeros(7)
    assert np.array_equal(stiffness_near_range_ends(q, config), soft)
    start, full = config.stiffen_within_rad, config.ik.limit_margin_rad
    for room, weight in ((start + 0.01, 0.0), (0.5 * (start + full), 0.5), (full, 1.0), (0.0, 1.0)):
        q = np.zeros(7)
        q[5] = JOINT_LIMITS.lower_rad[5] + room  # joint 6 near its lower end
        q[2] = JOINT_LIMITS.upper_rad[2] - room  # joint 3 near its upper end
        k = stiffness_near_range_ends(q, config)
        for joint in (2, 5):
            assert k[joint] == pytest.approx(soft[joint] + weight * (stiff[joint] - soft[joint]))
        others = [0, 1, 3, 4, 6]
        assert np.array_equal(k[others], soft[others])


@pytest.mark.parametrize("value", [np.deg2rad(2.0), np.pi, float("nan"), "8"])
def test_opening_config_rejects_a_bad_stiffening_band_with_what_was_wrong(value):
    with pytest.raises(InputError, match="OpeningConfig.stiffen_within_rad must be more than the IK's margin"):
        OpeningConfig(stiffen_within_rad=value)


def _probed_controller(best_m: float, after_twist: np.ndarray):
    from types import SimpleNamespace

    resumed = []
    estimator = SimpleNamespace(resolves=0, n_measurements=135)
    estimator.solve_batch = lambda: setattr(estimator, "resolves", estimator.resolves + 1)
    twist = SimpleNamespace(choose=lambda est, T0, T: (after_twist if est.resolves else np.r_[0, 0, 0, 1.0, 0, 0],
                                                       "estimate"))
    stall = SimpleNamespace(best_m=best_m, resume=lambda t, T: resumed.append(t))
    controller = SimpleNamespace(config=OpeningConfig(), resolved_after_probing=False, _stall=stall,
                                 xi_world=np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0], estimator_cpu=CpuStopwatch(),
                                 estimator=estimator, twist=twist, T_world_grasp0=np.eye(4), events=[],
                                 _schedule=object())
    return controller, resumed


def test_an_exhausted_exploration_after_real_motion_re_solves_once_and_opens_on_when_the_path_changes():
    """Campaign seed 13, #32: a prismatic estimate of a flap's arc stalled; the batch re-solve is the hinge."""
    hinge = np.r_[0.0, 0.0, 1.0, np.cross([0.0, 0.3, 0.0], [0.0, 0.0, 1.0])]  # another type than the slide
    p = np.eye(4)  # the grasp at the origin
    controller, resumed = _probed_controller(0.043, hinge)
    assert CompliantOpening._resolve_after_probing(controller, 5.0, p)
    assert controller.estimator.resolves == 1 and resumed == [5.0] and controller._schedule is None
    assert "re-solved the 135 measurements: revolute (was prismatic); opening on" in controller.events[-1][1]
    assert not CompliantOpening._resolve_after_probing(controller, 6.0, p)  # once per opening
    assert controller.estimator.resolves == 1
    # Too little motion to re-solve: the part never really moved.
    still, _ = _probed_controller(0.01, hinge)
    assert not CompliantOpening._resolve_after_probing(still, 5.0, p) and still.estimator.resolves == 0
    # The re-solve agrees with the stalled path (same type, direction within 30 deg): no motion after all.
    agreeing, resumed = _probed_controller(0.043, np.r_[0.0, 0.0, 0.0, 0.95, 0.3, 0.0])
    assert not CompliantOpening._resolve_after_probing(agreeing, 5.0, p)
    assert agreeing.estimator.resolves == 1 and resumed == [] and agreeing.events == []


def test_twists_differ_by_type_or_by_their_direction_at_the_grasp():
    from screwgraph.control.twist_choice import twist_directions_differ

    p = np.array([0.3, 0.0, 0.0])
    slide_x = np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    hinge_z = np.r_[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]  # about z through the origin: at p it moves along +y
    assert twist_directions_differ(slide_x, hinge_z, p)
    assert not twist_directions_differ(slide_x, np.r_[0.0, 0.0, 0.0, 1.0, 0.5, 0.0], p)  # 27 deg apart
    assert twist_directions_differ(slide_x, np.r_[0.0, 0.0, 0.0, 1.0, 0.6, 0.0], p)  # 31 deg apart
    assert not twist_directions_differ(hinge_z, np.r_[0.0, 0.0, 1.0, 0.0, 0.1, 0.0], p)


@pytest.mark.parametrize("value", [0.0, -0.02, float("nan")])
def test_opening_config_rejects_a_bad_re_solve_distance_with_what_was_wrong(value):
    with pytest.raises(InputError, match="OpeningConfig.resolve_after_probing_m must be a positive number"):
        OpeningConfig(resolve_after_probing_m=value)


class _StillRobot:
    """Reads fixed joints ``q`` (an arm the squeeze has deflected) and records the stiffness it is given."""

    def __init__(self, q):
        self.q, self.stiffness = np.array(q, dtype=float), []

    def joint_positions(self):
        return self.q.copy()

    def set_stiffness(self, k):
        self.stiffness.append(np.array(k))

    def time_s(self):
        return 0.0


def test_the_opening_walks_its_set_point_to_the_deflected_joints_no_faster_than_the_ik():
    """Seed 14 #110: the squeeze deflected joint 6 and the set point jumped there in one cycle."""
    from screwgraph.control.twist_choice import TwistChoice
    from screwgraph.estimation.online_estimator import OnlineArticulationEstimator

    config, kinematics = OpeningConfig(), RobotKinematics()
    q_set = HOME_Q_RAD.copy()
    q_meas = q_set + np.array([0.0, 0.002, 0.0, -0.001, 0.0, 0.08, 0.0])  # joint 6 deflected 4.6 deg
    reach = config.ik.max_velocity_rad_s * config.dt_s
    assert abs(q_meas - q_set)[5] > 3.0 * reach[5]  # a jump there would be too fast

    def opening(robot):
        return CompliantOpening(robot, kinematics, DifferentialIK(kinematics, config.ik), OnlineArticulationEstimator(),
                                TwistChoice.from_prior(None, kinematics.T_world_grasp(q_set)), config, [])

    q_cmd = opening(_StillRobot(q_meas)).start(q_meas, q_set)
    assert np.all(np.abs(q_cmd - q_set) <= reach + 1e-12)
    assert q_cmd[5] == pytest.approx(q_set[5] + reach[5])  # towards the measured joints, at the IK's speed
    assert q_cmd[1] == pytest.approx(q_meas[1])  # a small deflection is taken at once
    # Without the last set point (nothing held before), the set point is the measured joints.
    assert np.allclose(opening(_StillRobot(q_meas)).start(q_meas), q_meas)
