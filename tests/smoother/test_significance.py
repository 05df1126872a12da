"""The camera-IMU rotation's significance test (``smoother.significance``)."""

from __future__ import annotations

import math

import numpy as np

from lislam_cli.core.chi2 import chi2_quantile
from lislam_cli.smoother.significance import wald


def test_wald_is_the_chi_square_of_the_correction() -> None:
    cov = np.diag([1e-6, 4e-6, 9e-6])  # sigmas 1, 2, 3 mrad
    r = np.array([3e-3, 0.0, -3e-3])
    assert math.isclose(wald(r, cov, 1.0), 9.0 + 1.0)
    # correlated: r' cov^-1 r, not the sum over the diagonal
    c = np.array([[1.0, 0.9, 0.0], [0.9, 1.0, 0.0], [0.0, 0.0, 1.0]]) * 1e-6
    r = np.array([1e-3, 1e-3, 0.0])
    assert math.isclose(wald(r, c, 1.0), 2.0 / 1.9, rel_tol=1e-12)


def test_wald_widens_by_the_detections_scale_never_narrows() -> None:
    cov = np.eye(3) * 1e-6
    r = np.array([4e-3, 0.0, 0.0])
    assert math.isclose(wald(r, cov, 2.0), 4.0)  # detections scattering twice their model
    assert math.isclose(wald(r, cov, 0.5), 16.0)  # a loose model: the covariance as it is
    assert math.isclose(wald(r, cov, math.nan), 16.0)


def test_wald_without_a_covariance_is_nan() -> None:
    r = np.array([1e-3, 0.0, 0.0])
    assert math.isnan(wald(r, None, 1.0))
    assert math.isnan(wald(r, np.full((3, 3), np.nan), 1.0))
    assert math.isnan(wald(r, np.zeros((3, 3)), 1.0))  # singular


def test_the_default_level() -> None:
    """0.999 with 3 degrees of freedom: 16.27 exactly; Wilson-Hilferty's 16.55 (2 %)."""
    assert math.isclose(chi2_quantile(0.999, 3), 16.266, rel_tol=0.02)
