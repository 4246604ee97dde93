"""The articulation and kinematic factors of many measurements in one factor, part poses and angles eliminated.

The paper's graph gives each measurement ``Z_k`` a part pose ``T_world_A_k`` (kinematic factor, sigma of the
sensor) and an angle ``theta_k`` (articulation factor, a tenth of that sigma). Both are local to one
measurement, so they can be eliminated before the solver sees them (variable projection; Golub and Pereyra
1973, Kaufman 1975):

* ``T_world_A_k`` is pinned to the model's pose ``M_k = T_world_B Exp(xi theta_k)`` by the tight articulation
  factor; eliminating it leaves one residual per measurement, ``r_k = Log(Z_k^-1 M_k)`` (a pose) or
  ``r_k = t(M_k) - z_k`` (a position), with the two sigmas added in quadrature,
  ``sigma * sqrt(1 + model_sigma_ratio^2)``;
* ``theta_k`` (k >= 1; ``theta_0 = 0`` fixes where angles are measured from) is, for given ``xi`` and
  ``T_world_B``, the minimiser of ``|W r_k(theta)|`` (``W`` the whitening). The robust kernel is monotone in
  ``|W r_k|``, so it does not move that minimiser. It is found by Gauss-Newton in theta, all measurements at
  once, warm-started from the previous call.

The factor's residual is the stack of the robust whitened ``e_k = s(|w_k|) w_k``, ``w_k = W r_k(theta_k*)``,
with ``s(x) = sqrt(2 rho(x)) / x`` for GTSAM's Huber ``rho`` (so the factor's error ``0.5 |e|^2`` equals
the robust cost ``sum rho(|w_k|)``; ``s = 1`` for inliers). Its keys are the joint parameters and
``T_world_B``, nothing else: one Python call evaluates every measurement.

Jacobians (right perturbations; ``u = xi theta``, ``Jr`` the right Jacobian of Exp, ``Jr^-1(r)`` that of
Log). ``M <- M Exp(eta)`` with ``eta = Ad(Exp(-u)) delta_B + Jr(u) (theta d xi + xi d theta)``
(``Jr(u) xi = xi``); ``dr/d eta`` is ``Jr^-1(r)`` for a pose and ``[0, R_M]`` for a position. With
``j_k = W dr_k/d theta`` and ``G_k = W dr_k/d(xi, delta_B)``, the angle's elimination gives the projected
Jacobian ``(I - j j^T / j^T j) G`` (Kaufman's form: exact at the optimum angle up to the second-order
term of Gauss-Newton, and the Schur complement GTSAM would form by eliminating ``theta_k`` itself). The
robust kernel's Jacobian ``s (I - w^ w^T) + (k / f) w^ w^T`` (``f = x s``, ``w^ = w / x``, for
``x > k``) is applied last. The tests compare them with central differences of the residual.
"""

from __future__ import annotations

import copy

import gtsam
import numpy as np

from screwgraph import lie_batch as lb
from screwgraph.estimation.chi_square import chi2_quantile
from screwgraph.estimation.factors.kinematic_factor import HUBER_INLIER_QUANTILE
from screwgraph.estimation.joint_parameters import twist_and_jacobian
from screwgraph.noise_profile import MeasurementNoise
from screwgraph.screw import JointType
from screwgraph.trajectory import Trajectory

#: Gauss-Newton steps of the angles per evaluation, at most (2-3 are taken from a warm start).
ANGLE_ITERATIONS = 12
#: The angles have converged when a further step could lower no measurement's cost (0.5 |w|^2) by more than
#: this, plus ``ANGLE_RELATIVE_TOLERANCE`` of |w|^2 (a measurement far off the model, as a door's under the
#: prismatic model, converges only linearly and needs no more digits than the comparison of models uses).
ANGLE_TOLERANCE = 1e-18
ANGLE_RELATIVE_TOLERANCE = 1e-14
#: The same for one new measurement of the online estimator (:meth:`ProjectedArticulation.rows`): a cost
#: within 1e-9 of its minimum is absorbed as it is (the type choice compares costs to about 0.1), which
#: saves the third evaluation that the tighter tolerance takes after a warm-started step.
ROW_ANGLE_TOLERANCE = 1e-9
#: The largest angle step, in units of ``1 / |xi|`` (half a radian about a hinge, 0.5 m along a slide).
MAX_ANGLE_STEP = 0.5


