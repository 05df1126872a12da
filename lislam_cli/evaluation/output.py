"""A lislam output MCAP read back into arrays: estimate, truth, errors, maps, innovations.

``read_run(path)`` reads what ``lislam run`` wrote (README, "lislam run"): the estimated
poses ``/lislam/pose``, the estimated map after each frame ``/lislam/landmarks``, the
errors ``/lislam/errors``, the copied ground truth (the ``PoseStamped`` and
``LandmarkArray`` topics outside ``/lislam/``) and, when present, the innovations
``/lislam/innovation``, and the smoother's poses and map (``/lislam/smoothed/pose``,
``/lislam/smoothed/landmarks``). The ``lislam`` metadata record gives the version, the input's
name and hash and the configuration, whose gravity direction every alignment uses.

Every value is a frozen dataclass of float64 (stamps int64 ns) arrays. Landmark series
are dense ``(K, L)`` arrays over the ids ever seen, NaN where a landmark is absent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.reader import make_reader
from numpy.typing import NDArray

from lislam_cli.errors import LislamError, LogError
from lislam_cli.evaluation.smoother_record import SmootherRecord, read_record
from lislam_cli.logs.read import TopicInfo, find_topics, open_log
from lislam_cli.msgs import conversions, typestore
from lislam_cli.msgs.innovation import innovation_from_msg
from lislam_cli.msgs.topics import (
    ERRORS_TOPIC,
    INNOVATION_TOPIC,
    LANDMARKS_TOPIC,
    POSE_TOPIC,
    SMOOTHED_LANDMARKS_TOPIC,
    SMOOTHED_POSE_TOPIC,
    TRUTH_POSE_TOPIC,
)
from lislam_cli.observer.gains import Gravity

__all__ = [
    "ERRORS_TOPIC",
    "ESTIMATE_TOPIC",
    "LANDMARKS_TOPIC",
    "ErrorSeries",
    "InnovationSeries",
    "LandmarkSet",
    "MapSeries",
    "Poses",
    "RunData",
    "RunInfo",
    "matrices_to_quaternions",
    "quaternions_to_matrices",
    "read_run",
]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

ESTIMATE_TOPIC = POSE_TOPIC
METADATA_NAME = "lislam"
MAX_MAP_SNAPSHOTS = 1000  # estimated maps kept (evenly spaced, always the last)


# -- vectorised rotations -----------------------------------------------------------------


def quaternions_to_matrices(q: Array) -> Array:
    """Rotation matrices ``(N, 3, 3)`` of quaternions ``(N, 4)`` in ROS order ``(x, y, z, w)``."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    out = np.empty((len(q), 3, 3))
    out[:, 0, 0] = 1 - 2 * (y * y + z * z)
    out[:, 0, 1] = 2 * (x * y - z * w)
    out[:, 0, 2] = 2 * (x * z + y * w)
    out[:, 1, 0] = 2 * (x * y + z * w)
    out[:, 1, 1] = 1 - 2 * (x * x + z * z)
    out[:, 1, 2] = 2 * (y * z - x * w)
    out[:, 2, 0] = 2 * (x * z - y * w)
    out[:, 2, 1] = 2 * (y * z + x * w)
    out[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def matrices_to_quaternions(R: Array) -> Array:
    """Unit quaternions ``(N, 4)`` in ROS order with ``w >= 0`` of rotations ``(N, 3, 3)``.

    Shepperd's method, branch by branch (as ``so3.to_quaternion_xyzw``, vectorised).
    """
    R = np.asarray(R, dtype=np.float64)
    n = len(R)
    q = np.empty((n, 4))
    t = np.trace(R, axis1=1, axis2=2)
    r00, r11, r22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    b0 = t > 0.0
    b1 = ~b0 & (r00 > r11) & (r00 > r22)
    b2 = ~b0 & ~b1 & (r11 > r22)
    b3 = ~b0 & ~b1 & ~b2
    for mask, k in ((b0, -1), (b1, 0), (b2, 1), (b3, 2)):
        if not mask.any():
            continue
        m = R[mask]
        if k == -1:
            s = 2.0 * np.sqrt(t[mask] + 1.0)
            q[mask] = np.stack(
                [
                    (m[:, 2, 1] - m[:, 1, 2]) / s,
                    (m[:, 0, 2] - m[:, 2, 0]) / s,
                    (m[:, 1, 0] - m[:, 0, 1]) / s,
                    s / 4,
                ],
                axis=1,
            )
            continue
        i, j, o = k, (k + 1) % 3, (k + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[:, i, i] - m[:, j, j] - m[:, o, o])
        row = np.empty((len(m), 4))
        row[:, i] = s / 4
        row[:, j] = (m[:, i, j] + m[:, j, i]) / s
        row[:, o] = (m[:, i, o] + m[:, o, i]) / s
        row[:, 3] = (m[:, o, j] - m[:, j, o]) / s
        q[mask] = row
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0.0] *= -1.0
    return q


