"""Scores of the vision prior against the true joint: flow errors, axis errors, accuracies and their intervals.

Flow (FlowBot3D's metrics, as :func:`~screwgraph.flow_training.train_flow.flow_metrics` computes them): on
the *moving* points, those whose true normalised flow is at least
:data:`~screwgraph.perception.articulation_flow.MOVING_FLOW_MIN` long, the cosine similarity between predicted
and true flow (averaged per view, then over views) and the root mean squared flow-vector error (pooled
over all moving points of all views; flow is normalised so that the fastest point of the part has
length 1).

The prior against the truth (world frame; ``+theta`` of the truth opens the front, and the prior is
oriented so that ``+theta`` moves the grasp point along the predicted flow):

* ``type_right``: revolute vs prismatic;
* ``axis_error_deg``: the angle between the axis lines (undirected, 0-90 deg): the hinge axis for a
  revolute joint, the direction of travel for a prismatic one; only where the type is right;
* ``axis_offset_m``: for a revolute joint, how far the predicted hinge is from the true one where it
  matters, next to the grasp point: the distance between the two axes' points nearest the grasp point;
* ``joint_right``: the motion is right, i.e. the type is right, the axis within ``max_axis_error_deg``,
  the prior moves the grasp point the way the front opens (positive dot product of the predicted and
  true velocity at the grasp point) and, for a revolute joint, the predicted hinge is on the same side
  of the grasp point as the true one. A left-hinged door taken for a right-hinged one, or a sliding door
  taken for the door it looks like, fails it.

Intervals: :func:`wilson_interval` for a proportion; :func:`balanced_accuracy` for the mean of two
class accuracies (is the prior better than chance at telling two look-alike kinds apart?).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from screwgraph.errors import InputError
from screwgraph.metrics import axis_angle_error
from screwgraph.perception.articulation_flow import MOVING_FLOW_MIN

#: ``joint_right`` needs the axis within this angle (deg).
MAX_AXIS_ERROR_DEG = 20.0
#: Two-sided 95 % normal quantile.
Z_95 = 1.959963984540054


@dataclass(frozen=True)
class FlowScore:
    """Flow errors of one view on its moving points (see the module docstring)."""

    cosine_mean: float  # mean cosine similarity over the moving points; NaN without moving points
    squared_error_sum: float  # sum over the moving points of |predicted - true|^2
    n_moving: int


def flow_score(predicted: np.ndarray, target: np.ndarray) -> FlowScore:
    """:class:`FlowScore` of ``(N, 3)`` predicted flow against the ``(N, 3)`` normalised true flow."""
    predicted, target = np.asarray(predicted, dtype=float), np.asarray(target, dtype=float)
    if predicted.shape != target.shape or predicted.ndim != 2 or predicted.shape[1] != 3:
        raise InputError(f"predicted and target flow must both be (N, 3); got {predicted.shape} and {target.shape}")
    moving = np.linalg.norm(target, axis=1) >= MOVING_FLOW_MIN
    if not moving.any():
        return FlowScore(math.nan, 0.0, 0)
    p, t = predicted[moving], target[moving]
    cos = np.sum(p * t, axis=1) / (np.linalg.norm(p, axis=1) * np.linalg.norm(t, axis=1) + 1e-9)
    return FlowScore(float(cos.mean()), float(np.sum((p - t) ** 2)), int(moving.sum()))


def pooled_rmse(scores) -> float:
    """Root mean squared flow error over every moving point of ``scores`` (NaN without any)."""
    total, n = sum(s.squared_error_sum for s in scores), sum(s.n_moving for s in scores)
    return math.sqrt(total / n) if n else math.nan


def nearest_point_on_axis(axis_point: np.ndarray, axis_direction: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The point of the line through ``axis_point`` along ``axis_direction`` nearest to ``point``."""
    s = np.asarray(axis_direction, dtype=float)
    s = s / np.linalg.norm(s)
    q = np.asarray(axis_point, dtype=float)
    return q + float((np.asarray(point, dtype=float) - q) @ s) * s


