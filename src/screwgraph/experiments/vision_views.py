"""Test views for the vision experiment: colour RGB-D frames of procedural cabinets never trained on.

One :class:`VisionView` is what the vision prior sees at run time when a user clicks a front's handle:
a full RGB-D frame (colour, depth with noise, the simulator's segmentation for the oracle mask and the
ground truth), the clicked pixel (the handle site's projection) and the front's true joint.

Cabinets come from :func:`~screwgraph.world.cabinet.random_cabinet` exactly as the flow network's
training data draws them (:func:`~screwgraph.flow_training.random_front_views.generate_samples`: cabinet ``i`` of
stream ``seed`` from ``numpy.random.default_rng([seed, i])``), so a stream the network was not trained
on (training used ``[train_seed, i]``, validation ``[train_seed + 10000, i]``; see
:mod:`~screwgraph.flow_training.train_flow`) gives cabinets it never saw. The camera, the other fronts'
states and the depth noise follow :class:`~screwgraph.flow_training.flow_dataset.FlowDatasetConfig` (camera
0.8-2 m away, up to 65 deg to the side, -10 to 60 deg elevation, noise 0-3 mm at 1 m growing with
distance squared), but at the default camera's 640 x 480 and in colour, which the geometric mask needs.
Only the target's joint state is drawn differently: closed with probability ``p_closed``, otherwise a
uniform fraction of ``(0.02, 1] x max_open_fraction`` of its range, as in training.

Views are balanced over the front kinds: cabinets are taken in turn and each front whose kind still
needs views gets one, until every kind has ``views_per_kind``. A view whose handle is hidden (the pixel
under the handle site belongs to another body) or whose front covers fewer than ``min_mask_px`` pixels
is drawn again (at most 5 times per front).

Frames: ``T_world_cam`` and all camera-frame vectors are in the OpenCV convention (x right, y down, z
forward); lengths in metres, joint states in rad (hinged fronts) or m (drawers, sliders).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from screwgraph.errors import InputError
from screwgraph.flow_training.flow_dataset import KIND_NAMES, FlowDatasetConfig
from screwgraph.robot_interface import RGBDFrame
from screwgraph.world.camera import add_depth_noise

#: Views of one front before it is given up (its handle hidden or the front out of sight every time).
MAX_ATTEMPTS = 5


@dataclass(frozen=True)
class ViewConfig:
    """How test views are drawn (see the module docstring)."""

    views_per_kind: int = 50
    """views of each of the six front kinds"""
    seed: int = 20_000
    """cabinet stream; the committed network was trained on stream 0 and validated on 10000"""
    p_closed: float = 0.5
    """probability that the target front is closed (the look-alike case)"""
    max_open_fraction: float = 0.6
    """an open target is at a uniform fraction of its range in (0.02, 1] times this (as in training)"""
    width_px: int = 640
    height_px: int = 480
    min_mask_px: int = 600
    """a view in which the target covers fewer pixels is drawn again (training: 150 at 320 x 240)"""
    max_cabinets: int = 2000
    """give up (InputError) when this many cabinets did not give enough views"""

    def __post_init__(self):
        if self.views_per_kind < 1:
            raise InputError(f"views per kind must be at least 1, got {self.views_per_kind}")
        if not 0.0 <= self.p_closed <= 1.0:
            raise InputError(f"p_closed must be in [0, 1], got {self.p_closed}")
        if not 0.0 < self.max_open_fraction <= 1.0:
            raise InputError(f"max_open_fraction must be in (0, 1], got {self.max_open_fraction}")

    def dataset_config(self) -> FlowDatasetConfig:
        return replace(FlowDatasetConfig(), width_px=self.width_px, height_px=self.height_px,
                       min_mask_px=self.min_mask_px, p_closed=self.p_closed,
                       max_open_fraction=self.max_open_fraction)


@dataclass(frozen=True)
class VisionView:
    """One test view: a frame, the click on the target front's handle and the target's true joint."""

    frame: RGBDFrame
    click_uv: tuple[float, float]  # sub-pixel (column, row) of the handle site
    cabinet_index: int
    front_name: str
    kind: str  # one of KIND_NAMES
    slide_to: str | None  # "left" / "right" for a slider, else None
    joint_state: float  # rad (hinged) or m (sliding); 0 closed
    open_limit: float  # rad or m
    body_id: int  # the target's segmentation id
    axis_direction_world: np.ndarray  # (3,) unit, +theta opens
    axis_point_world: np.ndarray | None  # (3,) on a revolute axis; None for prismatic joints

    @property
    def revolute(self) -> bool:
        return self.axis_point_world is not None

    @property
    def oracle_mask(self) -> np.ndarray:
        return self.frame.segmentation == self.body_id


def generate_views(config: ViewConfig, progress=None):
    """Yield :class:`VisionView` s, ``views_per_kind`` of each front kind (see the module docstring).

    ``progress(done, total)`` is called after every cabinet.
    """
    from screwgraph.world.cabinet import random_cabinet

    needed = {kind: config.views_per_kind for kind in KIND_NAMES}
    total = sum(needed.values())
    cabinet_index = 0
    while any(needed.values()):
        if cabinet_index >= config.max_cabinets:
            raise InputError(f"{config.max_cabinets} cabinets gave only {total - sum(needed.values())} of "
                             f"{total} views; check the view settings")
        rng = np.random.default_rng([config.seed, cabinet_index])
        # The same draws as random_front_views.generate_samples, so the cabinets follow the training distribution.
        cabinet = random_cabinet(rng, yaw_deg=float(rng.uniform(-180.0, 180.0)),
                                 position_world_m=(float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), 0.0))
        wanted = [f for f in cabinet.fronts if needed[f.kind] > 0]
        if wanted:
            with _ColourRenderer(cabinet, config) as renderer:
                for front in wanted:
                    if needed[front.kind] == 0:
                        continue
                    for _ in range(MAX_ATTEMPTS):
                        view = renderer.view(rng, front, cabinet_index)
                        if view is not None:
                            needed[front.kind] -= 1
                            yield view
                            break
        cabinet_index += 1
        if progress is not None:
            progress(total - sum(needed.values()), total)


class _ColourRenderer:
    """A :class:`~screwgraph.flow_training.random_front_views.FrontViewRenderer` with a colour camera."""

    def __init__(self, cabinet, config: ViewConfig):
        from screwgraph.flow_training.random_front_views import FrontViewRenderer
        from screwgraph.world.camera import CAMERA_NAME, SimCamera

        self.config = config
        self._dataset_config = config.dataset_config()
        self._base = FrontViewRenderer(cabinet, self._dataset_config)
        self._camera = SimCamera(self._base.model, self._base.data, CAMERA_NAME, config.width_px, config.height_px)
        self.cabinet = cabinet

    def __enter__(self) -> "_ColourRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self._camera.close()
        self._base.close()

    def view(self, rng: np.random.Generator, target, cabinet_index: int) -> VisionView | None:
        import mujoco

        from screwgraph.perception.point_cloud import pixel_of, project_points_world
        from screwgraph.world.front_truth import front_joint_truth

        base, cfg, dcfg = self._base, self.config, self._dataset_config
        model, data = base.model, base.data
        data.qpos[:] = 0.0
        state = 0.0
        for front in self.cabinet.fronts:
            limit = front.resolved_open_limit(self.cabinet.depth_m)
            if front is target:
                state = 0.0 if rng.random() < cfg.p_closed else \
                    float(rng.uniform(0.02, 1.0) * cfg.max_open_fraction * limit)
                q = state
            else:
                q = rng.uniform(0.0, 0.6) * limit if rng.random() < dcfg.p_other_open else 0.0
            data.qpos[base.joint_qpos_adr(front.name)] = q
        mujoco.mj_forward(model, data)
        base.place_camera(rng, target.name)
        frame = self._camera.capture()
        noise = float(rng.uniform(*dcfg.depth_noise_at_1m_m))
        noisy = frame.depth_m.astype(np.float32)
        add_depth_noise(noisy, noise, rng, out=noisy)
        frame = RGBDFrame(frame.rgb, noisy, frame.K, frame.T_world_cam, frame.segmentation)
        body_id = int(model.body(target.name).id)
        uv, _ = project_points_world(frame, data.site(f"{target.name}_handle").xpos[None])
        pixel = pixel_of(frame, uv[0, 0], uv[0, 1])
        if pixel is None or frame.segmentation[pixel[1], pixel[0]] != body_id or \
                not frame.depth_m[pixel[1], pixel[0]] > 0:
            return None  # the handle is out of the image or hidden behind something else
        if int(((frame.segmentation == body_id) & (frame.depth_m > 0)).sum()) < cfg.min_mask_px:
            return None
        truth = front_joint_truth(model, data, target.name)
        return VisionView(frame=frame, click_uv=(float(uv[0, 0]), float(uv[0, 1])), cabinet_index=cabinet_index,
                          front_name=target.name, kind=target.kind,
                          slide_to=target.slide_to if target.kind == "slider" else None,
                          joint_state=state, open_limit=float(target.resolved_open_limit(self.cabinet.depth_m)),
                          body_id=body_id, axis_direction_world=np.asarray(truth.axis_direction_world, float),
                          axis_point_world=None if truth.axis_point_world is None
                          else np.asarray(truth.axis_point_world, float))


def joint_visible(view: VisionView, visible_deg: float, visible_m: float) -> bool:
    """Whether the front is open at least ``visible_deg`` (hinged) or ``visible_m`` (sliding)."""
    return view.joint_state >= (math.radians(visible_deg) if view.revolute else visible_m)
