"""The compiled star filter equals the numpy reference (:mod:`lislam_cli.inekf.star`)."""

from __future__ import annotations

import numpy as np
import pytest

from lislam_cli.core import so3
from lislam_cli.inekf import compiled, star, starcompiled
from lislam_cli.inekf.blocks import InekfStart
from lislam_cli.inekf.filter import InekfSettings, initial_state
from lislam_cli.inekf.starblocks import StarBlockEstimator
from lislam_cli.observer.gains import ROS_GRAVITY
from lislam_cli.sim.scenarios import Figure8Scenario, simulate
from tests.inekf.helpers import blocks_of

pytestmark = pytest.mark.skipif(not compiled.HAVE_NUMBA, reason="numba not installed")

SETTINGS = star.StarSettings(InekfSettings(gravity=ROS_GRAVITY))


def test_frames_equal_the_reference() -> None:
    rng = np.random.default_rng(11)
    landmarks = rng.uniform(-4.0, 4.0, (12, 3))
    s = star.initial_state(0, SETTINGS, so3.exp(np.array([0.2, -0.1, 0.4])))
    s, _ = star.correct(s, np.arange(12), landmarks + 0.01 * rng.standard_normal((12, 3)),
                        SETTINGS)  # fmt: skip
    R, v, x = s.R.copy(), s.v.copy(), s.x.copy()
    b = np.concatenate([s.b_g, s.b_a])
    p, P, C, D, M = s.p.copy(), s.P.copy(), s.C.copy(), s.D.copy(), s.M.copy()
    G, W, Pref = np.zeros((12, 3, 15)), np.zeros((12, 3, 3)), np.zeros((15, 15))
    starcompiled.from_blocks(P, C, D, M, 12, Pref, G, W)
    noise = compiled.pack_noise(SETTINGS.noise)
    g = ROS_GRAVITY.vector
    for f in range(30):
        for k in range(10):
            gyro = 0.3 * np.sin(0.1 * (10 * f + k) + np.arange(3))
            accel = -g + 0.5 * np.cos(0.05 * (10 * f + k) + np.arange(3))
            stamp = s.stamp_ns + 5_000_000
            s = star.propagate(s, gyro, accel, stamp, SETTINGS)
            starcompiled.propagate_step(R, v, x, b, gyro, accel, 0.005, g, noise, P, M)
        rows = np.sort(rng.choice(12, size=5, replace=False)).astype(np.int64)
        y = (landmarks[rows] - np.array([0.1, 0.0, 0.2])) + 0.01 * rng.standard_normal((5, 3))
        s, c = star.correct(s, rows, y, SETTINGS)
        z = np.zeros((5, 3))
        starcompiled.correct_known(R, v, x, b, p, P, Pref, M, G, W, 12, rows, y,
                                   SETTINGS.noise.landmark**2, np.inf, z)  # fmt: skip
        np.testing.assert_allclose(z, c.innovations, rtol=1e-7, atol=1e-7)
    starcompiled.to_blocks(Pref, G, W, 12, C, D)
    for a, r in ((R, s.R), (v, s.v), (x, s.x), (b[:3], s.b_g), (b[3:], s.b_a), (p, s.p),
                 (P, s.P), (D, s.D)):  # fmt: skip
        np.testing.assert_allclose(a, r, rtol=1e-7, atol=1e-7 * max(1.0, float(np.abs(r).max())))
    np.testing.assert_allclose(
        np.einsum("ab,nbc->nac", M, C), np.einsum("ab,nbc->nac", s.M, s.C), rtol=1e-7, atol=1e-7
    )


