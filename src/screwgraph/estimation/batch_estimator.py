"""Batch articulation estimation: fit each joint model by nonlinear least squares, then pick one.

Usage:
    from screwgraph.estimation.batch_estimator import estimate_articulation
    from screwgraph.trajectory_io import read_trajectory
    estimate = estimate_articulation(read_trajectory("door.csv"))
    print(estimate.joint_type, estimate.twist_world)

Each joint model (``revolute``, ``prismatic``, and the paper's unconstrained ``screw``) is a factor
graph (``articulation_graph``) solved with Levenberg-Marquardt from several closed-form starts
(``initial_guess``); ``model_selection`` then compares the fits.
"""

from __future__ import annotations

import numpy as np

from screwgraph.errors import InputError
from screwgraph.estimation import articulation_graph as ag
from screwgraph.estimation.articulation_estimate import ArticulationEstimate, estimate_from_twist
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.estimation.initial_guess import candidate_twists_world
from screwgraph.estimation.joint_parameters import twist_and_jacobian
from screwgraph.estimation.model_fit import ModelFit, fit_joint_model, fit_rigid, world_twist_covariance
from screwgraph.estimation.model_selection import select_by_bic, select_by_evidence, select_by_paper_rule
from screwgraph.estimation.noise_scale import fits_at_estimated_noise
from screwgraph.screw import JointType
from screwgraph.trajectory import Trajectory


def check_trajectory(trajectory: Trajectory) -> None:
    """Reject what no joint model can be fitted to (the readers check files more thoroughly)."""
    n, n_min = len(trajectory), (2 if trajectory.has_orientation else 3)
    if n < n_min:
        what = "poses" if trajectory.has_orientation else "positions"
        raise InputError(f"need at least {n_min} {what} to estimate a joint; got {n}", trajectory.source)
    if not np.all(np.isfinite(trajectory.positions_world)):
        raise InputError("positions contain NaN or inf", trajectory.source)
    if trajectory.has_orientation and not np.all(np.isfinite(trajectory.quaternions_xyzw)):
        raise InputError("quaternions contain NaN or inf", trajectory.source)


def estimate_articulation(
    trajectory: Trajectory,
    config: EstimatorConfig = EstimatorConfig(),
    prior: TwistPrior | None = None,
    type_prior: dict[JointType, float] | None = None,
) -> ArticulationEstimate:
    """Estimate the joint from every measurement of ``trajectory`` (batch).

    ``prior`` enters the model of its own type as the affordance factor. The joint type is chosen on
    the maximum-likelihood fits (without the prior: a prior that pulls a fit away from the data must not
    count against its model); ``type_prior`` (joint type -> probability) weighs that choice. Raises
    InputError for unusable data and EstimationError when no model could be fitted.
    """
    fits, report = fit_models(trajectory, config, prior)
    return estimate_from_fits(fits, trajectory.positions_world[0], config.type_rule, type_prior,
                              config=config, has_orientation=trajectory.has_orientation, report_fits=report,
                              twist_prior=prior, far_index=farthest_from_first(trajectory))


def farthest_from_first(trajectory: Trajectory) -> int:
    """The index of the measurement whose position is farthest from the first one's."""
    p = trajectory.positions_world
    return int(np.argmax(np.linalg.norm(p - p[0], axis=1)))


def fit_models(trajectory: Trajectory, config: EstimatorConfig = EstimatorConfig(),
               prior: TwistPrior | None = None) -> tuple[dict[JointType, ModelFit], dict[JointType, ModelFit]]:
    """The fits ``estimate_articulation`` chooses among: rigid and, per the type rule, revolute and prismatic
    (``evidence`` and ``bic`` share them) or the paper's screw; without the prior, and (second dict) with it.

    ``estimate_from_fits`` turns them into an estimate under any rule that uses the same models, so comparing
    the ``evidence`` and ``bic`` rules on one trajectory needs one set of fits.
    """
    check_trajectory(trajectory)
    starts = candidate_twists_world(trajectory)
    models = (JointType.SCREW,) if config.type_rule == "paper" else (JointType.REVOLUTE, JointType.PRISMATIC)
    if config.noise_scale == "estimated":
        fits, config = fits_at_estimated_noise(trajectory, config, models, starts)
    else:
        fits = {JointType.RIGID: fit_rigid(trajectory, config)}
        for model in models:
            fits[model] = fit_joint_model(model, trajectory, config, None, starts)
    report = dict(fits)
    if prior is not None:
        for model in models:
            report[model] = fit_joint_model(model, trajectory, config, prior, starts + [fits[model].twist_world])
    return fits, report


