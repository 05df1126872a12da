"""Decoding the fixed-layout input messages straight from their ROS 1 bytes, many at once.

ROS 1 serialisation is little-endian without alignment; a ``std_msgs/Header`` is
``seq`` u32, stamp (``sec`` i32 as rosbags reads it, ``nsec`` u32) and ``frame_id``
(u32 length, the bytes, no NUL). ``sensor_msgs/Imu``, ``geometry_msgs/PoseStamped``,
``Vector3Stamped`` and ``TransformStamped`` are fixed-size after their strings: messages
of one topic that share one frame_id length are rows of one array, their numbers read
as columns (:func:`fixed`), and turned into the CDR bytes rosbags' ``serialize_cdr``
writes for the same message (:meth:`Fixed.cdr`: the copies ``lislam run`` writes).
``lislam_msgs/LandmarkArray`` is decoded one message at a time (:func:`landmark_array`).
Every function returns None for anything not plainly sound (another layout, a
non-finite value): the caller then decodes the message generically (rosbags), which
names what is wrong.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from lislam_cli.core.events import LandmarkFrame
from lislam_cli.core.frames import normalize_frame

__all__ = [
    "IMU_BODY",
    "POSE_BODY",
    "TRANSFORM_BODY",
    "VECTOR3_BODY",
    "Fixed",
    "fixed",
    "gather_rows",
    "header_stamps",
    "imu",
    "landmark_array",
    "pose_stamped",
    "transform_stamped",
    "vector3_stamped",
]

Ints = NDArray[np.int64]
Bytes = NDArray[np.uint8]
Floats = NDArray[np.float64]
#: Bytes after the header: Imu (orientation 4, three covariances 9, two vectors 3),
#: PoseStamped (position 3, orientation 4), Vector3Stamped (3), TransformStamped's
#: transform after its child_frame_id (translation 3, rotation 4).
IMU_BODY, POSE_BODY, VECTOR3_BODY, TRANSFORM_BODY = 8 * 37, 56, 24, 56
_NS = 1_000_000_000
_MIN = -(2**63)
_HEAD = struct.Struct("<IiII")  # seq, sec, nsec, frame_id length
_CDR_LE = np.array([0, 1, 0, 0], dtype=np.uint8)


def gather_rows(buf: Bytes, starts: Ints, size: int) -> Bytes:
    """Rows ``buf[starts[i] : starts[i] + size]`` (k, size), a copy: one strided take of a
    sliding window over ``buf`` (an index per row, not per byte: ~15x faster)."""
    if 0 < size <= len(buf):
        rows: Bytes = sliding_window_view(buf, size)[starts]
        return rows
    by_byte: Bytes = buf[starts[:, None] + np.arange(size, dtype=np.int64)]  # IndexError
    return by_byte


def _u32(rows: Bytes, at: int) -> Ints:
    return rows[:, at : at + 4].copy().view("<u4")[:, 0].astype(np.int64)


def header_stamps(buf: Bytes, starts: Ints, sizes: Ints) -> Ints:
    """Header stamps [ns] of messages that start with a header (``-2**63`` where the
    bytes cannot hold one or the nanoseconds are out of range)."""
    ok = sizes >= 16
    heads = gather_rows(buf, np.where(ok, starts, 0), 16)
    sec = heads[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
    nsec = _u32(heads, 8)
    ok &= nsec < _NS
    return np.where(ok, sec * _NS + nsec, _MIN)


@dataclass(frozen=True, eq=False)
class Fixed:
    """Messages of one layout as rows: ROS 1 bytes, where their body starts, their stamps."""

    rows: Bytes  # (k, size)
    body: int  # offset of the bytes after the header (and child_frame_id)
    frame_length: int  # of the header's frame_id
    stamps: Ints

    def f64(self, at: int, n: int) -> Floats:
        """``n`` float64 columns from ``at`` bytes into the body (k, n)."""
        start = self.body + at
        return self.rows[:, start : start + 8 * n].copy().view("<f8").astype(np.float64)

    def cdr(self) -> tuple[Bytes, Ints]:
        """The messages as CDR (little-endian, rosbags' bytes): one payload, its offsets."""
        k = self.rows.shape[0]
        n = self.frame_length
        end = 16 + n + 1  # encapsulation 4, sec 4, nsec 4, length 4, frame_id, NUL
        body_at = end + (-(end - 4)) % 8
        rest = self.rows[:, 16 + n :]  # the body (with a child_frame_id: see the caller)
        width = body_at + rest.shape[1]
        out = np.zeros((k, width), dtype=np.uint8)
        out[:, :4] = _CDR_LE
        out[:, 4:12] = self.rows[:, 4:12]
        out[:, 12:16] = np.frombuffer(struct.pack("<I", n + 1), dtype=np.uint8)
        out[:, 16 : 16 + n] = self.rows[:, 16 : 16 + n]
        out[:, body_at:] = rest
        offsets = np.arange(k + 1, dtype=np.int64) * width
        return out.reshape(-1), offsets


def fixed(buf: Bytes, starts: Ints, sizes: Ints, body: int) -> Fixed | None:
    """The messages as rows if all have one size and one frame_id length and a header
    followed by exactly ``body`` bytes; None otherwise."""
    if not len(starts) or not np.all(sizes == sizes[0]) or sizes[0] < 16:
        return None
    rows = gather_rows(buf, starts, int(sizes[0]))
    length = _u32(rows, 12)
    if not np.all(length == length[0]) or 16 + int(length[0]) + body != rows.shape[1]:
        return None
    stamps = header_stamps(buf, starts, sizes)
    if np.any(stamps == _MIN):
        return None
    return Fixed(rows, 16 + int(length[0]), int(length[0]), stamps)


def _finite(values: Floats) -> bool:
    return bool(np.isfinite(values).all())


def imu(buf: Bytes, starts: Ints, sizes: Ints) -> tuple[Ints, Floats] | None:
    """Stamps and ``(gyro, accel)`` rows (k, 6) of ``sensor_msgs/Imu`` messages."""
    found = fixed(buf, starts, sizes, IMU_BODY)
    if found is None:
        return None
    return found.stamps, np.concatenate([found.f64(104, 3), found.f64(200, 3)], axis=1)


def pose_stamped(buf: Bytes, starts: Ints, sizes: Ints) -> tuple[Fixed, Floats] | None:
    """The rows and ``(x, y, z, qx, qy, qz, qw)`` (k, 7) of finite ``PoseStamped``
    messages with non-zero quaternions."""
    found = fixed(buf, starts, sizes, POSE_BODY)
    if found is None:
        return None
    values = found.f64(0, 7)
    q = values[:, 3:]
    if not _finite(values) or not np.all(np.einsum("ij,ij->i", q, q) > 0.0):
        return None
    return found, values


def vector3_stamped(buf: Bytes, starts: Ints, sizes: Ints) -> tuple[Fixed, Floats] | None:
    """The rows and vectors (k, 3) of finite ``Vector3Stamped`` messages."""
    found = fixed(buf, starts, sizes, VECTOR3_BODY)
    if found is None:
        return None
    values = found.f64(0, 3)
    return (found, values) if _finite(values) else None


def transform_stamped(  # noqa: PLR0911
    buf: Bytes, starts: Ints, sizes: Ints
) -> tuple[Ints, list[str], Floats] | None:
    """Stamps, child frame ids and ``(x, y, z, qx, qy, qz, qw)`` (k, 7) of finite
    ``geometry_msgs/TransformStamped`` messages with one frame_id length."""
    if not len(starts) or np.any(sizes < 20):
        return None
    length = _u32(gather_rows(buf, starts, 16), 12)
    if not np.all(length == length[0]):
        return None
    at = starts + 16 + length
    if np.any(at + 4 > starts + sizes):
        return None
    child = _u32(gather_rows(buf, at, 4), 0)
    if np.any(20 + length + child + TRANSFORM_BODY != sizes):
        return None
    stamps = header_stamps(buf, starts, sizes)
    if np.any(stamps == _MIN):
        return None
    names = []
    for s, c in zip((at + 4).tolist(), child.tolist(), strict=True):
        try:
            names.append(buf[s : s + c].tobytes().decode())
        except UnicodeDecodeError:
            return None
    body = gather_rows(buf, at + 4 + child, TRANSFORM_BODY)
    values = body.copy().view("<f8").astype(np.float64)
    return (stamps, names, values) if _finite(values) else None


_LANDMARK = np.dtype([("id", "<i8"), ("p", "<f8", (3,))])


def landmark_array(data: bytes) -> LandmarkFrame | None:
    """The frame of a ROS 1 ``lislam_msgs/LandmarkArray`` with finite positions and
    distinct ids (as ``msgs.detections.frame_from_msg``), positions in its header's frame."""
    if len(data) < 20:
        return None
    _, sec, nsec, length = _HEAD.unpack_from(data, 0)
    end = 16 + length
    if end + 4 > len(data) or nsec >= _NS:
        return None
    (count,) = struct.unpack_from("<I", data, end)
    if end + 4 + 32 * count != len(data):
        return None
    rows = np.frombuffer(data, dtype=_LANDMARK, count=count, offset=end + 4)
    positions = rows["p"].astype(np.float64)
    ids = rows["id"].astype(np.int64)
    if not np.isfinite(positions).all() or len(set(ids.tolist())) != count:
        return None
    try:
        frame_id = data[16:end].decode()
    except UnicodeDecodeError:
        return None
    return LandmarkFrame(sec * _NS + nsec, ids, positions, normalize_frame(frame_id))
