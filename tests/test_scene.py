"""Tests of the simulated world's scene: cabinets, scene files, bring-your-own objects and the RGB-D camera."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from screwgraph.errors import InputError  # noqa: E402
from screwgraph.screw import JointType  # noqa: E402
from screwgraph.world.cabinet import FRONT_KINDS, CabinetSpec, FrontSpec, random_cabinet
from screwgraph.world.camera import SimCamera, intrinsics_from_fovy, segment_ids  # noqa: E402
from screwgraph.world.front_truth import front_joint_truth
from screwgraph.world.objects import add_object_file, find_joint, find_site  # noqa: E402
from screwgraph.world.scene import (  # noqa: E402
    DEFAULT_SCENE,
    CameraPlacement,
    ObjectPlacement,
    SceneDescription,
    build_scene,
    build_scene_spec,
)
from screwgraph.world.scene_io import (  # noqa: E402
    load_scene,
    save_scene,
    scene_from_dict,
    scene_to_dict,
)

EXAMPLE_TOML = os.path.join(os.path.dirname(__file__), "..", "examples", "scene_default.toml")
SEEDS = (0, 1, 2, 3)


def random_scene(seed: int, kinds=FRONT_KINDS) -> SceneDescription:
    rng = np.random.default_rng(seed)
    return SceneDescription(cabinets=(random_cabinet(rng, kinds=kinds, n_rows=2, n_cols=2),))


SCENES = {"default": DEFAULT_SCENE, **{f"seed{s}": random_scene(s) for s in SEEDS},
          **{f"only_{k}": random_scene(10, kinds=(k,)) for k in FRONT_KINDS}}


def forwarded(desc: SceneDescription, robot_spec=None):
    model = build_scene(desc, robot_spec)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def outward_normal_world(cabinet: CabinetSpec) -> np.ndarray:
    yaw = math.radians(cabinet.yaw_deg)
    return np.array([math.cos(yaw), math.sin(yaw), 0.0])


def rotate_about_axis(p, axis, point, theta) -> np.ndarray:
    R = np.zeros(9)
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, axis, theta)
    mujoco.mju_quat2Mat(R, quat)
    return R.reshape(3, 3) @ (p - point) + point


def predicted_handle(truth, p0, q) -> np.ndarray:
    if truth.joint_type is JointType.PRISMATIC:
        return p0 + q * truth.axis_direction_world
    return rotate_about_axis(p0, truth.axis_direction_world, truth.axis_point_world, q)


def qpos_index(model, front_name) -> int:
    return model.jnt_qposadr[model.joint(f"{front_name}_joint").id]


# --- every scene compiles and simulates cleanly -------------------------------------------------------


@pytest.mark.parametrize("scene_name", sorted(SCENES))
def test_scene_compiles_and_steps_one_second_without_warnings(scene_name):
    model, data = forwarded(SCENES[scene_name])
    mujoco.mj_step(model, data, nstep=int(round(1.0 / model.opt.timestep)))
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    # Closed fronts stay closed at rest (bottom doors are spring-balanced, top flaps rest on their limit).
    assert np.all(np.abs(data.qpos) < 1e-3)


def test_every_front_kind_appears_in_the_tested_scenes():
    kinds = {f.kind for desc in SCENES.values() for c in desc.cabinets for f in c.fronts}
    assert kinds == set(FRONT_KINDS)


def test_default_scene_handles_are_reachable_in_front_of_the_robot():
    model, data = forwarded(DEFAULT_SCENE)
    assert len(DEFAULT_SCENE.front_names()) == 4
    for name in DEFAULT_SCENE.front_names():
        p = data.site(f"{name}_handle").xpos
        assert 0.3 <= p[2] <= 1.0, name
        assert 0.5 <= math.hypot(p[0], p[1]) <= 0.8, name
        assert p[0] > 0.5  # in front of the robot, which faces +x
    # The cabinet faces the robot: its outward normal points back at the origin.
    assert np.allclose(outward_normal_world(DEFAULT_SCENE.cabinets[0]), [-1, 0, 0], atol=1e-12)


# --- ground-truth joints --------------------------------------------------------------------------------


@pytest.mark.parametrize("scene_name", sorted(SCENES))
def test_moving_a_joint_moves_the_handle_as_the_truth_predicts(scene_name):
    """Set each joint to 40 % of its range; the handle site must land where the truth axis puts it (1e-9 m)."""
    desc = SCENES[scene_name]
    model, data = forwarded(desc)
    for front in desc.cabinets[0].fronts:
        truth = front_joint_truth(model, data, front.name)
        p0 = data.site(f"{front.name}_handle").xpos.copy()
        q = 0.4 * truth.range[1]
        data.qpos[:] = 0.0
        data.qpos[qpos_index(model, front.name)] = q
        mujoco.mj_kinematics(model, data)
        assert np.allclose(data.site(f"{front.name}_handle").xpos, predicted_handle(truth, p0, q), atol=1e-9)
        assert truth.joint_type is (JointType.REVOLUTE if front.hinged else JointType.PRISMATIC)
        assert truth.range[0] == 0.0 and truth.range[1] > 0.0


@pytest.mark.parametrize("scene_name", sorted(SCENES))
def test_positive_joint_motion_opens_towards_the_viewer(scene_name):
    """A small positive motion moves a door/flap/drawer handle out of the front, a slider's sideways."""
    desc = SCENES[scene_name]
    model, data = forwarded(desc)
    n_out = outward_normal_world(desc.cabinets[0])
    for front in desc.cabinets[0].fronts:
        p0 = data.site(f"{front.name}_handle").xpos.copy()
        data.qpos[:] = 0.0
        data.qpos[qpos_index(model, front.name)] = 0.05
        mujoco.mj_kinematics(model, data)
        step = data.site(f"{front.name}_handle").xpos - p0
        if front.kind == "slider":
            assert abs(step @ n_out) < 1e-9
            assert np.linalg.norm(step) == pytest.approx(0.05)
        else:
            assert step @ n_out > 0.5 * np.linalg.norm(step), front.kind
        data.qpos[:] = 0.0
        mujoco.mj_kinematics(model, data)


