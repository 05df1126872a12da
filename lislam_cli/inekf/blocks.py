"""The invariant EKF over a block of events: the interface of ``observer.blocks.BlockEstimator``
(same ``Block`` in, same ``BlockResult`` out), so ``lislam run`` writes the same topics.

Semantics as the observer's (``observer/estimator.py``): the filter starts at the first IMU
sample (frames before it are skipped), the IMU input is held from its stamp to the next
sample, a frame stamped ``t`` is applied after propagating to ``t`` (at equal stamps:
IMU, query, frame). Two backends give the same result (tests: 1e-10 relative):

* ``numpy``: :mod:`.filter` one event at a time (the reference);
* ``numba``: one compiled loop over the block (:func:`.compiled.block_loop`).

A frame's ``Correction`` holds the innovations ``R^ y - (p^ - x^)`` of its landmarks
(zero for the new ones, as the observer's), ``h`` the time since the previous frame;
``omega_delta`` is zero and nothing is gated.

The result is an :class:`InekfBlockResult`: at every IMU sample also the odometry's
covariances (``core.covariance.odometry_covariances`` of the robot block of ``P``, the
gyro's white noise over the block's median sample period) and the bias-corrected rate
``gyro - b^_g`` the twist covariance is of.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import jit
from lislam_cli.core.covariance import odometry_covariances
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.errors import ObserverError
from lislam_cli.inekf import compiled
from lislam_cli.inekf import filter as reference
from lislam_cli.observer.blocks import (
    FRAME,
    IMU,
    Block,
    BlockResult,
    FrameResult,
    NonFiniteEstimateError,
    detection_rows,
)
from lislam_cli.observer.initial import InitialEstimate
from lislam_cli.observer.reference import Correction

__all__ = ["InekfBlockEstimator", "InekfBlockResult", "InekfStart", "compile_inekf"]

Array = NDArray[np.float64]
IdArray = NDArray[np.int64]

_EMPTY_IDS = np.zeros(0, dtype=np.int64)
_FILTER = "the invariant EKF"  # named in the error when it diverges


@dataclass(frozen=True, eq=False)
class InekfStart:
    """Everything the filter carries between blocks: the estimate and covariance, the
    IMU input held since the last sample (gyro, accel), the last frame's stamp and the
    time [s] summed over the frames' ``h``."""

    state: reference.InekfState
    held: Array
    last_frame_ns: int
    elapsed: float = 0.0


@dataclass(frozen=True, eq=False)
class InekfBlockResult(BlockResult):
    """A ``BlockResult`` with, at every IMU sample, the rate the odometry's twist holds:
    ``(k, 3)``, the gyro minus the gyro bias estimate (``None``: the raw gyro)."""

    imu_angular_velocity: Array | None = None


