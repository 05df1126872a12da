"""The star-covariance filter (:mod:`.star`) over a block of events: the interface of
``observer.blocks.BlockEstimator`` (``Block`` in, ``BlockResult`` out) with the semantics
of :mod:`.blocks` (the dense filter's): the input held from its stamp to the next sample,
a frame applied after propagating to its stamp. numpy only (the reference).

It only ever carries on from another estimate (:meth:`StarBlockEstimator.resume`): the
observer's gains from information start from the constant-gain observer's estimate
(``run.handover``), whose position and yaw are the gauge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lislam_cli.errors import ObserverError
from lislam_cli.inekf import star
from lislam_cli.inekf.blocks import InekfStart
from lislam_cli.observer.blocks import (
    FRAME,
    IMU,
    Block,
    BlockResult,
    FrameResult,
    NonFiniteEstimateError,
)
from lislam_cli.observer.reference import Correction

__all__ = ["StarBlockEstimator", "StarStart"]

Array = NDArray[np.float64]
IdArray = NDArray[np.int64]

_EMPTY_IDS = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class StarStart:
    """What the filter carries between blocks (as :class:`.blocks.InekfStart`)."""

    state: star.StarState
    held: Array
    last_frame_ns: int
    elapsed: float = 0.0


class StarBlockEstimator:
    """The star filter's estimate carried from block to block."""

    def __init__(self, settings: star.StarSettings, start: StarStart) -> None:
        self.settings = settings
        self.backend = "numpy"
        self._state = start.state
        self._input = (start.held[:3].copy(), start.held[3:].copy())
        self._last_frame = start.last_frame_ns
        self._elapsed = start.elapsed

    @classmethod
    def resume(
        cls, settings: star.StarSettings, start: InekfStart | StarStart, backend: str = "auto"
    ) -> StarBlockEstimator:
        """Carry on from ``start`` (a dense start: its landmark-landmark blocks dropped,
        exact when they are zero, as the hand-over's diagonal covariance)."""
        if backend not in ("auto", "numpy", "numba"):
            raise ObserverError(f"unknown backend {backend!r} (auto, numpy or numba)")
        if isinstance(start, InekfStart):
            start = StarStart(
                star.from_dense(start.state), start.held, start.last_frame_ns, start.elapsed
            )
        return cls(settings, start)

    def checkpoint(self) -> StarStart:
        held = np.concatenate(self._input)
        return StarStart(self._state, held, self._last_frame, self._elapsed)

    @property
    def started(self) -> bool:
        return True

    @property
    def landmarks(self) -> int:
        return len(self._state.ids)

    def biases(self) -> tuple[Array, Array, float]:
        return self._state.b_g.copy(), self._state.b_a.copy(), self._elapsed

    def state(self) -> star.StarState:
        return self._state

    def healthy(self) -> bool:
        """Finite, and the robot block positive definite (Cholesky)."""
        s = self._state
        if not all(bool(np.isfinite(a).all()) for a in (s.R, s.v, s.x, s.p, s.b_g, s.b_a)):
            return False
        try:
            np.linalg.cholesky(s.P)
        except np.linalg.LinAlgError:
            return False
        return bool(np.isfinite(s.C).all() and np.isfinite(s.D).all())

    def _at(self, stamp: int) -> star.StarState:
        s = self._state
        if stamp == s.stamp_ns:
            return s
        return star.propagate(s, self._input[0], self._input[1], stamp, self.settings)

    def _frame(self, block: Block, j: int) -> FrameResult:
        frame = block.frames[j]
        state = self._at(frame.stamp_ns)
        state, c = star.correct(state, frame.ids, frame.positions, self.settings)
        self._state = state
        z = np.zeros((len(frame.ids), 3))
        z[~np.isin(frame.ids, c.new_ids)] = c.innovations
        h = (frame.stamp_ns - self._last_frame) * 1e-9
        self._last_frame = frame.stamp_ns
        self._elapsed += h
        if not all(bool(np.isfinite(a).all()) for a in (state.R, state.v, state.x, state.p)):
            raise NonFiniteEstimateError(frame.stamp_ns, FRAME)
        correction = Correction(frame.stamp_ns, frame.ids, z, np.zeros(3), h, c.new_ids,
                                _EMPTY_IDS)  # fmt: skip
        return FrameResult(correction, state.ids.copy(), state.p.copy())

    def run(self, block: Block) -> BlockResult:
        """Process one block (after the previous one)."""
        k, q = len(block.imu_stamps), len(block.query_stamps)
        imu_R, imu_v, imu_x = np.empty((k, 3, 3)), np.empty((k, 3)), np.empty((k, 3))
        query_R, query_v, query_x = np.zeros((q, 3, 3)), np.zeros((q, 3)), np.zeros((q, 3))
        query_valid = np.zeros(q, dtype=np.bool_)
        query_frame = np.full(q, -1, dtype=np.int64)
        frames: list[FrameResult] = []
        before = (self._state.ids.copy(), self._state.p.copy())
        last_frame = -1
        for kind, j in zip(block.kinds.tolist(), block.index.tolist(), strict=True):
            if kind == IMU:
                stamp = int(block.imu_stamps[j])
                self._state = self._at(stamp)
                self._input = (np.asarray(block.gyro[j]), np.asarray(block.accel[j]))
                s = self._state
                imu_R[j], imu_v[j], imu_x[j] = s.R, s.v, s.x
                if not all(bool(np.isfinite(a).all()) for a in (s.R, s.v, s.x)):
                    raise NonFiniteEstimateError(stamp, IMU)
            elif kind == FRAME:
                last_frame = j
                frames.append(self._frame(block, j))
            else:
                query_frame[j] = last_frame
                s = self._at(int(block.query_stamps[j]))
                query_R[j], query_v[j], query_x[j] = s.R, s.v, s.x
                query_valid[j] = True
        return BlockResult(
            imu_R, imu_v, imu_x, query_R, query_v, query_x, query_valid, query_frame,
            tuple(frames), before,
        )  # fmt: skip
