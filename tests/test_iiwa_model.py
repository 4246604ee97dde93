"""Tests of the generated iiwa 14 MJCF (screwgraph.robots.iiwa14) and its impedance controller
(screwgraph.world.sim_robot.SimRobot).

Every simulation runs at the model's 2 ms step. Tolerances are stated where they are used; the
physical ones (1 mm drift, 1 mrad tracking, 2 mm slip) are the task's requirements, far above MuJoCo's
round-off, so a failure means a modelling or control bug, not noise.
"""

from __future__ import annotations

import math
import warnings

import mujoco
import numpy as np
import pytest

from screwgraph.errors import InputError
from screwgraph.robot_interface import RobotInterface
from screwgraph.robots.iiwa14 import (
    ARM_JOINT_NAMES,
    BASE_BODY,
    FLANGE_SITE,
    GRASP_OFFSET_M,
    GRASP_SITE,
    HOME_Q_RAD,
    JOINT_LIMITS,
    apply_sim_options,
    iiwa_spec,
)
from screwgraph.world.sim_robot import SimRobot

DATASHEET_RANGE_DEG = [170, 120, 170, 120, 170, 120, 175]
DATASHEET_VELOCITY_DEG_S = [85, 85, 100, 75, 130, 135, 135]
DATASHEET_TORQUE_NM = [320, 320, 176, 176, 110, 40, 40]
FLANGE_HEIGHT_M = 0.36 + 0.42 + 0.40 + 0.126


def _standalone(q_rad: np.ndarray = HOME_Q_RAD) -> tuple[mujoco.MjModel, mujoco.MjData, SimRobot]:
    """The robot alone, at ``q_rad`` at rest, holding that configuration."""
    model = iiwa_spec().compile()
    data = mujoco.MjData(model)
    data.qpos[:7] = q_rad
    mujoco.mj_forward(model, data)
    return model, data, SimRobot(model, data)


def _run(robot: SimRobot, duration_s: float, before_step=None) -> None:
    """Step the robot in 10 ms cycles, calling ``before_step()`` before each one."""
    for _ in range(round(duration_s / 0.01)):
        if before_step is not None:
            before_step()
        robot.step(0.01)


def _warnings(data: mujoco.MjData) -> list[int]:
    return [int(data.warning[i].number) for i in range(len(data.warning))]


def _push_at_tcp(model, data, body: str, site: str, force_world_n: np.ndarray) -> None:
    """Apply ``force_world_n`` at the TCP site through ``xfrc_applied`` of ``body`` (which acts at the
    body's centre of mass, so the lever arm to the site becomes a torque)."""
    body_id, site_id = model.body(body).id, model.site(site).id
    lever_world = data.site_xpos[site_id] - data.xipos[body_id]
    data.xfrc_applied[body_id, :3] = force_world_n
    data.xfrc_applied[body_id, 3:] = np.cross(lever_world, force_world_n)


def test_simrobot_satisfies_robot_interface():
    _, _, robot = _standalone()
    assert isinstance(robot, RobotInterface)
    assert robot.joint_names == ARM_JOINT_NAMES


def test_model_compiles_and_steps_one_second_without_warnings():
    model, data, robot = _standalone()
    assert model.nu == 8 and model.nq == 9
    robot.set_gripper(True)
    _run(robot, 0.5)
    robot.set_gripper(False)
    _run(robot, 0.5)
    assert _warnings(data) == [0] * len(data.warning)
    # Passive: no torques, the arm falls onto its joint limits; still no warning.
    passive = mujoco.MjData(model)
    mujoco.mj_step(model, passive, nstep=500)
    assert _warnings(passive) == [0] * len(passive.warning)
    assert np.all(np.isfinite(passive.qpos))


def test_the_pads_move_no_faster_than_the_grippers_datasheet_speed():
    """Seed 14 #110: the servo alone closed 85 mm in 20 ms, and a pad hitting the bar first flung the wrist."""
    from screwgraph.robots.iiwa14 import GRIPPER_SPEED_M_S, GRIPPER_STROKE_M

    _, _, robot = _standalone()  # its pads start closed
    widths = []
    for closed, width in ((False, None), (True, None), (False, 0.04), (False, None)):
        robot.set_gripper(closed, open_width_m=width)
        for _ in range(80):
            robot.step(0.01)
            widths.append(robot.gripper_width_m())
    rates = np.abs(np.diff([0.0] + widths)) / 0.01
    assert rates.max() <= 1.05 * GRIPPER_SPEED_M_S
    assert rates.max() >= 0.8 * GRIPPER_SPEED_M_S  # and it does move at about that speed
    # Each within 0.8 s: open, closed on nothing, open to 4 cm, open to the full stroke.
    assert widths[79] == pytest.approx(GRIPPER_STROKE_M, abs=1e-3) and widths[159] < 1e-3
    assert widths[239] == pytest.approx(0.04, abs=1e-3)
    assert widths[-1] == pytest.approx(GRIPPER_STROKE_M, abs=1e-3)


