"""The star-covariance filter (:mod:`.star`) over a block of events: the interface of
``observer.blocks.BlockEstimator`` (``Block`` in, ``BlockResult`` out) with the semantics
of :mod:`.blocks` (the dense filter's): the input held from its stamp to the next sample,
a frame applied after propagating to its stamp. Backends: ``numpy`` (:mod:`.star` per
event, the reference) and ``numba`` (:mod:`.starcompiled`'s kernels per event, the same
to rounding).

It only ever carries on from another estimate (:meth:`StarBlockEstimator.resume`): the
observer's gains from information start from the constant-gain observer's estimate
(``run.handover``), whose position and yaw are the gauge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import jit, so3
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.errors import ObserverError
from lislam_cli.inekf import compiled, star, starcompiled
from lislam_cli.inekf.blocks import InekfStart
from lislam_cli.inekf.filter import initial_state
from lislam_cli.observer.blocks import (
    FRAME,
    IMU,
    Block,
    BlockResult,
    FrameResult,
    NonFiniteEstimateError,
)
from lislam_cli.observer.reference import Correction, require_unique_ids

__all__ = ["StarBlockEstimator", "StarStart", "compile_star"]

Array = NDArray[np.float64]
IdArray = NDArray[np.int64]

_EMPTY_IDS = np.zeros(0, dtype=np.int64)
_FILTER = "the star-covariance filter"  # named in the error when it diverges


@dataclass(frozen=True, eq=False)
class StarStart:
    """What the filter carries between blocks (as :class:`.blocks.InekfStart`)."""

    state: star.StarState
    held: Array
    last_frame_ns: int
    elapsed: float = 0.0


class StarBlockEstimator:
    """The star filter's estimate carried from block to block."""

    def __init__(self, settings: star.StarSettings, start: StarStart, backend: str) -> None:
        self.settings = settings
        self.backend = backend
        self._state = start.state
        self._input = (start.held[:3].copy(), start.held[3:].copy())
        self._last_frame = start.last_frame_ns
        self._elapsed = start.elapsed
        self._arrays = _Arrays(start.state) if backend == "numba" else None
        self._noise = compiled.pack_noise(settings.noise)

    @classmethod
    def resume(
        cls, settings: star.StarSettings, start: InekfStart | StarStart, backend: str = "auto"
    ) -> StarBlockEstimator:
        """Carry on from ``start`` (a dense start: its landmark-landmark blocks dropped,
        exact when they are zero, as the hand-over's diagonal covariance)."""
        if backend == "auto":
            backend = "numba" if starcompiled.HAVE_NUMBA else "numpy"
        if backend not in ("numpy", "numba"):
            raise ObserverError(f"unknown backend {backend!r} (auto, numpy or numba)")
        if backend == "numba" and not starcompiled.HAVE_NUMBA:
            raise ObserverError("the numba backend needs numba (pip install numba)")
        if isinstance(start, InekfStart):
            start = StarStart(
                star.from_dense(start.state), start.held, start.last_frame_ns, start.elapsed
            )
        return cls(settings, start, backend)

    def checkpoint(self) -> StarStart:
        held = np.concatenate(self._input)
        return StarStart(self.state(), held, self._last_frame, self._elapsed)

    @property
    def started(self) -> bool:
        return True

    @property
    def landmarks(self) -> int:
        return len(self._state.ids) if self._arrays is None else self._arrays.n

    def biases(self) -> tuple[Array, Array, float]:
        s = self.state()
        return s.b_g.copy(), s.b_a.copy(), self._elapsed

    def state(self) -> star.StarState:
        if self._arrays is not None:
            self._state = self._arrays.state(self._state.stamp_ns)
        return self._state

    def healthy(self) -> bool:
        """Finite, and the robot block positive definite (Cholesky)."""
        s = self.state()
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
            raise NonFiniteEstimateError(frame.stamp_ns, FRAME, _FILTER)
        correction = Correction(frame.stamp_ns, frame.ids, z, np.zeros(3), h, c.new_ids,
                                _EMPTY_IDS)  # fmt: skip
        return FrameResult(correction, state.ids.copy(), state.p.copy())

    def run(self, block: Block) -> BlockResult:
        """Process one block (after the previous one)."""
        if self._arrays is not None:
            return self._run_compiled(block, self._arrays)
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
                    raise NonFiniteEstimateError(stamp, IMU, _FILTER)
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

    def _run_compiled(self, block: Block, a: _Arrays) -> BlockResult:
        k, q = len(block.imu_stamps), len(block.query_stamps)
        imu_R, imu_v, imu_x = np.empty((k, 3, 3)), np.empty((k, 3)), np.empty((k, 3))
        query_R, query_v, query_x = np.zeros((q, 3, 3)), np.zeros((q, 3)), np.zeros((q, 3))
        query_valid = np.zeros(q, dtype=np.bool_)
        query_frame = np.full(q, -1, dtype=np.int64)
        frames: list[FrameResult] = []
        before = (a.ids_array(), a.p[: a.n].copy())
        g = self.settings.noise.gravity.vector
        sigma = self.settings.noise.landmark
        gate = self.settings.gate
        bound = np.inf if gate == 1.0 else star.chi2_3(gate)
        last_frame = -1
        for kind, j in zip(block.kinds.tolist(), block.index.tolist(), strict=True):
            if kind == IMU:
                stamp = int(block.imu_stamps[j])
                a.propagate(self._input, stamp, g, self._noise)
                self._input = (np.asarray(block.gyro[j], dtype=np.float64),
                               np.asarray(block.accel[j], dtype=np.float64))  # fmt: skip
                imu_R[j], imu_v[j], imu_x[j] = a.R, a.v, a.x
                if not all(bool(np.isfinite(m).all()) for m in (a.R, a.v, a.x)):
                    raise NonFiniteEstimateError(stamp, IMU, _FILTER)
            elif kind == FRAME:
                last_frame = j
                frame = block.frames[j]
                a.propagate(self._input, frame.stamp_ns, g, self._noise)
                z, new_ids = a.correct(frame.ids, frame.positions, sigma, bound)
                h = (frame.stamp_ns - self._last_frame) * 1e-9
                self._last_frame = frame.stamp_ns
                self._elapsed += h
                if not all(bool(np.isfinite(m).all()) for m in (a.R, a.v, a.x, a.p[: a.n])):
                    raise NonFiniteEstimateError(frame.stamp_ns, FRAME, _FILTER)
                c = Correction(frame.stamp_ns, frame.ids, z, np.zeros(3), h, new_ids, _EMPTY_IDS)
                frames.append(FrameResult(c, a.ids_array(), a.p[: a.n].copy()))
            else:
                query_frame[j] = last_frame
                R, v, x = a.peek(self._input, int(block.query_stamps[j]), g, self._noise)
                query_R[j], query_v[j], query_x[j] = R, v, x
                query_valid[j] = True
        self._state = a.state(a.stamp)
        return BlockResult(
            imu_R, imu_v, imu_x, query_R, query_v, query_x, query_valid, query_frame,
            tuple(frames), before,
        )  # fmt: skip


