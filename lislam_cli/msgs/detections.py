"""Landmark detections: the message types lislam reads, each to a ``LandmarkFrame``.

Every type gives, per detection, an integer id and a 3D position in the frame of the
message's ``header.frame_id`` (normally a camera frame; ``run.pipeline`` transforms it to the
IMU frame). The stamp is ``header.stamp`` of the array.

=================================================== =======================================
type                                                id and position
=================================================== =======================================
``lislam_msgs/msg/LandmarkArray``                   ``id``, ``position``
``fiducial_msgs/msg/FiducialTransformArray``        ``fiducial_id``, ``transform.translation``
``apriltag_ros/msg/AprilTagDetectionArray`` (ROS 1) ``id[0]``, ``pose.pose.pose.position``
``isaac_ros_apriltag_interfaces/msg/                ``id``, ``pose.pose.pose.position``
AprilTagDetectionArray`` (ROS 2)
``vision_msgs/msg/Detection3DArray``                see :class:`DetectionRules`
=================================================== =======================================

Covariances: the position block of the pose covariance (AprilTag types; ``vision_msgs``
with ``vision_position: hypothesis``) when every detection of the message has a usable one
(all zero is ROS's "unknown"); else none, and the run's noise model applies.

apriltag_ros reports a tag *bundle* as one detection with the ids of all its member tags
and the pose of the bundle's origin: it is one landmark, with the id of its first member
(``id[0]``); a standalone tag has exactly one id. A detection whose own pose header names
another frame than the array's is an error (lislam does not guess which one is right).
Ids must be unique within a message.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.events import LandmarkFrame
from lislam_cli.core.frames import normalize_frame
from lislam_cli.errors import ConfigError, LogError
from lislam_cli.msgs import typestore
from lislam_cli.msgs.conversions import format_stamp, stamp_to_ns

__all__ = [
    "DETECTION_KINDS",
    "DETECTION_TYPES",
    "PIXEL_ONLY_TYPES",
    "VISION_IDS",
    "VISION_POSITIONS",
    "DetectionRules",
    "detection_msg",
    "frame_from_msg",
]

Array = NDArray[np.float64]

#: What lislam reads: type -> how the id and position are found (for ``lislam inspect``).
DETECTION_TYPES: dict[str, str] = {
    typestore.LANDMARK_ARRAY: "lislam's own landmark frame",
    typestore.FIDUCIAL_TRANSFORM_ARRAY: "ArUco fiducials: fiducial_id, transform.translation",
    typestore.APRILTAG_ROS_ARRAY: "AprilTags (ROS 1): id[0], pose.pose.pose.position",
    typestore.ISAAC_APRILTAG_ARRAY: "AprilTags (Isaac ROS): id, pose.pose.pose.position",
    typestore.DETECTION3D_ARRAY: "3D detections: id by detections.vision_id, 3D position",
}

#: Detection types with image coordinates only: listed, explained, never used (the
#: pixel-corner tags, ``msgs.pixel_tags.PIXEL_TYPES``, are used with a camera model).
PIXEL_ONLY_TYPES: dict[str, str] = {
    "vision_msgs/msg/Detection2DArray": "2D image detections, no 3D position",
}

VISION_IDS = ("class_id", "id")
VISION_POSITIONS = ("bbox", "hypothesis")

#: ``--detections`` of the simulator: kind -> default topic.
DETECTION_KINDS = {
    "lislam": "/landmarks",
    "fiducial": "/fiducial_transforms",
    "apriltag": "/tag_detections",
    "vision": "/detections",
}


@dataclass(frozen=True)
class DetectionRules:
    """How ``vision_msgs/Detection3D`` gives an id and a position (config ``detections``).

    ``vision_id``: ``class_id`` — ``results[0].hypothesis.class_id`` (ROS 2; ROS 1's
    ``results[0].id``), or ``id`` — the detection's ``id`` (tracking id, ROS 2). The
    text must be an integer. ``vision_position``: ``bbox`` — ``bbox.center.position``,
    or ``hypothesis`` — ``results[0].pose.pose.position``.
    """

    vision_id: str = "class_id"
    vision_position: str = "bbox"


def _point(p: Any) -> tuple[float, float, float]:
    return float(p.x), float(p.y), float(p.z)


def _check_frame(frame: str, inner: Any, what: str, stamp_ns: int) -> None:
    own = normalize_frame(inner.header.frame_id) if hasattr(inner, "header") else ""
    if own and frame and own != frame:
        raise LogError(
            f"at {format_stamp(stamp_ns)}: {what} is in frame '{own}' but the array in '{frame}'"
        )


def _lislam(msg: Any, rules: DetectionRules, stamp_ns: int) -> list[tuple[int, Any]]:
    return [(int(lm.id), _point(lm.position)) for lm in msg.landmarks]


def _fiducial(msg: Any, rules: DetectionRules, stamp_ns: int) -> list[tuple[int, Any]]:
    return [(int(t.fiducial_id), _point(t.transform.translation)) for t in msg.transforms]


def _apriltag_ros(msg: Any, rules: DetectionRules, stamp_ns: int) -> list[tuple[int, Any]]:
    out = []
    frame = normalize_frame(msg.header.frame_id)
    for d in msg.detections:
        ids: Sequence[Any] = d.id
        if len(ids) == 0:
            raise LogError(f"at {format_stamp(stamp_ns)}: an AprilTag detection has no id")
        _check_frame(frame, d.pose, f"the pose of tag {int(ids[0])}", stamp_ns)
        out.append((int(ids[0]), _point(d.pose.pose.pose.position)))
    return out


def _isaac(msg: Any, rules: DetectionRules, stamp_ns: int) -> list[tuple[int, Any]]:
    out = []
    frame = normalize_frame(msg.header.frame_id)
    for d in msg.detections:
        _check_frame(frame, d.pose, f"the pose of tag {int(d.id)}", stamp_ns)
        out.append((int(d.id), _point(d.pose.pose.pose.position)))
    return out


def _vision_id(d: Any, rules: DetectionRules, stamp_ns: int) -> int:
    at = format_stamp(stamp_ns)
    if rules.vision_id == "id":
        if not hasattr(d, "id"):
            raise LogError(
                f"at {at}: this Detection3D has no id field (ROS 1); "
                "use config detections.vision_id: class_id"
            )
        text: Any = d.id
    else:
        if len(d.results) == 0:
            raise LogError(
                f"at {at}: a detection has no results to take results[0].hypothesis.class_id "
                "from (config detections.vision_id)"
            )
        first = d.results[0]
        text = first.hypothesis.class_id if hasattr(first, "hypothesis") else first.id
    if isinstance(text, (int, np.integer)):
        return int(text)
    try:
        return int(str(text).strip())
    except ValueError:
        field = "id" if rules.vision_id == "id" else "results[0].hypothesis.class_id"
        raise LogError(
            f"at {at}: vision_msgs {field} {str(text)!r} is not an integer landmark id "
            "(config detections.vision_id chooses the field)"
        ) from None


def _vision(msg: Any, rules: DetectionRules, stamp_ns: int) -> list[tuple[int, Any]]:
    out = []
    frame = normalize_frame(msg.header.frame_id)
    for d in msg.detections:
        i = _vision_id(d, rules, stamp_ns)
        _check_frame(frame, d, f"detection {i}", stamp_ns)
        if rules.vision_position == "bbox":
            position = _point(d.bbox.center.position)
        elif len(d.results) == 0:
            raise LogError(
                f"at {format_stamp(stamp_ns)}: detection {i} has no results to take "
                "results[0].pose from (config detections.vision_position)"
            )
        else:
            position = _point(d.results[0].pose.pose.position)
        out.append((i, position))
    return out


def _position_block(covariance: Any) -> Array | None:
    """The position block of a ``PoseWithCovariance``'s row-major 6x6 covariance, or
    ``None`` when it says nothing (all zero: ROS's "unknown"; non-finite; a diagonal entry
    not positive)."""
    c = np.asarray(covariance, dtype=np.float64).reshape(-1)
    if c.shape != (36,):
        return None
    block = c.reshape(6, 6)[:3, :3]
    if not np.all(np.isfinite(block)) or not np.all(np.diag(block) > 0.0):
        return None
    return np.asarray(0.5 * (block + block.T))


def _message_covariances(msgtype: str, msg: Any, rules: DetectionRules) -> Array | None:
    """The position covariances ``(m, 3, 3)`` of a detection message, when every detection
    carries one (AprilTag poses, and ``vision_msgs`` hypotheses with
    ``vision_position: hypothesis``); else ``None``."""
    if msgtype in (typestore.APRILTAG_ROS_ARRAY, typestore.ISAAC_APRILTAG_ARRAY):
        blocks = [_position_block(d.pose.pose.covariance) for d in msg.detections]
    elif msgtype == typestore.DETECTION3D_ARRAY and rules.vision_position == "hypothesis":
        blocks = [_position_block(d.results[0].pose.covariance) for d in msg.detections]
    else:
        return None
    if not blocks or any(b is None for b in blocks):
        return None
    return np.array(blocks, dtype=np.float64).reshape(-1, 3, 3)


_READERS: dict[str, Callable[[Any, DetectionRules, int], list[tuple[int, Any]]]] = {
    typestore.LANDMARK_ARRAY: _lislam,
    typestore.FIDUCIAL_TRANSFORM_ARRAY: _fiducial,
    typestore.APRILTAG_ROS_ARRAY: _apriltag_ros,
    typestore.ISAAC_APRILTAG_ARRAY: _isaac,
    typestore.DETECTION3D_ARRAY: _vision,
}


def frame_from_msg(msgtype: str, msg: Any, rules: DetectionRules | None = None) -> LandmarkFrame:
    """The landmark frame of a detection message (positions in its header's frame).

    LogError (without file and topic: the caller adds them) for an unknown type, a bad
    id, a non-finite position or an id seen twice in one message.
    """
    name = typestore.normalize_msgtype(msgtype)
    reader = _READERS.get(name)
    if reader is None:
        raise LogError(f"{msgtype} is not a landmark detection type lislam reads")
    stamp_ns = stamp_to_ns(msg.header.stamp)
    rules = rules or DetectionRules()
    items = reader(msg, rules, stamp_ns)
    ids = np.array([i for i, _ in items], dtype=np.int64)
    positions = np.array([p for _, p in items], dtype=np.float64).reshape(-1, 3)
    at = format_stamp(stamp_ns)
    if not np.all(np.isfinite(positions)):
        bad = [int(i) for i, p in zip(ids, positions, strict=True) if not np.all(np.isfinite(p))]
        raise LogError(f"landmark position at {at} is not finite (ids {bad})")
    unique, counts = np.unique(ids, return_counts=True)
    if np.any(counts > 1):
        raise LogError(f"at {at}: landmark id {int(unique[counts > 1][0])} appears twice")
    cov = _message_covariances(name, msg, rules)
    return LandmarkFrame(stamp_ns, ids, positions, normalize_frame(msg.header.frame_id), cov)


# -- writing (the simulator) --------------------------------------------------------------


def _header(frame: LandmarkFrame) -> dict[str, Any]:
    sec, nanosec = divmod(frame.stamp_ns, 1_000_000_000)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame.frame_id}


def _pose(p: Array) -> dict[str, Any]:
    return {
        "position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    }


def _pose_stamped(header: dict[str, Any], p: Array) -> dict[str, Any]:
    """A ``PoseWithCovarianceStamped`` mapping."""
    return {"header": header, "pose": {"pose": _pose(p), "covariance": [0.0] * 36}}


def detection_msg(kind: str, frame: LandmarkFrame, ros_version: int) -> tuple[str, dict[str, Any]]:
    """``(type, message as a mapping)`` of a landmark frame in the detection type ``kind``.

    Kinds: ``lislam``, ``fiducial``, ``apriltag`` (apriltag_ros for ROS 1, the Isaac ROS
    type for ROS 2 logs: apriltag_ros has no ROS 2 release with 3D poses) and ``vision``
    (the Noetic or the Humble layout; the id in ``class_id`` and in ``id``, the position
    in ``bbox.center`` and ``results[0].pose``). Orientations are the identity (the
    simulator knows none); the mapping is turned into a message by ``msgs.translate.build``.
    """
    header = _header(frame)
    rows = list(zip(frame.ids.tolist(), frame.positions, strict=True))
    if kind == "lislam":
        items = [{"id": i, "position": _pose(p)["position"]} for i, p in rows]
        return typestore.LANDMARK_ARRAY, {"header": header, "landmarks": items}
    if kind == "fiducial":
        transforms = [
            {
                "fiducial_id": i,
                "transform": {
                    "translation": _pose(p)["position"],
                    "rotation": _pose(p)["orientation"],
                },
                "image_error": 0.0,
                "object_error": 0.0,
                "fiducial_area": 0.0,
            }
            for i, p in rows
        ]
        return typestore.FIDUCIAL_TRANSFORM_ARRAY, {
            "header": header,
            "image_seq": 0,
            "transforms": transforms,
        }
    if kind == "apriltag":
        if ros_version == 1:
            dets = [{"id": [i], "size": [0.16], "pose": _pose_stamped(header, p)} for i, p in rows]
            return typestore.APRILTAG_ROS_ARRAY, {"header": header, "detections": dets}
        dets = [
            {
                "family": "tag36h11",
                "id": i,
                "center": {"x": 0.0, "y": 0.0, "z": 0.0},
                "corners": [{"x": 0.0, "y": 0.0, "z": 0.0}] * 4,
                "pose": _pose_stamped(header, p),
            }
            for i, p in rows
        ]
        return typestore.ISAAC_APRILTAG_ARRAY, {"header": header, "detections": dets}
    if kind == "vision":
        dets = []
        for i, p in rows:
            pose = {"pose": _pose(p), "covariance": [0.0] * 36}
            if ros_version == 1:
                result: dict[str, Any] = {"id": i, "score": 1.0, "pose": pose}
            else:
                result = {"hypothesis": {"class_id": str(i), "score": 1.0}, "pose": pose}
            box = {"center": _pose(p), "size": {"x": 0.16, "y": 0.16, "z": 0.0}}
            det: dict[str, Any] = {"header": header, "results": [result], "bbox": box}
            if ros_version == 2:
                det["id"] = str(i)
            dets.append(det)
        return typestore.DETECTION3D_ARRAY, {"header": header, "detections": dets}
    raise ConfigError(f"unknown detection kind {kind!r} (one of {', '.join(DETECTION_KINDS)})")