def test_zero_configuration_is_upright_with_flange_at_datasheet_height():
    model, data, _ = _standalone(np.zeros(7))
    assert model.body(BASE_BODY).parentid == 0
    # Pure kinematics: exact to round-off.
    np.testing.assert_allclose(data.site(FLANGE_SITE).xpos, [0, 0, FLANGE_HEIGHT_M], atol=1e-12)
    np.testing.assert_allclose(data.site(GRASP_SITE).xpos, [0, 0, FLANGE_HEIGHT_M + GRASP_OFFSET_M], atol=1e-12)
    np.testing.assert_allclose(data.site(GRASP_SITE).xmat.reshape(3, 3), np.eye(3), atol=1e-12)


def test_joint_axes_alternate_z_y_z_minus_y_z_y_z():
    _, data, _ = _standalone(np.zeros(7))
    expected = [[0, 0, 1], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, 1], [0, 1, 0], [0, 0, 1]]
    np.testing.assert_allclose(data.xaxis[:7], expected, atol=1e-12)


def test_limits_match_the_datasheet():
    model = iiwa_spec().compile()
    ranges_deg = np.rad2deg([model.joint(n).range for n in ARM_JOINT_NAMES])
    np.testing.assert_allclose(ranges_deg[:, 1], DATASHEET_RANGE_DEG, atol=1e-9)
    np.testing.assert_allclose(ranges_deg[:, 0], -np.array(DATASHEET_RANGE_DEG), atol=1e-9)
    np.testing.assert_allclose(np.rad2deg(JOINT_LIMITS.upper_rad), DATASHEET_RANGE_DEG, atol=1e-9)
    np.testing.assert_allclose(np.rad2deg(JOINT_LIMITS.velocity_rad_s), DATASHEET_VELOCITY_DEG_S, atol=1e-9)
    np.testing.assert_allclose(JOINT_LIMITS.torque_nm, DATASHEET_TORQUE_NM)
    for name, torque in zip(ARM_JOINT_NAMES, DATASHEET_TORQUE_NM):
        actuator = model.actuator(name)
        np.testing.assert_allclose(actuator.ctrlrange, [-torque, torque])
        np.testing.assert_allclose(actuator.forcerange, [-torque, torque])
    arm_mass_kg = model.body_subtreemass[model.body(BASE_BODY).id] - model.body_subtreemass[model.body("gripper").id]
    assert 29.0 < arm_mass_kg < 32.0


def test_home_points_the_gripper_forward_in_front_of_the_base():
    _, data, _ = _standalone()
    p_world_grasp = data.site(GRASP_SITE).xpos
    approach_world = data.site(GRASP_SITE).xmat.reshape(3, 3)[:, 2]
    assert 0.5 <= p_world_grasp[0] <= 0.62 and abs(p_world_grasp[1]) < 1e-9 and 0.5 <= p_world_grasp[2] <= 0.9
    np.testing.assert_allclose(approach_world, [1, 0, 0], atol=1e-12)
    margin_rad = np.minimum(HOME_Q_RAD - JOINT_LIMITS.lower_rad, JOINT_LIMITS.upper_rad - HOME_Q_RAD)
    assert np.all(margin_rad > math.radians(15))


def test_gravity_compensation_alone_holds_home_within_1mm_for_2s():
    _, _, robot = _standalone()
    robot.set_stiffness(np.zeros(7))  # no spring: only the bias-force feed-forward holds the arm
    p_start = robot.tcp_pose_sim()[:3, 3].copy()
    _run(robot, 2.0)
    assert np.linalg.norm(robot.tcp_pose_sim()[:3, 3] - p_start) < 1e-3


