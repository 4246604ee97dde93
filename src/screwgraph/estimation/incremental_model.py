"""One joint model kept up to date by iSAM2: the online estimator's building block.

Each selected measurement adds its kinematic and articulation factors to the model's iSAM2 instance, with
initial values predicted from the latest solution (a warm start): the new angle is projected onto the current
twist and unwrapped next to the previous one, so that a door's angles stay on one branch. A model that lags
(it was not the chosen one) catches up with several measurements at once, with a few extra iterations. A
failed update is reported, not repaired here: the online estimator then re-solves in batch and rebuilds.
"""

from __future__ import annotations

import gtsam
import numpy as np

from screwgraph.estimation import articulation_graph as ag
from screwgraph.estimation.initial_guess import MIN_LEVER_M, project_thetas
from screwgraph.estimation.joint_parameters import read_twist
from screwgraph.estimation.model_fit import ModelFit, model_fit_from_values
from screwgraph.screw import JointType
from screwgraph.trajectory import Trajectory

#: Extra iSAM2 iterations after a model catches up with several pending measurements at once.
CATCH_UP_ITERATIONS = 2
#: A model catches up in steps of n / this many measurements (at least one): see ``_catch_up``.
CATCH_UP_STEPS_PER_N = 100


class IncrementalModel:
    """One joint model's iSAM2 instance, its data factors and its latest solution.

    ``latest`` holds only what the next update needs (the joint parameters, ``T_world_B`` and the newest
    angle): reading every variable back from iSAM2 after each update would cost more than the update.
    ``full_values()`` computes the whole solution when model selection or a covariance needs it.
    """

    def __init__(self, model: JointType, settings: ag.GraphSettings, relinearize_threshold: float):
        self.model, self.settings = model, settings
        self.relinearize_threshold = relinearize_threshold
        self.isam: gtsam.ISAM2 | None = None
        self.fit: ModelFit | None = None
        self.latest: gtsam.Values | None = None
        self.data = gtsam.NonlinearFactorGraph()
        self.n = 0  # measurements in the graph
        #: iSAM2's factorisation: "CHOLESKY" (fast), or "QR" once a rebuild was too poorly conditioned for it.
        self.factorization = "CHOLESKY"
        self._full: gtsam.Values | None = None

    def reset(self, fit: ModelFit) -> None:
        """Rebuild iSAM2 from a batch fit; raises RuntimeError (nothing changed) if even QR cannot solve it.

        iSAM2 factors with Cholesky by default, which squares the Jacobian's condition number. A revolute
        model fitted to a drawer's straight path has its hinge hundreds of metres away and angles of 1e-4
        rad: measured in a campaign trial, condition 3e7, so Cholesky's 1e15 is "indeterminate" while the
        batch Levenberg-Marquardt fit (damped) and a QR factorisation solve it. Such a model falls back to
        QR, and keeps it (its later updates would fail the same way).
        """
        try:
            isam = self._new_isam(fit)
        except RuntimeError:
            if self.factorization == "QR":
                raise
            isam = self._new_isam(fit, "QR")  # may raise too: then nothing has changed
            self.factorization = "QR"
        self.isam = isam
        self.latest, self._full, self.fit = fit.values, fit.values, fit
        self.data = gtsam.NonlinearFactorGraph(fit.data)
        self.n = fit.thetas.size

    def _new_isam(self, fit: ModelFit, factorization: str | None = None) -> gtsam.ISAM2:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.relinearize_threshold)
        # Checking every variable for relinearisation at every update costs more than it gains:
        # a converged twist moves by far less than the threshold per measurement.
        params.relinearizeSkip = 10
        params.setFactorization(factorization or self.factorization)
        isam = gtsam.ISAM2(params)
        isam.update(fit.graph, fit.values)  # may raise (an indeterminate system)
        return isam

    def twist_and_ref(self) -> tuple[np.ndarray, gtsam.Pose3]:
        return read_twist(self.model, self.latest, ag.KEY_XI), self.latest.atPose3(ag.KEY_REF)

    def twist_world(self) -> np.ndarray:
        """The latest twist in the world frame (not normalised)."""
        xi_ref, T_world_ref = self.twist_and_ref()
        return T_world_ref.AdjointMap() @ xi_ref

    def last_theta(self) -> float:
        return self.latest.atDouble(ag.key_theta(self.n - 1)) if self.n > 1 else 0.0

    def full_values(self) -> gtsam.Values:
        if self._full is None:
            self._full = self.isam.calculateBestEstimate()
        return self._full

    def add(self, trajectory: Trajectory, indices: list[int], iterations: int | None = None) -> bool:
        """One incremental update with measurements ``indices`` (the next ones, in order).

        False if the update failed (a non-finite solution, or an indeterminate linear system, which
        iSAM2 raises when a lagging model's linearisation has gone bad): the caller then re-solves in
        batch, which rebuilds every iSAM2 instance. ``iterations``: extra iSAM2 iterations after the
        update (default: ``CATCH_UP_ITERATIONS`` for several measurements, none for one).
        """
        xi_ref, T_world_ref = self.twist_and_ref()
        thetas = project_new_thetas(trajectory, indices, T_world_ref, xi_ref)
        new_values, previous = gtsam.Values(), self.last_theta()
        for k, theta in zip(indices, thetas):
            previous = continue_angle(float(theta), previous, self.model, xi_ref)
            ag.insert_measurement_values(new_values, self.settings, trajectory, k, T_world_ref, xi_ref, previous)
        factors = ag.data_factors(self.model, self.settings, trajectory, indices)
        try:
            self.isam.update(factors, new_values)
            # A catch-up of several measurements moves the solution further than one Gauss-Newton step.
            extra = (CATCH_UP_ITERATIONS if len(indices) > 1 else 0) if iterations is None else iterations
            for _ in range(extra):
                self.isam.update()
        except RuntimeError:  # gtsam's IndeterminateLinearSystemException: the caller re-solves in batch
            return False
        latest = self._finite_latest(indices[-1])
        if latest is None:
            return False
        self.data.push_back(factors)
        self.latest, self._full, self.n = latest, None, indices[-1] + 1
        return True

    def relinearize(self) -> bool:
        """One iSAM2 step that relinearises every variable beyond the threshold, skip interval or not.

        Between relinearisations (every ``relinearizeSkip`` updates) iSAM2's solution is one Gauss-Newton
        step from a stale linearisation point; a model selection made on it can compare a converged model
        with an unconverged one. Measured on a campaign flap (43 measurements): the revolute model's data
        cost was 93 before this step and 17 after it, against the prismatic model's 69, and the type
        selection had typed the hinge prismatic. False if the step failed (see :meth:`add`).
        """
        try:
            self.isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), [], None, None, None, True)
        except RuntimeError:
            return False
        latest = self._finite_latest(self.n - 1)
        if latest is None:
            return False
        self.latest, self._full = latest, None
        return True

    def _finite_latest(self, k: int) -> gtsam.Values | None:
        """iSAM2's joint parameters, ``T_world_B`` and angle ``k`` (if k >= 1); None if not finite."""
        keys = [ag.KEY_XI, ag.KEY_REF] + ([ag.key_theta(k)] if k >= 1 else [])
        latest = self.isam.calculateEstimate(keys)
        xi, T = read_twist(self.model, latest, ag.KEY_XI), latest.atPose3(ag.KEY_REF)
        return latest if np.all(np.isfinite(xi)) and np.all(np.isfinite(T.matrix())) else None

    def fit_now(self, with_error: bool = True) -> ModelFit:
        """The current solution as a ModelFit (``data_error`` NaN unless ``with_error``)."""
        return model_fit_from_values(self.model, self.settings, self.n, self.full_values(),
                                     self.data if with_error else None)


