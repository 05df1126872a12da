"""The block estimator: the compiled backend equals the numpy reference (1e-12)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lislam_cli.config.runconfig import (
    DEFAULT_BIAS,
    DEFAULT_GAINS,
    DEFAULT_GATE,
    DEFAULT_PREPASS,
    DEFAULT_WARMUP,
    RunConfig,
)
from lislam_cli.core import jit
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.errors import ObserverError
from lislam_cli.observer.blocks import (
    Block,
    BlockEstimator,
    NonFiniteEstimateError,
    detection_rows,
)
from lislam_cli.observer.gains import PAPER_GRAVITY, ROS_GRAVITY, Gains
from lislam_cli.observer.initial import InitialEstimate
from lislam_cli.observer.reference import LandmarkInit, ObserverForm, ObserverSettings
from tests.harness import figure8_blocks, run_both

numba_only = pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")

DEFAULTS = ObserverSettings(
    DEFAULT_GAINS,
    ROS_GRAVITY,
    bias=DEFAULT_BIAS,
    gate=DEFAULT_GATE,
    warmup=DEFAULT_WARMUP,
    prepass=DEFAULT_PREPASS,
)


SETTINGS = [
    DEFAULTS,
    dataclasses.replace(DEFAULTS, warmup=4.0),  # the warm-up re-initialisation happens
    # a second pass after a prepass: biases held, then the decay schedule continued
    dataclasses.replace(
        DEFAULTS, bias=dataclasses.replace(DEFAULT_BIAS, hold=2.0, decay_after=-20.0)
    ),
    ObserverSettings(Gains(2.0, 2.0, 1.0, 4.0), ROS_GRAVITY, ObserverForm.SUM),  # the paper
    ObserverSettings(
        DEFAULT_GAINS, PAPER_GRAVITY, landmark_init=LandmarkInit.ZERO, bias=DEFAULT_BIAS
    ),
]


def test_the_defaults_here_are_lislams() -> None:
    assert RunConfig().observer == DEFAULTS


@numba_only
@pytest.mark.parametrize("settings", SETTINGS)
def test_compiled_backend_equals_the_reference(settings: ObserverSettings) -> None:
    initial = InitialEstimate()  # a bad start: identity, zeros
    ref, fast, results = run_both(
        lambda backend: BlockEstimator(settings, initial, backend), figure8_blocks(12.0, 700)
    )
    corrections = [f.correction for a in results for f in a.frames]
    rejected = sum(len(c.rejected_ids) for c in corrections if c is not None)
    if settings.gate.factor > 0.0:
        assert rejected >= 3  # the gate was exercised
    assert (ref.imu, ref.frames, ref.frames_before_imu) == (fast.imu, fast.frames, 1)
    assert ref.landmarks == fast.landmarks > 0


@pytest.mark.parametrize("backend", jit.backends())
def test_block_boundaries_do_not_change_the_result(backend: str) -> None:
    whole = BlockEstimator(DEFAULTS, InitialEstimate(), backend)
    parts = BlockEstimator(DEFAULTS, InitialEstimate(), backend)
    (one,) = figure8_blocks(4.0, 10**9)
    many = figure8_blocks(4.0, 97)
    a = whole.run(one)
    rs = [parts.run(b) for b in many]
    np.testing.assert_array_equal(a.imu_x, np.concatenate([r.imu_x for r in rs]))
    np.testing.assert_array_equal(a.query_R, np.concatenate([r.query_R for r in rs]))
    assert a.frames[-1].p.tolist() == rs[-1].frames[-1].p.tolist()


@pytest.mark.parametrize("backend", jit.backends())
def test_a_non_finite_estimate_is_refused(backend: str) -> None:
    bad = InitialEstimate(position=(float("nan"), 0.0, 0.0))
    est = BlockEstimator(DEFAULTS, bad, backend)
    block = figure8_blocks(1.0, 10**9)[0]
    with pytest.raises(NonFiniteEstimateError, match="IMU sample") as info:
        est.run(block)
    assert info.value.stamp_ns == int(block.imu_stamps[0])


@pytest.mark.parametrize("backend", jit.backends())
def test_duplicate_ids_and_inadmissible_gains_raise(backend: str) -> None:
    est = BlockEstimator(DEFAULTS, InitialEstimate(), backend)
    imu = Block.merge(
        np.array([0, 5_000_000]), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(0, np.int64),
        (LandmarkFrame(5_000_000, np.array([4, 4]), np.ones((2, 3))),),
    )  # fmt: skip
    with pytest.raises(ObserverError, match="duplicate"):
        est.run(imu)
    sum_form = dataclasses.replace(
        DEFAULTS, form=ObserverForm.SUM, gains=Gains(2.0, 2.0, -2.0, 3.0)
    )
    est = BlockEstimator(sum_form, InitialEstimate(), backend)
    block = Block.merge(
        np.array([0, 5_000_000, 10_000_000]), np.zeros((3, 3)), np.zeros((3, 3)),
        np.zeros(0, np.int64),
        (LandmarkFrame(5_000_000, np.array([4, 5]), np.ones((2, 3))),
         LandmarkFrame(10_000_000, np.array([4, 5]), np.ones((2, 3)))),
    )  # fmt: skip
    with pytest.raises(ObserverError, match="k_p"):
        est.run(block)


def test_detection_rows_carry_the_frames_covariances() -> None:
    stamps = np.array([0, 5_000_000], dtype=np.int64)
    cov = np.stack([np.eye(3) * 1e-4, np.eye(3) * 4e-4])
    frames = (
        LandmarkFrame(6_000_000, np.array([3, 4]), np.ones((2, 3)), "imu", cov),
        LandmarkFrame(7_000_000, np.array([4]), np.ones((1, 3)), "imu"),
    )
    block = Block.merge(stamps, np.zeros((2, 3)), np.zeros((2, 3)), stamps[:0], frames)
    det = detection_rows(block, False, {}, [])
    assert det.has_cov.tolist() == [True, True, False]
    np.testing.assert_array_equal(det.cov[:2], cov)
    np.testing.assert_array_equal(det.cov[2], np.zeros((3, 3)))