def _slerp(q0: Array, q1: Array, w: Array) -> Array:
    """Spherical interpolation of quaternion rows with weights ``w`` in ``[0, 1]``."""
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where((dot < 0.0)[:, None], -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    small = theta < 1e-8
    sin_t = np.where(small, 1.0, np.sin(theta))
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / sin_t)
    b = np.where(small, w, np.sin(w * theta) / sin_t)
    out = a[:, None] * q0 + b[:, None] * q1
    return np.asarray(out / np.linalg.norm(out, axis=1, keepdims=True), dtype=np.float64)


# -- values -------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunInfo:
    """The ``lislam`` metadata record of an output file."""

    version: str
    input_name: str
    input_sha256: str
    config_yaml: str
    gravity: Gravity
    map_frame: str
    imu_topic: str
    landmark_topic: str
    smoother: SmootherRecord | None = None  # the smoother's solve and calibration, if it ran


@dataclass(frozen=True, eq=False)
class Poses:
    """Poses ``(R_k, x_k)`` of the body (IMU) frame at stamps ``stamps_ns`` (increasing)."""

    stamps_ns: IntArray
    R: Array  # (N, 3, 3)
    x: Array  # (N, 3)

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def take(self, index: NDArray[np.intp] | NDArray[np.bool_]) -> Poses:
        """The poses at an index array or mask."""
        return Poses(self.stamps_ns[index], self.R[index], self.x[index])

    def interpolate(self, stamps_ns: IntArray, max_gap_ns: int) -> tuple[NDArray[np.bool_], Poses]:
        """Poses at ``stamps_ns``: exact where a stamp is one of ours, else interpolated.

        Positions linearly, attitudes by slerp, between the two poses around the stamp,
        if they are at most ``max_gap_ns`` apart. Returns the mask of the stamps that
        got a pose, and those poses.
        """
        t = np.asarray(stamps_ns, dtype=np.int64)
        own = self.stamps_ns
        if len(own) == 0:
            return np.zeros(len(t), dtype=bool), self.take(np.zeros(0, dtype=np.intp))
        hi = np.searchsorted(own, t, side="left")
        exact = (hi < len(own)) & (own[np.minimum(hi, len(own) - 1)] == t)
        inside = (hi > 0) & (hi < len(own))
        lo = np.maximum(hi - 1, 0)
        hi_c = np.minimum(hi, len(own) - 1)
        gap = own[hi_c] - own[lo]
        ok = exact | (inside & (gap <= max_gap_ns))
        idx_exact = np.minimum(hi, len(own) - 1)
        t_ok, lo_ok, hi_ok = t[ok], lo[ok], hi_c[ok]
        ex = exact[ok]
        R = np.empty((len(t_ok), 3, 3))
        x = np.empty((len(t_ok), 3))
        R[ex] = self.R[idx_exact[ok][ex]]
        x[ex] = self.x[idx_exact[ok][ex]]
        mid = ~ex
        if mid.any():
            a, b = lo_ok[mid], hi_ok[mid]
            w = (t_ok[mid] - own[a]).astype(np.float64) / (own[b] - own[a]).astype(np.float64)
            x[mid] = self.x[a] + w[:, None] * (self.x[b] - self.x[a])
            q = _slerp(matrices_to_quaternions(self.R[a]), matrices_to_quaternions(self.R[b]), w)
            R[mid] = quaternions_to_matrices(q)
        return ok, Poses(t_ok, R, x)


@dataclass(frozen=True, eq=False)
class ErrorSeries:
    """The ``/lislam/errors`` topic (fields as in ``ObserverErrors.msg``)."""

    stamps_ns: IntArray
    reduced_attitude: Array
    body_velocity: Array
    max_landmark: Array
    lyapunov: Array
    roll: Array
    pitch: Array
    yaw: Array
    position: Array  # (N, 3)
    landmark_ids: IntArray  # (L,) ascending
    landmark_errors: Array  # (N, L), NaN where a landmark has no error


