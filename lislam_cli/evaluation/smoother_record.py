"""The smoother's record of a run read back from the output's metadata (the ``smoother_*``
keys ``run.smoothed.metadata`` writes): the solve, the calibration with its standard
deviations and the residuals against the noise model, for ``lislam report`` and
``metrics.json``. Keys an older output lacks read as NaN."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from lislam_cli.core import so3

__all__ = ["SmootherRecord", "read_record"]

Triple = tuple[float, float, float]


@dataclass(frozen=True)
class SmootherRecord:
    """What the smoother did. Angles in degrees, times in milliseconds, lengths in
    millimetres; a calibration that was not estimated is None."""

    converged: bool
    reason: str
    solves: int
    iterations: int
    final_cost: float
    rotation_deg: float | None  # the camera-IMU rotation correction's angle
    rotation_sigma_deg: Triple | None  # about the IMU's x, y, z
    rotation_held_deg: float | None  # held: the correction the significance test rejected
    rotation_statistic: float  # that test's statistic (NaN: not tested)
    time_offset_ms: float | None
    time_offset_sigma_ms: float | None
    translation_mm: Triple | None  # the camera-IMU translation correction, IMU axes
    translation_sigma_mm: Triple | None
    rests: int
    rest_seconds: float
    residual_scale_detections: float  # in the noise model's standard deviations
    residual_scale_imu: float

    def as_dict(self) -> dict[str, Any]:
        """A plain view (``metrics.json``'s ``smoother``)."""
        return asdict(self)


def _float(meta: Mapping[str, str], key: str) -> float:
    try:
        return float(meta[key])
    except (KeyError, ValueError):
        return math.nan


def _floats(meta: Mapping[str, str], key: str, n: int) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in meta[key].split())
    except (KeyError, ValueError):
        return (math.nan,) * n
    return values if len(values) == n else (math.nan,) * n


def _triple(values: tuple[float, ...], scale: float) -> Triple:
    return (values[0] * scale, values[1] * scale, values[2] * scale)


def _angle_deg(xyzw: tuple[float, ...]) -> float:
    q = np.array(xyzw)
    if not np.isfinite(q).all():
        return math.nan
    return math.degrees(float(np.linalg.norm(so3.log(so3.from_quaternion_xyzw(q)))))


def _int(meta: Mapping[str, str], key: str) -> int:
    try:
        return int(meta[key])
    except (KeyError, ValueError):
        return 0


def read_record(meta: Mapping[str, str]) -> SmootherRecord | None:
    """The record of a run's metadata; None when the run did not smooth."""
    if "smoother_converged" not in meta:
        return None

    def flag(key: str) -> bool:
        return meta.get(key) == "true"

    rotation = sigma = held = offset = offset_sigma = translation = t_sigma = None
    statistic = _float(meta, "smoother_rotation_statistic")
    if flag("smoother_rotation_estimated"):
        rotation = _angle_deg(_floats(meta, "smoother_rotation_xyzw", 4))
        sigma = _triple(_floats(meta, "smoother_rotation_sigma", 3), math.degrees(1.0))
    elif math.isfinite(statistic):
        held = _angle_deg(_floats(meta, "smoother_rotation_tested_xyzw", 4))
    if flag("smoother_time_offset_estimated"):
        offset = _float(meta, "smoother_time_offset") * 1e3
        offset_sigma = _float(meta, "smoother_time_offset_sigma") * 1e3
    if flag("smoother_translation_estimated"):
        translation = _triple(_floats(meta, "smoother_translation", 3), 1e3)
        t_sigma = _triple(_floats(meta, "smoother_translation_sigma", 3), 1e3)
    return SmootherRecord(
        converged=flag("smoother_converged"),
        reason=meta.get("smoother_reason", ""),
        solves=_int(meta, "smoother_solves"),
        iterations=_int(meta, "smoother_iterations"),
        final_cost=_float(meta, "smoother_final_cost"),
        rotation_deg=rotation,
        rotation_sigma_deg=sigma,
        rotation_held_deg=held,
        rotation_statistic=statistic,
        time_offset_ms=offset,
        time_offset_sigma_ms=offset_sigma,
        translation_mm=translation,
        translation_sigma_mm=t_sigma,
        rests=_int(meta, "smoother_rests"),
        rest_seconds=_float(meta, "smoother_rest_seconds"),
        residual_scale_detections=_float(meta, "smoother_residual_scale_detections"),
        residual_scale_imu=_float(meta, "smoother_residual_scale_imu"),
    )
