"""Chi-square quantiles (Wilson-Hilferty) against exact values from closed forms."""

from __future__ import annotations

import math

import pytest

from lislam_cli.core.chi2 import chi2_quantile


def _sf_3(x: float) -> float:
    """P(chi2(3) > x), exact."""
    return math.erfc(math.sqrt(x / 2)) + math.sqrt(2 * x / math.pi) * math.exp(-x / 2)


def _sf_even(x: float, dof: int) -> float:
    """P(chi2(dof) > x) for even ``dof``, exact."""
    return math.exp(-x / 2) * sum((x / 2) ** k / math.factorial(k) for k in range(dof // 2))


@pytest.mark.parametrize(
    ("dof", "q", "rel"),
    [(3, 0.99, 0.01), (30, 0.99, 0.01), (30, 1 - 1e-5, 0.01), (60, 1 - 1e-6, 0.01),
     (3, 1 - 1e-5, 0.06), (3, 1 - 1e-6, 0.08)],
)  # fmt: skip
def test_the_quantile_is_close_and_never_below_at_small_dof(dof: int, q: float, rel: float) -> None:
    x = chi2_quantile(q, dof)
    p = _sf_3(x) if dof == 3 else _sf_even(x, dof)
    lo, hi = 0.0, 1e4
    for _ in range(200):  # the exact quantile by bisection on the survival function
        mid = (lo + hi) / 2
        lo, hi = (
            (mid, hi) if (_sf_3(mid) if dof == 3 else _sf_even(mid, dof)) > 1 - q else (lo, mid)
        )
    assert x == pytest.approx(lo, rel=rel)
    if dof == 3:
        assert p <= 1 - q  # conservative at 3 degrees of freedom: a test rejects less often


def test_large_dof_is_accurate() -> None:
    # chi2(dof) ~ dof + z sqrt(2 dof) for large dof; z(0.99) = 2.3263
    dof = 30000
    assert chi2_quantile(0.99, dof) == pytest.approx(dof + 2.3263 * math.sqrt(2 * dof), rel=1e-3)


@pytest.mark.parametrize("q", [0.5, 0.9, 0.99, 1 - 1e-6])
def test_one_and_two_degrees_of_freedom_are_exact(q: float) -> None:
    x1, x2 = chi2_quantile(q, 1), chi2_quantile(q, 2)
    assert math.erfc(math.sqrt(x1 / 2)) == pytest.approx(1 - q, rel=1e-9)  # P(chi2(1) > x)
    assert _sf_even(x2, 2) == pytest.approx(1 - q, rel=1e-9)
