"""The ``linear`` affordance fit: a robust screw fit of the flow, revolute or prismatic chosen by BIC.

Each point's flow is modelled as the velocity of a rigid body,
``f_i = omega x p_i + v = [-[p_i]x  I] [omega; v]``, solved by iteratively re-weighted least squares with
Huber weights (points standing off the panel plane, such as the handle, start down-weighted). Two joint
models are then fitted, revolute (pitch 0: ``f_i = omega x (p_i - q)``, refined by re-weighted Gauss-Newton
from the general fit) and prismatic (``f_i = v``, a robust mean), and the one with the smaller BIC,
``n ln(cost / n + floor^2) + k ln n`` with ``k`` = 5 or 3 parameters, is chosen; a hinge more than
``max_axis_distance_sizes`` part sizes from the part is not a candidate.

The fit is exact on ground-truth flow and locates a hinge that is behind the panel's face, but in-plane flow
(a network's flow of a door that mixes in some of a sliding door's sideways flow) must be explained too and
moves the hinge out. ``cfg`` is an :class:`~screwgraph.perception.affordance_prior.AffordanceFitConfig`.
"""

from __future__ import annotations

import numpy as np

from screwgraph.perception.flow_fit_problem import FlowFitProblem, part_size
from screwgraph.perception.rigid_flow_field import (
    huber_weights,
    revolute_jacobian,
    rigid_design,
    rigid_velocities,
    solve_weighted,
)
from screwgraph.screw import JointType

_CONVERGED = 1e-9  # re-weighting stops when no parameter moves by more than this (flow units)


def linear_screw_fit(problem: FlowFitProblem, cfg) -> tuple[JointType, np.ndarray, np.ndarray, dict[str, float]]:
    """General fit, then revolute and prismatic fits; the joint model with the smaller BIC wins.

    Returns the joint type, its (centred-frame) twist, the final per-point weights and the BIC per joint model.
    """
    x_general, _, scale = _general_fit(problem, cfg)
    scale = max(scale, cfg.flow_floor)
    models = {JointType.PRISMATIC: (_prismatic_fit(problem, cfg), 3)}
    if np.linalg.norm(x_general[:3]) > 1e-9:
        x, w = _revolute_fit(problem, x_general, cfg)
        axis_distance = np.linalg.norm(np.cross(x[:3], x[3:])) / (x[:3] @ x[:3])
        if axis_distance < cfg.max_axis_distance_sizes * part_size(problem):
            models[JointType.REVOLUTE] = ((x, w), 5)
    bic = {t.value: _bic(problem, x, k, scale, cfg) for t, ((x, _), k) in models.items()}
    best = min(models, key=lambda t: bic[t.value])
    (x, w), _ = models[best]
    return best, x, w, bic


def _general_fit(problem: FlowFitProblem, cfg) -> tuple[np.ndarray, np.ndarray, float]:
    """IRLS fit of the general rigid velocity field; returns the twist, the weights and the noise scale."""
    A, b = rigid_design(problem.points), problem.flow
    w, x = problem.weights.copy(), np.zeros(6)
    for _ in range(cfg.iterations):
        x, x_before = solve_weighted(A, b, w), x
        robust, scale = huber_weights(b - A @ x, cfg)
        w = problem.weights * robust
        if np.abs(x - x_before).max() < _CONVERGED:
            break
    return x, w, scale


def _revolute_fit(problem: FlowFitProblem, x0: np.ndarray, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Re-weighted Gauss-Newton on ``f_i = omega x (p_i - q)``, ``q`` moving normal to ``omega``."""
    omega = x0[:3].copy()
    q = np.cross(omega, x0[3:]) / (omega @ omega)  # the general fit's axis point nearest the centroid
    p, b, w = problem.points, problem.flow, problem.weights.copy()
    for _ in range(cfg.iterations):
        J, E = revolute_jacobian(p, omega, q)
        step = -solve_weighted(J, b - np.cross(omega, p - q), w)
        omega, q = omega + step[:3], q + E @ step[3:]
        w = problem.weights * huber_weights(b - np.cross(omega, p - q), cfg)[0]
        if np.abs(step).max() < _CONVERGED:
            break
    return np.concatenate([omega, -np.cross(omega, q)]), w


def _prismatic_fit(problem: FlowFitProblem, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Robust (Huber IRLS) mean of the flow: ``f_i = v``."""
    w, v = problem.weights.copy(), np.zeros(3)
    for _ in range(cfg.iterations):
        v, v_before = (w[:, None] * problem.flow).sum(0) / w.sum(), v
        w = problem.weights * huber_weights(problem.flow - v, cfg)[0]
        if np.abs(v - v_before).max() < _CONVERGED:
            break
    return np.concatenate([np.zeros(3), v]), w


def _bic(problem: FlowFitProblem, x: np.ndarray, k: int, scale: float, cfg) -> float:
    """``n ln(cost / n + floor^2) + k ln n``, the cost being the Huber cost scaled like a sum of squares.

    ``n`` counts at most ``max_effective_points`` points (three observations each): a network's errors
    at neighbouring points are alike, and with every point counted a revolute fit would beat the
    prismatic one on the slightest systematic fanning of a drawer's flow.
    """
    n = 3 * min(len(problem.points), cfg.max_effective_points)
    r = np.linalg.norm(problem.flow - rigid_velocities(x, problem.points), axis=1) / scale
    huber = np.where(r <= cfg.huber_k, 0.5 * r**2, cfg.huber_k * (r - 0.5 * cfg.huber_k))
    cost_per_point = 2.0 * scale**2 * np.sum(problem.weights * huber) / np.sum(problem.weights)
    return float(n * np.log(cost_per_point / 3.0 + cfg.flow_floor**2) + k * np.log(n))
