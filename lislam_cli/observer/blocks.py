"""The observer over a block of events at once: what ``lislam run`` calls per block.

A block is the IMU samples, landmark frames and query stamps (ground truth) of a span of
the log, in stamp order (at equal stamps: IMU, query, frame — ``observer/estimator.py``'s
semantics). :class:`BlockEstimator` keeps the estimate between blocks and returns, for
one block, the estimate at every IMU stamp (after the sample, as ``Estimator.on_imu``),
at every query stamp (``Estimator.state_at``, not committed), and what every frame did
(``observer.reference.Correction``'s fields and the map after it).

Two backends give the same result (tests: 1e-12):

* ``numpy``: the reference — :class:`observer.estimator.Estimator` one event at a time;
* ``numba``: one compiled loop over the whole block (``observer.reference.propagate``'s flow and
  ``correct.correct_frame_kernel``), which is what makes a run as fast as reading the log.

The Python side of the compiled path only maps landmark ids to rows (new ids in the
order the reference adds them) and checks duplicate ids.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import jit
from lislam_cli.core.events import EventKind, ImuSample, LandmarkFrame
from lislam_cli.errors import ObserverError
from lislam_cli.observer.compiled import correct
from lislam_cli.observer.estimator import Estimator
from lislam_cli.observer.initial import InitialEstimate
from lislam_cli.observer.reference import (
    Correction,
    ObserverSettings,
    ObserverState,
    require_unique_ids,
)

__all__ = [
    "FRAME",
    "IMU",
    "QUERY",
    "Block",
    "BlockEstimator",
    "BlockResult",
    "FrameResult",
    "NonFiniteEstimateError",
]

Array = NDArray[np.float64]
IdArray = NDArray[np.int64]

#: Event kinds of a block (``core.events.EventKind``; a query is a ground-truth stamp).
IMU, QUERY, FRAME = EventKind.IMU, EventKind.TRUTH, EventKind.FRAME


class NonFiniteEstimateError(ObserverError):
    """The estimate stopped being finite after an input: absurd values in the log, or
    (``diverged`` names it) a filter that diverged, as a local filter may from a far start."""

    def __init__(self, stamp_ns: int, kind: int, diverged: str = "") -> None:
        what = "IMU sample" if kind == IMU else "landmark frame"
        super().__init__(f"the estimate is no longer finite after the {what} at {stamp_ns} ns")
        self.stamp_ns = stamp_ns
        self.kind = kind
        self.diverged = diverged


def _finite(*arrays: Array) -> bool:
    return all(bool(np.isfinite(a).all()) for a in arrays)


@dataclass(frozen=True, eq=False)
class Block:
    """The events of one span in stamp order: ``kinds[e]`` and ``index[e]`` into the
    IMU arrays, the query stamps or ``frames``."""

    kinds: NDArray[np.int8]
    index: NDArray[np.int64]
    imu_stamps: NDArray[np.int64]
    gyro: Array
    accel: Array
    query_stamps: NDArray[np.int64]
    frames: tuple[LandmarkFrame, ...]

    @staticmethod
    def merge(
        imu_stamps: NDArray[np.int64],
        gyro: Array,
        accel: Array,
        query_stamps: NDArray[np.int64],
        frames: tuple[LandmarkFrame, ...],
    ) -> Block:
        """Merge the three streams (each in stamp order) into one event order."""
        f_stamps = np.array([f.stamp_ns for f in frames], dtype=np.int64)
        stamps = np.concatenate([imu_stamps, query_stamps, f_stamps])
        kinds = np.concatenate(
            [
                np.full(len(imu_stamps), IMU, np.int8),
                np.full(len(query_stamps), QUERY, np.int8),
                np.full(len(frames), FRAME, np.int8),
            ]
        )
        index = np.concatenate(
            [np.arange(len(imu_stamps)), np.arange(len(query_stamps)), np.arange(len(frames))]
        ).astype(np.int64)
        order = np.lexsort((index, kinds, stamps))
        return Block(kinds[order], index[order], imu_stamps, gyro, accel, query_stamps, frames)

    def stamps(self) -> NDArray[np.int64]:
        """The stamp of every event, in event order."""
        out = np.zeros(len(self.kinds), dtype=np.int64)
        imu, query, frame = self.kinds == IMU, self.kinds == QUERY, self.kinds == FRAME
        out[imu] = self.imu_stamps[self.index[imu]]
        out[query] = self.query_stamps[self.index[query]]
        f_stamps = np.array([f.stamp_ns for f in self.frames], dtype=np.int64)
        out[frame] = f_stamps[self.index[frame]]
        return out


@dataclass(frozen=True, eq=False)
class FrameResult:
    """What one frame did (no correction: a frame before the first IMU sample)."""

    correction: Correction | None
    ids: IdArray  # the map after the frame: ids and positions (world frame)
    p: Array
    bias: Array | None = None  # (6,) gyro then accelerometer bias after the frame

    @property
    def applied(self) -> bool:
        return self.correction is not None


@dataclass(frozen=True, eq=False)
class BlockResult:
    """The estimate at the block's IMU and query stamps, and the frames' results.

    ``query_valid[q]`` is False before the first IMU sample; ``query_frame[q]`` is the
    index of the last frame before query ``q`` (-1: none in this block; the map at the
    query is then :attr:`map_before`).
    """

    imu_R: Array
    imu_v: Array
    imu_x: Array
    query_R: Array
    query_v: Array
    query_x: Array
    query_valid: NDArray[np.bool_]
    query_frame: NDArray[np.int64]
    frames: tuple[FrameResult, ...]
    map_before: tuple[IdArray, Array]
    # (k, 6, 6) covariances of the IMU estimates, for an estimator that has them (the
    # synchronous observer has none: None, written as zeros in /lislam/odometry)
    imu_pose_covariance: Array | None = None
    imu_twist_covariance: Array | None = None


class BlockEstimator:
    """The estimate carried from block to block (``backend``: ``numpy`` or ``numba``)."""

    def __init__(
        self, settings: ObserverSettings, initial: InitialEstimate, backend: str = "auto"
    ) -> None:
        if backend == "auto":
            backend = "numba" if jit.HAVE_NUMBA else "numpy"
        if backend not in ("numpy", "numba"):
            raise ObserverError(f"unknown observer backend {backend!r} (auto, numpy or numba)")
        if backend == "numba" and not jit.HAVE_NUMBA:
            raise ObserverError("the numba backend needs numba (pip install numba)")
        self.backend = backend
        self.settings = settings
        self.initial = initial
        self.imu = 0
        self.frames = 0
        self.frames_before_imu = 0
        self._reference = Estimator(settings, initial)
        self._compiled: _Compiled | None = None

    @property
    def started(self) -> bool:
        if self.backend == "numpy":
            return self._reference.started
        return self._compiled is not None and self._compiled.started

    @property
    def landmarks(self) -> int:
        if self.backend == "numpy":
            return self._reference.counts().landmarks
        return 0 if self._compiled is None else self._compiled.n

    def biases(self) -> tuple[Array, Array, float]:
        """The bias estimates ``(b_g, b_a)`` and ``elapsed`` [s] (the sum of the
        correction durations) after the blocks run so far; the initial ones before."""
        if self.backend == "numpy" and self._reference.started:
            s = self._reference.state
            return s.b_g.copy(), s.b_a.copy(), s.elapsed
        if self.backend != "numpy" and self._compiled is not None:
            c = self._compiled
            return c.b[:3].copy(), c.b[3:].copy(), float(c.elapsed[0])
        i = self.initial
        return np.array(i.gyro_bias), np.array(i.accel_bias), 0.0

    def state(self) -> tuple[ObserverState, Array | None, int]:
        """The current estimate, the held IMU input (gyro, accel; None before the
        first sample) and the stamp [ns] of the last correction."""
        if self.backend == "numpy":
            est = self._reference
            held = est.held_input()
            return est.state, held, est.last_correction_ns
        c = self._compiled
        if c is None or not c.started:
            raise ObserverError("the observer has not received an IMU sample yet")
        n = c.n
        s = ObserverState(
            int(c.clock[0]), c.R.copy(), c.v.copy(), c.x.copy(), np.array(c.ids, dtype=np.int64),
            c.p[:n].copy(), c.b[:3].copy(), c.b[3:].copy(), c.rejected[:n].copy(),
            c.provisional[:n].copy(), float(c.elapsed[0]), c.R_last.copy(),
        )  # fmt: skip
        return s, (c.inp.copy() if c.clock[3] else None), int(c.clock[1])

    def restart(
        self, R: Array, v: Array, x: Array, b: Array, ids: IdArray, p: Array, stamp_ns: int,
        held: Array, last_correction_ns: int,
    ) -> None:  # fmt: skip
        """Carry on from another estimate (R, v, x, biases ``b = (b_g, b_a)`` and the map
        ``ids``/``p``, whose first rows are the observer's landmarks in its order) at
        ``stamp_ns`` with the IMU input ``held``; the observer's own bookkeeping (gating,
        warm-up, elapsed time) is kept, new landmarks start as fresh ones."""
        old, _, _ = self.state()
        n_old = len(old.ids)
        if not np.array_equal(np.asarray(ids[:n_old]), old.ids):
            raise ObserverError("a restart's map must extend the observer's map in its order")
        n = len(ids)
        if self.backend == "numpy":
            rejected = np.zeros(n, dtype=np.int64)
            rejected[:n_old] = old.rejected
            provisional = np.zeros(n, dtype=np.bool_)
            provisional[:n_old] = old.provisional
            state = replace(
                old, stamp_ns=stamp_ns, R=R.copy(), v=v.copy(), x=x.copy(),
                ids=np.array(ids, dtype=np.int64), p=p.copy(), b_g=b[:3].copy(),
                b_a=b[3:].copy(), rejected=rejected, provisional=provisional,
            )  # fmt: skip
            self._reference.resume(state, held, last_correction_ns)
            return
        c = self._compiled
        assert c is not None  # state() raised otherwise
        for i in ids[n_old:].tolist():
            c.rows[int(i)] = len(c.ids)
            c.ids.append(int(i))
        c._grow(n)
        c.p[:n] = p
        c.rejected[n_old:n] = 0
        c.provisional[n_old:n] = False
        c.R[:], c.v[:], c.x[:], c.b[:] = R, v, x, b
        c.inp[:] = held
        c.clock[0], c.clock[1], c.clock[3] = stamp_ns, last_correction_ns, 1

    def run(self, block: Block) -> BlockResult:
        """Process one block (after the previous one)."""
        if self.backend == "numpy":
            result = _run_reference(self._reference, block)
        else:
            if self._compiled is None:
                self._compiled = _Compiled(self.settings, self.initial)
            result = self._compiled.run(block)
        self.imu += len(block.imu_stamps)
        applied = sum(f.applied for f in result.frames)
        self.frames += applied
        self.frames_before_imu += len(result.frames) - applied
        return result


def compile_core(settings: ObserverSettings, backend: str = "auto") -> None:
    """Compile the block loop now (numba caches it on disk: slow only the first time on
    a machine); nothing to do for the numpy backend."""
    if backend == "numpy" or not jit.HAVE_NUMBA:
        return
    frame = LandmarkFrame(5_000_000, np.array([1, 2], dtype=np.int64), np.eye(3)[:2])
    block = Block.merge(
        np.array([0, 5_000_000, 10_000_000], dtype=np.int64), np.zeros((3, 3)),
        np.tile([0.0, 0.0, 9.81], (3, 1)), np.array([7_000_000], dtype=np.int64), (frame,),
    )  # fmt: skip
    with jit.compile_lock("observer"):
        BlockEstimator(settings, InitialEstimate(), "numba").run(block)


def _run_reference(est: Estimator, block: Block) -> BlockResult:
    k, q = len(block.imu_stamps), len(block.query_stamps)
    imu_R, imu_v, imu_x = np.empty((k, 3, 3)), np.empty((k, 3)), np.empty((k, 3))
    query_R, query_v, query_x = np.zeros((q, 3, 3)), np.zeros((q, 3)), np.zeros((q, 3))
    valid = np.zeros(q, dtype=np.bool_)
    query_frame = np.full(q, -1, dtype=np.int64)
    results: list[FrameResult] = []
    before = _map_of(est)
    last_frame = -1
    for kind, j in zip(block.kinds.tolist(), block.index.tolist(), strict=True):
        if kind == IMU:
            s = est.on_imu(ImuSample(int(block.imu_stamps[j]), block.gyro[j], block.accel[j]))
            imu_R[j], imu_v[j], imu_x[j] = s.R, s.v, s.x
            if not _finite(s.R, s.v, s.x):
                raise NonFiniteEstimateError(int(block.imu_stamps[j]), IMU)
        elif kind == QUERY:
            query_frame[j] = last_frame
            if est.started:
                s = est.state_at(int(block.query_stamps[j]))
                query_R[j], query_v[j], query_x[j] = s.R, s.v, s.x
                valid[j] = True
        else:
            last_frame = j
            correction = est.on_frame(block.frames[j])
            ids, p = _map_of(est)
            if correction is not None and not _finite(est.state.R, est.state.v, est.state.x, p):
                raise NonFiniteEstimateError(block.frames[j].stamp_ns, FRAME)
            b = np.concatenate([est.state.b_g, est.state.b_a]) if correction is not None else None
            results.append(FrameResult(correction, ids, p, b))
    return BlockResult(
        imu_R, imu_v, imu_x, query_R, query_v, query_x, valid, query_frame, tuple(results), before
    )


def _map_of(est: Estimator) -> tuple[IdArray, Array]:
    if not est.started:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    s = est.state
    return s.ids.copy(), s.p.copy()


class _Compiled:
    """The state of the compiled backend: flat arrays the kernel updates in place."""

    def __init__(self, settings: ObserverSettings, initial: InitialEstimate) -> None:
        self.settings = settings
        self.params = correct.pack_params(settings)
        self.d = settings.gravity.d
        self.g = settings.gravity.vector
        self.R = np.array(initial.R, dtype=np.float64)
        self.v = np.array(initial.velocity, dtype=np.float64)
        self.x = np.array(initial.position, dtype=np.float64)
        self.b = np.array([*initial.gyro_bias, *initial.accel_bias], dtype=np.float64)
        self.inp = np.zeros(6)  # the held input: gyro, accel
        # stamp, last correction stamp, started, have input
        self.clock = np.zeros(4, dtype=np.int64)
        self.p = np.zeros((16, 3))
        self.rejected = np.zeros(16, dtype=np.int64)
        self.provisional = np.zeros(16, dtype=np.bool_)
        self.elapsed = np.zeros(1)  # the sum of the correction durations [s]
        self.R_last = np.zeros((3, 3))  # R after the last correction (zeros: none yet)
        self.ids: list[int] = []
        self.rows: dict[int, int] = {}

    @property
    def started(self) -> bool:
        return bool(self.clock[2])

    @property
    def n(self) -> int:
        return len(self.ids)

    def _grow(self, n: int) -> None:
        if n <= len(self.p):
            return
        size = max(n, 2 * len(self.p))
        p = np.zeros((size, 3))
        p[: len(self.p)] = self.p
        rejected = np.zeros(size, dtype=np.int64)
        rejected[: len(self.rejected)] = self.rejected
        provisional = np.zeros(size, dtype=np.bool_)
        provisional[: len(self.provisional)] = self.provisional
        self.p, self.rejected, self.provisional = p, rejected, provisional

    def run(self, block: Block) -> BlockResult:
        n_before = self.n
        before = (np.array(self.ids, dtype=np.int64), self.p[:n_before].copy())
        f_count = len(block.frames)
        det = detection_rows(block, self.started, self.rows, self.ids)
        offsets, n_after, applied = det.offsets, det.n_after, det.applied
        det_rows, det_new, det_y = det.rows, det.new, det.y
        self._grow(self.n)
        k, q, total = len(block.imu_stamps), len(block.query_stamps), int(offsets[-1])
        f_stamps = np.array([f.stamp_ns for f in block.frames], dtype=np.int64)
        snap_off = np.concatenate([[0], np.cumsum(n_after * applied)]).astype(np.int64)
        out = _Outputs(k, q, f_count, total, int(snap_off[-1]))
        from lislam_cli.observer.compiled import block as compiled  # noqa: PLC0415 - at first use

        events = compiled.BlockEvents(
            block.kinds, block.index, block.imu_stamps,
            np.ascontiguousarray(block.gyro, dtype=np.float64).reshape(k, 3),
            np.ascontiguousarray(block.accel, dtype=np.float64).reshape(k, 3),
            block.query_stamps, f_stamps, applied, offsets, det_rows, det_new, det_y,
            n_after, snap_off,
        )  # fmt: skip
        state = compiled.BlockState(
            self.R, self.v, self.x, self.p, self.b, self.rejected, self.provisional, self.elapsed,
            self.R_last, self.inp, self.clock,
        )  # fmt: skip
        arrays = compiled.BlockOutput(
            out.imu_R, out.imu_v, out.imu_x, out.query_R, out.query_v, out.query_x,
            out.query_valid, out.query_frame, out.r, out.keep, out.has_r, out.omega,
            out.h, out.state_stamp, out.bias, out.snap, out.fail,
        )  # fmt: skip
        status = compiled.block_kernel()(
            events, state, self.params, self.d, self.g, self.settings.max_correction_dt, arrays
        )
        if status == 2:
            e = int(out.fail[0])
            kind, j = int(block.kinds[e]), int(block.index[e])
            stamp = block.imu_stamps[j] if kind == IMU else block.frames[j].stamp_ns
            raise NonFiniteEstimateError(int(stamp), kind)
        if status != 0:
            raise ObserverError(_STATUS.get(int(status), f"observer kernel status {status}"))
        return out.result(block, det_rows, applied, offsets, snap_off, n_after, self, before)


_STATUS = {1: "gains violate k_p + n k_x > 0 for the landmarks of a frame (Theorem 1)"}


class _Outputs:
    def __init__(self, k: int, q: int, f: int, total: int, snaps: int) -> None:
        self.imu_R, self.imu_v, self.imu_x = np.empty((k, 3, 3)), np.empty((k, 3)), np.empty((k, 3))
        self.query_R, self.query_v = np.zeros((q, 3, 3)), np.zeros((q, 3))
        self.query_x = np.zeros((q, 3))
        self.query_valid = np.zeros(q, dtype=np.bool_)
        self.query_frame = np.full(q, -1, dtype=np.int64)
        self.r = np.zeros((total, 3))
        self.keep = np.ones(total, dtype=np.bool_)
        self.has_r = np.zeros(f, dtype=np.bool_)
        self.omega = np.zeros((f, 3))
        self.h = np.zeros(f)
        self.state_stamp = np.zeros(f, dtype=np.int64)
        self.bias = np.zeros((f, 6))
        self.snap = np.zeros((snaps, 3))
        self.fail = np.zeros(1, dtype=np.int64)

    def result(
        self,
        block: Block,
        det_rows: NDArray[np.int64],
        applied: NDArray[np.bool_],
        offsets: NDArray[np.int64],
        snap_off: NDArray[np.int64],
        n_after: NDArray[np.int64],
        state: _Compiled,
        before: tuple[IdArray, Array],
    ) -> BlockResult:
        all_ids = np.array(state.ids, dtype=np.int64)
        frames: list[FrameResult] = []
        known = len(before[0])  # rows beyond the map known before a frame are new ids
        empty_ids = np.zeros(0, dtype=np.int64)
        for j, frame in enumerate(block.frames):
            if not applied[j]:
                frames.append(FrameResult(None, empty_ids, np.zeros((0, 3))))
                continue
            a, b = int(offsets[j]), int(offsets[j + 1])
            ids = frame.ids
            keep = self.keep[a:b]
            n = int(n_after[j])
            correction = Correction(
                stamp_ns=int(self.state_stamp[j]),
                ids=ids,
                innovations=self.r[a:b].copy() if self.has_r[j] else np.zeros((0, 3)),
                omega_delta=self.omega[j].copy(),
                h=float(self.h[j]),
                new_ids=ids[det_rows[a:b] >= known],
                rejected_ids=ids[~keep] if self.has_r[j] else empty_ids,
            )
            s0 = int(snap_off[j])
            frames.append(
                FrameResult(
                    correction, all_ids[:n], self.snap[s0 : s0 + n].copy(), self.bias[j].copy()
                )
            )
            known = n
        return BlockResult(
            self.imu_R,
            self.imu_v,
            self.imu_x,
            self.query_R,
            self.query_v,
            self.query_x,
            self.query_valid,
            self.query_frame,
            tuple(frames),
            before,
        )


@dataclass(frozen=True)
class DetectionRows:
    """The detections of a block as rows of the map (what the compiled loops read)."""

    offsets: IdArray  # (f + 1,) frame j's detections are rows[offsets[j]:offsets[j + 1]]
    n_after: IdArray  # (f,) landmarks known after frame j
    applied: NDArray[np.bool_]  # (f,) the frame comes after the first IMU sample
    rows: IdArray  # (total,) map row of every detection
    new: NDArray[np.bool_]  # (total,) first sight of that landmark
    y: Array  # (total, 3) the measurements
    cov: Array  # (total, 3, 3) their covariances where the frame has them (else zero)
    has_cov: NDArray[np.bool_]  # (total,) the frame gave a covariance (else: constant noise)


def detection_rows(
    block: Block, started: bool, rows: dict[int, int], ids: list[int]
) -> DetectionRows:
    """Map every detection of ``block`` to a row; new ids are appended to ``ids`` and
    ``rows`` in the order the reference adds them (a frame before the first IMU sample is
    skipped and adds nothing). Shared by the observer's and the InEKF's block drivers."""
    f_count = len(block.frames)
    offsets = np.zeros(f_count + 1, dtype=np.int64)
    n_after = np.zeros(f_count, dtype=np.int64)
    applied = np.zeros(f_count, dtype=np.bool_)
    rows_l: list[IdArray] = []
    new_l: list[NDArray[np.bool_]] = []
    y_l: list[Array] = []
    cov_l: list[Array] = []
    has_l: list[NDArray[np.bool_]] = []
    for kind, j in zip(block.kinds.tolist(), block.index.tolist(), strict=True):
        if kind == IMU:
            started = True
        elif kind == FRAME:
            frame = block.frames[j]
            m = len(frame.ids)
            if started:
                applied[j] = True
                id_list = frame.ids.tolist()
                require_unique_ids(id_list)
                frame_rows = np.empty(m, dtype=np.int64)
                new = np.zeros(m, dtype=np.bool_)
                for c, i in enumerate(id_list):
                    row = rows.get(i)
                    if row is None:
                        row = rows[i] = len(ids)
                        ids.append(i)
                        new[c] = True
                    frame_rows[c] = row
                rows_l.append(frame_rows)
                new_l.append(new)
                y_l.append(np.asarray(frame.positions, dtype=np.float64).reshape(m, 3))
                given = frame.covariances is not None
                cov = frame.covariances if given else np.zeros((m, 3, 3))
                cov_l.append(np.asarray(cov, dtype=np.float64).reshape(m, 3, 3))
                has_l.append(np.full(m, given, dtype=np.bool_))
                offsets[j + 1] = m
            n_after[j] = len(ids)
    cat = np.concatenate
    return DetectionRows(
        np.cumsum(offsets),
        n_after,
        applied,
        cat(rows_l) if rows_l else np.zeros(0, dtype=np.int64),
        cat(new_l) if new_l else np.zeros(0, dtype=np.bool_),
        cat(y_l) if y_l else np.zeros((0, 3)),
        cat(cov_l) if cov_l else np.zeros((0, 3, 3)),
        cat(has_l) if has_l else np.zeros(0, dtype=np.bool_),
    )
