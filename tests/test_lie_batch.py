"""Property tests of screwgraph.lie_batch against GTSAM's own Pose3 maps, one stack of twists at a time.

Twists come in the regimes of test_screw (random, near identity at 1e-7, within 1e-4 of a half turn) plus a
``series_edge`` regime with |omega| around ``SMALL_ANGLE`` (1e-2), where the coefficients switch between
their closed forms and their Taylor series. Each example is a stack of 1-8 twists of one regime, so the
element-wise branches are mixed within a stack as they are in a fit.

Tolerances (absolute, on O(1) entries): Exp, the adjoint and the Jacobians agree with GTSAM to 1e-12 (two
double-precision evaluations of the same closed forms; observed 1e-14 at the series edge); near a half turn
Log and ``Jr^-1`` go through coefficients that cancel (GTSAM's own results move by 1e-9 there, see
test_screw), so they are compared at 1e-7 relative to their size.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from screwgraph import lie_batch as lb

SETTINGS = settings(max_examples=60, deadline=None)
ATOL = 1e-12
NEAR_PI_RTOL = 1e-7

_unit = st.tuples(*[st.floats(-1.0, 1.0)] * 3).map(np.array).filter(lambda a: np.linalg.norm(a) > 0.1).map(
    lambda a: a / np.linalg.norm(a))


@st.composite
def twist(draw, regime: str) -> np.ndarray:
    if regime == "random":
        return np.r_[draw(_unit) * draw(st.floats(0.0, 3.0)), draw(_unit) * draw(st.floats(0.0, 3.0))]
    if regime == "near_identity":
        return np.r_[draw(_unit) * draw(st.floats(0.05, 4.0)), draw(_unit) * draw(st.floats(0.05, 4.0))] * 1e-7
    if regime == "series_edge":
        return np.r_[draw(_unit) * draw(st.floats(0.5e-2, 2e-2)), draw(_unit) * draw(st.floats(0.0, 3.0))]
    angle = math.pi - draw(st.floats(1e-9, 1e-4))
    return np.r_[draw(_unit) * angle, draw(_unit) * draw(st.floats(0.0, 3.0))]


REGIMES = ("random", "near_identity", "series_edge", "near_pi")
stacks = st.sampled_from(REGIMES).flatmap(
    lambda r: st.tuples(st.just(r), st.lists(twist(r), min_size=1, max_size=8).map(np.array)))


def _close(a, b, atol: float = ATOL) -> None:
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0.0, atol=atol)


@SETTINGS
@given(stacks)
def test_exp_adjoint_and_right_jacobian_match_gtsam(case) -> None:
    _, xi = case
    R, t = lb.se3_exp(xi)
    J = lb.se3_right_jacobian(xi)
    for k in range(len(xi)):
        T = gtsam.Pose3.Expmap(xi[k])
        _close(R[k], T.rotation().matrix())
        _close(t[k], T.translation())
        _close(J[k], gtsam.Pose3.ExpmapDerivative(xi[k]))
        _close(lb.se3_adjoint(R, t)[k], T.AdjointMap())
        _close(lb.so3_exp(xi[:, :3])[k], gtsam.Rot3.Expmap(xi[k, :3]).matrix())


@SETTINGS
@given(stacks)
def test_log_and_inverse_jacobian_match_gtsam(case) -> None:
    regime, xi = case
    R, t = lb.se3_exp(xi)
    log, J_inv = lb.se3_log_and_right_jacobian_inverse(R, t)
    for k in range(len(xi)):
        T = gtsam.Pose3(gtsam.Rot3(R[k]), t[k])
        expected_log = gtsam.Pose3.Logmap(T)
        expected_J = gtsam.Pose3.LogmapDerivative(expected_log)
        if regime == "near_pi":
            np.testing.assert_allclose(log[k], expected_log, rtol=NEAR_PI_RTOL, atol=NEAR_PI_RTOL)
            np.testing.assert_allclose(J_inv[k], expected_J, rtol=0.0, atol=NEAR_PI_RTOL * np.abs(expected_J).max())
        else:
            _close(log[k], expected_log)
            _close(J_inv[k], expected_J)
            _close(lb.se3_right_jacobian_inverse(log)[k], expected_J)
    _close(lb.se3_log(R, t), log)


@SETTINGS
@given(stacks)
def test_log_inverts_exp_below_a_half_turn(case) -> None:
    regime, xi = case
    if regime == "near_pi":
        return  # Log returns the angle in [0, pi]; the round trip there is covered by the GTSAM comparison
    _close(lb.se3_log(*lb.se3_exp(xi)), xi, atol=1e-11)


@SETTINGS
@given(stacks, stacks)
def test_compose_and_inverse_match_gtsam(a, b) -> None:
    (_, xa), (_, xb) = a, b
    n = min(len(xa), len(xb))
    Ra, ta = lb.se3_exp(xa[:n])
    Rb, tb = lb.se3_exp(xb[:n])
    Rc, tc = lb.se3_compose(Ra, ta, Rb, tb)
    Ri, ti = lb.se3_inverse(Ra, ta)
    for k in range(n):
        Ta, Tb = gtsam.Pose3(gtsam.Rot3(Ra[k]), ta[k]), gtsam.Pose3(gtsam.Rot3(Rb[k]), tb[k])
        _close(Rc[k], Ta.compose(Tb).rotation().matrix()), _close(tc[k], Ta.compose(Tb).translation())
        _close(Ri[k], Ta.inverse().rotation().matrix()), _close(ti[k], Ta.inverse().translation())


def test_quaternions_become_the_rotations_gtsam_builds() -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(20, 4))
    R = lb.rotations_from_quaternions_xyzw(q)
    for k in range(20):
        x, y, z, w = q[k] / np.linalg.norm(q[k])
        _close(R[k], gtsam.Rot3.Quaternion(w, x, y, z).matrix())
