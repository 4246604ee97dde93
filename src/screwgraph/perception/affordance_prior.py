"""The affordance prior ``xi_tilde``: a twist, with a covariance, fitted to a part's points and their flow.

Usage::

    part = segment_click(frame, u, v)
    cloud = masked_cloud(frame, part.mask)
    flow_cam = network(cloud.points_cam)            # (N, 3) articulation flow, camera frame
    fit = prior_from_flow(cloud.points_cam, flow_cam, frame.T_world_cam, part.grasp_point_cam)
    prior = fit.to_twist_prior()                    # a TwistPrior in the world frame, for the estimator

The flow's overall scale does not matter (it is divided by its longest vector), but the ratios between
points do: a door's flow grows from 0 at the hinge to its largest at the far edge, and that growth is
what locates the hinge. Flow normalised per point to unit length cannot locate a hinge in a flat panel.

Methods (:data:`METHODS`):

* ``linear``: a robust linear screw fit. Each point's flow is modelled as the velocity of a rigid body,
  ``f_i = omega x p_i + v = [-[p_i]x  I] [omega; v]``, solved by iteratively re-weighted least squares
  with Huber weights (points standing off the panel plane, such as the handle, start down-weighted).
  Two joint models are then fitted, revolute (pitch 0: ``f_i = omega x (p_i - q)``, refined by
  re-weighted Gauss-Newton from the general fit) and prismatic (``f_i = v``, a robust mean), and the one
  with the smaller BIC, ``n ln(cost / n + floor^2) + k ln n`` with ``k`` = 5 or 3 parameters, is chosen;
  a hinge more than ``max_axis_distance_sizes`` part sizes from the part is not a candidate.
* ``two_plane``: the paper's method. A plane is fitted to the points and another to the points moved
  along their flow by ``two_plane_step_m``; planes that are near-parallel (within three standard errors
  of the second plane's tilt, or meeting more than ``max_axis_distance_sizes`` part sizes away) mean a
  prismatic joint along the mean flow, otherwise the planes' intersection is the hinge. That line lies
  in the plane of the points, so a hinge behind the panel's face comes out a panel thickness off.

Both results are oriented so that ``+theta`` moves the grasp point along the flow next to it. The default
is :data:`DEFAULT_METHOD` (``two_plane``), the better of the two on a network's flow; the linear fit is
exact on ground-truth flow and locates a hinge that is behind the panel's face, but on a network's flow of a
door, which mixes in some of a sliding door's sideways flow, it puts the hinge too far out (in-plane flow
does not tilt the two-plane method's second plane).

Covariance (the paper fixes ``sigma = 1e-3``): the sandwich covariance of the Huber estimate of the
chosen joint model at the fitted twist (the 5 revolute parameters, or the general rigid field for a
prismatic joint, whose ``omega`` block says how well the flow rules a rotation out; the least-squares
sandwich at the two-plane twist, which is no Huber estimate), propagated through
the twist's normalisation and into the world frame, plus ``sigma_floor^2 I``. The sandwich, unlike
``(J^T W J)^-1 sigma^2``, stays calibrated when the flow's errors grow with the flow and lie across it, as
a network's do (with 20 deg of noise per vector its standard deviations match the spread of repeated
fits within about 20%); the floor stands for what independent-error models miss, since neighbouring flow
vectors of a network are not independent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from screwgraph.errors import InputError
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.perception import PerceptionError
from screwgraph.perception.point_cloud import fit_plane
from screwgraph.screw import JointType, skew

METHODS = ("linear", "two_plane")
#: The default method: the one that did better on network flow of unseen cabinets (``screwgraph experiment
#: vision``, docs/perception.md: more priors with the whole motion right, a smaller median axis error and a
#: hinge 6-7 cm instead of 11-21 cm from the true one at the grasp point), and about 8x faster.
DEFAULT_METHOD = "two_plane"
_CONVERGED = 1e-9  # re-weighting stops when no parameter moves by more than this (flow units)


@dataclass(frozen=True)
class AffordanceFitConfig:
    """Tuning of :func:`prior_from_flow`; flow residuals are in units of the longest flow vector."""

    huber_k: float = 1.5  #: Huber threshold, in robust residual stds
    iterations: int = 15  #: at most this many re-weighting iterations
    off_plane_m: float = 0.01  #: points farther than this from the part's plane (a handle) ...
    off_plane_weight: float = 0.25  #: ... start with this weight
    flow_floor: float = 0.01  #: residual floor in the BIC: flow errors below this are not told apart
    max_effective_points: int = 200  #: the BIC counts at most this many independent points
    sigma_floor: float = 0.01  #: added to every std of the normalised twist's covariance (world frame)
    two_plane_step_m: float = 0.05  #: how far the longest flow vector moves its point (two-plane method)
    #: a hinge farther than this many part sizes (the part's diameter) from its centre is taken for a
    #: prismatic joint: its first motion cannot be told from a translation
    max_axis_distance_sizes: float = 2.0


@dataclass(frozen=True)
class AffordanceFit:
    """A fitted twist prior: normalised twists (``|omega| = 1``, or ``omega = 0, |v| = 1``) and covariances."""

    method: str
    joint_type: JointType
    twist_cam: np.ndarray  # (6,) [omega, v]
    twist_world: np.ndarray  # (6,)
    covariance_cam: np.ndarray  # (6, 6)
    covariance_world: np.ndarray  # (6, 6)
    residual_rms: float  # weighted RMS flow residual, in units of the longest flow vector
    n_points: int
    bic: dict[str, float] = field(default_factory=dict)  # per joint model (linear method only)

    def to_twist_prior(self, source: str = "vision") -> TwistPrior:
        return TwistPrior(self.twist_world.copy(), self.covariance_world.copy(), source)


@dataclass(frozen=True)
class _Problem:
    """Centred points (``p - centroid``), flow scaled to a longest vector of 1, and prior weights."""

    points: np.ndarray
    flow: np.ndarray
    weights: np.ndarray
    centroid: np.ndarray
    grasp: np.ndarray  # the grasp point, centred


def prior_from_flow(points_cam, flow_cam, T_world_cam, grasp_point_cam, method: str = DEFAULT_METHOD,
                    config: AffordanceFitConfig | None = None) -> AffordanceFit:
    """Fit a twist prior to ``(N, 3)`` points and their flow (camera frame); see the module docstring."""
    if method not in METHODS:
        raise InputError(f"unknown affordance fit method {method!r}; use one of {', '.join(METHODS)}")
    cfg = config or AffordanceFitConfig()
    T_world_cam = np.asarray(T_world_cam, dtype=float)
    R = T_world_cam[:3, :3] if T_world_cam.shape == (4, 4) else np.zeros((3, 3))
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise InputError("T_world_cam must be a 4x4 rigid transform")
    problem = _problem(points_cam, flow_cam, grasp_point_cam, cfg)
    if method == "linear":
        joint_type, x, weights, bic = _linear_fit(problem, cfg)
    else:
        (joint_type, x, weights), bic = _two_plane_fit(problem, cfg), {}
    x = _orient(problem, x)
    residual = problem.flow - _velocities(x, problem.points)
    rms = float(np.sqrt(np.sum(weights * np.sum(residual**2, 1)) / np.sum(weights)))
    twist_cam, cov_cam = _normalised_with_covariance(problem, x, joint_type, residual, cfg, method == "linear")
    Ad = gtsam.Pose3(T_world_cam).AdjointMap()
    cov_world = Ad @ cov_cam @ Ad.T + cfg.sigma_floor**2 * np.eye(6)
    cov_world = 0.5 * (cov_world + cov_world.T)
    Ad_inv = np.linalg.inv(Ad)
    cov_cam = Ad_inv @ cov_world @ Ad_inv.T
    return AffordanceFit(method, joint_type, twist_cam, Ad @ twist_cam, 0.5 * (cov_cam + cov_cam.T), cov_world,
                         rms, len(problem.points), bic)


def _problem(points_cam, flow_cam, grasp_point_cam, cfg) -> _Problem:
    p = np.asarray(points_cam, dtype=float)
    f = np.asarray(flow_cam, dtype=float)
    g = np.asarray(grasp_point_cam, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or f.shape != p.shape or g.shape != (3,):
        raise InputError(f"points_cam and flow_cam must both be (N, 3) and grasp_point_cam (3,); got "
                         f"{p.shape}, {f.shape} and {g.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(f)) and np.all(np.isfinite(g))):
        raise InputError("points, flow and grasp point must be finite")
    if len(p) < 10:
        raise PerceptionError(f"an affordance fit needs at least 10 points with flow, got {len(p)}")
    longest = float(np.linalg.norm(f, axis=1).max())
    if longest <= 0.0:
        raise PerceptionError("the flow is zero at every point: no motion to fit a joint to")
    centroid = p.mean(0)
    plane = fit_plane(p, inlier_m=cfg.off_plane_m / 2)
    weights = np.where(np.abs(plane.signed_distance(p)) > cfg.off_plane_m, cfg.off_plane_weight, 1.0)
    return _Problem(p - centroid, f / longest, weights, centroid, g - centroid)


def _size(problem: _Problem) -> float:
    """The part's diameter: twice the largest distance of a point from the centroid."""
    return 2.0 * float(np.max(np.linalg.norm(problem.points, axis=1)))


