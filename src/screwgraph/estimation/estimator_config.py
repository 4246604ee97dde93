"""The estimator's settings, shared by the batch and the online estimator."""

from __future__ import annotations

from dataclasses import dataclass, field

from screwgraph.errors import InputError
from screwgraph.estimation import articulation_graph as ag
from screwgraph.estimation.type_evidence import TypeEvidenceConfig
from screwgraph.noise_profile import MeasurementNoise

TYPE_RULES = ("evidence", "bic", "paper")


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the estimator.

    Attributes:
        noise: standard deviations of one measurement (default 1 mm, 0.5 degrees).
        robust: Huber kernel on the kinematic factors, so a few outliers lose weight.
        type_rule: ``"evidence"`` (fit revolute and prismatic; curvature Bayes factor with a prior on
            hinge radii, see ``type_evidence``), ``"bic"`` (compare the fits by BIC) or ``"paper"`` (fit
            the unconstrained screw; ``|omega| < 0.01`` after normalising means prismatic).
        type_evidence: priors and losses of the ``evidence`` rule.
        model_sigma_ratio: articulation factor sigma as a fraction of the measurement sigma.
        max_iterations: Levenberg-Marquardt iteration limit per start.
    """

    noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    robust: bool = True
    type_rule: str = "evidence"
    type_evidence: TypeEvidenceConfig = field(default_factory=TypeEvidenceConfig)
    model_sigma_ratio: float = 0.1
    max_iterations: int = 50

    def __post_init__(self):
        if self.type_rule not in TYPE_RULES:
            raise InputError(f"type_rule must be one of {', '.join(TYPE_RULES)}; got {self.type_rule!r}")

    def graph_settings(self, position_only: bool) -> ag.GraphSettings:
        return ag.GraphSettings(self.noise, position_only, self.robust, self.model_sigma_ratio)