def project_new_thetas(trajectory: Trajectory, indices: list[int], T_world_ref: gtsam.Pose3, xi_ref: np.ndarray) -> np.ndarray:
    """Angles of new measurements relative to measurement 0 (the hot path of an update).

    The same projection as ``initial_guess.project_thetas`` for the common case of one new measurement
    well away from the axis, written with a handful of 3-vector operations; anything else goes to it.
    """
    if len(indices) != 1:
        thetas = project_thetas(trajectory, [0, *indices], T_world_ref, xi_ref)
        return thetas[1:] - thetas[0]
    R, t = T_world_ref.rotation().matrix(), T_world_ref.translation()
    omega = R @ xi_ref[:3]
    v = R @ xi_ref[3:] + np.cross(t, omega)
    n_omega = float(np.sqrt(omega @ omega))
    p0, pk = trajectory.positions_world[0], trajectory.positions_world[indices[0]]
    if n_omega < 1e-3 * max(float(np.sqrt(v @ v)), 1e-12):
        return np.array([(pk - p0) @ v / (v @ v)])
    axis = omega / n_omega
    q = np.cross(omega, v) / n_omega**2
    r0, rk = p0 - q, pk - q
    r0, rk = r0 - (r0 @ axis) * axis, rk - (rk @ axis) * axis
    if min(r0 @ r0, rk @ rk) <= MIN_LEVER_M**2:
        thetas = project_thetas(trajectory, [0, *indices], T_world_ref, xi_ref)
        return thetas[1:] - thetas[0]
    return np.array([np.arctan2(np.cross(r0, rk) @ axis, rk @ r0) / n_omega])


def continue_angle(theta: float, previous: float, model: JointType, xi_ref: np.ndarray) -> float:
    """The projected angle of a new measurement, unwrapped next to the previous one."""
    if model == JointType.REVOLUTE:
        period = 2 * np.pi / max(np.linalg.norm(xi_ref[:3]), 1e-12)
        theta = previous + (theta - previous + period / 2) % period - period / 2
    return theta
