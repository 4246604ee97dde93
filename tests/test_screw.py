"""Property tests of screwgraph.screw (twists [omega, v], GTSAM Pose3 tangent order).

Twists are drawn in three regimes, each with its own tolerance:

* ``random``: omega a random direction times |omega| in {0} U [1e-6, 3] (so |omega| < pi - 0.14),
  v likewise with |v| <= 3; entries O(1), Exp/Log are well conditioned: 1e-9 absolute.
* ``near_identity``: omega and v random directions times [0.05, 4] * 1e-7 (normal-like, 1e-7 scale):
  GTSAM's Taylor branches are accurate to double precision relative to |xi|; tolerance 1e-9 relative
  plus 1e-20 absolute.
* ``near_pi``: |omega| in [pi - 1e-4, pi - 1e-9], |v| <= 3. The rotation Log is accurate to
  ~1e-15 there, but the translational part of Log goes through V(omega)^-1 whose coefficients
  cancel near pi (observed error ~1e-9 at pi - 1e-4); tolerance 1e-7 absolute.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from screwgraph.screw import (
    PAPER_PRISMATIC_OMEGA_THRESHOLD,
    JointType,
    ScrewParameters,
    closest_point_on_axis,
    exp_twist,
    hat,
    log_pose,
    normalize_twist,
    paper_joint_type,
    point_velocity,
    screw_parameters_from_twist,
    transform_twist,
    twist_from_joint,
    twist_from_screw_parameters,
    twist_to_v_omega,
    vee,
)

REGIMES = ("random", "near_identity", "near_pi")
#: (relative, absolute) tolerances per regime; see the module docstring.
TOL = {"random": (0.0, 1e-9), "near_identity": (1e-9, 1e-20), "near_pi": (0.0, 1e-7)}

#: Entries of drawn unit vectors may be subnormal; xi / s * s loses their relative precision.
SUBNORMAL_ATOL = 1e-300

SETTINGS = settings(max_examples=150, deadline=None)

_floats = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
_vec3 = st.tuples(_floats, _floats, _floats).map(np.array)
_normal_vec = st.lists(
    st.floats(-4.0, 4.0, allow_nan=False, allow_infinity=False), min_size=6, max_size=6
).map(np.array)


@st.composite
def unit_vectors(draw) -> np.ndarray:
    """A unit 3-vector: a normal-ish draw normalised (rejecting near-zero draws)."""
    x = draw(_vec3.filter(lambda a: np.linalg.norm(a) > 0.1))
    return x / np.linalg.norm(x)


def _magnitudes(lo: float, hi: float, allow_zero: bool):
    # Exactly zero, or well-scaled: no subnormal magnitudes, whose squares underflow in a norm.
    mags = st.floats(lo, hi)
    return st.one_of(st.just(0.0), mags) if allow_zero else mags


@st.composite
def twists(draw, regime: str, rotating: bool = False) -> np.ndarray:
    """A twist of ``regime``; ``rotating`` forces omega != 0 (every regime has v != 0 unless random)."""
    if regime == "random":
        omega = draw(unit_vectors()) * draw(_magnitudes(1e-6, 3.0, allow_zero=not rotating))
        v = draw(unit_vectors()) * draw(_magnitudes(1e-6, 3.0, allow_zero=True))
        return np.r_[omega, v]
    if regime == "near_identity":
        # Components of normal-like size, 1e-7 scale.
        omega = draw(unit_vectors()) * draw(st.floats(0.05, 4.0))
        v = draw(unit_vectors()) * draw(st.floats(0.05, 4.0))
        return np.r_[omega, v] * 1e-7
    if regime == "near_pi":
        angle = math.pi - draw(st.floats(1e-9, 1e-4))
        return np.r_[draw(unit_vectors()) * angle, draw(unit_vectors()) * draw(_magnitudes(1e-6, 3.0, True))]
    raise AssertionError(regime)  # pragma: no cover


@st.composite
def poses(draw) -> gtsam.Pose3:
    return exp_twist(draw(twists("random")))


def regime_and_twist(rotating: bool = False):
    return st.sampled_from(REGIMES).flatmap(lambda r: st.tuples(st.just(r), twists(r, rotating)))


def _assert_close(a, b, regime: str, scale: float = 1.0) -> None:
    rtol, atol = TOL[regime]
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=atol * scale)


# ---------------------------------------------------------------------------------------------------
# hat / vee, Exp / Log
# ---------------------------------------------------------------------------------------------------


@SETTINGS
@given(regime_and_twist())
def test_vee_hat_round_trip(rt) -> None:
    """Exact: hat and vee only move entries."""
    _, xi = rt
    assert np.array_equal(vee(hat(xi)), xi)
    H = hat(xi)
    assert np.array_equal(H[:3, :3], -H[:3, :3].T) and np.array_equal(H[3], np.zeros(4))


@SETTINGS
@given(regime_and_twist(), _vec3)
def test_hat_matches_cross_product(rt, u) -> None:
    """hat(xi) applied to a homogeneous point is omega x p + v (atol 1e-12, O(1) products)."""
    _, xi = rt
    np.testing.assert_allclose(hat(xi) @ np.r_[u, 1.0], np.r_[np.cross(xi[:3], u) + xi[3:], 0.0], atol=1e-12)


@SETTINGS
@given(regime_and_twist())
def test_log_of_exp_is_identity_below_pi(rt) -> None:
    regime, xi = rt
    assert np.linalg.norm(xi[:3]) < math.pi
    _assert_close(log_pose(exp_twist(xi)), xi, regime)


@SETTINGS
@given(regime_and_twist(), st.floats(-2.0, 2.0))
def test_exp_twist_theta_scales_the_twist(rt, theta) -> None:
    """exp_twist(xi, theta) == Exp(xi * theta) exactly (same call)."""
    _, xi = rt
    assert np.array_equal(exp_twist(xi, theta).matrix(), gtsam.Pose3.Expmap(xi * theta).matrix())


@SETTINGS
@given(regime_and_twist())
def test_exp_of_log_is_identity(rt) -> None:
    """T == Exp(Log(T)) for T drawn as Exp of each regime (atol 1e-9 on O(1)-O(10) matrix entries)."""
    _, xi = rt
    T = exp_twist(xi)
    np.testing.assert_allclose(exp_twist(log_pose(T)).matrix(), T.matrix(), rtol=0.0, atol=1e-9)


@SETTINGS
@given(st.floats(math.pi + 1e-6, 2 * math.pi - 1e-3), unit_vectors(), _vec3)
def test_log_returns_omega_at_most_pi(angle, axis, v) -> None:
    """Beyond pi the log wraps: |omega| <= pi, and Exp(Log(T)) still equals T (atol 1e-9)."""
    T = exp_twist(np.r_[axis * angle, v])
    xi = log_pose(T)
    assert np.linalg.norm(xi[:3]) <= math.pi + 1e-12
    np.testing.assert_allclose(exp_twist(xi).matrix(), T.matrix(), rtol=0.0, atol=1e-9)


# ---------------------------------------------------------------------------------------------------
# Adjoint, point velocity, reordering
# ---------------------------------------------------------------------------------------------------


@SETTINGS
@given(regime_and_twist(), poses())
def test_transform_twist_conjugation(rt, T_a_b) -> None:
    """T_a_b Exp(xi_b) T_a_b^-1 == Exp(Ad(T_a_b) xi_b).

    Compared as 4x4 matrices at atol 1e-9 * (1 + |t_a_b|)^2: the conjugation's translation is
    O(|t_a_b|) in magnitude, and its round-off too; near pi, Exp of the transformed twist (whose
    |omega| is unchanged) is as well conditioned as Exp of the original.
    """
    _, xi_b = rt
    lhs = T_a_b.compose(exp_twist(xi_b)).compose(T_a_b.inverse())
    rhs = exp_twist(transform_twist(T_a_b, xi_b))
    scale = (1.0 + np.linalg.norm(T_a_b.translation())) ** 2
    np.testing.assert_allclose(lhs.matrix(), rhs.matrix(), rtol=0.0, atol=1e-9 * scale)
    # The transformed twist keeps |omega| and the pitch-like invariant omega . v.
    xi_a = transform_twist(T_a_b, xi_b)
    np.testing.assert_allclose(np.linalg.norm(xi_a[:3]), np.linalg.norm(xi_b[:3]), rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(xi_a[:3] @ xi_a[3:], xi_b[:3] @ xi_b[3:], rtol=1e-9, atol=1e-9 * scale)


@SETTINGS
@given(regime_and_twist(), poses(), poses())
def test_transform_twist_composes(rt, T_a_b, T_b_c) -> None:
    """Ad(T_a_b) Ad(T_b_c) == Ad(T_a_c) on twists (atol 1e-9 times the lever arms)."""
    regime, xi_c = rt
    T_a_c = T_a_b.compose(T_b_c)
    scale = (1.0 + np.linalg.norm(T_a_b.translation())) * (1.0 + np.linalg.norm(T_b_c.translation()))
    lhs = transform_twist(T_a_b, transform_twist(T_b_c, xi_c))
    rhs = transform_twist(T_a_c, xi_c)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12 * scale * max(1.0, np.abs(xi_c).max()))


@SETTINGS
@given(regime_and_twist(), _vec3)
def test_point_velocity_matches_finite_difference(rt, p) -> None:
    """d/dt Exp(xi t) p at t = 0, by central differences with step 1e-6.

    Truncation h^2/6 |xi|^3 |p| <= 1e-12 * 30 and round-off eps |p| / h ~ 1e-10: atol 1e-8.
    """
    _, xi = rt
    p = p * 2.0
    h = 1e-6
    moved = lambda t: exp_twist(xi, t).transformFrom(p)  # noqa: E731
    fd = (moved(h) - moved(-h)) / (2 * h)
    np.testing.assert_allclose(point_velocity(xi, p), fd, rtol=0.0, atol=1e-8)
    # And it is the linear part of hat(xi) acting on p.
    np.testing.assert_allclose(point_velocity(xi, p), (hat(xi) @ np.r_[p, 1.0])[:3], rtol=0.0, atol=1e-14)


@SETTINGS
@given(regime_and_twist())
def test_twist_to_v_omega(rt) -> None:
    _, xi = rt
    out = twist_to_v_omega(xi)
    assert np.array_equal(out[:3], xi[3:]) and np.array_equal(out[3:], xi[:3])


# ---------------------------------------------------------------------------------------------------
# Screw parameters
# ---------------------------------------------------------------------------------------------------


@SETTINGS
@given(unit_vectors(), _vec3, st.one_of(st.just(0.0), st.floats(-2.0, 2.0)))
def test_screw_parameters_round_trip_revolute(s, q, pitch) -> None:
    """Axis (s, q, h) -> normalised twist -> axis: same direction and pitch, a point on the same line
    (the one closest to the origin), and the same twist back (atol 1e-12 on O(1) entries)."""
    q = q * 3.0
    xi = twist_from_screw_parameters(ScrewParameters(s, q, pitch))
    np.testing.assert_allclose(np.linalg.norm(xi[:3]), 1.0, atol=1e-15)
    params = screw_parameters_from_twist(xi)
    assert params.joint_type is JointType.REVOLUTE
    np.testing.assert_allclose(params.axis_direction, s, atol=1e-12)
    np.testing.assert_allclose(params.pitch, pitch, atol=1e-12)
    # q' lies on the axis through q and is the foot of the perpendicular from the origin.
    np.testing.assert_allclose(np.cross(params.axis_point - q, s), np.zeros(3), atol=1e-12)
    np.testing.assert_allclose(params.axis_point @ s, 0.0, atol=1e-12)
    np.testing.assert_allclose(twist_from_screw_parameters(params), xi, atol=1e-12)
    # closest_point_on_axis agrees: the closest point to the origin is q'.
    np.testing.assert_allclose(closest_point_on_axis(params, np.zeros(3)), params.axis_point, atol=1e-12)


@SETTINGS
@given(regime_and_twist(rotating=True))
def test_screw_parameters_round_trip_from_twist(rt) -> None:
    """Any rotating twist -> axis -> normalised twist == xi / |omega| (relative 1e-9)."""
    _, xi = rt
    params = screw_parameters_from_twist(xi)
    assert params.joint_type is JointType.REVOLUTE
    n = np.linalg.norm(xi[:3])
    np.testing.assert_allclose(
        twist_from_screw_parameters(params), xi / n, rtol=0.0, atol=1e-9 * max(1.0, np.abs(xi / n).max())
    )


@SETTINGS
@given(unit_vectors(), st.floats(1e-3, 10.0))
def test_screw_parameters_round_trip_prismatic(d, speed) -> None:
    """[0, v]: prismatic, infinite pitch, no point; back to [0, v / |v|] (atol 1e-15)."""
    xi = np.r_[np.zeros(3), d * speed]
    params = screw_parameters_from_twist(xi)
    assert params.joint_type is JointType.PRISMATIC
    assert params.axis_point is None and math.isinf(params.pitch)
    np.testing.assert_allclose(params.axis_direction, d, atol=1e-15)
    np.testing.assert_allclose(twist_from_screw_parameters(params), np.r_[np.zeros(3), d], atol=1e-15)
    assert closest_point_on_axis(params, np.ones(3)) is None


def test_screw_parameters_of_zero_twist_raise() -> None:
    with pytest.raises(ValueError):
        screw_parameters_from_twist(np.zeros(6))


# ---------------------------------------------------------------------------------------------------
# Normalisation and joint types
# ---------------------------------------------------------------------------------------------------


@SETTINGS
@given(regime_and_twist(rotating=True))
def test_normalize_twist_revolute(rt) -> None:
    """|omega_n| == 1, scale == |omega| and xi == scale * xi_n (relative 1e-14)."""
    _, xi = rt
    for joint_type in ("revolute", JointType.REVOLUTE, None):
        xi_n, scale = normalize_twist(xi, joint_type)
        np.testing.assert_allclose(np.linalg.norm(xi_n[:3]), 1.0, rtol=1e-14)
        np.testing.assert_allclose(scale, np.linalg.norm(xi[:3]), rtol=1e-14)
        np.testing.assert_allclose(scale * xi_n, xi, rtol=1e-14, atol=SUBNORMAL_ATOL)


@SETTINGS
@given(regime_and_twist())
def test_normalize_twist_prismatic(rt) -> None:
    """omega_n == 0, |v_n| == 1, scale == |v|; with omega == 0 also xi == scale * xi_n (relative 1e-14).

    Forcing "prismatic" on a rotating twist drops omega (documented), so only v == scale * v_n then.
    """
    _, xi = rt
    pure = np.r_[np.zeros(3), xi[3:]]
    for twist, joint_type in ((pure, None), (pure, "prismatic"), (xi, JointType.PRISMATIC)):
        if not np.any(twist[3:]):
            continue
        xi_n, scale = normalize_twist(twist, joint_type)
        assert np.array_equal(xi_n[:3], np.zeros(3))
        np.testing.assert_allclose(np.linalg.norm(xi_n[3:]), 1.0, rtol=1e-14)
        np.testing.assert_allclose(scale, np.linalg.norm(twist[3:]), rtol=1e-14)
        np.testing.assert_allclose(scale * xi_n[3:], twist[3:], rtol=1e-14, atol=SUBNORMAL_ATOL)
        if twist is pure:
            np.testing.assert_allclose(scale * xi_n, pure, rtol=1e-14, atol=SUBNORMAL_ATOL)


def test_normalize_twist_errors() -> None:
    with pytest.raises(ValueError):
        normalize_twist(np.array([0.0, 0.0, 0.0, 1.0, 2.0, 3.0]), "revolute")
    with pytest.raises(ValueError):
        normalize_twist(np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), "prismatic")
    with pytest.raises(ValueError):
        normalize_twist(np.zeros(6))  # read off as prismatic, and v == 0
    with pytest.raises(ValueError):
        normalize_twist(np.ones(6), "rigid")


@st.composite
def unit_twists_with_omega_norm(draw, omega_norm: float) -> np.ndarray:
    v_norm = math.sqrt(1.0 - omega_norm**2)
    return np.r_[draw(unit_vectors()) * omega_norm, draw(unit_vectors()) * v_norm]


@SETTINGS
@given(unit_twists_with_omega_norm(0.005), st.floats(1e-3, 1e3))
def test_paper_joint_type_prismatic(xi, scale) -> None:
    """|omega| = 0.005 of a unit twist is below the 0.01 threshold, at any overall scale."""
    assert 0.005 < PAPER_PRISMATIC_OMEGA_THRESHOLD
    np.testing.assert_allclose(np.linalg.norm(xi), 1.0, rtol=1e-12)
    assert paper_joint_type(xi) is JointType.PRISMATIC
    assert paper_joint_type(xi * scale) is JointType.PRISMATIC


@SETTINGS
@given(unit_twists_with_omega_norm(0.02), st.floats(1e-3, 1e3))
def test_paper_joint_type_revolute(xi, scale) -> None:
    assert paper_joint_type(xi) is JointType.REVOLUTE
    assert paper_joint_type(xi * scale) is JointType.REVOLUTE


def test_paper_joint_type_zero_is_rigid() -> None:
    assert paper_joint_type(np.zeros(6)) is JointType.RIGID


# ---------------------------------------------------------------------------------------------------
# Joint -> twist
# ---------------------------------------------------------------------------------------------------


@SETTINGS
@given(_vec3.filter(lambda a: np.linalg.norm(a) > 0.1), _vec3, st.floats(-5.0, 5.0))
def test_twist_from_joint_revolute_axis_is_fixed(direction, q, t) -> None:
    """Every point of the hinge axis has zero velocity (atol 1e-12); |omega| = 1; omega . v = 0."""
    q = q * 3.0
    xi = twist_from_joint("revolute", direction, q)
    s = direction / np.linalg.norm(direction)
    np.testing.assert_allclose(xi[:3], s, atol=1e-15)
    np.testing.assert_allclose(point_velocity(xi, q), np.zeros(3), atol=1e-12)
    np.testing.assert_allclose(point_velocity(xi, q + t * s), np.zeros(3), atol=1e-12)
    np.testing.assert_allclose(xi[:3] @ xi[3:], 0.0, atol=1e-12)
    # The axis points are also fixed by the finite motion.
    np.testing.assert_allclose(exp_twist(xi, 1.3).transformFrom(q), q, atol=1e-12)


@SETTINGS
@given(_vec3.filter(lambda a: np.linalg.norm(a) > 0.1), _vec3)
def test_twist_from_joint_prismatic(direction, p) -> None:
    """[0, d/|d|]: every point moves with the unit direction (atol 1e-15)."""
    xi = twist_from_joint(JointType.PRISMATIC, direction)
    d = direction / np.linalg.norm(direction)
    np.testing.assert_allclose(xi, np.r_[np.zeros(3), d], atol=1e-15)
    np.testing.assert_allclose(point_velocity(xi, p), d, atol=1e-15)


def test_twist_from_joint_errors() -> None:
    with pytest.raises(ValueError):
        twist_from_joint("revolute", [0.0, 0.0, 1.0])
    with pytest.raises(ValueError):
        twist_from_joint(JointType.REVOLUTE, [0.0, 0.0, 1.0], None)
    with pytest.raises(ValueError):
        twist_from_joint("rigid", [0.0, 0.0, 1.0])
    with pytest.raises(ValueError):
        twist_from_joint("hinge", [0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
