"""The estimator's own chi-square quantiles and log-Bessel term against scipy (which the estimator no longer imports).

Tolerances: relative 1e-9 on quantiles (bisection to full precision; the closed-form tails agree with scipy's
to ~1e-14 where p <= 0.999999) and 1e-12 on ``log(i0e)`` (numpy's Cephes ``i0`` below 700, a four-term
asymptotic series above, whose first neglected term is below 1e-13 there).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import i0e
from scipy.stats import chi2

from screwgraph.errors import InputError
from screwgraph.estimation.chi_square import chi2_quantile, chi2_upper_tail
from screwgraph.estimation.type_evidence import log_i0e


@pytest.mark.parametrize("dof", range(1, 13))
def test_quantiles_and_tails_match_scipy(dof) -> None:
    for p in (0.01, 0.5, 0.9, 0.99, 0.999, 0.999999):
        assert chi2_quantile(p, dof) == pytest.approx(chi2.ppf(p, dof), rel=1e-9)
    for x in (1e-3, 0.5, 3.0, 20.0, 80.0):
        assert chi2_upper_tail(x, dof) == pytest.approx(chi2.sf(x, dof), rel=1e-9)


@pytest.mark.parametrize("p,dof,message", [(1.0, 3, "strictly between 0 and 1"), (0.0, 3, "strictly between"),
                                           (0.5, 0, "whole number"), (0.5, 2.5, "whole number")])
def test_bad_quantile_requests_are_refused(p, dof, message) -> None:
    with pytest.raises(InputError, match=message):
        chi2_quantile(p, dof)


def test_log_i0e_matches_scipy_across_the_switch_to_the_asymptotic_series() -> None:
    x = np.r_[0.0, np.geomspace(1e-8, 1e6, 400), 699.999, 700.0, 700.001]
    np.testing.assert_allclose(log_i0e(x), np.log(i0e(x)), rtol=0.0, atol=1e-12)
