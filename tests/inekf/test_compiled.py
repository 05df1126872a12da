"""The compiled invariant EKF equals the numpy reference (relative 1e-9) block by block."""

from __future__ import annotations

import numpy as np
import pytest

from lislam_cli.core.events import Event, ImuSample, LandmarkFrame
from lislam_cli.errors import ObserverError
from lislam_cli.inekf import compiled
from lislam_cli.inekf.blocks import InekfBlockEstimator
from lislam_cli.inekf.filter import InekfSettings
from lislam_cli.observer.blocks import Block, BlockResult, NonFiniteEstimateError
from lislam_cli.observer.initial import InitialEstimate
from lislam_cli.sim.scenarios import Figure8Scenario, simulate
from tests.inekf.helpers import blocks_of

pytestmark = pytest.mark.skipif(not compiled.HAVE_NUMBA, reason="numba not installed")

SETTINGS = InekfSettings()
#: the camera-IMU rotation estimated (``inekf.extrinsic_rotation``)
EXTRINSIC = InekfSettings(extrinsic_rotation=0.1)
TOL = 1e-9  # relative to each array's largest entry: S is ill-conditioned at the start


def _close(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape
    scale = max(1.0, float(np.abs(b).max(initial=0.0)))
    np.testing.assert_allclose(a, b, rtol=0, atol=TOL * scale)


def _random_log() -> list[Event]:
    """figure8 with noise, biases, frame jitter and a frame before the first IMU sample."""
    events = list(simulate(Figure8Scenario(duration=4.0, seed=7, frame_jitter=0.01)).events())
    first = next(e for e in events if isinstance(e, ImuSample)).stamp_ns
    return [LandmarkFrame(first - 10**6, np.array([1, 2]), np.ones((2, 3))), *events]


def _assert_same(a: BlockResult, b: BlockResult) -> None:
    names = ("imu_R", "imu_v", "imu_x", "query_R", "query_v", "query_x",
             "imu_pose_covariance", "imu_twist_covariance", "imu_angular_velocity")  # fmt: skip
    for name in names:
        _close(getattr(a, name), getattr(b, name))
    assert a.query_valid.tolist() == b.query_valid.tolist()
    assert a.query_frame.tolist() == b.query_frame.tolist()
    assert a.map_before[0].tolist() == b.map_before[0].tolist()
    _close(a.map_before[1], b.map_before[1])
    for fa, fb in zip(a.frames, b.frames, strict=True):
        assert fa.applied == fb.applied
        assert fa.ids.tolist() == fb.ids.tolist()
        _close(fa.p, fb.p)
        assert (fa.bias is None) == (fb.bias is None) == (not fa.applied)
        if fa.bias is not None and fb.bias is not None:
            _close(fa.bias, fb.bias)
        if fa.correction is None or fb.correction is None:
            continue
        ca, cb = fa.correction, fb.correction
        assert (ca.stamp_ns, ca.h) == (cb.stamp_ns, cb.h)
        assert ca.ids.tolist() == cb.ids.tolist()
        assert ca.new_ids.tolist() == cb.new_ids.tolist()
        _close(ca.innovations, cb.innovations)


def _with_covariances(events: list[Event]) -> list[Event]:
    """Every other frame with random anisotropic covariances (range-squared along one
    axis); the others keep the constant noise: both kinds in one block."""
    rng = np.random.default_rng(11)
    out: list[Event] = []
    k = 0
    for ev in events:
        if isinstance(ev, LandmarkFrame) and len(ev.ids) and k % 2 == 0:
            A = rng.normal(size=(len(ev.ids), 3, 3)) * 0.01
            cov = np.einsum("mij,mkj->mik", A, A) + 1e-6 * np.eye(3)
            out.append(LandmarkFrame(ev.stamp_ns, ev.ids, ev.positions, ev.frame_id, cov))
        else:
            out.append(ev)
        k += isinstance(ev, LandmarkFrame)
    return out


@pytest.mark.parametrize(
    ("size", "covariances", "settings"),
    [
        (300, False, SETTINGS), (100_000, False, SETTINGS), (300, True, SETTINGS),
        (300, False, EXTRINSIC), (300, True, EXTRINSIC),
    ],
)  # fmt: skip
def test_compiled_equals_reference(size: int, covariances: bool, settings: InekfSettings) -> None:
    initial = InitialEstimate(velocity=(0.2, -0.1, 0.0), gyro_bias=(0.001, 0.0, 0.0))
    ref = InekfBlockEstimator(settings, initial, "numpy")
    fast = InekfBlockEstimator(settings, initial, "numba")
    assert not fast.started
    log = _with_covariances(_random_log()) if covariances else _random_log()
    for block in blocks_of(log, size):
        _assert_same(fast.run(block), ref.run(block))
        if ref.started:
            a, b = fast.state(), ref.state()
            assert a.stamp_ns == b.stamp_ns
            assert a.ids.tolist() == b.ids.tolist()
            for name in ("R", "v", "x", "b_g", "b_a", "p", "P"):
                _close(getattr(a, name), getattr(b, name))
            assert (a.C is None) == (b.C is None) == (not settings.estimates_extrinsic)
            if a.C is not None and b.C is not None:
                _close(a.C, b.C)
    assert fast.landmarks == ref.landmarks > 10
    assert (fast.imu, fast.frames, fast.frames_before_imu) == (ref.imu, ref.frames, 1)
    for x, y in zip(fast.biases(), ref.biases(), strict=True):
        _close(np.asarray(x), np.asarray(y))
    np.testing.assert_array_equal(fast.state().P, fast.state().P.T)


def test_errors_match() -> None:
    stamps = np.array([0, 5_000_000], dtype=np.int64)
    frame = LandmarkFrame(6_000_000, np.array([3, 3]), np.ones((2, 3)))
    block = Block.merge(
        stamps, np.zeros((2, 3)), np.tile([0, 0, 9.81], (2, 1)), stamps[:0], (frame,)
    )
    for backend in ("numpy", "numba"):
        with pytest.raises(ObserverError, match="duplicate"):
            InekfBlockEstimator(SETTINGS, InitialEstimate(), backend).run(block)
    bad = Block.merge(stamps, np.full((2, 3), np.inf), np.zeros((2, 3)), stamps[:0], ())
    for backend in ("numpy", "numba"):
        est = InekfBlockEstimator(SETTINGS, InitialEstimate(), backend)
        with np.errstate(invalid="ignore"), pytest.raises(NonFiniteEstimateError, match="5000000"):
            est.run(bad)
    with pytest.raises(ObserverError, match="backend"):
        InekfBlockEstimator(SETTINGS, InitialEstimate(), "fortran")
