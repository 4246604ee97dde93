"""Joint-type selection: which model explains the measurements, and how sure we are.

Two rules:

* ``bic`` (default): fit the rigid, prismatic and revolute models and compare their Bayesian
  information criteria ``BIC = -2 log L + k log n`` (``k`` free parameters, ``n`` scalar
  observations). The BIC differences give approximate posterior type probabilities
  ``p(m) ~ prior(m) exp(-BIC_m / 2)``, which is what a caller should look at when a short motion
  cannot tell a large door from a drawer.
* ``paper``: fit the unconstrained screw, normalise the twist (in the grasp frame) to unit norm and
  call it prismatic when ``|omega| < 0.01``. No probabilities; reported for comparison.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from screwgraph.screw import JointType, paper_joint_type


def type_probabilities(bics: Mapping[str, float], prior: Mapping[str, float] | None = None) -> dict[str, float]:
    """Posterior probabilities of the models from their BICs and an optional prior over models."""
    names = list(bics)
    log_w = np.array([-0.5 * bics[m] for m in names])
    if prior is not None:
        log_w = log_w + np.log([max(prior.get(m, 0.0), 1e-300) for m in names])
    log_w -= log_w.max()
    w = np.exp(log_w)
    w /= w.sum()
    return {m: float(p) for m, p in zip(names, w)}


def select_by_bic(bics: Mapping[str, float], prior: Mapping[str, float] | None = None):
    """The most probable joint type and all type probabilities."""
    probs = type_probabilities(bics, prior)
    best = max(probs, key=probs.get)
    return JointType(best), probs


def select_by_paper_rule(xi_ref: np.ndarray) -> JointType:
    """The paper's threshold on the normalised screw fitted without a type constraint."""
    return paper_joint_type(xi_ref)
