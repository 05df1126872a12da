"""The compiled loop of :mod:`observer.blocks`: a whole block of events in one numba call.

Per event, in the block's order: an IMU sample propagates the estimate to its stamp
(``observer.reference.propagate``: the exact flow of the held input) and becomes the held input; a
query propagates a copy; a frame propagates, then ``correct.correct_frame_kernel`` applies it
for ``h = min(t - t_last, max_correction_dt)``. The state arrays are updated in place.
Return: 0, or 1 (inadmissible gains), or 2 (the estimate stopped being finite at event
``fail[0]``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import events as core_events
from lislam_cli.core.events import EventKind
from lislam_cli.core.jit import HAVE_NUMBA, jit, refresh
from lislam_cli.observer import reference
from lislam_cli.observer.compiled import correct
from lislam_cli.observer.compiled.correct import FrameInput, FrameOutput, FrameState, correct_frame
from lislam_cli.observer.compiled.kit import flow

__all__ = ["BlockEvents", "BlockOutput", "BlockState", "block_kernel"]

_IMU, _QUERY = int(EventKind.IMU), int(EventKind.TRUTH)  # constants of the compiled loop

Array = NDArray[np.float64]
Ints = NDArray[np.int64]
Bools = NDArray[np.bool_]


class BlockEvents(NamedTuple):
    """The events of a block (``observer.blocks.Block``) and the rows of their detections.

    Event ``e`` is ``kinds[e]`` (``core.events.EventKind``) at ``entry[e]`` into the IMU
    samples, the query stamps or the frames. Frame ``j`` is applied when ``applied[j]``;
    its detections are ``offsets[j]:offsets[j + 1]`` of ``det_*``; the map has
    ``n_after[j]`` rows after it, snapshot from row ``snap_off[j]`` of the output.
    """

    kinds: NDArray[np.int8]
    entry: Ints
    imu_stamps: Ints
    gyro: Array  # (k, 3)
    accel: Array  # (k, 3)
    query_stamps: Ints
    frame_stamps: Ints
    applied: Bools
    offsets: Ints
    det_rows: Ints
    det_new: Bools
    det_y: Array
    n_after: Ints
    snap_off: Ints


class BlockState(NamedTuple):
    """The estimate carried from block to block, updated in place (``p``, ``rejected``,
    ``provisional`` have room for the block's new landmarks)."""

    R: Array
    v: Array
    x: Array
    p: Array
    b: Array  # (6,) gyro bias, accelerometer bias
    rejected: Ints
    provisional: Bools
    elapsed: Array
    R_last: Array
    inp: Array  # (6,) the held input: gyro, accel
    clock: Ints  # (4,) stamp, last correction stamp, started, have input


class BlockOutput(NamedTuple):
    """What the loop writes: the estimate at the IMU and query stamps, per detection and
    per frame, the map snapshots and the failing event."""

    imu_R: Array
    imu_v: Array
    imu_x: Array
    query_R: Array
    query_v: Array
    query_x: Array
    query_valid: Bools
    query_frame: Ints
    r: Array
    keep: Bools
    has_r: Bools
    omega: Array
    h: Array
    state_stamp: Ints
    bias: Array  # (f, 6) gyro then accelerometer bias after each applied frame
    snap: Array
    fail: Ints


@jit
def advance(
    R: Array, v: Array, x: Array, b: Array, inp: Array, clock: Ints, t: int, g: Array
) -> None:
    """Commit the flow to stamp ``t`` (``Estimator.state_at``)."""
    if clock[3] == 0 or t == clock[0]:
        return
    h = (t - clock[0]) * 1e-9
    w = inp[0:3] - b[0:3]
    a = inp[3:6] - b[3:6]
    Ro, vo, xo = np.empty((3, 3)), np.empty(3), np.empty(3)
    flow(R, v, x, w, a, h, g, Ro, vo, xo)
    R[:, :] = Ro
    v[:] = vo
    x[:] = xo
    clock[0] = t


@jit
def finite(R: Array, v: Array, x: Array) -> bool:
    total = 0.0
    for r in range(3):
        total += v[r] + x[r] + R[r, 0] + R[r, 1] + R[r, 2]
    return bool(np.isfinite(total))


@jit
def kernel(
    events: BlockEvents,
    state: BlockState,
    params: Array,
    d: Array,
    g: Array,
    max_dt: float,
    out: BlockOutput,
) -> int:
    """The block's events through the observer; the return code of the module docstring."""
    R, v, x, p, b = state.R, state.v, state.x, state.p, state.b
    inp, clock = state.inp, state.clock
    last_frame = -1
    for e in range(events.kinds.shape[0]):
        kind = events.kinds[e]
        j = events.entry[e]
        if kind == _IMU:
            t = events.imu_stamps[j]
            if clock[2] == 0:
                clock[0] = t
                clock[1] = t
                clock[2] = 1
            else:
                advance(R, v, x, b, inp, clock, t, g)
            inp[0:3] = events.gyro[j]
            inp[3:6] = events.accel[j]
            clock[3] = 1
            out.imu_R[j] = R
            out.imu_v[j] = v
            out.imu_x[j] = x
            if not finite(R, v, x):
                out.fail[0] = e
                return 2
        elif kind == _QUERY:
            out.query_frame[j] = last_frame
            if clock[2] == 1:
                t = events.query_stamps[j]
                if clock[3] == 0 or t == clock[0]:
                    out.query_R[j] = R
                    out.query_v[j] = v
                    out.query_x[j] = x
                else:
                    h = (t - clock[0]) * 1e-9
                    flow(R, v, x, inp[0:3] - b[0:3], inp[3:6] - b[3:6], h, g,
                         out.query_R[j], out.query_v[j], out.query_x[j])  # fmt: skip
                out.query_valid[j] = True
        else:
            last_frame = j
            if not events.applied[j]:
                continue
            t = events.frame_stamps[j]
            advance(R, v, x, b, inp, clock, t, g)
            h = min((t - clock[1]) * 1e-9, max_dt)
            lo, hi = events.offsets[j], events.offsets[j + 1]
            n = events.n_after[j]
            status, h_used = correct_frame(
                FrameState(
                    R, v, x, p[:n], b[0:3], b[3:6], state.rejected[:n], state.provisional[:n],
                    state.elapsed, state.R_last,
                ),
                FrameInput(events.det_rows[lo:hi], events.det_y[lo:hi], events.det_new[lo:hi], h),
                params,
                d,
                FrameOutput(out.r[lo:hi], out.keep[lo:hi], out.omega[j]),
            )  # fmt: skip
            if status != 0:
                out.fail[0] = e
                return status
            out.has_r[j] = hi > lo and h > 0.0
            out.h[j] = h_used
            out.state_stamp[j] = t
            out.bias[j] = b
            clock[1] = t
            s0 = events.snap_off[j]
            ok = finite(R, v, x)
            for i in range(n):
                for c in range(3):
                    out.snap[s0 + i, c] = p[i, c]
                    ok = ok and np.isfinite(p[i, c])
            if not ok:
                out.fail[0] = e
                return 2
    return 0


_HERE = Path(__file__).resolve().parent
#: What the compiled loop is built from: its cache is flushed when any of them changes.
SOURCES = (
    *(_HERE / name for name in ("block.py", "correct.py", "kit.py")),
    Path(core_events.__file__).resolve(),
    Path(reference.__file__).resolve(),
)

if HAVE_NUMBA:  # pragma: no cover - depends on the environment
    correct.correct_frame_kernel()  # the frame kernel's helpers' caches refreshed first
    refresh((kernel, flow, advance, finite), SOURCES)


def block_kernel() -> Callable[..., int]:
    """The compiled loop ``kernel(events, state, params, d, g, max_dt, out) -> status``
    (:class:`BlockEvents`, :class:`BlockState`, :class:`BlockOutput`; ``params`` and
    ``d`` as ``correct.correct_frame_kernel``'s, ``g`` the gravity vector, ``max_dt``
    the cap on ``h``); compiled on first use, cached on disk by numba."""
    return kernel
