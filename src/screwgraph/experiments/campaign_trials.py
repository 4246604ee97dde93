"""The randomized trials of a campaign: each one a function of (seed, index), so any trial can be re-run alone.

Usage::

    spec = campaign_trial(seed=7, index=42, prior="network")       # a JSON-ready dict
    record = run_campaign_trial(spec)                               # one trial; never raises

:func:`campaign_trial` draws, from ``numpy.random.default_rng([seed, index])``:

* **a procedural cabinet** (most trials): 1-3 rows x 1-3 columns of look-alike fronts of random kinds, one
  of which, in a random row and column, is the target; its kind cycles through the six front kinds with
  the index, so every kind gets the same share. The target's mass (1-3 kg), joint damping (0.5-2x) and
  friction (0.75-1.5x the defaults), joint range (doors 80-120 deg, flaps 70-100 deg; drawers and sliders
  their default travel), handle orientation (vertical or horizontal bar) and, for drawers and flaps, its
  offset on the panel (within a quarter of its width and height of the centre) are drawn.
  The cabinet stands anywhere in a 3 x 3 m area in front of the robot's start, 1.1-1.9 m away and up to
  0.8 m to either side, turned to face the start within 30 deg;
* **another project's object** (every :data:`FOREIGN_EVERY`-th trial, when their packages are installed;
  :mod:`screwgraph.world.registry_objects`): placed by the same rules, its handle 0.25-1.2 m high (higher
  where the object would reach below the floor); grasped from the view (with ``grasp='site'``: at its
  site's frame where it has a site);
* the camera 1.1 m in front of the target's part, 0.5 m to its side and 1.3 m up, looking at the part's
  centre (a cabinet's target, or a foreign object's handle).

The robot starts at the origin on its mobile base and chooses where to stand
(:mod:`screwgraph.control.base_placement`); the grasp comes from the camera's view at the handle's pixel.
"""

from __future__ import annotations

import math
import time
import traceback
from dataclasses import replace
from pathlib import Path

import numpy as np

from screwgraph.world.cabinet import FRONT_KINDS, CabinetSpec, random_cabinet

#: Every this-many-th trial opens another project's object (when their packages are installed).
FOREIGN_EVERY = 8
#: Where the cabinets stand: distance ahead of the robot's start and to its side (m), turn (deg).
DISTANCE_RANGE_M, LATERAL_RANGE_M, YAW_JITTER_DEG = (1.1, 1.9), (-0.8, 0.8), 30.0
#: Heights of a foreign object's handle above the floor (m).
FOREIGN_HANDLE_HEIGHT_M = (0.25, 1.2)
#: The camera relative to the target's part: ahead of its face, to its side, above the floor (m).
CAMERA_AHEAD_M, CAMERA_SIDE_M, CAMERA_HEIGHT_M = 1.1, 0.5, 1.3


