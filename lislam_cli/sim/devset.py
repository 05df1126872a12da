"""The development set's simulated cases (issue 15): flights, a car, a blackout, a rest, a
camera-IMU rotation error.

A :class:`DevScenario` is a smooth trajectory, a landmark layout, a landmark sensor and an
IMU model. The trajectory is a base path ``f(tau)`` (a sum of sinusoids per axis plus a
constant velocity) with roll, pitch and yaw as sums of sinusoids (yaw optionally along the
horizontal velocity), evaluated at a warped time ``tau(t)``: ``tau' = 1 - h(t)`` with
``h`` a smooth (cosine-ramped) bump that is 1 over each rest, so the body stops exactly
(``v = 0``, ``Omega = 0``) and starts again. Everything is analytic: the IMU input is
``Omega`` from the roll-pitch-yaw rates and ``a = R^T (x'' - g)`` (eq. (2)), then moved to
the IMU frame by the mounting rotation (``mount``: the IMU frame in the body frame; a
z-down or upside-down IMU is ``rot_x(pi)``, so the identity start is 180 degrees off).

IMU noise is white with the stated densities (per-sample ``sigma = density * sqrt(rate)``)
and the biases start at ``*_bias`` and follow random walks of the stated densities
(per-sample step ``density * sqrt(dt)``). Landmark detections are ``y = R^T (p - x)`` of
eq. (3) in the sensor frame of the *true* extrinsic (``/tf_static`` claims ``sensor_rotation``,
the detections are made with ``sensor_rotation @ exp(rotation_error)``), inside a cone of
``fov`` about the sensor's ``view_axis`` and within ``max_range``, with per-axis Gaussian
noise ``sigma0 (1 + (d / d0)^2)`` at range ``d`` (``noise_range = d0``; ``None``: constant
``sigma0``). Frames inside a blackout are published with no detection. Deterministic by
``seed``: every random stream is ``numpy.random.default_rng([seed, k])``.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.core.events import (
    Event,
    GroundTruthPose,
    GroundTruthVelocity,
    ImuSample,
    LandmarkFrame,
    LandmarkMap,
)
from lislam_cli.core.frames import StaticTransform, Transform, frame_to
from lislam_cli.core.noise import range_sigma
from lislam_cli.errors import ConfigError
from lislam_cli.observer.gains import ROS_GRAVITY
from lislam_cli.sim.scenarios import DEFAULT_START_NS, FORWARD_CAMERA

__all__ = [
    "CASES",
    "HOLDOUT_CASES",
    "DevScenario",
    "DevSimulation",
    "DevTruth",
    "ImuModel",
    "Wave",
    "dev_case",
    "dev_truth",
    "simulate_dev",
]

Array = NDArray[np.float64]
IdArray = NDArray[np.int64]

Wave = tuple[float, float, float]
"""One sinusoid ``amplitude * sin(omega * tau + phase)``: (amplitude, omega [rad/s], phase)."""

_X_PI = (math.pi, 0.0, 0.0)  # rot_x(pi) as a rotation vector: z-down / upside down


@dataclass(frozen=True)
class ImuModel:
    """An IMU's rate, noise densities, bias random walks and initial biases.

    Units as on a datasheet: white noise [rad/s/sqrt(Hz)], [m/s^2/sqrt(Hz)]; bias random
    walk [rad/s^2/sqrt(Hz)], [m/s^3/sqrt(Hz)]; biases [rad/s], [m/s^2]; ``mount`` is the
    rotation vector [rad] of the IMU frame in the body frame.
    """

    rate: float = 200.0
    gyro_noise_density: float = 1.7e-4
    accel_noise_density: float = 2.0e-3
    gyro_random_walk: float = 1.9e-5
    accel_random_walk: float = 3.0e-3
    gyro_bias: tuple[float, float, float] = (0.02, -0.01, 0.015)
    accel_bias: tuple[float, float, float] = (0.1, -0.08, 0.05)
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class DevScenario:
    """One simulated case of the development set (see the module docstring)."""

    name: str
    duration: float
    seed: int = 0
    imu: ImuModel = ImuModel()
    # the base path f(tau): centre + velocity * tau + sum of waves, per axis
    centre: tuple[float, float, float] = (0.0, 0.0, 1.5)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    path_x: tuple[Wave, ...] = ()
    path_y: tuple[Wave, ...] = ()
    path_z: tuple[Wave, ...] = ()
    roll: tuple[Wave, ...] = ()
    pitch: tuple[Wave, ...] = ()
    yaw: tuple[Wave, ...] = ()
    heading: bool = True  # yaw along the horizontal velocity of the base path, plus ``yaw``
    rests: tuple[tuple[float, float], ...] = ()  # [start, end] [s]: still (ramps inside)
    ramp: float = 2.0  # [s] length of the smooth stop and start of a rest
    # landmarks: "room" (walls 80 %, floor 20 % of a box) or "road" (both sides of the path)
    layout: str = "room"
    n_landmarks: int = 40
    room: tuple[float, float, float] = (12.0, 10.0, 3.5)  # size x, y, z [m], centred at 0
    road_spacing: float = 9.0  # [m] along the path, on each side
    road_offset: tuple[float, float] = (3.0, 9.0)  # lateral distance range [m]
    road_height: tuple[float, float] = (0.2, 4.0)  # [m] above the path
    # the landmark sensor
    frame_rate: float = 20.0
    sensor_rotation: tuple[tuple[float, float, float], ...] = tuple(
        (float(r[0]), float(r[1]), float(r[2])) for r in FORWARD_CAMERA
    )  # the sensor in the IMU frame, as /tf_static claims it
    sensor_offset: tuple[float, float, float] = (0.1, 0.0, 0.0)  # [m] in the IMU frame
    view_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)  # in the sensor frame
    fov: float = 100.0  # [deg] full cone
    max_range: float = 8.0  # [m]
    landmark_noise: float = 0.01  # [m] per axis at zero range (sigma0)
    noise_range: float | None = None  # [m] d0 of sigma0 (1 + (d/d0)^2); None: constant
    rotation_error: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [rad] true vs claimed
    blackouts: tuple[tuple[float, float], ...] = ()  # [start, end] [s]: nothing detected
    start_ns: int = DEFAULT_START_NS

    def __post_init__(self) -> None:
        for key, value in (
            ("duration", self.duration),
            ("frame_rate", self.frame_rate),
            ("max_range", self.max_range),
            ("imu.rate", self.imu.rate),
        ):
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"scenario {self.name}: {key} must be > 0, got {value!r}")
        if self.layout not in ("room", "road"):
            raise ConfigError(f"scenario {self.name}: layout must be room or road")
        if not 0.0 < self.fov < 360.0:
            raise ConfigError(f"scenario {self.name}: fov must be in (0, 360) degrees")
        for a, b in self.rests:
            if not (a >= 0.0 and a + 2.0 * self.ramp <= b):
                raise ConfigError(f"scenario {self.name}: a rest needs start >= 0 and two ramps")
        for a, b in self.blackouts:
            if not 0.0 <= a < b:
                raise ConfigError(f"scenario {self.name}: a blackout needs 0 <= start < end")

    @property
    def mount(self) -> Array:
        return so3.exp(np.asarray(self.imu.mount, dtype=np.float64))

    @property
    def claimed_sensor(self) -> Transform:
        """The sensor in the IMU frame, as the log's ``/tf_static`` says."""
        return Transform.of(self.sensor_rotation, self.sensor_offset)

    @property
    def true_sensor(self) -> Transform:
        """The sensor in the IMU frame the detections are made with."""
        claimed = self.claimed_sensor
        error = so3.exp(np.asarray(self.rotation_error, dtype=np.float64))
        return Transform(claimed.rotation @ error, claimed.translation)