@pytest.mark.parametrize("kind", FRONT_KINDS)
def test_force_at_the_handle_opens_the_front_along_its_truth_axis(kind):
    """Pull 30 N at a handle in the opening direction for 0.3 s: only that front opens, as predicted (1 mm)."""
    desc = random_scene(20, kinds=(kind,))
    model = build_scene(desc)
    cabinet = desc.cabinets[0]
    for target in (f.name for f in cabinet.fronts):
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        truth = front_joint_truth(model, data, target)
        site = data.site(f"{target}_handle")
        p0 = site.xpos.copy()
        pull = truth.axis_direction_world if kind == "slider" else outward_normal_world(cabinet)
        for _ in range(150):
            data.qfrc_applied[:] = 0.0
            mujoco.mj_applyFT(model, data, 30.0 * pull, np.zeros(3), site.xpos.copy(), model.body(target).id,
                              data.qfrc_applied)
            mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)
        q = data.qpos[qpos_index(model, target)]
        assert q > 0.05, target
        assert np.allclose(site.xpos, predicted_handle(truth, p0, q), atol=1e-3), target
        others = [qpos_index(model, f.name) for f in cabinet.fronts if f.name != target]
        assert np.all(np.abs(data.qpos[others]) < 1e-3), target


def test_truth_works_on_data_that_was_never_forwarded():
    model = build_scene(DEFAULT_SCENE)
    truth = front_joint_truth(model, mujoco.MjData(model), "front_a")
    assert np.allclose(truth.axis_direction_world, [0, 0, -1])  # left door seen from the robot: hinge at +y
    assert truth.axis_point_world[1] > 0.3


