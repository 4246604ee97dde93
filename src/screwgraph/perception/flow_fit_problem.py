"""What every affordance fit method works on: a part's points and flow, checked, centred and scaled.

The points are centred on their centroid (the fits' twists are about it, and the covariance moves them back
to the camera frame), the flow is divided by its longest vector (its overall scale is not known, only the
ratios between points are), and every point gets a prior weight: points standing off the part's plane, such
as the handle, start down-weighted (``off_plane_m``, ``off_plane_weight``).
Bad input (shapes, non-finite values) raises ``InputError``; input that cannot give a prior (too few points,
no flow) raises :class:`~screwgraph.perception.PerceptionError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from screwgraph.errors import InputError
from screwgraph.perception import PerceptionError
from screwgraph.perception.point_cloud import fit_plane


@dataclass(frozen=True)
class FlowFitProblem:
    """Centred points (``p - centroid``), flow scaled to a longest vector of 1, and prior weights."""

    points: np.ndarray
    flow: np.ndarray
    weights: np.ndarray
    centroid: np.ndarray
    grasp: np.ndarray  # the grasp point, centred


def flow_fit_problem(points_cam, flow_cam, grasp_point_cam, cfg) -> FlowFitProblem:
    """The problem of ``(N, 3)`` points, their flow and the grasp point (camera frame); ``cfg`` is an
    :class:`~screwgraph.perception.affordance_prior.AffordanceFitConfig` (its ``off_plane_*`` fields)."""
    p = np.asarray(points_cam, dtype=float)
    f = np.asarray(flow_cam, dtype=float)
    g = np.asarray(grasp_point_cam, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or f.shape != p.shape or g.shape != (3,):
        raise InputError(f"points_cam and flow_cam must both be (N, 3) and grasp_point_cam (3,); got "
                         f"{p.shape}, {f.shape} and {g.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(f)) and np.all(np.isfinite(g))):
        raise InputError("points, flow and grasp point must be finite")
    if len(p) < 10:
        raise PerceptionError(f"an affordance fit needs at least 10 points with flow, got {len(p)}")
    longest = float(np.linalg.norm(f, axis=1).max())
    if longest <= 0.0:
        raise PerceptionError("the flow is zero at every point: no motion to fit a joint to")
    centroid = p.mean(0)
    plane = fit_plane(p, inlier_m=cfg.off_plane_m / 2)
    weights = np.where(np.abs(plane.signed_distance(p)) > cfg.off_plane_m, cfg.off_plane_weight, 1.0)
    return FlowFitProblem(p - centroid, f / longest, weights, centroid, g - centroid)


def part_size(problem: FlowFitProblem) -> float:
    """The part's diameter: twice the largest distance of a point from the centroid."""
    return 2.0 * float(np.max(np.linalg.norm(problem.points, axis=1)))
