"""The mask of the part a user clicked in an RGB-D frame (the paper uses Segment Anything for this step).

Usage::

    part = segment_click(frame, u, v)                      # geometric region growing (default)
    part = segment_click(frame, u, v, backend="oracle")    # the simulator's segmentation, for ablations
    part = segment_click(frame, u, v, backend="sam", sam_checkpoint="sam_vit_b_01ec64.pth")

Backends (:data:`BACKENDS`):

* ``geometric``: the clicked part is taken to be planar, as a door, flap or drawer front is. The plane
  under the click is found, and the panel is the connected region of that plane at the foot of the
  click, bounded by depth steps and by the dark colour grooves of the gaps between fronts, with holes
  filled and the handle added; see :mod:`~screwgraph.perception.plane_region`. Where the colour
  grooves leave an empty mask (a wood-grain texture is all dark lines), the depth steps alone bound it. The region growing runs
  on a crop around the click that grows until the mask keeps clear of its sides, which gives the whole
  image's mask at a fraction of the cost; see :mod:`~screwgraph.perception.segmentation_crop`.
* ``oracle``: the pixels with the clicked pixel's id in ``frame.segmentation`` (a simulator's body ids).
* ``sam``: Segment Anything with a local checkpoint; needs the ``segment_anything`` package, never
  downloads anything; see :mod:`~screwgraph.perception.sam_backend`.

Every failure raises :class:`~screwgraph.perception.PerceptionError` (or ``InputError`` for a backend that
is not available) with a one-line message, so that the caller can run without a vision prior.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from screwgraph.errors import InputError
from screwgraph.perception import PerceptionError
from screwgraph.perception.point_cloud import Plane, pixel_of, rays_cam_from_pixels
from screwgraph.perception.sam_backend import sam_mask
from screwgraph.perception.segmentation_crop import geometric_mask
from screwgraph.robot_interface import RGBDFrame

BACKENDS = ("geometric", "oracle", "sam")


@dataclass(frozen=True)
class GeometricSegmentationConfig:
    """Tuning of the ``geometric`` backend; the defaults suit a D435-like camera 1-2 m from a cabinet."""

    seed_radius_m: float = 0.08  #: radius of the window around the click in which the seed plane is found
    seed_min_support: float = 0.3  #: a seed plane needs this fraction of the best plane's support
    plane_tolerance_m: float = 0.0005  #: smallest distance from the plane that still counts as on it
    noise_factor: float = 3.0  #: the tolerance is at least this many robust residual stds of the seed fit
    normal_tolerance_deg: float = 25.0  #: largest angle between a pixel's normal and the plane's
    groove_contrast: float = 0.03  #: a pixel this much darker than its 5x5 grey closing is a gap line
    use_colour_grooves: bool = True  #: also stop at dark gap lines (needed when the depth is noisy)
    speck_px: int = 12  #: smaller patches of off-plane pixels are depth noise, not edges, and are ignored
    leak_cut_px: int = 1  #: channels up to twice this wide (a gap line's missed pixels) are cut
    protrusion_max_m: float = 0.12  #: handles stand off the panel towards the camera by at most this
    horizontal_tolerance_deg: float = 20.0  #: a plane this close to horizontal and low is the floor, refused
    floor_height_m: float = 0.15  #: ... low: the click is less than this above the world's z = 0
    min_pixels: int = 50  #: fewer masked pixels with depth than this is an empty mask


@dataclass(frozen=True)
class PartMask:
    """The mask of a clicked part, with the click and its 3D point (the grasp point) in the camera frame."""

    mask: np.ndarray  # (h, w) bool
    click_px: tuple[int, int]  # (u, v)
    grasp_point_cam: np.ndarray  # (3,) back-projection of the clicked pixel
    backend: str
    plane: Plane | None = None  # the panel plane (camera frame, normal towards the camera), geometric only


def segment_click(frame: RGBDFrame, u: float, v: float, backend: str = "geometric",
                  config: GeometricSegmentationConfig | None = None, sam_checkpoint: str | None = None,
                  sam_model_type: str | None = None) -> PartMask:
    """The mask of the part under the clicked pixel ``(u, v)`` (column, row); see the module docstring."""
    if backend not in BACKENDS:
        raise InputError(f"unknown segmentation backend {backend!r}; use one of {', '.join(BACKENDS)}")
    config = config or GeometricSegmentationConfig()
    ui, vi = _check_click(frame, u, v)
    where = f"the click (u, v) = ({ui}, {vi})"
    grasp_cam = rays_cam_from_pixels(frame.K, np.array([[ui, vi]]))[0] * float(frame.depth_m[vi, ui])
    plane = None
    if backend == "geometric":
        try:
            mask, plane = geometric_mask(frame, ui, vi, config, where)
            empty = int((mask & (frame.depth_m > 0)).sum()) < config.min_pixels
        except PerceptionError:
            if not config.use_colour_grooves:
                raise
            empty = True
        if empty and config.use_colour_grooves:
            # A textured panel (wood grain) is all dark lines: then the depth steps alone bound it.
            mask, plane = geometric_mask(frame, ui, vi, replace(config, use_colour_grooves=False), where)
    elif backend == "oracle":
        mask = _oracle_mask(frame, ui, vi, where)
    else:
        mask = sam_mask(frame, ui, vi, sam_checkpoint, sam_model_type)
    n_pixels = int((mask & (frame.depth_m > 0)).sum())
    if n_pixels < config.min_pixels:
        raise PerceptionError(f"the mask of {where} is empty: {n_pixels} pixels with depth, fewer than "
                              f"{config.min_pixels}; click on the middle of a door or drawer front")
    return PartMask(mask, (ui, vi), grasp_cam, backend, plane)


def _check_click(frame: RGBDFrame, u: float, v: float) -> tuple[int, int]:
    pixel = pixel_of(frame, u, v)
    h, w = frame.depth_m.shape
    if pixel is None:
        raise PerceptionError(f"the click (u, v) = ({u}, {v}) is outside the {w}x{h} image")
    if not frame.depth_m[pixel[1], pixel[0]] > 0:
        raise PerceptionError(f"no valid depth at the click (u, v) = {pixel}: the camera measured nothing "
                              "there; click on the part itself")
    return pixel


def _oracle_mask(frame: RGBDFrame, ui: int, vi: int, where: str) -> np.ndarray:
    if frame.segmentation is None:
        raise PerceptionError("the frame has no segmentation image (only a simulator provides one); "
                              "use backend='geometric'")
    part_id = int(frame.segmentation[vi, ui])
    if part_id < 0:
        raise PerceptionError(f"{where} is on the background (segmentation id -1), not on a part")
    return frame.segmentation == part_id
