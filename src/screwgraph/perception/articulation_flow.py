"""Articulation flow, the representation the flow network predicts (FlowBot3D's, in the camera frame).

A point's flow is its velocity per unit joint rate, ``omega x (p - q)`` for a revolute joint and ``d`` for a
prismatic one, scaled so that the fastest point of the part has flow 1. The network's input points are
centred and scaled into the unit ball first (:func:`normalise_points`), so the flow needs no un-normalising.
Training data (:mod:`screwgraph.flow_training`) and inference share these definitions.
"""

from __future__ import annotations

import numpy as np

from screwgraph.errors import InputError

#: A point moves when its normalised ground-truth flow is at least this long; points on (or very near) a
#: hinge line have no meaningful flow direction and are left out of the direction metrics.
MOVING_FLOW_MIN = 0.1
#: Width of the ring of context pixels around the part's mask that the network sees (see
#: :func:`~screwgraph.perception.point_cloud.context_ring`), unless its checkpoint names another.
CONTEXT_RING_M = 0.05


def normalise_points(points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """``(points_norm, centre_cam, scale_m)`` with ``points_norm = (points_cam - centre_cam) / scale_m``.

    The centre is the mean point and the scale the largest distance from it, so the normalised cloud fits
    the unit ball; orientation is kept. Raises ``InputError`` for fewer than 2 points, non-finite values
    or a cloud with no extent.
    """
    points_cam = np.asarray(points_cam, dtype=float)
    if points_cam.ndim != 2 or points_cam.shape[1] != 3 or len(points_cam) < 2:
        raise InputError(f"points_cam must be an (N, 3) array with N >= 2, got shape {points_cam.shape}")
    if not np.all(np.isfinite(points_cam)):
        raise InputError("points_cam contains NaN or infinite values")
    centre = points_cam.mean(axis=0)
    scale = float(np.max(np.linalg.norm(points_cam - centre, axis=1)))
    if scale < 1e-6:
        raise InputError("points_cam has no extent (all points coincide)")
    return (points_cam - centre) / scale, centre, scale


def articulation_flow(points: np.ndarray, axis_direction: np.ndarray, axis_point: np.ndarray | None) -> np.ndarray:
    """Unnormalised flow ``omega x (p - q)`` (revolute, ``axis_point`` given) or ``d`` (prismatic) per point.

    All arguments in one frame; the result is the velocity of each point per unit joint rate.
    """
    points = np.asarray(points, dtype=float)
    axis_direction = np.asarray(axis_direction, dtype=float)
    if axis_point is None:
        return np.broadcast_to(axis_direction, points.shape).copy()
    return np.cross(axis_direction, points - np.asarray(axis_point, dtype=float))


def normalise_flow(flow: np.ndarray) -> tuple[np.ndarray, float]:
    """``(flow / max_norm, max_norm)``: FlowBot3D's normalisation, the largest flow on the part becomes 1."""
    flow = np.asarray(flow, dtype=float)
    max_norm = float(np.max(np.linalg.norm(flow, axis=1))) if len(flow) else 0.0
    if max_norm < 1e-9:
        raise InputError("the part does not move (all flow vectors are zero)")
    return flow / max_norm, max_norm
