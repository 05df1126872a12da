"""Display messages of ``lislam run``: the map as markers and a point cloud, paths, static
transforms.

What Foxglove's 3D panel (and RViz) draws without lislam's own types:
``visualization_msgs/msg/MarkerArray`` (a sphere and a text id per landmark),
``sensor_msgs/msg/PointCloud2`` (a point per landmark), ``nav_msgs/msg/Path`` and
``tf2_msgs/msg/TFMessage``. The bytes are those of rosbags'
serialiser (tests compare them). Marker arrays of many maps with the same ids share one
layout, so :func:`marker_rows` builds one template and fills the stamps and positions of
all of them with numpy; a path's poses after the first all have one layout too.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.frames import StaticTransform
from lislam_cli.errors import OutputError
from lislam_cli.msgs import cdr
from lislam_cli.msgs.cdr_batch import quaternions_xyzw

__all__ = [
    "ESTIMATE_STYLE",
    "TRUTH_STYLE",
    "MarkerStyle",
    "cloud_message",
    "marker_rows",
    "path_message",
    "tf_message",
]

Array = NDArray[np.float64]
Rows = NDArray[np.uint8]

_NS = 1_000_000_000
_SPHERE, _TEXT = 2, 9  # visualization_msgs/Marker types
_INT32 = 2**31


@dataclass(frozen=True)
class MarkerStyle:
    """How one map is drawn: marker namespaces, sphere size and colours (RGBA, 0..1)."""

    namespace: str
    diameter: float  # [m] of the spheres
    color: tuple[float, float, float, float]
    text_height: float = 0.12  # [m]
    text_color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


#: The estimated map (orange) and the true map (green, smaller).
ESTIMATE_STYLE = MarkerStyle("lislam/landmarks", 0.12, (1.0, 0.55, 0.0, 1.0))
TRUTH_STYLE = MarkerStyle("lislam/groundtruth/landmarks", 0.08, (0.1, 0.8, 0.2, 0.8))


class _Layout:
    """A CDR message written field by field (alignment relative to byte 4)."""

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def put(self, fmt: str, *values: float) -> int:
        """Pack ``values`` (``fmt``: one struct type, repeated) aligned; its offset."""
        size = struct.calcsize("<" + fmt[-1])
        self.buf += bytes((-(len(self.buf) - 4)) % size)
        at = len(self.buf)
        self.buf += struct.pack("<" + fmt, *values)
        return at

    def string(self, text: str) -> None:
        data = text.encode()
        self.put("I", len(data) + 1)
        self.buf += data + b"\x00"

    def header(self, stamp_ns: int, frame_id: str) -> int:
        """A ``std_msgs/Header``; the offset of its stamp."""
        if not 0 <= stamp_ns <= cdr.MAX_STAMP_NS:
            msg = f"stamp {stamp_ns} ns is outside the range of builtin_interfaces/Time"
            raise OutputError(msg)
        sec, nsec = divmod(int(stamp_ns), _NS)
        at = self.put("i", sec)
        self.put("I", nsec)
        self.string(frame_id)
        return at


def _stamp_bytes(stamps_ns: NDArray[np.int64]) -> Rows:
    """``(k, 8)``: ``sec`` (int32) and ``nanosec`` (uint32) of every stamp."""
    t = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    if len(t) and (int(t.min()) < 0 or int(t.max()) > cdr.MAX_STAMP_NS):
        msg = "a stamp is outside the range of builtin_interfaces/Time"
        raise OutputError(msg)
    out = np.empty((len(t), 2), dtype="<u4")
    sec, nsec = np.divmod(t, _NS)
    out[:, 0] = sec.astype("<i4").view("<u4")
    out[:, 1] = nsec
    return out.view(np.uint8).reshape(len(t), 8)


def _fill(rows: Rows, offsets: NDArray[np.int64], data: Rows) -> None:
    """``rows[:, offsets[j] : offsets[j] + w] = data[:, j]`` for ``data`` ``(k, m, w)``."""
    k, m, w = data.shape
    idx = (offsets[:, None] + np.arange(w)).reshape(-1)
    rows[:, idx] = data.reshape(k, m * w)


def _marker_into(
    out: _Layout, frame_id: str, ns: str, marker_id: int, kind: int, text: str,
    scale: tuple[float, float, float], color: tuple[float, float, float, float],
) -> tuple[int, int]:  # fmt: skip
    """One ``visualization_msgs/Marker`` (ADD, identity orientation, forever); the
    offsets of its stamp and of its position."""
    stamp = out.header(0, frame_id)
    out.string(ns)
    out.put("3i", marker_id, kind, 0)
    position = out.put("7d", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    out.put("3d", *scale)
    out.put("4f", *color)
    out.put("iI", 0, 0)  # lifetime 0: forever
    out.put("B", 0)  # frame_locked
    out.put("2I", 0, 0)  # points, colors
    out.string("")  # texture_resource
    out.header(0, "")  # texture: sensor_msgs/CompressedImage
    out.string("")
    out.put("2I", 0, 0)  # texture data, uv_coordinates
    out.string(text)
    out.string("")  # mesh_resource
    out.string("")  # mesh_file: filename, data
    out.put("I", 0)
    out.put("B", 0)  # mesh_use_embedded_materials
    return stamp, position


@functools.lru_cache(maxsize=8192)
def _marker(
    start: int, frame_id: str, ns: str, marker_id: int, kind: int, text: str,
    scale: tuple[float, float, float], color: tuple[float, float, float, float],
) -> tuple[bytes, int, int]:  # fmt: skip
    """The bytes of a marker starting at ``start`` (mod 8, 4-aligned) after byte 4, and its
    stamp and position offsets relative to its first byte (cached: maps repeat markers)."""
    out = _Layout()
    out.buf += bytes(start)
    s, q = _marker_into(out, frame_id, ns, marker_id, kind, text, scale, color)
    base = 4 + start
    return bytes(out.buf[base:]), s - base, q - base


def marker_rows(
    stamps_ns: NDArray[np.int64],
    frame_id: str,
    ids: NDArray[np.int64],
    positions: Array,
    style: MarkerStyle,
) -> Rows:
    """``visualization_msgs/msg/MarkerArray`` of ``k`` maps with the same ``ids``.

    ``positions``: ``(k, n, 3)``. Per landmark a sphere (namespace ``style.namespace``,
    marker id the landmark id) and a text with the id above it (``<namespace>/ids``);
    a landmark id outside int32 gets its index in ``ids`` as marker id (the text keeps
    the id). Rows ``(k, size)``.
    """
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    n = len(ids)
    k = len(np.asarray(stamps_ns).reshape(-1))
    p = np.asarray(positions, dtype=np.float64).reshape(k, n, 3)
    out = _Layout()
    out.put("I", 2 * n)
    stamp_at: list[int] = []
    position_at: list[int] = []
    d, h = style.diameter, style.text_height
    kinds = (
        (style.namespace, _SPHERE, False, (d, d, d), style.color),
        (f"{style.namespace}/ids", _TEXT, True, (h, h, h), style.text_color),
    )
    for ns, kind, with_text, scale, color in kinds:
        for j, i in enumerate(ids.tolist()):
            marker_id = i if -_INT32 <= i < _INT32 else j
            out.buf += bytes((-(len(out.buf) - 4)) % 4)
            at = len(out.buf)
            data, s, q = _marker(
                (at - 4) % 8, frame_id, ns, marker_id, kind, str(i) if with_text else "",
                scale, color,
            )  # fmt: skip
            out.buf += data
            stamp_at.append(at + s)
            position_at.append(at + q)
    rows = np.tile(np.frombuffer(bytes(out.buf), dtype=np.uint8), (k, 1))
    if n == 0:
        _stamp_bytes(stamps_ns)  # checked all the same
        return rows
    stamps = np.broadcast_to(_stamp_bytes(stamps_ns)[:, None, :], (k, 2 * n, 8))
    _fill(rows, np.array(stamp_at, dtype=np.int64), np.ascontiguousarray(stamps))
    above = p + np.array([0.0, 0.0, 0.5 * d + h])
    xyz = np.ascontiguousarray(np.concatenate([p, above], axis=1), dtype="<f8")
    _fill(rows, np.array(position_at, dtype=np.int64), xyz.view(np.uint8).reshape(k, 2 * n, 24))
    return rows


#: ``sensor_msgs/PointField`` of the map's cloud: name, offset, datatype (7 FLOAT32, 5 INT32)
CLOUD_FIELDS = (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("id", 12, 5))
_POINT_STEP = 16


def cloud_message(stamp_ns: int, frame_id: str, ids: NDArray[np.int64], positions: Array) -> bytes:
    """``sensor_msgs/msg/PointCloud2`` of a map: one unordered row (``height`` 1) of
    points ``x, y, z`` (float32: for display; the exact map is the ``LandmarkArray``) and
    ``id`` (int32; an id outside int32 gets its index in ``ids``, as the markers' ids)."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    n = len(ids)
    p = np.asarray(positions, dtype=np.float64).reshape(n, 3)
    out = _Layout()
    out.header(stamp_ns, frame_id)
    out.put("2I", 1, n)  # height, width
    out.put("I", len(CLOUD_FIELDS))
    for name, offset, datatype in CLOUD_FIELDS:
        out.string(name)
        out.put("I", offset)
        out.put("B", datatype)
        out.put("I", 1)  # count
    out.put("B", 0)  # is_bigendian
    out.put("2I", _POINT_STEP, _POINT_STEP * n)  # point_step, row_step
    points = np.zeros(n, dtype=[("xyz", "<f4", 3), ("id", "<i4")])
    points["xyz"] = p
    inside = (ids >= -_INT32) & (ids < _INT32)
    points["id"] = np.where(inside, ids, np.arange(n))
    out.put("I", _POINT_STEP * n)
    out.buf += points.tobytes()
    out.put("B", 1 if bool(np.isfinite(p).all()) else 0)  # is_dense
    return bytes(out.buf)


def path_message(
    stamp_ns: int, frame_id: str, stamps_ns: NDArray[np.int64], R: Array, x: Array
) -> bytes:
    """``nav_msgs/msg/Path`` of the poses ``(stamps_ns[m], R[m], x[m])`` in ``frame_id``."""
    t = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    m = len(t)
    out = _Layout()
    out.header(stamp_ns, frame_id)
    out.put("I", m)
    if m == 0:
        return bytes(out.buf)
    values = np.concatenate(
        [np.asarray(x, dtype=np.float64).reshape(m, 3), quaternions_xyzw(R)], axis=1
    )
    out.header(int(t[0]), frame_id)
    out.put("7d", *values[0].tolist())
    # every later pose starts 8-aligned (a pose ends on a float64): one layout for all
    element = _Layout()
    stamp_at = element.header(0, frame_id) - 4
    pose_at = element.put("7d", *([0.0] * 7)) - 4
    rows = np.tile(np.frombuffer(bytes(element.buf[4:]), dtype=np.uint8), (m - 1, 1))
    rows[:, stamp_at : stamp_at + 8] = _stamp_bytes(t[1:])
    body = np.ascontiguousarray(values[1:], dtype="<f8")
    rows[:, pose_at:] = body.view(np.uint8).reshape(m - 1, 56)
    return bytes(out.buf) + rows.tobytes()


def tf_message(stamp_ns: int, transforms: Sequence[StaticTransform]) -> bytes:
    """``tf2_msgs/msg/TFMessage`` of ``transforms``, every header stamped ``stamp_ns``."""
    out = _Layout()
    out.put("I", len(transforms))
    for edge in transforms:
        out.header(stamp_ns, edge.parent)
        out.string(edge.child)
        q = quaternions_xyzw(edge.transform.rotation)[0]
        out.put("7d", *np.asarray(edge.transform.translation).tolist(), *q.tolist())
    return bytes(out.buf)