def campaign_trial(seed: int, index: int, prior: str = "network", grasp: str = "view",
                   foreign: bool = True, tilt_flaps: bool = False, stand_again: bool = True,
                   push_flaps: bool = True) -> dict:
    """The trial ``index`` of the campaign ``seed`` as a JSON-ready dict (what :func:`run_campaign_trial` runs).

    ``tilt_flaps`` (``TrialConfig.tilt_flaps``) is in the dict only when True, and ``stand_again`` and
    ``push_flaps`` (``TrialConfig.stand_again``, ``TrialConfig.push_flaps``) only when False, so that the
    specs of the campaigns run before they existed stay the same (run again, those trials now stand again
    and push flaps)."""
    rng = np.random.default_rng([seed, index])
    spec = {"seed": int(seed), "index": int(index), "prior": prior, "grasp": grasp}
    if tilt_flaps:
        spec["tilt_flaps"] = True
    if not stand_again:
        spec["stand_again"] = False
    if not push_flaps:
        spec["push_flaps"] = False
    if foreign and index % FOREIGN_EVERY == FOREIGN_EVERY - 1:
        from screwgraph.world.registry_objects import available_registry_objects

        objects = available_registry_objects()
        if objects:
            obj = objects[(index // FOREIGN_EVERY) % len(objects)]
            spec.update(source="foreign", object=obj.id, kind=f"foreign {obj.joint_type}",
                        handle_height_m=float(rng.uniform(*FOREIGN_HANDLE_HEIGHT_M)), **_placement(rng))
            return spec
    kind = FRONT_KINDS[index % len(FRONT_KINDS)]
    n_rows, n_cols = int(rng.integers(1, 4)), int(rng.integers(1, 4))
    if kind == "slider" and n_cols == 1:
        n_cols = 2  # a sliding door slides behind a neighbour
    spec.update(source="cabinet", kind=kind, n_rows=n_rows, n_cols=n_cols, row=int(rng.integers(n_rows)),
                col=int(rng.integers(n_cols)), cabinet_seed=int(rng.integers(2**31)),
                open_limit=_open_limit(rng, kind), handle_vertical=bool(rng.random() < 0.5),
                handle_offset_fraction=[float(v) for v in rng.uniform(-0.25, 0.25, 2)], **_placement(rng))
    return spec


def _placement(rng: np.random.Generator) -> dict:
    return {"distance_m": float(rng.uniform(*DISTANCE_RANGE_M)), "lateral_m": float(rng.uniform(*LATERAL_RANGE_M)),
            "yaw_jitter_deg": float(rng.uniform(-YAW_JITTER_DEG, YAW_JITTER_DEG))}


def _open_limit(rng: np.random.Generator, kind: str) -> float | None:
    if kind in ("left", "right"):
        return float(np.radians(rng.uniform(80.0, 120.0)))
    if kind in ("top", "bottom"):
        return float(np.radians(rng.uniform(70.0, 100.0)))
    return None  # drawers and sliders: their default travel


def _facing_pose(spec: dict) -> tuple[tuple[float, float], float]:
    """Where the part's face stands (x, y) and its yaw (deg; 180 faces the robot's start straight on)."""
    x, y = spec["distance_m"], spec["lateral_m"]
    facing = math.degrees(math.atan2(y, x)) + 180.0  # turned to look back at the start ...
    return (x, y), facing + spec["yaw_jitter_deg"]  # ... within the jitter


def campaign_scene(spec: dict):
    """The TrialConfig keywords of a cabinet trial: the scene and the target front."""
    from screwgraph.world.scene import CameraPlacement, SceneDescription

    rng = np.random.default_rng(spec["cabinet_seed"])
    cabinet = random_cabinet(rng, n_rows=spec["n_rows"], n_cols=spec["n_cols"])
    target = random_cabinet(rng, kinds=(spec["kind"],), n_rows=1, n_cols=1).rows[0][0]
    rows = [list(row) for row in cabinet.rows]
    slot = rows[spec["row"]][spec["col"]]
    u, v = spec["handle_offset_fraction"]
    # Doors and sliders keep their handle near the free edge; drawers and flaps get it anywhere near the middle.
    offset = (u * slot.width_m, v * slot.height_m) if spec["kind"] in ("drawer", "top", "bottom") else None
    target = replace(target, name=slot.name, width_m=slot.width_m, height_m=slot.height_m, open_limit=spec["open_limit"],
                     handle_vertical=spec["handle_vertical"], slide_to=slot.slide_to, handle_offset_m=offset)
    rows[spec["row"]][spec["col"]] = target
    (x, y), yaw = _facing_pose(spec)
    # The cabinet's origin is at its front's centre line; yaw 180 faces -x (the robot's start at the origin).
    cabinet = CabinetSpec(name=cabinet.name, rows=tuple(tuple(r) for r in rows), position_world_m=(x, y, 0.0),
                          yaw_deg=yaw, depth_m=cabinet.depth_m, plinth_height_m=cabinet.plinth_height_m)
    centre = _front_centre_world(cabinet, target.name)
    camera = _camera_for(centre[:2], yaw, float(centre[2]))
    return {"scene": SceneDescription(cabinets=(cabinet,), camera=CameraPlacement(*camera)), "front": target.name}


def _front_centre_world(cabinet: CabinetSpec, front: str) -> np.ndarray:
    """The closed centre of ``front`` in the world: where the camera looks (the target, not the cabinet's
    middle: aimed at the middle, a slider's handle at the edge of a 3-column cabinet fell outside the
    image, campaign seed 4 #35 and seed 5 #5)."""
    from screwgraph.control.robot_kinematics import base_pose_world  # an upright pose turned about z

    T_world_cab = base_pose_world(cabinet.position_world_m, math.radians(cabinet.yaw_deg))
    return (T_world_cab @ np.append(cabinet.front_centres_cab()[front], 1.0))[:3]


def _camera_for(face_xy: np.ndarray, yaw_deg: float, look_height_m: float):
    """(position, look_at) of the camera ahead of a face at ``face_xy`` looking along yaw ``yaw_deg``."""
    yaw = math.radians(yaw_deg)
    out = np.array([math.cos(yaw), math.sin(yaw)])  # the face's outward normal (yaw 180: -x)
    side = np.array([-out[1], out[0]])
    position = face_xy + CAMERA_AHEAD_M * out + CAMERA_SIDE_M * side
    return ((float(position[0]), float(position[1]), CAMERA_HEIGHT_M),
            (float(face_xy[0]), float(face_xy[1]), float(look_height_m)))


def campaign_object(spec: dict, folder: Path):
    """The TrialConfig keywords of a foreign-object trial: its file, handle, pose and camera."""
    from screwgraph.world.handle_point import locate_handle
    from screwgraph.world.registry_objects import REGISTRY_OBJECTS
    from screwgraph.world.scene import CameraPlacement, SceneDescription

    obj = next(o for o in REGISTRY_OBJECTS if o.id == spec["object"])
    path = obj.file(folder)
    mark = locate_handle(path, point=obj.handle.get("handle_point"), site=obj.handle.get("handle_site"))
    (x, y), yaw = _facing_pose(spec)
    # Turn the object so that its handle's outward normal points along yaw, and put the handle at (x, y, h).
    n = np.array(mark.normal_obj)
    turn = yaw - math.degrees(math.atan2(n[1], n[0]))
    c, s = math.cos(math.radians(turn)), math.sin(math.radians(turn))
    p = np.array(mark.point_obj)
    p_turned = np.array([c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]])
    # The handle at its drawn height, unless that would put the object's lowest point below the floor.
    z = max(spec["handle_height_m"] - p_turned[2], -_lowest_point_m(path))
    origin = (x - p_turned[0], y - p_turned[1], z)
    camera = _camera_for(np.array([x, y]), yaw, z + p_turned[2])  # at the handle, where it ended up
    return {"object_file": path, **obj.handle, "object_joint": obj.joint, "object_pose": (origin, turn),
            "scene": SceneDescription(cabinets=(), camera=CameraPlacement(*camera))}


def _lowest_point_m(path: str) -> float:
    """The lowest point of the object file's geoms (its own floor planes left out), in its frame."""
    import mujoco

    from screwgraph.world.objects import load_object_spec
    from screwgraph.world.part_geometry import lowest_point_m

    model = load_object_spec(path).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return lowest_point_m(model, data)


def run_campaign_trial(spec: dict, folder: str | None = None) -> dict:
    """Run one campaign trial; the record is the trial's JSON (less its history) plus the spec and ``error``.

    Never raises: an exception becomes a failed record (``failure: 'error'``) with its message and traceback.
    """
    from screwgraph.trials.open_trial import run_trial
    from screwgraph.trials.trial_config import TrialConfig

    start = time.perf_counter()
    record = {"spec": spec, "index": spec["index"], "kind": spec["kind"], "source": spec["source"],
              "row": spec.get("row")}
    try:
        grasp = {"grasp": spec["grasp"]}
        if spec["source"] == "cabinet":
            keywords = campaign_scene(spec)
        else:
            keywords = campaign_object(spec, Path(folder or "results/campaign") / "wrappers")
            if spec["grasp"] == "site":  # an object's site is trusted only when asked for; a point has none
                grasp = {"grasp": "site", "site_frame": True} if "handle_site" in keywords else {"grasp": "view"}
        config = TrialConfig(prior=spec["prior"], base="mobile", seed=spec["seed"] * 100_000 + spec["index"],
                             tilt_flaps=bool(spec.get("tilt_flaps", False)),
                             stand_again=bool(spec.get("stand_again", True)),
                             push_flaps=bool(spec.get("push_flaps", True)), **grasp, **keywords)
        result = run_trial(config).to_json_dict()
        result.pop("history", None)
        record.update(result, error=None)
    except Exception as error:  # noqa: BLE001 (a campaign records every failure, whatever raised it)
        record.update(success=False, failure="error", error=f"{type(error).__name__}: {error}",
                      traceback=traceback.format_exc(limit=-12), wall_time_s=time.perf_counter() - start)
    record["kind"], record["source"] = spec["kind"], spec["source"]
    return record