def test_truth_of_unknown_front_raises_input_error():
    model, data = forwarded(DEFAULT_SCENE)
    with pytest.raises(InputError, match="unknown front 'nope'"):
        front_joint_truth(model, data, "nope")


# --- look-alike fronts ----------------------------------------------------------------------------------


def front_geoms(model, front_name):
    body_id = model.body(front_name).id
    return {model.geom(g).name[len(front_name) + 1:]: g
            for g in range(model.ngeom) if model.geom_bodyid[g] == body_id}


@pytest.mark.parametrize("scene_name", sorted(SCENES))
def test_fronts_of_a_cabinet_share_colours_and_handle_geometry(scene_name):
    desc = SCENES[scene_name]
    model, data = forwarded(desc)
    fronts = [f.name for f in desc.cabinets[0].fronts]
    reference = front_geoms(model, fronts[0])
    for name in fronts[1:]:
        geoms = front_geoms(model, name)
        for part in ("panel", "handle_bar", "handle_post_a", "handle_post_b"):
            g, g0 = geoms[part], reference[part]
            assert np.array_equal(model.geom_rgba[g], model.geom_rgba[g0]), (name, part)
            assert model.geom_type[g] == model.geom_type[g0]
            if part != "panel":
                assert np.allclose(model.geom_size[g], model.geom_size[g0]), (name, part)
        assert model.geom_size[geoms["panel"]][0] == model.geom_size[reference["panel"]][0]  # thickness
    # The handle stands off the panel face by the same amount, and its site frame is z out, x along the bar.
    n_out = outward_normal_world(desc.cabinets[0])
    for name in fronts:
        geoms = front_geoms(model, name)
        R_site = data.site(f"{name}_handle").xmat.reshape(3, 3)
        assert np.allclose(R_site[:, 2], n_out, atol=1e-9)
        bar_axis = data.geom_xmat[geoms["handle_bar"]].reshape(3, 3)[:, 2]
        assert abs(bar_axis @ R_site[:, 0]) == pytest.approx(1.0)
        panel_face = data.geom_xpos[geoms["panel"]] + n_out * model.geom_size[geoms["panel"]][0]
        assert (data.site(f"{name}_handle").xpos - panel_face) @ n_out == pytest.approx(0.045)


# --- scene files ----------------------------------------------------------------------------------------


def rich_scene(tmp_path) -> SceneDescription:
    obj = tmp_path / "box.xml"
    obj.write_text(BYO_XML)
    cab = random_cabinet(np.random.default_rng(5), name="c2", n_rows=2, n_cols=3,
                         position_world_m=(0.7, -1.0, 0.0))
    custom = CabinetSpec("c1", ((FrontSpec("f1", "slider", 0.45, 0.3, slide_to="right", open_limit=0.3),
                                 FrontSpec("f2", "left", 0.35, 0.3, open_limit=math.radians(95.0),
                                           handle_offset_m=(0.1, 0.05), handle_vertical=False)),),
                         yaw_deg=170.0, front_rgba=(0.2, 0.3, 0.4, 1.0))
    return SceneDescription(cabinets=(custom, cab), camera=CameraPlacement(width_px=320, height_px=240),
                            robot_base_position_world_m=(0.1, 0.2, 0.0), robot_base_yaw_deg=10.0,
                            timestep_s=0.001, objects=(ObjectPlacement(str(obj), "box", (1.0, 1.0, 0.0), 45.0),))


def assert_same_scene(a: SceneDescription, b: SceneDescription):
    """Equal up to float round-off (limits are written in degrees, hence radians(degrees(x)) != x)."""
    def same(x, y):
        if isinstance(x, dict):
            assert x.keys() == y.keys()
            for k in x:
                same(x[k], y[k])
        elif isinstance(x, list):
            assert len(x) == len(y)
            for u, v in zip(x, y):
                same(u, v)
        elif isinstance(x, float):
            assert x == pytest.approx(y, rel=1e-12, abs=1e-12)
        else:
            assert x == y
    same(scene_to_dict(a), scene_to_dict(b))