class InekfBlockEstimator:
    """The filter's estimate carried from block to block (``backend``: ``numpy``,
    ``numba`` or ``auto``)."""

    def __init__(
        self, settings: reference.InekfSettings, initial: InitialEstimate, backend: str = "auto"
    ) -> None:
        if backend == "auto":
            backend = "numba" if compiled.HAVE_NUMBA else "numpy"
        if backend not in ("numpy", "numba"):
            raise ObserverError(f"unknown inekf backend {backend!r} (auto, numpy or numba)")
        if backend == "numba" and not compiled.HAVE_NUMBA:
            raise ObserverError("the numba backend needs numba (pip install numba)")
        self.backend = backend
        self.settings = settings
        self.initial = initial
        self.imu = 0
        self.frames = 0
        self.frames_before_imu = 0
        self._period: float | None = None  # [s] the median IMU sample period seen last
        self._core: _Reference | _Compiled = (
            _Reference(settings, initial) if backend == "numpy" else _Compiled(settings, initial)
        )

    @classmethod
    def resume(
        cls, settings: reference.InekfSettings, start: InekfStart, backend: str = "auto"
    ) -> InekfBlockEstimator:
        """A filter that carries on from ``start`` (e.g. another estimator's estimate with
        a stated covariance) instead of starting at the first IMU sample."""
        if (start.state.C is not None) != settings.estimates_extrinsic:
            raise ObserverError(
                "the start's camera-IMU rotation does not match inekf.extrinsic_rotation "
                f"({settings.extrinsic_rotation!r})"
            )
        est = cls(settings, InitialEstimate(), backend)
        est._core.resume(start)
        return est

    def checkpoint(self) -> InekfStart:
        """The filter's whole state now (:meth:`resume` carries on from it)."""
        return self._core.checkpoint()

    @property
    def started(self) -> bool:
        return self._core.started

    @property
    def landmarks(self) -> int:
        return len(self._core.ids)

    def biases(self) -> tuple[Array, Array, float]:
        """The bias estimates ``(b_g, b_a)`` and the time [s] since the first
        correction's reference stamp (the sum of the frames' ``h``)."""
        return self._core.biases()

    def state(self) -> reference.InekfState:
        """The current estimate and covariance (after the blocks run so far)."""
        return self._core.state()

    def run(self, block: Block) -> InekfBlockResult:
        """Process one block (after the previous one)."""
        result, P, b_g = self._core.run(block)
        result = self._with_covariances(block, result, P, b_g)
        self.imu += len(block.imu_stamps)
        applied = sum(f.applied for f in result.frames)
        self.frames += applied
        self.frames_before_imu += len(result.frames) - applied
        return result

    def _with_covariances(
        self, block: Block, result: BlockResult, P: Array, b_g: Array
    ) -> InekfBlockResult:
        stamps = block.imu_stamps
        dt = np.diff(stamps) * 1e-9
        dt = dt[dt > 0.0]
        if len(dt):
            self._period = float(np.median(dt))
        k = len(stamps)
        var = 0.0 if self._period is None else self.settings.imu.gyro**2 / self._period
        pose, twist = odometry_covariances(result.imu_R, result.imu_x, P.reshape(k, 15, 15), var)
        rate = np.asarray(block.gyro, dtype=np.float64).reshape(k, 3) - b_g
        return InekfBlockResult(
            **{f: getattr(result, f) for f in _BASE_FIELDS},
            imu_pose_covariance=pose, imu_twist_covariance=twist, imu_angular_velocity=rate,
        )  # fmt: skip


_BASE_FIELDS = (
    "imu_R", "imu_v", "imu_x", "query_R", "query_v", "query_x", "query_valid",
    "query_frame", "frames", "map_before",
)  # fmt: skip


def _correction(stamp: int, ids: IdArray, z: Array, h: float, new_ids: IdArray) -> Correction:
    return Correction(stamp, ids, z, np.zeros(3), h, new_ids, _EMPTY_IDS)


