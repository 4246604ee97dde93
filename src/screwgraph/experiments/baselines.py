"""The Sturm-style baseline that the estimator is compared against in the hand-guiding experiment.

In the style of Sturm, Stachniss and Burgard ("A probabilistic framework for learning kinematic models of
articulated objects", JAIR 41, 2011): fit a line (prismatic) and a circle in a plane (revolute) to the grasp
*positions* (:mod:`~screwgraph.estimation.geometric_fits`), and choose between them with the Bayesian
information criterion. The other baseline, the two-pose shortcut, is
:func:`~screwgraph.estimation.two_pose_shortcut.two_pose_estimate`.
"""

from __future__ import annotations

import numpy as np

from screwgraph.errors import InputError
from screwgraph.estimation.geometric_fits import (
    CircleFit,
    LineFit,
    fit_circle,
    fit_line,
    validated_positions,
)
from screwgraph.estimation.two_pose_shortcut import (
    ClosedFormEstimate,
    prismatic_estimate_along,
    revolute_estimate_about_line,
)
from screwgraph.screw import JointType
from screwgraph.trajectory import Trajectory

#: Parameter counts used by the BIC: a 3-D line has 4 (2 for the direction, 2 for the point on
#: the plane through the origin perpendicular to it); a 3-D circle has 6 (centre 3, normal 2,
#: radius 1). The per-point positions along the model are latent and not counted, as in Sturm et al.
LINE_PARAMETERS = 4
CIRCLE_PARAMETERS = 6


def gaussian_log_likelihood(residuals, sigma_position_m: float) -> float:
    """``log L = -|r|^2 / (2 sigma^2) - (n / 2) log(2 pi sigma^2)``, ``n`` = number of scalars.

    Each coordinate of each (N, 3) position residual is taken as independent ``N(0, sigma^2)``.
    """
    r = np.asarray(residuals, dtype=float).ravel()
    s2 = float(sigma_position_m) ** 2
    return float(-0.5 * (r @ r) / s2 - 0.5 * r.size * np.log(2.0 * np.pi * s2))


def bic_scores(line: LineFit, circle: CircleFit, sigma_position_m: float) -> dict[JointType, float]:
    """``BIC = -2 log L + k log n`` per model, with ``n = 3 N`` scalar observations.

    ``k = 4`` for the line (prismatic) and ``k = 6`` for the circle (revolute); lower is better.
    """
    _check_sigma(sigma_position_m, "sigma_position_m")
    n = line.residuals.size
    return {
        JointType.PRISMATIC: -2.0 * gaussian_log_likelihood(line.residuals, sigma_position_m)
        + LINE_PARAMETERS * np.log(n),
        JointType.REVOLUTE: -2.0 * gaussian_log_likelihood(circle.residuals, sigma_position_m)
        + CIRCLE_PARAMETERS * np.log(n),
    }


def bic_probabilities(bic: dict[JointType, float]) -> dict[JointType, float]:
    """BIC weights: ``p_m = exp(-BIC_m / 2) / sum_j exp(-BIC_j / 2)`` (computed stably)."""
    best = min(bic.values())
    w = {m: float(np.exp(-0.5 * (b - best))) for m, b in bic.items()}
    total = sum(w.values())
    return {m: v / total for m, v in w.items()}


def _check_sigma(value, name: str) -> None:
    if not (np.isfinite(value) and value > 0.0):
        raise InputError(f"{name} must be a positive finite number, got {value!r}")


def sturm_estimate(trajectory: Trajectory, sigma_position_m: float,
                   sigma_rotation_rad: float | None = None) -> ClosedFormEstimate:
    """Sturm-style model selection between a line and a circle fitted to the positions.

    Fits :func:`fit_line` and :func:`fit_circle`, scores them with :func:`bic_scores` (Gaussian
    position noise ``sigma_position_m`` per coordinate; ``k`` = 4 and 6, ``n = 3 N``), and returns
    the model with the lower BIC, with ``type_probabilities`` from the BIC weights.

    Revolute: axis direction = the circle normal (signed so that the swept angle is positive),
    axis point = the point of the axis line closest to the first position. Prismatic: the line
    direction (signed so the last point is ahead of the first).

    ``sigma_rotation_rad`` is accepted for signature parity with the factor-graph estimator and
    validated, but not used: like the original method, this baseline uses positions only.
    """
    _check_sigma(sigma_position_m, "sigma_position_m")
    if sigma_rotation_rad is not None:
        _check_sigma(sigma_rotation_rad, "sigma_rotation_rad")
    pts = validated_positions(trajectory.positions_world, source=trajectory.source)
    line, circle = fit_line(pts), fit_circle(pts)
    bic = bic_scores(line, circle, sigma_position_m)
    probs = bic_probabilities(bic)
    extra = {"type_probabilities": probs, "bic": bic}
    if bic[JointType.REVOLUTE] < bic[JointType.PRISMATIC]:
        return revolute_estimate_about_line(circle.normal, circle.centre, pts[0], **extra)
    return prismatic_estimate_along(line.direction, **extra)
