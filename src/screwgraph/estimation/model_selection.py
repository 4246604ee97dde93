"""Joint-type selection: which model explains the measurements, and how sure we are.

Three rules:

* ``evidence`` (default): the rigid model against the moving ones by BIC, then revolute against
  prismatic by the Bayes factor of ``type_evidence`` (curvature of the motion, with a prior on hinge
  radii), choosing the type with the smaller expected loss of tangent similarity.
* ``bic``: fit the rigid, prismatic and revolute models and compare their Bayesian
  information criteria ``BIC = -2 log L + k log n`` (``k`` free parameters, ``n`` scalar
  observations). The BIC differences give approximate posterior type probabilities
  ``p(m) ~ prior(m) exp(-BIC_m / 2)``, which is what a caller should look at when a short motion
  cannot tell a large door from a drawer.
* ``paper``: fit the unconstrained screw, normalise the twist (in the grasp frame) to unit norm and
  call it prismatic when ``|omega| < 0.01``. No probabilities; reported for comparison.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from screwgraph.estimation.type_evidence import (
    TypeEvidenceConfig,
    curvature_sigma,
    curvature_vector,
    log_bayes_factor_given_prior,
    log_bayes_factor_revolute,
    prefer_revolute,
    revolute_probability,
)
from screwgraph.noise_profile import MeasurementNoise
from screwgraph.screw import JointType, paper_joint_type


def type_probabilities(bics: Mapping[JointType, float], prior: Mapping[JointType, float] | None = None,
                       ) -> dict[JointType, float]:
    """Posterior probabilities of the models from their BICs and an optional prior over models."""
    names = list(bics)
    log_w = np.array([-0.5 * bics[m] for m in names])
    if prior is not None:
        log_w = log_w + np.log([max(prior.get(m, 0.0), 1e-300) for m in names])
    log_w -= log_w.max()
    w = np.exp(log_w)
    w /= w.sum()
    return {m: float(p) for m, p in zip(names, w)}


#: The models the rigid-or-moving question is asked among.
MOVING_OR_NOT = (JointType.RIGID, JointType.REVOLUTE, JointType.PRISMATIC)


def rigid_probability(fits, type_prior: Mapping[JointType, float] | None = None) -> float:
    """The probability that nothing moved: from the BICs of ``fits`` (rigid and the moving models), or, where
    the rigid fit carries one, its ``at_rest_probability`` (the noise read from the data) with the type prior's
    odds applied."""
    at_rest = fits[JointType.RIGID].at_rest_probability
    if at_rest is None:
        return type_probabilities({m: f.bic for m, f in fits.items() if m in MOVING_OR_NOT}, type_prior)[JointType.RIGID]
    if type_prior is None:
        return float(at_rest)
    moving = sum(type_prior.get(m, 0.0) for m in MOVING_OR_NOT if m is not JointType.RIGID) / 2.0
    odds = at_rest / max(1.0 - at_rest, 1e-300) * max(type_prior.get(JointType.RIGID, 0.0), 1e-300) / max(moving, 1e-300)
    return float(odds / (1.0 + odds))


def select_by_bic(bics: Mapping[JointType, float], prior: Mapping[JointType, float] | None = None,
                  p_rigid: float | None = None):
    """The most probable joint type and all type probabilities; ``p_rigid`` (if given) replaces the rigid
    model's probability, the moving ones sharing the rest in their BIC proportions."""
    probs = type_probabilities(bics, prior)
    if p_rigid is not None and JointType.RIGID in probs:
        rest = 1.0 - probs[JointType.RIGID]
        probs = {m: (p_rigid if m is JointType.RIGID else (1.0 - p_rigid) * p / max(rest, 1e-300))
                 for m, p in probs.items()}
    best = max(probs, key=probs.get)
    return best, probs


def select_by_paper_rule(xi_ref: np.ndarray) -> JointType:
    """The paper's threshold on the normalised screw fitted without a type constraint."""
    return paper_joint_type(xi_ref)


