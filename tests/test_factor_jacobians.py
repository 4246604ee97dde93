"""Analytic Jacobians of every custom factor against central finite differences.

For each factor, ``factor.linearize(values).jacobian()`` (the whitened ``[A, b]`` of the
JacobianFactor) is un-whitened by the noise sigmas and compared with central differences of
``factor.unwhitenedError`` taken through ``values.retract(VectorValues)``: that is, with GTSAM's own
right perturbations (``Pose3: T * Exp(delta)``, ``Unit3``: its retract, ``Vector``/``double``: addition).
The unwhitened error is also checked against the residual formula in each factor's docstring, recomputed
here independently with plain ``gtsam.Pose3`` operations.

Tolerances. Central differences with step ``h = 1e-6`` have truncation error ``h^2/6 * |f'''|``
(about 1e-12 for the O(1)-O(10) smooth functions here) and round-off ``~ eps * |f| / h`` times the
amplification of a few chained Pose3 products (a few 1e-9). ``JAC_ATOL = 1e-5`` (absolute, on
Jacobian entries that are O(1) to O(10)) is therefore far above the numerical noise and far below
any real mistake (a wrong sign, a missing adjoint or a left/right mix-up gives O(0.01)-O(1) errors).
Observed worst discrepancies: ~4e-9 for the articulation factor (all regimes, |J| up to ~50 when
theta = (pi - 1e-3) / |omega| is large), ~1e-10 elsewhere, except the small-norm screw gauge (~1e-7).
Residual formulas are compared at ``1e-9`` absolute: they are two evaluations of the same closed form
in double precision, differing only in the order of floating-point operations.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from screwgraph.estimation.factors.articulation_factor import articulation_factor
from screwgraph.estimation.factors.gauge_factor import (
    SCREW_GAUGE_SIGMA,
    screw_gauge_factor,
    screw_gauge_residual,
)
from screwgraph.estimation.factors.kinematic_factor import (
    kinematic_noise,
    position_measurement_factor,
)
from screwgraph.estimation.joint_parameters import (
    JOINT_FRAME_GAUGE_SIGMA,
    insert_joint_parameter,
    joint_frame_gauge_factor,
    read_twist,
    twist_prior_factor,
)
from screwgraph.screw import JointType

STEP = 1e-6
#: Absolute tolerance on Jacobian entries (see the module docstring).
JAC_ATOL = 1e-5
#: Absolute tolerance when a residual is recomputed independently from its docstring formula.
FORMULA_ATOL = 1e-9

K_XI, K_THETA, K_B, K_A = 0, 1, 2, 3
MODELS = (JointType.SCREW, JointType.REVOLUTE, JointType.PRISMATIC)


# ---------------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------------


def _unit(rng: np.random.Generator, n: int = 3) -> np.ndarray:
    x = rng.normal(size=n)
    return x / np.linalg.norm(x)


def _random_pose(rng: np.random.Generator, max_angle: float = 3.0, max_t: float = 2.0) -> gtsam.Pose3:
    angle = rng.uniform(0.0, max_angle)
    return gtsam.Pose3(gtsam.Rot3.Expmap(_unit(rng) * angle), rng.uniform(-max_t, max_t, 3))


def _pose_with_rotation_angle(rng: np.random.Generator, angle: float, max_t: float = 1.0) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3.Expmap(_unit(rng) * angle), rng.uniform(-max_t, max_t, 3))


def numerical_jacobian(factor: gtsam.NonlinearFactor, values: gtsam.Values, step: float = STEP) -> np.ndarray:
    """Central differences of ``unwhitenedError`` w.r.t. all keys, columns in ``factor.keys()`` order."""
    zeros = values.zeroVectors()
    f0 = np.asarray(factor.unwhitenedError(values))
    columns = []
    for key in factor.keys():
        dim = zeros.at(key).size
        for i in range(dim):
            d = np.zeros(dim)
            d[i] = step
            plus, minus = gtsam.VectorValues(), gtsam.VectorValues()
            plus.insert(key, d)
            minus.insert(key, -d)
            f_plus = np.asarray(factor.unwhitenedError(values.retract(plus)))
            f_minus = np.asarray(factor.unwhitenedError(values.retract(minus)))
            columns.append((f_plus - f_minus) / (2.0 * step))
    return np.column_stack(columns).reshape(f0.size, -1)


def analytic_jacobian(factor: gtsam.NonlinearFactor, values: gtsam.Values, sigmas) -> tuple[np.ndarray, np.ndarray]:
    """``(J, b)`` of the linearised factor with the (diagonal) whitening undone."""
    A, b = factor.linearize(values).jacobian()
    sig = np.asarray(sigmas, dtype=float).reshape(-1, 1)
    return A * sig, b * sig.ravel()


def check_jacobians(factor, values, sigmas, atol: float = JAC_ATOL) -> None:
    J, b = analytic_jacobian(factor, values, sigmas)
    J_num = numerical_jacobian(factor, values)
    assert J.shape == J_num.shape
    np.testing.assert_allclose(J, J_num, rtol=0.0, atol=atol)
    # The linear factor's rhs is minus the (un-whitened) error.
    np.testing.assert_allclose(b, -np.asarray(factor.unwhitenedError(values)), rtol=0.0, atol=1e-12)


def reference_twist(model: str, values: gtsam.Values, key: int) -> np.ndarray:
    """The twist a joint-parameter variable represents, recomputed independently of the package."""
    if model == JointType.REVOLUTE:
        T = values.atPose3(key)  # hinge along the joint frame's z axis, through its origin
        s = T.rotation().matrix()[:, 2]
        return np.r_[s, np.cross(T.translation(), s)]
    if model == JointType.PRISMATIC:
        return np.r_[np.zeros(3), values.atUnit3(key).point3()]
    return np.asarray(values.atVector(key))


def insert_parameter(values: gtsam.Values, model: str, rng: np.random.Generator, kind: str) -> None:
    """Put a joint-parameter variable of ``model`` under ``K_XI``.

    ``kind``: "generic" (random), "pure_translation" (screw only: omega = 0, v random).
    """
    if model == JointType.REVOLUTE:
        values.insert(K_XI, _random_pose(rng))
    elif model == JointType.PRISMATIC:
        values.insert(K_XI, gtsam.Unit3(_unit(rng)))
    elif kind == "pure_translation":
        values.insert(K_XI, np.r_[np.zeros(3), rng.uniform(-1.5, 1.5, 3)])
    else:
        # A free, un-normalised twist as met mid-optimisation: |omega| in [0.3, 2], v O(1).
        values.insert(K_XI, np.r_[_unit(rng) * rng.uniform(0.3, 2.0), rng.uniform(-1.5, 1.5, 3)])


# ---------------------------------------------------------------------------------------------------
# Articulation factor
# ---------------------------------------------------------------------------------------------------

#: (model, regime) pairs. "pure_translation" is the prismatic model and the screw model with omega = 0;
#: "u_near_pi" (|omega| * theta = pi - 1e-3 with a small residual) needs a rotating twist.
ARTICULATION_CASES = [
    *[(m, "random") for m in MODELS],
    *[(m, "theta_1e-7") for m in MODELS],
    *[(m, "theta_0") for m in MODELS],
    (JointType.PRISMATIC, "pure_translation"),
    (JointType.SCREW, "pure_translation"),
    (JointType.SCREW, "u_near_pi"),
    (JointType.REVOLUTE, "u_near_pi"),
    *[(m, "residual_near_pi") for m in MODELS],
]


def build_articulation_values(model: str, regime: str, seed: int) -> gtsam.Values:
    rng = np.random.default_rng(seed)
    values = gtsam.Values()
    insert_parameter(values, model, rng, "pure_translation" if regime == "pure_translation" else "generic")
    xi = reference_twist(model, values, K_XI)
    n_omega = np.linalg.norm(xi[:3])

    if regime in ("random", "pure_translation"):
        theta = rng.uniform(-2.0, 2.0)
    elif regime == "theta_1e-7":
        theta = 1e-7 * rng.choice([-1.0, 1.0])
    elif regime == "theta_0":
        theta = 0.0
    elif regime == "u_near_pi":
        theta = (math.pi - 1e-3) / n_omega * rng.choice([-1.0, 1.0])
    elif regime == "residual_near_pi":
        theta = rng.uniform(-1.5, 1.5)
    else:  # pragma: no cover
        raise AssertionError(regime)

    T_world_b = _random_pose(rng)
    if regime == "residual_near_pi":
        # T_A far from the model: the error pose has a rotation of pi - 0.05 rad.
        T_err = _pose_with_rotation_angle(rng, math.pi - 0.05)
    else:
        # T_A close to the model: small residual (rotation <= 0.1 rad).
        T_err = gtsam.Pose3.Expmap(rng.normal(scale=0.05, size=6))
    T_world_a = T_world_b.compose(gtsam.Pose3.Expmap(xi * theta)).compose(T_err)

    values.insert(K_THETA, float(theta))
    values.insert(K_B, T_world_b)
    values.insert(K_A, T_world_a)
    return values


def _articulation_formula(model: str, values: gtsam.Values) -> np.ndarray:
    """Docstring residual ``Log(Exp(xi theta)^-1 T_world_B^-1 T_world_A)``, with plain Pose3 ops."""
    xi = reference_twist(model, values, K_XI)
    theta = values.atDouble(K_THETA)
    T = (
        gtsam.Pose3.Expmap(xi * theta)
        .inverse()
        .compose(values.atPose3(K_B).inverse())
        .compose(values.atPose3(K_A))
    )
    return gtsam.Pose3.Logmap(T)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("model", "regime"), ARTICULATION_CASES)
def test_articulation_factor_jacobians(model: str, regime: str, seed: int) -> None:
    """Tolerance JAC_ATOL = 1e-5 absolute (central differences, step 1e-6, O(1)-O(10) entries)."""
    values = build_articulation_values(model, regime, seed)
    factor = articulation_factor(K_XI, K_THETA, K_B, K_A, gtsam.noiseModel.Unit.Create(6), model=model)
    check_jacobians(factor, values, np.ones(6))


@pytest.mark.parametrize("seed", range(2))
@pytest.mark.parametrize(("model", "regime"), ARTICULATION_CASES)
def test_articulation_factor_jacobians_with_sigmas(model: str, regime: str, seed: int) -> None:
    """Same with a non-unit diagonal noise model, un-whitened by its sigmas (tolerance JAC_ATOL)."""
    values = build_articulation_values(model, regime, 100 + seed)
    sigmas = np.array([0.02, 0.03, 0.05, 0.001, 0.002, 0.004])
    factor = articulation_factor(K_XI, K_THETA, K_B, K_A, gtsam.noiseModel.Diagonal.Sigmas(sigmas), model=model)
    check_jacobians(factor, values, sigmas)
    # The whitened error is the unwhitened one divided by the sigmas.
    np.testing.assert_allclose(
        factor.whitenedError(values), factor.unwhitenedError(values) / sigmas, rtol=1e-12, atol=0.0
    )


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize(("model", "regime"), ARTICULATION_CASES)
def test_articulation_error_matches_docstring(model: str, regime: str, seed: int) -> None:
    """Unwhitened error == Log(Exp(xi theta)^-1 T_B^-1 T_A) recomputed with Pose3 ops (atol 1e-9)."""
    values = build_articulation_values(model, regime, 200 + seed)
    factor = articulation_factor(K_XI, K_THETA, K_B, K_A, gtsam.noiseModel.Unit.Create(6), model=model)
    np.testing.assert_allclose(
        factor.unwhitenedError(values), _articulation_formula(model, values), rtol=0.0, atol=FORMULA_ATOL
    )


@pytest.mark.parametrize("model", MODELS)
def test_articulation_error_is_zero_on_the_model(model: str) -> None:
    """A part pose exactly on the screw motion gives a zero residual (atol 1e-12: one Exp/Log round trip)."""
    rng = np.random.default_rng(7)
    values = gtsam.Values()
    insert_parameter(values, model, rng, "generic")
    xi = reference_twist(model, values, K_XI)
    T_world_b = _random_pose(rng)
    theta = 0.8
    values.insert(K_THETA, theta)
    values.insert(K_B, T_world_b)
    values.insert(K_A, T_world_b.compose(gtsam.Pose3.Expmap(xi * theta)))
    factor = articulation_factor(K_XI, K_THETA, K_B, K_A, gtsam.noiseModel.Unit.Create(6), model=model)
    np.testing.assert_allclose(factor.unwhitenedError(values), np.zeros(6), atol=1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_joint_parameter_round_trip(model: str) -> None:
    """insert_joint_parameter / read_twist reproduce the normalised reference twist (atol 1e-12)."""
    rng = np.random.default_rng(11)
    for _ in range(20):
        s, q = _unit(rng), rng.uniform(-2, 2, 3)
        if model == JointType.PRISMATIC:
            xi = np.r_[np.zeros(3), s * rng.uniform(0.2, 3.0)]
            expected = np.r_[np.zeros(3), s]
        elif model == JointType.REVOLUTE:
            xi = np.r_[s, np.cross(q, s)] * rng.uniform(0.2, 3.0)
            expected = np.r_[s, np.cross(q, s)]
        else:
            xi = rng.uniform(-2, 2, 6)
            expected = xi / np.linalg.norm(xi)
        values = gtsam.Values()
        insert_joint_parameter(values, K_XI, model, xi)
        np.testing.assert_allclose(read_twist(model, values, K_XI), expected, atol=1e-12)
        np.testing.assert_allclose(reference_twist(model, values, K_XI), expected, atol=1e-12)


# ---------------------------------------------------------------------------------------------------
# Position measurement factor
# ---------------------------------------------------------------------------------------------------

POSE_REGIMES = ("random", "identity_rotation", "rotation_near_pi")


def _pose_for_regime(rng: np.random.Generator, regime: str) -> gtsam.Pose3:
    if regime == "identity_rotation":
        return gtsam.Pose3(gtsam.Rot3(), rng.uniform(-2, 2, 3))
    if regime == "rotation_near_pi":
        return _pose_with_rotation_angle(rng, math.pi - 0.05, max_t=2.0)
    return _random_pose(rng)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("regime", POSE_REGIMES)
@pytest.mark.parametrize("noise_kind", ["unit", "isotropic", "kinematic_gaussian", "kinematic_huber_inlier"])
def test_position_measurement_factor(noise_kind: str, regime: str, seed: int) -> None:
    """Jacobian [0, R_world_A] vs central differences (JAC_ATOL); error == t(T_A) - z (atol 1e-12).

    The Huber case keeps the residual an inlier (|whitened r| far below the 99 % chi threshold), where
    the robust weight is exactly 1, so the whitened system equals the Gaussian one.
    """
    rng = np.random.default_rng(seed)
    T_world_a = _pose_for_regime(rng, regime)
    sigma = 0.01
    if noise_kind == "unit":
        noise, sigma = gtsam.noiseModel.Unit.Create(3), 1.0
        z = T_world_a.translation() + rng.normal(scale=0.3, size=3)
    else:
        if noise_kind == "isotropic":
            noise = gtsam.noiseModel.Isotropic.Sigma(3, sigma)
        else:
            noise = kinematic_noise(sigma, None, robust=noise_kind == "kinematic_huber_inlier")
        z = T_world_a.translation() + rng.normal(scale=0.5 * sigma, size=3)
    values = gtsam.Values()
    values.insert(K_A, T_world_a)
    factor = position_measurement_factor(K_A, z, noise)

    np.testing.assert_allclose(factor.unwhitenedError(values), T_world_a.translation() - z, rtol=0.0, atol=1e-12)
    check_jacobians(factor, values, np.full(3, sigma))
    J, _ = analytic_jacobian(factor, values, np.full(3, sigma))
    expected = np.zeros((3, 6))
    expected[:, 3:] = T_world_a.rotation().matrix()
    np.testing.assert_allclose(J, expected, rtol=0.0, atol=1e-12)


# ---------------------------------------------------------------------------------------------------
# Joint-frame gauge factor
# ---------------------------------------------------------------------------------------------------

GAUGE_REGIMES = ("random", "at_anchor", "near_anchor_1e-7", "local_rotation_near_pi")


def _gauge_values(regime: str, seed: int) -> tuple[gtsam.Pose3, gtsam.Values]:
    rng = np.random.default_rng(seed)
    anchor = _random_pose(rng)
    if regime == "random":
        local = _random_pose(rng, max_angle=2.5)
    elif regime == "at_anchor":
        local = gtsam.Pose3()
    elif regime == "near_anchor_1e-7":
        local = gtsam.Pose3.Expmap(rng.normal(scale=1e-7, size=6))
    elif regime == "local_rotation_near_pi":
        local = _pose_with_rotation_angle(rng, math.pi - 0.05)
    else:  # pragma: no cover
        raise AssertionError(regime)
    values = gtsam.Values()
    values.insert(K_XI, anchor.compose(local))
    return anchor, values


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("regime", GAUGE_REGIMES)
def test_joint_frame_gauge_factor(regime: str, seed: int) -> None:
    """Jacobian (rows 2, 5 of Jr^-1) vs central differences at JAC_ATOL; error == Log(anchor^-1 T)[[2, 5]]."""
    anchor, values = _gauge_values(regime, seed)
    factor = joint_frame_gauge_factor(K_XI, anchor)
    expected = gtsam.Pose3.Logmap(anchor.inverse().compose(values.atPose3(K_XI)))[[2, 5]]
    np.testing.assert_allclose(factor.unwhitenedError(values), expected, rtol=0.0, atol=FORMULA_ATOL)
    check_jacobians(factor, values, np.full(2, JOINT_FRAME_GAUGE_SIGMA))


def test_joint_frame_gauge_directions_do_not_change_the_hinge() -> None:
    """The two gauge directions (spin about and slide along the frame's z) leave the twist unchanged,
    and the other four change it (atol 1e-12 on an exact invariance)."""
    rng = np.random.default_rng(3)
    values = gtsam.Values()
    values.insert(K_XI, _random_pose(rng))
    xi0 = reference_twist(JointType.REVOLUTE, values, K_XI)
    for i in range(6):
        delta = gtsam.VectorValues()
        d = np.zeros(6)
        d[i] = 0.3
        delta.insert(K_XI, d)
        xi1 = reference_twist(JointType.REVOLUTE, values.retract(delta), K_XI)
        if i in (2, 5):
            np.testing.assert_allclose(xi1, xi0, atol=1e-12)
        else:
            assert np.abs(xi1 - xi0).max() > 1e-3


# ---------------------------------------------------------------------------------------------------
# Twist prior factor
# ---------------------------------------------------------------------------------------------------


#: A hinge twist always has |omega| = 1 (no pure translation); only the revolute model has a joint frame.
TWIST_PRIOR_CASES = [
    *[(m, r) for m in MODELS for r in ("random", "at_prior")],
    (JointType.SCREW, "pure_translation"),
    (JointType.PRISMATIC, "pure_translation"),
    (JointType.REVOLUTE, "identity_frame"),
]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("model", "regime"), TWIST_PRIOR_CASES)
def test_twist_prior_factor(model: str, regime: str, seed: int) -> None:
    """Jacobian (d xi / d parameters) vs central differences (JAC_ATOL); error == xi - xi_tilde."""
    rng = np.random.default_rng(seed)
    values = gtsam.Values()
    if regime == "identity_frame":
        values.insert(K_XI, gtsam.Pose3())
    else:
        insert_parameter(values, model, rng, regime)
    xi = reference_twist(model, values, K_XI)
    xi_tilde = xi.copy() if regime == "at_prior" else xi + rng.normal(scale=0.3, size=6)
    sigmas = np.array([0.1, 0.2, 0.3, 0.05, 0.05, 0.5])
    factor = twist_prior_factor(model, K_XI, xi_tilde, gtsam.noiseModel.Diagonal.Sigmas(sigmas))
    np.testing.assert_allclose(factor.unwhitenedError(values), xi - xi_tilde, rtol=0.0, atol=1e-12)
    check_jacobians(factor, values, sigmas)


def test_twist_prior_copies_its_target() -> None:
    """Mutating the caller's array after construction must not move the prior."""
    target = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    factor = twist_prior_factor(JointType.SCREW, K_XI, target, gtsam.noiseModel.Unit.Create(6))
    target[:] = 5.0
    values = gtsam.Values()
    values.insert(K_XI, np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(factor.unwhitenedError(values), np.zeros(6), atol=0.0)


# ---------------------------------------------------------------------------------------------------
# Screw gauge factor
# ---------------------------------------------------------------------------------------------------


def _screw_gauge_twist(regime: str, rng: np.random.Generator) -> np.ndarray:
    if regime == "random":
        return rng.uniform(-2, 2, 6)
    if regime == "unit_norm":
        return _unit(rng, 6)
    if regime == "pure_translation":
        return np.r_[np.zeros(3), rng.uniform(-2, 2, 3)]
    if regime == "small_norm":
        # Still far above the 1e-12 floor. The k-th derivative of the norm grows like |xi|^(1-k), so
        # the third is O(1e6) and the central-difference truncation error h^2/6 * f''' is ~2e-7,
        # still well inside JAC_ATOL.
        return _unit(rng, 6) * 1e-3
    raise AssertionError(regime)  # pragma: no cover


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("regime", ["random", "unit_norm", "pure_translation", "small_norm"])
@pytest.mark.parametrize("sigma", [SCREW_GAUGE_SIGMA, 1.0])
def test_screw_gauge_factor(sigma: float, regime: str, seed: int) -> None:
    """Jacobian xi^T / |xi| vs central differences (JAC_ATOL); error == |xi| - 1 (atol 1e-12)."""
    rng = np.random.default_rng(seed)
    xi = _screw_gauge_twist(regime, rng)
    values = gtsam.Values()
    values.insert(K_XI, xi)
    factor = screw_gauge_factor(K_XI, sigma)
    np.testing.assert_allclose(factor.unwhitenedError(values), [np.linalg.norm(xi) - 1.0], rtol=0.0, atol=1e-12)
    check_jacobians(factor, values, [sigma])


def test_screw_gauge_residual_at_zero_is_finite() -> None:
    """The zero twist (legal mid-optimisation) must give a finite residual and Jacobian."""
    jac: list = [None]
    r = screw_gauge_residual(np.zeros(6), jac)
    assert np.all(np.isfinite(r)) and np.all(np.isfinite(jac[0]))
    np.testing.assert_allclose(r, [-1.0], atol=1e-11)


def test_checker_detects_a_wrong_jacobian() -> None:
    """The comparison is not vacuous: a left-instead-of-right perturbation Jacobian on T_B fails it."""
    from screwgraph.estimation.factors.articulation_factor import articulation_error

    def wrong(this, values, jacobians):
        e = articulation_error(JointType.SCREW, this, values, jacobians)
        if jacobians is not None:
            # d r / d T_B without the Ad(D^-1): what a left-perturbation derivation would give.
            jacobians[2] = -gtsam.Pose3.LogmapDerivative(e)
        return e

    values = build_articulation_values(JointType.SCREW, "random", 0)
    factor = gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(6), [K_XI, K_THETA, K_B, K_A], wrong)
    with pytest.raises(AssertionError):
        check_jacobians(factor, values, np.ones(6))
