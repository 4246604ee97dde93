"""The handle at a point of an object file: the part, its joint, the frame from the geometry, and bad points."""

from __future__ import annotations

import math
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from screwgraph.errors import InputError
from screwgraph.world.handle_point import HANDLE_SITE, UNNAMED_JOINT, add_handle_site, locate_handle
from screwgraph.world.object_placement import PLACEMENT_REACH_M, place_object_in_reach
from screwgraph.world.objects import ROBOT_CONTYPE, add_object_file, load_object_spec
from screwgraph.world.scene import SceneDescription, build_scene_spec

ROOT = Path(__file__).resolve().parents[1]
DOOR = str(ROOT / "examples" / "objects" / "door.xml")
DRAWER = str(ROOT / "examples" / "objects" / "drawer.xml")
DOOR_BAR_CENTRE = (0.065, 0.14, 0.355)
URDF_DOOR = str(ROOT / "tests" / "data" / "urdf_door.urdf")  # the same door written as a URDF  # the door body at (0.002, -0.2, 0), its bar at (0.063, 0.34, 0.355)


def _panel_with_handle(tmp_path, handle_xml: str, joint_xml: str = '<joint name="hinge" axis="0 0 1"/>',
                       floor: bool = False) -> str:
    """A 40 x 50 cm door facing -y (its front at y = -0.01), hinged at x = 0, with the given handle geoms."""
    path = tmp_path / "panel.xml"
    path.write_text(f"""<mujoco>
  <worldbody>
    {'<geom name="floor" type="plane" size="2 2 0.1"/>' if floor else ''}
    <geom name="post" type="box" pos="-0.02 0 0.5" size="0.01 0.01 0.3"/>
    <body name="door" pos="0 0 0.5">
      {joint_xml}
      <geom name="panel" type="box" pos="0.2 0 0" size="0.2 0.01 0.25"/>
      {handle_xml}
    </body>
  </worldbody>
</mujoco>""")
    return str(path)


def test_a_sites_position_finds_the_part_its_joint_and_the_face_it_stands_on():
    mark = locate_handle(DOOR, site="handle")
    assert (mark.body_name, mark.joint_name, mark.handle_shape) == ("door", "hinge", "bar")
    np.testing.assert_allclose(mark.normal_obj, [1, 0, 0], atol=1e-9)  # out of the door's front
    np.testing.assert_allclose(np.abs(mark.along_obj), [0, 0, 1], atol=1e-9)  # the bar is vertical
    np.testing.assert_allclose(mark.point_obj, DOOR_BAR_CENTRE, atol=1e-9)


def test_a_point_on_the_bar_gives_the_same_handle_as_the_site():
    by_point, by_site = locate_handle(DOOR, point=DOOR_BAR_CENTRE), locate_handle(DOOR, site="handle")
    assert by_point.body_name == by_site.body_name and by_point.joint_name == by_site.joint_name
    np.testing.assert_allclose(by_point.normal_obj, by_site.normal_obj, atol=1e-9)


def test_a_drawer_pull_faces_out_of_the_drawer_front():
    mark = locate_handle(DRAWER, site="pull")
    assert mark.joint_name == "slide"
    np.testing.assert_allclose(mark.normal_obj, [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(np.abs(mark.along_obj), [0, 1, 0], atol=1e-9)  # a horizontal bar


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0, 90.0, 135.0])
def test_a_bar_in_any_orientation_is_found_along_its_axis(tmp_path, tilt_deg):
    # A capsule bar 4 cm in front of the door's face, turned by tilt about the face normal (-y).
    t = math.radians(tilt_deg)
    axis = np.array([math.sin(t), 0.0, math.cos(t)])
    path = _panel_with_handle(tmp_path, f'<geom name="bar" type="capsule" pos="0.3 -0.05 0" size="0.012 0.07" '
                                        f'zaxis="{axis[0]} {axis[1]} {axis[2]}"/>')
    mark = locate_handle(path, point=(0.3, -0.05, 0.5))
    assert mark.handle_shape == "bar"
    np.testing.assert_allclose(mark.normal_obj, [0, -1, 0], atol=1e-9)
    assert abs(float(np.dot(mark.along_obj, axis))) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("radius_m", [0.006, 0.02])
