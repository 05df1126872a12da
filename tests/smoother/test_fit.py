"""The residuals against the noise model (``smoother.fit``): the scale of factors whose
noise is known, with outliers, per kind."""

from __future__ import annotations

import math

import numpy as np
import pytest

gtsam = pytest.importorskip("gtsam")

from lislam_cli.core.chi2 import chi2_quantile  # noqa: E402
from lislam_cli.smoother.fit import Fit, Ratios, ratios  # noqa: E402

SIGMA = 0.01  # [m] the model's standard deviation per axis
ROBUST = gtsam.noiseModel.mEstimator.Cauchy.Create(3.0)


def _graph(scale: float, n: int, outliers: float = 0.0, seed: int = 0) -> tuple[object, object]:
    """``n`` bearing-range detections of landmarks seen from one pose at their true values,
    the measurements perturbed by ``scale`` times the model's noise (a share
    ``outliers`` of them moved by a metre), and a prior (not a detection: not counted)."""
    rng = np.random.default_rng(seed)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    x = gtsam.symbol("x", 0)
    values.insert(x, gtsam.Pose3())
    graph.add(gtsam.PriorFactorPose3(x, gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1e-9)))
    for j in range(n):
        p = rng.uniform(1.0, 4.0, 3)
        r = float(np.linalg.norm(p))
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([SIGMA / r, SIGMA / r, SIGMA]))
        robust = gtsam.noiseModel.Robust.Create(ROBUST, noise)
        key = gtsam.symbol("l", j)
        values.insert(key, p)
        y = p + scale * SIGMA * rng.standard_normal(3)
        if rng.random() < outliers:
            y = y + rng.normal(0.0, 1.0, 3)
        r_y = float(np.linalg.norm(y))
        graph.add(gtsam.BearingRangeFactor3D(x, key, gtsam.Unit3(y), r_y, robust))
    return graph, values


@pytest.mark.parametrize("scale", [0.5, 1.0, 2.0])
def test_the_scale_of_known_noise(scale: float) -> None:
    fit = ratios(*_graph(scale, 4000)).fit()
    assert fit.detections == pytest.approx(scale, rel=0.05)
    assert math.isnan(fit.imu)  # no IMU factor in the graph


def test_outliers_leave_the_scale() -> None:
    """A fifth of the detections a metre off (wrong ids): the median ignores them."""
    clean = ratios(*_graph(1.0, 4000)).fit().detections
    bad = ratios(*_graph(1.0, 4000, outliers=0.2)).fit().detections
    assert clean == pytest.approx(1.0, rel=0.05)
    assert bad == pytest.approx(clean, rel=0.25)
    assert bad < 1.5


def test_segments_join() -> None:
    a, b = ratios(*_graph(1.0, 500, seed=1)), ratios(*_graph(2.0, 1500, seed=2))
    joined = Ratios.join([a, b])
    assert len(joined.detections) == 2000
    assert np.median(joined.detections) == pytest.approx(np.median(np.concatenate(
        [a.detections, b.detections])))  # fmt: skip
    assert math.isnan(Ratios.join([]).fit().detections)
    assert math.isnan(Fit().imu)


def test_chi2_medians() -> None:
    assert chi2_quantile(0.5, 1) == pytest.approx(0.454936, abs=1e-6)
    assert chi2_quantile(0.5, 2) == pytest.approx(1.386294, abs=1e-6)
    assert chi2_quantile(0.5, 3) == pytest.approx(2.365974, rel=0.01)  # Wilson-Hilferty
    assert chi2_quantile(0.5, 15) == pytest.approx(14.338860, rel=0.01)
