"""Training data for the flow network: rendered point clouds of one cabinet front and their articulation flow.

Usage:
    python -m screwgraph.flow_training.flow_dataset --out /tmp/flow-data --samples 2000 --seed 0

One :class:`FlowSample` is what the network sees at run time: the depth pixels of ONE front (panel,
handle and, for a drawer, its box), as the click segmentation masks it, back-projected into the OpenCV
camera frame (x right, y down, z forward) and subsampled to a fixed number of points, together with the
ground-truth articulation flow of each point in the same frame, FlowBot3D style:

* revolute joint with unit axis ``omega`` through ``q``: ``v(p) = omega x (p - q)``;
* prismatic joint with unit direction ``d``: ``v(p) = d``;

both signed so that positive joint motion opens the front (``front_joint_truth``), i.e. ``v`` is the
displacement of each point per unit joint increment. The flow is divided by its largest norm over the
part, so the point farthest from a hinge (and every point of a drawer) has flow 1; ``flow_scale``
keeps that norm (m/rad, or 1 for a prismatic joint).

A fraction of each sample's points (``context_fraction``, a quarter by default) is context: pixels of a
ring about 5 cm wide around the mask (the carcass, the frame, a neighbouring front), marked by
``is_part`` False, with flow 0. Seen with its surroundings, an open sliding door (a panel parallel to
the carcass front, beside or over its neighbour) differs from an open hinged door (a panel at an angle
to it), which the front's own points alone do not show. The part's points come first in each sample.

Network input is normalised by :func:`~screwgraph.perception.articulation_flow.normalise_points`: centred on the mean and divided by the largest
distance from it. The camera frame's orientation is kept, because the flow is predicted in that frame
(the paper's change to FlowBot3D, which predicted it in a world frame).

The scenes: :func:`~screwgraph.world.cabinet.random_cabinet` cabinets (every front kind), the target
front closed or partly open, the other fronts mostly closed, and an upright camera (small roll) 0.8-2 m
from the target, up to 65 deg to either side of its normal and from 10 deg below to 60 deg above it,
looking at the target with some jitter, as a camera behind or above a robot would. Depth gets
distance-squared noise of a random strength (0-3 mm at 1 m). The scene is built without a robot.

Loading a dataset and normalising points needs only numpy; the simulator (MuJoCo and
:mod:`screwgraph.world`) is imported by the functions that render.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from screwgraph.errors import InputError
from screwgraph.perception.articulation_flow import (
    CONTEXT_RING_M,
    articulation_flow,
    normalise_flow,
)

#: Front kinds in a fixed order; a sample's ``kind`` is an index into it (same as the world's FRONT_KINDS).
KIND_NAMES = ("left", "right", "top", "bottom", "drawer", "slider")
#: A mask that keeps only the front face (``p_mask_face_only``) drops the target's pixels farther than
#: this behind the face: the panel's edges (18 mm deep) and a drawer's box, not the face itself.
FACE_BEHIND_M = 0.006


@dataclass(frozen=True)
class FlowDatasetConfig:
    """How samples are drawn. Lengths in metres, angles in degrees."""

    n_points: int = 512
    """points per sample (drawn without replacement when the mask has enough pixels)"""
    width_px: int = 320
    """rendered image width"""
    height_px: int = 240
    """rendered image height"""
    min_mask_px: int = 150
    """a view in which the target front covers fewer pixels is drawn again"""
    distance_m: tuple[float, float] = (0.8, 2.0)
    """camera distance from the look-at point"""
    azimuth_deg: float = 65.0
    """largest horizontal angle between the viewing ray and the cabinet's front normal"""
    elevation_deg: tuple[float, float] = (-10.0, 60.0)
    """camera elevation above the look-at point"""
    roll_deg: float = 8.0
    """largest camera roll about its optical axis"""
    look_at_jitter_m: float = 0.08
    """standard deviation of the look-at point around the target panel's centre"""
    p_closed: float = 0.4
    """probability that the target front is closed"""
    max_open_fraction: float = 0.6
    """an open target is at a uniform fraction of its range in (0, this]"""
    p_other_open: float = 0.25
    """probability that each other front is partly open"""
    depth_noise_at_1m_m: tuple[float, float] = (0.0, 0.003)
    """range of the depth noise std at 1 m (noise grows with distance squared)"""
    context_fraction: float = 0.25
    """fraction of the points taken from a ring of pixels around the mask (carcass, frame, neighbouring
    fronts), marked as context (``is_part`` False) and with flow 0"""
    context_ring_m: float = CONTEXT_RING_M
    """width of that ring (see :func:`~screwgraph.perception.point_cloud.context_ring`)"""
    p_mask_leak: float = 0.4
    """probability that the mask also covers a closed neighbouring front touching the target, when the
    target lies in the front plane too (closed, or a slider); those points do not move (flow 0)"""
    p_mask_face_only: float = 0.8
    """probability that the mask keeps only the target's pixels on or in front of its front face (the
    panel's face and the handle), as a mask grown on the panel's plane does: the panel's edges and a
    drawer's box are then left to the context ring"""
    samples_per_cabinet: int = 16
    """views rendered of each random cabinet before a new one is built"""

    def __post_init__(self):
        if self.n_points < 16:
            raise InputError(f"n_points must be at least 16, got {self.n_points}")
        if not 0.0 <= self.context_fraction < 0.5:
            raise InputError(f"context_fraction must be in [0, 0.5), got {self.context_fraction}")
        if not self.context_ring_m > 0:
            raise InputError(f"context_ring_m must be positive, got {self.context_ring_m}")
        for name in ("p_mask_leak", "p_mask_face_only"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.samples_per_cabinet < 1:
            raise InputError(f"samples_per_cabinet must be at least 1, got {self.samples_per_cabinet}")


@dataclass(frozen=True)
class FlowSample:
    """One training sample; every vector is in the OpenCV camera frame of the rendered view."""

    points_cam: np.ndarray  # (N, 3) float32, metres
    flow_cam: np.ndarray  # (N, 3) float32, normalised: the largest norm over the part's points is 1
    flow_scale: float  # that largest norm before normalising: m/rad (revolute) or 1 (prismatic)
    kind: int  # index into KIND_NAMES
    joint_state: float  # rad or m, 0 closed
    axis_direction_cam: np.ndarray  # (3,) unit
    axis_point_cam: np.ndarray  # (3,) a point on a revolute axis; NaN for prismatic joints
    T_world_cam: np.ndarray  # (4, 4)
    is_part: np.ndarray  # (N,) bool: the point is on the front (else context around it, flow 0)

    @property
    def revolute(self) -> bool:
        return bool(np.all(np.isfinite(self.axis_point_cam)))


# --------------------------------------------------------------------------------------------- rendering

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
    """A :class:`SimCamera` that renders only depth and segmentation (the colour pass costs ~10x more)."""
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

        from screwgraph.world.cabinet import front_joint_truth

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
        points_cam, is_part, on_target = _masked_points(frame, self.model.body(target_front.name).id, rng, cfg,
                                                        leak, face)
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


def _masked_points(frame, body_id: int, rng: np.random.Generator, cfg: FlowDatasetConfig, leak_candidates=(),
                   face_cam=None):
    """``(points, is_part, on_target)``: back-projected, noisy, subsampled points of the mask and of a ring
    of context pixels around it; whether each is in the mask; whether it is in the mask and on the target
    front (the points with flow).

    The mask is the target's pixels (with ``face_cam = (point, normal)`` and the camera in front of that
    face, only those at most :data:`FACE_BEHIND_M` behind it: the face and the handle), plus, when ``leak_candidates``
    (body ids) is not empty, the pixels of one of them, drawn at random among those whose pixels touch
    the target's: the way a mask grown on a plane runs into a coplanar neighbour across a gap that
    neither depth nor colour shows.
    """
    from scipy import ndimage

    from screwgraph.perception.point_cloud import context_ring, organized_points_cam

    depth = frame.depth_m.astype(float)
    target = (frame.segmentation == body_id) & (depth > 0)
    if face_cam is not None and -face_cam[0] @ face_cam[1] > 0:  # (a camera behind the face sees the back)
        behind = (organized_points_cam(frame.depth_m, frame.K) - face_cam[0]) @ face_cam[1]
        target &= ~(behind < -FACE_BEHIND_M)
    if target.sum() < cfg.min_mask_px:
        return None, None, None
    mask = target
    if len(leak_candidates):
        touching = np.unique(frame.segmentation[ndimage.binary_dilation(target, iterations=4) & ~target])
        touching = [int(b) for b in touching if b in set(leak_candidates)]
        if touching:
            mask = target | ((frame.segmentation == touching[int(rng.integers(len(touching)))]) & (depth > 0))
    noise_at_1m = rng.uniform(*cfg.depth_noise_at_1m_m)
    depth = depth + noise_at_1m * depth**2 * rng.normal(0.0, 1.0, depth.shape)
    n_context = int(round(cfg.context_fraction * cfg.n_points))
    part_px = np.argwhere(mask)
    n_part = cfg.n_points - n_context
    chosen = part_px[rng.choice(len(part_px), n_part, replace=len(part_px) < n_part)]
    if n_context:
        ring_px = np.argwhere(context_ring(mask, frame.depth_m, frame.K, cfg.context_ring_m))
        if len(ring_px) == 0:
            ring_px = part_px
        chosen = np.vstack([chosen, ring_px[rng.choice(len(ring_px), n_context, replace=len(ring_px) < n_context)]])
    is_part = mask[chosen[:, 0], chosen[:, 1]]
    on_target = target[chosen[:, 0], chosen[:, 1]]
    v, u = chosen[:, 0].astype(float), chosen[:, 1].astype(float)
    z = depth[chosen[:, 0], chosen[:, 1]]
    K = frame.K
    points = np.column_stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z])
    return points, is_part, on_target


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


