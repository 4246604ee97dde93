"""The ``two_plane`` affordance fit, the paper's method: the hinge where the part's plane and its moved plane meet.

A plane is fitted to the points and another to the points moved along their flow by ``two_plane_step_m``.
Planes that are near-parallel (within three standard errors of the second plane's tilt, or meeting more than
``max_axis_distance_sizes`` part sizes away) mean a prismatic joint along the mean flow; otherwise the planes'
intersection is the hinge. Only how the flow tilts the plane matters, so flow within the plane (a network's
hedge towards a sliding door) does not move the hinge; but the line lies in the plane of the points, so a
hinge behind the panel's face comes out a panel thickness off. ``cfg`` is an
:class:`~screwgraph.perception.affordance_prior.AffordanceFitConfig`.
"""

from __future__ import annotations

import numpy as np

from screwgraph.perception.flow_fit_problem import FlowFitProblem, part_size
from screwgraph.perception.point_cloud import fit_plane
from screwgraph.screw import JointType


def two_plane_fit(problem: FlowFitProblem, cfg) -> tuple[JointType, np.ndarray, np.ndarray]:
    """The joint type, its (centred-frame) twist and the per-point weights of the two-plane method."""
    step = cfg.two_plane_step_m
    before = fit_plane(problem.points, problem.weights, inlier_m=cfg.off_plane_m / 2)
    # The moved points keep the weights of their originals: the flow's noise is not the plane's outliers.
    moved = problem.points + step * problem.flow
    after = fit_plane(moved, before.weights)
    n1, n2 = before.normal, after.normal * np.sign(after.normal @ before.normal)
    axis = np.cross(n1, n2)
    w = before.weights * problem.weights
    # A hinge at distance d turns the plane by about step / d.
    parallel = step / (cfg.max_axis_distance_sizes * part_size(problem))
    if np.linalg.norm(axis) < max(parallel, 3.0 * _tilt_std(moved, after, w)):
        v = (w[:, None] * problem.flow).sum(0) / w.sum()
        return JointType.PRISMATIC, np.concatenate([np.zeros(3), v]), w
    s = axis / np.linalg.norm(axis)
    N, offsets = np.stack([n1, n2]), np.array([before.offset, after.offset * np.sign(after.normal @ n2)])
    q = problem.grasp - N.T @ np.linalg.solve(N @ N.T, N @ problem.grasp - offsets)  # nearest the grasp
    unit = np.cross(s, problem.points - q)  # flow of a unit-rate rotation about the axis
    rate = float(np.sum(w * np.sum(unit * problem.flow, 1)) / np.sum(w * np.sum(unit**2, 1)))
    return JointType.REVOLUTE, rate * np.concatenate([s, -np.cross(s, q)]), w


def _tilt_std(points: np.ndarray, plane, weights: np.ndarray) -> float:
    """Standard error (rad) of a fitted plane's normal: residual std / (spread x sqrt(points)).

    The moved points scatter about their plane with the flow's noise, which tilts the second plane by
    about this much even when the two planes are parallel (a drawer or a sliding door).
    """
    w = weights / weights.sum()
    residual = plane.signed_distance(points)
    centred = points - (w[:, None] * points).sum(0)
    spread = float(np.sqrt(np.sum(w * np.sum(centred**2, 1))))
    return float(np.sqrt(np.sum(w * residual**2) * np.sum(w**2))) / spread
