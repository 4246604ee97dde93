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

Methods (:data:`METHODS`), each in a module of its own, on the problem of
:mod:`~screwgraph.perception.flow_fit_problem`:

* ``linear`` (:mod:`~screwgraph.perception.linear_screw_fit`): a robust linear screw fit of the rigid
  velocity field, revolute or prismatic chosen by BIC;
* ``two_plane`` (:mod:`~screwgraph.perception.two_plane_fit`): the paper's method, the hinge where the
  part's plane and the plane of the points moved along their flow meet, or a prismatic joint when they are
  near-parallel.

Both results are oriented so that ``+theta`` moves the grasp point along the flow next to it. The default
is :data:`DEFAULT_METHOD` (``two_plane``), the better of the two on a network's flow; the linear fit is
exact on ground-truth flow and locates a hinge that is behind the panel's face, but on a network's flow of a
door, which mixes in some of a sliding door's sideways flow, it puts the hinge too far out (in-plane flow
does not tilt the two-plane method's second plane).

Covariance (the paper fixes ``sigma = 1e-3``): the sandwich covariance of the fit's flow residuals
(:mod:`~screwgraph.perception.twist_covariance`), moved into the world frame, plus ``sigma_floor^2 I``. The
floor stands for what independent-error models miss, since neighbouring flow vectors of a network are not
independent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from screwgraph.errors import InputError
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.perception.flow_fit_problem import FlowFitProblem, flow_fit_problem
from screwgraph.perception.linear_screw_fit import linear_screw_fit
from screwgraph.perception.rigid_flow_field import rigid_velocities
from screwgraph.perception.twist_covariance import normalised_twist_with_covariance
from screwgraph.perception.two_plane_fit import two_plane_fit
from screwgraph.screw import JointType

METHODS = ("linear", "two_plane")
#: The default method: the one that did better on network flow of unseen cabinets (``screwgraph experiment
#: vision``; docs/perception.md has the numbers: more priors with the whole motion right, a smaller median
#: axis error and a hinge nearer the true one at the grasp point), and the faster one.
DEFAULT_METHOD = "two_plane"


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
    problem = flow_fit_problem(points_cam, flow_cam, grasp_point_cam, cfg)
    if method == "linear":
        joint_type, x, weights, bic = linear_screw_fit(problem, cfg)
    else:
        (joint_type, x, weights), bic = two_plane_fit(problem, cfg), {}
    x = _orient(problem, x)
    residual = problem.flow - rigid_velocities(x, problem.points)
    rms = float(np.sqrt(np.sum(weights * np.sum(residual**2, 1)) / np.sum(weights)))
    twist_cam, cov_cam = normalised_twist_with_covariance(problem, x, joint_type, residual, cfg, method == "linear")
    Ad = gtsam.Pose3(T_world_cam).AdjointMap()
    cov_world = Ad @ cov_cam @ Ad.T + cfg.sigma_floor**2 * np.eye(6)
    cov_world = 0.5 * (cov_world + cov_world.T)
    Ad_inv = np.linalg.inv(Ad)
    cov_cam = Ad_inv @ cov_world @ Ad_inv.T
    return AffordanceFit(method, joint_type, twist_cam, Ad @ twist_cam, 0.5 * (cov_cam + cov_cam.T), cov_world,
                         rms, len(problem.points), bic)


def _orient(problem: FlowFitProblem, x: np.ndarray) -> np.ndarray:
    """Flip the twist if it moves the grasp point against the flow of the points nearest to it."""
    nearest = np.argsort(np.linalg.norm(problem.points - problem.grasp, axis=1))[:10]
    flow_at_grasp = problem.flow[nearest].mean(0)
    return -x if rigid_velocities(x, problem.grasp[None])[0] @ flow_at_grasp < 0 else x
