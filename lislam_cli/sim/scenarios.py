"""Scenario simulators: the paper's Section 5 and a richer figure-eight flight.

A simulator yields events (``core/events.py``) in stamp order: IMU samples, landmark frames
(``y_i = R^T (p_i - x)`` of eq. (3) plus noise, in the body frame), ground-truth poses and
velocities. The true map is returned separately. Everything is deterministic: the only
randomness comes from ``numpy.random.default_rng(seed)``; the values written do not depend
on the CPU either (sin, cos from the C library, products by ``core.exact``, never BLAS).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import exact, so3
from lislam_cli.core.events import (
    Event,
    GroundTruthPose,
    GroundTruthVelocity,
    ImuSample,
    LandmarkFrame,
    LandmarkMap,
)
from lislam_cli.errors import ConfigError
from lislam_cli.observer.gains import PAPER_GRAVITY, ROS_GRAVITY, Gravity

__all__ = [
    "Event",
    "Figure8Scenario",
    "PaperScenario",
    "Simulation",
    "TruthSample",
    "camera_pan_rotation",
    "camera_visible",
    "figure8_from_mapping",
    "figure8_truth",
    "simulate",
]

Array = NDArray[np.float64]

DEFAULT_START_NS = 1_700_000_000 * 10**9  # 2023-11-14T22:13:20Z: a fixed, non-zero epoch

# Optical frame of a forward-looking camera: z_c = x_b, x_c = -y_b, y_c = -z_b.
FORWARD_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class TruthSample:
    """The true state and the exact IMU input at one instant."""

    R: Array
    v: Array
    x: Array
    gyro: Array
    accel: Array


@dataclass(frozen=True)
class PaperScenario:
    """Section 5: a circle of radius 1 m at height 1 m, five landmarks, 500 Hz, 10 s."""

    duration: float = 10.0
    rate: float = 500.0
    start_ns: int = DEFAULT_START_NS
    gravity: Gravity = PAPER_GRAVITY

    @property
    def landmarks(self) -> Array:
        return np.array(
            [
                [0.5, 0.5, 0.0],
                [0.5, -0.5, 0.0],
                [-1.0, 0.5, 0.0],
                [1.0, 1.0, 0.0],
                [-1.2, -1.2, 0.0],
            ]
        )


@dataclass(frozen=True)
class Figure8Scenario:
    """A figure-eight flight in a room with landmarks on the walls and the floor.

    Gravity is ROS's (z up). The camera looks along the body x axis; a landmark is seen
    when it lies inside the field of view and range. Noise levels are per-sample standard
    deviations; biases are constant and added to the IMU samples.
    """

    duration: float = 30.0
    imu_rate: float = 200.0
    frame_rate: float = 20.0
    seed: int = 0
    n_landmarks: int = 30
    room: tuple[float, float, float] = (12.0, 10.0, 3.5)  # size x, y, z [m]
    loop_period: float = 20.0  # [s] one figure eight
    amplitude: tuple[float, float, float] = (3.0, 2.0, 0.3)  # [m]
    height: float = 1.5  # [m]
    roll_amplitude: float = 0.15  # [rad]
    pitch_amplitude: float = 0.10  # [rad]
    fov: float = 100.0  # [deg] full cone angle of the camera
    max_range: float = 8.0  # [m]
    camera_offset: tuple[float, float, float] = (0.1, 0.0, 0.0)  # camera in body [m]
    camera_pan: float = 0.0  # [deg] amplitude of a pan joint about body z (0: fixed camera)
    camera_pan_rate: float = 0.2  # [Hz] the pan's frequency (theta = pan sin(2 pi f t))
    camera_pan_tf_rate: float = 30.0  # [Hz] the joint's /tf rate in a written log
    frame_jitter: float = 0.0  # [s] frame stamps shifted uniformly in +-frame_jitter
    gyro_noise: float = 0.005  # [rad/s]
    accel_noise: float = 0.05  # [m/s^2]
    landmark_noise: float = 0.01  # [m]
    gyro_bias: tuple[float, float, float] = (0.003, -0.002, 0.001)  # [rad/s]
    accel_bias: tuple[float, float, float] = (0.03, -0.02, 0.05)  # [m/s^2]
    start_ns: int = DEFAULT_START_NS
    gravity: Gravity = field(default=ROS_GRAVITY)

    def __post_init__(self) -> None:
        positive = {
            "duration": self.duration,
            "imu_rate": self.imu_rate,
            "frame_rate": self.frame_rate,
            "loop_period": self.loop_period,
            "max_range": self.max_range,
            "fov": self.fov,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"scenario {name} must be > 0, got {value!r}")
        if not 0.0 <= self.frame_jitter < 0.5 / self.frame_rate:
            raise ConfigError("scenario frame_jitter must be in [0, half the frame period)")
        if self.n_landmarks < 1:
            raise ConfigError(f"scenario n_landmarks must be >= 1, got {self.n_landmarks}")
        for name in ("gyro_noise", "accel_noise", "landmark_noise"):
            if getattr(self, name) < 0.0:
                raise ConfigError(f"scenario {name} must be >= 0")
        if not 0.0 <= self.camera_pan < 180.0:
            raise ConfigError(f"scenario camera_pan must be in [0, 180) deg, got {self.camera_pan}")
        for name in ("camera_pan_rate", "camera_pan_tf_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"scenario {name} must be > 0, got {value!r}")


@dataclass(frozen=True)
class Simulation:
    """A simulated log: its true map and a re-iterable stream of events."""

    scenario: PaperScenario | Figure8Scenario
    true_map: LandmarkMap

    def events(self) -> Iterator[Event]:
        if isinstance(self.scenario, PaperScenario):
            return _paper_events(self.scenario, self.true_map)
        return _figure8_events(self.scenario, self.true_map)


def figure8_from_mapping(data: Mapping[str, Any], base: Figure8Scenario) -> Figure8Scenario:
    """``base`` with the fields of a parsed YAML mapping (``lislam simulate --scenario``).

    Every field of :class:`Figure8Scenario` but ``gravity`` may be set; unknown keys and
    values of the wrong type are ``ConfigError`` naming the key.
    """
    fields = {f.name: f for f in dataclasses.fields(Figure8Scenario) if f.name != "gravity"}
    values: dict[str, Any] = {}
    for key, raw in data.items():
        if key not in fields:
            raise ConfigError(
                f"unknown scenario key {key!r} (allowed: {', '.join(sorted(fields))})"
            )
        default = getattr(base, key)
        if isinstance(default, tuple):
            if not isinstance(raw, list | tuple) or len(raw) != len(default):
                raise ConfigError(f"scenario key {key} must be a list of {len(default)} numbers")
            values[key] = tuple(_scenario_number(key, v) for v in raw)
        elif isinstance(default, int):
            if isinstance(raw, bool) or not isinstance(raw, int):
                raise ConfigError(f"scenario key {key} must be an integer, got {raw!r}")
            values[key] = raw
        else:
            values[key] = _scenario_number(key, raw)
    return dataclasses.replace(base, **values)


def _scenario_number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"scenario key {key} must hold finite numbers, got {value!r}")
    return float(value)


def simulate(scenario: PaperScenario | Figure8Scenario) -> Simulation:
    """Build the simulation of a scenario (events are generated lazily)."""
    if isinstance(scenario, PaperScenario):
        positions = scenario.landmarks
    else:
        positions = _room_landmarks(scenario)
    ids = np.arange(1, len(positions) + 1, dtype=np.int64)
    return Simulation(scenario, LandmarkMap(scenario.start_ns, ids, positions, "world"))


def _stamps(start_ns: int, rate: float, duration: float) -> Iterator[tuple[int, float]]:
    """Stamps ``start + k/rate`` for ``k = 0 .. round(duration*rate)`` (integer ns)."""
    count = round(duration * rate)
    for k in range(count + 1):
        offset = round(k * 1e9 / rate)
        yield start_ns + offset, offset * 1e-9


def paper_truth(t: float, g: float) -> TruthSample:
    """Section 5: ``R = exp(t e3^x)``, ``x = (cos t, sin t, 1)``, inputs constant."""
    c, s = math.cos(t), math.sin(t)
    return TruthSample(
        R=np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]),
        v=np.array([-s, c, 0.0]),
        x=np.array([c, s, 1.0]),
        gyro=np.array([0.0, 0.0, 1.0]),
        accel=np.array([-1.0, 0.0, -g]),
    )


def _truth_events(stamp: int, truth: TruthSample, imu: ImuSample) -> Iterator[Event]:
    yield imu
    yield GroundTruthPose(stamp, truth.R, truth.x, "world")
    yield GroundTruthVelocity(stamp, truth.v, "world")


def _paper_events(sc: PaperScenario, true_map: LandmarkMap) -> Iterator[Event]:
    if sc.gravity != PAPER_GRAVITY:
        raise ConfigError("the paper scenario is defined for gravity g e3 (z down)")
    for stamp, t in _stamps(sc.start_ns, sc.rate, sc.duration):
        truth = paper_truth(t, sc.gravity.magnitude)
        yield from _truth_events(stamp, truth, ImuSample(stamp, truth.gyro, truth.accel, "imu"))
        y = exact.matmul(true_map.positions - truth.x, truth.R)
        yield LandmarkFrame(stamp, true_map.ids, y, "imu")


def _room_landmarks(sc: Figure8Scenario) -> Array:
    """Landmarks on the four walls (80 %) and the floor (20 %), seeded by ``sc.seed``."""
    rng = np.random.default_rng([sc.seed, 1])
    lx, ly, lz = (0.5 * sc.room[0], 0.5 * sc.room[1], sc.room[2])
    out = np.empty((sc.n_landmarks, 3))
    for k in range(sc.n_landmarks):
        surface = k % 5
        u, w = rng.uniform(-1.0, 1.0), rng.uniform(0.1, 0.9)
        if surface == 0:
            out[k] = (lx, u * ly, w * lz)
        elif surface == 1:
            out[k] = (-lx, u * ly, w * lz)
        elif surface == 2:
            out[k] = (u * lx, ly, w * lz)
        elif surface == 3:
            out[k] = (u * lx, -ly, w * lz)
        else:
            out[k] = (u * lx * 0.9, rng.uniform(-0.9, 0.9) * ly, 0.0)
    return out


def figure8_truth(sc: Figure8Scenario, t: float) -> TruthSample:
    """The figure-eight flight at time ``t`` with its exact (noise-free) IMU input.

    Position ``(A sin wt, B sin 2wt, h + C sin(wt + 1))``; yaw along the horizontal
    velocity, roll and pitch oscillating; ``Omega`` from the roll-pitch-yaw rates and
    ``a = R^T (x'' - g)`` (eq. (2)).
    """
    w = 2.0 * math.pi / sc.loop_period
    ax, ay, az = sc.amplitude
    x = np.array(
        [ax * math.sin(w * t), ay * math.sin(2 * w * t), sc.height + az * math.sin(w * t + 1)]
    )
    v = np.array(
        [ax * w * math.cos(w * t), 2 * ay * w * math.cos(2 * w * t), az * w * math.cos(w * t + 1)]
    )
    acc = np.array(
        [
            -ax * w * w * math.sin(w * t),
            -4 * ay * w * w * math.sin(2 * w * t),
            -az * w * w * math.sin(w * t + 1),
        ]
    )
    yaw = math.atan2(v[1], v[0])
    yaw_rate = (v[0] * acc[1] - v[1] * acc[0]) / (v[0] ** 2 + v[1] ** 2)
    roll = sc.roll_amplitude * math.sin(1.3 * w * t)
    roll_rate = sc.roll_amplitude * 1.3 * w * math.cos(1.3 * w * t)
    pitch = sc.pitch_amplitude * math.sin(0.7 * w * t + 1.0)
    pitch_rate = sc.pitch_amplitude * 0.7 * w * math.cos(0.7 * w * t + 1.0)
    R = so3.from_rpy(roll, pitch, yaw)
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    gyro = np.array(
        [
            roll_rate - yaw_rate * sp,
            pitch_rate * cr + yaw_rate * cp * sr,
            -pitch_rate * sr + yaw_rate * cp * cr,
        ]
    )
    accel = exact.matmul(R.T, acc - sc.gravity.vector)
    return TruthSample(R=R, v=v, x=x, gyro=gyro, accel=accel)


def camera_pan_rotation(sc: Figure8Scenario, t: float) -> Array:
    """The pan joint's rotation at ``t`` [s from the start]: about body z by
    ``camera_pan sin(2 pi camera_pan_rate t)``."""
    theta = math.radians(sc.camera_pan) * math.sin(2.0 * math.pi * sc.camera_pan_rate * t)
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def camera_visible(sc: Figure8Scenario, y_body: Array, t: float = 0.0) -> NDArray[np.bool_]:
    """Which body-frame landmark positions lie in the camera's field of view and range
    (at ``t`` [s], for a panning camera)."""
    axes = FORWARD_CAMERA
    if sc.camera_pan != 0.0:
        axes = exact.matmul(camera_pan_rotation(sc, t), FORWARD_CAMERA)
    c = exact.matmul(y_body - np.asarray(sc.camera_offset), axes)
    dist = np.sqrt(c[:, 0] * c[:, 0] + c[:, 1] * c[:, 1] + c[:, 2] * c[:, 2])  # not BLAS
    cos_half = math.cos(math.radians(0.5 * sc.fov))
    with np.errstate(invalid="ignore", divide="ignore"):
        inside = c[:, 2] > cos_half * dist
    return np.asarray(inside & (dist < sc.max_range) & (dist > 0.1), dtype=np.bool_)


def _figure8_events(sc: Figure8Scenario, true_map: LandmarkMap) -> Iterator[Event]:
    rng = np.random.default_rng([sc.seed, 2])
    b_g, b_a = np.asarray(sc.gyro_bias), np.asarray(sc.accel_bias)
    frame_stamps = _jittered(sc, _stamps(sc.start_ns, sc.frame_rate, sc.duration))
    next_frame = next(frame_stamps, None)
    for stamp, t in _stamps(sc.start_ns, sc.imu_rate, sc.duration):
        # frames strictly before this IMU stamp come first; equal stamps after the IMU
        while next_frame is not None and next_frame[0] < stamp:
            yield _figure8_frame(sc, true_map, next_frame, rng)
            next_frame = next(frame_stamps, None)
        truth = figure8_truth(sc, t)
        imu = ImuSample(
            stamp,
            truth.gyro + b_g + sc.gyro_noise * rng.standard_normal(3),
            truth.accel + b_a + sc.accel_noise * rng.standard_normal(3),
            "imu",
        )
        yield from _truth_events(stamp, truth, imu)
        if next_frame is not None and next_frame[0] == stamp:
            yield _figure8_frame(sc, true_map, next_frame, rng)
            next_frame = next(frame_stamps, None)


def _jittered(
    sc: Figure8Scenario, stamps: Iterator[tuple[int, float]]
) -> Iterator[tuple[int, float]]:
    """Shift each stamp by a uniform offset in ``+-frame_jitter`` (own seeded stream)."""
    if sc.frame_jitter == 0.0:
        yield from stamps
        return
    rng = np.random.default_rng([sc.seed, 3])
    for stamp, _ in stamps:
        shift = round(rng.uniform(-sc.frame_jitter, sc.frame_jitter) * 1e9)
        jittered = max(sc.start_ns, stamp + shift)
        yield jittered, (jittered - sc.start_ns) * 1e-9


def _figure8_frame(
    sc: Figure8Scenario,
    true_map: LandmarkMap,
    stamp_t: tuple[int, float],
    rng: np.random.Generator,
) -> LandmarkFrame:
    stamp, t = stamp_t
    truth = figure8_truth(sc, t)
    y = exact.matmul(true_map.positions - truth.x, truth.R)
    seen = camera_visible(sc, y, t)
    noisy = y[seen] + sc.landmark_noise * rng.standard_normal((int(seen.sum()), 3))
    return LandmarkFrame(stamp, true_map.ids[seen], noisy, "imu")
