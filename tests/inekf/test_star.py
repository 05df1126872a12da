"""The star-covariance filter (the observer's gains from information) against the dense
invariant EKF, and its own properties."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.errors import ConfigError
from lislam_cli.inekf import filter as dense
from lislam_cli.inekf import star
from lislam_cli.observer.gains import ROS_GRAVITY

Array = NDArray[np.float64]

SETTINGS = star.StarSettings(dense.InekfSettings(gravity=ROS_GRAVITY))


def _inputs(k: int, rng: np.random.Generator) -> tuple[Array, Array]:
    gyro = 0.3 * np.sin(0.01 * k + np.arange(3)) + 0.01 * rng.standard_normal(3)
    accel = -ROS_GRAVITY.vector + 0.5 * np.cos(0.02 * k + np.arange(3))
    return gyro, accel


def _run_both(
    landmarks: Array, seen: list[list[int]], seed: int = 0
) -> tuple[dense.InekfState, star.StarState]:
    """Both filters over the same inputs; frame ``f`` (every 10th sample) sees ``seen[f]``."""
    rng = np.random.default_rng(seed)
    d = dense.initial_state(0, SETTINGS.noise, so3.exp(np.array([0.1, -0.2, 0.3])))
    s = star.from_dense(d)
    for k in range(1, 10 * len(seen) + 1):
        gyro, accel = _inputs(k, rng)
        stamp = k * 5_000_000
        d = dense.propagate(d, gyro, accel, stamp, SETTINGS.noise)
        s = star.propagate(s, gyro, accel, stamp, SETTINGS)
        if k % 10 == 0 and seen[k // 10 - 1]:
            ids = np.array(seen[k // 10 - 1], dtype=np.int64)
            y = (landmarks[ids] - np.array([0.1, 0.0, 0.2])) @ so3.exp(np.array([0.0, 0.1, 0.0]))
            y = y + 0.02 * rng.standard_normal(y.shape)
            d, _ = dense.correct(d, ids, y, SETTINGS.noise)
            s, _ = star.correct(s, ids, y, SETTINGS)
    return d, s


def _close(d: dense.InekfState, s: star.StarState, tol: float = 1e-9) -> None:
    sd = star.to_dense(s)
    for a, b in ((d.R, sd.R), (d.v, sd.v), (d.x, sd.x), (d.b_g, sd.b_g), (d.b_a, sd.b_a),
                 (d.p, sd.p), (d.P, sd.P)):  # fmt: skip
        np.testing.assert_allclose(b, a, rtol=tol, atol=tol * max(1.0, float(np.abs(a).max())))


def test_equals_the_dense_filter_with_a_single_landmark() -> None:
    landmarks = np.array([[2.0, 1.0, 0.5]])
    seen = [[0] if f % 3 != 2 else [] for f in range(40)]  # with gaps
    d, s = _run_both(landmarks, seen)
    _close(d, s)


def test_equals_the_dense_filter_when_a_landmark_is_mapped() -> None:
    """Landmark 0 mapped and seen (alone: exact), then landmark 1 mapped."""
    landmarks = np.array([[2.0, 1.0, 0.5], [-1.0, 3.0, 1.0]])
    d, s = _run_both(landmarks, [[0], [0], [0]])
    _close(d, s)
    # landmark 1 added: its cross block with landmark 0 is F P_r0 in the dense filter,
    # which is the tree's C_0^T P^-1 C_1 (e_1 depends on the robot alone)
    d, s = _run_both(landmarks, [[0], [0], [0], [1]])
    assert np.abs(d.P[15:18, 18:]).max() > 1e-3
    _close(d, s)


def test_equals_the_dense_filter_one_detection_at_a_time_while_the_joint_is_a_tree() -> None:
    """Landmarks mapped in one frame are conditionally independent given the robot; with
    no propagation between, the dense filter's detections one at a time keep it so."""
    rng = np.random.default_rng(1)
    landmarks = rng.uniform(-3.0, 3.0, (4, 3))
    d = dense.initial_state(0, SETTINGS.noise, so3.exp(np.array([0.1, -0.2, 0.3])))
    d = dense.propagate(d, np.array([0.1, 0.2, 0.3]), -ROS_GRAVITY.vector + 0.3, 50_000_000,
                        SETTINGS.noise)  # fmt: skip
    ids = np.arange(4)
    d, _ = dense.correct(d, ids, landmarks + 0.01 * rng.standard_normal((4, 3)), SETTINGS.noise)
    s = star.from_dense(d)
    for k in (0, 2, 1, 3, 0):
        y = landmarks[k : k + 1] + 0.01 * rng.standard_normal((1, 3))
        d, _ = dense.correct(d, ids[k : k + 1], y, SETTINGS.noise)
        s, _ = star.correct(s, ids[k : k + 1], y, SETTINGS)
        _close(d, s)


def test_covariance_stays_symmetric_and_every_joint_block_positive() -> None:
    rng = np.random.default_rng(3)
    landmarks = rng.uniform(-4, 4, (8, 3))
    seen = [sorted(rng.choice(8, size=4, replace=False).tolist()) for _ in range(60)]
    _, s = _run_both(landmarks, seen, seed=3)
    np.testing.assert_array_equal(s.P, s.P.T)
    assert np.linalg.eigvalsh(s.P).min() > 0.0
    for j in range(len(s.ids)):
        joint = np.block([[s.P, s.cross(j)], [s.cross(j).T, s.D[j]]])
        np.testing.assert_allclose(joint, joint.T, atol=1e-12)
        assert np.linalg.eigvalsh(joint).min() > -1e-12