@dataclass(frozen=True, eq=False)
class DevTruth:
    """The true IMU state and exact IMU input at stamps ``t`` [s] (arrays over ``t``)."""

    t: Array
    R: Array  # (n, 3, 3) the IMU frame in the world
    v: Array  # (n, 3) world
    x: Array  # (n, 3)
    gyro: Array  # (n, 3) IMU frame, noise-free
    accel: Array  # (n, 3)


# -- the trajectory ------------------------------------------------------------------------


def _waves(waves: tuple[Wave, ...], tau: Array) -> tuple[Array, Array, Array]:
    """Value and first two derivatives of a sum of sinusoids at ``tau``."""
    f, d1, d2 = np.zeros_like(tau), np.zeros_like(tau), np.zeros_like(tau)
    for amp, w, phase in waves:
        s, c = np.sin(w * tau + phase), np.cos(w * tau + phase)
        f += amp * s
        d1 += amp * w * c
        d2 -= amp * w * w * s
    return f, d1, d2


def _warp(sc: DevScenario, t: Array) -> tuple[Array, Array, Array]:
    """``tau(t)``, ``tau'`` and ``tau''``: time stopped over each rest (cosine ramps)."""
    tau, d1, d2 = t.copy(), np.ones_like(t), np.zeros_like(t)
    r = sc.ramp
    for a, b in sc.rests:
        # h: 0 before a, ramps to 1 over [a, a+r], 1 until b-r, ramps to 0 over [b-r, b]
        u = np.clip(t - a, 0.0, r)
        w = np.clip(t - (b - r), 0.0, r)
        up = 0.5 * (u - (r / math.pi) * np.sin(math.pi * u / r))
        plateau = np.clip(t - (a + r), 0.0, b - a - 2.0 * r)
        down = 0.5 * (w + (r / math.pi) * np.sin(math.pi * w / r))
        tau -= up + plateau + down
        on_up = (t > a) & (t < a + r)
        on_down = (t > b - r) & (t < b)
        inside = (t >= a + r) & (t <= b - r)
        h = np.where(on_up, 0.5 * (1.0 - np.cos(math.pi * u / r)), 0.0)
        h = np.where(on_down, 0.5 * (1.0 + np.cos(math.pi * w / r)), h)
        h = np.where(inside, 1.0, h)
        dh = np.where(on_up, 0.5 * (math.pi / r) * np.sin(math.pi * u / r), 0.0)
        dh = np.where(on_down, -0.5 * (math.pi / r) * np.sin(math.pi * w / r), dh)
        d1 -= h
        d2 -= dh
    return tau, d1, d2


