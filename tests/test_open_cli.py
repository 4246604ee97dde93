"""``screwgraph open``: bring-your-own objects end to end, the JSON keys, and one-line errors (exit code 2)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from screwgraph.cli import main
from screwgraph.errors import InputError
from screwgraph.screw import JointType
from screwgraph.world.front_lookup import ObjectFront
from screwgraph.world.object_placement import (
    PLACEMENT_HEIGHT_RANGE_M,
    PLACEMENT_REACH_M,
    place_object_in_reach,
)
from screwgraph.world.scene import ObjectPlacement, SceneDescription, T_world_base_of
from screwgraph.world.sim_world import SimWorld

ROOT = Path(__file__).resolve().parents[1]
DOOR = str(ROOT / "examples" / "objects" / "door.xml")
DRAWER = str(ROOT / "examples" / "objects" / "drawer.xml")
DOCS = ROOT / "docs" / "cli.md"


def _run(capsys, *argv) -> tuple[int, str, str]:
    code = main(["open", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def _object_world(path: str, site: str, joint: str | None, placement: ObjectPlacement | None = None) -> SimWorld:
    name = Path(path).stem
    placement = placement or place_object_in_reach(path, site, name)
    return SimWorld(SceneDescription(cabinets=(), objects=(placement,)),
                    object_fronts=(ObjectFront(name, site, joint),))


def _documented_json_keys() -> set[str]:
    """The keys in the first column of the ``--json`` table of the ``screwgraph open`` section."""
    section = DOCS.read_text().split("# `screwgraph open`", 1)[1]
    table = section.split("## `--json` output", 1)[1].split("## Errors", 1)[0]
    keys = set()
    for line in table.splitlines():
        if line.startswith("| `"):
            keys.update(re.findall(r"`([a-z_]+)`", line.split("|")[1]))
    return keys


# --- the example objects in the world (fast) ------------------------------------------------------


@pytest.mark.parametrize("path, site, joint, joint_type", [(DOOR, "handle", "hinge", JointType.REVOLUTE),
                                                           (DRAWER, "pull", "slide", JointType.PRISMATIC)])
def test_object_truth_opens_along_the_handle_z_whatever_the_files_joint_sign(path, site, joint, joint_type):
    world = _object_world(path, site, joint)
    name = Path(path).stem
    T0 = world.handle_pose_world(name)
    truth = world.front_truth(name)
    assert truth.joint_type is joint_type and world.front_joint_type(name) is joint_type
    np.testing.assert_allclose(truth.T_world_grasp0.matrix(), T0, atol=1e-9)
    # Move the joint by 0.2 (rad or m) in whichever qpos direction opens it: the door's hinge opens
    # towards negative angles (range -110..0 deg), the drawer's slide towards positive travel.
    joint_id = world.model.joint(f"{name}/{joint}").id
    address = world.model.jnt_qposadr[joint_id]
    lo, hi = world.model.jnt_range[joint_id]
    world.data.qpos[address] = 0.2 if hi > 0 else -0.2
    mujoco.mj_forward(world.model, world.data)
    T_open = world.handle_pose_world(name)
    assert world.front_opening(name) == pytest.approx(0.2, abs=1e-12)
    # 1e-9: exact kinematics on both sides, only rounding in between.
    np.testing.assert_allclose(truth.grasp_pose(0.2).matrix(), T_open, atol=1e-9)
    np.testing.assert_allclose(world.front_truth(name).T_world_grasp0.matrix(), T0, atol=1e-9)
    # Opening moves the handle out of the part, towards the robot (the site's z).
    assert (T_open[:3, 3] - T0[:3, 3]) @ T0[:3, 2] > 0.02
    assert world.front_range(name) == pytest.approx((0.0, hi - lo))


def test_automatic_placement_puts_the_handle_in_front_of_the_robot_facing_it():
    placement = place_object_in_reach(DOOR, "handle", "door")
    world = _object_world(DOOR, "handle", "hinge", placement)
    T = world.handle_pose_world("door")
    # The door's handle is 0.355 m above its origin, below the comfortable band: the door is lifted.
    np.testing.assert_allclose(T[:3, 3], [PLACEMENT_REACH_M, 0.0, PLACEMENT_HEIGHT_RANGE_M[0]], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], [-1.0, 0.0, 0.0], atol=1e-9)
    assert placement.yaw_deg == pytest.approx(180.0) and placement.position_world_m[2] > 0.1


def test_automatic_placement_follows_a_turned_robot_base():
    desc = SceneDescription(cabinets=(), robot_base_position_world_m=(1.0, 2.0, 0.0), robot_base_yaw_deg=90.0)
    placement = place_object_in_reach(DRAWER, "pull", "drawer", T_world_base_of(desc))
    world = SimWorld(SceneDescription(cabinets=(), objects=(placement,), robot_base_position_world_m=(1.0, 2.0, 0.0),
                                      robot_base_yaw_deg=90.0), object_fronts=(ObjectFront("drawer", "pull"),))
    T = world.handle_pose_world("drawer")
    np.testing.assert_allclose(T[:3, 3], [1.0, 2.0 + PLACEMENT_REACH_M, 0.55], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], [0.0, -1.0, 0.0], atol=1e-9)
    assert world.front_kind("drawer") == "unknown" and world.front_joint_type("drawer") is None
    with pytest.raises(InputError, match="unknown"):
        world.front_truth("drawer")


def test_a_handle_site_whose_z_points_into_the_part_is_turned_round(tmp_path):
    flipped = tmp_path / "door.xml"
    flipped.write_text(Path(DOOR).read_text().replace('xyaxes="0 0 1 0 -1 0"', 'xyaxes="0 0 1 0 1 0"'))
    placement = ObjectPlacement(str(flipped), "door", (0.8, 0.14, 0.2), 180.0)
    world = _object_world(str(flipped), "handle", "hinge", placement)
    reference = _object_world(DOOR, "handle", "hinge", ObjectPlacement(DOOR, "door", (0.8, 0.14, 0.2), 180.0))
    assert world.handle_flipped("door") and not reference.handle_flipped("door")
    np.testing.assert_allclose(world.handle_pose_world("door"), reference.handle_pose_world("door"), atol=1e-9)
    np.testing.assert_allclose(world.front_truth("door").twist_world, reference.front_truth("door").twist_world,
                               atol=1e-9)


_FREE_BOX = """<mujoco><worldbody><body name="box" pos="0 0 0.5"><freejoint name="loose"/>
<geom type="box" size="0.1 0.1 0.1"/><site name="handle" pos="0.1 0 0" zaxis="1 0 0"/></body>
<body name="base"><geom type="box" pos="0 0 0.1" size="0.1 0.1 0.1"/><site name="fixed" pos="0.1 0 0.1" zaxis="1 0 0"/>
<body name="lid" pos="0 0 0.2"><joint name="lid_hinge" axis="0 1 0" range="0 1.5"/>
<geom type="box" pos="0 0 0.01" size="0.1 0.1 0.01"/></body></body></worldbody></mujoco>"""


@pytest.mark.parametrize("site, joint, match", [
    ("handle", "loose", "free joint; only hinge and slide"),
    ("fixed", None, "cannot move"),
    ("handle", "lid_hinge", "does not move site 'handle'"),
])
def test_object_fronts_reject_joints_and_sites_that_cannot_be_scored(tmp_path, site, joint, match):
    path = tmp_path / "box.xml"
    path.write_text(_FREE_BOX)
    with pytest.raises(InputError, match=match):
        _object_world(str(path), site, joint, ObjectPlacement(str(path), "box", (0.8, 0.0, 0.0), 180.0))


# --- errors on the command line (fast: each fails before the trial runs) -------------------------


def _bad_files(tmp_path: Path) -> dict[str, str]:
    files = {"bad.toml": "cabinets = [\n", "bad.json": '{"cabinets": [}',
             "bad.xml": "<mujoco><worldbody><body></mujoco>"}
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    return {name: str(tmp_path / name) for name in files}


BAD_INPUTS = {
    "missing scene file": (["--scene", "{tmp}/nothere.toml"], "scene file not found"),
    "malformed TOML scene": (["--scene", "{tmp}/bad.toml"], "not valid TOML"),
    "malformed JSON scene": (["--scene", "{tmp}/bad.json"], "not valid JSON"),
    "unknown front name": (["--door", "front_z"], "neither an index nor a front name; fronts: front_a"),
    "unknown front index": (["--door", "7"], "out of range; the scene has 4 fronts"),
    "missing object file": (["--object", "{tmp}/nothere.xml", "--handle-site", "handle"], "object file not found"),
    "malformed MJCF": (["--object", "{tmp}/bad.xml", "--handle-site", "handle"], "not a valid MJCF model"),
    "unknown site": (["--object", DOOR, "--handle-site", "knob"], "unknown site 'knob'; sites in the file: handle"),
    "unknown joint": (["--object", DOOR, "--handle-site", "handle", "--joint", "pivot"],
                      "unknown joint 'pivot'; joints in the file: hinge"),
    "handle site without object": (["--handle-site", "handle"], "--handle-site needs --object"),
    "object without handle": (["--object", DOOR], "--object needs the handle: --handle-point X,Y,Z"),
    "bad handle point": (["--object", DOOR, "--handle-point", "1,2"], "--handle-point must be three numbers"),
    "handle point in the air": (["--object", DOOR, "--handle-point", "0.5,0.5,0.5"],
                                "is on no part of the object: the nearest geom"),
    "handle point on a static part": (["--object", DOOR, "--handle-point", "-0.02,-0.225,0.32"],
                                      "on geom 'post_left' of body 'frame', a part that cannot move"),
    "site frame without site": (["--object", DOOR, "--handle-point", "0.065,0.14,0.355", "--site-frame"],
                                "--site-frame trusts a handle site's frame; it needs --handle-site"),
    "site frame without object": (["--site-frame"], "--site-frame needs --object"),
    "grasp at a site frame not trusted": (["--object", DOOR, "--handle-site", "handle", "--grasp", "site"],
                                          "grasp 'site' grasps in the handle site's frame"),
    "bad object pose": (["--object", DOOR, "--handle-site", "handle", "--object-pose", "1,2,3"],
                        "--object-pose must be four numbers"),
    "non-finite object pose": (["--object", DOOR, "--handle-site", "handle", "--object-pose", "1,nan,0,0"],
                               "--object-pose must be four numbers"),
    "prior without joint": (["--object", DOOR, "--handle-site", "handle", "--site-frame", "--prior", "wrong"],
                            "give the object's joint"),
    "video not a gif": (["--video", "{tmp}/trial.mp4"], "path ending in .gif"),
    "unreachable object": (["--object", DOOR, "--handle-site", "handle", "--joint", "hinge", "--object-pose",
                            "3,0,0,180"], "the arm cannot reach the handle of 'door'"),
}


@pytest.mark.parametrize("case", BAD_INPUTS, ids=list(BAD_INPUTS))
def test_bad_input_gives_one_line_and_exit_code_2(tmp_path, capsys, case):
    _bad_files(tmp_path)
    argv, expected = BAD_INPUTS[case]
    code, out, err = _run(capsys, *[a.replace("{tmp}", str(tmp_path)) for a in argv])
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("screwgraph: error: "), err
    assert expected in lines[0]
    assert "Traceback" not in err


def test_unreachable_object_says_where_the_handle_is_and_what_to_change(capsys):
    _, _, err = _run(capsys, "--object", DOOR, "--handle-site", "handle", "--object-pose", "3,0,0,180")
    # Where the handle is: the grasp found in the camera's view, within a centimetre of the site (2.94, -0.14, 0.35).
    assert re.search(r"at \(2\.9\d, -0\.1\d, 0\.3\d\) m", err) and "--object-pose" in err


# --- whole trials (slow: 10-15 s of simulation each) ----------------------------------------------


@pytest.mark.slow
def test_open_object_door_from_a_point_finds_its_joint_and_grasps_from_the_view(capsys):
    code, out, err = _run(capsys, "--object", DOOR, "--handle-point", "0.065,0.14,0.355", "--json")
    assert code == 0, err
    result = json.loads(out)
    assert result["success"] and result["failure"] is None
    assert result["front_kind"] == "hinge" and result["joint_type_true"] == "revolute"
    assert result["grasp"]["source"] == "view" and result["grasp"]["centre_error_m"] < 0.01
    assert "moved by joint 'hinge', a bar facing +x in the file" in " ".join(result["notes"])
    # Placed from the point's geometry alone: the handle straight in front of the base, facing it.
    assert result["object_pose"][3] == pytest.approx(180.0)
    np.testing.assert_allclose(result["handle_position_world_m"], [PLACEMENT_REACH_M, 0.0, 0.55], atol=0.01)


@pytest.mark.slow
def test_open_object_door_succeeds_and_reports_where_it_was_placed(capsys):
    code, out, err = _run(capsys, "--object", DOOR, "--handle-site", "handle", "--site-frame", "--joint", "hinge",
                          "--json")
    assert code == 0, err
    result = json.loads(out)
    assert result["success"] and result["failure"] is None
    assert result["front"] == "door" and result["front_kind"] == "hinge" and result["unit"] == "rad"
    assert result["joint_type_true"] == "revolute" and result["joint_type_est"] == "revolute"
    assert result["opened"] >= result["target"] == pytest.approx(np.deg2rad(60.0))
    assert result["tangent_similarity"] > 0.99
    assert result["object_placement"] == "automatic" and len(result["object_pose"]) == 4
    np.testing.assert_allclose(result["handle_position_world_m"], [PLACEMENT_REACH_M, 0.0, 0.55], atol=1e-6)
    assert result["slipped"] is False and result["limit_violations"] == 0


@pytest.mark.slow
def test_open_object_without_joint_is_judged_on_the_estimated_opening(capsys):
    code, out, err = _run(capsys, "--object", DRAWER, "--handle-site", "pull", "--site-frame")
    assert code == 0, err
    lines = out.strip().splitlines()
    assert lines[0].startswith(f"{DRAWER} placed at x 0.815, y 0.000, z 0.070 m, yaw 180.0 deg (automatic")
    assert "--object-pose 0.815,0,0.07,180" in lines[0]
    assert "opened" in lines[-1] and "(estimated)" in lines[-1] and "true unknown" in lines[-1]


@pytest.mark.slow
def test_open_default_door_json_has_the_documented_keys(capsys):
    code, out, err = _run(capsys, "--door", "0", "--json")
    assert code == 0, err
    result = json.loads(out)
    assert set(result) == _documented_json_keys()
    assert result["front"] == "front_a" and result["joint_type_true"] == "revolute"
    assert result["object_pose"] is None and result["opening_source"] == "truth"
