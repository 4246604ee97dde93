"""One joint model whose measurements are marginalised as they arrive: the online estimator's building block.

With the part poses and angles eliminated (``projected_articulation_factor``) a joint model's cost is a
function of its joint parameters and ``T_world_B`` alone: 12 numbers for a hinge (``T_B_J`` and
``T_world_B``, of which the gauge factor fixes 2), 8 for a slide. Each state keeps that cost as a quadratic,
``c + g^T d + 0.5 d^T H d`` in the tangent space at its current estimate ``x`` (``d`` the step, GTSAM's
retraction and ordering: joint parameters first). A new measurement is linearised at ``x`` with its own
angle solved and projected out (Kaufman's Jacobian ``J``, the robust residual ``e``) and added:
``H += J^T J``, ``g += J^T e``, ``c += 0.5 |e|^2``. The model's own factors (gauge, the weak regulariser, the
affordance prior; the rotation gauge of position-only data) stay nonlinear and are relinearised at every
step. One Gauss-Newton step then moves ``x``, and the quadratic follows it (``c += g^T d + 0.5 d^T H d``,
``g += H d``). An update costs the same at 100 measurements as at 10,000: the old angles are not variables
any more, their information is in ``H``.

This is the dense factor a fixed-lag smoother would leave after marginalising each measurement's angle,
with the window shortened to the newest measurement. A marginalised measurement keeps the linearisation it
arrived with, which matters while ``x`` still moves. So the online estimator re-solves every model in batch
on a geometric schedule (:meth:`MarginalisedModel.reset` starts the quadratic again from the batch optimum:
``H`` the Gauss-Newton Hessian there, ``g`` its gradient), and every n / 10 measurements it relinearises
every measurement at the current estimate (:meth:`MarginalisedModel.relinearise`). Both keep the cost per
measurement constant on average; the update itself costs the same at any n.

The rigid model (no motion: every measurement is of ``T_world_B``) is kept the same way, without angles.
"""

from __future__ import annotations

import gtsam
import numpy as np

from screwgraph.estimation import articulation_graph as ag
from screwgraph.estimation.joint_parameters import twist_and_jacobian
from screwgraph.estimation.model_fit import ModelFit
from screwgraph.screw import JointType

#: Levenberg-Marquardt iterations from the current estimate, on all measurements, at a relinearisation.
RELINEARISE_ITERATIONS = 3


#: The largest tangent component (rad, m) of one update's step. One measurement moves a settled estimate
#: far less; a hinge fitted to a straight path has a near-flat direction (its axis far away) along which
#: the quadratic's step leapt where the true cost is not flat (measured on a simulated window slide: the
#: state's cost 1288 where the quadratic said 274, ten updates after a relinearisation).
MAX_STEP = 0.01