def _arrays(s: star.StarState) -> list[np.ndarray]:
    b = np.concatenate([s.b_g, s.b_a])
    return [a.copy() for a in (s.R, s.v, s.x, b, s.p, s.P, s.C, s.D, s.M)]


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_one_frame_equals_the_reference_to_1e_9(seed: int) -> None:
    """From the same state (propagated: ``M`` not the identity), one frame of a random
    subset of the landmarks in a random order, some gated out: the compiled frame (in
    the tree's coordinates ``G``, ``W``) is the reference's to 1e-9 (relative)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 30))
    landmarks = rng.uniform(-4.0, 4.0, (n, 3))
    s = star.initial_state(0, SETTINGS, so3.exp(rng.normal(0.0, 0.5, 3)))
    s, _ = star.correct(s, np.arange(n), landmarks + 0.01 * rng.standard_normal((n, 3)),
                        SETTINGS)  # fmt: skip
    s0 = s  # the tree's coordinates are those of the last frame: P_ref = s0.P, M = I
    for _ in range(20):
        gyro, accel = rng.normal(0.0, 0.5, 3), -ROS_GRAVITY.vector + rng.normal(0.0, 1.0, 3)
        s = star.propagate(s, gyro, accel, s.stamp_ns + 5_000_000, SETTINGS)
    m = int(rng.integers(1, n + 1))
    rows = rng.permutation(n)[:m].astype(np.int64)
    y = landmarks[rows] - np.array([0.1, 0.0, 0.2]) + 0.01 * rng.standard_normal((m, 3))
    y[0] += 0.5  # an outlier: rejected by the gate
    gated = star.StarSettings(SETTINGS.noise, gate=0.999)
    for settings in (SETTINGS, gated):
        ref, c = star.correct(s, rows, y, settings)
        R, v, x, b, p, P, C, D, M = _arrays(s)
        z = np.zeros((m, 3))
        G, W = np.full((n + 3, 3, 15), np.nan), np.full((n + 3, 3, 3), np.nan)
        Pref, M = np.zeros((15, 15)), s0.M.copy()
        starcompiled.from_blocks(s0.P.copy(), s0.C, s0.D, M, n, Pref, G, W)
        M[:, :] = s.M  # the transitions since: the frame's rebase has them to apply
        bound = np.inf if settings.gate == 1.0 else star.chi2_3(settings.gate)
        starcompiled.correct_known(R, v, x, b, p, P, Pref, M, G, W, n, rows, y,
                                   SETTINGS.noise.landmark**2, bound, z)  # fmt: skip
        starcompiled.to_blocks(Pref, G, W, n, C, D)
        MC = np.einsum("ab,nbc->nac", M, C)
        refC = np.einsum("ab,nbc->nac", ref.M, ref.C)
        for a, r in ((z, c.innovations), (R, ref.R), (v, ref.v), (x, ref.x),
                     (b, np.concatenate([ref.b_g, ref.b_a])), (p, ref.p), (P, ref.P),
                     (MC, refC), (D, ref.D)):  # fmt: skip
            np.testing.assert_allclose(a, r, rtol=0.0, atol=1e-9 * float(np.abs(r).max()))


def test_block_estimator_backends_agree() -> None:
    sim = simulate(Figure8Scenario(duration=4.0, seed=5))
    events = list(sim.events())
    blocks = blocks_of(events, 300)
    first = blocks[0]
    dense = initial_state(int(first.imu_stamps[0]), SETTINGS.noise)
    held = np.concatenate([first.gyro[0], first.accel[0]])
    start = InekfStart(dense, held, int(first.imu_stamps[0]))
    a = StarBlockEstimator.resume(SETTINGS, start, "numpy")
    b = StarBlockEstimator.resume(SETTINGS, start, "numba")
    for block in blocks:
        ra, rb = a.run(block), b.run(block)
        np.testing.assert_allclose(rb.imu_x, ra.imu_x, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(rb.query_x, ra.query_x, rtol=1e-7, atol=1e-7)
        assert [f.ids.tolist() for f in ra.frames] == [f.ids.tolist() for f in rb.frames]
    np.testing.assert_allclose(b.state().p, a.state().p, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(b.state().P, a.state().P, rtol=1e-7, atol=1e-9)


def test_vectorised_kernels_keep_the_plain_loops_bits() -> None:
    """``_mul`` (the sum over ``k`` unrolled, the columns vectorised) and ``_lu_solve`` on
    16 columns give the bits of plain loops in the same order; a frame leaves ``P`` and
    every ``W_j`` exactly symmetric (the lower triangles are the upper ones' mirror)."""
    rng = np.random.default_rng(7)
    A, B = rng.standard_normal((15, 15)), rng.standard_normal((15, 32))
    out = np.empty((15, 32))
    starcompiled._mul(A, B, out)
    plain = np.zeros((15, 32))
    for a in range(15):
        for c in range(32):
            acc = 0.0
            for k in range(15):
                acc += float(A[a, k]) * float(B[k, c])
            plain[a, c] = acc
    assert np.array_equal(out, plain)
    P = A @ A.T + np.eye(15)
    F, piv = P.copy(), np.zeros(15, dtype=np.int64)
    assert starcompiled._lu(F, piv)
    X16 = np.zeros((15, 16))
    X16[:, :15] = B[:, :15]
    X15 = B[:, :15].copy()
    starcompiled._lu_solve(F, piv, X16)
    for c in range(15):  # one column at a time: no vectorisation, the same operations
        col = X15[:, c : c + 1].copy()
        starcompiled._lu_solve(F, piv, col)
        X15[:, c] = col[:, 0]
    assert np.array_equal(X16[:, :15], X15)
    assert np.array_equal(X16[:, 15], np.zeros(15))
    n = 9
    landmarks = rng.uniform(-4.0, 4.0, (n, 3))
    s = star.initial_state(0, SETTINGS, so3.exp(np.array([0.1, 0.3, -0.2])))
    s, _ = star.correct(s, np.arange(n), landmarks, SETTINGS)
    R, v, x, b, p, P, C, D, M = _arrays(s)
    G, W, Pref = np.zeros((n, 3, 15)), np.zeros((n, 3, 3)), np.zeros((15, 15))
    starcompiled.from_blocks(P.copy(), C, D, M, n, Pref, G, W)
    s = star.propagate(s, np.array([0.1, 0.0, 0.2]), -ROS_GRAVITY.vector, 5_000_000, SETTINGS)
    P, M = s.P.copy(), s.M.copy()
    rows = np.array([4, 1, 7], dtype=np.int64)
    y = landmarks[rows] + 0.01 * rng.standard_normal((3, 3))
    starcompiled.correct_known(R, v, x, b, p, P, Pref, M, G, W, n, rows, y,
                               SETTINGS.noise.landmark**2, np.inf, np.zeros((3, 3)))  # fmt: skip
    assert np.isfinite(P).all()
    assert np.array_equal(P, P.T)
    assert np.array_equal(W, W.transpose(0, 2, 1))
