"""Random views of random cabinets' fronts, rendered into :class:`~screwgraph.flow_training.flow_dataset.FlowSample`.

:class:`FrontViewRenderer` renders views of one cabinet; :func:`generate_samples` draws a seeded stream of
cabinets and renders each several times. The scenes: :func:`~screwgraph.world.cabinet.random_cabinet`
cabinets (every front kind), the target front closed or partly open, the other fronts mostly closed, and an
upright camera (small roll) 0.8-2 m from the target, up to 65 deg to either side of its normal and from
10 deg below to 60 deg above it, looking at the target with some jitter, as a camera behind or above a robot
would. Depth gets distance-squared noise of a random strength (0-3 mm at 1 m). The scene is built without
a robot. The ranges are :class:`~screwgraph.flow_training.flow_dataset.FlowDatasetConfig`'s defaults.

The simulator (MuJoCo and :mod:`screwgraph.world`) is imported by the functions that render, so importing
this module needs only numpy.
"""

from __future__ import annotations

import functools
import math
import os

import numpy as np

from screwgraph.errors import InputError
from screwgraph.flow_training.flow_dataset import KIND_NAMES, FlowDatasetConfig, FlowSample
from screwgraph.flow_training.training_masks import masked_sample_points
from screwgraph.perception.articulation_flow import articulation_flow, normalise_flow


def _look_at_quat_mujoco(position: np.ndarray, look_at: np.ndarray, roll_rad: float) -> np.ndarray:
    """MuJoCo camera quaternion (x right, y up, looking along -z) at ``position`` towards ``look_at``."""
    import mujoco

    forward = look_at - position
    forward /= np.linalg.norm(forward)
    up = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    right, cam_up = c * right + s * cam_up, -s * right + c * cam_up
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([right, cam_up, -forward]).flatten())
    return quat


@functools.lru_cache(maxsize=1)
def _depth_camera_class():
    """A :class:`SimCamera` that renders only depth and segmentation (the colour pass costs far more)."""
    from screwgraph.robot_interface import RGBDFrame
    from screwgraph.world.camera import SimCamera

    class DepthSegmentationCamera(SimCamera):
        def capture(self) -> RGBDFrame:
            self._renderer.enable_depth_rendering()
            depth = self._render().astype(np.float32)
            self._renderer.disable_depth_rendering()
            self._renderer.enable_segmentation_rendering()
            seg = self._render()
            self._renderer.disable_segmentation_rendering()
            rgb = np.zeros(depth.shape + (3,), dtype=np.uint8)
            return RGBDFrame(rgb=rgb, depth_m=self._finish_depth(depth), K=self.K.copy(),
                             T_world_cam=self.T_world_cam(), segmentation=self._body_ids(seg))

    return DepthSegmentationCamera


