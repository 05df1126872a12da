"""The configuration of the offline smoother (``smoother:``): validated frozen values.

``enabled`` is ``None`` by default: on when the ``smooth`` extra (gtsam) is installed.
Noise densities are per square-root hertz; every value is checked here, once.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from lislam_cli.errors import ConfigError

__all__ = ["ROBUST_KERNELS", "SmootherSettings", "parse_smoother"]

#: Robust kernels of the detection factors (``none``: plain least squares).
ROBUST_KERNELS = ("cauchy", "huber", "none")


@dataclass(frozen=True)
class SmootherSettings:
    """The batch smoother after the observer (``docs/smoother.md``)."""

    enabled: bool | None = None  # None: on when gtsam is installed
    gyro_noise: float = 1e-3  # [rad/s/sqrt(Hz)]
    accel_noise: float = 1e-2  # [m/s^2/sqrt(Hz)]
    gyro_walk: float = 1e-4  # [rad/s^2/sqrt(Hz)] bias random walk
    accel_walk: float = 1e-3  # [m/s^3/sqrt(Hz)]
    landmark_noise: float = 0.01  # [m] per axis, every detection
    robust: str = "cauchy"
    robust_width: float = 3.0  # the kernel's width in standard deviations
    max_iterations: int = 400  # a bound on LM's work per solve; its stop is cost_tolerance
    cost_tolerance: float = 1e-3  # LM stops when an iteration lowers the cost (half chi^2) less
    estimate_rotation: bool = True  # a constant camera-IMU rotation (correction)
    estimate_time_offset: bool = True  # a constant detection time offset
    max_time_offset: float = 0.2  # [s] the largest offset searched
    time_offset_step: float = 0.005  # [s] the first solves are at +-this
    time_offset_solves: int = 8  # at most this many solves to find the offset
    rotation_prior: float = 0.1  # [rad] standard deviation of the rotation correction
    # the correction is kept when its Wald test rejects "none" at this level (the
    # detections' residual scale applied); else held at the configured extrinsic; 0: kept
    rotation_significance: float = 0.999
    estimate_translation: bool = False  # a constant camera-IMU translation (correction)
    translation_prior: float = 0.1  # [m] standard deviation of the translation correction
    translation_solves: int = 24  # at most this many solves to find the translation
    segment_length: float = 120.0  # [s] a longer log is solved in segments of about this
    segment_overlap: float = 10.0  # [s] each segment is solved this far past its join
    max_keyframe_gap: float = 0.25  # [s] IMU-only keyframes fill longer gaps between frames
    detect_rest: bool = True  # zero-velocity priors where the IMU and detections show a rest

    def active(self, available: bool) -> bool:
        """Whether a run smooths (``available``: gtsam can be imported)."""
        return available if self.enabled is None else self.enabled

    def as_dict(self) -> dict[str, Any]:
        """A plain, YAML-serialisable view."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


_POSITIVE = (
    "gyro_noise", "accel_noise", "gyro_walk", "accel_walk", "landmark_noise", "robust_width",
    "cost_tolerance", "rotation_prior", "max_time_offset", "time_offset_step",
    "translation_prior", "segment_length", "segment_overlap", "max_keyframe_gap",
)  # fmt: skip
_FLAGS = ("estimate_rotation", "estimate_time_offset", "estimate_translation", "detect_rest")
_COUNTS = ("max_iterations", "time_offset_solves", "translation_solves")


def _positive(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"config key smoother.{key} must be a number, got {value!r}")
    if not math.isfinite(value) or value <= 0.0:
        raise ConfigError(f"config key smoother.{key} must be finite and > 0, got {value!r}")
    return float(value)


def parse_smoother(data: Mapping[str, Any] | bool) -> SmootherSettings:
    """``smoother:`` of a configuration file (``false``: off, ``true``: on)."""
    if isinstance(data, bool):
        return SmootherSettings(enabled=data)
    allowed = {f.name for f in fields(SmootherSettings)}
    if "relative_tolerance" in data:
        raise ConfigError(
            "config key smoother.relative_tolerance was replaced by smoother.cost_tolerance: "
            "LM stops when an iteration lowers the cost (half a chi-square) by less than it"
        )
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(
            f"unknown config key smoother.{unknown[0]} (allowed: {', '.join(sorted(allowed))})"
        )
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key == "enabled" or key in _FLAGS:
            if not isinstance(value, bool) and not (key == "enabled" and value is None):
                raise ConfigError(f"config key smoother.{key} must be true or false")
            values[key] = value
        elif key in _POSITIVE:
            values[key] = _positive(key, value)
        elif key in _COUNTS:
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"config key smoother.{key} must be an integer >= 1")
            values[key] = value
        elif key == "rotation_significance":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"config key smoother.{key} must be a number, got {value!r}")
            if not 0.0 <= value < 1.0:
                raise ConfigError(f"config key smoother.{key} must be in [0, 1), got {value!r}")
            values[key] = float(value)
        elif key == "robust":
            if value not in ROBUST_KERNELS:
                raise ConfigError(
                    f"config key smoother.robust must be one of {', '.join(ROBUST_KERNELS)}, "
                    f"got {value!r}"
                )
            values[key] = value
    return SmootherSettings(**values)
