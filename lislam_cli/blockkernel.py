"""The compiled loop of :mod:`blockcore`: a whole block of events in one numba call.

Per event, in the block's order: an IMU sample propagates the estimate to its stamp
(``observer.propagate``: the exact flow of the held input) and becomes the held input; a
query propagates a copy; a frame propagates, then ``fastcorrect.correct_frame_kernel`` applies it
for ``h = min(t - t_last, max_correction_dt)``. The state arrays are updated in place.
Return: 0, or 1 (inadmissible gains), or 2 (the estimate stopped being finite at event
``fail[0]``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from . import fastcore, fastcorrect, kernelcache
from .jitkit import jit, so3_coefficients

__all__ = ["block_kernel"]

_IMU, _QUERY = 1, 2

Array = NDArray[np.float64]
Ints = NDArray[np.int64]
Bools = NDArray[np.bool_]

if fastcore.HAVE_NUMBA:  # pragma: no cover - depends on the environment
    _correct_frame = fastcorrect.correct_frame_kernel()  # compiled on its first call


@jit
def flow(
    R: Array,
    v: Array,
    x: Array,
    w: Array,
    a: Array,
    h: float,
    g: Array,
    Ro: Array,
    vo: Array,
    xo: Array,
) -> None:
    """``observer.propagate`` for input ``w, a`` (biases removed) over ``h``."""
    p0, p1, p2 = w[0] * h, w[1] * h, w[2] * h
    theta2 = p0 * p0 + p1 * p1 + p2 * p2
    ae, be, b1, c1, c2, d2 = so3_coefficients(theta2)
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2] = -p2, p1
    K[1, 0], K[1, 2] = p2, -p0
    K[2, 0], K[2, 1] = -p1, p0
    K2 = np.empty((3, 3))
    for r in range(3):
        for q in range(3):
            K2[r, q] = K[r, 0] * K[0, q] + K[r, 1] * K[1, q] + K[r, 2] * K[2, q]
    dv = np.empty(3)
    dx = np.empty(3)
    for r in range(3):
        s1 = 0.0
        s2 = 0.0
        for q in range(3):
            eye = 1.0 if r == q else 0.0
            s1 += (eye + b1 * K[r, q] + c1 * K2[r, q]) * a[q]
            s2 += (0.5 * eye + c2 * K[r, q] + d2 * K2[r, q]) * a[q]
        dv[r] = s1
        dx[r] = s2
    for r in range(3):
        Rdx = R[r, 0] * dx[0] + R[r, 1] * dx[1] + R[r, 2] * dx[2]
        Rdv = R[r, 0] * dv[0] + R[r, 1] * dv[1] + R[r, 2] * dv[2]
        xo[r] = x[r] + v[r] * h + Rdx * (h * h) + g[r] * (0.5 * h * h)
        vo[r] = v[r] + Rdv * h + g[r] * h
    for r in range(3):
        for q in range(3):
            acc = 0.0
            for m in range(3):
                e_mq = (1.0 if m == q else 0.0) + ae * K[m, q] + be * K2[m, q]
                acc += R[r, m] * e_mq
            Ro[r, q] = acc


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
    kinds: NDArray[np.int8], index: Ints, imu_stamps: Ints, gyro: Array, accel: Array,
    query_stamps: Ints, frame_stamps: Ints, applied: Bools, offsets: Ints, det_rows: Ints,
    det_new: Bools, det_y: Array, n_after: Ints, snap_off: Ints,
    R: Array, v: Array, x: Array, p: Array, b: Array, rejected: Ints, provisional: Bools,
    elapsed: Array, R_last: Array, excitation: Array, inp: Array, clock: Ints,
    params: Array, d: Array, g: Array, max_dt: float,
    imu_R: Array, imu_v: Array, imu_x: Array, query_R: Array, query_v: Array, query_x: Array,
    query_valid: Bools, query_frame: Ints, r_out: Array, keep_out: Bools, has_r: Bools,
    omega_out: Array, h_out: Array, state_stamp: Ints, snap: Array, fail: Ints,
) -> int:  # fmt: skip
    last_frame = -1
    for e in range(kinds.shape[0]):
        kind = kinds[e]
        j = index[e]
        if kind == _IMU:
            t = imu_stamps[j]
            if clock[2] == 0:
                clock[0] = t
                clock[1] = t
                clock[2] = 1
            else:
                advance(R, v, x, b, inp, clock, t, g)
            inp[0:3] = gyro[j]
            inp[3:6] = accel[j]
            clock[3] = 1
            imu_R[j] = R
            imu_v[j] = v
            imu_x[j] = x
            if not finite(R, v, x):
                fail[0] = e
                return 2
        elif kind == _QUERY:
            query_frame[j] = last_frame
            if clock[2] == 1:
                t = query_stamps[j]
                if clock[3] == 0 or t == clock[0]:
                    query_R[j] = R
                    query_v[j] = v
                    query_x[j] = x
                else:
                    h = (t - clock[0]) * 1e-9
                    flow(R, v, x, inp[0:3] - b[0:3], inp[3:6] - b[3:6], h, g,
                         query_R[j], query_v[j], query_x[j])  # fmt: skip
                query_valid[j] = True
        else:
            last_frame = j
            if not applied[j]:
                continue
            t = frame_stamps[j]
            advance(R, v, x, b, inp, clock, t, g)
            h = min((t - clock[1]) * 1e-9, max_dt)
            lo, hi = offsets[j], offsets[j + 1]
            n = n_after[j]
            status, h_used = _correct_frame(
                R, v, x, p[:n], b[0:3], b[3:6], rejected[:n], det_rows[lo:hi],
                det_y[lo:hi], det_new[lo:hi], h, params, d,
                r_out[lo:hi], keep_out[lo:hi], omega_out[j], provisional[:n], elapsed, R_last,
                excitation,
            )  # fmt: skip
            if status != 0:
                fail[0] = e
                return status
            has_r[j] = hi > lo and h > 0.0
            h_out[j] = h_used
            state_stamp[j] = t
            clock[1] = t
            s0 = snap_off[j]
            ok = finite(R, v, x)
            for i in range(n):
                for c in range(3):
                    snap[s0 + i, c] = p[i, c]
                    ok = ok and np.isfinite(p[i, c])
            if not ok:
                fail[0] = e
                return 2
    return 0


_HERE = Path(__file__).resolve().parent
#: What the compiled loop is built from: its cache is flushed when any of them changes.
SOURCES = tuple(
    _HERE / name for name in ("blockkernel.py", "fastcorrect.py", "fastcore.py", "jitkit.py")
)

if fastcore.HAVE_NUMBA:  # pragma: no cover - depends on the environment
    kernelcache.refresh((kernel, flow, advance, finite), SOURCES)


def block_kernel() -> Callable[..., int]:
    """The compiled kernel (compiled on first use, cached on disk by numba)."""
    return kernel
