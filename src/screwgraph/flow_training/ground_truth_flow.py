"""Ground-truth articulation flow in the simulator: how each point of a front moves as the front opens.

Articulation flow (Zeng et al.'s "motion residual flow", Flowbot3D's target) is the displacement of each
point of the moving part under a small opening increment ``d theta``, divided by ``d theta``: the point's
velocity ``v + omega x p`` under the joint's twist. As in Flowbot3D, the flow of a part is normalised so
that its largest vector has length 1, which keeps the ratios between points: a door's flow grows linearly
from 0 at the hinge to 1 at the far edge, which is what locates the hinge. Directions are the opening
direction (``+theta`` of :func:`~screwgraph.world.front_truth.front_joint_truth`).

The training data of a flow network and the tests of :mod:`~screwgraph.perception.affordance_prior` use
:func:`front_flow_in_frame`; :func:`flow_by_moving_the_joint` is the same flow measured by moving the
joint in MuJoCo, which checks the analytic one.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from screwgraph.errors import InputError
from screwgraph.perception.articulation_flow import articulation_flow
from screwgraph.perception.articulation_flow import (
    normalise_flow as normalise_flow_with_scale,
)
from screwgraph.perception.point_cloud import masked_cloud
from screwgraph.robot_interface import RGBDFrame
from screwgraph.screw import JointType
from screwgraph.world.front_truth import front_joint_truth


def normalise_flow(flow: np.ndarray) -> np.ndarray:
    """Scale ``(N, 3)`` flow so that its longest vector has length 1 (Flowbot3D's normalisation)."""
    return normalise_flow_with_scale(flow)[0]


def articulation_flow_world(model: mujoco.MjModel, data: mujoco.MjData, front_name: str,
                            points_world: np.ndarray) -> np.ndarray:
    """Normalised flow (world frame) of ``(N, 3)`` world points that move with front ``front_name``."""
    truth = front_joint_truth(model, data, front_name)
    p = np.atleast_2d(np.asarray(points_world, dtype=float))
    axis_point = None if truth.joint_type is JointType.PRISMATIC else truth.axis_point_world
    return normalise_flow(articulation_flow(p, truth.axis_direction_world, axis_point))


def flow_by_moving_the_joint(model: mujoco.MjModel, data: mujoco.MjData, front_name: str,
                             points_world: np.ndarray, increment: float = 1e-5) -> np.ndarray:
    """Normalised flow measured by opening the front by ``increment`` (rad or m) on a copy of ``data``."""
    body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, front_name)
    joint_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{front_name}_joint")
    if body_id < 0 or joint_id < 0:
        raise InputError(f"unknown front {front_name!r}: the model has no body and joint of that name")
    scratch = mujoco.MjData(model)
    scratch.qpos[:] = data.qpos
    mujoco.mj_kinematics(model, scratch)
    p = np.atleast_2d(np.asarray(points_world, dtype=float))
    R0, t0 = scratch.xmat[body_id].reshape(3, 3).copy(), scratch.xpos[body_id].copy()
    p_body = (p - t0) @ R0
    scratch.qpos[model.jnt_qposadr[joint_id]] += increment
    mujoco.mj_kinematics(model, scratch)
    moved = p_body @ scratch.xmat[body_id].reshape(3, 3).T + scratch.xpos[body_id]
    return normalise_flow((moved - p) / increment)


@dataclass(frozen=True)
class FrontFlow:
    """The pixels of one front in a frame, their points and their normalised flow, in the camera frame."""

    front_name: str
    mask: np.ndarray  # (h, w) bool
    points_cam: np.ndarray  # (N, 3)
    flow_cam: np.ndarray  # (N, 3), longest vector 1
    pixels_uv: np.ndarray  # (N, 2)


def front_mask(model: mujoco.MjModel, frame: RGBDFrame, front_name: str) -> np.ndarray:
    """The pixels of front ``front_name`` (panel, handle, drawer box) in the frame's segmentation."""
    if frame.segmentation is None:
        raise InputError("the frame has no segmentation image; render it with SimCamera")
    body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, front_name)
    if body_id < 0:
        raise InputError(f"unknown front {front_name!r}: the model has no body of that name")
    return frame.segmentation == body_id


def front_flow_in_frame(model: mujoco.MjModel, data: mujoco.MjData, frame: RGBDFrame, front_name: str,
                        mask: np.ndarray | None = None) -> FrontFlow:
    """Points of ``mask`` (default: the front's pixels) and their flow as if they moved with the front."""
    mask = front_mask(model, frame, front_name) if mask is None else np.asarray(mask, dtype=bool)
    cloud = masked_cloud(frame, mask)
    if len(cloud) == 0:
        raise InputError(f"front {front_name!r} has no pixel with depth in the frame")
    flow_world = articulation_flow_world(model, data, front_name, cloud.points_world)
    flow_cam = flow_world @ frame.T_world_cam[:3, :3]  # R_cam_world applied to each row
    return FrontFlow(front_name, mask, cloud.points_cam, flow_cam, cloud.pixels_uv)
