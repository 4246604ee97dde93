"""The measurement noise read from the data: the residuals of the best moving fit, and second differences.

Every cost the type choice compares (rigid against moving, the curvature of a hinge against a straight
line) is in units of the assumed noise. Assumed ten times too large, a clean 0.5 degree turn of a door costs
the rigid model less than the BIC charge for moving, and is called rigid; assumed too small, noise looks
like curvature. A file does not say how noisy its tracker was, so the batch estimator measures it (issue 12,
``fits_at_estimated_noise``):

1. fit the moving models with the assumed noise (``EstimatorConfig.noise``, the CLI's 1 mm / 0.5 deg);
2. take the one with the lowest BIC, its whitened residuals ``w`` and its leverages ``h`` (the hat
   matrix's diagonal: the share of each residual its angles and parameters absorbed), and studentise them,
   ``u = w / sqrt(1 - h)``, which have the noise's scale whatever the fit spent where (an angle of a door at
   0.45 m takes most of its measurement's position residual and little of its rotation residual);
3. per part (rotation, position), the squared scale of ``|u_k|^2 ~ s^2 chi2_3`` over the measurements,
   winsorised (``winsorised_scale2``) so that a few outliers, which the Huber kernel already discounts in
   the fit, do not inflate it;
4. shrink it in log scale towards the assumed noise, with ``PRIOR_DOF`` pseudo degrees of freedom against the
   part's residual degrees of freedom ``sum (1 - h)``, so that a fit with almost none (3 poses under the
   revolute model) keeps close to the assumption; floor it at ``FLOOR_POSITION_M`` and
   ``FLOOR_ROTATION_RAD``, so that noise-free data do not make every cost infinite;
5. fit the models again with it, from their last fits, and repeat from 2 until it settles (a noise read
   within ``NOISE_TOLERANCE`` of the one the fits used keeps those fits and that noise);
6. ask whether anything moved at all at the noise of the second differences of consecutive measurements
   (``second_difference_noise``), which a smooth motion hardly changes: the moving models' residuals find
   too little noise on a part at rest (with no motion the axis is free and bends to the noise), the rigid
   model's residuals count a small motion as noise. If the rigid model wins there, every model is fitted
   at that noise.

The online estimator keeps the assumed noise: it measures the robot's own poses, whose noise is known.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from screwgraph import lie_batch as lb
from screwgraph.estimation import articulation_graph as ag
from screwgraph.estimation.chi_square import chi2_quantile, chi2_upper_tail
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.factors.projected_articulation_factor import ProjectedArticulation
from screwgraph.estimation.joint_parameters import twist_and_jacobian
from screwgraph.estimation.model_fit import ModelFit, fit_joint_model, fit_rigid
from screwgraph.estimation.model_selection import type_probabilities
from screwgraph.noise_profile import MeasurementNoise
from screwgraph.screw import JointType
from screwgraph.trajectory import Trajectory

#: Pseudo degrees of freedom of the assumed noise, per part (rotation, position): the weight of the
#: configured sigma against the residuals' own degrees of freedom.
PRIOR_DOF = 0.5
#: The smallest noise the estimate may report: a micrometre and two thousandths of a degree, far below any
#: tracker or encoder chain, far above the solver's own precision.
FLOOR_POSITION_M = 1e-6
FLOOR_ROTATION_RAD = 3e-5
#: Where a measurement's squared residual is cut (its chi-square quantile), and how often the cut is moved.
WINSOR_QUANTILE = 0.99
WINSOR_ITERATIONS = 5
#: Residuals whose leverage exceeds this were fitted exactly (nothing of the noise is left in them): skipped.
MAX_LEVERAGE = 0.99


def residual_scales(w: np.ndarray, h: np.ndarray, position_only: bool) -> list[tuple[float, float]]:
    """Per part (rotation then position, or position alone): the factor by which the residuals exceed the
    noise they were whitened with, and the part's residual degrees of freedom ``sum (1 - h)``.

    ``w`` (N, d) are whitened residuals (d = 6, rotation then position, or d = 3 for positions alone) and
    ``h`` (N, d) their leverages (steps 2-3 of the module docstring). A part with nothing left to read says
    (1, 0).
    """
    w, h = np.asarray(w, dtype=float), np.clip(np.asarray(h, dtype=float), 0.0, 1.0)
    free = h < MAX_LEVERAGE
    u2 = np.where(free, w**2 / np.where(free, 1.0 - h, 1.0), 0.0)
    out = []
    for part in _parts(position_only):
        dof = float(np.sum(1.0 - h[:, part]))
        count = free[:, part].sum(axis=1)
        # Each measurement's sum over its free axes, read as a chi-square of 3 (the axes it lost are rescaled).
        q = np.sum(u2[:, part], axis=1)[count > 0] * 3.0 / count[count > 0]
        s2 = winsorised_scale2(q) if q.size else 0.0
        out.append((float(np.sqrt(s2)), dof) if dof > 0.0 and s2 > 0.0 else (1.0, 0.0))
    return out


def _parts(position_only: bool) -> list[slice]:
    """The columns of each part of a whitened residual: rotation then position, or position alone."""
    return [slice(0, 3)] if position_only else [slice(0, 3), slice(3, 6)]


def winsorised_scale2(q: np.ndarray) -> float:
    """The squared scale ``s^2`` of ``q_k ~ s^2 chi2_3`` with a few outliers: the mean of ``min(q_k, c s^2)``
    over its expectation for chi-square data (``c`` the ``WINSOR_QUANTILE`` of chi2_3), iterated from the
    median's estimate. Nearly as efficient as the mean on clean data (the median alone varied by 20 % at
    10 poses), while an outlier counts at most ``c``."""
    q = np.asarray(q, dtype=float)
    c = chi2_quantile(WINSOR_QUANTILE, 3)
    expected = 3.0 * (1.0 - chi2_upper_tail(c, 5)) + c * chi2_upper_tail(c, 3)  # E[min(X, c)], X ~ chi2_3
    s2 = float(np.median(q)) / chi2_quantile(0.5, 3)
    for _ in range(WINSOR_ITERATIONS):
        if s2 <= 0.0:
            break
        s2 = float(np.mean(np.minimum(q, c * s2))) / expected
    return s2


def shrunk_noise(assumed: MeasurementNoise, whitened_with: MeasurementNoise, scales: list[tuple[float, float]],
                 position_only: bool) -> MeasurementNoise:
    """The noise the residuals say (``whitened_with`` times each part's factor of ``residual_scales``), shrunk in
    log scale towards ``assumed`` with ``PRIOR_DOF`` against the part's degrees of freedom, and floored."""
    def combine(sigma_assumed, sigma_whitened, scale, dof):
        log_sigma = (dof * np.log(sigma_whitened * scale) + PRIOR_DOF * np.log(sigma_assumed)) / (dof + PRIOR_DOF)
        return np.exp(log_sigma)

    scale_p, dof_p = scales[-1]
    sigma_p = max(float(combine(assumed.sigma_position_m, whitened_with.sigma_position_m, scale_p, dof_p)),
                  FLOOR_POSITION_M)
    rotation = assumed.rotation_sigmas_rad
    if not position_only:
        scale_r, dof_r = scales[0]
        rotation = np.maximum(combine(rotation, whitened_with.rotation_sigmas_rad, scale_r, dof_r), FLOOR_ROTATION_RAD)
    sigma_r = float(rotation[0]) if np.ptp(rotation) == 0.0 else tuple(float(r) for r in rotation)
    return MeasurementNoise(sigma_p, sigma_r)


def _residuals(trajectory: Trajectory, fit: ModelFit, whitened_with: MeasurementNoise, model_sigma_ratio: float):
    """The data of ``fit`` (the eliminated factor, no robust kernel), its whitened residuals (N, d), the twist and
    its Jacobian (the rigid model's: none) and ``T_world_B``."""
    data = ProjectedArticulation(fit.model, trajectory, whitened_with, False, model_sigma_ratio, fit.thetas)
    if fit.model is JointType.RIGID:  # no twist: every angle stays 0, T_world_B alone is fitted
        xi, dxi_dparams = np.zeros(6), np.zeros((6, 0))
    else:
        xi, dxi_dparams = twist_and_jacobian(fit.model, fit.values, ag.KEY_XI)
    R_B, t_B = fit.T_world_ref.rotation().matrix(), np.asarray(fit.T_world_ref.translation())
    w = data.evaluate(xi, R_B, t_B, jacobians=False)[0]
    return data, w, (xi, dxi_dparams, R_B, t_B)


def estimated_noise(trajectory: Trajectory, fit: ModelFit, whitened_with: MeasurementNoise, assumed: MeasurementNoise,
                    model_sigma_ratio: float) -> MeasurementNoise:
    """The noise of ``trajectory``'s measurements read from the residuals of ``fit`` (fitted with noise
    ``whitened_with``; a moving model's ``values`` kept) and shrunk towards ``assumed``: steps 2-5 of the
    module docstring."""
    data, w, (xi, dxi_dparams, R_B, t_B) = _residuals(trajectory, fit, whitened_with, model_sigma_ratio)
    h = data.leverages(xi, R_B, t_B, dxi_dparams)
    scales = residual_scales(w, h, data.position_only)
    inflation = correlation_inflation(w, data.position_only)
    scales = [(scale * f, dof) for (scale, dof), f in zip(scales, inflation)]
    return shrunk_noise(assumed, whitened_with, scales, data.position_only)


def correlation_inflation(w: np.ndarray, position_only: bool) -> list[float]:
    """Per part, ``sqrt((1 + rho) / (1 - rho))`` for the lag-one correlation ``rho`` of consecutive residuals.

    Noise that drifts (a tracker's smoothing, a hand's wobble) is correlated from one measurement to the
    next; fitted as if white, it passes for curvature: on the IROS drawers' 5 degree windows (40-48 rows),
    the residuals said 0.4-1.1 mm where the whole track's line fit leaves 1.0-2.1 mm, and all 8 were typed
    revolute. ``n`` measurements of correlation ``rho`` (an AR(1) process) tell as much as
    ``n (1 - rho) / (1 + rho)`` independent ones, so the noise counts that much larger. ``rho`` is clipped to
    [0, ``MAX_CORRELATION``]; white noise (and rows in no time order) gives about 0, and 1.
    """
    w = np.asarray(w, dtype=float)
    out = []
    for part in _parts(position_only):
        r = w[:, part]
        power = float(np.sum(r * r))
        rho = float(np.sum(r[1:] * r[:-1])) / power if power > 0.0 and len(r) > 2 else 0.0
        rho = min(max(rho, 0.0), MAX_CORRELATION)
        out.append(float(np.sqrt((1.0 + rho) / (1.0 - rho))))
    return out


#: The largest lag-one correlation of residuals counted (a factor of 4.4 on the noise).
MAX_CORRELATION = 0.9


def fits_at_estimated_noise(trajectory: Trajectory, config: EstimatorConfig, models: tuple[JointType, ...],
                            starts: list[np.ndarray]) -> tuple[dict[JointType, ModelFit], EstimatorConfig]:
    """The rigid model and ``models`` fitted with the noise the data show; and the configuration with it.

    The moving models are fitted, the noise read from the residuals of the one with the lowest BIC, and the
    models fitted again from their last fits, until the noise settles (``NOISE_ITERATIONS``,
    ``NOISE_TOLERANCE``). The BIC's choice matters: a hinge fitted to a straight motion bends to the noise
    and finds less of it than there is, while the straight line it nests does not. Whether anything moved at
    all is asked at the noise of the measurements' second differences (``second_difference_noise``), which is
    right whether the part moved or not: the moving models' residuals find too little noise on a part at
    rest (its axis is free and bends to the noise), the rigid model's count a small motion as noise. If the
    rigid model wins there, the fits at that noise are returned.
    """
    assumed, ratio = config.noise, config.model_sigma_ratio
    fits = {m: fit_joint_model(m, trajectory, config, None, starts) for m in models}
    current = config
    for _ in range(NOISE_ITERATIONS):
        best = min(models, key=lambda m: fits[m].bic)
        noise = estimated_noise(trajectory, fits[best], current.noise, assumed, ratio)
        if _close(noise, current.noise, NOISE_TOLERANCE):
            break  # the fits at the current noise stand
        # Far from the noise assumed, the robust kernel weighed the measurements wrongly: start afresh too.
        afresh = starts if not _close(noise, current.noise, RESTART_RATIO - 1.0) else []
        current = _with_noise(config, noise)
        fits = {m: _refit(trajectory, f, current, afresh) for m, f in fits.items()}
    at_rest = _with_noise(config, second_difference_noise(trajectory, assumed))
    rigid = fit_rigid(trajectory, at_rest)
    # The moving fits' parameters evaluated at that noise bound their refitted cost from above: if the
    # rigid model loses even to them, refitting cannot save it. Otherwise they are fitted from every start
    # there: fitted at less noise than there is, they may have bent to it.
    tested = {m: replace(f, data_error=_cost_at(trajectory, f, at_rest)) for m, f in fits.items()}
    p_rigid = _rigid_probability({JointType.RIGID: rigid, **tested})
    if p_rigid >= config.type_evidence.rigid_probability:
        tested = {m: _refit(trajectory, f, at_rest, starts) for m, f in fits.items()}
        p_rigid = _rigid_probability({JointType.RIGID: rigid, **tested})
        if p_rigid >= config.type_evidence.rigid_probability:
            return {JointType.RIGID: replace(rigid, at_rest_probability=p_rigid), **tested}, at_rest
    # Moving: the type choice takes this verdict, not the rigid model's BIC at the moving fits' noise (which may
    # be larger, where residuals drift: correlation_inflation).
    return {JointType.RIGID: replace(fit_rigid(trajectory, current), at_rest_probability=p_rigid), **fits}, current


#: Rounds of (read the noise, fit again) at most, and the relative change of every sigma below which the noise
#: has settled (the fits at the noise before stand: a few per cent of noise moves no type choice the
#: estimate of the noise itself is sure of).
NOISE_ITERATIONS = 4
NOISE_TOLERANCE = 0.1


def _with_noise(config: EstimatorConfig, noise: MeasurementNoise) -> EstimatorConfig:
    return replace(config, noise=noise, noise_scale="given")


#: A noise read this many times from the one the fits assumed refits them from every start, not only their own.
RESTART_RATIO = 2.0


def _close(a: MeasurementNoise, b: MeasurementNoise, tolerance: float) -> bool:
    """Whether every sigma of ``a`` is within ``tolerance`` (relative, in log) of ``b``'s."""
    ratios = np.r_[a.sigma_position_m / b.sigma_position_m, a.rotation_sigmas_rad / b.rotation_sigmas_rad]
    return bool(np.all(np.abs(np.log(ratios)) < np.log1p(tolerance)))


def _refit(trajectory: Trajectory, fit: ModelFit, config: EstimatorConfig, starts: list[np.ndarray] = ()) -> ModelFit:
    """``fit``'s model fitted again under ``config``, from ``fit`` alone or also from ``starts`` (the cheapest
    of them, as ``fit_joint_model`` chooses)."""
    if not starts:
        return fit_joint_model(fit.model, trajectory, config, None, [fit.twist_world], max_starts=1)
    return fit_joint_model(fit.model, trajectory, config, None, [fit.twist_world, *starts])


def second_difference_noise(trajectory: Trajectory, assumed: MeasurementNoise) -> MeasurementNoise:
    """The noise read from second differences of consecutive measurements, shrunk towards ``assumed``.

    ``z_{k+1} - 2 z_k + z_{k-1}`` of noise alone has six times its variance, and of a smooth motion almost
    nothing (a motion at constant speed: exactly nothing), so, unlike the rigid model's residuals, it does not
    mistake a small motion for noise. Rotations: second differences of the body-frame increments
    ``Log(R_k^T R_{k+1})``. Overlapping differences are correlated; they count as half their number of
    degrees of freedom. Needs at least 3 measurements (else ``assumed``), in the order they were taken: rows
    shuffled, the motion between them counts as noise, and a small motion may be called rigid.
    """
    n = len(trajectory)
    if n < 3:
        return assumed
    p = np.asarray(trajectory.positions_world, dtype=float)
    parts = [(p[2:] - 2.0 * p[1:-1] + p[:-2]) / assumed.sigma_position_m]
    if trajectory.has_orientation:
        R = lb.rotations_from_quaternions_xyzw(trajectory.quaternions_xyzw)
        steps = lb.so3_log(np.swapaxes(R[:-1], -1, -2) @ R[1:])
        parts.insert(0, (steps[1:] - steps[:-1]) / assumed.rotation_sigmas_rad)
    scales = []
    for d in parts:
        q = np.sum(d**2, axis=1) / 6.0
        s2 = winsorised_scale2(q)
        scales.append((float(np.sqrt(s2)), 0.5 * d.size) if s2 > 0.0 else (1.0, 0.0))
    return shrunk_noise(assumed, assumed, scales, not trajectory.has_orientation)


def _cost_at(trajectory: Trajectory, fit: ModelFit, config: EstimatorConfig) -> float:
    """The data cost of a moving fit's twist and ``T_world_B`` under ``config``'s noise (angles re-solved)."""
    data = ProjectedArticulation(fit.model, trajectory, config.noise, config.robust, config.model_sigma_ratio,
                                 fit.thetas)
    xi, _ = twist_and_jacobian(fit.model, fit.values, ag.KEY_XI)
    return data.cost(xi, fit.T_world_ref.rotation().matrix(), np.asarray(fit.T_world_ref.translation()))


def _rigid_probability(fits: dict[JointType, ModelFit]) -> float:
    """The rigid model's probability among ``fits`` (BIC, no type prior)."""
    return type_probabilities({m: f.bic for m, f in fits.items()})[JointType.RIGID]