def select_by_evidence(fits, noise: MeasurementNoise, has_orientation: bool, config: TypeEvidenceConfig,
                       type_prior: Mapping[JointType, float] | None = None, twist_prior=None, first_position=None):
    """Rigid or moving by BIC (all three models); then revolute or prismatic by curvature evidence.

    ``fits`` maps ``rigid``, ``revolute`` and ``prismatic`` to maximum-likelihood fits (no affordance
    prior: a prior that pulls one fit away from the data must not count against that model). A revolute
    ``twist_prior`` (a ``TwistPrior``) replaces the hinge-radius prior by the curvature it predicts at
    ``first_position``, so the data confirm or refute the guess, except with ``guess_wrong_probability``
    (the guess is of another hinge: the hinge-radius prior again).
    """
    p_rigid = rigid_probability(fits, type_prior)
    likelihood_ratio = max(2.0 * (fits[JointType.PRISMATIC].data_error - fits[JointType.REVOLUTE].data_error), 0.0)
    sigma_c = curvature_sigma(fits[JointType.PRISMATIC].thetas, noise, has_orientation)
    prior_revolute = None
    if type_prior is not None and type_prior.get(JointType.REVOLUTE, 0.0) + type_prior.get(JointType.PRISMATIC, 0.0) > 0.0:
        prior_revolute = float(np.clip(type_prior.get(JointType.REVOLUTE, 0.0)
                                       / (type_prior.get(JointType.REVOLUTE, 0.0) + type_prior.get(JointType.PRISMATIC, 0.0)),
                                       1e-6, 1.0 - 1e-6))
    if not np.isfinite(sigma_c):
        log_bf = 0.0
    else:
        travel = fits[JointType.PRISMATIC].twist_world[3:] / np.linalg.norm(fits[JointType.PRISMATIC].twist_world[3:])
        p0 = np.asarray(first_position, dtype=float)
        c_hat = curvature_vector(fits[JointType.REVOLUTE].twist_world, p0, travel)
        log_bf = log_bayes_factor_revolute(likelihood_ratio, float(np.linalg.norm(c_hat)), sigma_c, config)
        if twist_prior is not None and twist_prior.joint_type is JointType.REVOLUTE:
            # The guess says where the hinge is, unless it is wrong (config.guess_wrong_probability): then the
            # hinge-radius prior holds.
            c_prior, sigma_prior = _prior_curvature(twist_prior, p0, travel)
            w = config.guess_wrong_probability
            log_bf = float(np.logaddexp(np.log1p(-w) + log_bayes_factor_given_prior(likelihood_ratio, c_hat, sigma_c,
                                                                                  c_prior, sigma_prior),
                                        np.log(w) + log_bf))
    p_rev_moving = revolute_probability(log_bf, config, prior_revolute)
    probs = {JointType.RIGID: p_rigid, JointType.REVOLUTE: (1.0 - p_rigid) * p_rev_moving,
             JointType.PRISMATIC: (1.0 - p_rigid) * (1.0 - p_rev_moving)}
    if p_rigid >= config.rigid_probability:
        return JointType.RIGID, probs
    kappa_fit = 0.0 if not np.isfinite(sigma_c) else float(np.linalg.norm(c_hat))
    return (JointType.REVOLUTE if prefer_revolute(p_rev_moving, config, kappa_fit) else JointType.PRISMATIC), probs


def _prior_curvature(twist_prior, p0: np.ndarray, travel: np.ndarray) -> tuple[np.ndarray, float]:
    """The curvature a hinge guess predicts at ``p0``, and its standard deviation from the guess's covariance."""
    xi_prior = np.asarray(twist_prior.twist_world, dtype=float)
    c_prior = curvature_vector(xi_prior, p0, travel)
    scale = np.linalg.norm(xi_prior[:3])
    sigma_omega = np.sqrt(np.trace(np.asarray(twist_prior.covariance)[:3, :3]) / 2.0) / scale
    return c_prior, float(sigma_omega * np.linalg.norm(c_prior)) + 1e-9
