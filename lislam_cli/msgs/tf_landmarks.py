"""Landmark detections on ``/tf``: tag poses broadcast as transforms, grouped into frames.

ROS 2's ``apriltag_ros`` node, ROS 1's ``apriltag_ros`` and ``aruco_ros`` broadcast one
``geometry_msgs/TransformStamped`` per detected tag: ``header.frame_id`` the camera,
``child_frame_id`` the tag (``tag36h11:3``, ``tag_3``, ...), the translation the tag's
position in the camera frame. A child frame whose name matches one of
:attr:`TfIdRules.patterns` (regular expressions, matched in full, whose one group is the
id) is a landmark; any other transform (a camera mount, a robot joint) is not.

The transforms of one header stamp and frame form one landmark frame, whether they come
in one ``TFMessage`` (ROS 2) or one message per tag (ROS 1): :class:`TfLandmarkGrouper`
holds a stamp's transforms until a later stamp arrives (or the reader flushes it, before
a block is released past it). A transform for a stamp already handed over is dropped and
counted (``late``).
"""

from __future__ import annotations

import math
import re
import struct
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from lislam_cli.core.events import LandmarkFrame
from lislam_cli.core.frames import normalize_frame
from lislam_cli.errors import ConfigError, LogError
from lislam_cli.msgs import typestore
from lislam_cli.msgs.conversions import format_stamp, stamp_to_ns

__all__ = [
    "DEFAULT_ID_PATTERNS",
    "TfIdRules",
    "TfItem",
    "TfLandmarkGrouper",
    "check_patterns",
    "tf_items",
    "tf_items_cdr",
    "tf_landmarks_msg",
]

#: One transform: header stamp [ns], header frame, child frame, translation x, y, z.
TfItem = tuple[int, str, str, float, float, float]

#: ROS 2 apriltag_ros (``family:id``, with or without ``tag``), ROS 1 apriltag_ros
#: (``tag_N``), aruco_ros and other marker detectors (``aruco_N``, ``marker_N``).
DEFAULT_ID_PATTERNS = (
    r"tag36h11:(\d+)",
    r"36h11:(\d+)",
    r"tag_(\d+)",
    r"aruco_(\d+)",
    r"marker_(\d+)",
)


@lru_cache(maxsize=64)
def _compiled(pattern: str) -> re.Pattern[str]:
    return re.compile(pattern)


def check_patterns(key: str, patterns: Iterable[Any]) -> tuple[str, ...]:
    """The patterns, each a valid regular expression with one group (ConfigError)."""
    out = []
    for i, p in enumerate(patterns):
        if not isinstance(p, str) or not p:
            raise ConfigError(f"config key {key}[{i}] must be a regular expression, got {p!r}")
        try:
            compiled = _compiled(p)
        except re.error as err:
            raise ConfigError(
                f"config key {key}[{i}] {p!r} is not a regular expression: {err}"
            ) from err
        if compiled.groups != 1:
            raise ConfigError(
                f"config key {key}[{i}] {p!r} must have exactly one group (the id), "
                f"it has {compiled.groups}"
            )
        out.append(p)
    if not out:
        raise ConfigError(f"config key {key} must list at least one pattern")
    return tuple(out)


@dataclass(frozen=True)
class TfIdRules:
    """Which ``/tf`` child frames are landmarks, and their ids (config
    ``detections.tf_id_patterns``)."""

    patterns: tuple[str, ...] = DEFAULT_ID_PATTERNS

    def landmark_id(self, child: str) -> int | None:
        """The id of a landmark child frame (leading ``/`` dropped), else ``None``."""
        return _landmark_id(self.patterns, child)


@lru_cache(maxsize=4096)
def _landmark_id(patterns: tuple[str, ...], child: str) -> int | None:
    name = normalize_frame(child)
    for p in patterns:
        m = _compiled(p).fullmatch(name)
        if m is not None:
            try:
                return int(m.group(1))
            except (TypeError, ValueError):
                return None
    return None


def tf_items(msg: Any) -> list[TfItem]:
    """The transforms of a decoded ``TFMessage`` as :data:`TfItem`s."""
    out = []
    for ts in msg.transforms:
        tr = ts.transform.translation
        stamp = stamp_to_ns(ts.header.stamp)
        out.append(
            (stamp, ts.header.frame_id, ts.child_frame_id, float(tr.x), float(tr.y), float(tr.z))
        )
    return out


_CDR_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_XYZ = struct.Struct("<3d")


