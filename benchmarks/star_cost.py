"""Cost of the star-covariance filter (``observer.gains: information``) per landmark frame.

    python benchmarks/star_cost.py [--n 5 20 80 320] [--m 5 20] [--seconds 1.0]

A map of ``n`` landmarks, ``m`` of them seen in every frame, the robot at rest: the numpy
reference (``inekf.star.correct``) and the dense invariant EKF's (``inekf.filter.correct``)
and the star's compiled frame (``inekf.starcompiled.correct_known``, numba) in
microseconds per frame and frames per second, called from Python on copies of the state
(wall time) and in a numba loop with the state restored before every frame (CPU time,
best of 7). One IMU sample at rest precedes the frame (``M != I``, as in a run). The
star's reference update is ``O(n)`` per detection (``O(n m)`` per frame); the compiled one
``O(n)`` per frame (the rebase, 15x3 work per landmark) plus ~80 flops per landmark and
detection; the dense one ``O(n^2 m)``.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from functools import partial

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.jit import HAVE_NUMBA
from lislam_cli.inekf import filter as dense
from lislam_cli.inekf import star, starcompiled

SETTINGS = star.StarSettings()


def _per_call(f: Callable[[], object], seconds: float) -> float:
    f()
    calls, tic = 0, time.perf_counter()
    while True:
        f()
        calls += 1
        spent = time.perf_counter() - tic
        if spent >= seconds and calls >= 3:
            return spent / calls


def _tree(s: star.StarState) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``P_ref``, ``M``, ``G``, ``W`` of the compiled kernels (``starcompiled``) for ``s``."""
    n = len(s.ids)
    Pref, M, G, W = np.zeros((15, 15)), s.M.copy(), np.zeros((n, 3, 15)), np.zeros((n, 3, 3))
    starcompiled.from_blocks(s.P.copy(), s.C, s.D, M, n, Pref, G, W)
    return Pref, M, G, W


def _compiled(s: star.StarState, tree: tuple[np.ndarray, ...], rows: np.ndarray,
              y: np.ndarray) -> None:  # fmt: skip
    """One frame of known landmarks by the compiled kernel (on copies of the state)."""
    b = np.concatenate([s.b_g, s.b_a])
    z = np.zeros((len(rows), 3))
    Pref, M, G, W = (a.copy() for a in tree)
    starcompiled.correct_known(s.R.copy(), s.v.copy(), s.x.copy(), b, s.p.copy(), s.P.copy(),
                               Pref, M, G, W, len(s.ids), rows, y, SETTINGS.noise.landmark**2,
                               np.inf, z)  # fmt: skip


def _loop_kernel() -> Callable[..., None]:
    """A numba loop of frames, every array restored from ``saved`` before each frame."""
    import numba  # noqa: PLC0415 - only with numba

    @numba.njit  # type: ignore[misc]
    def loop(work: tuple[NDArray[np.float64], ...], saved: tuple[NDArray[np.float64], ...],
             n: int, rows: NDArray[np.int64], y: NDArray[np.float64], sigma2: float,
             z: NDArray[np.float64], reps: int) -> None:  # fmt: skip
        R, v, x, b, p, P, Pref, M, G, W = work
        R0, v0, x0, b0, p0, P0, Pref0, M0, G0, W0 = saved
        for _ in range(reps):
            R[:], v[:], x[:], b[:], p[:], P[:] = R0, v0, x0, b0, p0, P0
            Pref[:], M[:], G[:], W[:] = Pref0, M0, G0, W0
            starcompiled.correct_known(R, v, x, b, p, P, Pref, M, G, W, n, rows, y, sigma2,
                                       np.inf, z)  # fmt: skip

    return loop  # type: ignore[no-any-return]


def _in_loop(s: star.StarState, tree: tuple[np.ndarray, ...], rows: np.ndarray,
             y: np.ndarray, loop: Callable[..., None]) -> float:  # fmt: skip
    """CPU seconds per frame of the compiled kernel in a numba loop (best of 7)."""
    b = np.concatenate([s.b_g, s.b_a])
    saved = tuple(np.ascontiguousarray(a).copy() for a in (s.R, s.v, s.x, b, s.p, s.P, *tree))
    work = tuple(a.copy() for a in saved)
    z = np.zeros((len(rows), 3))
    n, sigma2 = len(s.ids), SETTINGS.noise.landmark**2
    reps = max(3, 3000 // (n + 10 * len(rows)))
    loop(work, saved, n, rows, y, sigma2, z, 1)
    best = math.inf
    for _ in range(7):
        tic = time.process_time()
        loop(work, saved, n, rows, y, sigma2, z, reps)
        best = min(best, (time.process_time() - tic) / reps)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[5, 20, 80, 320])
    ap.add_argument("--m", type=int, nargs="+", default=[5, 20])
    ap.add_argument("--seconds", type=float, default=1.0)
    args = ap.parse_args()
    print("| n | m | star numpy [us/frame] | dense numpy [us/frame] | star numba [us/frame] "
          "| star numba frames/s | numba loop, CPU [us/frame] | numba loop frames/s |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    loop = _loop_kernel() if HAVE_NUMBA else None
    for n in args.n:
        rng = np.random.default_rng(n)
        p = rng.uniform([1.0, -3.0, -1.0], [5.0, 3.0, 2.0], (n, 3))
        ids = np.arange(n, dtype=np.int64)
        s = star.correct(star.initial_state(0, SETTINGS), ids, p, SETTINGS)[0]
        tree = _tree(s)  # the compiled filter's form, before one IMU sample at rest:
        # a frame pays, as in a run, for the transitions since the last one (M != I)
        up = SETTINGS.noise.gravity.vector
        s = star.propagate(s, np.zeros(3), -up, 5_000_000, SETTINGS)
        tree = (tree[0], s.M.copy(), tree[2], tree[3])
        d = dense.correct(dense.initial_state(0, SETTINGS.noise), ids, p, SETTINGS.noise)[0]
        for m in args.m:
            if m > n:
                continue
            y = p[:m] + 0.01 * rng.standard_normal((m, 3))
            seen = ids[:m]
            t_s = _per_call(partial(star.correct, s, seen, y, SETTINGS), args.seconds)
            t_d = _per_call(partial(dense.correct, d, seen, y, SETTINGS.noise), args.seconds)
            t_c = _per_call(partial(_compiled, s, tree, seen, y), args.seconds)
            t_l = math.nan if loop is None else _in_loop(s, tree, seen, y, loop)
            print(f"| {n} | {m} | {t_s * 1e6:.0f} | {t_d * 1e6:.0f} | {t_c * 1e6:.1f} "
                  f"| {1.0 / t_c:.0f} | {t_l * 1e6:.1f} | {1.0 / t_l:.0f} |")  # fmt: skip


if __name__ == "__main__":
    main()