class MarginalisedModel:
    """One joint model (revolute, prismatic or rigid) as a quadratic in its global variables; see the module."""

    def __init__(self, model: JointType, settings: ag.GraphSettings):
        self.model, self.settings = model, settings
        self.keys = [ag.KEY_REF] if model is JointType.RIGID else [ag.KEY_XI, ag.KEY_REF]
        self.ordering = gtsam.Ordering()
        for key in self.keys:
            self.ordering.push_back(key)
        self.values: gtsam.Values | None = None
        self.H = self.g = None
        self.c = 0.0
        self.model_graph = gtsam.NonlinearFactorGraph()
        self.fit: ModelFit | None = None  # the batch fit of the latest reset
        self._thetas = np.zeros(64)
        self.n = 0  # measurements absorbed (those of the reset included)
        self._cached: tuple | None = None  # (xi, d xi / d params, R_B, t_B) at ``values``

    def reset(self, fit: ModelFit) -> None:
        """Start again from a batch fit (its ``data`` the eliminated factor, its ``graph`` that factor first,
        then the model's own factors; a rigid fit's ``graph`` holds only the model's own factors)."""
        if fit.data is None or fit.values is None or (fit.model is not JointType.RIGID and fit.values.exists(ag.key_part(0))):
            raise ValueError("a marginalised model starts from a fit of the eliminated graph (with its data and values)")
        values = gtsam.Values()
        for key in self.keys:
            values.insert(key, fit.values.atPose3(key) if key == ag.KEY_REF or self.model is JointType.REVOLUTE
                          else fit.values.atUnit3(key))
        H, eta = fit.data.linearize(values).hessian(self.ordering)
        model_graph = gtsam.NonlinearFactorGraph()
        first = 0 if self.model is JointType.RIGID else 1
        if fit.graph is not None:
            for i in range(first, fit.graph.size()):
                model_graph.add(fit.graph.at(i))
        self.values, self.fit, self.model_graph = values, fit, model_graph
        self._dims = {key: values.atPose3(key).dim() if key == ag.KEY_REF or self.model is JointType.REVOLUTE else 2
                      for key in self.keys}
        self._offsets = {key: sum(self._dims[k] for k in self.keys[:i]) for i, key in enumerate(self.keys)}
        self.H, self.g, self.c = np.asarray(H), -np.asarray(eta), float(fit.data_error)
        n = fit.thetas.size
        self._thetas = np.zeros(max(64, 2 * n))
        self._thetas[:n] = fit.thetas
        self.n = n
        self._cached = None

    # -- what the next measurement is evaluated at -------------------------------------------------------
    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``xi`` (6,) in B, ``d xi / d (joint parameters)``, ``R_B`` and ``t_B`` at the current estimate."""
        if self._cached is None:
            T = self.values.atPose3(ag.KEY_REF)
            if self.model is JointType.RIGID:
                xi, d_xi = np.zeros(6), np.zeros((6, 0))
            else:
                xi, d_xi = twist_and_jacobian(self.model, self.values, ag.KEY_XI)
            self._cached = (xi, d_xi, T.rotation().matrix(), np.asarray(T.translation()))
        return self._cached

    def last_theta(self) -> float:
        return float(self._thetas[self.n - 1]) if self.n else 0.0

    def next_theta(self) -> float:
        """The next measurement's angle extrapolated from the last two (an opening moves smoothly): the
        angle's Gauss-Newton then needs one step, not two or three from the last angle."""
        if self.n < 2:
            return self.last_theta()
        return 2.0 * float(self._thetas[self.n - 1]) - float(self._thetas[self.n - 2])

    @property
    def thetas(self) -> np.ndarray:
        return self._thetas[:self.n]

    # -- one measurement ---------------------------------------------------------------------------------
    def absorb(self, e: np.ndarray, J: np.ndarray, theta: float) -> bool:
        """Add one measurement's robust residual ``e`` (d,) and Jacobian ``J`` (d, dim) at the current estimate,
        then take one Gauss-Newton step; False (nothing changed) if the step is not finite."""
        H = self.H + J.T @ J
        g = self.g + J.T @ e
        c = self.c + 0.5 * float(e @ e)
        H_model, eta_model = self._model_terms()
        try:
            step = np.linalg.solve(H + H_model, eta_model - g)
        except np.linalg.LinAlgError:
            return False
        if not np.all(np.isfinite(step)):
            return False
        largest = float(np.max(np.abs(step)))
        if largest > MAX_STEP:
            step = step * (MAX_STEP / largest)
        values = self._retract(step)
        if values is None:
            return False
        self.values, self._cached = values, None
        self.c = max(c + float(g @ step) + 0.5 * float(step @ H @ step), 0.0)
        self.g, self.H = g + H @ step, H
        if self.n == self._thetas.size:
            self._thetas = np.concatenate([self._thetas, np.zeros_like(self._thetas)])
        self._thetas[self.n] = theta
        self.n += 1
        return True

    def relinearise(self, measurements) -> None:
        """Rebuild the quadratic from every measurement (``measurements``: the ``ProjectedArticulation`` of
        the whole trajectory), after a few Levenberg-Marquardt iterations on them from the current estimate;
        the angles are solved from their latest values.

        A marginalised measurement keeps the linearisation it arrived with, so the quadratic's cost drifts from
        the true cost as the estimate moves. Measured on a simulated window slide (272 measurements, the
        last re-solve at 181, before this existed): the revolute state's quadratic said 232, a batch fit of
        the same measurements from that state ended at 311, and the slide was typed revolute. The iterations
        check each step against the data. This costs a few evaluations of every measurement; the online
        estimator does it every n / 10 measurements, which keeps the cost per measurement constant.
        """
        data = measurements.starting_at(self.thetas, self.model)
        graph = gtsam.NonlinearFactorGraph(self.model_graph)
        graph.add(data.factor(ag.KEY_XI, ag.KEY_REF))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(RELINEARISE_ITERATIONS)
        params.setRelativeErrorTol(1e-6)
        try:
            result = gtsam.LevenbergMarquardtOptimizer(graph, self.values, params).optimize()
            if np.isfinite(graph.error(result)) and graph.error(result) <= graph.error(self.values):
                self.values, self._cached = result, None
        except RuntimeError:
            pass  # keep the estimate; its quadratic is rebuilt below all the same
        xi, d_params, R_B, t_B = self.state()
        e, d_xi, d_B = data.evaluate(xi, R_B, t_B, jacobians=True)
        rows = e.size
        J = np.hstack([d_xi.reshape(rows, 6) @ d_params, d_B.reshape(rows, 6)])
        r = e.reshape(-1)
        self.H, self.g, self.c = J.T @ J, J.T @ r, 0.5 * float(r @ r)
        self._thetas[:self.n] = data.thetas

    def absorb_factor(self, factor: gtsam.NonlinearFactor) -> bool:
        """The rigid model's measurement: a kinematic factor on ``T_world_B`` (robust kernel applied)."""
        A, b = factor.linearize(self.values).jacobian()
        # GTSAM's robust linearisation scales A and b so that |b|^2 / 2 is the reweighted cost; the cost itself
        # is the factor's error.
        ok = self.absorb(-np.asarray(b), np.asarray(A), 0.0)
        if ok:
            self.c += float(factor.error(self.values)) - 0.5 * float(b @ b)  # exact robust cost of the new row
            self.c = max(self.c, 0.0)
        return ok

    def _model_terms(self) -> tuple[np.ndarray, np.ndarray]:
        dim = self.H.shape[0]
        if self.model_graph.size() == 0:
            return np.zeros((dim, dim)), np.zeros(dim)
        linear = self.model_graph.linearize(self.values)
        present = linear.keys()
        keys = [key for key in self.keys if present.count(key)]
        if len(keys) == len(self.keys):
            H, eta = linear.hessian(self.ordering)
            return np.asarray(H), np.asarray(eta)
        ordering = gtsam.Ordering()
        for key in keys:
            ordering.push_back(key)
        H_part, eta_part = linear.hessian(ordering)
        at = np.concatenate([np.arange(self._offsets[key], self._offsets[key] + self._dims[key]) for key in keys])
        H, eta = np.zeros((dim, dim)), np.zeros(dim)
        H[np.ix_(at, at)], eta[at] = H_part, eta_part
        return H, eta

    def _retract(self, step: np.ndarray) -> gtsam.Values | None:
        values = gtsam.Values()
        offset = 0
        for key in self.keys:
            if key == ag.KEY_REF or self.model is JointType.REVOLUTE:
                value = self.values.atPose3(key).retract(step[offset:offset + 6])
                offset += 6
                if not np.all(np.isfinite(value.matrix())):
                    return None
            else:
                value = self.values.atUnit3(key).retract(step[offset:offset + 2])
                offset += 2
                if not np.all(np.isfinite(value.point3())):
                    return None
            values.insert(key, value)
        return values

    # -- what the estimator reads -----------------------------------------------------------------------
    def twist_and_ref(self) -> tuple[np.ndarray, gtsam.Pose3]:
        xi, _, _, _ = self.state()
        return xi, self.values.atPose3(ag.KEY_REF)

    def twist_world(self) -> np.ndarray:
        """The latest twist in the world frame (not normalised)."""
        xi_ref, T_world_ref = self.twist_and_ref()
        return T_world_ref.AdjointMap() @ xi_ref

    def covariance(self) -> np.ndarray:
        """The joint covariance of (joint parameters, ``T_world_B``) in GTSAM's tangent order."""
        H_model, _ = self._model_terms()
        return np.linalg.inv(self.H + H_model)

    def fit_now(self, with_error: bool = True) -> ModelFit:
        """The current estimate as a ModelFit (``data_error`` NaN unless ``with_error``; no graph)."""
        fit = self.fit
        xi, T = (np.zeros(6), self.values.atPose3(ag.KEY_REF)) if self.model is JointType.RIGID else self.twist_and_ref()
        dim = fit.obs_dim
        return ModelFit(model=self.model, T_world_ref=T, xi_ref=xi, thetas=self.thetas.copy(),
                        data_error=self.c if with_error else float("nan"), n_params=fit.n_params,
                        n_obs=dim * self.n, n_local=0 if self.model is JointType.RIGID else self.n - 1,
                        obs_dim=dim, values=self.values)