@pytest.mark.parametrize("stiffness_nm_rad", [None, np.full(7, 5000.0)], ids=["default", "max_stiffness"])
def test_impedance_controller_tracks_a_step_within_1mrad_in_1s(stiffness_nm_rad):
    model, data = _standalone()[:2]
    robot = SimRobot(model, data, stiffness_nm_rad=stiffness_nm_rad)
    q_target = HOME_Q_RAD + np.array([0.2, -0.1, 0.15, 0.1, -0.2, 0.15, 0.3])
    robot.command_joint_positions(q_target)
    _run(robot, 1.0)
    assert np.max(np.abs(robot.joint_positions() - q_target)) < 1e-3
    assert np.max(np.abs(robot.joint_velocities())) < 1e-2


@pytest.mark.parametrize("stiffness_nm_rad", [100.0, 2000.0])
def test_tcp_force_deflects_the_arm_as_the_joint_springs_predict(stiffness_nm_rad):
    model, data, robot = _standalone()
    robot.set_stiffness(np.full(7, stiffness_nm_rad))
    force_world_n = np.array([0.0, 0.0, -3.0])
    p_start = robot.tcp_pose_sim()[:3, 3].copy()
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, model.site(GRASP_SITE).id)
    J = jacp[:, :7]
    predicted_m = J @ (J.T @ force_world_n) / stiffness_nm_rad  # dx = J K^-1 J^T f
    _run(robot, 1.5, lambda model=model, data=data: _push_at_tcp(model, data, "gripper", GRASP_SITE, force_world_n))
    deflection_m = robot.tcp_pose_sim()[:3, 3] - p_start
    # Linearised statics: 5% covers the change of the Jacobian over the (up to 2.6 cm) deflection, where
    # the measured gap is 2%.
    np.testing.assert_allclose(deflection_m, predicted_m, atol=0.05 * np.linalg.norm(predicted_m) + 1e-5)


def test_soft_arm_gives_way_at_least_ten_times_more_than_stiff_arm():
    deflections_m = []
    for stiffness_nm_rad in (100.0, 2000.0):
        model, data, robot = _standalone()
        robot.set_stiffness(np.full(7, stiffness_nm_rad))
        p_start = robot.tcp_pose_sim()[:3, 3].copy()
        _run(robot, 1.5, lambda model=model, data=data: _push_at_tcp(model, data, "gripper", GRASP_SITE, np.array([0, 0, -10.0])))
        deflections_m.append(np.linalg.norm(robot.tcp_pose_sim()[:3, 3] - p_start))
    assert deflections_m[0] > 0.01 and deflections_m[0] > 10 * deflections_m[1]


def _scene_with_bar(bar_radius_m: float) -> tuple[mujoco.MjModel, mujoco.MjData, SimRobot]:
    """The robot attached with prefix ``iiwa/`` at HOME, gripper open around a free vertical bar."""
    model0, data0, _ = _standalone()
    p_world_grasp = data0.site(GRASP_SITE).xpos.copy()
    scene = mujoco.MjSpec()
    apply_sim_options(scene)
    scene.worldbody.add_frame().attach_body(iiwa_spec().body(BASE_BODY), "iiwa/", "")
    # gravcomp=1 floats the bar while the fingers close, so the test measures only the 20 N pull.
    bar = scene.worldbody.add_body(name="bar", pos=p_world_grasp, gravcomp=1.0)
    bar.add_freejoint()
    bar.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[bar_radius_m, 0.05, 0], mass=0.3, friction=[1.0, 0.02, 0.0001]
    )
    model = scene.compile()
    data = mujoco.MjData(model)
    data.qpos[:7] = HOME_Q_RAD
    data.qpos[7:9] = 0.0425  # fingers wide open
    robot = SimRobot(model, data, prefix="iiwa/")
    robot.set_gripper(False)
    mujoco.mj_forward(model, data)
    return model, data, robot


def _p_grasp_bar(model, data) -> np.ndarray:
    """The bar's position in the TCP frame, m."""
    site = model.site("iiwa/grasp").id
    R_world_grasp = data.site_xmat[site].reshape(3, 3)
    return R_world_grasp.T @ (data.xpos[model.body("bar").id] - data.site_xpos[site])


def _close_on_bar(bar_radius_m: float):
    """Scene with the gripper closed on the bar for 0.7 s (at 150 mm/s it needs 0.4-0.5 s and 0.1 s to squeeze)."""
    model, data, robot = _scene_with_bar(bar_radius_m)
    robot.set_gripper(True)
    _run(robot, 0.7)
    # Pads on the bar with the full grip force; the stiff pad contact penetrates ~0.3 mm per side.
    assert robot.gripper_width_m() == pytest.approx(2 * bar_radius_m, abs=1e-3)
    return model, data, robot