@dataclass(frozen=True, eq=False)
class LandmarkSet:
    """Landmark positions by id (a map)."""

    ids: IntArray
    positions: Array  # (L, 3)

    def matched(self, other: LandmarkSet) -> tuple[IntArray, Array, Array]:
        """Ids in both sets (ascending) and the positions of each set for them."""
        common = np.intersect1d(self.ids, other.ids)
        mine = {int(i): k for k, i in enumerate(self.ids)}
        theirs = {int(i): k for k, i in enumerate(other.ids)}
        a = np.array([mine[int(i)] for i in common], dtype=np.intp)
        b = np.array([theirs[int(i)] for i in common], dtype=np.intp)
        return common, self.positions[a].reshape(-1, 3), other.positions[b].reshape(-1, 3)


@dataclass(frozen=True, eq=False)
class MapSeries:
    """Estimated maps over time: ``positions[k, j]`` of id ``ids[j]`` at ``stamps_ns[k]``.

    At most ``MAX_MAP_SNAPSHOTS`` evenly spaced maps of ``/lislam/landmarks`` (always the
    last); NaN where a landmark is not yet estimated.
    """

    stamps_ns: IntArray
    ids: IntArray
    positions: Array  # (K, L, 3)

    def final(self) -> LandmarkSet:
        """The last estimated map."""
        last = self.positions[-1]
        keep = ~np.isnan(last[:, 0])
        return LandmarkSet(self.ids[keep], last[keep])


@dataclass(frozen=True, eq=False)
class InnovationSeries:
    """The ``/lislam/innovation`` topic, flattened: innovation ``j`` is of frame ``frame[j]``.

    Landmarks initialised from their measurement by their frame (innovation 0 by
    construction) are left out.
    """

    stamps_ns: IntArray  # (K,) one per frame
    frame: NDArray[np.intp]  # (M,)
    ids: IntArray  # (M,)
    vectors: Array  # (M, 3) [m], world frame

    @property
    def norms(self) -> Array:
        return np.asarray(np.linalg.norm(self.vectors, axis=1), dtype=np.float64)

    def per_frame(self) -> tuple[Array, Array, NDArray[np.intp]]:
        """Mean and largest innovation norm of each frame (NaN when empty), and counts."""
        k = len(self.stamps_ns)
        counts = np.bincount(self.frame, minlength=k).astype(np.intp)
        sums = np.bincount(self.frame, weights=self.norms, minlength=k)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
        largest = np.full(k, -np.inf)
        np.maximum.at(largest, self.frame, self.norms)
        largest[counts == 0] = np.nan
        return mean, largest, counts