def measurement_rows(template, p: np.ndarray, q_xyzw, states: list[MarginalisedModel]):
    """One new measurement evaluated under every (moving) state at once: per state ``(e, J, theta)``.

    ``template`` is a ``ProjectedArticulation`` of the trajectory (its noise, kernel and kind of data).
    Each row's angle starts where its state's last two extrapolate and is solved to its optimum; ``J`` is the projected
    Jacobian with respect to (joint parameters, ``T_world_B``).
    """
    from screwgraph import lie_batch as lb

    S = len(states)
    p_rows = np.broadcast_to(p, (S, 3))
    R_z = None
    if not template.position_only:
        R = lb.rotations_from_quaternions_xyzw(np.asarray(q_xyzw, dtype=float)[None])[0]
        R_z = np.broadcast_to(R.T, (S, 3, 3))
    inputs = [state.state() for state in states]
    xi = np.stack([i[0] for i in inputs])
    R_B = np.stack([i[2] for i in inputs])
    t_B = np.stack([i[3] for i in inputs])
    rows = template.rows(p_rows, R_z, np.array([state.next_theta() for state in states]))
    e, d_xi, d_B = rows.evaluate(xi, R_B, t_B, jacobians=True)
    out = []
    for s, (_, dxi_dparams, _, _) in enumerate(inputs):
        out.append((e[s], np.hstack([d_xi[s] @ dxi_dparams, d_B[s]]), float(rows.thetas[s])))
    return out