def _velocities(x: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``omega x p + v`` for each row ``p``."""
    return np.cross(x[:3], points) + x[3:]


def _huber_weights(residual: np.ndarray, cfg) -> tuple[np.ndarray, float]:
    """Huber weights of per-point residual vectors, and the robust residual scale they use."""
    r = np.linalg.norm(residual, axis=1)
    scale = max(float(np.median(r)) / 1.54, 1e-12)  # the median of a 3-D Gaussian's norm is 1.54 sigma
    return np.minimum(1.0, cfg.huber_k * scale / np.maximum(r, 1e-300)), scale


def _design(points: np.ndarray) -> np.ndarray:
    """The ``(N, 3, 6)`` stack of ``[-[p]x  I]``: the flow of point ``p`` is ``A @ [omega; v]``."""
    A = np.zeros((len(points), 3, 6))
    A[:, :, :3] = -_skews(points)
    A[:, :, 3:] = np.eye(3)
    return A


def _skews(p: np.ndarray) -> np.ndarray:
    """The ``(N, 3, 3)`` stack of ``[p]x``."""
    out = np.zeros((len(p), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -p[:, 2], p[:, 1], -p[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = p[:, 2], -p[:, 1], p[:, 0]
    return out


def _general_fit(problem: _Problem, cfg) -> tuple[np.ndarray, np.ndarray, float]:
    """IRLS fit of the general rigid velocity field; returns the twist, the weights and the noise scale."""
    A, b = _design(problem.points), problem.flow
    w, x = problem.weights.copy(), np.zeros(6)
    for _ in range(cfg.iterations):
        x, x_before = _solve_weighted(A, b, w), x
        robust, scale = _huber_weights(b - A @ x, cfg)
        w = problem.weights * robust
        if np.abs(x - x_before).max() < _CONVERGED:
            break
    return x, w, scale


def _normal_matrix(A: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``sum_i w_i A_i^T A_i`` for an ``(N, 3, k)`` stack of ``A_i``."""
    flat = A.reshape(-1, A.shape[2])
    return (flat * np.repeat(w, 3)[:, None]).T @ flat


def _solve_weighted(A: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``argmin_x sum_i w_i |b_i - A_i x|^2``."""
    flat = A.reshape(-1, A.shape[2])
    rhs = (flat * np.repeat(w, 3)[:, None]).T @ b.reshape(-1)
    return np.linalg.lstsq(_normal_matrix(A, w), rhs, rcond=None)[0]


def _revolute_fit(problem: _Problem, x0: np.ndarray, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Re-weighted Gauss-Newton on ``f_i = omega x (p_i - q)``, ``q`` moving normal to ``omega``."""
    omega = x0[:3].copy()
    q = np.cross(omega, x0[3:]) / (omega @ omega)  # the general fit's axis point nearest the centroid
    p, b, w = problem.points, problem.flow, problem.weights.copy()
    for _ in range(cfg.iterations):
        J, E = _revolute_jacobian(p, omega, q)
        step = -_solve_weighted(J, b - np.cross(omega, p - q), w)
        omega, q = omega + step[:3], q + E @ step[3:]
        w = problem.weights * _huber_weights(b - np.cross(omega, p - q), cfg)[0]
        if np.abs(step).max() < _CONVERGED:
            break
    return np.concatenate([omega, -np.cross(omega, q)]), w


def _revolute_jacobian(points: np.ndarray, omega: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``d r_i / d(omega, y)`` of ``r_i = f_i - omega x (p_i - q)`` with ``q = q0 + E y``, and ``E``.

    ``d r / d omega = [p - q]x`` and ``d r / d y = [omega]x E``, where the columns of ``E`` (3, 2) are
    normal to ``omega``, so that ``q`` only moves off the axis.
    """
    E = np.linalg.svd(omega[None])[2][1:].T
    J = np.concatenate([_skews(points - q), np.broadcast_to(skew(omega) @ E, (len(points), 3, 2))], axis=2)
    return J, E


def _prismatic_fit(problem: _Problem, cfg) -> tuple[np.ndarray, np.ndarray]:
    """Robust (Huber IRLS) mean of the flow: ``f_i = v``."""
    w, v = problem.weights.copy(), np.zeros(3)
    for _ in range(cfg.iterations):
        v, v_before = (w[:, None] * problem.flow).sum(0) / w.sum(), v
        w = problem.weights * _huber_weights(problem.flow - v, cfg)[0]
        if np.abs(v - v_before).max() < _CONVERGED:
            break
    return np.concatenate([np.zeros(3), v]), w


def _linear_fit(problem: _Problem, cfg):
    """General fit, then revolute and prismatic fits; the joint model with the smaller BIC wins."""
    x_general, _, scale = _general_fit(problem, cfg)
    scale = max(scale, cfg.flow_floor)
    models = {JointType.PRISMATIC: (_prismatic_fit(problem, cfg), 3)}
    if np.linalg.norm(x_general[:3]) > 1e-9:
        x, w = _revolute_fit(problem, x_general, cfg)
        axis_distance = np.linalg.norm(np.cross(x[:3], x[3:])) / (x[:3] @ x[:3])
        if axis_distance < cfg.max_axis_distance_sizes * _size(problem):
            models[JointType.REVOLUTE] = ((x, w), 5)
    bic = {t.value: _bic(problem, x, k, scale, cfg) for t, ((x, _), k) in models.items()}
    best = min(models, key=lambda t: bic[t.value])
    (x, w), _ = models[best]
    return best, x, w, bic


def _bic(problem: _Problem, x: np.ndarray, k: int, scale: float, cfg) -> float:
    """``n ln(cost / n + floor^2) + k ln n``, the cost being the Huber cost scaled like a sum of squares.

    ``n`` counts at most ``max_effective_points`` points (three observations each): a network's errors
    at neighbouring points are alike, and with every point counted a revolute fit would beat the
    prismatic one on the slightest systematic fanning of a drawer's flow.
    """
    n = 3 * min(len(problem.points), cfg.max_effective_points)
    r = np.linalg.norm(problem.flow - _velocities(x, problem.points), axis=1) / scale
    huber = np.where(r <= cfg.huber_k, 0.5 * r**2, cfg.huber_k * (r - 0.5 * cfg.huber_k))
    cost_per_point = 2.0 * scale**2 * np.sum(problem.weights * huber) / np.sum(problem.weights)
    return float(n * np.log(cost_per_point / 3.0 + cfg.flow_floor**2) + k * np.log(n))


def _two_plane_fit(problem: _Problem, cfg):
    """The paper's method: planes through the points and through the points moved along their flow."""
    step = cfg.two_plane_step_m
    before = fit_plane(problem.points, problem.weights, inlier_m=cfg.off_plane_m / 2)
    # The moved points keep the weights of their originals: the flow's noise is not the plane's outliers.
    moved = problem.points + step * problem.flow
    after = fit_plane(moved, before.weights)
    n1, n2 = before.normal, after.normal * np.sign(after.normal @ before.normal)
    axis = np.cross(n1, n2)
    w = before.weights * problem.weights
    # A hinge at distance d turns the plane by about step / d.
    parallel = step / (cfg.max_axis_distance_sizes * _size(problem))
    if np.linalg.norm(axis) < max(parallel, 3.0 * _tilt_std(moved, after, w)):
        v = (w[:, None] * problem.flow).sum(0) / w.sum()
        return JointType.PRISMATIC, np.concatenate([np.zeros(3), v]), w
    s = axis / np.linalg.norm(axis)
    N, offsets = np.stack([n1, n2]), np.array([before.offset, after.offset * np.sign(after.normal @ n2)])
    q = problem.grasp - N.T @ np.linalg.solve(N @ N.T, N @ problem.grasp - offsets)  # nearest the grasp
    unit = np.cross(s, problem.points - q)  # flow of a unit-rate rotation about the axis
    rate = float(np.sum(w * np.sum(unit * problem.flow, 1)) / np.sum(w * np.sum(unit**2, 1)))
    return JointType.REVOLUTE, rate * np.concatenate([s, -np.cross(s, q)]), w


def _tilt_std(points: np.ndarray, plane, weights: np.ndarray) -> float:
    """Standard error (rad) of a fitted plane's normal: residual std / (spread x sqrt(points)).

    The moved points scatter about their plane with the flow's noise, which tilts the second plane by
    about this much even when the two planes are parallel (a drawer or a sliding door).
    """
    w = weights / weights.sum()
    residual = plane.signed_distance(points)
    centred = points - (w[:, None] * points).sum(0)
    spread = float(np.sqrt(np.sum(w * np.sum(centred**2, 1))))
    return float(np.sqrt(np.sum(w * residual**2) * np.sum(w**2))) / spread


def _orient(problem: _Problem, x: np.ndarray) -> np.ndarray:
    """Flip the twist if it moves the grasp point against the flow of the points nearest to it."""
    nearest = np.argsort(np.linalg.norm(problem.points - problem.grasp, axis=1))[:10]
    flow_at_grasp = problem.flow[nearest].mean(0)
    return -x if _velocities(x, problem.grasp[None])[0] @ flow_at_grasp < 0 else x


def _normalised_with_covariance(problem: _Problem, x: np.ndarray, joint_type: JointType, residual, cfg,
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
        J, E = _revolute_jacobian(problem.points, omega, q)
        D = np.zeros((6, 5))
        D[:3, :3], D[3:, :3], D[3:, 3:] = np.eye(3), skew(q), -skew(omega) @ E
        cov = D @ _sandwich(J, residual, problem.weights, cfg, huber) @ D.T
    else:
        cov = _sandwich(_design(problem.points), residual, problem.weights, cfg, huber)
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
    robust = _huber_weights(residual, cfg)[0] if huber else np.ones(len(residual))
    outside = robust < 1.0
    bread = _normal_matrix(J, prior_weights * np.where(outside, robust, 1.0))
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