class ProjectedArticulation:
    """The measurements of one trajectory as one factor on (joint parameters, ``T_world_B``).

    ``thetas`` (length N, ``thetas[0] == 0``) start the angles; :attr:`thetas` holds the latest optimum.
    """

    def __init__(self, model: JointType, trajectory: Trajectory, noise: MeasurementNoise, robust: bool,
                 model_sigma_ratio: float, thetas: np.ndarray):
        self.model = model
        self.position_only = not trajectory.has_orientation
        self.p_world = np.asarray(trajectory.positions_world, dtype=float)
        if self.position_only:
            sigmas = np.full(3, noise.sigma_position_m)
            self.R_z_world = None
        else:
            sigmas = np.r_[noise.rotation_sigmas_rad, np.full(3, noise.sigma_position_m)]
            self.R_z_world = np.swapaxes(lb.rotations_from_quaternions_xyzw(trajectory.quaternions_xyzw), -1, -2)
        self.inv_sigma = 1.0 / (sigmas * np.sqrt(1.0 + model_sigma_ratio**2))
        self.huber = float(np.sqrt(chi2_quantile(HUBER_INLIER_QUANTILE, sigmas.size))) if robust else None
        self.thetas = np.asarray(thetas, dtype=float).copy()
        self.thetas[0] = 0.0
        self.obs_dim = sigmas.size
        #: Whether row 0 is measurement 0, whose angle is fixed at zero (False for :meth:`rows`).
        self.first_fixed = True
        #: The angles' absolute tolerance (see ``ANGLE_TOLERANCE``; :meth:`rows` use ``ROW_ANGLE_TOLERANCE``).
        self.angle_tolerance = ANGLE_TOLERANCE
        self._last = None  # (the arguments, the result) of the latest angle solve

    def __len__(self) -> int:
        return self.p_world.shape[0]

    def starting_at(self, thetas: np.ndarray, model: JointType | None = None) -> "ProjectedArticulation":
        """The same measurements (their arrays shared, not rebuilt) with the angles started at ``thetas``, as a
        factor of ``model``'s parameters (default: this one's model)."""
        other = copy.copy(self)
        if model is not None:
            other.model = model
        other.thetas = np.asarray(thetas, dtype=float).copy()
        other.thetas[0] = 0.0
        other._last = None
        return other

    def rows(self, p_world: np.ndarray, R_z_world: np.ndarray | None, thetas: np.ndarray) -> "ProjectedArticulation":
        """Measurements of the same kind and noise as these (``p_world`` (S, 3), the transposed measured
        rotations ``R_z_world`` (S, 3, 3) or None), none with a fixed angle: the online estimator evaluates one
        new measurement under S states at once, each row with its own twist and ``T_world_B``."""
        other = copy.copy(self)
        other.p_world, other.R_z_world = p_world, R_z_world
        other.thetas = np.asarray(thetas, dtype=float).copy()
        other.first_fixed = False
        other.angle_tolerance = ROW_ANGLE_TOLERANCE
        other._last = None
        return other

    # -- the residual of every measurement at given angles ------------------------------------------------
    def _whitened(self, xi, R_B, t_B, thetas):
        """``w`` (N, d) and ``j = dw/d theta`` (N, d) at ``thetas``, and what the Jacobians reuse.

        ``xi`` (6,) and ``T_world_B`` (``R_B`` (3, 3), ``t_B`` (3,)) are shared by every row, or given per row
        ((N, 6), (N, 3, 3), (N, 3)).
        """
        u = thetas[:, None] * xi
        R_u, t_u = lb.se3_exp(u)
        R_M, t_M = lb.se3_compose(R_B, t_B, R_u, t_u)
        if self.position_only:
            r = t_M - self.p_world
            d_eta = np.zeros((len(self), 3, 6))
            d_eta[:, :, 3:] = R_M
        else:
            R_E = self.R_z_world @ R_M
            t_E = np.einsum("nij,nj->ni", self.R_z_world, t_M - self.p_world)
            r, d_eta = lb.se3_log_and_right_jacobian_inverse(R_E, t_E)
        d_eta = d_eta * self.inv_sigma[None, :, None]
        j = d_eta @ xi if xi.ndim == 1 else np.einsum("nde,ne->nd", d_eta, xi)
        return r * self.inv_sigma, j, (u, R_u, t_u, d_eta)

    def _jacobians(self, thetas, cache):
        """``dw/d xi`` and ``dw/d delta_B`` (N, d, 6) at fixed angles."""
        u, R_u, t_u, d_eta = cache
        d_B = d_eta @ lb.se3_adjoint(*lb.se3_inverse(R_u, t_u))
        d_xi = (d_eta @ lb.se3_right_jacobian(u)) * thetas[:, None, None]
        return d_xi, d_B

    def _solve(self, xi, R_B, t_B):
        """Gauss-Newton on every angle from the last optimum; returns the angles and the evaluation there.

        Stops when no measurement's cost can fall by more than ``ANGLE_TOLERANCE`` (whitened units) by a
        further step: the evaluation is then that of the optimum to well below the solver's tolerances.
        """
        key = (xi.tobytes(), np.asarray(R_B).tobytes(), np.asarray(t_B).tobytes())
        if self._last is not None and self._last[0] == key:
            return self._last[1]  # the solver linearises where it has just evaluated the error
        thetas = self.thetas.copy()
        max_step = MAX_ANGLE_STEP / np.maximum(lb.norm(xi), 1e-12)
        for _ in range(ANGLE_ITERATIONS):
            w, j, cache = self._whitened(xi, R_B, t_B, thetas)
            jj = np.einsum("nd,nd->n", j, j)
            jw = np.einsum("nd,nd->n", j, w)
            ok = jj > 1e-300
            jj_safe = np.where(ok, jj, 1.0)
            decrease = np.where(ok, 0.5 * jw * jw / jj_safe, 0.0)
            if self.first_fixed:
                decrease[0] = 0.0
            if np.all(decrease < self.angle_tolerance + ANGLE_RELATIVE_TOLERANCE * np.einsum("nd,nd->n", w, w)):
                break
            step = np.clip(np.where(ok, -jw / jj_safe, 0.0), -max_step, max_step)
            if self.first_fixed:
                step[0] = 0.0
            thetas = thetas + step
        else:
            w, j, cache = self._whitened(xi, R_B, t_B, thetas)  # the evaluation belongs to the angles returned
        self.thetas = thetas
        self._last = (key, (thetas, w, j, cache))
        return thetas, w, j, cache

    def solve_angles(self, xi, R_B, t_B) -> np.ndarray:
        """Each ``theta_k`` (k >= 1) at its minimum of ``|w_k|`` for this twist and ``T_world_B``."""
        return self._solve(xi, R_B, t_B)[0]

    # -- the factor ------------------------------------------------------------------------------------
    def evaluate(self, xi, R_B, t_B, jacobians: bool):
        """The robust residual stack ``e`` (N, d) at the optimal angles, and its Jacobians (N, d, 6) if asked."""
        thetas, w, j, cache = self._solve(xi, R_B, t_B)
        d_xi = d_B = None
        if jacobians:
            d_xi, d_B = self._projected_jacobians(thetas, j, cache)
        if self.huber is None:
            return w, d_xi, d_B
        return self._robust(w, d_xi, d_B, jacobians)

    def _unit_angle_directions(self, j):
        """``j_k / |j_k|`` (N, d): the residual direction each angle moves along (zero for a fixed angle)."""
        jj = np.einsum("nd,nd->n", j, j)
        if self.first_fixed:
            jj[0] = 0.0  # theta_0 is not a variable
        ok = jj > 1e-300
        return np.where(ok[:, None], j, 0.0) / np.sqrt(np.where(ok, jj, 1.0))[:, None]

    def _projected_jacobians(self, thetas, j, cache):
        """``dw/d xi`` and ``dw/d delta_B`` with each angle's direction projected out (Kaufman's form)."""
        d_xi, d_B = self._jacobians(thetas, cache)
        j_hat = self._unit_angle_directions(j)
        d_xi = d_xi - j_hat[:, :, None] * np.einsum("nd,nde->ne", j_hat, d_xi)[:, None, :]
        d_B = d_B - j_hat[:, :, None] * np.einsum("nd,nde->ne", j_hat, d_B)[:, None, :]
        return d_xi, d_B

    def leverages(self, xi, R_B, t_B, dxi_dparams: np.ndarray) -> np.ndarray:
        """The diagonal of the fit's hat matrix at these parameters, (N, d): the share of each whitened residual
        that the angles and the parameters (the joint's, through ``dxi_dparams`` (6, k), and ``T_world_B``)
        can absorb. It sums to their number (gauge directions excluded), and ``w / sqrt(1 - h)`` has the
        noise's scale (``noise_scale``). The angles' columns are orthogonal to the projected ones, so the two
        hat matrices add."""
        thetas, _, j, cache = self._solve(xi, R_B, t_B)
        j_hat = self._unit_angle_directions(j)
        d_xi, d_B = self._projected_jacobians(thetas, j, cache)
        rows = d_xi.shape[0] * d_xi.shape[1]
        G = np.hstack([d_xi.reshape(rows, 6) @ dxi_dparams, d_B.reshape(rows, 6)])
        U, s, _ = np.linalg.svd(G, full_matrices=False)
        U = U[:, s > 1e-9 * max(float(s[0]), 1e-300)]
        return j_hat**2 + np.sum(U**2, axis=1).reshape(d_xi.shape[:2])

    def _robust(self, w, d_xi, d_B, jacobians):
        k = self.huber
        x = lb.norm(w)
        out = x > k
        if not np.any(out):
            return w, d_xi, d_B
        f = np.sqrt(np.where(out, 2.0 * k * x - k * k, 1.0))
        xs = np.where(out, x, 1.0)
        s = np.where(out, f / xs, 1.0)
        e = w * s[:, None]
        if jacobians:
            w_hat = w / xs[:, None]
            radial = np.where(out, k / f - s, 0.0)  # T = s I + (k/f - s) w^ w^T
            for J in (d_xi, d_B):
                J[:] = s[:, None, None] * J + radial[:, None, None] * w_hat[:, :, None] * np.einsum("nd,nde->ne", w_hat, J)[:, None, :]
        return e, d_xi, d_B

    def cost(self, xi, R_B, t_B) -> float:
        """``sum rho(|w_k|)``: GTSAM's error of this factor."""
        e, _, _ = self.evaluate(xi, R_B, t_B, jacobians=False)
        return 0.5 * float(np.sum(e * e))

    def factor(self, key_xi: int, key_ref: int) -> gtsam.CustomFactor:
        """This data as a GTSAM factor on ``(key_xi, key_ref)``; its noise model is the unit one (whitened inside)."""
        noise = gtsam.noiseModel.Unit.Create(len(self) * self.obs_dim)
        return gtsam.CustomFactor(noise, [key_xi, key_ref], self._error)

    def _error(self, this: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        key_xi, key_ref = this.keys()
        xi, dxi_dparams = twist_and_jacobian(self.model, values, key_xi)
        T_world_B = values.atPose3(key_ref)
        R_B, t_B = T_world_B.rotation().matrix(), np.asarray(T_world_B.translation())
        e, d_xi, d_B = self.evaluate(xi, R_B, t_B, jacobians is not None)
        if jacobians is not None:
            rows = e.size
            jacobians[0] = d_xi.reshape(rows, 6) @ dxi_dparams
            jacobians[1] = d_B.reshape(rows, 6)
        return e.reshape(-1)

    def angles_at(self, values: gtsam.Values, key_xi: int, key_ref: int) -> np.ndarray:
        """The optimal angles at ``values`` (e.g. the solver's result; its last call may have been a rejected step)."""
        xi, _ = twist_and_jacobian(self.model, values, key_xi)
        T_world_B = values.atPose3(key_ref)
        return self.solve_angles(xi, T_world_B.rotation().matrix(), np.asarray(T_world_B.translation())).copy()
