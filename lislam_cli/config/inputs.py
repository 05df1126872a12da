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
      tag_size: 0.16                 # [m] pixel-corner tags: a side, or {id|family|default: side}
      camera:                        # intrinsics of pixel-corner tags (else the log's CameraInfo)
        intrinsics: [fx, fy, cx, cy] # [px]
        distortion_model: plumb_bob  # or none
        distortion: [k1, k2, p1, p2, k3]
      pixel_noise: 0.5               # [px] corner noise (the corners' covariance)
      min_tag_side: 10.0             # [px] smaller tags are dropped
      max_reprojection: 2.0          # [px] tags reprojecting worse are dropped
      max_tilt: 75.0                 # [deg] tags tilted more from the line of sight are dropped
      noise: {sigma0: 0.01, d0: 5.0} # [m] detections without a covariance: sigma0 (1 + (d/d0)^2)
      covariances: true              # false: every detection gets the estimator's constant noise
    ground_truth:
      body_frame: marker             # the frame whose pose the ground truth gives
      world_frame: world             # with body_frame: the /tf transforms used as truth
      map_file: map.yaml             # the true landmark map (YAML or CSV: id, x, y, z)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lislam_cli.config.validate import mapping, number, section, vector
from lislam_cli.core.camera import PinholeCamera
from lislam_cli.core.frames import StaticTransform, Transform, normalize_frame
from lislam_cli.core.noise import RangeNoise
from lislam_cli.errors import ConfigError
from lislam_cli.msgs.detections import VISION_IDS, VISION_POSITIONS, DetectionRules
from lislam_cli.msgs.pixel_tags import CornerRules, TagSizes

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
    """Time offset of the detections and the id/position rules of ``vision_msgs``."""

    time_offset: float = 0.0  # [s]
    vision_id: str = "class_id"
    vision_position: str = "bbox"
    corners: CornerRules = field(default_factory=CornerRules)  # pixel-corner tags
    camera: PinholeCamera | None = None  # their intrinsics (None: the log's CameraInfo)
    noise: RangeNoise | None = None  # covariances of detections without one (None: none)
    covariances: bool = True  # False: covariances dropped (the estimators' constant noise)

    @property
    def time_offset_ns(self) -> int:
        return round(self.time_offset * 1e9)

    @property
    def rules(self) -> DetectionRules:
        return DetectionRules(self.vision_id, self.vision_position)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "time_offset": self.time_offset,
            "vision_id": self.vision_id,
            "vision_position": self.vision_position,
        }
        # the pixel-corner keys only where set: other runs' metadata stays as it was
        c, default = self.corners, CornerRules()
        if c.sizes.configured:
            sizes: dict[int | str, float] = {}
            for by in (c.sizes.by_id, c.sizes.by_family):
                for k, v in by.items():
                    sizes[k] = v
            if c.sizes.default is not None:
                sizes["default"] = c.sizes.default
            out["tag_size"] = sizes
        for name in ("pixel_noise", "min_side", "max_reprojection", "max_tilt"):
            if getattr(c, name) != getattr(default, name):
                out[_CORNER_KEYS[name]] = getattr(c, name)
        if self.noise is not None:
            out["noise"] = {"sigma0": self.noise.sigma0, "d0": self.noise.d0}
        if not self.covariances:
            out["covariances"] = False
        if self.camera is not None:
            cam = self.camera
            out["camera"] = {
                "intrinsics": [cam.fx, cam.fy, cam.cx, cam.cy],
                "distortion_model": "plumb_bob",
                "distortion": list(cam.distortion),
            }
        return out


_CORNER_KEYS = {
    "pixel_noise": "pixel_noise",
    "min_side": "min_tag_side",
    "max_reprojection": "max_reprojection",
    "max_tilt": "max_tilt",
}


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


def _tag_sizes(value: Any) -> TagSizes:
    key = "detections.tag_size"
    if value is None:
        return TagSizes()
    if not isinstance(value, Mapping):
        return TagSizes(default=_positive(key, value))
    by_id: dict[int, float] = {}
    by_family: dict[str, float] = {}
    default = None
    for k, v in value.items():
        side = _positive(f"{key}.{k}", v)
        if isinstance(k, bool) or not isinstance(k, (int, str)) or k == "":
            raise ConfigError(f"config key {key}: {k!r} is neither a tag id nor a family")
        if k == "default":
            default = side
        elif isinstance(k, int):
            by_id[k] = side
        else:
            by_family[k] = side
    return TagSizes(by_id, by_family, default)


def _positive(key: str, value: Any) -> float:
    x = number(key, value)
    if x <= 0.0:
        raise ConfigError(f"config key {key} must be positive, got {value!r}")
    return x


def _camera(data: Any) -> PinholeCamera | None:
    if data is None:
        return None
    key = "detections.camera"
    cam = section(key, mapping(key, data), {"intrinsics", "distortion_model", "distortion"})
    if "intrinsics" not in cam:
        raise ConfigError(f"config key {key} needs intrinsics: [fx, fy, cx, cy]")
    fx, fy, cx, cy = vector(f"{key}.intrinsics", cam["intrinsics"], 4)
    model = cam.get("distortion_model", "plumb_bob" if cam.get("distortion") else "none")
    raw_d = cam.get("distortion", [])
    if not isinstance(raw_d, list) or len(raw_d) > 5:
        raise ConfigError(f"config key {key}.distortion must be a list of up to 5 numbers")
    d = vector(f"{key}.distortion", raw_d, len(raw_d))
    try:
        return PinholeCamera.of([fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0], str(model), d)
    except ConfigError as err:
        raise ConfigError(f"config key {key}: {err}") from err


def _noise(data: Any) -> RangeNoise | None:
    if data is None:
        return None
    key = "detections.noise"
    raw = section(key, mapping(key, data), {"sigma0", "d0"})
    if "sigma0" not in raw:
        raise ConfigError(f"config key {key} needs sigma0 (the noise at zero range, metres)")
    d0 = None if raw.get("d0") is None else _positive(f"{key}.d0", raw["d0"])
    return RangeNoise(_positive(f"{key}.sigma0", raw["sigma0"]), d0)


def _corner_rules(data: Mapping[str, Any]) -> CornerRules:
    default = CornerRules()
    values = {
        name: _positive(f"detections.{key}", data.get(key, getattr(default, name)))
        for name, key in _CORNER_KEYS.items()
    }
    if values["max_tilt"] >= 90.0:
        raise ConfigError("config key detections.max_tilt must be below 90 degrees")
    return CornerRules(_tag_sizes(data.get("tag_size")), **values)


def parse_detections(data: Mapping[str, Any]) -> DetectionConfig:
    """The ``detections`` section."""
    corner_keys = {"tag_size", "camera", "noise", "covariances", *_CORNER_KEYS.values()}
    section("detections", data, {"time_offset", "vision_id", "vision_position", *corner_keys})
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
    return DetectionConfig(
        float(offset),
        values["vision_id"],
        values["vision_position"],
        _corner_rules(data),
        _camera(data.get("camera")),
        _noise(data.get("noise")),
        _flag("detections.covariances", data.get("covariances", True)),
    )


def _flag(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"config key {key} must be true or false, got {value!r}")
    return value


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
