"""What the flow network learns from: one :class:`FlowSample` (a front's points and their flow) and the
:class:`FlowDatasetConfig` that says how samples are drawn.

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

Network input is normalised by :func:`~screwgraph.perception.articulation_flow.normalise_points`: centred on
the mean and divided by the largest distance from it. The camera frame's orientation is kept, because the
flow is predicted in that frame (the paper's change to FlowBot3D, which predicted it in a world frame).

How samples are rendered: :mod:`~screwgraph.flow_training.random_front_views` (the scenes and cameras) and
:mod:`~screwgraph.flow_training.training_masks` (the masks); how they are stored:
:mod:`~screwgraph.flow_training.dataset_files`. This module needs only numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from screwgraph.errors import InputError
from screwgraph.perception.articulation_flow import CONTEXT_RING_M

#: Front kinds in a fixed order; a sample's ``kind`` is an index into it (same as the world's FRONT_KINDS).
KIND_NAMES = ("left", "right", "top", "bottom", "drawer", "slider")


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
