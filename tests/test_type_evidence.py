"""Tests of the revolute/prismatic evidence (``screwgraph.estimation.type_evidence``) and of its use by the estimator."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import i0

from screwgraph.errors import InputError
from screwgraph.estimation.batch_estimator import estimate_articulation
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.estimation.model_fit import fit_joint_model
from screwgraph.estimation.type_evidence import (
    TypeEvidenceConfig,
    curvature_sigma,
    curvature_vector,
    log_bayes_factor_given_prior,
    log_bayes_factor_revolute,
    prefer_revolute,
    revolute_probability,
)
from screwgraph.noise_profile import MeasurementNoise, noise_profile
from screwgraph.screw import JointType
from screwgraph.synthetic import measure, sample_door, sample_drawer

NOISY = noise_profile("noisy")


def _brute_force_bayes_factor(c_hat: float, sigma: float, config: TypeEvidenceConfig) -> float:
    """The 2-D integral over curvature vectors, on a polar grid (log-uniform radius, uniform direction)."""
    kappa = np.geomspace(1.0 / config.radius_max_m, 1.0 / config.radius_min_m, 2000)
    alpha = np.linspace(0.0, 2.0 * np.pi, 721)[:-1]
    K, A = np.meshgrid(kappa, alpha, indexing="ij")
    d2 = (c_hat - K * np.cos(A)) ** 2 + (K * np.sin(A)) ** 2
    ratio = np.exp(-0.5 * d2 / sigma**2 + 0.5 * c_hat**2 / sigma**2)
    w = np.full(kappa.size, 1.0); w[[0, -1]] = 0.5  # trapezoid in log(kappa); alpha is periodic
    return float((ratio.mean(axis=1) * w).sum() / w.sum())


@pytest.mark.parametrize("c_hat,sigma", [(0.0, 1.0), (2.0, 1.2), (0.3, 0.24), (3.0, 0.6), (6.0, 2.0)])
def test_bayes_factor_matches_brute_force_integral(c_hat, sigma):
    config = TypeEvidenceConfig()
    lr = (c_hat / sigma) ** 2
    got = np.exp(log_bayes_factor_revolute(lr, c_hat, sigma, config))
    # 256 log-spaced radii against a 2000 x 720 polar grid (both trapezoid): 1 % is quadrature error.
    assert got == pytest.approx(_brute_force_bayes_factor(c_hat, sigma, config), rel=0.01)


def test_bessel_identity_used_by_the_bayes_factor():
    # (1 / 2 pi) \int exp(x cos a) da = I0(x): the direction integral in closed form.
    a = np.linspace(0.0, 2.0 * np.pi, 100001)[:-1]
    for x in (0.0, 0.5, 3.0, 12.0):
        assert np.mean(np.exp(x * np.cos(a))) == pytest.approx(i0(x), rel=1e-9)


def test_straight_long_travel_rules_out_hinges_and_curved_travel_rules_them_in():
    config = TypeEvidenceConfig()
    def p_rev(lr, sigma):
        c_hat = sigma * np.sqrt(lr) if lr > 0.0 else 0.0
        return revolute_probability(log_bayes_factor_revolute(lr, c_hat, sigma, config), config)

    assert p_rev(2.0, 0.24) < 0.05
    assert p_rev(30.0, 0.6) > 0.99
    # Without travel the data are silent and the prior odds come back.
    assert p_rev(0.0, np.inf) == pytest.approx(0.5)


def test_clear_hinge_far_from_the_linear_regime_is_revolute_and_implausible_radius_is_not():
    config = TypeEvidenceConfig()
    # 90 degrees of a 0.4 m door under encoder noise: huge LR, fitted curvature 2.5 / m inside the prior.
    assert log_bayes_factor_revolute(5e4, 2.5, 1e-3, config) > 100.0
    # The same LR from a "hinge" 2 cm away (outside 0.1-1.2 m) gets no help from the prior at all.
    assert log_bayes_factor_revolute(5e4, 50.0, 1e-3, config) < log_bayes_factor_revolute(5e4, 2.5, 1e-3, config) - 1e5


def test_decision_leans_revolute_by_the_ratio_of_losses():
    config = TypeEvidenceConfig()
    threshold = config.loss_drawer_as_door / (config.loss_drawer_as_door + config.loss_door_as_drawer)
    assert prefer_revolute(threshold + 1e-6, config) and not prefer_revolute(threshold - 1e-6, config)
    assert 0.2 < threshold < 0.25


def test_curvature_sigma_from_rotation_and_sagitta_information():
    s = np.linspace(0.0, 0.04, 10)
    noise = MeasurementNoise(1e-3, np.deg2rad(0.5))
    s_c = s - s.mean()
    rotation_only = 1.0 / np.sqrt(s_c @ s_c / noise.sigma_rotation_rad**2)
    with_orientation = curvature_sigma(s, noise, True)
    position_only = curvature_sigma(s, noise, False)
    # The sagitta of 4 cm adds a little information to the rotation; alone it gives far less.
    assert with_orientation < rotation_only and with_orientation == pytest.approx(rotation_only, rel=0.05)
    assert position_only > 10.0 * with_orientation
    assert curvature_sigma(np.zeros(5), noise, True) == np.inf


def test_likelihood_ratio_on_drawers_is_chi_square_with_two_dof():
    """The premise of the evidence: near a straight line the revolute fit gains chi2(2) on a drawer."""
    rng = np.random.default_rng(11)
    lrs = []
    for _ in range(24):
        truth = sample_drawer(rng)
        traj = measure(truth, np.linspace(0.0, 0.04, 10), NOISY, rng)
        lr = 2.0 * (fit_joint_model(JointType.PRISMATIC, traj).data_error - fit_joint_model(JointType.REVOLUTE, traj).data_error)
        lrs.append(max(lr, 0.0))
    # Mean of chi2(2) is 2, the standard error of a mean of 24 draws is 0.41: allow 3 of them.
    assert abs(np.mean(lrs) - 2.0) < 1.25, lrs


def test_curvature_vector_of_a_hinge_is_axis_over_radius():
    xi = np.r_[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]  # hinge along z through the origin
    p = np.array([0.5, 0.0, 0.3])
    travel = np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(curvature_vector(xi, p, travel), [0.0, 0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(curvature_vector(-xi, p, travel), [0.0, 0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(curvature_vector(xi, p, -travel), [0.0, 0.0, -2.0], atol=1e-12)


def test_bayes_factor_given_prior_is_a_ratio_of_gaussians():
    from scipy.stats import multivariate_normal

    c_hat, c_prior, s, sp = np.array([1.0, -0.5]), np.array([1.5, 0.2]), 0.8, 0.3
    expected = (multivariate_normal(c_prior, (s**2 + sp**2) * np.eye(2)).logpdf(c_hat)
                - multivariate_normal(np.zeros(2), s**2 * np.eye(2)).logpdf(c_hat))
    lr = float(c_hat @ c_hat) / s**2  # the linear regime
    assert log_bayes_factor_given_prior(lr, c_hat, s, c_prior, sp) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("kwargs,match", [
    ({"radius_min_m": 0.0}, "radius_min_m"),
    ({"radius_min_m": 2.0, "radius_max_m": 1.0}, "radius_min_m < radius_max_m"),
    ({"prior_revolute": 1.0}, "prior_revolute"),
    ({"rigid_probability": 0.0}, "rigid_probability"),
    ({"loss_drawer_as_door": -0.1}, "losses must be positive"),
])
def test_bad_evidence_config_raises_input_error(kwargs, match):
    with pytest.raises(InputError, match=match):
        TypeEvidenceConfig(**kwargs)


# ---------------------------------------------------------------------------------------------
# The estimator with the evidence rule and an affordance prior
# ---------------------------------------------------------------------------------------------


def _window(kind: str, seed: int, span: float, n: int = 8):
    rng = np.random.default_rng(seed)
    truth = sample_door(rng) if kind == "door" else sample_drawer(rng)
    return truth, measure(truth, np.linspace(0.0, span, n), NOISY, rng)


def test_correct_hinge_prior_raises_revolute_probability_on_one_degree():
    raised = 0
    for seed in range(6):
        truth, traj = _window("door", seed, np.deg2rad(1.0))
        prior = TwistPrior.isotropic(truth.twist_world, 1e-3, source="truth")
        plain = estimate_articulation(traj).type_probabilities[JointType.REVOLUTE]
        helped = estimate_articulation(traj, prior=prior).type_probabilities[JointType.REVOLUTE]
        raised += helped > plain
    # Observed 5 of 6: a prior the data happen to contradict (no curvature in the noise) may lower it.
    assert raised >= 4


def test_wrong_hinge_prior_is_refuted_by_four_centimetres_of_straight_travel():
    for seed in range(3):
        truth, traj = _window("drawer", seed, 0.04, n=10)
        door = sample_door(np.random.default_rng(100 + seed))
        est = estimate_articulation(traj, prior=TwistPrior.isotropic(door.twist_world, 1e-3, source="wrong"))
        assert est.joint_type is JointType.PRISMATIC
        assert est.type_probabilities[JointType.PRISMATIC] > 0.9