class _Arrays:
    """The numba backend's state: flat arrays :mod:`.starcompiled` updates in place."""

    def __init__(self, s: star.StarState) -> None:
        self.stamp = s.stamp_ns
        self.R, self.v, self.x = s.R.copy(), s.v.copy(), s.x.copy()
        self.b = np.concatenate([s.b_g, s.b_a])
        self.n = len(s.ids)
        cap = max(16, self.n)
        self.p = np.zeros((cap, 3))
        self.p[: self.n] = s.p
        # the covariance in the tree's coordinates (starcompiled): G, W relative to Pref, M
        self.G, self.W = np.zeros((cap, 3, 15)), np.zeros((cap, 3, 3))
        self.P, self.M, self.Pref = s.P.copy(), s.M.copy(), np.zeros((15, 15))
        starcompiled.from_blocks(self.P, np.ascontiguousarray(s.C), np.ascontiguousarray(s.D),
                                 self.M, self.n, self.Pref, self.G, self.W)  # fmt: skip
        self.ids = [int(i) for i in s.ids.tolist()]
        self.rows = {i: j for j, i in enumerate(self.ids)}

    def ids_array(self) -> IdArray:
        return np.array(self.ids, dtype=np.int64)

    def state(self, stamp: int) -> star.StarState:
        n = self.n
        C, D = np.zeros((n, 15, 3)), np.zeros((n, 3, 3))
        starcompiled.to_blocks(self.Pref, self.G, self.W, n, C, D)
        return star.StarState(
            stamp, self.R.copy(), self.v.copy(), self.x.copy(), self.b[:3].copy(),
            self.b[3:].copy(), self.ids_array(), self.p[:n].copy(), self.P.copy(),
            C, D, self.M.copy(),
        )  # fmt: skip

    def propagate(self, held: tuple[Array, Array], stamp: int, g: Array, noise: Array) -> None:
        h = (stamp - self.stamp) * 1e-9
        if h < 0.0:
            raise ObserverError(f"cannot propagate backwards from {self.stamp} ns to {stamp} ns")
        starcompiled.propagate_step(self.R, self.v, self.x, self.b, held[0], held[1], h, g,
                                    noise, self.P, self.M)  # fmt: skip
        self.stamp = stamp

    def peek(
        self, held: tuple[Array, Array], stamp: int, g: Array, noise: Array
    ) -> tuple[Array, Array, Array]:
        R, v, x, P, M = self.R.copy(), self.v.copy(), self.x.copy(), self.P.copy(), self.M.copy()
        h = (stamp - self.stamp) * 1e-9
        starcompiled.propagate_step(R, v, x, self.b, held[0], held[1], h, g, noise, P, M)
        return R, v, x

    def correct(
        self, ids: IdArray, positions: Array, sigma: float, bound: float
    ) -> tuple[Array, IdArray]:
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        m = len(ids)
        require_unique_ids(ids.tolist())
        y = np.ascontiguousarray(positions, dtype=np.float64).reshape(m, 3)
        known = np.array([int(i) in self.rows for i in ids.tolist()], dtype=np.bool_)
        rows = np.array([self.rows[int(i)] for i in ids[known].tolist()], dtype=np.int64)
        z = np.zeros((m, 3))
        zk = np.zeros((len(rows), 3))
        starcompiled.correct_known(self.R, self.v, self.x, self.b, self.p, self.P, self.Pref,
                                   self.M, self.G, self.W, self.n, rows,
                                   np.ascontiguousarray(y[known]), sigma**2, bound, zk)  # fmt: skip
        z[known] = zk
        fresh = ids[~known]
        if len(fresh):
            self._augment(fresh, y[~known], sigma)
        return z, fresh

    def _augment(self, ids: IdArray, ys: Array, sigma: float) -> None:
        """:meth:`.star._Work.augment` after a frame (``M = I``, ``P_ref = P``): the cross
        block ``P F^T`` and own block ``F P F^T + s^2 I`` are ``G = F``, ``W = s^2 I``."""
        k, n = len(ids), self.n
        if n + k > len(self.p):
            cap = max(n + k, 2 * len(self.p))
            for name in ("p", "G", "W"):
                old = getattr(self, name)
                new = np.zeros((cap, *old.shape[1:]))
                new[:n] = old[:n]
                setattr(self, name, new)
        p_new = self.x + ys @ self.R.T
        for j in range(k):
            self.G[n + j] = 0.0
            self.G[n + j, :, 0:3], self.G[n + j, :, 6:9] = -so3.hat(p_new[j]), np.eye(3)
            self.W[n + j] = sigma**2 * np.eye(3)
            self.p[n + j] = p_new[j]
            self.rows[int(ids[j])] = n + j
            self.ids.append(int(ids[j]))
        self.n = n + k


def compile_star(settings: star.StarSettings, backend: str = "auto") -> None:
    """Compile the kernels now (numba caches them on disk); nothing for ``numpy``."""
    if backend == "numpy" or not starcompiled.HAVE_NUMBA:
        return
    start = InekfStart(initial_state(0, settings.noise), np.zeros(6), 0)
    est = StarBlockEstimator.resume(settings, start, "numba")
    frame = LandmarkFrame(5_000_000, np.array([1, 2], dtype=np.int64), np.eye(3)[:2])
    again = LandmarkFrame(8_000_000, np.array([1, 2], dtype=np.int64), np.eye(3)[:2])
    block = Block.merge(
        np.array([1_000_000, 5_000_000, 10_000_000], dtype=np.int64), np.zeros((3, 3)),
        np.tile(-settings.noise.gravity.vector, (3, 1)), np.array([7_000_000], dtype=np.int64),
        (frame, again),
    )  # fmt: skip
    with jit.compile_lock("star"):
        est.run(block)
