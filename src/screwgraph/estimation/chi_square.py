"""Chi-square tail probabilities and quantiles for whole degrees of freedom, in the standard library alone.

The estimator needs a few chi-square quantiles (the Huber thresholds, the prior-conflict test); importing
``scipy.stats`` for them cost more than the whole estimate of a short file (issue 12: ``screwgraph estimate``
should start fast). For ``k`` whole degrees of freedom the upper tail has a closed form:

* ``k = 2m``: ``Q(x) = exp(-x/2) sum_{j<m} (x/2)^j / j!``;
* ``k = 2m + 1``: ``Q(x) = erfc(sqrt(x/2)) + exp(-x/2) sum_{j=1..m} (x/2)^(j - 1/2) / Gamma(j + 1/2)``.

The quantile is found by bisection on ``Q`` (not on ``1 - Q``, which loses digits near p = 1) to full
double precision.
"""

from __future__ import annotations

import functools
import math

from screwgraph.errors import InputError


def chi2_upper_tail(x: float, dof: int) -> float:
    """``P(X > x)`` for ``X`` chi-square with ``dof`` (a whole number >= 1) degrees of freedom."""
    if x <= 0.0:
        return 1.0
    half = 0.5 * x
    m, odd = divmod(dof, 2)
    if not odd:
        term, total = 1.0, 1.0
        for j in range(1, m):
            term *= half / j
            total += term
        return math.exp(-half) * total
    total, term = 0.0, math.sqrt(half) / math.gamma(1.5)
    for j in range(1, m + 1):
        total += term
        term *= half / (j + 0.5)
    return math.erfc(math.sqrt(half)) + math.exp(-half) * total


@functools.lru_cache(maxsize=256)
def chi2_quantile(p: float, dof: int) -> float:
    """The ``x`` with ``P(X <= x) = p``, for ``0 < p < 1`` and whole ``dof >= 1``."""
    if not (isinstance(dof, int) and dof >= 1):
        raise InputError(f"degrees of freedom must be a whole number of at least 1; got {dof!r}")
    if not 0.0 < p < 1.0:
        raise InputError(f"a chi-square quantile needs a probability strictly between 0 and 1; got {p!r}")
    tail = 1.0 - p
    lo, hi = 0.0, max(1.0, float(dof))
    while chi2_upper_tail(hi, dof) > tail:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if chi2_upper_tail(mid, dof) > tail:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
