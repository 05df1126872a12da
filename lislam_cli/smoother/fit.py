"""How the noise model fits a solution: its residuals in the model's own standard
deviations, per kind of factor (``docs/smoother.md``, "The noise model against the
residuals").

For a factor ``f`` of dimension ``k`` with residual ``r_f`` and (non-robust) covariance
``Σ_f``, ``q_f = r_fᵀ Σ_f⁻¹ r_f`` is chi-square with ``k`` degrees of freedom when the model
is right, and ``s²`` times that when every standard deviation is ``s`` times too small.
The scale of a kind is ``s = √median(q_f / m_k)``, ``m_k`` the median of chi-square with
``k`` degrees of freedom: about 1 when the model fits, 2 when the data scatter twice as
much as it says, 0.2 when it is five times too loose. The median ignores up to half the
factors (wrong ids, outliers the robust kernel discounts). The estimate absorbs part of
the noise (the residuals of a least-squares fit are smaller than the noise by the share
of the variables), so a model that fits shows a little below 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.chi2 import chi2_quantile

__all__ = ["DETECTION_FACTORS", "IMU_FACTORS", "LABEL", "Fit", "Ratios", "ratios"]

Array = NDArray[np.float64]

#: The factor classes of a detection (``smoother.factors``: a bearing-range factor, or with
#: the calibration a projection and a range factor) and of the IMU between keyframes.
DETECTION_FACTORS = (
    "BearingRangeFactor3D",
    "ProjectionFactorPPPCal3_S2",
    "RangeFactor3D",
    "RangeFactorWithTransform3D",
)
IMU_FACTORS = ("CombinedImuFactor",)
#: How the run summary and the report name the scales.
LABEL = "residuals in the noise model's standard deviations (median; 1: as modelled)"


@dataclass(frozen=True, eq=False)
class Ratios:
    """``q_f / m_k`` of every detection factor and every IMU factor of one or more solves."""

    detections: Array
    imu: Array

    @staticmethod
    def join(parts: list[Ratios]) -> Ratios:
        """The ratios of several solves (the segments of a log) as one value."""
        empty = np.zeros(0)
        return Ratios(
            np.concatenate([empty, *(p.detections for p in parts)]),
            np.concatenate([empty, *(p.imu for p in parts)]),
        )

    def fit(self) -> Fit:
        """The scales (NaN for a kind with no factor)."""
        return Fit(_scale(self.detections), _scale(self.imu))


@dataclass(frozen=True)
class Fit:
    """The residuals' scale in the model's standard deviations, per kind (1: as modelled)."""

    detections: float = math.nan
    imu: float = math.nan


def _scale(r: Array) -> float:
    return math.sqrt(float(np.median(r))) if len(r) else math.nan


def ratios(graph: Any, values: Any) -> Ratios:
    """The ratios of the detection and IMU factors of a solved GTSAM graph at ``values``
    (whitened by each factor's own noise model, the robust kernel's weight left out)."""
    found: dict[str, list[float]] = {"det": [], "imu": []}
    medians: dict[int, float] = {}
    for i in range(graph.size()):
        f = graph.at(i)
        name = type(f).__name__
        kind = "det" if name in DETECTION_FACTORS else "imu" if name in IMU_FACTORS else None
        if kind is None:
            continue
        noise = f.noiseModel()
        base = noise.noise() if hasattr(noise, "noise") else noise  # a robust model's own
        w = np.asarray(base.whiten(f.unwhitenedError(values)), dtype=np.float64)
        k = len(w)
        if k not in medians:
            medians[k] = chi2_quantile(0.5, k)
        found[kind].append(float(w @ w) / medians[k])
    return Ratios(np.array(found["det"]), np.array(found["imu"]))