@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_scene_file_round_trip(tmp_path, suffix):
    for desc in (DEFAULT_SCENE, rich_scene(tmp_path)):
        path = tmp_path / f"scene{suffix}"
        save_scene(desc, path)
        assert_same_scene(load_scene(path), desc)
    assert load_scene(tmp_path / f"scene{suffix}") == load_scene(tmp_path / f"scene{suffix}")
    save_scene(DEFAULT_SCENE, tmp_path / f"default{suffix}")
    assert load_scene(tmp_path / f"default{suffix}") == DEFAULT_SCENE


def test_example_file_reproduces_the_default_scene():
    assert_same_scene(load_scene(EXAMPLE_TOML), DEFAULT_SCENE)


def test_seeded_cabinet_in_a_file_is_the_random_cabinet_of_that_seed():
    desc = scene_from_dict({"cabinets": [{"name": "cab", "seed": 7, "kinds": ["left", "drawer"],
                                          "depth_m": 0.5}]})
    expected = random_cabinet(np.random.default_rng(7), kinds=("left", "drawer"), name="cab")
    assert desc.cabinets[0].rows == expected.rows
    assert desc.cabinets[0].depth_m == 0.5
    build_scene(desc)


GOOD_FRONT = '{"name": "f", "kind": "left", "width_m": 0.4, "height_m": 0.3}'
BAD_SCENES = {
    "bad_json": (".json", '{"cabinets": [}', "not valid JSON"),
    "bad_toml": (".toml", "timestep_s = \n", "not valid TOML"),
    "unknown_kind": (".json", '{"cabinets": [{"name": "c", "fronts": [{"name": "f", "kind": "swing", '
                              '"width_m": 0.4, "height_m": 0.3}]}]}',
                     "cabinets[0].fronts[0]: front 'f': unknown kind 'swing'"),
    "negative_size": (".json", '{"cabinets": [{"name": "c", "fronts": [{"name": "f", "kind": "left", '
                               '"width_m": -0.4, "height_m": 0.3}]}]}', "width_m must be in"),
    "string_size": (".toml", '[[cabinets]]\nname = "c"\n[[cabinets.fronts]]\nname = "f"\nkind = "left"\n'
                             'width_m = "wide"\nheight_m = 0.3\n',
                   "cabinets[0].fronts[0].width_m: expected a number"),
    "bool_size": (".json", '{"timestep_s": true}', "timestep_s: expected a number"),
    "short_vector": (".json", '{"camera": {"position_m": [1, 2]}}', "camera.position_m: expected a list of 3"),
    "unknown_key": (".json", '{"camras": {}}', "unknown key 'camras'"),
    "missing_key": (".json", '{"cabinets": [{"fronts": [' + GOOD_FRONT + "]}]}", "cabinets[0].name: missing"),
    "fronts_not_list": (".json", '{"cabinets": [{"name": "c", "fronts": 3}]}', "expected a list of tables"),
    "top_not_table": (".json", "[1, 2]", "must be a table"),
    "duplicate_names": (".json", '{"cabinets": [{"name": "c", "fronts": [' + GOOD_FRONT + ", " + GOOD_FRONT
                                 + "]}]}", "front names must be unique"),
    "limit_unit": (".json", '{"cabinets": [{"name": "c", "fronts": [{"name": "f", "kind": "drawer", '
                            '"width_m": 0.4, "height_m": 0.3, "open_limit_deg": 30}]}]}', "takes open_limit_m"),
    "row_gap": (".json", '{"cabinets": [{"name": "c", "fronts": [{"name": "f", "kind": "left", "row": 1, '
                         '"width_m": 0.4, "height_m": 0.3}]}]}', "without gaps"),
    "seed_and_fronts": (".json", '{"cabinets": [{"name": "c", "seed": 1, "fronts": [' + GOOD_FRONT + "]}]}",
                        "either fronts or seed"),
    "bad_seed_kind": (".json", '{"cabinets": [{"name": "c", "seed": 1, "kinds": ["door"]}]}',
                      "cabinets[0]: unknown front kind 'door'"),
    "zero_timestep": (".toml", "timestep_s = 0.0\n", "timestep_s must be in"),
    "camera_resolution": (".toml", "[camera]\nwidth_px = 0\n", "width_px must be an integer"),
    "missing_object": (".toml", '[[objects]]\nfile = "nothere.xml"\n', "objects[0].file: object file not found"),
    "bad_suffix": (".yaml", "a: 1", "must end in .json or .toml"),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENES))
