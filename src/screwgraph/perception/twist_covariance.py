"""The covariance of a fitted twist: the sandwich covariance of its flow residuals, through the normalisation.

The paper fixes ``sigma = 1e-3``. Here the covariance is the sandwich covariance of the Huber estimate of the
chosen joint model at the fitted twist (the 5 revolute parameters, or the general rigid field for a prismatic
joint, whose ``omega`` block says how well the flow rules a rotation out; the least-squares sandwich at the
two-plane twist, which is no Huber estimate), propagated through the twist's normalisation into the camera
frame. The sandwich, unlike ``(J^T W J)^-1 sigma^2``, stays calibrated when the flow's errors grow with the
flow and lie across it, as a network's do. :func:`~screwgraph.perception.affordance_prior.prior_from_flow`
adds a floor in the world frame for what independent-error models miss.
"""

from __future__ import annotations

import numpy as np

from screwgraph.perception.flow_fit_problem import FlowFitProblem
from screwgraph.perception.rigid_flow_field import huber_weights, normal_matrix, revolute_jacobian, rigid_design
from screwgraph.screw import JointType, skew


def normalised_twist_with_covariance(problem: FlowFitProblem, x: np.ndarray, joint_type: JointType, residual, cfg,
                                     huber: bool):
    """The normalised camera-frame twist and its covariance ``G M C M^T G^T``.

    ``C`` is the covariance of the fitted (centred) twist: for a revolute joint ``D (J^T W J)^-1 D^T
    sigma^2`` with ``J`` the Jacobian of the 5 revolute parameters (``omega`` and the axis point's two
    free coordinates) and ``D`` their Jacobian into the twist; for a prismatic one the general model's
    ``(A^T W A)^-1 sigma^2``, whose ``omega`` block says how well the flow rules out a rotation. ``M``
    moves the twist from the centred frame to the camera frame (``v = v' + c x omega``) and ``G`` is the
    Jacobian of the normalisation (``x / |omega|``, or ``[0, v / |v|]``).
    """
    revolute = joint_type is JointType.REVOLUTE
    if revolute:
        omega = x[:3]
        q = np.cross(omega, x[3:]) / (omega @ omega)
        J, E = revolute_jacobian(problem.points, omega, q)
        D = np.zeros((6, 5))
        D[:3, :3], D[3:, :3], D[3:, 3:] = np.eye(3), skew(q), -skew(omega) @ E
        cov = D @ _sandwich(J, residual, problem.weights, cfg, huber) @ D.T
    else:
        cov = _sandwich(rigid_design(problem.points), residual, problem.weights, cfg, huber)
    M = np.eye(6)
    M[3:, :3] = skew(problem.centroid)
    xi, G = _normalisation(M @ x, revolute)
    cov_cam = G @ M @ cov @ M.T @ G.T
    return xi, 0.5 * (cov_cam + cov_cam.T)


def _sandwich(J: np.ndarray, residual: np.ndarray, prior_weights: np.ndarray, cfg, huber: bool) -> np.ndarray:
    """Covariance of an M-estimate, ``B^-1 (sum_i psi_i psi_i^T) B^-1`` (the sandwich).

    For the Huber estimate (``huber``), with ``rho`` the Huber loss of the residual norm and ``w_i`` the
    Huber weight: ``psi_i = w_i J_i^T r_i`` and ``B = sum_i J_i^T H_i J_i`` with ``H_i = d^2 rho / d r^2``,
    ``I`` inside the threshold and ``(k s / |r_i|)(I - r_i r_i^T / |r_i|^2)`` beyond it. Otherwise (the
    two-plane twist is no Huber estimate) the least-squares sandwich, ``w_i = 1`` and ``H_i = I``. Unlike
    ``(J^T W J)^-1 sigma^2`` it holds when the flow's errors differ from point to point and from
    direction to direction (a network's errors do: they grow with the flow and lie mostly across it).
    Scaled by ``n / (n - k)`` for the ``k`` parameters; times the prior weights throughout.
    """
    robust = huber_weights(residual, cfg)[0] if huber else np.ones(len(residual))
    outside = robust < 1.0
    bread = normal_matrix(J, prior_weights * np.where(outside, robust, 1.0))
    if outside.any():
        r_unit = residual / np.maximum(np.linalg.norm(residual, axis=1, keepdims=True), 1e-300)
        Jr = np.einsum("nki,nk->ni", J, r_unit)
        bread -= (Jr * (prior_weights * robust * outside)[:, None]).T @ Jr
    g = np.einsum("n,nki,nk->ni", prior_weights * robust, J, residual)
    n, k = 3 * len(residual), J.shape[2]
    bread_inv = np.linalg.pinv(bread)
    return bread_inv @ (g.T @ g) @ bread_inv * n / max(n - k, 1)


def _normalisation(x: np.ndarray, revolute: bool) -> tuple[np.ndarray, np.ndarray]:
    """The normal form of the twist ``x`` and the Jacobian ``G`` of the map into it."""
    if revolute:
        scale = float(np.linalg.norm(x[:3]))
        xi = x / scale
        return xi, (np.eye(6) - np.outer(xi, np.concatenate([xi[:3], np.zeros(3)]))) / scale
    scale = float(np.linalg.norm(x[3:]))
    xi = np.concatenate([np.zeros(3), x[3:] / scale])
    G = np.zeros((6, 6))
    G[:3, :3] = np.eye(3) / scale
    G[3:, 3:] = (np.eye(3) - np.outer(xi[3:], xi[3:])) / scale
    return xi, G