def drop_contradicted_prior(fits: dict[JointType, ModelFit], report_fits: dict[JointType, ModelFit],
                            config: EstimatorConfig) -> tuple[dict[JointType, ModelFit], dict[str, float]]:
    """``report_fits`` with each fit that the prior drags away from the data replaced by the prior-free one.

    ``fits`` are the prior-free (maximum-likelihood) fits, ``report_fits`` the same models with the
    prior. The second dict gives, per replaced model, how much the prior raised the data's cost (see
    ``EstimatorConfig.prior_conflict_probability``). Fits without a known data cost are kept.
    """
    kept, rejected = dict(report_fits), {}
    for model, fit in report_fits.items():
        free = fits.get(model)
        if free is None or fit is free or not (np.isfinite(fit.data_error) and np.isfinite(free.data_error)):
            continue
        rise = fit.data_error - free.data_error
        if rise > config.prior_conflict_cost(model):
            kept[model], rejected[model.value] = free, float(rise)
    return kept, rejected


def estimate_from_fits(
    fits: dict[JointType, ModelFit],
    first_position,
    type_rule: str = "evidence",
    type_prior: dict[JointType, float] | None = None,
    covariance: bool = True,
    probabilities: dict[JointType, float] | None = None,
    joint_covariance: np.ndarray | None = None,
    config: EstimatorConfig = EstimatorConfig(),
    has_orientation: bool = True,
    report_fits: dict[JointType, ModelFit] | None = None,
    twist_prior: TwistPrior | None = None,
    diagnostics: dict | None = None,
    far_index: int | None = None,
) -> ArticulationEstimate:
    """Select the joint type among fitted models and package the chosen fit.

    ``far_index``: the measurement farthest from the first, where theta is made positive (``estimate_from_twist``).

    ``twist_prior`` (the affordance prior, if any) informs the ``evidence`` rule.
    ``type_rule``: ``"evidence"``, ``"bic"``, ``"paper"`` (needs a ``screw`` fit), or ``"fixed"``
    (``fits`` holds the one model to report; ``probabilities`` are passed through). The type is chosen
    on ``fits``; the estimate reported is that type's fit in ``report_fits`` (default ``fits``), unless
    the data contradict the prior in it (``drop_contradicted_prior``: then the prior-free fit).
    ``diagnostics['noise']`` is the noise the fits used and whether it was read from the data (``noise_scale``;
    a noise read within 10 % of the one assumed keeps the assumed one). The
    twist covariance comes from ``joint_covariance`` (of the joint parameters and ``T_world_B``) when
    given, else from the chosen fit's graph when ``covariance`` is True. ``diagnostics`` (those of an
    earlier selection, for the ``fixed`` rule) are passed through under the new ones.
    """
    report_fits = fits if report_fits is None else report_fits
    noise = next(iter(fits.values())).noise or config.noise
    diagnostics = {**(diagnostics or {}), "bic": {m: f.bic for m, f in fits.items()},
                   "noise": {"sigma_position_m": noise.sigma_position_m,
                             "sigma_rotation_rad": noise.rotation_sigmas_rad.tolist(),
                             "estimated": JointType.RIGID in fits
                             and fits[JointType.RIGID].at_rest_probability is not None}}
    report_fits, rejected = drop_contradicted_prior(fits, report_fits, config)
    if rejected:
        diagnostics["prior_rejected"] = rejected
    if twist_prior is not None and twist_prior.joint_type.value in rejected:
        twist_prior = None  # the curvature it predicts is refuted too: back to the prior on hinge radii
    if type_rule == "evidence":
        joint_type, probs = select_by_evidence(fits, noise, has_orientation, config.type_evidence, type_prior,
                                               twist_prior, first_position)
        chosen = report_fits[joint_type]
    elif type_rule == "bic":
        joint_type, probs = select_by_bic(diagnostics["bic"], type_prior, fits[JointType.RIGID].at_rest_probability
                                          if JointType.RIGID in fits else None)
        chosen = report_fits[joint_type]
    elif type_rule == "paper":
        chosen = report_fits[JointType.SCREW]
        joint_type, probs = select_by_paper_rule(chosen.xi_ref), None
        at_rest = fits[JointType.RIGID].at_rest_probability
        if (fits[JointType.RIGID].bic < fits[JointType.SCREW].bic) if at_rest is None else at_rest >= 0.5:
            joint_type = JointType.RIGID
    else:
        (chosen,) = fits.values()
        joint_type, probs = JointType.REVOLUTE if chosen.model is JointType.SCREW else chosen.model, probabilities
    cov = None
    if joint_type is not JointType.RIGID:
        if joint_covariance is not None:
            _, d_xi = twist_and_jacobian(chosen.model, chosen.values, ag.KEY_XI)
            cov = world_twist_covariance(chosen.T_world_ref, chosen.xi_ref, d_xi, joint_covariance)
        elif covariance:
            cov = chosen.twist_covariance_world()
    return estimate_from_twist(joint_type, chosen.twist_world, chosen.thetas, chosen.T_world_ref,
                               first_position, cov, probs, diagnostics, far_index)
