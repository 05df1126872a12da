"""The one reference-vs-compiled harness: random states, frames and blocks; both backends
run on them; results compared (1e-12 unless told).

Frame level (``observer.reference.correct`` against ``observer.compiled.correct``):
:func:`random_state`, :func:`measure`, :func:`correct_both`, :func:`assert_same_frame`.
Block level (any estimator with ``run(block) -> BlockResult`` and a ``backend`` argument,
e.g. ``observer.blocks.BlockEstimator`` or an alternative estimator's): :func:`blocks_of`,
:func:`figure8_blocks`, :func:`run_both`, :func:`assert_same_blocks`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from typing import Protocol, TypeVar

import numpy as np
import pytest
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.core.events import Event, GroundTruthPose, ImuSample, LandmarkFrame
from lislam_cli.errors import ObserverError
from lislam_cli.observer import reference
from lislam_cli.observer.blocks import Block, BlockResult
from lislam_cli.observer.compiled import correct as compiled
from lislam_cli.observer.reference import Correction, ObserverSettings, ObserverState
from lislam_cli.sim.scenarios import Figure8Scenario, simulate

__all__ = [
    "STATE_FLOATS",
    "TOL",
    "assert_close",
    "assert_same_blocks",
    "assert_same_frame",
    "blocks_of",
    "correct_both",
    "figure8_blocks",
    "flags",
    "measure",
    "random_state",
    "run_both",
]

Array = NDArray[np.float64]
FrameOutcome = tuple[ObserverState, Correction]

TOL = 1e-12


def assert_close(
    have: Array, want: Array, what: str, tol: float = TOL, scaled: bool = True
) -> None:
    """``have == want`` to ``tol``: relative to ``want``'s largest entry (at least 1) when
    ``scaled``, else absolute."""
    assert have.shape == want.shape, what
    scale = max(1.0, float(np.max(np.abs(want)))) if want.size and scaled else 1.0
    np.testing.assert_allclose(
        have, want, rtol=tol if scaled else 0.0, atol=tol * scale, err_msg=what
    )


def flags(state: ObserverState) -> NDArray[np.bool_]:
    """The warm-up flags (an old state without them: none provisional)."""
    if len(state.provisional) == len(state.ids):
        return state.provisional
    return np.zeros(len(state.ids), np.bool_)


#: The float arrays of ``ObserverState`` compared to ``tol``.
STATE_FLOATS = ("R", "v", "x", "p", "b_g", "b_a", "R_last")


def assert_same_frame(have: FrameOutcome, want: FrameOutcome, k: int, tol: float = TOL) -> None:
    """Two results of one frame (state and ``Correction``) agree: ids, counts and flags
    exactly, arrays to ``tol`` (scaled)."""
    (fs, fc), (rs, rc) = have, want
    assert fs.stamp_ns == rs.stamp_ns
    np.testing.assert_array_equal(fs.ids, rs.ids)
    np.testing.assert_array_equal(fs.rejected, rs.rejected)
    np.testing.assert_array_equal(flags(fs), flags(rs))
    assert fs.elapsed == pytest.approx(rs.elapsed, rel=1e-14, abs=1e-15)
    for name in STATE_FLOATS:
        assert_close(getattr(fs, name), getattr(rs, name), f"frame {k}: state.{name}", tol)
    assert fc.stamp_ns == rc.stamp_ns
    assert fc.h == rc.h, f"frame {k}: h"
    for name in ("ids", "new_ids", "rejected_ids"):
        np.testing.assert_array_equal(getattr(fc, name), getattr(rc, name), err_msg=name)
    assert_close(fc.innovations, rc.innovations, f"frame {k}: innovations", tol)
    assert_close(fc.omega_delta, rc.omega_delta, f"frame {k}: omega_delta", tol)


def random_state(n: int, seed: int = 0) -> ObserverState:
    """A random attitude, velocity and position, ``n`` landmarks (ids 100, 101, ...)."""
    rng = np.random.default_rng(seed)
    s = reference.initial_state(
        0, so3.exp(rng.normal(size=3)), rng.normal(size=3), rng.normal(size=3)
    )
    ids = np.arange(n, dtype=np.int64) + 100
    return replace(s, ids=ids, p=rng.normal(size=(n, 3)) * 3, rejected=np.zeros(n, np.int64))


def measure(state: ObserverState, rows: NDArray[np.int64]) -> Array:
    """The body-frame positions the estimate predicts for landmark rows ``rows``."""
    y: Array = (state.p[rows] - state.x) @ state.R
    return y


def correct_both(
    have: ObserverState,
    want: ObserverState,
    ids: NDArray[np.int64],
    y: Array,
    h: float,
    settings: ObserverSettings,
    params: Array | None = None,
) -> tuple[FrameOutcome, FrameOutcome] | None:
    """The frame through the compiled core from ``have`` and the reference from ``want``;
    ``None`` when the reference raises an ``ObserverError``, after checking the compiled
    core raises the same."""
    try:
        ref = reference.correct(want, ids, y, h, settings)
    except ObserverError as err:
        message = str(err)
    else:
        return compiled.correct_state(have, ids, y, h, settings, params), ref
    with pytest.raises(ObserverError) as got:
        compiled.correct_state(have, ids, y, h, settings, params)
    assert str(got.value) == message
    return None


def blocks_of(events: Iterable[Event | int], size: int) -> list[Block]:
    """IMU samples, frames and (as queries) ground-truth stamps or ints, ``size`` items
    per block."""
    items: list[ImuSample | LandmarkFrame | int] = []
    for e in events:
        if isinstance(e, ImuSample | LandmarkFrame | int):
            items.append(e)
        elif isinstance(e, GroundTruthPose):
            items.append(e.stamp_ns)
    blocks = []
    for lo in range(0, len(items), size):
        part = items[lo : lo + size]
        imu = [e for e in part if isinstance(e, ImuSample)]
        blocks.append(
            Block.merge(
                np.array([e.stamp_ns for e in imu], dtype=np.int64),
                np.array([e.gyro for e in imu]).reshape(-1, 3),
                np.array([e.accel for e in imu]).reshape(-1, 3),
                np.array([e for e in part if isinstance(e, int)], dtype=np.int64),
                tuple(e for e in part if isinstance(e, LandmarkFrame)),
            )
        )
    return blocks


def figure8_blocks(duration: float, size: int, outlier: bool = True, seed: int = 3) -> list[Block]:
    """figure8 events (noise, biases, jitter; a frame before the first IMU sample, an
    outlier landmark that the gate rejects, then re-initialises) cut into blocks."""
    sc = Figure8Scenario(duration=duration, seed=seed, frame_jitter=0.01)
    events = list(simulate(sc).events())
    first_imu = next(e for e in events if isinstance(e, ImuSample)).stamp_ns
    items: list[Event | int] = [LandmarkFrame(first_imu - 10**6, np.array([1, 2]), np.ones((2, 3)))]
    k = 0
    for e in events:
        if isinstance(e, LandmarkFrame):
            k += 1
            p = e.positions.copy()
            if outlier and 40 <= k < 46 and len(p):
                p[0] += 5.0  # rejected 3 times, then re-initialised
            items.append(LandmarkFrame(e.stamp_ns, e.ids, p, e.frame_id))
        elif isinstance(e, ImuSample | GroundTruthPose):
            items.append(e)  # a ground-truth pose: a query between the IMU sample and the frame
    return blocks_of(items, size)


def assert_same_blocks(
    have: BlockResult, want: BlockResult, tol: float = TOL, scaled: bool = False
) -> None:
    """Two results of one block agree: flags, ids and counts exactly, arrays to ``tol``
    (absolute unless ``scaled``), ``h`` to 1e-15."""
    for name in ("imu_R", "imu_v", "imu_x", "query_R", "query_v", "query_x"):
        assert_close(getattr(have, name), getattr(want, name), name, tol, scaled)
    assert have.query_valid.tolist() == want.query_valid.tolist()
    assert have.query_frame.tolist() == want.query_frame.tolist()
    assert have.map_before[0].tolist() == want.map_before[0].tolist()
    assert_close(have.map_before[1], want.map_before[1], "map before", tol, scaled)
    assert len(have.frames) == len(want.frames)
    for j, (fa, fb) in enumerate(zip(have.frames, want.frames, strict=True)):
        assert fa.applied == fb.applied, f"frame {j}"
        assert fa.ids.tolist() == fb.ids.tolist(), f"frame {j}"
        assert_close(fa.p, fb.p, f"frame {j}: map", tol, scaled)
        if fa.correction is None or fb.correction is None:
            assert fa.correction is fb.correction
            continue
        ca, cb = fa.correction, fb.correction
        assert ca.stamp_ns == cb.stamp_ns
        assert ca.ids.tolist() == cb.ids.tolist()
        assert ca.new_ids.tolist() == cb.new_ids.tolist()
        assert ca.rejected_ids.tolist() == cb.rejected_ids.tolist()
        assert ca.h == pytest.approx(cb.h, abs=1e-15)
        assert_close(ca.innovations, cb.innovations, f"frame {j}: innovations", tol, scaled)
        assert_close(ca.omega_delta, cb.omega_delta, f"frame {j}: omega_delta", tol, scaled)


class Runs(Protocol):
    """An estimator run block by block (``observer.blocks.BlockEstimator``'s interface)."""

    def run(self, block: Block) -> BlockResult: ...


E = TypeVar("E", bound=Runs)


def run_both(
    make: Callable[[str], E],
    blocks: Sequence[Block],
    tol: float = TOL,
    scaled: bool = False,
) -> tuple[E, E, list[BlockResult]]:
    """``make("numpy")`` and ``make("numba")`` over the same blocks, compared block by
    block (:func:`assert_same_blocks`); the two estimators and the reference's results."""
    ref, fast = make("numpy"), make("numba")
    results = []
    for block in blocks:
        want = ref.run(block)
        assert_same_blocks(fast.run(block), want, tol, scaled)
        results.append(want)
    return ref, fast, results