class FrontViewRenderer:
    """Renders :class:`FlowSample` views of the fronts of one cabinet (built without a robot).

    The camera is moved by editing ``model.cam_pos``/``model.cam_quat``, so one compiled model and one
    OpenGL context serve every view. ``model`` and ``data`` hold the state of the last view.
    Use it as a context manager, or call :meth:`close`.
    """

    def __init__(self, cabinet, config: FlowDatasetConfig = FlowDatasetConfig()):
        import mujoco

        from screwgraph.world.camera import CAMERA_NAME
        from screwgraph.world.scene import (
            CameraPlacement,
            SceneDescription,
            build_scene,
        )

        self.cabinet = cabinet
        desc = SceneDescription(cabinets=(cabinet,),
                                camera=CameraPlacement(width_px=config.width_px, height_px=config.height_px))
        self.model = build_scene(desc)
        self.data = mujoco.MjData(self.model)
        self.camera = _depth_camera_class()(self.model, self.data, CAMERA_NAME, config.width_px, config.height_px)
        self._cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME)
        self.config = config

    def __enter__(self) -> "FrontViewRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.camera.close()

    def joint_qpos_adr(self, front_name: str) -> int:
        return int(self.model.jnt_qposadr[self.model.joint(f"{front_name}_joint").id])

    def place_camera(self, rng: np.random.Generator, target_front: str) -> None:
        """Random camera looking at the target panel (call after setting the joints and ``mj_forward``)."""
        import mujoco

        cfg = self.config
        look_at = self.data.geom(f"{target_front}_panel").xpos + rng.normal(0.0, cfg.look_at_jitter_m, 3)
        yaw = math.radians(self.cabinet.yaw_deg)
        az = math.radians(rng.uniform(-cfg.azimuth_deg, cfg.azimuth_deg)) + yaw
        el = math.radians(rng.uniform(*cfg.elevation_deg))
        ray = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        position = look_at + rng.uniform(*cfg.distance_m) * ray
        position[2] = max(position[2], 0.15)  # a camera below the floor would see nothing
        roll = math.radians(rng.uniform(-cfg.roll_deg, cfg.roll_deg))
        self.model.cam_pos[self._cam_id] = position
        self.model.cam_quat[self._cam_id] = _look_at_quat_mujoco(position, look_at, roll)
        mujoco.mj_forward(self.model, self.data)

    def front_face_cam(self, front, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A point and the outward unit normal of ``front``'s panel face (where the handle is), camera frame."""
        geom = self.model.geom(f"{front.name}_panel").id
        normal_world = self.data.geom_xmat[geom].reshape(3, 3)[:, 0]  # the box's thickness axis, outwards
        point_world = self.data.geom_xpos[geom] + 0.5 * front.thickness_m * normal_world
        T_cam_world = np.linalg.inv(T_world_cam)
        return T_cam_world[:3, :3] @ point_world + T_cam_world[:3, 3], T_cam_world[:3, :3] @ normal_world

    def sample(self, rng: np.random.Generator, target: str | None = None,
               target_state: float | None = None) -> FlowSample | None:
        """Render one view of front ``target`` (default: a random front) at joint state ``target_state``
        (default: closed or partly open at random); None when the front is (nearly) out of sight."""
        import mujoco

        from screwgraph.world.front_truth import front_joint_truth

        cfg = self.config
        fronts = self.cabinet.fronts
        target_front = fronts[int(rng.integers(len(fronts)))] if target is None else \
            next((f for f in fronts if f.name == target), None)
        if target_front is None:
            raise InputError(f"unknown front {target!r}; fronts: {', '.join(f.name for f in fronts)}")
        self.data.qpos[:] = 0.0
        for front in fronts:
            limit = front.resolved_open_limit(self.cabinet.depth_m)
            if front is target_front:
                if target_state is not None:
                    q = target_state
                elif rng.random() < cfg.p_closed:
                    q = 0.0
                else:
                    q = rng.uniform(0.02, 1.0) * cfg.max_open_fraction * limit
            else:
                q = rng.uniform(0.0, 0.6) * limit if rng.random() < cfg.p_other_open else 0.0
            self.data.qpos[self.joint_qpos_adr(front.name)] = q
        mujoco.mj_forward(self.model, self.data)
        self.place_camera(rng, target_front.name)
        frame = self.camera.capture()
        coplanar = target_front.kind == "slider" or self.data.qpos[self.joint_qpos_adr(target_front.name)] == 0.0
        closed_neighbours = [self.model.body(f.name).id for f in fronts if f is not target_front
                             and self.data.qpos[self.joint_qpos_adr(f.name)] == 0.0]
        leak = closed_neighbours if coplanar and rng.random() < cfg.p_mask_leak else []
        face = self.front_face_cam(target_front, frame.T_world_cam) if rng.random() < cfg.p_mask_face_only else None
        points_cam, is_part, on_target = masked_sample_points(frame, self.model.body(target_front.name).id, rng,
                                                              cfg, leak, face)
        if points_cam is None:
            return None
        truth = front_joint_truth(self.model, self.data, target_front.name)
        T_cam_world = np.linalg.inv(frame.T_world_cam)
        axis_cam = T_cam_world[:3, :3] @ truth.axis_direction_world
        point_cam = (None if truth.axis_point_world is None
                     else T_cam_world[:3, :3] @ truth.axis_point_world + T_cam_world[:3, 3])
        flow = articulation_flow(points_cam, axis_cam, point_cam)
        try:
            flow_part, flow_scale = normalise_flow(flow[on_target])
        except InputError:  # every point on the hinge line: no direction to learn
            return None
        flow_cam = np.zeros_like(points_cam)
        flow_cam[on_target] = flow_part
        return FlowSample(points_cam=points_cam.astype(np.float32), flow_cam=flow_cam.astype(np.float32),
                          flow_scale=flow_scale, kind=KIND_NAMES.index(target_front.kind),
                          joint_state=float(self.data.qpos[self.joint_qpos_adr(target_front.name)]),
                          axis_direction_cam=axis_cam,
                          axis_point_cam=np.full(3, np.nan) if point_cam is None else point_cam,
                          T_world_cam=frame.T_world_cam, is_part=is_part)


def generate_samples(seed: int, n_samples: int, config: FlowDatasetConfig = FlowDatasetConfig(),
                     first_cabinet: int = 0, max_cabinets: int | None = None, progress=None) -> list[FlowSample]:
    """``n_samples`` samples from cabinets ``first_cabinet, first_cabinet + 1, ...`` of stream ``seed``.

    Cabinet ``i`` draws everything from ``numpy.random.default_rng([seed, i])``, so a dataset does not
    depend on how it is split into chunks, and two seeds give disjoint cabinets. Raises ``InputError``
    if more than ``max_cabinets`` cabinets would be needed (views are rejected when the target is hidden).
    """
    from screwgraph.world.cabinet import random_cabinet

    samples, cabinet_index = [], first_cabinet
    while len(samples) < n_samples:
        if max_cabinets is not None and cabinet_index - first_cabinet >= max_cabinets:
            raise InputError(f"only {len(samples)} of {n_samples} samples from {max_cabinets} cabinets; "
                             "the views are too often out of sight (check the camera ranges)")
        rng = np.random.default_rng([seed, cabinet_index])
        cabinet = random_cabinet(rng, yaw_deg=float(rng.uniform(-180.0, 180.0)),
                                 position_world_m=(float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), 0.0))
        renderer = FrontViewRenderer(cabinet, config)
        try:
            for _ in range(config.samples_per_cabinet):
                sample = None
                for _attempt in range(5):
                    sample = renderer.sample(rng)
                    if sample is not None:
                        break
                if sample is not None:
                    samples.append(sample)
                if len(samples) >= n_samples:
                    break
        finally:
            renderer.close()
        cabinet_index += 1
        if progress is not None:
            progress(len(samples), n_samples)
    return samples


def prefer_single_thread_rendering() -> None:
    """Ask Mesa's software rasteriser (llvmpipe, what EGL uses without a GPU) to draw in the calling thread.

    On a machine with few, busy cores, small depth images render faster so than with its worker threads.
    It only takes effect before the first OpenGL context of the process, so the entry points call it;
    an ``LP_NUM_THREADS`` set by the user wins.
    """
    os.environ.setdefault("LP_NUM_THREADS", "0")