# ----------------------------------------------------------------------------------------------- storage

_ARRAY_FIELDS = ("points_cam", "flow_cam", "flow_scale", "kind", "joint_state", "axis_direction_cam",
                 "axis_point_cam", "T_world_cam", "is_part")


def stack_samples(samples: list[FlowSample]) -> dict[str, np.ndarray]:
    """Column arrays of ``samples`` (what :func:`save_dataset` writes)."""
    if not samples:
        raise InputError("no samples to stack")
    return {field: np.stack([np.asarray(getattr(s, field)) for s in samples]) for field in _ARRAY_FIELDS}


def save_dataset(samples: list[FlowSample], path: str | Path, config: FlowDatasetConfig, seed: int) -> Path:
    """Write ``samples`` as a compressed ``.npz`` (with the config and seed as JSON in ``meta``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = stack_samples(samples)
    arrays["points_cam"] = arrays["points_cam"].astype(np.float32)
    arrays["flow_cam"] = arrays["flow_cam"].astype(np.float32)
    meta = json.dumps({"seed": seed, "config": asdict(config), "kind_names": KIND_NAMES})
    np.savez_compressed(path, meta=np.array(meta), **arrays)
    return path


def load_dataset(path: str | Path) -> dict[str, np.ndarray]:
    """Column arrays of a dataset file or of every ``*.npz`` in a folder (concatenated in name order)."""
    path = Path(path)
    files = sorted(path.glob("*.npz")) if path.is_dir() else [path]
    if not files or not all(f.is_file() for f in files):
        raise InputError(f"no flow dataset at {path} (expected an .npz file or a folder of them)")
    parts = []
    for f in files:
        with np.load(f) as npz:
            missing = [k for k in _ARRAY_FIELDS if k not in npz]
            if missing:
                raise InputError(f"{f}: not a flow dataset, missing {missing}")
            parts.append({k: npz[k] for k in _ARRAY_FIELDS})
    return {k: np.concatenate([p[k] for p in parts]) for k in _ARRAY_FIELDS}


def _chunk_is_usable(path: Path, n: int, config: FlowDatasetConfig, seed: int) -> bool:
    """Whether an existing chunk was made with this config and seed and holds at least ``n`` samples."""
    if not path.exists():
        return False
    with np.load(path) as npz:
        meta = json.loads(str(npz["meta"])) if "meta" in npz else {}
        count = len(npz["kind"]) if "kind" in npz else 0
    if meta.get("seed") != seed or meta.get("config") != json.loads(json.dumps(asdict(config))):
        raise InputError(f"{path} was made with another seed or dataset config; use another --data-dir "
                         "or delete it")
    return count >= n


def _generate_chunk(path: Path, seed: int, n: int, config: FlowDatasetConfig, first_cabinet: int,
                    max_cabinets: int) -> float:
    t0 = time.perf_counter()
    samples = generate_samples(seed, n, config, first_cabinet=first_cabinet, max_cabinets=max_cabinets)
    save_dataset(samples, path, config, seed)
    return time.perf_counter() - t0


def generate_dataset_files(folder: str | Path, seed: int, n_samples: int,
                           config: FlowDatasetConfig = FlowDatasetConfig(), chunk: int = 1000, workers: int = 1,
                           log=print) -> list[Path]:
    """Generate ``n_samples`` into ``folder/flow_s<seed>_<k>.npz`` chunks of ``chunk`` samples.

    Chunk ``k`` draws its cabinets from ``[seed, k * C + i]`` (C: twice the cabinets a chunk needs, room
    for rejected views), so a chunk is the same whichever chunks were made before and an interrupted run
    resumes where it stopped: existing chunks with this seed and config are kept (a chunk with another
    one is an error). ``workers`` processes render chunks in parallel. Returns the chunk paths in order;
    the last may hold more samples than needed (the first ``n_samples`` are the dataset).
    """
    folder = Path(folder)
    cabinets_per_chunk = math.ceil(chunk / config.samples_per_cabinet) * 2
    jobs, paths = [], []
    for k in range(math.ceil(n_samples / chunk)):
        path = folder / f"flow_s{seed}_{k:03d}.npz"
        n = min(chunk, n_samples - k * chunk)
        paths.append(path)
        if not _chunk_is_usable(path, n, config, seed):
            jobs.append((path, seed, n, config, k * cabinets_per_chunk, cabinets_per_chunk))
    t0 = time.perf_counter()
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            seconds = _generate_chunk(*job)
            log(f"  wrote {job[0]} ({job[2]} samples in {seconds:.0f} s)")
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # Spawned, not forked: each worker needs its own OpenGL context.
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [(job, pool.submit(_generate_chunk, *job)) for job in jobs]
            for job, future in futures:
                seconds = future.result()
                log(f"  wrote {job[0]} ({job[2]} samples in {seconds:.0f} s, {time.perf_counter() - t0:.0f} s so far)")
    return paths


def prefer_single_thread_rendering() -> None:
    """Ask Mesa's software rasteriser (llvmpipe, what EGL uses without a GPU) to draw in the calling thread.

    Small depth images render about 1.5x faster on a busy 2-core machine than with its worker threads.
    It only takes effect before the first OpenGL context of the process, so the entry points call it;
    an ``LP_NUM_THREADS`` set by the user wins.
    """
    os.environ.setdefault("LP_NUM_THREADS", "0")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Render flow-network training samples into .npz chunks.")
    parser.add_argument("--out", required=True, help="output folder (datasets are not committed)")
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--chunk", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    prefer_single_thread_rendering()
    t0 = time.perf_counter()
    generate_dataset_files(args.out, args.seed, args.samples, chunk=args.chunk, workers=args.workers)
    print(f"{args.samples} samples in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
