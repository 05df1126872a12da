"""Quantiles of the chi-square distribution (Wilson-Hilferty), for every consistency test."""

from __future__ import annotations

import math
from statistics import NormalDist

__all__ = ["chi2_quantile"]


def chi2_quantile(q: float, dof: int) -> float:
    """The ``q`` quantile of chi-square with ``dof`` degrees of freedom: exact for 1 and 2
    (closed forms), else Wilson-Hilferty (within 1 % of the exact value from 3 degrees of
    freedom at q = 0.99)."""
    if dof == 1:
        return NormalDist().inv_cdf(0.5 + 0.5 * q) ** 2
    if dof == 2:
        return -2.0 * math.log(1.0 - q)
    z = NormalDist().inv_cdf(q)
    c = 2.0 / (9.0 * dof)
    return dof * (1.0 - c + z * math.sqrt(c)) ** 3
