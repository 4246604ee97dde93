"""A simulated RealSense-like RGB-D camera: :class:`SimCamera` implements ``CameraInterface`` offscreen.

Intrinsics: MuJoCo renders a pinhole with square pixels whose vertical field of view is the camera's
``fovy``, so ``fy = fx = (height / 2) / tan(fovy / 2)``; the principal point is the image centre,
``cx = (width - 1) / 2``, ``cy = (height - 1) / 2`` (OpenCV puts pixel centres on integers). With
``fovy = 42.5 deg`` (:data:`D435_FOVY_DEG`) a 640x480 image has fx = fy = 617 px and
a 1280x720 one fx = fy = 925 px, close to a D435 colour camera (about 615 and 920 px).

Frames: MuJoCo cameras look along their -z axis with y up; ``RGBDFrame.T_world_cam`` is in the OpenCV
convention (x right, y down, z forward), ``R_world_cv = R_world_mujoco @ diag(1, -1, -1)``.

Depth: MuJoCo's renderer turns the (reversed, hyperbolic) z-buffer into metric distance along the optical
axis using the near and far clip planes (``znear``/``zfar`` times the model extent); that distance is the
OpenCV ``z``. Pixels at the far plane (nothing there) get depth 0. Optional noise grows with distance
squared, as a stereo camera's does: ``sigma(z) = depth_noise_std_at_1m_m * z**2``.

Segmentation: the id of the MuJoCo body that owns the geom seen at each pixel, so every cabinet front
(panel, handle and drawer box) has its own id, ``model.body(front_name).id`` (see :func:`segment_ids`);
the floor and anything else on the world body, and empty pixels, are -1.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from screwgraph.errors import InputError
from screwgraph.robot_interface import RGBDFrame

CAMERA_NAME = "scene_camera"
#: Vertical field of view of a RealSense D435 colour camera: its 1280x720 and 640x480 modes both have
#: fy of about 920 and 615 pixels, i.e. 2 atan(360 / 920) = 2 atan(240 / 615) = 42.5 deg (the horizontal
#: field of view is 69 deg at 16:9 and 55 deg at 4:3).
D435_FOVY_DEG = 42.5
_R_MUJOCO_CV = np.diag([1.0, -1.0, -1.0])  # OpenCV camera axes expressed in MuJoCo camera axes


def add_depth_noise(depth_m: np.ndarray, std_at_1m_m: float, rng: np.random.Generator,
                    out: np.ndarray | None = None) -> np.ndarray:
    """``depth + std_at_1m_m z^2 N(0, 1)`` on the pixels with depth (> 0), at least 0.1 mm: the noise of a
    stereo depth camera, growing with the distance squared. Written into ``out`` (a copy of ``depth_m``
    by default) and returned."""
    depth = np.array(depth_m, copy=True) if out is None else out
    if std_at_1m_m > 0:
        hit = depth > 0
        sigma = std_at_1m_m * depth[hit] ** 2
        depth[hit] = np.maximum(depth[hit] + rng.normal(0.0, 1.0, hit.sum()) * sigma, 1e-4)
    return depth


def intrinsics_from_fovy(fovy_deg: float, width_px: int, height_px: int) -> np.ndarray:
    """The 3x3 pinhole matrix K of a MuJoCo camera (square pixels, centred principal point)."""
    f = (height_px / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array([[f, 0.0, (width_px - 1) / 2.0], [0.0, f, (height_px - 1) / 2.0], [0.0, 0.0, 1.0]])


def segment_ids(model: mujoco.MjModel, body_names) -> dict[str, int]:
    """Segmentation id of each named body (e.g. every front of a scene), as :class:`SimCamera` writes it."""
    ids = {}
    for name in body_names:
        body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if body_id < 0:
            raise InputError(f"unknown body {name!r} for segmentation")
        ids[name] = body_id
    return ids


class SimCamera:
    """A fixed camera of a MuJoCo model, rendered offscreen (set ``MUJOCO_GL=egl`` on a headless machine).

    Renders ``data`` as it is: call ``mj_forward`` after setting ``qpos`` by hand so that the body poses
    are up to date. Call :meth:`close` (or use it as a context manager) to free the GL context.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, camera_name: str = CAMERA_NAME,
                 width_px: int = 640, height_px: int = 480, depth_noise_std_at_1m_m: float = 0.0,
                 rng: np.random.Generator | None = None, shadows: bool = True):
        self._camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if self._camera_id < 0:
            raise InputError(f"the model has no camera {camera_name!r}")
        if width_px > model.vis.global_.offwidth or height_px > model.vis.global_.offheight:
            raise InputError(f"{width_px}x{height_px} is larger than the model's offscreen buffer "
                             f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}; set the camera's "
                             "width_px/height_px in the scene description")
        if depth_noise_std_at_1m_m > 0 and rng is None:
            raise InputError("depth noise needs a numpy.random.Generator (rng)")
        self._model, self._data = model, data
        self._noise_at_1m_m, self._rng = depth_noise_std_at_1m_m, rng
        self.K = intrinsics_from_fovy(float(model.cam_fovy[self._camera_id]), width_px, height_px)
        self._renderer = mujoco.Renderer(model, height_px, width_px)
        # Shadows cost most of a CPU render (a 4096^2 shadow map per light): 0.28 s against 0.07 s for a
        # 320x240 colour frame, measured under load. Off is for previews (videos), not for perception.
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0  # handle sites are markers for code, not something a camera sees

    @classmethod
    def for_scene(cls, model: mujoco.MjModel, data: mujoco.MjData, placement, **kwargs) -> "SimCamera":
        """The scene camera at the resolution of ``placement`` (a scene's ``CameraPlacement``)."""
        return cls(model, data, CAMERA_NAME, placement.width_px, placement.height_px, **kwargs)

    def T_world_cam(self) -> np.ndarray:
        """Camera pose, OpenCV convention (x right, y down, z forward)."""
        T = np.eye(4)
        T[:3, :3] = self._data.cam_xmat[self._camera_id].reshape(3, 3) @ _R_MUJOCO_CV
        T[:3, 3] = self._data.cam_xpos[self._camera_id]
        return T

    def _render(self) -> np.ndarray:
        self._renderer.update_scene(self._data, camera=self._camera_id, scene_option=self._option)
        return self._renderer.render()

    def capture(self) -> RGBDFrame:
        """Render colour, metric depth and body segmentation of the current state."""
        self._renderer.disable_depth_rendering()
        self._renderer.disable_segmentation_rendering()
        rgb = self._render().copy()
        self._renderer.enable_depth_rendering()
        depth = self._render().astype(np.float32)
        self._renderer.enable_segmentation_rendering()
        seg = self._render()
        self._renderer.disable_segmentation_rendering()
        return RGBDFrame(rgb=rgb, depth_m=self._finish_depth(depth), K=self.K.copy(),
                         T_world_cam=self.T_world_cam(), segmentation=self._body_ids(seg))

    def capture_rgb(self) -> np.ndarray:
        """Render colour only, (h, w, 3) uint8: a third of :meth:`capture`'s cost (for videos)."""
        self._renderer.disable_depth_rendering()
        self._renderer.disable_segmentation_rendering()
        return self._render().copy()

    def _finish_depth(self, depth: np.ndarray) -> np.ndarray:
        far_m = self._model.vis.map.zfar * self._model.stat.extent
        depth[depth >= 0.999 * far_m] = 0.0
        return add_depth_noise(depth, self._noise_at_1m_m, self._rng, out=depth)

    def _body_ids(self, seg: np.ndarray) -> np.ndarray:
        objid, objtype = seg[..., 0], seg[..., 1]
        is_geom = (objtype == int(mujoco.mjtObj.mjOBJ_GEOM)) & (objid >= 0)
        body = np.full(objid.shape, -1, dtype=np.int32)
        body[is_geom] = self._model.geom_bodyid[objid[is_geom]]
        body[body == 0] = -1  # the world body: floor and static scenery
        return body

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> "SimCamera":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