class _Reference:
    """The numpy backend: :mod:`.filter` per event."""

    def __init__(self, settings: reference.InekfSettings, initial: InitialEstimate) -> None:
        self.settings = settings
        self.initial = initial
        self._state: reference.InekfState | None = None
        self._input: tuple[Array, Array] | None = None
        self._last_frame = 0
        self._elapsed = 0.0

    @property
    def started(self) -> bool:
        return self._state is not None

    @property
    def ids(self) -> IdArray:
        return _EMPTY_IDS if self._state is None else self._state.ids

    def biases(self) -> tuple[Array, Array, float]:
        if self._state is None:
            i = self.initial
            return np.array(i.gyro_bias), np.array(i.accel_bias), 0.0
        return self._state.b_g.copy(), self._state.b_a.copy(), self._elapsed

    def state(self) -> reference.InekfState:
        if self._state is None:
            raise ObserverError("the filter has not received an IMU sample yet")
        return self._state

    def resume(self, start: InekfStart) -> None:
        self._state = start.state
        self._input = (start.held[:3].copy(), start.held[3:].copy())
        self._last_frame = start.last_frame_ns
        self._elapsed = start.elapsed

    def checkpoint(self) -> InekfStart:
        held = np.zeros(6) if self._input is None else np.concatenate(self._input)
        return InekfStart(self.state(), held, self._last_frame, self._elapsed)

    def _at(self, stamp: int) -> reference.InekfState:
        s = self.state()
        if self._input is None or stamp == s.stamp_ns:
            return s
        return reference.propagate(s, self._input[0], self._input[1], stamp, self.settings)

    def _start(self, stamp: int) -> None:
        i = self.initial
        self._state = reference.initial_state(
            stamp, self.settings, i.R, np.array(i.velocity), np.array(i.position),
            np.array(i.gyro_bias), np.array(i.accel_bias),
        )  # fmt: skip
        self._last_frame = stamp

    def _frame(self, block: Block, j: int) -> FrameResult:
        frame = block.frames[j]
        if self._state is None:
            return FrameResult(None, _EMPTY_IDS, np.zeros((0, 3)))
        state = self._at(frame.stamp_ns)
        state, c = reference.correct(
            state, frame.ids, frame.positions, self.settings, frame.covariances
        )
        self._state = state
        z = np.zeros((len(frame.ids), 3))
        known = ~np.isin(frame.ids, c.new_ids)
        z[known] = c.innovations
        h = (frame.stamp_ns - self._last_frame) * 1e-9
        self._last_frame = frame.stamp_ns
        self._elapsed += h
        if not _finite(state.R, state.v, state.x, state.p):
            raise NonFiniteEstimateError(frame.stamp_ns, FRAME, _FILTER)
        correction = _correction(frame.stamp_ns, frame.ids, z, h, c.new_ids)
        bias = np.concatenate([state.b_g, state.b_a])
        return FrameResult(correction, state.ids.copy(), state.p.copy(), bias)

    def run(self, block: Block) -> tuple[BlockResult, Array, Array]:
        k, q = len(block.imu_stamps), len(block.query_stamps)
        out = _Outputs(k, q)
        frames: list[FrameResult] = []
        before = (self.ids.copy(), np.zeros((0, 3)) if self._state is None else self._state.p)
        last_frame = -1
        for kind, j in zip(block.kinds.tolist(), block.index.tolist(), strict=True):
            if kind == IMU:
                stamp = int(block.imu_stamps[j])
                if self._state is None:
                    self._start(stamp)
                else:
                    self._state = self._at(stamp)
                self._input = (np.asarray(block.gyro[j]), np.asarray(block.accel[j]))
                s = self.state()
                out.imu_R[j], out.imu_v[j], out.imu_x[j] = s.R, s.v, s.x
                out.imu_P[j], out.imu_bg[j] = s.P[: reference.ROBOT, : reference.ROBOT], s.b_g
                if not _finite(s.R, s.v, s.x):
                    raise NonFiniteEstimateError(stamp, IMU, _FILTER)
            elif kind == FRAME:
                last_frame = j
                frames.append(self._frame(block, j))
            else:
                out.query_frame[j] = last_frame
                if self._state is not None:
                    s = self._at(int(block.query_stamps[j]))
                    out.query_R[j], out.query_v[j], out.query_x[j] = s.R, s.v, s.x
                    out.query_valid[j] = True
        return out.result(tuple(frames), (before[0], before[1].copy())), out.imu_P, out.imu_bg


def _finite(*arrays: Array) -> bool:
    return all(bool(np.isfinite(a).all()) for a in arrays)


class _Outputs:
    def __init__(self, k: int, q: int) -> None:
        self.imu_R, self.imu_v, self.imu_x = np.empty((k, 3, 3)), np.empty((k, 3)), np.empty((k, 3))
        self.query_R, self.query_v = np.zeros((q, 3, 3)), np.zeros((q, 3))
        self.query_x = np.zeros((q, 3))
        self.query_valid = np.zeros(q, dtype=np.bool_)
        self.query_frame = np.full(q, -1, dtype=np.int64)
        self.imu_P = np.zeros((k, reference.ROBOT, reference.ROBOT))
        self.imu_bg = np.zeros((k, 3))

    def result(self, frames: tuple[FrameResult, ...], before: tuple[IdArray, Array]) -> BlockResult:
        return BlockResult(
            self.imu_R, self.imu_v, self.imu_x, self.query_R, self.query_v, self.query_x,
            self.query_valid, self.query_frame, frames, before,
        )  # fmt: skip