def test_flushing_does_not_change_the_covariance() -> None:
    rng = np.random.default_rng(5)
    landmarks = rng.uniform(-4, 4, (6, 3))
    seen = [[0, 1, 2, 3, 4, 5]] + [[int(rng.integers(6))] for _ in range(30)]
    _, s = _run_both(landmarks, seen, seed=5)
    flushed = star.from_dense(star.to_dense(s))
    np.testing.assert_allclose(star.to_dense(flushed).P, star.to_dense(s).P, atol=1e-12)


@pytest.mark.slow  # 24,000 steps of the reference filter (test-time budget, issue 14); CI runs it
def test_a_still_robot_seeing_known_landmarks_does_not_drift() -> None:
    """At rest (true input: gravity only) with biased inputs, landmarks seen for a long
    time: the position error stays below 1 cm per minute."""
    rng = np.random.default_rng(7)
    g = ROS_GRAVITY.vector
    landmarks = rng.uniform(-3, 3, (5, 3)) + np.array([0.0, 0.0, 1.0])
    b_g, b_a = np.array([0.01, -0.005, 0.008]), np.array([0.1, -0.05, 0.08])
    s = star.initial_state(0, SETTINGS)
    positions = []
    for k in range(1, 200 * 120 + 1):
        stamp = k * 5_000_000
        gyro = b_g + 1e-3 * rng.standard_normal(3)
        accel = -g + b_a + 1e-2 * rng.standard_normal(3)
        s = star.propagate(s, gyro, accel, stamp, SETTINGS)
        if k % 10 == 0:
            y = landmarks + 0.01 * rng.standard_normal((5, 3))
            s, _ = star.correct(s, np.arange(5), y, SETTINGS)
        if k % 200 == 0:
            positions.append(s.x.copy())
    late = np.array(positions[60:])  # the second minute
    drift = np.linalg.norm(late[-1] - late[0])
    assert drift < 0.01
    # at rest the horizontal accelerometer bias is not observable (it is a tilt): only
    # the vertical one and the gyro bias are checked
    assert abs(s.b_a[2] - b_a[2]) < 0.02
    np.testing.assert_allclose(s.b_g, b_g, atol=1e-3)


def test_the_gate_rejects_an_outlier() -> None:
    gated = star.StarSettings(gate=0.9999)
    s = star.initial_state(0, gated)
    s, _ = star.correct(s, np.array([1]), np.array([[1.0, 0.0, 0.0]]), gated)
    s = star.propagate(s, np.zeros(3), -ROS_GRAVITY.vector, 50_000_000, gated)
    after, c = star.correct(s, np.array([1]), np.array([[40.0, 0.0, 0.0]]), gated)
    np.testing.assert_array_equal(after.x, s.x)
    assert np.linalg.norm(c.innovations) > 30.0


def test_chi2_quantile_and_settings() -> None:
    assert star.chi2_3(0.95) == pytest.approx(7.814727903, rel=1e-8)
    assert star.chi2_3(0.9999) == pytest.approx(21.10751347, rel=1e-7)
    with pytest.raises(ConfigError, match=r"information\.gate"):
        star.StarSettings(gate=0.0)


@pytest.mark.parametrize("seed", range(5))
def test_isotropic_information_gives_the_observers_scalar_translational_gains(seed: int) -> None:
    """With the attitude and biases known (variances ~0) and the translational covariance
    isotropic (``a I``, ``b I``, cross ``c I``; landmark ``C = (c_v I, c_x I)``, ``D = d I``),
    ``S = s I`` and the Kalman corrections are the paper's structure, scalars times the
    innovation ``r = R^ y - (p^ - x^)``: ``dv = -(c - c_v)/s r``, ``dx = -(b - c_x)/s r``,
    ``dp = (d - c_x)/s r`` (the observer's ``-k_v h``, ``-k_x h``, ``k_p h``)."""
    rng = np.random.default_rng(seed)
    a, b, d = rng.uniform(0.5, 2.0, 3)
    c, c_v, c_x = rng.uniform(-0.3, 0.3, 3)
    tiny = 1e-14
    P = np.eye(15) * tiny
    P[3:6, 3:6], P[6:9, 6:9] = a * np.eye(3), b * np.eye(3)
    P[3:6, 6:9] = P[6:9, 3:6] = c * np.eye(3)
    C = np.zeros((1, 15, 3))
    C[0, 3:6], C[0, 6:9] = c_v * np.eye(3), c_x * np.eye(3)
    R = so3.exp(rng.normal(size=3))
    x, p = rng.normal(size=3), rng.normal(size=(1, 3))
    s0 = star.StarState(0, R, rng.normal(size=3), x, np.zeros(3), np.zeros(3),
                        np.array([7]), p, P, C, d * np.eye(3)[None], np.eye(15))  # fmt: skip
    y = (p[0] - x) @ R + 0.1 * rng.normal(size=3)
    s1, corr = star.correct(s0, np.array([7]), y[None], SETTINGS)
    r = R @ y - (p[0] - x)
    np.testing.assert_allclose(corr.innovations[0], r, rtol=1e-12)
    s = b - 2.0 * c_x + d + SETTINGS.noise.landmark**2
    np.testing.assert_allclose(s1.v - s0.v, -(c - c_v) / s * r, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(s1.x - s0.x, -(b - c_x) / s * r, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(s1.p[0] - p[0], (d - c_x) / s * r, rtol=1e-6, atol=1e-9)