@pytest.mark.parametrize("bar_radius_m", [0.0075, 0.01, 0.0125])
@pytest.mark.parametrize("pull_world_n", [[-20.0, 0.0, 0.0], [0.0, 0.0, 20.0]], ids=["out_of_gripper", "along_bar"])
def test_gripper_holds_a_bar_against_a_20N_pull_for_2s(pull_world_n, bar_radius_m):
    model, data, robot = _close_on_bar(bar_radius_m)
    p_before = _p_grasp_bar(model, data)
    data.xfrc_applied[model.body("bar").id, :3] = pull_world_n
    _run(robot, 2.0)
    # Without noslip iterations MuJoCo's soft friction creeps 0.26 mm/s here; with them < 0.01 mm in all.
    assert np.linalg.norm(_p_grasp_bar(model, data) - p_before) < 2e-3
    assert _warnings(data) == [0] * len(data.warning)


def test_gripper_resists_a_twist_about_the_bar_axis():
    model, data, robot = _close_on_bar(0.01)
    bar = model.body("bar").id
    R_world_bar0 = data.xmat[bar].reshape(3, 3).copy()
    data.xfrc_applied[bar, 3:] = [0.0, 0.0, 0.5]  # N m about the bar axis (world z at HOME)
    _run(robot, 2.0)
    R_bar0_bar = R_world_bar0.T @ data.xmat[bar].reshape(3, 3)
    angle_rad = math.acos(np.clip((np.trace(R_bar0_bar) - 1) / 2, -1, 1))
    # Measured 0.42 deg, mostly the arm's own compliance; creep would grow it by ~4 deg/s.
    assert angle_rad < math.radians(1.0)


def test_attached_robot_with_prefix_tracks_and_holds():
    scene = mujoco.MjSpec()
    apply_sim_options(scene)
    scene.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
    frame = scene.worldbody.add_frame(pos=[0.3, -0.2, 0.05], euler=[0, 0, 90])
    scene.attach(iiwa_spec(), prefix="iiwa/", frame=frame)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # options set by apply_sim_options: no "Attach conflict" warning
        model = scene.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert model.actuator("iiwa/gripper").id >= 0 and model.actuator("iiwa/joint7").id >= 0
    # The child keeps its compiler settings (radians) inside a parent that reads angles in degrees.
    assert scene.compiler.degree
    np.testing.assert_allclose(np.rad2deg(model.joint("iiwa/joint7").range), [-175, 175], atol=1e-9)
    np.testing.assert_allclose(
        data.site("iiwa/grasp").xpos, [0.3, -0.2, 0.05 + FLANGE_HEIGHT_M + GRASP_OFFSET_M], atol=1e-12
    )
    robot = SimRobot(model, data, prefix="iiwa/")
    robot.command_joint_positions(HOME_Q_RAD)
    _run(robot, 1.5)
    assert np.max(np.abs(robot.joint_positions() - HOME_Q_RAD)) < 1e-3
    # Frame rotated +90 deg about z: the robot's +x (its approach direction at HOME) is world +y.
    np.testing.assert_allclose(robot.tcp_pose_sim()[:3, 2], [0, 1, 0], atol=1e-3)
    assert _warnings(data) == [0] * len(data.warning)


def test_bad_arguments_raise_input_error():
    model, data, robot = _standalone()
    with pytest.raises(InputError, match="prefix"):
        SimRobot(model, data, prefix="nope/")
    with pytest.raises(InputError, match="rng"):
        SimRobot(model, data, encoder_noise_rad=1e-3)
    with pytest.raises(InputError, match="joint ranges"):
        robot.command_joint_positions(np.full(7, 3.1))
    with pytest.raises(InputError, match="7 finite"):
        robot.set_stiffness(np.ones(6))
    with pytest.raises(InputError, match="5000"):
        robot.set_stiffness(np.full(7, 6000.0))
    with pytest.raises(InputError, match="damping_ratio"):
        SimRobot(model, data, damping_ratio=1.5)
    with pytest.raises(InputError, match="multiple"):
        robot.step(0.003)


def test_encoder_noise_has_the_configured_spread():
    model, data, _ = _standalone()
    robot = SimRobot(model, data, encoder_noise_rad=1e-3, rng=np.random.default_rng(3))
    errors_rad = np.array([robot.joint_positions() - HOME_Q_RAD for _ in range(400)])
    # 2800 samples: the sample standard deviation is within ~3% (1 sigma) of 1 mrad; allow 10%.
    assert np.std(errors_rad) == pytest.approx(1e-3, rel=0.1)