def twist_velocity(twist: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Velocity ``omega x p + v`` of ``point`` under ``twist = [omega, v]`` (one frame)."""
    twist = np.asarray(twist, dtype=float)
    return np.cross(twist[:3], np.asarray(point, dtype=float)) + twist[3:]


def true_twist(axis_direction: np.ndarray, axis_point: np.ndarray | None) -> np.ndarray:
    """``[s, q x s]`` (revolute, ``v = -s x q``) or ``[0, d]`` (prismatic) of a unit axis."""
    s = np.asarray(axis_direction, dtype=float)
    s = s / np.linalg.norm(s)
    if axis_point is None:
        return np.concatenate([np.zeros(3), s])
    return np.concatenate([s, -np.cross(s, np.asarray(axis_point, dtype=float))])


@dataclass(frozen=True)
class PriorScore:
    """How one prior compares with the true joint (see the module docstring); lengths in metres."""

    type_right: bool
    joint_right: bool
    axis_error_deg: float  # NaN where the type is wrong
    axis_offset_m: float  # NaN unless both are revolute
    hinge_side_right: bool | None  # None unless both are revolute
    opens_right_way: bool


def score_prior(twist_world: np.ndarray, revolute: bool, axis_direction_world: np.ndarray,
                axis_point_world: np.ndarray | None, grasp_world: np.ndarray,
                max_axis_error_deg: float = MAX_AXIS_ERROR_DEG) -> PriorScore:
    """Score a prior twist (world frame, ``[omega, v]``, any scale) against the true joint.

    ``revolute`` is the prior's joint type; the truth is revolute when ``axis_point_world`` is given.
    """
    twist = np.asarray(twist_world, dtype=float)
    grasp = np.asarray(grasp_world, dtype=float)
    true_revolute = axis_point_world is not None
    truth = true_twist(axis_direction_world, axis_point_world)
    opens = bool(twist_velocity(twist, grasp) @ twist_velocity(truth, grasp) > 0.0)
    if bool(revolute) != true_revolute:
        return PriorScore(False, False, math.nan, math.nan, None, opens)
    direction = twist[:3] if revolute else twist[3:]
    error_deg = math.degrees(axis_angle_error(direction, axis_direction_world))
    side, offset = None, math.nan
    if revolute:
        omega = twist[:3]
        q_pred = np.cross(omega, twist[3:]) / float(omega @ omega)
        foot_pred = nearest_point_on_axis(q_pred, omega, grasp)
        foot_true = nearest_point_on_axis(axis_point_world, axis_direction_world, grasp)
        offset = float(np.linalg.norm(foot_pred - foot_true))
        side = bool((foot_pred - grasp) @ (foot_true - grasp) > 0.0)
    right = error_deg <= max_axis_error_deg and opens and (side is None or side)
    return PriorScore(True, bool(right), error_deg, offset, side, opens)


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``successes / n`` (95 % by default).

    ``(nan, nan)`` for ``n = 0``.
    """
    if n < 0 or not 0 <= successes <= n:
        raise InputError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def balanced_accuracy(successes_a: int, n_a: int, successes_b: int, n_b: int,
                      z: float = Z_95) -> tuple[float, float, float]:
    """``(accuracy, low, high)``: the mean of two classes' accuracies, with an approximate 95 % interval.

    The mean of the two proportions does not depend on how many views of each class there are, so it is
    0.5 for a rule that cannot tell the classes apart (always the same answer, or a coin flip). The
    interval is the normal one with each proportion shrunk as Agresti and Caffo do for a difference,
    ``(k + 1) / (n + 2)``, which keeps its width sensible at 0 or 100 %; clipped to [0, 1].
    ``(nan, nan, nan)`` when a class has no views.
    """
    for k, n in ((successes_a, n_a), (successes_b, n_b)):
        if n < 0 or not 0 <= k <= n:
            raise InputError(f"need 0 <= successes <= n, got {k} of {n}")
    if n_a == 0 or n_b == 0:
        return math.nan, math.nan, math.nan
    accuracy = 0.5 * (successes_a / n_a + successes_b / n_b)
    pa, pb = (successes_a + 1) / (n_a + 2), (successes_b + 1) / (n_b + 2)
    half = z * 0.5 * math.sqrt(pa * (1 - pa) / (n_a + 2) + pb * (1 - pb) / (n_b + 2))
    centre = 0.5 * (pa + pb)
    return accuracy, max(0.0, centre - half), min(1.0, centre + half)