@dataclass(frozen=True, eq=False)
class RunData:
    """Everything of one output file that reports and metrics use."""

    path: Path
    info: RunInfo
    topics: tuple[TopicInfo, ...]
    estimate: Poses
    truth: Poses | None
    truth_topic: str | None
    errors: ErrorSeries | None
    estimated_map: MapSeries | None
    true_map: LandmarkSet | None
    innovation: InnovationSeries | None
    smoothed: Poses | None = None  # the smoother's refinement, when the run has one
    smoothed_map: LandmarkSet | None = None

    @property
    def start_ns(self) -> int:
        """The first estimate's stamp: time zero of the report's time axes."""
        return int(self.estimate.stamps_ns[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last estimate."""
        return float(self.estimate.stamps_ns[-1] - self.estimate.stamps_ns[0]) * 1e-9


# -- reading ------------------------------------------------------------------------------


def _metadata(path: Path) -> dict[str, str]:
    try:
        with path.open("rb") as f:
            for record in make_reader(f).iter_metadata():
                if record.name == METADATA_NAME:
                    return dict(record.metadata)
    except OSError as err:
        raise LogError(f"{path}: cannot read: {err.strerror or err}") from err
    except Exception as err:
        raise LogError(f"{path}: cannot read MCAP metadata: {err}") from err
    raise LogError(f"{path}: no '{METADATA_NAME}' metadata record (not written by lislam run?)")


def _info(path: Path, meta: dict[str, str]) -> RunInfo:
    text = meta.get("config", "")
    try:
        config = yaml.safe_load(text) or {}
    except yaml.YAMLError as err:
        raise LogError(f"{path}: metadata '{METADATA_NAME}': config is not YAML") from err
    if not isinstance(config, dict):
        raise LogError(f"{path}: metadata '{METADATA_NAME}': config is not a mapping")
    observer = config.get("observer")
    vector = observer.get("gravity") if isinstance(observer, dict) else None
    try:
        if not isinstance(vector, list) or len(vector) != 3:
            raise TypeError(vector)
        gravity = Gravity.from_vector((float(vector[0]), float(vector[1]), float(vector[2])))
    except (TypeError, ValueError, LislamError) as err:
        raise LogError(
            f"{path}: metadata '{METADATA_NAME}': config has no valid observer.gravity"
        ) from err
    return RunInfo(
        version=meta.get("version", ""),
        input_name=meta.get("input", ""),
        input_sha256=meta.get("input_sha256", ""),
        config_yaml=text,
        gravity=gravity,
        map_frame=str(config.get("map_frame", "")),
        imu_topic=meta.get("imu_topic", ""),
        landmark_topic=meta.get("landmark_topic", ""),
        smoother=read_record(meta),
    )


def _single(path: Path, topics: dict[str, TopicInfo], msgtype: str, what: str) -> str | None:
    found = [t for t in find_topics(topics, msgtype) if not t.startswith("/lislam/")]
    if len(found) > 1:
        raise LogError(f"{path}: several {what} topics ({', '.join(found)})")
    return found[0] if found else None


class _Collector:
    """Accumulates the messages of one pass over the file."""

    def __init__(self, map_count: int) -> None:
        self.est: list[tuple[int, Array, Array]] = []
        self.truth: list[tuple[int, Array, Array]] = []
        self.errors: list[Any] = []
        self.maps: list[tuple[int, IntArray, Array]] = []
        self.map_stride = max(1, math.ceil(map_count / MAX_MAP_SNAPSHOTS))
        self.map_seen = 0
        self.last_map: tuple[int, IntArray, Array] | None = None
        self.true_map: LandmarkSet | None = None
        self.innovations: list[tuple[int, IntArray, Array]] = []
        self.smoothed: list[tuple[int, Array, Array]] = []
        self.smoothed_map: LandmarkSet | None = None

    def pose(self, msg: Any, into: list[tuple[int, Array, Array]]) -> None:
        p = conversions.pose_from_msg(msg)
        into.append((p.stamp_ns, p.rotation, p.position))

    def estimated_map(self, msg: Any) -> None:
        m = conversions.landmark_map_from_msg(msg)
        item = (m.stamp_ns, m.ids, m.positions)
        if self.map_seen % self.map_stride == 0:
            self.maps.append(item)
        self.map_seen += 1
        self.last_map = item

    def error(self, msg: Any) -> None:
        values = (
            float(msg.reduced_attitude_error),
            float(msg.body_velocity_error),
            float(msg.max_landmark_error),
            float(msg.lyapunov),
            float(msg.roll_error),
            float(msg.pitch_error),
            float(msg.yaw_error),
            float(msg.position_error.x),
            float(msg.position_error.y),
            float(msg.position_error.z),
        )
        ids = np.asarray(msg.landmark_ids, dtype=np.int64).reshape(-1)
        errs = np.asarray(msg.landmark_errors, dtype=np.float64).reshape(-1)
        if len(ids) != len(errs):
            raise LogError(f"{len(ids)} landmark ids but {len(errs)} landmark errors")
        self.errors.append((conversions.stamp_to_ns(msg.header.stamp), values, ids, errs))

    def innovation(self, msg: Any) -> None:
        f = innovation_from_msg(msg)
        keep = ~(np.isin(f.ids, f.new_ids) & np.all(f.innovations == 0.0, axis=1))
        self.innovations.append((f.stamp_ns, f.ids[keep], f.innovations[keep]))


def _poses(items: list[tuple[int, Array, Array]]) -> Poses:
    items = sorted(items, key=lambda it: it[0])
    return Poses(
        np.array([it[0] for it in items], dtype=np.int64),
        np.array([it[1] for it in items], dtype=np.float64).reshape(-1, 3, 3),
        np.array([it[2] for it in items], dtype=np.float64).reshape(-1, 3),
    )


def _dense(rows: list[tuple[IntArray, Array]], width: int) -> tuple[IntArray, Array]:
    """Union of ids (ascending) and a ``(K, L, width)`` array, NaN where absent."""
    ids = np.unique(np.concatenate([r[0] for r in rows] or [np.zeros(0, dtype=np.int64)]))
    out = np.full((len(rows), len(ids), width), np.nan)
    for k, (row_ids, values) in enumerate(rows):
        out[k, np.searchsorted(ids, row_ids)] = values.reshape(len(row_ids), width)
    return ids.astype(np.int64), out


def _error_series(items: list[Any]) -> ErrorSeries:
    items = sorted(items, key=lambda it: it[0])
    v = np.array([it[1] for it in items], dtype=np.float64).reshape(-1, 10)
    ids, dense = _dense([(it[2], it[3]) for it in items], 1)
    return ErrorSeries(
        stamps_ns=np.array([it[0] for it in items], dtype=np.int64),
        reduced_attitude=v[:, 0],
        body_velocity=v[:, 1],
        max_landmark=v[:, 2],
        lyapunov=v[:, 3],
        roll=v[:, 4],
        pitch=v[:, 5],
        yaw=v[:, 6],
        position=v[:, 7:10],
        landmark_ids=ids,
        landmark_errors=dense[:, :, 0],
    )


def _map_series(c: _Collector) -> MapSeries | None:
    if c.last_map is None:
        return None
    maps = list(c.maps)
    if maps[-1] is not c.last_map:
        maps.append(c.last_map)
    ids, dense = _dense([(m[1], m[2]) for m in maps], 3)
    return MapSeries(np.array([m[0] for m in maps], dtype=np.int64), ids, dense)


def _innovation_series(items: list[tuple[int, IntArray, Array]]) -> InnovationSeries:
    items = sorted(items, key=lambda it: it[0])
    frame = np.concatenate(
        [np.full(len(it[1]), k, dtype=np.intp) for k, it in enumerate(items)]
        or [np.zeros(0, dtype=np.intp)]
    )
    ids = np.concatenate([it[1] for it in items] or [np.zeros(0, dtype=np.int64)])
    vectors = np.concatenate([it[2] for it in items] or [np.zeros((0, 3))]).reshape(-1, 3)
    return InnovationSeries(
        np.array([it[0] for it in items], dtype=np.int64), frame, ids, vectors.astype(np.float64)
    )


def read_run(path: Path) -> RunData:
    """Read a ``lislam run`` output; an unreadable or unsuitable file is a ``LogError``."""
    path = Path(path)
    with open_log(path) as reader:
        topics = reader.topics()
        meta = _metadata(path)
        info = _info(path, meta)
        if ESTIMATE_TOPIC not in topics or topics[ESTIMATE_TOPIC].count == 0:
            raise LogError(f"{path}: no {ESTIMATE_TOPIC} messages (not a lislam run output?)")
        # the IMU truth the run compared against (any input type, composed to the IMU)
        truth_topic: str | None = TRUTH_POSE_TOPIC
        if TRUTH_POSE_TOPIC not in topics:
            truth_topic = _single(path, topics, typestore.POSE_STAMPED, "ground-truth pose")
        map_topic = _single(path, topics, typestore.LANDMARK_ARRAY, "true landmark map")
        maps_count = topics[LANDMARKS_TOPIC].count if LANDMARKS_TOPIC in topics else 0
        c = _Collector(maps_count)
        handlers: dict[str, Any] = {ESTIMATE_TOPIC: lambda m: c.pose(m, c.est)}
        if truth_topic is not None:
            handlers[truth_topic] = lambda m: c.pose(m, c.truth)
        if map_topic is not None:
            handlers[map_topic] = lambda m: setattr(
                c, "true_map", _landmark_set(conversions.landmark_map_from_msg(m))
            )
        if LANDMARKS_TOPIC in topics:
            handlers[LANDMARKS_TOPIC] = c.estimated_map
        if ERRORS_TOPIC in topics:
            handlers[ERRORS_TOPIC] = c.error
        if INNOVATION_TOPIC in topics:
            handlers[INNOVATION_TOPIC] = c.innovation
        if SMOOTHED_POSE_TOPIC in topics:
            handlers[SMOOTHED_POSE_TOPIC] = lambda m: c.pose(m, c.smoothed)
        if SMOOTHED_LANDMARKS_TOPIC in topics:
            handlers[SMOOTHED_LANDMARKS_TOPIC] = lambda m: setattr(
                c, "smoothed_map", _landmark_set(conversions.landmark_map_from_msg(m))
            )
        for raw in reader.messages(list(handlers)):
            try:
                handlers[raw.topic](raw.msg)
            except LogError as err:
                raise LogError(f"{path}: topic {raw.topic}: {err}") from err
    return RunData(
        path=path,
        info=info,
        topics=tuple(topics.values()),
        estimate=_poses(c.est),
        truth=_poses(c.truth) if c.truth else None,
        truth_topic=truth_topic if c.truth else None,
        errors=_error_series(c.errors) if c.errors else None,
        estimated_map=_map_series(c),
        true_map=c.true_map,
        innovation=_innovation_series(c.innovations) if c.innovations else None,
        smoothed=_poses(c.smoothed) if c.smoothed else None,
        smoothed_map=c.smoothed_map,
    )


def _landmark_set(m: Any) -> LandmarkSet:
    return LandmarkSet(np.asarray(m.ids, dtype=np.int64), np.asarray(m.positions, np.float64))
