"""The estimator's settings, shared by the batch and the online estimator."""

from __future__ import annotations

from dataclasses import dataclass, field

from screwgraph.errors import InputError
from screwgraph.estimation import articulation_graph as ag
from screwgraph.estimation.chi_square import chi2_quantile
from screwgraph.estimation.type_evidence import TypeEvidenceConfig
from screwgraph.noise_profile import MeasurementNoise

TYPE_RULES = ("evidence", "bic", "paper")
ANGLE_FORMS = ("variables", "eliminated")
NOISE_SCALES = ("estimated", "given")


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the estimator.

    Attributes:
        noise: standard deviations of one measurement (default 1 mm, 0.5 degrees); with ``noise_scale``
            ``"estimated"`` only the batch estimator's starting assumption.
        noise_scale: ``"estimated"`` (default): the batch estimator reads the noise from the residuals of its
            best moving fit and fits again with it (``noise_scale`` module; reported in the estimate's
            ``diagnostics['noise']``), so that the type choice works whether the data are ten times cleaner
            or noisier than ``noise`` says; ``"given"``: ``noise`` as it is. The online estimator always
            uses ``noise`` as given (the robot's own poses, whose noise is known).
        robust: Huber kernel on the kinematic factors, so a few outliers lose weight.
        type_rule: ``"evidence"`` (fit revolute and prismatic; curvature Bayes factor with a prior on
            hinge radii, see ``type_evidence``), ``"bic"`` (compare the fits by BIC) or ``"paper"`` (fit
            the unconstrained screw; ``|omega| < 0.01`` after normalising means prismatic).
        type_evidence: priors and losses of the ``evidence`` rule.
        model_sigma_ratio: articulation factor sigma as a fraction of the measurement sigma.
        max_iterations: Levenberg-Marquardt iteration limit per start.
        prior_conflict_probability: the affordance prior is dropped from a model's reported fit when it
            raises the data's cost (``data_error``, GTSAM's half chi-square) above that of the prior-free
            fit by more than half the chi-square quantile of this probability, with the model's degrees
            of freedom (revolute 4, prismatic 2): the motion then contradicts the prior, and the estimate
            follows the motion (see ``ArticulationEstimate.diagnostics['prior_rejected']``). A network
            prior can be confidently wrong: measured on a campaign flap, a prior 125 deg off with 1 deg
            standard deviations held the revolute fit at 18 times the prior-free cost. None keeps the
            prior whatever the data say.
        angles: how the graph holds each measurement's part pose and angle: ``"eliminated"`` (the
            default: both eliminated inside one factor of all measurements, ``projected_articulation_factor``;
            the same fit at a fraction of the cost, issue 12) or ``"variables"`` (the paper's graph: a
            Pose3 and an angle per measurement, kept as the reference).
    """

    noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    robust: bool = True
    type_rule: str = "evidence"
    type_evidence: TypeEvidenceConfig = field(default_factory=TypeEvidenceConfig)
    model_sigma_ratio: float = 0.1
    max_iterations: int = 50
    prior_conflict_probability: float | None = 0.999
    angles: str = "eliminated"
    noise_scale: str = "estimated"

    def __post_init__(self):
        if self.type_rule not in TYPE_RULES:
            raise InputError(f"type_rule must be one of {', '.join(TYPE_RULES)}; got {self.type_rule!r}")
        if self.angles not in ANGLE_FORMS:
            raise InputError(f"angles must be one of {', '.join(ANGLE_FORMS)}; got {self.angles!r}")
        if self.noise_scale not in NOISE_SCALES:
            raise InputError(f"noise_scale must be one of {', '.join(NOISE_SCALES)}; got {self.noise_scale!r}")
        p = self.prior_conflict_probability
        if p is not None and not (isinstance(p, (int, float)) and 0.0 < p < 1.0):
            raise InputError(f"prior_conflict_probability must lie strictly between 0 and 1 (or be None); got {p!r}")

    def prior_conflict_cost(self, model) -> float:
        """The rise of a fit's data cost, caused by the prior, beyond which the prior is dropped (inf: never)."""
        if self.prior_conflict_probability is None:
            return float("inf")
        return 0.5 * float(chi2_quantile(self.prior_conflict_probability, ag.MODEL_DOF[model]))

    def graph_settings(self, position_only: bool) -> ag.GraphSettings:
        return ag.GraphSettings(self.noise, position_only, self.robust, self.model_sigma_ratio)