class _Compiled:
    """The numba backend: flat arrays :func:`.compiled.block_loop` updates in place."""

    def __init__(self, settings: reference.InekfSettings, initial: InitialEstimate) -> None:
        self.settings = settings
        self.initial = initial
        self.noise = compiled.pack_noise(settings)
        self.g = settings.gravity.vector
        start = reference.initial_state(0, settings)
        self.base = start.base  # the first landmark row: 15, or 18 with the rotation
        self.C = np.eye(3)  # the camera-IMU rotation estimate (used when base is 18)
        self.R = np.array(initial.R, dtype=np.float64)
        self.v = np.array(initial.velocity, dtype=np.float64)
        self.x = np.array(initial.position, dtype=np.float64)
        self.b = np.array([*initial.gyro_bias, *initial.accel_bias], dtype=np.float64)
        self.p = np.zeros((16, 3))
        self.P = np.zeros((self.base + 48, self.base + 48))
        self.P[: self.base, : self.base] = start.P
        self.acc = np.eye(self.base)
        self.inp = np.zeros(6)
        # stamp, last frame stamp, started, have input, landmarks
        self.clock = np.zeros(5, dtype=np.int64)
        self.elapsed = 0.0
        self.ids: list[int] = []
        self.rows: dict[int, int] = {}

    @property
    def started(self) -> bool:
        return bool(self.clock[2])

    def biases(self) -> tuple[Array, Array, float]:
        return self.b[:3].copy(), self.b[3:].copy(), self.elapsed

    def state(self) -> reference.InekfState:
        if not self.started:
            raise ObserverError("the filter has not received an IMU sample yet")
        n = len(self.ids)
        dim = self.base + 3 * n
        return reference.InekfState(
            int(self.clock[0]), self.R.copy(), self.v.copy(), self.x.copy(), self.b[:3].copy(),
            self.b[3:].copy(), np.array(self.ids, dtype=np.int64), self.p[:n].copy(),
            self.P[:dim, :dim].copy(), None if self.base == reference.ROBOT else self.C.copy(),
        )  # fmt: skip

    def resume(self, start: InekfStart) -> None:
        s = start.state
        n = len(s.ids)
        if s.C is not None:
            self.C[:] = s.C
        self.ids = [int(i) for i in s.ids.tolist()]
        self.rows = {i: j for j, i in enumerate(self.ids)}
        self._grow(n)
        self.R[:], self.v[:], self.x[:] = s.R, s.v, s.x
        self.b[:] = np.concatenate([s.b_g, s.b_a])
        self.p[:n] = s.p
        dim = self.base + 3 * n
        self.P[:] = 0.0
        self.P[:dim, :dim] = s.P
        self.acc[:] = np.eye(self.base)
        self.inp[:] = start.held
        self.clock[:] = (s.stamp_ns, start.last_frame_ns, 1, 1, n)
        self.elapsed = start.elapsed

    def checkpoint(self) -> InekfStart:
        return InekfStart(self.state(), self.inp.copy(), int(self.clock[1]), self.elapsed)

    def _grow(self, n: int) -> None:
        if n <= len(self.p):
            return
        size = max(n, 2 * len(self.p))
        p = np.zeros((size, 3))
        p[: len(self.p)] = self.p
        dim = self.base + 3 * size
        P = np.zeros((dim, dim))
        old = self.P.shape[0]
        P[:old, :old] = self.P
        self.p, self.P = p, P

    def run(self, block: Block) -> tuple[BlockResult, Array, Array]:
        n_before = len(self.ids)
        before = (np.array(self.ids, dtype=np.int64), self.p[:n_before].copy())
        f_count = len(block.frames)
        det = detection_rows(block, self.started, self.rows, self.ids)
        offsets, n_after, applied = det.offsets, det.n_after, det.applied
        det_rows, det_new, det_y = det.rows, det.new, det.y
        self._grow(len(self.ids))
        k, q, total = len(block.imu_stamps), len(block.query_stamps), int(offsets[-1])
        f_stamps = np.array([f.stamp_ns for f in block.frames], dtype=np.int64)
        snap_off = np.concatenate([[0], np.cumsum(n_after * applied)]).astype(np.int64)
        out = _Outputs(k, q)
        z = np.zeros((total, 3))
        h = np.zeros(f_count)
        state_stamp = np.zeros(f_count, dtype=np.int64)
        snap = np.zeros((int(snap_off[-1]), 3))
        fail = np.zeros(1, dtype=np.int64)
        frame_b = np.zeros((f_count, 6))
        status = compiled.block_loop(
            block.kinds, block.index, block.imu_stamps,
            np.ascontiguousarray(block.gyro, dtype=np.float64).reshape(k, 3),
            np.ascontiguousarray(block.accel, dtype=np.float64).reshape(k, 3),
            block.query_stamps, f_stamps, applied, offsets, det_rows, det_new, det_y,
            det.cov, det.has_cov, n_after, snap_off,
            self.R, self.v, self.x, self.b, self.p, self.P, self.acc, self.inp, self.clock,
            self.noise, self.g, self.C,
            out.imu_R, out.imu_v, out.imu_x, out.query_R, out.query_v, out.query_x,
            out.query_valid, out.query_frame, z, h, state_stamp, snap, fail, out.imu_P,
            out.imu_bg, frame_b,
        )  # fmt: skip
        if status != 0:
            e = int(fail[0])
            kind, j = int(block.kinds[e]), int(block.index[e])
            stamp = block.imu_stamps[j] if kind == IMU else block.frames[j].stamp_ns
            raise NonFiniteEstimateError(int(stamp), kind, _FILTER)
        all_ids = np.array(self.ids, dtype=np.int64)
        frames: list[FrameResult] = []
        known = n_before
        for j, frame in enumerate(block.frames):
            if not applied[j]:
                frames.append(FrameResult(None, _EMPTY_IDS, np.zeros((0, 3))))
                continue
            a, b = int(offsets[j]), int(offsets[j + 1])
            n = int(n_after[j])
            self.elapsed += float(h[j])
            new_ids = frame.ids[det_rows[a:b] >= known]
            correction = _correction(int(state_stamp[j]), frame.ids, z[a:b].copy(), float(h[j]),
                                     new_ids)  # fmt: skip
            s0 = int(snap_off[j])
            frames.append(
                FrameResult(correction, all_ids[:n], snap[s0 : s0 + n].copy(), frame_b[j].copy())
            )
            known = n
        return out.result(tuple(frames), before), out.imu_P, out.imu_bg


def compile_inekf(settings: reference.InekfSettings, backend: str = "auto") -> None:
    """Compile the block loop now (numba caches it on disk: slow only the first time on
    a machine); nothing to do for the numpy backend."""
    if backend == "numpy" or not compiled.HAVE_NUMBA:
        return
    frame = LandmarkFrame(5_000_000, np.array([1, 2], dtype=np.int64), np.eye(3)[:2])
    again = LandmarkFrame(8_000_000, np.array([1, 2], dtype=np.int64), np.eye(3)[:2])
    block = Block.merge(
        np.array([0, 5_000_000, 10_000_000], dtype=np.int64), np.zeros((3, 3)),
        np.tile(-settings.gravity.vector, (3, 1)), np.array([7_000_000], dtype=np.int64),
        (frame, again),
    )  # fmt: skip
    with jit.compile_lock("inekf"):
        InekfBlockEstimator(settings, InitialEstimate(), "numba").run(block)