def _rpy_matrices(roll: Array, pitch: Array, yaw: Array) -> Array:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` for arrays of angles: shape ``(n, 3, 3)``."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.empty((len(roll), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -sp, cp * sr, cp * cr
    return R


def _base_path(sc: DevScenario, tau: Array) -> tuple[Array, Array, Array]:
    """``f(tau)``, ``f'`` and ``f''`` of the base path, shape ``(n, 3)`` each."""
    out = [np.zeros((len(tau), 3)) for _ in range(3)]
    for axis, waves in enumerate((sc.path_x, sc.path_y, sc.path_z)):
        f, d1, d2 = _waves(waves, tau)
        out[0][:, axis] = sc.centre[axis] + sc.velocity[axis] * tau + f
        out[1][:, axis] = sc.velocity[axis] + d1
        out[2][:, axis] = d2
    return out[0], out[1], out[2]


def dev_truth(sc: DevScenario, t: Array) -> DevTruth:
    """The true IMU pose, velocity and exact IMU input at times ``t`` [s]."""
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    tau, dtau, ddtau = _warp(sc, t)
    f, f1, f2 = _base_path(sc, tau)
    x = f
    v = f1 * dtau[:, None]
    acc = f2 * (dtau**2)[:, None] + f1 * ddtau[:, None]
    roll, roll_r, _ = _waves(sc.roll, tau)
    pitch, pitch_r, _ = _waves(sc.pitch, tau)
    yaw, yaw_r, _ = _waves(sc.yaw, tau)
    if sc.heading:
        speed2 = f1[:, 0] ** 2 + f1[:, 1] ** 2
        if np.any(speed2 < 1e-12):
            raise ConfigError(f"scenario {sc.name}: heading needs horizontal motion")
        yaw = yaw + np.arctan2(f1[:, 1], f1[:, 0])
        yaw_r = yaw_r + (f1[:, 0] * f2[:, 1] - f1[:, 1] * f2[:, 0]) / speed2
    roll_r, pitch_r, yaw_r = roll_r * dtau, pitch_r * dtau, yaw_r * dtau
    R_body = _rpy_matrices(roll, pitch, yaw)
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    gyro_body = np.stack(
        [
            roll_r - yaw_r * sp,
            pitch_r * cr + yaw_r * cp * sr,
            -pitch_r * sr + yaw_r * cp * cr,
        ],
        axis=1,
    )
    g = ROS_GRAVITY.vector
    accel_body = np.einsum("nji,nj->ni", R_body, acc - g)
    M = sc.mount
    R = R_body @ M
    return DevTruth(t, R, v, x, gyro_body @ M, accel_body @ M)


# -- landmarks ----------------------------------------------------------------------------


def _room_layout(sc: DevScenario) -> Array:
    """Walls (80 %) and floor (20 %) of a box centred on the origin, seeded."""
    rng = np.random.default_rng([sc.seed, 1])
    lx, ly, lz = 0.5 * sc.room[0], 0.5 * sc.room[1], sc.room[2]
    out = np.empty((sc.n_landmarks, 3))
    for k in range(sc.n_landmarks):
        u, w = rng.uniform(-1.0, 1.0), rng.uniform(0.05, 0.95)
        surface = k % 5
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


def _road_layout(sc: DevScenario) -> Array:
    """Landmarks on both sides of the path, every ``road_spacing`` metres, seeded."""
    rng = np.random.default_rng([sc.seed, 1])
    tau = np.arange(-2.0, sc.duration + 5.0, 0.05, dtype=np.float64)
    f, f1, _ = _base_path(sc, tau)
    step = np.linalg.norm(np.diff(f, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(step)])
    out = []
    for s in np.arange(0.0, arc[-1], sc.road_spacing):
        k = int(np.searchsorted(arc, s))
        k = min(k, len(tau) - 1)
        d = f1[k, :2] / np.linalg.norm(f1[k, :2])
        normal = np.array([-d[1], d[0], 0.0])
        for side in (1.0, -1.0):
            lateral = rng.uniform(*sc.road_offset)
            height = rng.uniform(*sc.road_height)
            along = rng.uniform(-0.3, 0.3) * sc.road_spacing
            p = f[k] + side * lateral * normal + along * np.array([d[0], d[1], 0.0])
            p[2] = f[k, 2] - sc.centre[2] + height
            out.append(p)
    return np.array(out, dtype=np.float64).reshape(-1, 3)


# -- the simulation -----------------------------------------------------------------------

SENSOR_FRAME = "sensor"
IMU_FRAME = "imu"
WORLD_FRAME = "world"


@dataclass(frozen=True, eq=False)
class DevSimulation:
    """A development-set log: the true map, the sensor transform, the event stream.

    ``events()`` yields the landmark frames in the sensor frame (as a log holds them, with
    ``static_transforms`` in ``/tf_static``); ``imu_frame_events()`` moves them to the IMU
    frame with the *claimed* transform, as ``lislam run`` does.
    """

    scenario: DevScenario
    true_map: LandmarkMap

    @property
    def static_transforms(self) -> tuple[StaticTransform, ...]:
        return (StaticTransform(IMU_FRAME, SENSOR_FRAME, self.scenario.claimed_sensor),)

    @property
    def imu_stamps(self) -> IdArray:
        return _grid(self.scenario.start_ns, self.scenario.imu.rate, self.scenario.duration)

    @property
    def frame_stamps(self) -> IdArray:
        return _grid(self.scenario.start_ns, self.scenario.frame_rate, self.scenario.duration)

    def truth(self, stamps_ns: IdArray) -> DevTruth:
        """The truth at log stamps (ns)."""
        t = np.asarray((stamps_ns - self.scenario.start_ns) * 1e-9, dtype=np.float64)
        return dev_truth(self.scenario, t)

    def imu(self) -> tuple[IdArray, Array, Array]:
        """The IMU samples: stamps, gyro, accelerometer (noise and drifting biases)."""
        sc, model = self.scenario, self.scenario.imu
        stamps = self.imu_stamps
        truth = self.truth(stamps)
        n = len(stamps)
        rng = np.random.default_rng([sc.seed, 2])
        dt = 1.0 / model.rate
        steps = rng.standard_normal((n, 12))
        b_g = np.asarray(model.gyro_bias) + np.cumsum(
            model.gyro_random_walk * math.sqrt(dt) * steps[:, 6:9], axis=0
        )
        b_a = np.asarray(model.accel_bias) + np.cumsum(
            model.accel_random_walk * math.sqrt(dt) * steps[:, 9:12], axis=0
        )
        sq = math.sqrt(model.rate)
        gyro = truth.gyro + b_g + model.gyro_noise_density * sq * steps[:, 0:3]
        accel = truth.accel + b_a + model.accel_noise_density * sq * steps[:, 3:6]
        return stamps, gyro, accel

    def frames(self) -> Iterator[LandmarkFrame]:
        """Landmark frames in the sensor frame (empty during a blackout)."""
        sc = self.scenario
        stamps = self.frame_stamps
        truth = self.truth(stamps)
        rng = np.random.default_rng([sc.seed, 3])
        sensor = sc.true_sensor
        axis = np.asarray(sc.view_axis, dtype=np.float64)
        axis = axis / np.linalg.norm(axis)
        cos_half = math.cos(math.radians(0.5 * sc.fov))
        p = self.true_map.positions
        for k, stamp in enumerate(stamps.tolist()):
            t = (stamp - sc.start_ns) * 1e-9
            y_imu = (p - truth.x[k]) @ truth.R[k]
            c = (y_imu - sensor.translation) @ sensor.rotation
            dist = np.linalg.norm(c, axis=1)
            seen = (dist < sc.max_range) & (dist > 0.1) & (c @ axis > cos_half * dist)
            if any(a <= t <= b for a, b in sc.blackouts):
                seen[:] = False
            d = dist[seen]
            sigma = range_sigma(sc.landmark_noise, sc.noise_range, d)
            noise = rng.standard_normal((len(d), 3)) * sigma[:, None]
            yield LandmarkFrame(stamp, self.true_map.ids[seen], c[seen] + noise, SENSOR_FRAME)

    def events(self) -> Iterator[Event]:
        """IMU, ground truth and sensor-frame landmark frames in stamp order (at equal
        stamps: IMU, pose, velocity, frame)."""
        return (e for _, _, _, e in heapq.merge(self._imu_events(), self._frame_events()))

    def imu_frame_events(self) -> Iterator[Event]:
        """:meth:`events` with the frames in the IMU frame (the claimed transform)."""
        to_imu = self.scenario.claimed_sensor
        for ev in self.events():
            yield frame_to(ev, to_imu, IMU_FRAME) if isinstance(ev, LandmarkFrame) else ev

    def _imu_events(self) -> Iterator[tuple[int, int, int, Event]]:
        stamps, gyro, accel = self.imu()
        truth = self.truth(stamps)
        for k, stamp in enumerate(stamps.tolist()):
            yield stamp, 0, 3 * k, ImuSample(stamp, gyro[k], accel[k], IMU_FRAME)
            pose = GroundTruthPose(stamp, truth.R[k], truth.x[k], WORLD_FRAME)
            yield stamp, 1, 3 * k + 1, pose
            yield stamp, 2, 3 * k + 2, GroundTruthVelocity(stamp, truth.v[k], WORLD_FRAME)

    def _frame_events(self) -> Iterator[tuple[int, int, int, Event]]:
        for k, frame in enumerate(self.frames()):
            yield frame.stamp_ns, 3, k, frame


def _grid(start_ns: int, rate: float, duration: float) -> IdArray:
    count = round(duration * rate)
    return start_ns + np.round(np.arange(count + 1) * (1e9 / rate)).astype(np.int64)


def simulate_dev(sc: DevScenario) -> DevSimulation:
    """The simulation of a case (events are generated lazily)."""
    positions = _room_layout(sc) if sc.layout == "room" else _road_layout(sc)
    ids = np.arange(1, len(positions) + 1, dtype=np.int64)
    return DevSimulation(sc, LandmarkMap(sc.start_ns, ids, positions, WORLD_FRAME))


# -- the cases ----------------------------------------------------------------------------

#: A quadrotor's MEMS IMU at 100 Hz (vibration included in the white noise), z down.
FAST_IMU = ImuModel(
    rate=100.0,
    gyro_noise_density=2.0e-3,
    accel_noise_density=2.0e-2,
    gyro_random_walk=2.0e-5,
    accel_random_walk=3.0e-4,
    gyro_bias=(0.010, -0.008, 0.006),
    accel_bias=(0.08, -0.05, 0.10),
    mount=_X_PI,
)
#: An automotive MEMS IMU at 100 Hz, mounted upside down.
CAR_IMU = ImuModel(
    rate=100.0,
    gyro_noise_density=5.0e-4,
    accel_noise_density=5.0e-3,
    gyro_random_walk=1.0e-5,
    accel_random_walk=1.0e-3,
    gyro_bias=(0.004, 0.003, -0.005),
    accel_bias=(0.05, 0.06, -0.04),
    mount=_X_PI,
)
#: An ADIS16448-class IMU at 200 Hz (EuRoC's Kalibr densities), z up.
ADIS_IMU = ImuModel()


def _flight(name: str, seed: int, duration: float, **changes: object) -> DevScenario:
    """A moderate flight in a 12 x 10 x 3.5 m room (the base of blackout, rest, rotation)."""
    w = 2.0 * math.pi / 20.0
    base = DevScenario(
        name=name,
        duration=duration,
        seed=seed,
        imu=ADIS_IMU,
        path_x=((3.0, w, 0.0),),
        path_y=((2.0, 2.0 * w, 0.0),),
        path_z=((0.3, w, 1.0),),
        roll=((0.15, 1.3 * w, 0.0),),
        pitch=((0.10, 0.7 * w, 1.0),),
        n_landmarks=40,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


def _fast(name: str, seed: int, period: float, phase: float, reach: float) -> DevScenario:
    """Fast flight in a 40 x 30 x 10 m hall: about 5 m/s, body rates peaking near 6 rad/s."""
    w = 2.0 * math.pi / period
    return DevScenario(
        name=name,
        duration=150.0,
        seed=seed,
        imu=FAST_IMU,
        centre=(0.0, 0.0, 3.0),
        path_x=((reach, w, phase),),
        path_y=((7.0, 2.0 * w, 0.0), (1.0, 5.0 * w, phase)),
        path_z=((1.5, 3.0 * w, 0.5),),
        roll=((0.45, 9.0, 0.0), (0.15, 13.0, 1.0)),
        pitch=((0.25, 7.0, 0.3), (0.08, 11.0, 2.0)),
        yaw=((0.25, 5.0, 0.0),),
        layout="room",
        n_landmarks=120,
        room=(40.0, 30.0, 10.0),
        fov=120.0,
        max_range=20.0,
        landmark_noise=0.01,
        noise_range=20.0,
    )


def _car(seed: int) -> DevScenario:
    w = 2.0 * math.pi / 30.0
    return DevScenario(
        name="car",
        duration=60.0,
        seed=seed,
        imu=CAR_IMU,
        centre=(0.0, 0.0, 1.2),
        velocity=(20.0, 0.0, 0.0),
        path_y=((30.0, w, 0.0),),
        path_z=((0.5, 0.5 * w, 0.0), (0.01, 2.0 * math.pi * 1.7, 0.0)),
        roll=((0.01, 2.0 * math.pi * 1.1, 0.0),),
        pitch=((0.01, 2.0 * math.pi * 1.3, 1.0),),
        layout="road",
        road_spacing=9.0,
        frame_rate=10.0,
        sensor_offset=(1.5, 0.0, 0.3),
        fov=90.0,
        max_range=40.0,
        landmark_noise=0.01,
        noise_range=20.0,
    )


def _walk(seed: int) -> DevScenario:
    """A slow indoor walk (handheld, about 1.2 m/s, with the steps' bobbing), z up."""
    w = 2.0 * math.pi / 40.0
    step = 2.0 * math.pi * 1.8
    return DevScenario(
        name="walk",
        duration=120.0,
        seed=seed,
        imu=dataclasses.replace(ADIS_IMU, gyro_bias=(-0.01, 0.02, 0.005)),
        path_x=((7.0, w, 0.0),),
        path_y=((4.0, 2.0 * w, 0.5),),
        path_z=((0.03, step, 0.0),),
        centre=(0.0, 0.0, 1.4),
        roll=((0.04, 0.5 * step, 0.0),),
        pitch=((0.03, step, 0.7), (0.2, 0.3 * w, 0.0)),
        yaw=((0.05, 0.5 * step, 0.0),),
        n_landmarks=80,
        room=(20.0, 14.0, 3.0),
        fov=90.0,
        max_range=7.0,
        rests=((50.0, 66.0),),
    )


#: The development set's simulated cases, by name (``lislam simulate NAME``).
CASES: dict[str, str] = {
    "fast-flight": "fast flight: ~5 m/s, rates to ~6 rad/s, 100 Hz IMU z-down, 150 s",
    "car": "car at 20 m/s, road landmarks, range-dependent noise, IMU upside down, 60 s",
    "blackout": "flight, nothing in view for 10 s (30-40 s), 70 s",
    "long-rest": "flight, 60 s still (20-80 s) seeing the same landmarks, 100 s",
    "rotation-5deg": "flight, detections rotated 5 deg from the claimed identity extrinsic, 60 s",
}
#: Cases kept aside (``benchmarks/devset.py --holdout``).
HOLDOUT_CASES: dict[str, str] = {
    "fast-flight-b": "fast flight, another trajectory and seed, 150 s",
    "walk": "slow indoor walk (1.2 m/s, step bobbing, a 16 s stop), 120 s",
}

#: The 5 degree rotation error of ``rotation-5deg``, about a fixed tilted axis.
ROTATION_ERROR_AXIS = (0.6, 0.8, 0.0)


def dev_case(name: str, seed: int = 0, duration: float | None = None) -> DevScenario:
    """A case of :data:`CASES` or :data:`HOLDOUT_CASES` (``duration`` shortens it)."""
    if name == "fast-flight":
        sc = _fast(name, seed, 30.0, 0.0, 14.0)
    elif name == "fast-flight-b":
        sc = _fast(name, seed + 100, 28.0, 2.0, 13.0)
    elif name == "car":
        sc = _car(seed)
    elif name == "blackout":
        sc = _flight(name, seed, 70.0, blackouts=((30.0, 40.0),))
    elif name == "long-rest":
        sc = _flight(name, seed, 100.0, rests=((20.0, 80.0),), ramp=3.0)
    elif name == "rotation-5deg":
        axis = np.asarray(ROTATION_ERROR_AXIS) / np.linalg.norm(ROTATION_ERROR_AXIS)
        err = tuple(float(c) for c in math.radians(5.0) * axis)
        identity = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        sc = _flight(
            name,
            seed,
            60.0,
            sensor_rotation=identity,
            sensor_offset=(0.0, 0.0, 0.0),
            view_axis=(1.0, 0.0, 0.0),
            rotation_error=err,
        )
    elif name == "walk":
        sc = _walk(seed)
    else:
        known = ", ".join([*CASES, *HOLDOUT_CASES])
        raise ConfigError(f"unknown development case {name!r} (one of {known})")
    if duration is not None:
        sc = dataclasses.replace(sc, duration=duration)
    return sc
