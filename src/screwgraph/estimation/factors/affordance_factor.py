"""The affordance (prior) factor: a first guess of the twist, e.g. from vision.

Residual (paper, "Affordance Factor"): ``r = xi - xi_tilde``, with both twists expressed in the
estimator's reference frame B. A prior arrives in the world frame (``xi_tilde_world``); since B is
the first grasp pose up to measurement noise, it is moved into B with the first measured pose:
``xi_tilde_B = Ad(Z_0^-1) xi_tilde_world``, then scaled to the joint model's gauge (see
``gauge_factor``) so that the residual compares like with like.

Its covariance is the prior's own (the paper fixes sigma = 1e-3; any 6x6 covariance may be given).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from screwgraph.errors import InputError
from screwgraph.screw import JointType, normalize_twist, transform_twist


@dataclass(frozen=True)
class TwistPrior:
    """A first guess of the joint: a spatial twist in the world frame and its covariance.

    Attributes:
        twist_world: (6,) ``[omega, v]``; only its direction and sign matter (it is renormalised).
        covariance: (6, 6) covariance of the normalised twist, in the world frame.
        source: a word saying where the guess came from ("vision", "truth", ...), for reports.
    """

    twist_world: np.ndarray
    covariance: np.ndarray
    source: str = "user"

    def __post_init__(self):
        xi = np.asarray(self.twist_world, dtype=float)
        cov = np.asarray(self.covariance, dtype=float)
        if xi.shape != (6,) or not np.all(np.isfinite(xi)) or not np.any(xi):
            raise InputError(f"a twist prior must be a finite, non-zero 6-vector [omega, v]; got {xi!r}")
        if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
            raise InputError(f"a twist prior covariance must be a finite 6x6 matrix; got shape {cov.shape}")
        if not np.allclose(cov, cov.T, atol=1e-12) or np.linalg.eigvalsh(cov).min() <= 0.0:
            raise InputError("a twist prior covariance must be symmetric positive definite")

    @property
    def joint_type(self) -> JointType:
        xi = np.asarray(self.twist_world, dtype=float)
        return JointType.PRISMATIC if np.linalg.norm(xi[:3]) == 0.0 else JointType.REVOLUTE

    @staticmethod
    def isotropic(twist_world, sigma: float, source: str = "user") -> "TwistPrior":
        return TwistPrior(np.asarray(twist_world, dtype=float), np.eye(6) * sigma**2, source)


def prior_in_reference_frame(prior: TwistPrior, T_world_ref: gtsam.Pose3) -> tuple[np.ndarray, np.ndarray]:
    """The prior's twist and covariance in frame ``ref``, in the normal form of its joint type."""
    xi_world, _ = normalize_twist(prior.twist_world, prior.joint_type)
    ad = T_world_ref.inverse().AdjointMap()
    xi_ref = transform_twist(T_world_ref.inverse(), xi_world)
    xi_ref, scale = normalize_twist(xi_ref, prior.joint_type)
    cov_ref = ad @ np.asarray(prior.covariance) @ ad.T / scale**2
    return xi_ref, cov_ref


def affordance_factor(key_xi: int, xi_tilde_ref: np.ndarray, covariance_ref: np.ndarray) -> gtsam.NonlinearFactor:
    """The affordance factor ``xi - xi_tilde`` (a GTSAM vector prior) on the twist."""
    noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(covariance_ref, dtype=float))
    return gtsam.PriorFactorVector(key_xi, np.asarray(xi_tilde_ref, dtype=float), noise)