def test_a_knob_of_any_size_gets_the_vertical_across_the_face(tmp_path, radius_m):
    path = _panel_with_handle(tmp_path, f'<geom name="knob" type="sphere" pos="0.33 -0.05 0" size="{radius_m}"/>')
    mark = locate_handle(path, point=(0.33, -0.05, 0.0 + 0.5))
    assert mark.handle_shape == "knob"
    np.testing.assert_allclose(mark.normal_obj, [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(np.abs(mark.along_obj), [0, 0, 1], atol=1e-9)


def test_a_handle_at_the_panels_edge_still_faces_out_of_the_panel(tmp_path):
    # The bar's foot 1 cm from the free edge (x = 0.4): rays reach it from the side, the face decides.
    path = _panel_with_handle(tmp_path, '<geom name="bar" type="capsule" pos="0.39 -0.05 0" size="0.01 0.08"/>')
    mark = locate_handle(path, point=(0.39, -0.05, 0.5))
    np.testing.assert_allclose(mark.normal_obj, [0, -1, 0], atol=1e-9)


def _mesh_door(tmp_path) -> str:
    """A door whose panel is a mesh (a slab facing -y), with a capsule bar 4 cm in front of it."""
    (tmp_path / "slab.obj").write_text("".join(f"v {x} {y} {z}\n" for x in (0, 0.4) for y in (-0.01, 0.01)
                                               for z in (-0.25, 0.25))
                                       + "f 1 2 4 3\nf 5 7 8 6\nf 1 5 6 2\nf 3 4 8 7\nf 1 3 7 5\nf 2 6 8 4\n")
    path = tmp_path / "mesh_door.xml"
    path.write_text("""<mujoco><asset><mesh name="slab" file="slab.obj"/></asset><worldbody>
      <body name="door" pos="0 0 0.5"><joint name="hinge" axis="0 0 1"/>
        <geom type="mesh" mesh="slab"/><geom name="bar" type="capsule" pos="0.3 -0.05 0" size="0.01 0.08"/>
      </body></worldbody></mujoco>""")
    return str(path)


def test_a_mesh_panel_gives_its_bounding_box_face(tmp_path):
    mark = locate_handle(_mesh_door(tmp_path), point=(0.3, -0.05, 0.5))
    np.testing.assert_allclose(mark.normal_obj, [0, -1, 0], atol=1e-9)


def test_in_front_of_no_face_the_directions_the_handle_is_seen_from_decide(tmp_path, monkeypatch):
    import screwgraph.world.handle_point as handle_point

    monkeypatch.setattr(handle_point, "_face_behind", lambda *args: None)
    mark = locate_handle(_mesh_door(tmp_path), point=(0.3, -0.05, 0.5))
    assert float(np.dot(mark.normal_obj, [0, -1, 0])) > math.cos(math.radians(10.0))
    assert abs(float(np.dot(mark.normal_obj, [0, -1, 0])) - 1.0) > 1e-6  # the rays' mean, not a box face


@pytest.mark.parametrize("point, match", [
    ((0.3, -0.5, 0.5), "is on no part of the object: the nearest geom (geom 'bar' of body 'door') is 44.0 cm away"),
    ((-0.02, 0.0, 0.5), "is on geom 'post' of the world body, a part that cannot move"),
    ((1.5, 1.5, 0.0), "is on geom 'floor' of the world body, a part that cannot move"),
])
def test_a_point_on_nothing_that_moves_is_refused_saying_what_it_is_on(tmp_path, point, match):
    path = _panel_with_handle(tmp_path, '<geom name="bar" type="capsule" pos="0.3 -0.05 0" size="0.01 0.08"/>',
                              floor=True)
    with pytest.raises(InputError, match=re.escape(match)):
        locate_handle(path, point=point)


@pytest.mark.parametrize("joint_xml, match", [
    ('<freejoint name="loose"/>', "a part with a free or ball joint (loose (free))"),
    ('<joint name="a" axis="0 0 1"/><joint name="b" type="slide" axis="1 0 0"/>',
     "a part moved by 2 joints (a (hinge), b (slide))"),
])
def test_a_part_without_one_hinge_or_slide_is_refused(tmp_path, joint_xml, match):
    path = _panel_with_handle(tmp_path, '<geom name="bar" type="capsule" pos="0.3 -0.05 0" size="0.01 0.08"/>',
                              joint_xml=joint_xml)
    with pytest.raises(InputError, match=re.escape(match)):
        locate_handle(path, point=(0.3, -0.05, 0.5))


@pytest.mark.parametrize("point", [(1.0, 2.0), ("a", 0, 0), (0.0, float("nan"), 0.0)])
def test_a_malformed_point_is_refused(point):
    with pytest.raises(InputError, match="the handle point must be three"):
        locate_handle(DOOR, point=point)


def test_give_a_point_or_a_site():
    with pytest.raises(InputError, match="not both or neither"):
        locate_handle(DOOR)
    with pytest.raises(InputError, match="not both or neither"):
        locate_handle(DOOR, point=DOOR_BAR_CENTRE, site="handle")


def test_the_added_site_sits_at_the_point_with_z_out_of_the_part_wherever_the_object_is_placed():
    mark = locate_handle(DOOR, point=DOOR_BAR_CENTRE)
    placement = place_object_in_reach(DOOR, None, "door", handle=mark)
    assert placement.handle == mark and placement.yaw_deg == pytest.approx(180.0)
    model = build_scene_spec(SceneDescription(cabinets=(), objects=(placement,))).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    site = model.site(f"door/{HANDLE_SITE}").id
    np.testing.assert_allclose(data.site_xpos[site][:2], [PLACEMENT_REACH_M, 0.0], atol=1e-9)
    np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3)[:, 2], [-1, 0, 0], atol=1e-9)  # at the robot


