"""The configuration of a log's inputs: frames, detections and ground truth.

The sections ``frames``, ``detections`` and ``ground_truth`` of the YAML configuration
(``config/runconfig.py`` validates the rest; ``docs/inputs.md`` explains every key)::

    frames:
      imu: imu_link                  # the IMU frame [default: frame_id of the IMU messages]
      transforms:                    # static transforms, added to /tf_static's (and
        - parent: imu_link           #   replacing a /tf_static transform of the same child)
          child: camera
          translation: [0.1, 0, 0]   # [m] the child's origin in the parent
          rotation_xyzw: [0, 0, 0, 1]
    detections:
      time_offset: 0.0               # [s] added to the detection stamps (to the IMU clock)
      vision_id: class_id            # vision_msgs id: results[0].hypothesis.class_id, or id
      vision_position: bbox          # vision_msgs position: bbox.center, or hypothesis
      tf_id_patterns: ['tag36h11:([0-9]+)', 'tag_([0-9]+)']  # /tf children: landmarks, ids
    ground_truth:
      body_frame: marker             # the frame whose pose the ground truth gives
      world_frame: world             # with body_frame: the /tf transforms used as truth
      map_file: map.yaml             # the true landmark map (YAML or CSV: id, x, y, z)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lislam_cli.config.validate import section, vector
from lislam_cli.core.frames import StaticTransform, Transform, normalize_frame
from lislam_cli.errors import ConfigError
from lislam_cli.msgs.detections import VISION_IDS, VISION_POSITIONS, DetectionRules
from lislam_cli.msgs.tf_landmarks import DEFAULT_ID_PATTERNS, TfIdRules, check_patterns

__all__ = [
    "DetectionConfig",
    "FrameConfig",
    "GroundTruthConfig",
    "parse_detections",
    "parse_frames",
    "parse_ground_truth",
]


@dataclass(frozen=True)
class FrameConfig:
    """The IMU frame (``None``: from the IMU messages) and extra static transforms."""

    imu: str | None = None
    transforms: tuple[StaticTransform, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {} if self.imu is None else {"imu": self.imu}
        out["transforms"] = [
            {
                "parent": t.parent,
                "child": t.child,
                "translation": [float(c) for c in t.transform.translation],
                "rotation_matrix": [[float(c) for c in row] for row in t.transform.rotation],
            }
            for t in self.transforms
        ]
        return out


@dataclass(frozen=True)
class DetectionConfig:
    """Time offset of the detections, the id/position rules of ``vision_msgs``, and
    which ``/tf`` child frames are landmarks (regular expressions, one group: the id)."""

    time_offset: float = 0.0  # [s]
    vision_id: str = "class_id"
    vision_position: str = "bbox"
    tf_id_patterns: tuple[str, ...] = DEFAULT_ID_PATTERNS

    @property
    def time_offset_ns(self) -> int:
        return round(self.time_offset * 1e9)

    @property
    def rules(self) -> DetectionRules:
        return DetectionRules(self.vision_id, self.vision_position)

    @property
    def tf_rules(self) -> TfIdRules:
        return TfIdRules(self.tf_id_patterns)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "time_offset": self.time_offset,
            "vision_id": self.vision_id,
            "vision_position": self.vision_position,
        }
        if self.tf_id_patterns != DEFAULT_ID_PATTERNS:  # outputs of default runs unchanged
            out["tf_id_patterns"] = list(self.tf_id_patterns)
        return out


@dataclass(frozen=True)
class GroundTruthConfig:
    """Which frame the ground truth gives, and where the true map is."""

    body_frame: str | None = None
    world_frame: str | None = None
    map_file: Path | None = None

    def as_dict(self) -> dict[str, Any]:
        out = {"body_frame": self.body_frame, "world_frame": self.world_frame}
        out["map_file"] = None if self.map_file is None else str(self.map_file)
        return {k: v for k, v in out.items() if v is not None}


def _name(key: str, value: Any) -> str:
    if not isinstance(value, str) or not normalize_frame(value):
        raise ConfigError(f"config key {key} must be a frame name, got {value!r}")
    return normalize_frame(value)


def _transform(key: str, data: Any) -> StaticTransform:
    section(key, data, {"parent", "child", "translation", "rotation_xyzw"})
    for needed in ("parent", "child"):
        if needed not in data:
            raise ConfigError(f"config key {key} needs {needed}")
    parent, child = _name(f"{key}.parent", data["parent"]), _name(f"{key}.child", data["child"])
    if parent == child:
        raise ConfigError(f"config key {key}: parent and child are both {parent!r}")
    t = vector(f"{key}.translation", data.get("translation", [0.0, 0.0, 0.0]), 3)
    q = vector(f"{key}.rotation_xyzw", data.get("rotation_xyzw", [0.0, 0.0, 0.0, 1.0]), 4)
    if np.linalg.norm(q) < 1e-9:
        raise ConfigError(f"config key {key}.rotation_xyzw must be nonzero")
    return StaticTransform(parent, child, Transform.from_quaternion(t, q))


def parse_frames(data: Mapping[str, Any]) -> FrameConfig:
    """The ``frames`` section."""
    section("frames", data, {"imu", "transforms"})
    imu = _name("frames.imu", data["imu"]) if data.get("imu") is not None else None
    items = data.get("transforms", [])
    if not isinstance(items, list):
        raise ConfigError(f"config key frames.transforms must be a list, got {items!r}")
    transforms = tuple(_transform(f"frames.transforms[{i}]", t) for i, t in enumerate(items))
    return FrameConfig(imu, transforms)


def parse_detections(data: Mapping[str, Any]) -> DetectionConfig:
    """The ``detections`` section."""
    section("detections", data, {"time_offset", "vision_id", "vision_position", "tf_id_patterns"})
    offset = data.get("time_offset", 0.0)
    if (
        isinstance(offset, bool)
        or not isinstance(offset, (int, float))
        or not math.isfinite(offset)
    ):
        raise ConfigError(f"config key detections.time_offset must be a number, got {offset!r}")
    choices = {"vision_id": VISION_IDS, "vision_position": VISION_POSITIONS}
    values = {}
    for key, allowed in choices.items():
        value = data.get(key, allowed[0])
        if value not in allowed:
            raise ConfigError(
                f"config key detections.{key} must be one of {', '.join(allowed)}, got {value!r}"
            )
        values[key] = str(value)
    patterns: tuple[str, ...] = DEFAULT_ID_PATTERNS
    if data.get("tf_id_patterns") is not None:
        given = data["tf_id_patterns"]
        if not isinstance(given, list):
            given = [given]
        patterns = check_patterns("detections.tf_id_patterns", given)
    return DetectionConfig(float(offset), values["vision_id"], values["vision_position"], patterns)


def parse_ground_truth(data: Mapping[str, Any], base: Path | None = None) -> GroundTruthConfig:
    """The ``ground_truth`` section; a relative ``map_file`` is relative to ``base``."""
    section("ground_truth", data, {"body_frame", "world_frame", "map_file"})
    frames = {
        key: _name(f"ground_truth.{key}", data[key]) if data.get(key) is not None else None
        for key in ("body_frame", "world_frame")
    }
    map_file = None
    if data.get("map_file") is not None:
        value = data["map_file"]
        if not isinstance(value, str) or not value:
            raise ConfigError(f"config key ground_truth.map_file must be a path, got {value!r}")
        map_file = Path(value)
        if not map_file.is_absolute() and base is not None:
            map_file = base / map_file
    return GroundTruthConfig(frames["body_frame"], frames["world_frame"], map_file)
