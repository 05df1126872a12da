"""Whether the data determine the camera-IMU rotation correction (``docs/smoother.md``,
"The rotation: estimated where the data show it").

The first solve estimates the correction ``r`` (a rotation vector about the IMU axes) with
its marginal covariance ``Σ``. It is kept when the Wald statistic ``w = rᵀ Σ⁻¹ r / s²``
exceeds the chi-square quantile of 3 degrees of freedom at
``smoother.rotation_significance``, ``s = max(1, the detections' residual scale)``
(``smoother.fit``: the a-posteriori variance factor, which widens ``Σ`` when the
detections scatter more than their model says). Where GTSAM cannot compute the marginals
(a nearly singular direction elsewhere in the graph), the likelihood ratio
``2 (cost_held - cost) / s²`` of a solve with the rotation held stands in for ``w`` (the
same chi-square under "no correction"). Otherwise the rotation is held at the configured
extrinsic and the first solve is made again without the variable.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lislam_cli.config.smoother import SmootherSettings
from lislam_cli.core import so3
from lislam_cli.core.chi2 import chi2_quantile
from lislam_cli.smoother.fit import ratios
from lislam_cli.smoother.problem import SmootherInput

__all__ = ["Tested", "decide_rotation", "wald"]

Array = NDArray[np.float64]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Tested:
    """The first solve after the test, and the settings the rest of the smoother uses
    (``estimate_rotation`` off when the rotation is held)."""

    settings: SmootherSettings
    R0: Array | None  # the projection frame (None once nothing is calibrated)
    state: Any  # ``lm.State``
    statistic: float  # w, or the likelihood ratio; NaN when not tested
    correction: Array  # the correction the test saw (the identity when not tested)


def _widening(scale: float) -> float:
    """``s = max(1, scale)`` (1 when the scale is unknown)."""
    return max(1.0, scale) if math.isfinite(scale) else 1.0


def wald(r: Array, cov: Array | None, scale: float) -> float:
    """``rᵀ cov⁻¹ r / s²``, ``s = max(1, scale)`` (NaN when ``cov`` is missing or singular)."""
    if cov is None or not np.all(np.isfinite(cov)):
        return math.nan
    s = _widening(scale)
    try:
        return float(r @ np.linalg.solve(cov, r)) / (s * s)
    except np.linalg.LinAlgError:
        return math.nan


def decide_rotation(
    data: SmootherInput, settings: SmootherSettings, keys: Any, state: Any, R0: Array | None
) -> Tested | Any:
    """The test of the first solve ``state`` (an ``lm.State``) on keyframes ``keys``;
    a ``lm.Failure`` when the solve with the rotation held fails."""
    from lislam_cli.smoother import lm  # noqa: PLC0415 (imports gtsam)

    p = settings.rotation_significance
    if not settings.estimate_rotation or R0 is None or state.start.rotation is None or p == 0.0:
        return Tested(settings, R0, state, math.nan, np.eye(3))
    correction = np.asarray(state.start.rotation, dtype=np.float64)
    r = so3.log(correction)
    scale = ratios(state.graph, state.values).fit().detections
    held_settings = dataclasses.replace(settings, estimate_rotation=False)
    held_R0 = R0 if settings.estimate_translation else None
    # the held solve starts at the configured extrinsic (the identity correction; no
    # variable at all unless the translation is estimated)
    rotation = np.eye(3) if held_R0 is not None else None
    init = dataclasses.replace(state, start=dataclasses.replace(state.start, rotation=rotation))
    held: Any = None
    w = wald(r, lm.rotation_covariance(state, R0), scale)
    if not math.isfinite(w):  # the likelihood ratio instead
        held = lm.solve(data, held_settings, keys, init, held_R0)
        if isinstance(held, lm.Failure):
            return held
        s = _widening(scale)
        w = max(0.0, 2.0 * (held.cost - state.cost)) / (s * s)
    level = chi2_quantile(p, 3)
    if w > level:
        return Tested(settings, R0, state, w, correction)
    log.info(
        "smoother: the camera-IMU rotation correction (%.3f deg) is not significant "
        "(%.1f <= %.1f): held at the configured extrinsic",
        math.degrees(float(np.linalg.norm(r))), w, level,
    )  # fmt: skip
    if held is None:
        held = lm.solve(data, held_settings, keys, init, held_R0)
        if isinstance(held, lm.Failure):
            return held
    held = dataclasses.replace(held, solves=held.solves + state.solves)
    return Tested(held_settings, held_R0, held, w, correction)
