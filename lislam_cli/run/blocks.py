"""``lislam run``'s core: events collected into blocks, estimated and written per block.

:class:`Collector` holds the converted inputs by kind. An input may arrive out of stamp
order by at most the reorder window (older than the newest stamp seen minus the window
is an error; a late ground-truth sample is skipped and counted). Once a block's worth is
held, everything older than ``newest - window`` is released in stamp order (at equal
stamps: true map, IMU, ground truth, landmark frame — each stream by arrival), so no
later input can precede a released one. Memory is bounded by the block size.

:class:`BlockRun` runs the estimator of the configuration (:func:`make_estimator`: the
observer's :class:`observer.blocks.BlockEstimator`, or the invariant-EKF baseline's
:class:`inekf.blocks.InekfBlockEstimator`, same interface) over a released block, computes
the errors against the truth (:mod:`evaluation.instant_batch`) and writes every output topic of the
block at once (:mod:`msgs.cdr_batch`, :mod:`msgs.scene`), as ``run.pipeline``'s docstring
lists them. What needs the whole run — the ``world -> map`` alignment, the paths, the true
map's markers and ``/tf_static`` — :meth:`BlockRun.finish` writes after the last block,
stamped at the first log time of the output (an MCAP chunk out of log-time order, which
every indexed reader merges by log time).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core.events import LandmarkFrame, LandmarkMap
from lislam_cli.core.frames import FrameTree, StaticTransform, Transform
from lislam_cli.evaluation.alignment import FourDofSums
from lislam_cli.evaluation.instant import InstantErrors
from lislam_cli.evaluation.instant_batch import BlockErrors, MapSnapshots, block_errors
from lislam_cli.inekf.blocks import InekfBlockEstimator, InekfBlockResult, InekfStart
from lislam_cli.inekf.filter import HandoverSettings, InekfSettings
from lislam_cli.inekf.star import StarSettings
from lislam_cli.logs.write import McapLogWriter
from lislam_cli.msgs import cdr, cdr_batch, scene, typestore
from lislam_cli.msgs.innovation import innovation_bytes
from lislam_cli.msgs.topics import (
    CLOUD_TOPIC,
    ERRORS_TOPIC,
    IMU_BIAS_TOPIC,
    INNOVATION_TOPIC,
    LANDMARKS_TOPIC,
    MARKERS_TOPIC,
    ODOMETRY_TOPIC,
    PATH_TOPIC,
    POSE_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TRUTH_MARKERS_TOPIC,
    TRUTH_PATH_TOPIC,
    TRUTH_POSE_TOPIC,
    TRUTH_VELOCITY_TOPIC,
)
from lislam_cli.observer.blocks import Block, BlockEstimator, BlockResult, FrameResult
from lislam_cli.observer.initial import InitialEstimate
from lislam_cli.observer.reference import LandmarkInit, ObserverSettings
from lislam_cli.run.handover import HandoverBlockEstimator
from lislam_cli.run.reorder import CopyBatch, Released
from lislam_cli.run.truth_batch import TruthArrays
from lislam_cli.smoother.problem import Recording

__all__ = ["AnyBlockEstimator", "BlockRun", "ErrorSummary", "make_estimator"]

Array = NDArray[np.float64]


_MAX_LANDMARK_VALUES = 1_000_000  # truths x map landmarks per error batch (memory)


#: ``/lislam/path`` and ``/lislam/groundtruth/path`` keep the first pose of every interval
#: of this length from the first pose on, and the last pose.
PATH_PERIOD_NS = 100_000_000
#: ``/lislam/landmarks/markers`` is written after a frame at least this long after the
#: last one written, and after every frame that changes the set of landmarks.
MARKER_PERIOD_NS = 500_000_000


class _Trail:
    """Poses decimated to one per ``PATH_PERIOD_NS`` interval, gathered block by block."""

    def __init__(self) -> None:
        self.t0: int | None = None
        self.bucket = -1
        self.parts: list[tuple[NDArray[np.int64], Array, Array]] = []
        self.last: tuple[NDArray[np.int64], Array, Array] | None = None

    def add(self, stamps: NDArray[np.int64], R: Array, x: Array) -> None:
        if len(stamps) == 0:
            return
        if self.t0 is None:
            self.t0 = int(stamps[0])
        bucket = (stamps - self.t0) // PATH_PERIOD_NS
        keep = np.flatnonzero(np.diff(bucket, prepend=self.bucket) > 0)
        self.bucket = int(bucket[-1])
        self.parts.append((stamps[keep], R[keep], x[keep]))
        self.last = (stamps[-1:].copy(), R[-1:].copy(), x[-1:].copy())  # not the block

    def poses(self) -> tuple[NDArray[np.int64], Array, Array]:
        parts = list(self.parts)
        if self.last is not None and (not parts or self._last_kept() != int(self.last[0][0])):
            parts.append(self.last)
        if not parts:
            return np.zeros(0, np.int64), np.zeros((0, 3, 3)), np.zeros((0, 3))
        return (
            np.concatenate([p[0] for p in parts]),
            np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]),
        )

    def _last_kept(self) -> int | None:
        for t, _, _ in reversed(self.parts):
            if len(t):
                return int(t[-1])
        return None


#: The run summary also gives the RMS errors from this long after the first error on
#: (the initial transient excluded; issue 4's measure).
SETTLED_AFTER_NS = 10_000_000_000


@dataclass(frozen=True)
class ErrorSummary:
    """Final and RMS errors over a run with ground truth."""

    samples: int
    final: InstantErrors
    rms_reduced_attitude: float
    rms_body_velocity: float
    rms_landmark: float
    # the same from ``settled_after`` [s] after the first error on (transient excluded)
    settled_after: float = 10.0
    settled_samples: int = 0
    settled_rms_reduced_attitude: float = math.nan
    settled_rms_body_velocity: float = math.nan
    settled_rms_landmark: float = math.nan
    lyapunov_first: float = math.nan  # at the first error
    lyapunov_rises: int = 0  # samples at which the Lyapunov value rose


@dataclass
class _Totals:
    samples: int = 0
    sq: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    landmarks: int = 0
    last: InstantErrors | None = None

    def add(self, e: BlockErrors, mask: NDArray[np.bool_], rows: NDArray[np.bool_]) -> None:
        """Sums of squares of the errors of ``rows`` (a selection of the stamps)."""
        self.samples += int(rows.sum())
        self.sq[0] += float(np.sum(e.reduced_attitude[rows] ** 2))
        self.sq[1] += float(np.sum(e.body_velocity[rows] ** 2))
        self.sq[2] += float(np.sum(e.landmark[rows][mask[rows]] ** 2))
        self.landmarks += int(mask[rows].sum())

    def rms(self) -> tuple[float, float, float]:
        n = max(self.samples, 1)
        return (
            math.sqrt(self.sq[0] / n),
            math.sqrt(self.sq[1] / n),
            math.sqrt(self.sq[2] / max(self.landmarks, 1)),
        )


#: What ``estimator:`` selects; each takes a ``Block`` and returns a ``BlockResult``.
AnyBlockEstimator = BlockEstimator | InekfBlockEstimator | HandoverBlockEstimator


def make_estimator(
    estimator: str,
    observer: ObserverSettings,
    inekf: InekfSettings,
    initial: InitialEstimate,
    backend: str,
    handover: HandoverSettings | None = None,
    information: bool = False,
    start: InekfStart | None = None,
) -> AnyBlockEstimator:
    """The block estimator ``estimator`` names (``observer``, ``inekf`` or
    ``observer+inekf``: ``run.handover``); the baseline takes its gravity from the
    observer's settings (one source); ``start``: the hand-over's filter from the first IMU
    sample (``handover.start: log``, ``run.rewind``)."""
    hand = HandoverSettings() if handover is None else handover
    if estimator == "observer+inekf":
        return HandoverBlockEstimator(observer, inekf, hand, initial, backend, start=start)
    if information:  # the observer's gains from information (``observer.gains``)
        info = StarSettings(inekf)
        return HandoverBlockEstimator(observer, inekf, hand, initial, backend, info, start)
    if estimator == "inekf":
        return InekfBlockEstimator(replace(inekf, gravity=observer.gravity), initial, backend)
    return BlockEstimator(observer, initial, backend)


class BlockRun:
    """Estimation, errors and output of one run, block after block."""

    def __init__(
        self,
        config: RunConfig,
        writer: McapLogWriter,
        imu_frame: str,
        true_map: LandmarkMap | None,
        truth_frame: str = "world",
        start: InekfStart | None = None,
    ) -> None:
        self.config = config
        self.writer = writer
        self.imu_frame = imu_frame
        self.true_map = true_map
        self.truth_frame = truth_frame  # the frame of the truth, world -> map aligned
        self._trail = _Trail()
        self._truth_trail = _Trail()
        self._sums = FourDofSums()
        self._marker_ns: int | None = None  # the last frame written as markers
        self._marker_ids = np.zeros(0, dtype=np.int64)  # and its landmarks
        self.estimator = make_estimator(
            config.estimator,
            config.observer,
            config.inekf,
            config.initial,
            config.backend,
            config.handover,
            config.gain_mode == "information",
            start,
        )
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.totals = _Totals()
        self.settled = _Totals()  # from SETTLED_AFTER_NS after the first error on
        self._first_error_ns: int | None = None
        # set by ``lislam run`` when it smooths: the run recorded for the smoother
        self.recording: Recording | None = None
        self.truth_parts: list[TruthArrays] = []
        self.lyapunov_first = math.nan  # the Lyapunov value at the first error
        self.lyapunov_rises = 0  # steps where it rose (Theorem 1: never, in continuous time)
        self._lyapunov_last = math.nan

    @property
    def settled_from_ns(self) -> int | None:
        """The stamp from which the settled errors count (None: no error yet)."""
        first = self._first_error_ns
        return None if first is None else first + SETTLED_AFTER_NS

    def _record(
        self, block: Released, frames: tuple[LandmarkFrame, ...], result: BlockResult
    ) -> None:
        rec = self.recording
        assert rec is not None
        rec.add_imu(block.imu_stamps, block.imu_values, result.imu_R, result.imu_v, result.imu_x)
        rec.add_frames(frames)
        for f in result.frames:
            if f.applied:
                rec.add_map(f.ids, f.p)
        rec.set_biases(*self.estimator.biases()[:2])
        if len(block.truths.stamps):
            self.truth_parts.append(block.truths)

    def process(self, block: Released) -> None:
        """Estimate, evaluate and write one released block."""
        frames = tuple(f for _, f in block.frames)
        truths = block.truths
        q_stamps = truths.stamps
        g = block.imu_values
        merged = Block.merge(block.imu_stamps, g[:, :3], g[:, 3:], q_stamps, frames)
        result = self.estimator.run(merged)
        if self.recording is not None:
            self._record(block, frames, result)
        if len(block.imu_stamps):
            if self.first_ns is None:
                self.first_ns = int(block.imu_stamps[0])
            self.last_ns = int(block.imu_stamps[-1])
        self._write_copies(block.copies)
        self._write_imu(block, result)
        self._write_frames(result)
        if len(truths):
            self._write_truths(block, result, q_stamps)
        self.writer.flush()

    def _write_copies(self, copies: list[CopyBatch]) -> None:
        """The copied input messages, in batches."""
        for b in copies:
            self.writer.write_many_raw(b.topic, b.msgtype, b.stamps, b.payload, b.offsets)

    def _write_imu(self, block: Released, result: BlockResult) -> None:
        k = len(block.imu_stamps)
        if k == 0:
            return
        frame, child = self.config.map_frame, self.imu_frame or "imu"
        stamps = block.imu_stamps
        R, v, x = result.imu_R, result.imu_v, result.imu_x
        pose = cdr_batch.pose_stamped_rows(stamps, frame, R, x)
        body_v = np.einsum("kji,kj->ki", R, v)
        rate = block.imu_values[:, :3]  # the raw gyro, or the estimator's corrected one
        if isinstance(result, InekfBlockResult) and result.imu_angular_velocity is not None:
            rate = result.imu_angular_velocity
        odometry = cdr_batch.odometry_rows(
            stamps, frame, child, R, x, body_v, rate,
            result.imu_pose_covariance, result.imu_twist_covariance,
        )  # fmt: skip
        tf = cdr_batch.tf_rows(stamps, frame, child, R, x)
        self.writer.write_fixed_raw(POSE_TOPIC, typestore.POSE_STAMPED, stamps, pose)
        self.writer.write_fixed_raw(ODOMETRY_TOPIC, typestore.ODOMETRY, stamps, odometry)
        self.writer.write_fixed_raw(TF_TOPIC, typestore.TF_MESSAGE, stamps, tf)
        self._trail.add(stamps, R, x)

    def _write_frames(self, result: BlockResult) -> None:
        """The map and the innovation after every applied frame, one batch each."""
        frame = self.config.map_frame
        stamps: list[int] = []
        maps: list[bytes] = []
        innovations: list[bytes] = []
        biases: list[tuple[int, Array]] = []  # after the frames whose estimator gives them
        marked: list[FrameResult] = []
        for f in result.frames:
            c = f.correction
            if c is None:
                continue
            stamps.append(c.stamp_ns)
            maps.append(cdr.landmark_array(c.stamp_ns, frame, f.ids, f.p))
            innovations.append(innovation_bytes(c, frame))
            if f.bias is not None:
                biases.append((c.stamp_ns, f.bias))
            if (
                self._marker_ns is None
                or not np.array_equal(f.ids, self._marker_ids)
                or c.stamp_ns >= self._marker_ns + MARKER_PERIOD_NS
            ):
                self._marker_ns, self._marker_ids = c.stamp_ns, f.ids
                marked.append(f)
        if not stamps:
            return
        t = np.array(stamps, dtype=np.int64)
        if biases:
            tb = np.array([s for s, _ in biases], dtype=np.int64)
            b = np.array([v for _, v in biases], dtype=np.float64).reshape(-1, 6)
            rows = cdr_batch.imu_bias_rows(tb, self.imu_frame or "imu", b[:, :3], b[:, 3:])
            self.writer.write_fixed_raw(IMU_BIAS_TOPIC, typestore.IMU_BIAS, tb, rows)
        self._write_markers(marked)
        for topic, msgtype, items in (
            (LANDMARKS_TOPIC, typestore.LANDMARK_ARRAY, maps),
            (INNOVATION_TOPIC, typestore.INNOVATION, innovations),
        ):
            offsets = np.zeros(len(items) + 1, dtype=np.int64)
            np.cumsum([len(b) for b in items], out=offsets[1:])
            payload = np.frombuffer(b"".join(items), dtype=np.uint8)
            self.writer.write_many_raw(topic, msgtype, t, payload, offsets)

    def _write_markers(self, frames: list[FrameResult]) -> None:
        """``/lislam/landmarks/markers`` of ``frames``: one batch per run of equal maps' ids;
        ``/lislam/landmarks/cloud`` of the same maps, one batch."""
        if frames:
            t = np.array([f.correction.stamp_ns for f in frames if f.correction], dtype=np.int64)
            items = [
                scene.cloud_message(int(s), self.config.map_frame, f.ids, f.p)
                for s, f in zip(t.tolist(), frames, strict=True)
            ]
            offsets = np.zeros(len(items) + 1, dtype=np.int64)
            np.cumsum([len(b) for b in items], out=offsets[1:])
            payload = np.frombuffer(b"".join(items), dtype=np.uint8)
            self.writer.write_many_raw(CLOUD_TOPIC, typestore.POINT_CLOUD2, t, payload, offsets)
        lo = 0
        while lo < len(frames):
            hi = lo + 1
            while hi < len(frames) and np.array_equal(frames[hi].ids, frames[lo].ids):
                hi += 1
            group = frames[lo:hi]
            t = np.array([f.correction.stamp_ns for f in group if f.correction], dtype=np.int64)
            p = np.stack([f.p for f in group])
            rows = scene.marker_rows(
                t, self.config.map_frame, group[0].ids, p, scene.ESTIMATE_STYLE
            )
            self.writer.write_fixed_raw(MARKERS_TOPIC, typestore.MARKER_ARRAY, t, rows)
            lo = hi

    def finish(self, tree: FrameTree) -> None:
        """After the last block: ``/tf_static`` (the static transforms ``tree`` and, with
        ground truth, ``world -> map``), the paths and the true map's markers, each one
        latched message at the output's first log time."""
        self.writer.flush()
        start = self.writer.start_time
        if start is None:
            return
        map_frame, world = self.config.map_frame, self.truth_frame
        edges = list(tree)
        if self._sums.pairs:
            s = self._sums.similarity(self.config.observer.gravity)
            edges.insert(
                0, StaticTransform(world, map_frame, Transform.of(s.rotation, s.translation))
            )
        w = self.writer
        if edges:
            w.write_raw(
                TF_STATIC_TOPIC,
                typestore.TF_MESSAGE,
                scene.tf_message(start, edges),
                start,
                latched=True,
            )
        for topic, frame, trail in (
            (PATH_TOPIC, map_frame, self._trail),
            (TRUTH_PATH_TOPIC, world, self._truth_trail),
        ):
            t, R, x = trail.poses()
            if len(t):
                w.write_raw(
                    topic,
                    typestore.PATH,
                    scene.path_message(start, frame, t, R, x),
                    start,
                    latched=True,
                )
        m = self.true_map
        if m is not None and len(m.ids):
            rows = scene.marker_rows(
                np.array([start], np.int64), world, m.ids, m.positions[None], scene.TRUTH_STYLE
            )
            w.write_raw(
                TRUTH_MARKERS_TOPIC, typestore.MARKER_ARRAY, rows[0].tobytes(), start, latched=True
            )

    def _write_truths(
        self, block: Released, result: BlockResult, q_stamps: NDArray[np.int64]
    ) -> None:
        world = self.truth_frame
        t_R, t_v, t_x = block.truths.R, block.truths.v, block.truths.x
        self._truth_trail.add(q_stamps, t_R, t_x)
        valid = result.query_valid
        self._sums = self._sums.added(result.query_x[valid], t_x[valid])
        rows = cdr_batch.pose_stamped_rows(q_stamps, world, t_R, t_x)
        self.writer.write_fixed_raw(TRUTH_POSE_TOPIC, typestore.POSE_STAMPED, q_stamps, rows)
        rows = cdr_batch.vector3_stamped_rows(q_stamps, world, t_v)
        self.writer.write_fixed_raw(TRUTH_VELOCITY_TOPIC, typestore.VECTOR3_STAMPED, q_stamps, rows)
        # the true map of each truth: the last one at or before its stamp
        map_stamps = np.array([s for s, _ in block.maps], dtype=np.int64)
        which = np.searchsorted(map_stamps, q_stamps, side="right") - 1
        for group in np.unique(which):
            sel = np.flatnonzero((which == group) & valid)
            true_map = self.true_map if group < 0 else block.maps[group][1]
            if len(sel):
                self._errors(sel, true_map, t_R, t_v, t_x, q_stamps, result)
        if len(block.maps):
            self.true_map = block.maps[-1][1]

    def _errors(
        self,
        sel: NDArray[np.intp],
        true_map: LandmarkMap | None,
        t_R: Array,
        t_v: Array,
        t_x: Array,
        q_stamps: NDArray[np.int64],
        result: BlockResult,
    ) -> None:
        map_ids = np.zeros(0, np.int64) if true_map is None else true_map.ids
        map_p = np.zeros((0, 3)) if true_map is None else true_map.positions
        m_count = len(map_ids)
        zero_init = self.config.observer.landmark_init is LandmarkInit.ZERO
        snapshots = MapSnapshots(result, map_ids, zero_init)
        step = max(1, _MAX_LANDMARK_VALUES // max(m_count, 1))
        for lo in range(0, len(sel), step):
            part = sel[lo : lo + step]
            est_p, mask = snapshots.at(part)
            e = block_errors(
                t_R[part], t_v[part], t_x[part], result.query_R[part], result.query_v[part],
                result.query_x[part], map_p, est_p, mask, self.config.observer,
            )  # fmt: skip
            self._write_errors(q_stamps[part], map_ids, e.landmark, mask, e)
            tot = self.totals
            stamps = q_stamps[part]
            if self._first_error_ns is None:
                self._first_error_ns = int(stamps[0])
            tot.add(e, mask, np.ones(len(part), dtype=np.bool_))
            self._count_lyapunov(e.lyapunov)
            self.settled.add(e, mask, stamps >= self._first_error_ns + SETTLED_AFTER_NS)
            j = len(part) - 1
            tot.last = InstantErrors(
                stamp_ns=int(q_stamps[part][j]),
                reduced_attitude=float(e.reduced_attitude[j]),
                body_velocity=float(e.body_velocity[j]),
                landmark_ids=map_ids[mask[j]],
                landmark_errors=e.landmark[j][mask[j]],
                lyapunov=float(e.lyapunov[j]),
                roll=float(e.rpy[j, 0]),
                pitch=float(e.rpy[j, 1]),
                yaw=float(e.rpy[j, 2]),
                position=e.position[j].copy(),
            )

    def _write_errors(
        self,
        stamps: NDArray[np.int64],
        map_ids: NDArray[np.int64],
        landmark: Array,
        mask: NDArray[np.bool_],
        e: BlockErrors,
    ) -> None:
        # runs of stamps with the same set of landmarks share one layout
        change = np.flatnonzero(np.any(mask[1:] != mask[:-1], axis=1)) + 1
        bounds = [0, *change.tolist(), len(mask)]
        for lo, hi in itertools.pairwise(bounds):
            sel = np.arange(lo, hi)
            key = mask[lo]
            ids = np.broadcast_to(map_ids[key], (len(sel), int(key.sum())))
            rows = cdr_batch.errors_rows(
                stamps[sel], self.config.map_frame, reduced_attitude=e.reduced_attitude[sel],
                body_velocity=e.body_velocity[sel], landmark_ids=ids,
                landmark_errors=landmark[sel][:, key], lyapunov=e.lyapunov[sel], rpy=e.rpy[sel],
                position=e.position[sel],
            )  # fmt: skip
            self.writer.write_fixed_raw(ERRORS_TOPIC, typestore.OBSERVER_ERRORS, stamps[sel], rows)

    def summary_values(self) -> tuple[int, InstantErrors | None, float, float, float]:
        t = self.totals
        if t.last is None:
            return 0, None, math.nan, math.nan, math.nan
        return (t.samples, t.last, *t.rms())

    def _count_lyapunov(self, values: NDArray[np.float64]) -> None:
        if not len(values):
            return
        if math.isnan(self.lyapunov_first):
            self.lyapunov_first = float(values[0])
        steps = np.diff(np.concatenate(([self._lyapunov_last], values)))
        self.lyapunov_rises += int(np.count_nonzero(steps > 0.0))
        self._lyapunov_last = float(values[-1])

    def settled_values(self) -> tuple[int, float, float, float]:
        """Samples and RMS errors from ``SETTLED_AFTER_NS`` after the first error on."""
        return (self.settled.samples, *self.settled.rms())