def tf_items_cdr(raw: bytes) -> list[TfItem] | None:
    """The transforms of a CDR (little-endian) ``TFMessage`` read from its bytes; ``None``
    when they are not plainly sound (the caller decodes the message generically)."""
    if len(raw) < 8 or raw[:4] != _CDR_LE:
        return None
    try:
        (n,) = _U32.unpack_from(raw, 4)
        pos = 8
        out = []
        for _ in range(n):
            pos += -(pos - 4) % 4  # the header: 4-aligned (offsets after the 4-byte prefix)
            sec, nsec = _STAMP.unpack_from(raw, pos)
            names = []
            pos += 8
            for _k in range(2):  # frame_id, child_frame_id: length with the NUL, bytes
                pos += -(pos - 4) % 4
                (length,) = _U32.unpack_from(raw, pos)
                end = pos + 4 + length
                if length < 1 or end > len(raw) or raw[end - 1] != 0:
                    return None
                names.append(raw[pos + 4 : end - 1].decode("utf-8"))
                pos = end
            pos += -(pos - 4) % 8  # Transform: float64s, 8-aligned
            x, y, z = _XYZ.unpack_from(raw, pos)
            pos += 56  # translation and rotation
            if nsec >= 1_000_000_000 or pos > len(raw):
                return None
            out.append((sec * 1_000_000_000 + nsec, names[0], names[1], x, y, z))
    except (struct.error, UnicodeDecodeError):
        return None
    return out


@dataclass(frozen=True)
class _Group:
    stamp_ns: int
    frame_id: str
    ids: list[int]
    positions: list[tuple[float, float, float]]


class TfLandmarkGrouper:
    """``TFMessage``s in, landmark frames (in the header frame) out, grouped by stamp."""

    def __init__(self, rules: TfIdRules) -> None:
        self.rules = rules
        self._pending: dict[tuple[int, str], _Group] = {}
        self._done: set[tuple[int, str]] = set()  # frames handed over (the last 256)
        self._done_order: deque[tuple[int, str]] = deque()
        self._newest: int | None = None
        self.late = 0  #: transforms dropped: their stamp was already handed over
        self.others: set[tuple[str, str]] = set()  #: (parent, child) of non-landmarks

    def add(self, msg: Any) -> list[LandmarkFrame]:
        """The frames a message completes (stamps older than its newest landmark's)."""
        return self.add_items(tf_items(msg))

    def add_items(self, items: list[TfItem]) -> list[LandmarkFrame]:
        """:meth:`add` for the transforms of a message as :data:`TfItem`s."""
        newest = None
        patterns = self.rules.patterns
        for stamp, parent_id, child_id, x, y, z in items:
            i = _landmark_id(patterns, child_id)
            if i is None:
                self.others.add((normalize_frame(parent_id), normalize_frame(child_id)))
                continue
            parent, child = normalize_frame(parent_id), child_id
            key = (stamp, parent)
            if key in self._done:
                self.late += 1
                continue
            p = (x, y, z)
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
                at = format_stamp(stamp)
                raise LogError(f"landmark position at {at} is not finite (ids [{i}])")
            group = self._pending.get(key)
            if group is None:
                group = self._pending[key] = _Group(stamp, parent, [], [])
            if i in group.ids:
                raise LogError(
                    f"at {format_stamp(stamp)}: landmark id {i} appears twice "
                    f"({child} in frame '{parent}')"
                )
            group.ids.append(i)
            group.positions.append(p)
            newest = stamp if newest is None else max(newest, stamp)
        if newest is None:
            return []
        self._newest = newest if self._newest is None else max(self._newest, newest)
        return self.flush(self._newest)

    def flush(self, before_ns: int | None = None) -> list[LandmarkFrame]:
        """The pending frames older than ``before_ns`` (all of them with ``None``), by
        stamp and frame."""
        keys = sorted(k for k in self._pending if before_ns is None or k[0] < before_ns)
        out = []
        for key in keys:
            g = self._pending.pop(key)
            self._done.add(key)
            self._done_order.append(key)
            if len(self._done_order) > 256:
                self._done.discard(self._done_order.popleft())
            ids = np.array(g.ids, dtype=np.int64)
            positions = np.array(g.positions, dtype=np.float64).reshape(-1, 3)
            out.append(LandmarkFrame(g.stamp_ns, ids, positions, g.frame_id))
        return out

    @property
    def pending(self) -> int:
        return len(self._pending)


def tf_child_name(landmark_id: int, ros_version: int) -> str:
    """The child frame a tag detector names a tag: ``tag36h11:N`` (ROS 2 apriltag_ros),
    ``tag_N`` (ROS 1 apriltag_ros)."""
    return f"tag36h11:{landmark_id}" if ros_version == 2 else f"tag_{landmark_id}"


def tf_landmarks_msg(frame: LandmarkFrame, ros_version: int) -> tuple[str, dict[str, Any]]:
    """``(TFMessage, mapping)``: one transform per landmark, as the tag detectors write
    them (identity rotations: the simulator knows none)."""
    sec, nanosec = divmod(frame.stamp_ns, 1_000_000_000)
    header = {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame.frame_id}
    items = [
        {
            "header": header,
            "child_frame_id": tf_child_name(int(i), ros_version),
            "transform": {
                "translation": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
                "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            },
        }
        for i, p in zip(frame.ids.tolist(), frame.positions, strict=True)
    ]
    return typestore.TF_MESSAGE, {"transforms": items}
