"""The smoother's factor graph (GTSAM): keyframes at the detection frames, IMU
preintegration between them, one factor per detection, a 4-DoF gauge prior.

Variables: the pose ``X_k``, velocity ``V_k`` and IMU bias ``B_k`` of keyframe ``k`` (every
landmark frame), the landmarks ``L_j``, and — when the camera-IMU rotation is estimated — one
transform ``T``. Factors (all C++):

* ``CombinedImuFactor`` between consecutive keyframes (biases with random walk); over each
  IMU interval the mean of its two samples (:func:`midpoints`), split at keyframe stamps;
* a detection ``y`` (IMU frame) of landmark ``j`` at keyframe ``k``: ``BearingRangeFactor3D``
  with sigmas ``(s/r, s/r, s)`` (isotropic ``s`` to first order), or — a detection with a
  covariance ``C`` — the full ``J C J^T`` of its bearing and range; with the rotation
  estimated, a ``ProjectionFactorPPP`` (pose, transform, point; normalised coordinates in a
  frame ``R_0`` whose z axis is the mean detection direction) and a ``RangeFactor3D``; each
  with the configured robust kernel;
* on the first keyframe: a pose prior tight in yaw (about gravity) and position, loose in
  tilt (the problem's gauge), loose priors on its bias; a loose prior on ``T``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, L, T, V, X
from numpy.typing import NDArray

from lislam_cli.config.smoother import SmootherSettings
from lislam_cli.smoother.problem import SmootherInput

__all__ = [
    "B",
    "Graph",
    "Keyframes",
    "L",
    "T",
    "V",
    "X",
    "build_graph",
    "keyframes",
    "midpoints",
    "preintegrate",
    "preintegration_params",
]

Array = NDArray[np.float64]
Ints = NDArray[np.int64]

_GAUGE_SIGMA = 1e-4  # [rad], [m]: yaw and position of the first keyframe
_TILT_SIGMA = 1.0  # [rad] its tilt (loose: gravity decides)
_BIAS_PRIOR = (0.5, 0.1)  # [m/s^2], [rad/s] on the first keyframe's bias
_MAX_BEHIND = 0.2  # cos of the largest angle from the mean direction for the projection


@dataclass(frozen=True, eq=False)
class Keyframes:
    """Keyframe stamps (shifted by the time offset) and the detections of each."""

    stamps: Ints  # (K,) increasing, inside the IMU span
    det_key: NDArray[np.intp]  # (D',) keyframe of each kept detection
    det_ids: Ints
    det_y: Array
    det_time: Ints  # (D',) the detection's original frame stamp
    det_cov: Array | None = None  # (D', 3, 3) IMU frame, where ``det_has_cov``
    det_has_cov: NDArray[np.bool_] | None = None  # (D',)


def keyframes(data: SmootherInput, offset_ns: int, margin_ns: int = 0) -> Keyframes:
    """Every frame with detections at least ``margin_ns`` inside the IMU span becomes a
    keyframe, at its stamp plus ``offset_ns`` (frames with equal stamps are one); the
    same frames for every offset up to the margin."""
    first, last = data.imu_stamps[0] + margin_ns, data.imu_stamps[-1] - margin_ns
    keep_frame = (data.frame_stamps >= first) & (data.frame_stamps <= last)
    t = data.frame_stamps + offset_ns
    stamps = np.unique(t[keep_frame])
    det_keep = keep_frame[data.det_frame]
    det_t = t[data.det_frame][det_keep]
    return Keyframes(
        stamps=stamps,
        det_key=np.searchsorted(stamps, det_t).astype(np.intp),
        det_ids=data.det_ids[det_keep],
        det_y=data.det_y[det_keep],
        det_time=data.frame_stamps[data.det_frame][det_keep],
        det_cov=None if data.det_cov is None else data.det_cov[det_keep],
        det_has_cov=None if data.det_has_cov is None else data.det_has_cov[det_keep],
    )


def preintegration_params(
    settings: SmootherSettings, gravity: Array
) -> gtsam.PreintegrationCombinedParams:
    """The IMU noise model (continuous-time densities of the settings)."""
    p = gtsam.PreintegrationCombinedParams(np.asarray(gravity, dtype=np.float64))
    eye = np.eye(3)
    p.setGyroscopeCovariance(settings.gyro_noise**2 * eye)
    p.setAccelerometerCovariance(settings.accel_noise**2 * eye)
    p.setIntegrationCovariance(1e-8 * eye)
    p.setBiasOmegaCovariance(settings.gyro_walk**2 * eye)
    p.setBiasAccCovariance(settings.accel_walk**2 * eye)
    return p


def bias(accel: Array, gyro: Array) -> gtsam.imuBias.ConstantBias:
    """A GTSAM bias (accelerometer first)."""
    return gtsam.imuBias.ConstantBias(np.asarray(accel, float), np.asarray(gyro, float))


def midpoints(data: SmootherInput) -> tuple[Array, Array]:
    """Gyro and accelerometer over each IMU interval ``[t_i, t_i+1]``: the mean of its two
    samples (second order: no half-sample lag; the last sample is held)."""
    g = np.vstack([(data.gyro[:-1] + data.gyro[1:]) / 2.0, data.gyro[-1:]])
    a = np.vstack([(data.accel[:-1] + data.accel[1:]) / 2.0, data.accel[-1:]])
    return g, a


def preintegrate(
    data: SmootherInput,
    keys: Ints,
    params: gtsam.PreintegrationCombinedParams,
    biases: list[gtsam.imuBias.ConstantBias],
) -> list[gtsam.PreintegratedCombinedMeasurements]:
    """The preintegrated IMU of every keyframe interval (``biases[k]``: linearisation)."""
    t, gyro, accel = data.imu_stamps, *midpoints(data)
    out: list[gtsam.PreintegratedCombinedMeasurements] = []
    k = 0
    pim = gtsam.PreintegratedCombinedMeasurements(params, biases[0])
    first = int(np.searchsorted(t, keys[0], side="right")) - 1
    for i in range(max(first, 0), len(t) - 1):
        a, b = max(int(t[i]), int(keys[0])), int(t[i + 1])
        acc, om = accel[i], gyro[i]
        while k + 1 < len(keys) and keys[k + 1] <= b:
            nxt = int(keys[k + 1])
            if nxt > a:
                pim.integrateMeasurement(acc, om, (nxt - a) * 1e-9)
                a = nxt
            out.append(pim)
            k += 1
            pim = gtsam.PreintegratedCombinedMeasurements(params, biases[k])
        if k + 1 >= len(keys):
            break
        if b > a:
            pim.integrateMeasurement(acc, om, (b - a) * 1e-9)
    return out


@dataclass
class Graph:
    """A built graph, its initial values and what the solve needs to read them back."""

    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    keys: Keyframes
    landmark_ids: Ints  # landmark j of the graph has id landmark_ids[j]
    R0: Array | None  # the projection frame when the rotation is estimated


def _robust(settings: SmootherSettings, sigmas: Array, cov: Array | None = None) -> Any:
    """The noise model of ``sigmas`` (diagonal) or of a full covariance, robustified."""
    base: Any = (
        gtsam.noiseModel.Diagonal.Sigmas(sigmas)
        if cov is None
        else gtsam.noiseModel.Gaussian.Covariance(cov)
    )
    if settings.robust == "none":
        return base
    k = settings.robust_width
    kernel = (
        gtsam.noiseModel.mEstimator.Cauchy.Create(k)
        if settings.robust == "cauchy"
        else gtsam.noiseModel.mEstimator.Huber.Create(k)
    )
    return gtsam.noiseModel.Robust.Create(kernel, base)


_SIGMA3 = np.ones(3)  # placeholder sigmas where a full covariance is given


def _bearing_range_cov(y: Array, C: Array) -> Array:
    """The covariance of ``BearingRangeFactor3D``'s error (bearing in ``Unit3``'s tangent
    basis, range) for a detection ``y`` with covariance ``C``: ``J C J^T`` with
    ``J = [B^T / r; u^T]``."""
    r = float(np.linalg.norm(y))
    basis = np.asarray(gtsam.Unit3(y).basis())  # (3, 2)
    J = np.vstack([basis.T / r, (y / r)[None, :]])
    return np.asarray(J @ C @ J.T)


def _mean_frame(y: Array) -> Array | None:
    """A rotation whose z axis is the mean detection direction; None when some
    detection is too far from it for a projection."""
    u = y / np.linalg.norm(y, axis=1, keepdims=True)
    m = u.mean(axis=0)
    m /= np.linalg.norm(m)
    if float(np.min(u @ m)) < _MAX_BEHIND:
        return None
    a = np.array([1.0, 0.0, 0.0]) if abs(m[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = a - m * float(a @ m)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(m, x), m])


def _gauge(R0: Array, gravity: Array) -> Any:
    """Information of the first pose: tight yaw and position, loose tilt (body tangent)."""
    u = R0.T @ (gravity / np.linalg.norm(gravity))
    yaw = np.outer(u, u)
    info = np.zeros((6, 6))
    info[:3, :3] = yaw / _GAUGE_SIGMA**2 + (np.eye(3) - yaw) / _TILT_SIGMA**2
    info[3:, 3:] = np.eye(3) / _GAUGE_SIGMA**2
    return gtsam.noiseModel.Gaussian.Information(info)


def build_graph(
    data: SmootherInput,
    settings: SmootherSettings,
    keys: Keyframes,
    poses: list[gtsam.Pose3],
    velocities: Array,
    biases: list[gtsam.imuBias.ConstantBias],
    landmarks: dict[int, Array],
    rotation: Array | None,
) -> Graph:
    """The graph and initial values from an initial guess at every keyframe.

    ``rotation`` is the initial camera-IMU rotation correction when it is estimated
    (``None``: not estimated).
    """
    params = preintegration_params(settings, data.gravity)
    pims = preintegrate(data, keys.stamps, params, biases)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    K = len(keys.stamps)
    for k in range(K):
        values.insert(X(k), poses[k])
        values.insert(V(k), np.asarray(velocities[k], dtype=np.float64))
        values.insert(B(k), biases[k])
    for k, pim in enumerate(pims):
        graph.add(gtsam.CombinedImuFactor(X(k), V(k), X(k + 1), V(k + 1), B(k), B(k + 1), pim))
    graph.add(
        gtsam.PriorFactorPose3(X(0), poses[0], _gauge(poses[0].rotation().matrix(), data.gravity))
    )
    graph.add(
        gtsam.PriorFactorConstantBias(
            B(0), biases[0], gtsam.noiseModel.Diagonal.Sigmas(np.repeat(_BIAS_PRIOR, 3))
        )
    )
    ids = np.unique(keys.det_ids)
    row = {int(i): j for j, i in enumerate(ids.tolist())}
    for j, i in enumerate(ids.tolist()):
        values.insert(L(j), np.asarray(landmarks[int(i)], dtype=np.float64))
    R0 = None if rotation is None else _mean_frame(keys.det_y)
    s = settings.landmark_noise
    r = np.linalg.norm(keys.det_y, axis=1)
    has = keys.det_has_cov if keys.det_has_cov is not None else np.zeros(len(r), np.bool_)
    if R0 is None or rotation is None:
        for n, (key, i, y, rj) in enumerate(
            zip(keys.det_key, keys.det_ids, keys.det_y, r, strict=True)
        ):
            if has[n] and keys.det_cov is not None:
                noise = _robust(settings, _SIGMA3, _bearing_range_cov(y, keys.det_cov[n]))
            else:
                noise = _robust(settings, np.array([s / rj, s / rj, s]))
            graph.add(
                gtsam.BearingRangeFactor3D(
                    X(int(key)), L(row[int(i)]), gtsam.Unit3(y), float(rj), noise
                )
            )
    else:
        from gtsam_unstable import ProjectionFactorPPPCal3_S2  # noqa: PLC0415 (only here)

        cal = gtsam.Cal3_S2(1.0, 1.0, 0.0, 0.0, 0.0)
        ym = keys.det_y @ R0  # rows: R0^T y
        uv = ym[:, :2] / ym[:, 2:3]
        sig = s * np.sqrt(1.0 + uv**2) / ym[:, 2:3]
        range_noise = _robust(settings, np.array([s]))
        for n in range(len(r)):
            key, j = X(int(keys.det_key[n])), L(row[int(keys.det_ids[n])])
            uv_noise, r_noise = _robust(settings, sig[n]), range_noise
            if has[n] and keys.det_cov is not None:
                C = keys.det_cov[n]
                Juv = np.array([[1.0, 0.0, -uv[n, 0]], [0.0, 1.0, -uv[n, 1]]]) @ R0.T / ym[n, 2]
                uv_noise = _robust(settings, sig[n], Juv @ C @ Juv.T)
                u = keys.det_y[n] / r[n]
                r_noise = _robust(settings, np.array([float(np.sqrt(u @ C @ u))]))
            graph.add(ProjectionFactorPPPCal3_S2(uv[n], uv_noise, key, T(0), j, cal))
            graph.add(gtsam.RangeFactor3D(key, j, float(r[n]), r_noise))
        values.insert(T(0), gtsam.Pose3(gtsam.Rot3(rotation @ R0), np.zeros(3)))
        rot = settings.rotation_prior
        graph.add(
            gtsam.PriorFactorPose3(
                T(0),
                gtsam.Pose3(gtsam.Rot3(R0), np.zeros(3)),
                gtsam.noiseModel.Diagonal.Sigmas(np.array([rot, rot, rot, 1e-6, 1e-6, 1e-6])),
            )
        )
    return Graph(graph, values, keys, ids.astype(np.int64), R0)
