"""The invariant EKF's reference: exact at the truth, convergent, P symmetric PD."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.core.events import ImuSample, LandmarkFrame
from lislam_cli.errors import ConfigError, ObserverError
from lislam_cli.inekf import filter as reference
from lislam_cli.inekf.blocks import InekfBlockEstimator
from lislam_cli.observer.initial import InitialEstimate
from lislam_cli.sim.scenarios import Figure8Scenario, figure8_truth, simulate
from tests.inekf.helpers import blocks_of, exact_log, tilt_deg

SETTINGS = reference.InekfSettings()
G = SETTINGS.gravity.vector
D = SETTINGS.gravity.d
Array = NDArray[np.float64]
LANDMARKS = np.array(
    [[3.0, 1.0, 0.5], [2.0, -2.0, 1.5], [-1.0, 3.0, -0.5], [4.0, 0.0, 2.0], [0.0, -3.0, 0.0]]
)


def _run(
    events: list[ImuSample | LandmarkFrame],
    state: reference.InekfState,
    settings: reference.InekfSettings = SETTINGS,
) -> list[reference.InekfState]:
    """The filter over the events (held input); the state after every frame."""
    held: ImuSample | None = None
    after = []
    for e in events:
        if isinstance(e, ImuSample):
            if held is not None:
                state = reference.propagate(state, held.gyro, held.accel, e.stamp_ns, settings)
            held = e
        else:
            assert held is not None
            state = reference.propagate(state, held.gyro, held.accel, e.stamp_ns, settings)
            state, _ = reference.correct(state, e.ids, e.positions, settings)
            after.append(state)
    return after


def test_noise_free_log_from_the_truth_stays_at_the_truth() -> None:
    events, truth = exact_log(10.0, 1, G, LANDMARKS)
    start = reference.initial_state(0, SETTINGS, np.eye(3), np.array([0.5, 0.0, 0.0]))
    states = _run([e for e in events if isinstance(e, ImuSample | LandmarkFrame)], start)
    assert len(states) == len(truth) == 200
    for s, (stamp, R, v, x) in zip(states, truth, strict=True):
        assert s.stamp_ns == stamp
        np.testing.assert_allclose(s.R, R, atol=1e-9)
        np.testing.assert_allclose(s.v, v, atol=1e-9)
        np.testing.assert_allclose(s.x, x, atol=1e-9)
        np.testing.assert_allclose(s.p, LANDMARKS, atol=1e-9)
        np.testing.assert_allclose(np.r_[s.b_g, s.b_a], 0.0, atol=1e-9)


def test_noise_free_figure8_from_the_truth_stays_near_it() -> None:
    """lislam's simulator samples the continuous input (not a held one): the filter
    stays within its discretisation error of the truth."""
    sc = Figure8Scenario(
        duration=10.0, gyro_noise=0.0, accel_noise=0.0, landmark_noise=0.0,
        gyro_bias=(0.0, 0.0, 0.0), accel_bias=(0.0, 0.0, 0.0),
    )  # fmt: skip
    t0 = figure8_truth(sc, 0.0)
    est = InekfBlockEstimator(SETTINGS, InitialEstimate(_rows(t0.R), _vec(t0.v), _vec(t0.x)))
    worst = np.zeros(3)
    for block in blocks_of(simulate(sc).events(), 4096):
        result = est.run(block)
        for j, stamp in enumerate(block.imu_stamps.tolist()):
            tr = figure8_truth(sc, (stamp - sc.start_ns) * 1e-9)
            err = [
                np.linalg.norm(so3.log(tr.R.T @ result.imu_R[j])),
                np.linalg.norm(result.imu_v[j] - tr.v),
                np.linalg.norm(result.imu_x[j] - tr.x),
            ]
            worst = np.maximum(worst, err)
    assert worst[0] < np.radians(0.05)
    assert worst[1] < 5e-3
    assert worst[2] < 5e-3


def _rows(R: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(c) for c in r) for r in R)


def _vec(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _figure8_run(sc: Figure8Scenario, initial: InitialEstimate) -> tuple[Array, Array]:
    """Tilt [deg] and body-velocity error [m/s] at every 10th IMU stamp (numpy backend)."""
    est = InekfBlockEstimator(SETTINGS, initial, "numpy")
    tilt, bvel = [], []
    for block in blocks_of(simulate(sc).events(), 2048):
        result = est.run(block)
        for j in range(0, len(block.imu_stamps), 10):
            tr = figure8_truth(sc, (int(block.imu_stamps[j]) - sc.start_ns) * 1e-9)
            R, v = result.imu_R[j], result.imu_v[j]
            tilt.append(tilt_deg(R, tr.R, D))
            bvel.append(float(np.linalg.norm(R.T @ v - tr.R.T @ tr.v)))
    return np.array(tilt), np.array(bvel)


@pytest.mark.slow
def test_errors_fall_from_a_perturbed_start() -> None:
    sc = Figure8Scenario(duration=20.0, seed=4)
    t0 = figure8_truth(sc, 0.0)
    R0 = t0.R @ so3.exp(np.array([0.3, -0.25, 0.6]))
    initial = InitialEstimate(_rows(R0), _vec(t0.v + 0.5), _vec(t0.x + 0.4))
    tilt, bvel = _figure8_run(sc, initial)
    assert tilt[0] > 20.0
    assert bvel[0] > 0.5
    late = slice(len(tilt) // 2, None)  # the last 10 s
    assert float(np.sqrt(np.mean(np.square(tilt[late])))) < 0.5
    assert float(np.sqrt(np.mean(np.square(bvel[late])))) < 0.08


def test_covariance_stays_symmetric_positive_definite() -> None:
    sc = Figure8Scenario(duration=6.0, seed=5)
    events = [e for e in simulate(sc).events() if isinstance(e, ImuSample | LandmarkFrame)]
    states = _run(events, reference.initial_state(events[0].stamp_ns, SETTINGS))
    assert len(states) > 100
    for s in states:
        assert s.P.shape == (15 + 3 * len(s.ids),) * 2
        np.testing.assert_array_equal(s.P, s.P.T)
        assert float(np.linalg.eigvalsh(s.P).min()) > 0.0


def test_settings_are_physical_and_validated() -> None:
    assert SETTINGS.imu == reference.ImuNoise(0.01, 0.1, 1e-4, 1e-3)
    assert SETTINGS.landmark == 0.01
    assert SETTINGS.initial_std.gyro_bias**2 == pytest.approx(0.1)
    with pytest.raises(ConfigError, match=r"inekf\.imu\.gyro"):
        reference.ImuNoise(gyro=-1.0)
    with pytest.raises(ConfigError, match=r"inekf\.landmark"):
        dataclasses.replace(SETTINGS, landmark=float("nan"))
    with pytest.raises(ConfigError, match=r"inekf\.initial_std\.attitude"):
        reference.InitialStd(attitude=0.0)


def test_duplicate_ids_and_backwards_stamps_are_errors() -> None:
    s = reference.initial_state(10, SETTINGS)
    with pytest.raises(ObserverError, match="duplicate"):
        reference.correct(s, np.array([1, 1]), np.ones((2, 3)), SETTINGS)
    with pytest.raises(ObserverError, match="backwards"):
        reference.propagate(s, np.zeros(3), -G, 5, SETTINGS)


def test_detection_covariances_weigh_the_update() -> None:
    """``sigma^2 I`` as a covariance is the constant noise; a larger covariance moves the
    estimate less, and an anisotropic one less along its long axis."""
    state = reference.initial_state(0, SETTINGS)
    state, _ = reference.correct(state, np.arange(5), LANDMARKS, SETTINGS)  # the map
    state = dataclasses.replace(state, x=state.x + np.array([0.2, -0.1, 0.05]))
    y = LANDMARKS - np.array([0.3, 0.0, 0.0])
    s2 = SETTINGS.landmark**2 * np.ones(5)
    plain, _ = reference.correct(state, np.arange(5), y, SETTINGS)
    iso, _ = reference.correct(state, np.arange(5), y, SETTINGS, s2[:, None, None] * np.eye(3))
    for name in ("R", "v", "x", "p", "P"):
        np.testing.assert_allclose(getattr(iso, name), getattr(plain, name), atol=1e-12)
    loose, _ = reference.correct(
        state, np.arange(5), y, SETTINGS, 100 * s2[:, None, None] * np.eye(3)
    )
    moved = np.abs(plain.p - state.p).sum(axis=0)  # the map takes the innovation here
    assert np.abs(loose.p - state.p).sum() < 0.1 * moved.sum()
    along_x = s2[:, None, None] * np.diag([1e4, 1.0, 1.0])
    aniso, _ = reference.correct(state, np.arange(5), y, SETTINGS, along_x)
    moved_aniso = np.abs(aniso.p - state.p).sum(axis=0)
    assert moved_aniso[0] < 0.1 * moved[0]  # x: loose, barely moved
    assert moved_aniso[1] > 0.5 * moved[1]  # y: as tight as before


# -- the camera-IMU rotation (inekf.extrinsic_rotation) --------------------------------

EXTRINSIC = dataclasses.replace(SETTINGS, extrinsic_rotation=0.1)
#: the true correction of the tests: 3 degrees about a horizontal axis (a tilt)
TRUE_C = so3.exp(np.radians(3.0) * np.array([0.6, 0.8, 0.0]))


def _rotated_log(sc: Figure8Scenario) -> list[ImuSample | LandmarkFrame]:
    """The figure eight seen by a sensor rotated by ``TRUE_C``: ``y = C^T R^T (p - x)``."""
    out: list[ImuSample | LandmarkFrame] = []
    for e in simulate(sc).events():
        if isinstance(e, LandmarkFrame):
            out.append(dataclasses.replace(e, positions=e.positions @ TRUE_C))
        elif isinstance(e, ImuSample):
            out.append(e)
    return out


def test_extrinsic_rotation_converges_to_the_true_one() -> None:
    """A 20-s figure eight from the identity start, 3 degrees of camera-IMU rotation:
    the estimate within 0.4 deg of it (measured 0.13 deg, sigmas 0.2-0.9 deg), the tilt
    of the last 10 s below 0.5 deg (the plain filter: 2.9 deg)."""
    sc = Figure8Scenario(duration=20.0, seed=4)
    est = InekfBlockEstimator(EXTRINSIC, InitialEstimate())
    tilt = []
    for block in blocks_of(_rotated_log(sc), 2048):
        result = est.run(block)
        for j in range(0, len(block.imu_stamps), 10):
            tr = figure8_truth(sc, (int(block.imu_stamps[j]) - sc.start_ns) * 1e-9)
            tilt.append(tilt_deg(result.imu_R[j], tr.R, D))
    s = est.state()
    assert s.C is not None
    error = np.degrees(np.linalg.norm(so3.log(s.C @ TRUE_C.T)))
    assert error < 0.4
    sigma = np.degrees(np.sqrt(np.diag(s.P[15:18, 15:18])))
    assert np.all(sigma < 1.5)
    late = np.array(tilt[len(tilt) // 2 :])
    assert float(np.sqrt(np.mean(late**2))) < 0.5


def test_a_vanishing_extrinsic_prior_is_the_plain_filter() -> None:
    """With ``extrinsic_rotation`` -> 0 the filter is the plain one (1e-9)."""
    sc = Figure8Scenario(duration=4.0, seed=5)
    events = [e for e in simulate(sc).events() if isinstance(e, ImuSample | LandmarkFrame)]
    start = events[0].stamp_ns
    plain = _run(events, reference.initial_state(start, SETTINGS))
    tiny = dataclasses.replace(SETTINGS, extrinsic_rotation=1e-12)
    state = _run(events, reference.initial_state(start, tiny), tiny)[-1]
    a = plain[-1]
    assert state.C is not None
    assert state.base == 18
    for name in ("R", "v", "x", "b_g", "b_a", "p"):
        np.testing.assert_allclose(getattr(state, name), getattr(a, name), rtol=0, atol=1e-9)
    keep = np.r_[0:15, 18 : state.P.shape[0]]
    scale = float(np.abs(a.P).max())
    np.testing.assert_allclose(state.P[np.ix_(keep, keep)], a.P, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(state.C, np.eye(3), rtol=0, atol=1e-12)


def test_covariance_with_the_extrinsic_stays_symmetric_positive_definite() -> None:
    sc = Figure8Scenario(duration=6.0, seed=5)
    events = _rotated_log(sc)
    held: ImuSample | None = None
    state = reference.initial_state(events[0].stamp_ns, EXTRINSIC)
    frames = 0
    for e in events:
        if isinstance(e, ImuSample):
            if held is not None:
                state = reference.propagate(state, held.gyro, held.accel, e.stamp_ns, EXTRINSIC)
            held = e
            continue
        if held is None:
            continue
        state = reference.propagate(state, held.gyro, held.accel, e.stamp_ns, EXTRINSIC)
        state, _ = reference.correct(state, e.ids, e.positions, EXTRINSIC)
        frames += 1
        assert state.P.shape == (18 + 3 * len(state.ids),) * 2
        np.testing.assert_array_equal(state.P, state.P.T)
        assert float(np.linalg.eigvalsh(state.P).min()) > 0.0
    assert frames > 100
    assert state.C is not None
    np.testing.assert_allclose(state.C.T @ state.C, np.eye(3), atol=1e-12)
