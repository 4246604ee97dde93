"""Joint-type evidence: revolute or prismatic, from the curvature the motion shows and a prior on door sizes.

A prismatic joint is the limit of a revolute one whose axis is infinitely far away. Near that limit the
difference between the two models is one 2-vector: the curvature ``c`` of the motion, the rotation per
metre travelled, perpendicular to the direction of travel (``|c| = 1 / r`` for a hinge at distance ``r``).
A drawer has ``c = 0``. The maximum-likelihood fits give ``c`` through their likelihood ratio, and the
measurement noise and the spread of the travel give its standard deviation ``sigma``:

    LR = chi2_prismatic - chi2_revolute = |c_hat|^2 / sigma^2
    1 / sigma^2 = sum_k (s_k - mean s)^2 / sigma_rot^2 + sum_k q_k^2 / sigma_pos^2

where ``s_k`` is the travel at measurement k (the prismatic fit's angles) and ``q_k`` the part of
``s_k^2 / 2`` (the sagitta of the arc) that a straight line through the positions cannot absorb. The
revolute model needs a prior on ``|c|``: real hinges sit between ``radius_min_m`` and ``radius_max_m`` from
the handle (log-uniform), in any direction around the direction of travel. The Bayes factor is then a
one-dimensional integral (the direction integrates to a Bessel function ``I0``):

    BF(revolute : prismatic) = E_prior[ exp(-k^2 / 2 sigma^2) I0(|c_hat| k / sigma^2) ],  k = |c|.

Far from a straight line the Gaussian approximation of the likelihood in ``c`` fails, so the code keeps
the exact likelihood ratio of the two fits and uses the Gaussian only to spread the fitted curvature
``c_hat`` (one over the fitted hinge distance) over the prior (``log_bayes_factor_revolute``).

This says what BIC cannot: that 1 degree of a 0.45 m door is about as likely a drawer as a door (the
probabilities are near even), while 4 cm of straight travel rules out any plausible hinge.

The joint type reported is the one with the smaller expected loss in tangent similarity, not simply the
more probable one: a door driven as a drawer loses ``1 - 2/pi`` (0.36) of tangent similarity over its
90 degrees, while a drawer driven along the arc of a large hinge loses far less (``loss_drawer_as_door``),
so when the data cannot tell, the estimator leans revolute, and says how sure it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from screwgraph.errors import InputError
from screwgraph.noise_profile import MeasurementNoise


@dataclass(frozen=True)
class TypeEvidenceConfig:
    """Priors and losses of the revolute/prismatic decision.

    Attributes:
        radius_min_m, radius_max_m: range of hinge-to-handle distances a revolute joint may have (log-uniform):
            cabinet doors and flaps are 0.2-0.6 m, room doors up to about 0.9 m.
        prior_revolute: prior probability of a revolute joint (versus prismatic) when nothing else is known.
        loss_door_as_drawer: tangent similarity lost by driving a door as a drawer (``1 - 2/pi`` over 90 degrees).
        loss_drawer_as_door: tangent similarity lost by driving a drawer along a fitted arc (about 0.1 for a
            0.5 m radius over 0.4 m of travel).
        rigid_probability: report ``rigid`` only when nothing moved with at least this probability (BIC);
            calling a part that moved a few millimetres rigid throws away the motion, the costlier mistake.
        guess_wrong_probability: how often a revolute first guess (the affordance prior) puts the hinge
            somewhere else. The curvature it predicts is then not the hinge's; the evidence mixes the guess's
            curvature with the hinge-radius prior at this weight (``select_by_evidence``). Without it, a
            guess with the hinge on the wrong edge outweighed the data: measured on a campaign top flap
            (seed 18, #68), a guessed curvature of -1.75 /m (sigma 0.07) against 4.3 /m fitted made the
            log Bayes factor -372 despite a likelihood ratio of 1084 for the hinge, and the flap, typed
            prismatic, stopped at 41 of 60 deg.
    """

    radius_min_m: float = 0.1
    radius_max_m: float = 1.2
    prior_revolute: float = 0.5
    loss_door_as_drawer: float = float(1.0 - 2.0 / np.pi)
    loss_drawer_as_door: float = 0.1
    rigid_probability: float = 0.9
    guess_wrong_probability: float = 0.1

    def __post_init__(self):
        if not 0.0 < self.guess_wrong_probability < 1.0:
            raise InputError(f"guess_wrong_probability must lie strictly between 0 and 1; got {self.guess_wrong_probability}")
        if not 0.0 < self.radius_min_m < self.radius_max_m:
            raise InputError(f"need 0 < radius_min_m < radius_max_m; got {self.radius_min_m}, {self.radius_max_m}")
        if not 0.0 < self.prior_revolute < 1.0:
            raise InputError(f"prior_revolute must lie strictly between 0 and 1; got {self.prior_revolute}")
        if not 0.0 < self.rigid_probability < 1.0:
            raise InputError(f"rigid_probability must lie strictly between 0 and 1; got {self.rigid_probability}")
        if self.loss_door_as_drawer <= 0.0 or self.loss_drawer_as_door <= 0.0:
            raise InputError("the mistyping losses must be positive")


def curvature_sigma(travel_m: np.ndarray, noise: MeasurementNoise, has_orientation: bool) -> float:
    """Standard deviation (1/m) of each component of the fitted curvature, from the travel of each measurement."""
    s = np.asarray(travel_m, dtype=float)
    s_centred = s - s.mean()
    basis = np.column_stack([np.ones_like(s), s])
    sagitta = 0.5 * s**2
    q = sagitta - basis @ np.linalg.lstsq(basis, sagitta, rcond=None)[0]
    information = float(q @ q) / noise.sigma_position_m**2
    if has_orientation:
        # The hinge may turn about any measured axis: count the least informative one.
        information += float(s_centred @ s_centred) / float(np.max(noise.rotation_sigmas_rad)) ** 2
    return float(1.0 / np.sqrt(information)) if information > 0.0 else np.inf


def log_bayes_factor_revolute(likelihood_ratio: float, c_hat: float, sigma_c: float, config: TypeEvidenceConfig) -> float:
    """log BF(revolute : prismatic) from the chi-square difference, the fitted curvature and its sigma.

    ``LR / 2 + log E_prior[exp(-|c_hat - c|^2 / 2 sigma^2)]``: the likelihood ratio is that of the actual
    (nonlinear) fits, the Gaussian in ``c`` only spreads the fitted hinge over the radius prior. Near a
    straight line ``LR = |c_hat|^2 / sigma^2`` and this is the Bessel form of the module docstring; far from
    it (a clear door) LR dominates, as long as the fitted radius is a plausible one.
    """
    if not np.isfinite(sigma_c):
        return 0.0  # no travel: the data say nothing about curvature
    kappa = np.geomspace(1.0 / config.radius_max_m, 1.0 / config.radius_min_m, 256)
    x = c_hat * kappa / sigma_c**2
    log_terms = -0.5 * ((kappa - c_hat) / sigma_c) ** 2 + log_i0e(x)
    weights = np.full(kappa.size, 1.0 / (kappa.size - 1))  # trapezoid rule in log(kappa)
    weights[[0, -1]] *= 0.5
    top = float(np.max(log_terms))
    return float(0.5 * max(likelihood_ratio, 0.0) + top + np.log(np.sum(weights * np.exp(log_terms - top))))


#: Above this argument ``I0`` overflows a double; the asymptotic series is exact to 1e-13 relative there.
I0_ASYMPTOTIC_FROM = 700.0


def log_i0e(x: np.ndarray) -> np.ndarray:
    """``log(exp(-x) I0(x))`` for ``x >= 0``: numpy's ``i0`` below 700, its asymptotic series above."""
    x = np.asarray(x, dtype=float)
    small = x < I0_ASYMPTOTIC_FROM
    direct = np.log(np.i0(np.where(small, x, 0.0))) - np.where(small, x, 0.0)
    big = np.where(small, I0_ASYMPTOTIC_FROM, x)
    inv = 1.0 / (8.0 * big)
    series = -0.5 * np.log(2.0 * np.pi * big) + np.log1p(inv * (1.0 + inv * (4.5 + inv * 37.5)))
    return np.where(small, direct, series)


def revolute_probability(log_bayes_factor: float, config: TypeEvidenceConfig, prior_revolute: float | None = None) -> float:
    """Posterior probability of revolute versus prismatic from ``log BF(revolute : prismatic)``."""
    p0 = config.prior_revolute if prior_revolute is None else prior_revolute
    log_odds = log_bayes_factor + np.log(p0) - np.log1p(-p0)
    return float(1.0 / (1.0 + np.exp(-np.clip(log_odds, -700.0, 700.0))))


def drawer_as_door_loss(curvature_per_m: float, config: TypeEvidenceConfig) -> float:
    """Tangent similarity a drawer loses when driven along the fitted hinge, over ``DRAWER_HORIZON_M``.

    Along an arc of curvature ``k`` the tangent turns by ``k s`` after ``s`` metres, so the mean cosine over
    the horizon L is ``sin(k L) / (k L)``. Floored by ``loss_drawer_as_door``: a fitted hinge far from the
    part is no free pass, since the next measurements may bend it.
    """
    x = abs(curvature_per_m) * DRAWER_HORIZON_M
    return max(config.loss_drawer_as_door, 1.0 - float(np.sinc(x / np.pi)))


#: Travel over which a drawer's tangent similarity is scored (the paper's 0.40 m).
DRAWER_HORIZON_M = 0.40


def prefer_revolute(p_revolute: float, config: TypeEvidenceConfig, curvature_per_m: float = 0.0) -> bool:
    """The decision with the smaller expected loss of tangent similarity, for the fitted hinge's curvature."""
    return p_revolute * config.loss_door_as_drawer >= (1.0 - p_revolute) * drawer_as_door_loss(curvature_per_m, config)


def curvature_vector(xi_world: np.ndarray, p_world: np.ndarray, travel_direction: np.ndarray) -> np.ndarray:
    """The curvature 2-vector (as a 3-vector perpendicular to the travel) of a hinge twist at a point.

    The twist is oriented so that the point moves along ``travel_direction``; the curvature is then the
    rotation axis divided by the distance from it, ``omega / r`` with ``|omega| = 1``.
    """
    omega, v = xi_world[:3] / np.linalg.norm(xi_world[:3]), xi_world[3:] / np.linalg.norm(xi_world[:3])
    velocity = np.cross(omega, p_world) + v
    if velocity @ travel_direction < 0.0:
        omega, velocity = -omega, -velocity
    omega = omega - (omega @ travel_direction) * travel_direction
    return omega / max(float(np.linalg.norm(velocity)), 1e-9)


def log_bayes_factor_given_prior(likelihood_ratio: float, c_hat: np.ndarray, sigma_c: float, c_prior: np.ndarray,
                                 sigma_prior: float) -> float:
    """log BF(revolute : prismatic) when a first guess says where the hinge is: ``c ~ N(c_prior, sigma_prior^2)``.

    Both curvature vectors lie in the plane perpendicular to the travel (2 dimensions). With
    ``s^2 = sigma_c^2 + sigma_prior^2``: ``LR / 2 - |c_hat - c_prior|^2 / (2 s^2) + log(sigma_c^2 / s^2)``, which near a
    straight line is the ratio of Gaussians ``N(c_hat; c_prior, s^2 I) / N(c_hat; 0, sigma_c^2 I)``. A guess that the
    data agree with raises the revolute probability; a hinge the straight data contradict lowers it.
    """
    s2 = sigma_c**2 + sigma_prior**2
    d = np.asarray(c_hat) - np.asarray(c_prior)
    return float(0.5 * max(likelihood_ratio, 0.0) - 0.5 * (d @ d) / s2 + np.log(sigma_c**2 / s2))