def test_bad_scene_file_raises_input_error_naming_file_and_key(tmp_path, case):
    suffix, text, message = BAD_SCENES[case]
    path = tmp_path / f"scene{suffix}"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_scene(path)
    assert message in str(info.value)
    assert info.value.source == str(path)


def test_missing_scene_file_raises_input_error(tmp_path):
    with pytest.raises(InputError, match="scene file not found"):
        load_scene(tmp_path / "nothere.toml")


def test_bad_json_reports_the_line(tmp_path):
    path = tmp_path / "scene.json"
    path.write_text('{\n  "timestep_s": 0.002,\n  "camera": ,\n}')
    with pytest.raises(InputError) as info:
        load_scene(path)
    assert info.value.line == 3


# --- bring-your-own objects and the robot -----------------------------------------------------------------

BYO_XML = """<mujoco model="byo_box">
  <compiler angle="degree"/>
  <worldbody>
    <geom name="base" type="box" size="0.1 0.1 0.1" pos="0 0 0.1"/>
    <body name="lid" pos="0 0 0.2">
      <joint name="hinge" type="hinge" axis="0 1 0" range="0 90" damping="1"/>
      <geom type="box" size="0.1 0.1 0.01" pos="0.1 0 0" mass="0.5"/>
      <site name="handle" pos="0.2 0 0"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_object_file_is_loaded_and_placed(tmp_path):
    path = tmp_path / "box.xml"
    path.write_text(BYO_XML)
    spec = build_scene_spec(DEFAULT_SCENE)
    box = add_object_file(spec, path, position_world_m=(0.5, -0.8, 0.0), yaw_deg=90.0)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert box.name == "box" and box.site_names == ("handle",)
    # The site (0.2, 0, 0.2) in the file, turned 90 deg about z and moved to (0.5, -0.8, 0).
    assert np.allclose(data.site_xpos[find_site(model, "handle", box)], [0.5, -0.6, 0.2], atol=1e-9)
    assert model.jnt_range[find_joint(model, "hinge", box)] == pytest.approx([0.0, math.pi / 2])
    mujoco.mj_step(model, data, nstep=100)
    assert [w.number for w in data.warning] == [0] * len(data.warning)


def test_object_in_a_scene_file_is_resolved_relative_to_the_file(tmp_path):
    (tmp_path / "box.xml").write_text(BYO_XML)
    (tmp_path / "scene.toml").write_text('[[objects]]\nfile = "box.xml"\nposition_m = [1.0, 0.0, 0.0]\n')
    desc = load_scene(tmp_path / "scene.toml")
    model = build_scene(desc)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "box/handle") >= 0


def test_unknown_site_or_joint_lists_the_names_in_the_file(tmp_path):
    path = tmp_path / "box.xml"
    path.write_text(BYO_XML)
    spec = build_scene_spec(DEFAULT_SCENE)
    box = add_object_file(spec, path)
    model = spec.compile()
    with pytest.raises(InputError, match="unknown site 'knob'; sites in the file: handle"):
        find_site(model, "knob", box)
    with pytest.raises(InputError, match="unknown joint 'slide'; joints in the file: hinge"):
        find_joint(model, "slide", box)
    with pytest.raises(InputError, match="unknown site 'knob'; sites in the model: .*front_a_handle"):
        find_site(model, "knob")


@pytest.mark.parametrize("content, message", [
    (None, "object file not found"),
    ("<mujoco><worldbody><body>", "not a valid MJCF model"),
    ('<mujoco><asset><mesh name="m" file="gone.stl"/></asset><worldbody><geom type="mesh" mesh="m"/>'
     "</worldbody></mujoco>", "gone.stl"),
])
def test_bad_object_file_raises_input_error(tmp_path, content, message):
    path = tmp_path / "obj.xml"
    if content is not None:
        path.write_text(content)
    with pytest.raises(InputError, match=message) as info:
        add_object_file(build_scene_spec(DEFAULT_SCENE), path)
    assert info.value.source == str(path)


def stand_in_robot() -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    base = spec.worldbody.add_body(name="iiwa_base")
    base.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.1, 0.05, 0.0], pos=[0, 0, 0.05])
    link = base.add_body(name="link1", pos=[0.0, 0.0, 0.1])
    link.add_joint(name="joint1", axis=[0, 0, 1], range=[-2.9, 2.9], limited=mujoco.mjtLimited.mjLIMITED_TRUE)
    link.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.05, 0.2, 0.0], pos=[0, 0, 0.2])
    link.add_site(name="flange", pos=[0.0, 0.0, 0.45])
    spec.add_actuator(name="act1", target="joint1", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    return spec


def test_robot_is_attached_at_the_base_pose_with_prefix():
    robot = stand_in_robot()
    desc = SceneDescription(cabinets=DEFAULT_SCENE.cabinets, robot_base_position_world_m=(0.1, -0.2, 0.0),
                            robot_base_yaw_deg=90.0)
    model, data = forwarded(desc, robot)
    assert np.allclose(data.body("robot/iiwa_base").xpos, [0.1, -0.2, 0.0])
    assert np.allclose(data.body("robot/iiwa_base").xmat.reshape(3, 3)[:, 0], [0, 1, 0], atol=1e-12)
    assert np.allclose(data.site("robot/flange").xpos, [0.1, -0.2, 0.55])
    assert model.actuator("robot/act1").trnid[0] == model.joint("robot/joint1").id
    model2 = build_scene(DEFAULT_SCENE, robot)  # the caller's spec is copied, so it can be attached again
    assert model2.nbody == model.nbody
    mujoco.mj_step(model, data, nstep=200)
    assert [w.number for w in data.warning] == [0] * len(data.warning)


def test_robot_without_base_body_raises_input_error():
    with pytest.raises(InputError, match="no body 'iiwa_base'"):
        build_scene(DEFAULT_SCENE, mujoco.MjSpec())


# --- camera ---------------------------------------------------------------------------------------------


def make_camera(model, data, **kwargs) -> SimCamera:
    try:
        return SimCamera(model, data, **kwargs)
    except Exception as error:  # no OpenGL on this machine
        pytest.skip(f"offscreen rendering unavailable: {error}")


def back_project(frame, mask) -> np.ndarray:
    v, u = np.nonzero(mask)
    z = frame.depth_m[v, u]
    points_cam = np.linalg.inv(frame.K) @ np.vstack([u, v, np.ones_like(u)]) * z
    return (frame.T_world_cam[:3, :3] @ points_cam).T + frame.T_world_cam[:3, 3]


@pytest.fixture(scope="module")
def default_frame():
    model, data = forwarded(DEFAULT_SCENE)
    with make_camera(model, data) as camera:
        return model, data, camera.capture()


def test_intrinsics_match_the_field_of_view():
    K = intrinsics_from_fovy(42.5, 640, 480)
    assert K[1, 1] == pytest.approx(240 / math.tan(math.radians(21.25)))
    assert K[0, 0] == K[1, 1] and (K[0, 2], K[1, 2]) == (319.5, 239.5)
    assert 2 * math.degrees(math.atan(320 / K[0, 0])) == pytest.approx(54.9, abs=0.2)  # D435 at 4:3
    assert intrinsics_from_fovy(42.5, 1280, 720)[0, 0] == pytest.approx(925, abs=5)  # D435: about 920


def test_depth_of_the_floor_is_correct_within_1cm():
    """A tilted camera over the bare floor: every back-projected pixel must lie on z = 0 (1 cm)."""
    desc = SceneDescription(cabinets=(), camera=CameraPlacement((0.0, 0.0, 1.2), (1.0, 0.3, 0.0), 320, 240))
    model, data = forwarded(desc)
    with SimCamera.for_scene(model, data, desc.camera) as camera:
        frame = camera.capture()
    assert frame.depth_m.shape == (240, 320)
    assert frame.K == pytest.approx(intrinsics_from_fovy(desc.camera.fovy_deg, 320, 240))
    hit = frame.depth_m > 0
    assert hit.mean() > 0.9
    assert np.abs(back_project(frame, hit)[:, 2]).max() < 0.01
    # The optical axis passes through the look-at point, at its distance.
    assert frame.depth_m[119:121, 159:161].mean() == pytest.approx(np.linalg.norm([1.0, 0.3, -1.2]), abs=0.01)


def test_back_projected_handle_pixels_land_on_the_handle_sites(default_frame):
    model, data, frame = default_frame
    T_cam_world = np.linalg.inv(frame.T_world_cam)
    for name in DEFAULT_SCENE.front_names():
        p_world = data.site(f"{name}_handle").xpos
        p_cam = T_cam_world[:3, :3] @ p_world + T_cam_world[:3, 3]
        u, v = (frame.K @ p_cam)[:2] / p_cam[2]
        mask = np.zeros(frame.depth_m.shape, bool)
        mask[int(round(v)), int(round(u))] = True
        assert np.linalg.norm(back_project(frame, mask)[0] - p_world) < 0.02, name
        assert frame.segmentation[int(round(v)), int(round(u))] == model.body(name).id


def test_segmentation_gives_every_front_its_own_id(default_frame):
    model, data, frame = default_frame
    ids = segment_ids(model, DEFAULT_SCENE.front_names())
    assert len(set(ids.values())) == len(ids)
    for name, body_id in ids.items():
        assert (frame.segmentation == body_id).sum() > 1000, name
    assert (frame.segmentation == -1).any()  # the floor
    assert frame.rgb.shape == (480, 640, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth_m.dtype == np.float32 and frame.segmentation.dtype == np.int32
    # OpenCV frame: right-handed rotation, camera looking towards the cabinet (+x).
    R = frame.T_world_cam[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) == pytest.approx(1.0)
    assert R[0, 2] > 0.5 and R[2, 1] < 0  # z forward towards +x, image y pointing down


def test_depth_noise_grows_with_distance_squared():
    model, data = forwarded(DEFAULT_SCENE)
    with make_camera(model, data) as clean, make_camera(model, data, depth_noise_std_at_1m_m=0.01,
                                                        rng=np.random.default_rng(0)) as noisy:
        d0, d1 = clean.capture().depth_m, noisy.capture().depth_m
    hit = d0 > 0
    ratio = (d1[hit] - d0[hit]) / d0[hit] ** 2
    assert np.std(ratio) == pytest.approx(0.01, rel=0.05)


def test_docs_full_example_builds(tmp_path):
    docs = open(os.path.join(os.path.dirname(__file__), "..", "docs", "scenes.md")).read()
    example = docs.split("## Full example")[1].split("```toml\n")[1].split("```")[0]
    (tmp_path / "scene.toml").write_text(example)
    (tmp_path / "my_box.xml").write_text(BYO_XML)
    desc = load_scene(tmp_path / "scene.toml")
    assert [f.kind for f in desc.cabinets[0].fronts] == ["bottom", "slider", "left"]
    model, data = forwarded(desc)
    mujoco.mj_step(model, data, nstep=250)
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    assert model.vis.global_.offwidth == 1280
