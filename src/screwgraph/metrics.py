"""Accuracy metrics of an articulation estimate against ground truth.

* :func:`tangent_similarity` -- the paper's metric (after Heppert et al.): the mean, over the
  configuration range, of the cosine between the true and the estimated velocity directions of the
  grasp point, ``v_est = v + omega x c`` at the true grasp position ``c``. 1 is perfect, 0 is
  perpendicular, -1 is backwards.
* :func:`axis_angle_error` -- angle between the axis lines (undirected), radians.
* :func:`axis_distance` -- distance between two revolute axes (skew lines), metres.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from screwgraph.screw import point_velocity


def _unit(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x)
    return x / n if n > 1e-12 else np.zeros_like(x)


def tangent_similarity(
    twist_est_world: np.ndarray,
    grasp_position: Callable[[float], np.ndarray],
    grasp_velocity: Callable[[float], np.ndarray],
    theta_max: float,
    theta_min: float = 0.0,
    n_samples: int = 100,
) -> float:
    """Mean cosine between true and estimated grasp-point velocity over ``[theta_min, theta_max]``.

    ``grasp_position(theta)`` and ``grasp_velocity(theta)`` describe the true motion. The integral
    is the trapezoidal rule on ``n_samples`` evenly spaced configurations. A zero estimated velocity
    (a rigid estimate, or a point on the estimated axis) scores 0.
    """
    thetas = np.linspace(theta_min, theta_max, n_samples)
    cos = np.empty(n_samples)
    for i, theta in enumerate(thetas):
        c = grasp_position(theta)
        cos[i] = _unit(grasp_velocity(theta)) @ _unit(point_velocity(twist_est_world, c))
    return float(np.trapezoid(cos, thetas) / (theta_max - theta_min))


def axis_angle_error(direction_a: np.ndarray, direction_b: np.ndarray) -> float:
    """Angle (rad, in [0, pi/2]) between two undirected axis directions."""
    c = abs(float(_unit(np.asarray(direction_a, float)) @ _unit(np.asarray(direction_b, float))))
    return float(np.arccos(min(1.0, c)))


def axis_distance(point_a, direction_a, point_b, direction_b) -> float:
    """Shortest distance between two axis lines (metres); parallel lines use their separation."""
    pa, pb = np.asarray(point_a, float), np.asarray(point_b, float)
    da, db = _unit(np.asarray(direction_a, float)), _unit(np.asarray(direction_b, float))
    n = np.cross(da, db)
    d = pb - pa
    if np.linalg.norm(n) < 1e-9:
        return float(np.linalg.norm(d - da * (d @ da)))
    return float(abs(d @ n) / np.linalg.norm(n))


def joint_type_accuracy(true_types, estimated_types) -> float:
    """Fraction of estimates whose joint type matches the truth."""
    true_types, estimated_types = list(true_types), list(estimated_types)
    if not true_types:
        raise ValueError("no estimates to score")
    return sum(str(t) == str(e) for t, e in zip(true_types, estimated_types)) / len(true_types)
