"""Issue 6: the observer core, IMU samples/s and landmark-frame updates/s.

    python benchmarks/core.py [--seconds 1.0]

IMU: the reference ``observer.reference.propagate`` (one call per sample) against
``batched.propagate_batch`` (numpy and numba backends) on blocks of 10 samples (the
samples between two frames at 200/20 Hz) and of 10,000. Frames: the reference
``observer.reference.correct`` (the paper's observer: no bias, no gate; and lislam's defaults)
against the compiled ``batched.correct_rows`` (paper's observer) for n = 5, 20, 100,
1000 landmarks in a frame, with the cost per landmark to show the growth in n. The
complete correction with lislam's defaults (bias and gate on): the reference against
the compiled ``fastcorrect.correct_frame_kernel()`` called from Python, called in a numba
loop (what a whole-block kernel does) and through ``observer.compiled.correct.correct_state`` (the
reference's interface). Last, what ``lislam run`` uses: ``observer.blocks.BlockEstimator``
over a block of 200 Hz IMU samples (alone, then with 20 Hz frames of n landmarks),
numpy reference against the compiled block loop. Every number is measured in this run
(best of 3 repetitions of ``--seconds`` each) and the speed-ups are against the
reference measured here.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import batched as fastcore  # benchmarks/batched.py, beside this script

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core import jit, so3
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.observer import reference as observer
from lislam_cli.observer.blocks import Block, BlockEstimator
from lislam_cli.observer.compiled import correct as fastcorrect
from lislam_cli.observer.gains import ROS_GRAVITY
from lislam_cli.observer.initial import InitialEstimate


def rate(fn: Callable[[], int], seconds: float) -> float:
    """Items per second of ``fn`` (it returns how many items one call did), best of 3."""
    fn()  # warm up (and compile)
    best = 0.0
    for _ in range(3):
        done, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < seconds:
            done += fn()
        best = max(best, done / elapsed)
    return best


def imu(seconds: float) -> None:
    rng = np.random.default_rng(0)
    k = 10_000
    gyro, accel = rng.normal(size=(k, 3)), rng.normal(size=(k, 3)) * 3 + [0, 0, 9.81]
    stamps = 10**9 + np.arange(1, k + 1, dtype=np.int64) * 5_000_000
    s0 = observer.initial_state(10**9)

    def reference() -> int:
        s = s0
        for j in range(200):
            s = observer.propagate(s, gyro[j], accel[j], int(stamps[j]), ROS_GRAVITY)
        return 200

    def batch(backend: str, size: int) -> Callable[[], int]:
        def run() -> int:
            fastcore.propagate_batch(
                s0.R, s0.v, s0.x, stamps[:size], s0.stamp_ns, gyro[:size], accel[:size],
                ROS_GRAVITY.vector, s0.b_g, s0.b_a, backend=backend,
            )  # fmt: skip
            return size

        return run

    ref = rate(reference, seconds)
    print(
        f"IMU propagation [samples/s]  (target >= 1e6)\n  reference observer.propagate {ref:12,.0f}"
    )
    for backend in jit.backends():
        for size in (10, 10_000):
            r = rate(batch(backend, size), seconds)
            print(f"  propagate_batch {backend:5s} block {size:6d} {r:12,.0f}  {r / ref:7.1f}x")


def frames(seconds: float) -> None:
    paper = observer.ObserverSettings(RunConfig().observer.gains, ROS_GRAVITY)
    default = RunConfig().observer
    print(
        "\nlandmark-frame updates [frames/s] (target >= 1e5 at n = 20); [us per landmark]\n"
        f"  {'n':>5} {'reference paper':>24} {'reference defaults':>24} "
        f"{'compiled paper':>24} {'speed-up':>9}"
    )
    for n in (5, 20, 100, 1000):
        rng = np.random.default_rng(n)
        ids = np.arange(n, dtype=np.int64)
        p = rng.normal(size=(n, 3)) * 3
        R, x = so3.exp(rng.normal(size=3)), rng.normal(size=3)
        y = (p - x) @ R + rng.normal(size=(n, 3)) * 0.01
        s0 = observer.ObserverState(0, R, np.zeros(3), x, ids, p, rejected=np.zeros(n, np.int64))

        def ref(settings: observer.ObserverSettings) -> Callable[[], int]:
            def run() -> int:
                observer.correct(s0, ids, y, 0.05, settings)  # noqa: B023
                return 1

            return run

        g = observer.effective_gains(paper, n)
        v_z, x_z = observer.v_z_columns(g, n, ROS_GRAVITY)
        gains, rows, d = (g.k_R, g.k_v, g.k_x, g.k_p), ids.astype(np.intp), ROS_GRAVITY.d
        Rw, vw, xw, pw = R.copy(), np.zeros(3), x.copy(), p.copy()

        def compiled() -> int:
            for _ in range(100):
                fastcore.correct_rows(Rw, vw, xw, pw, rows, y, 0.05, gains, d, v_z, x_z)  # noqa: B023
            return 100

        r_paper, r_default = rate(ref(paper), seconds), rate(ref(default), seconds)
        cells = [f"{r_paper:11,.0f} {1e6 / r_paper / n:8.2f}us"]
        cells.append(f"{r_default:11,.0f} {1e6 / r_default / n:8.2f}us")
        if jit.HAVE_NUMBA:
            r_fast = rate(compiled, seconds)
            cells.append(f"{r_fast:11,.0f} {1e6 / r_fast / n:8.3f}us")
            cells.append(f"{r_fast / r_paper:8.1f}x")
        print(f"  {n:>5} " + " ".join(f"{c:>24}" for c in cells))


def _numba_loop() -> Callable[..., float]:
    import numba  # noqa: PLC0415

    kernel = fastcorrect.correct_frame_kernel()

    def loop(count: int, *args: object) -> float:
        total = 0.0
        for _ in range(count):
            status, h = kernel(*args)
            total += h + status
        return total

    compiled: Callable[..., float] = numba.njit()(loop)
    return compiled


def complete(seconds: float) -> None:
    settings = RunConfig().observer
    params = fastcorrect.pack_params(settings)
    print(
        "\ncomplete correction, lislam defaults (bias + gate) [frames/s] "
        "(target >= 1e5 at n = 20)\n"
        f"  {'n':>5} {'reference':>11} {'kernel (Python)':>24} {'kernel (numba loop)':>24} "
        f"{'correct_state':>24}"
    )
    loop = _numba_loop() if jit.HAVE_NUMBA else None
    for n in (5, 20, 100, 1000):
        rng = np.random.default_rng(n)
        ids = np.arange(n, dtype=np.int64)
        p = rng.normal(size=(n, 3)) * 3
        R, x = so3.exp(rng.normal(size=3)), rng.normal(size=3)
        y = (p - x) @ R + rng.normal(size=(n, 3)) * 0.01
        y[0] += 5.0  # one outlier for the gate
        s0 = observer.ObserverState(0, R, np.zeros(3), x, ids, p, rejected=np.zeros(n, np.int64))

        def ref() -> int:
            observer.correct(s0, ids, y, 0.05, settings)  # noqa: B023
            return 1

        r_ref = rate(ref, seconds)
        cells = [f"{r_ref:11,.0f}"]
        if jit.HAVE_NUMBA and loop is not None:
            kernel = fastcorrect.correct_frame_kernel()
            state = fastcorrect.FrameState(
                R.copy(), np.zeros(3), x.copy(), p.copy(), np.zeros(3), np.zeros(3),
                np.zeros(n, np.int64), np.zeros(n, np.bool_), np.zeros(1), np.zeros((3, 3)),
            )  # fmt: skip
            frame = fastcorrect.FrameInput(ids, y, np.zeros(n, np.bool_), 0.05)
            out = fastcorrect.FrameOutput(np.zeros((n, 3)), np.zeros(n, np.bool_), np.zeros(3))
            # plain tuples: the fast call from Python (correct_frame_tuples)
            args = (tuple(state), tuple(frame), params, settings.gravity.d, tuple(out))

            def from_python() -> int:
                for _ in range(100):
                    kernel(*args)  # noqa: B023
                return 100

            def in_numba() -> int:
                loop(1000, *args)  # noqa: B023
                return 1000

            def wrapped() -> int:
                fastcorrect.correct_state(s0, ids, y, 0.05, settings, params)  # noqa: B023
                return 1

            for r in (rate(from_python, seconds), rate(in_numba, seconds), rate(wrapped, seconds)):
                cells.append(f"{r:11,.0f} {r / r_ref:8.1f}x")
        print(f"  {n:>5} {cells[0]} " + " ".join(f"{c:>24}" for c in cells[1:]))


def _block(n: int, seconds: float, frames: bool) -> Block:
    """``seconds`` of a 200 Hz IMU (and 20 Hz frames of ``n`` landmarks, 1 cm noise)."""
    rng = np.random.default_rng(n)
    k = int(seconds * 200)
    stamps = 10**9 + np.arange(k, dtype=np.int64) * 5_000_000
    gyro = rng.normal(size=(k, 3)) * 0.01
    accel = rng.normal(size=(k, 3)) * 0.01 + [0.0, 0.0, 9.81]  # hovering, ROS gravity
    points = rng.normal(size=(n, 3)) * 3.0
    fs: list[LandmarkFrame] = []
    if frames:
        for t in stamps[::10].tolist():
            y = points + rng.normal(size=(n, 3)) * 0.01
            fs.append(LandmarkFrame(t + 1, np.arange(n, dtype=np.int64), y))
    return Block.merge(stamps, gyro, accel, np.zeros(0, np.int64), tuple(fs))


def pipeline_core(seconds: float) -> None:
    """What ``lislam run`` uses: ``observer.blocks.BlockEstimator`` over blocks of events."""
    settings = RunConfig().observer
    print(
        "block estimator (lislam run's core, lislam's defaults): numpy reference vs the "
        "compiled block loop"
    )
    print(f"  {'input':>34} {'reference [items/s]':>20} {'compiled [items/s]':>20} {'speed-up':>9}")
    rows = [("IMU samples, no frame", 0, False, 20.0)]
    rows += [
        (f"frames of n = {n} (+ 10 IMU each)", n, True, 20.0 if n < 1000 else 4.0)
        for n in (5, 20, 100, 1000)
    ]
    for label, n, with_frames, span in rows:
        block = _block(max(n, 1), span, with_frames)
        count = len(block.frames) if with_frames else len(block.imu_stamps)
        results = []
        for backend in ("numpy", "numba"):
            if backend == "numba" and not jit.HAVE_NUMBA:
                results.append(float("nan"))
                continue
            reps = 1 if backend == "numpy" else 20

            def run(
                backend: str = backend, reps: int = reps, block: Block = block, count: int = count
            ) -> int:
                for _ in range(reps):
                    BlockEstimator(settings, InitialEstimate(), backend).run(block)
                return count * reps

            results.append(rate(run, seconds))
        ref, fast = results
        print(f"  {label:>34} {ref:20,.0f} {fast:20,.0f} {fast / ref:8.0f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=1.0)
    a = parser.parse_args()
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, backends {jit.backends()}")
    imu(a.seconds)
    frames(a.seconds)
    complete(a.seconds)
    pipeline_core(a.seconds)


if __name__ == "__main__":
    main()