def test_an_unnamed_joint_is_named_so_that_it_can_be_scored(tmp_path):
    path = _panel_with_handle(tmp_path, '<geom name="bar" type="capsule" pos="0.3 -0.05 0" size="0.01 0.08"/>',
                              joint_xml='<joint axis="0 0 1"/>')
    mark = locate_handle(path, point=(0.3, -0.05, 0.5))
    assert mark.joint_name == UNNAMED_JOINT
    spec = load_object_spec(path)
    add_handle_site(spec, mark)
    model = spec.compile()
    assert model.joint(UNNAMED_JOINT).id >= 0 and model.site(HANDLE_SITE).id >= 0


def test_attaching_a_file_drops_its_floor_and_makes_its_collision_geoms_touch_the_robot(tmp_path):
    # The Franka kitchen's convention: collision geoms contype=0, conaffinity=1; visual geoms 0 and 0.
    path = tmp_path / "kitchen_style.xml"
    path.write_text("""<mujoco><worldbody><geom name="floor" type="plane" size="1 1 0.1"/>
      <body name="door"><joint name="hinge" axis="0 0 1"/>
        <geom name="visual" type="box" size="0.2 0.01 0.2" contype="0" conaffinity="0"/>
        <geom name="collision" type="box" size="0.2 0.01 0.2" contype="0" conaffinity="1"/>
      </body></worldbody></mujoco>""")
    spec = mujoco.MjSpec()
    add_object_file(spec, str(path), name="k")
    model = spec.compile()
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "k/floor") == -1
    assert model.geom_conaffinity[model.geom("k/collision").id] & ROBOT_CONTYPE
    assert model.geom_conaffinity[model.geom("k/visual").id] == 0 and model.geom_contype[model.geom("k/visual").id] == 0



def test_a_urdf_door_is_found_and_placed_like_the_mjcf_one():
    # MuJoCo fuses the URDF's fixed root link into the world: the site goes on the door by its name.
    mark = locate_handle(URDF_DOOR, point=DOOR_BAR_CENTRE)
    assert (mark.body_name, mark.joint_name, mark.handle_shape) == ("door", "hinge", "bar")
    np.testing.assert_allclose(mark.normal_obj, [1, 0, 0], atol=1e-9)
    placement = place_object_in_reach(URDF_DOOR, None, "urdf_door", handle=mark)
    model = build_scene_spec(SceneDescription(cabinets=(), objects=(placement,))).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.site_xpos[model.site(f"urdf_door/{HANDLE_SITE}").id][:2], [PLACEMENT_REACH_M, 0.0],
                               atol=1e-9)


def test_a_malformed_urdf_is_named_as_one(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(InputError, match="not a valid URDF model"):
        locate_handle(str(path), point=(0, 0, 0))


@pytest.mark.slow
def test_a_urdf_door_opens_from_the_point_alone():
    from screwgraph.trials.open_trial import run_trial
    from screwgraph.trials.trial_config import TrialConfig

    result = run_trial(TrialConfig(object_file=URDF_DOOR, handle_point=DOOR_BAR_CENTRE))
    assert result.success and result.joint_type_true == "revolute" and result.joint_type_est == "revolute"
    assert result.grasp["centre_error_m"] < 0.01
