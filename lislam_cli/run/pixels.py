"""Pixel-corner detections in ``lislam run``: the camera they need, and their conversion.

The intrinsics are ``detections.camera`` of the configuration when set, else the first
``sensor_msgs/CameraInfo`` of the camera-info topic (read before the stream, like
``/tf_static``; a camera's intrinsics are taken as constant): ``topics.camera_info``, else
the only ``CameraInfo`` topic, else the one in the detection topic's namespace
(``/cam/tags`` -> ``/cam/camera_info``). The tags' positions come from
``msgs.pixel_tags.frame_from_corners``; the tags dropped are counted by reason.
"""

from __future__ import annotations

from collections.abc import Mapping

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core.camera import PinholeCamera
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.errors import ConfigError, LogError
from lislam_cli.logs.read import Log
from lislam_cli.logs.types import TopicInfo
from lislam_cli.msgs import typestore
from lislam_cli.msgs.conversions import format_stamp
from lislam_cli.msgs.pixel_tags import (
    CAMERA_INFO,
    DROP_REASONS,
    PIXEL_TYPES,
    camera_from_msg,
    frame_from_corners,
    pixel_tags_from_msg,
)

__all__ = ["PixelDetections", "camera_info_topic", "is_pixel_type", "pixel_detections"]


def is_pixel_type(msgtype: str) -> bool:
    """Whether ``msgtype`` is a pixel-corner detection type."""
    return typestore.normalize_msgtype(msgtype) in PIXEL_TYPES


def _namespace(topic: str) -> str:
    return topic.rstrip("/").rsplit("/", 1)[0]


def camera_info_topic(
    infos: Mapping[str, TopicInfo], config: RunConfig, landmarks: str
) -> str | None:
    """The CameraInfo topic of the detections on ``landmarks`` (``None``: the log has
    none). LogError: a configured topic that is absent or of another type, or several
    candidates none of which is in the detections' namespace."""
    configured = config.topics.camera_info
    if configured is not None:
        if configured not in infos:
            raise LogError(f"topic {configured} (config topics.camera_info) is not in the log")
        have = typestore.normalize_msgtype(infos[configured].msgtype)
        if have != CAMERA_INFO:
            raise LogError(
                f"topic {configured} (config topics.camera_info) has type {have}, not {CAMERA_INFO}"
            )
        return configured
    found = sorted(
        t for t, i in infos.items() if typestore.normalize_msgtype(i.msgtype) == CAMERA_INFO
    )
    if len(found) <= 1:
        return found[0] if found else None
    ns = _namespace(landmarks)
    near = [t for t in found if _namespace(t) and ns.startswith(_namespace(t))]
    if near:
        return max(near, key=lambda t: len(_namespace(t)))
    raise LogError(
        f"several CameraInfo topics ({', '.join(found)}) and none in the namespace of "
        f"{landmarks}; choose one with config key topics.camera_info"
    )


class PixelDetections:
    """Pixel tags to landmark frames in the camera frame, counting the tags dropped."""

    def __init__(self, camera: PinholeCamera, config: RunConfig, from_log: bool) -> None:
        self.camera = camera
        self.rules = config.detections.corners
        self.from_log = from_log
        self.dropped = dict.fromkeys(DROP_REASONS, 0)
        self.kept = 0

    def frame(self, msgtype: str, msg: object) -> LandmarkFrame:
        tags = pixel_tags_from_msg(typestore.normalize_msgtype(msgtype), msg)
        cam = self.camera.frame_id
        if self.from_log and cam and tags.frame_id and cam != tags.frame_id:
            raise LogError(
                f"at {format_stamp(tags.stamp_ns)}: the tags are in frame '{tags.frame_id}' "
                f"but the CameraInfo in '{cam}'; set config topics.camera_info or "
                "detections.camera"
            )
        frame, drops = frame_from_corners(tags, self.camera, self.rules)
        for reason, n in drops.items():
            self.dropped[reason] += n
        self.kept += len(frame.ids)
        return frame

    def summary(self) -> str | None:
        """A warning line for the tags dropped (``None``: none)."""
        total = sum(self.dropped.values())
        if total == 0:
            return None
        parts = ", ".join(f"{n} {reason}" for reason, n in self.dropped.items() if n)
        return (
            f"{total} of {total + self.kept} pixel-corner tags dropped ({parts}; thresholds "
            "detections.min_tag_side, max_reprojection, max_tilt)"
        )


def pixel_detections(
    reader: Log, infos: Mapping[str, TopicInfo], config: RunConfig, landmarks: str
) -> PixelDetections | None:
    """The converter of the landmark topic when it holds pixel corners (else ``None``).

    ConfigError without a tag size; LogError without intrinsics (no ``detections.camera``
    and no CameraInfo message)."""
    if not is_pixel_type(infos[landmarks].msgtype):
        return None
    if not config.detections.corners.sizes.configured:
        raise ConfigError(
            f"{reader.path}: topic {landmarks} has pixel corners: their 3D positions need "
            "the tag size, config detections.tag_size (a side in metres, or a mapping of "
            "ids, families and 'default' to sides)"
        )
    if config.detections.camera is not None:
        return PixelDetections(config.detections.camera, config, from_log=False)
    topic = camera_info_topic(infos, config, landmarks)
    if topic is not None:
        for raw in reader.messages([topic]):
            try:
                camera = camera_from_msg(raw.msg)
            except LogError as err:
                raise LogError(f"{reader.path}: topic {topic}: {err}") from err
            return PixelDetections(camera, config, from_log=True)
    where = f"topic {topic} has no message" if topic else "the log has no CameraInfo topic"
    raise LogError(
        f"{reader.path}: topic {landmarks} has pixel corners and {where}: give the "
        "intrinsics in config detections.camera (intrinsics, distortion_model, distortion)"
    )
