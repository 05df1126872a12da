"""``lislam run``'s smoothing step: the observer's run recorded, the smoother run after it,
its estimate and errors written beside the observer's.

Topics (``msgs/topics.py``): ``/lislam/smoothed/pose`` and ``/lislam/smoothed/odometry`` at
every IMU stamp from the first keyframe on (twist: body-frame velocity and the
bias-corrected gyro), ``/lislam/smoothed/landmarks`` (the map, once, at the last
keyframe), ``/lislam/smoothed/imu_bias`` (``lislam_msgs/msg/ImuBias``, the type of
``/lislam/imu_bias``, at every keyframe) and, with ground truth, ``/lislam/smoothed/errors``
(``ObserverErrors``, the observer's definitions, at the truth stamps inside the smoothed
span; the smoothed state interpolated there: linearly, attitudes by slerp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core import so3
from lislam_cli.core.events import LandmarkMap
from lislam_cli.evaluation.instant import InstantErrors
from lislam_cli.evaluation.instant_batch import block_errors
from lislam_cli.evaluation.output import Poses
from lislam_cli.logs.write import McapLogWriter
from lislam_cli.msgs import cdr, cdr_batch, typestore
from lislam_cli.msgs.topics import (
    SMOOTHED_BIAS_TOPIC,
    SMOOTHED_ERRORS_TOPIC,
    SMOOTHED_LANDMARKS_TOPIC,
    SMOOTHED_ODOMETRY_TOPIC,
    SMOOTHED_POSE_TOPIC,
)
from lislam_cli.run.blocks import SETTLED_AFTER_NS, ErrorSummary
from lislam_cli.run.truth_batch import TruthArrays
from lislam_cli.smoother.fit import Fit
from lislam_cli.smoother.solve import Calibration, SmoothResult

__all__ = ["SmoothedRun", "concat_truths", "metadata", "summary_of", "write_smoothed"]

Array = NDArray[np.float64]
Ints = NDArray[np.int64]

_CHUNK = 20_000  # stamps per batch of rows (memory: stamps x landmarks for the errors)


def concat_truths(parts: list[TruthArrays]) -> TruthArrays:
    """The truths of every block as one value."""
    if not parts:
        return TruthArrays.empty()
    return TruthArrays(
        np.concatenate([p.stamps for p in parts]),
        np.concatenate([p.R for p in parts]),
        np.concatenate([p.v for p in parts]),
        np.concatenate([p.x for p in parts]),
    )


@dataclass(frozen=True)
class SmoothedRun:
    """What the smoother did in a run (the solve, the calibration, the errors)."""

    converged: bool
    reason: str
    iterations: int
    initial_cost: float
    final_cost: float
    solves: int
    keyframes: int
    detections: int
    landmarks: int
    calibration: Calibration
    errors: ErrorSummary | None = None
    rests: int = 0  # spans held still by zero-velocity priors
    rest_seconds: float = 0.0
    fit: Fit = field(default_factory=Fit)  # the residuals in the model's standard deviations


def summary_of(result: SmoothResult, errors: ErrorSummary | None) -> SmoothedRun:
    """The run's record of a smoother result."""
    return SmoothedRun(
        converged=result.converged,
        reason=result.reason,
        iterations=result.iterations,
        initial_cost=result.initial_cost,
        final_cost=result.final_cost,
        solves=result.solves,
        keyframes=len(result.key_stamps),
        detections=result.detections,
        landmarks=len(result.map_ids),
        calibration=result.calibration,
        errors=errors,
        rests=result.rests,
        rest_seconds=result.rest_seconds,
        fit=result.fit,
    )


def metadata(run: SmoothedRun) -> dict[str, str]:
    """The smoother's keys of the output's ``lislam`` metadata record."""
    c = run.calibration
    out = {
        "smoother_converged": "true" if run.converged else "false",
        "smoother_reason": run.reason,
        "smoother_iterations": str(run.iterations),
        "smoother_initial_cost": repr(run.initial_cost),
        "smoother_final_cost": repr(run.final_cost),
        "smoother_solves": str(run.solves),
    }
    if run.converged:
        rot = so3.to_quaternion_xyzw(c.rotation)
        out |= {
            "smoother_rotation_xyzw": " ".join(repr(float(v)) for v in rot),
            "smoother_rotation_sigma": " ".join(repr(float(v)) for v in c.rotation_sigma),
            "smoother_rotation_estimated": "true" if c.rotation_estimated else "false",
            "smoother_rotation_statistic": repr(c.rotation_statistic),
            "smoother_rotation_tested_xyzw": " ".join(
                repr(float(v)) for v in so3.to_quaternion_xyzw(c.rotation_tested)
            ),
            "smoother_time_offset": repr(c.time_offset),
            "smoother_time_offset_sigma": repr(c.time_offset_sigma),
            "smoother_time_offset_estimated": "true" if c.time_offset_estimated else "false",
            "smoother_translation": " ".join(repr(float(v)) for v in c.translation),
            "smoother_translation_sigma": " ".join(repr(float(v)) for v in c.translation_sigma),
            "smoother_translation_estimated": "true" if c.translation_estimated else "false",
            "smoother_rests": str(run.rests),
            "smoother_rest_seconds": repr(run.rest_seconds),
            "smoother_residual_scale_detections": repr(run.fit.detections),
            "smoother_residual_scale_imu": repr(run.fit.imu),
        }
    return out


def write_smoothed(
    writer: McapLogWriter,
    result: SmoothResult,
    config: RunConfig,
    imu_frame: str,
    truth: TruthArrays,
    true_map: LandmarkMap | None,
    settled_from_ns: int | None,
) -> ErrorSummary | None:
    """Write the smoothed topics (and errors with ground truth); the error summary."""
    frame, child = config.map_frame, imu_frame or "imu"
    for lo in range(0, len(result.imu_stamps), _CHUNK):  # in chunks: rows of bounded size
        sl = slice(lo, lo + _CHUNK)
        t, R, x = result.imu_stamps[sl], result.R[sl], result.x[sl]
        body_v = np.einsum("kji,kj->ki", R, result.v[sl])
        rows = cdr_batch.pose_stamped_rows(t, frame, R, x)
        writer.write_fixed_raw(SMOOTHED_POSE_TOPIC, typestore.POSE_STAMPED, t, rows)
        rows = cdr_batch.odometry_rows(t, frame, child, R, x, body_v, result.omega[sl])
        writer.write_fixed_raw(SMOOTHED_ODOMETRY_TOPIC, typestore.ODOMETRY, t, rows)
        writer.flush()
    last = int(result.key_stamps[-1])
    data = cdr.landmark_array(last, frame, result.map_ids, result.map_p)
    writer.write_raw(SMOOTHED_LANDMARKS_TOPIC, typestore.LANDMARK_ARRAY, data, last)
    keys = np.asarray(result.key_stamps, dtype=np.int64)
    rows = cdr_batch.imu_bias_rows(keys, child, result.key_gyro_bias, result.key_accel_bias)
    writer.write_fixed_raw(SMOOTHED_BIAS_TOPIC, typestore.IMU_BIAS, keys, rows)
    writer.flush()
    if len(truth.stamps) == 0:
        return None
    return _errors(writer, result, config, truth, true_map, settled_from_ns)


def _errors(
    writer: McapLogWriter,
    result: SmoothResult,
    config: RunConfig,
    truth: TruthArrays,
    true_map: LandmarkMap | None,
    settled_from_ns: int | None,
) -> ErrorSummary | None:
    poses = Poses(result.imu_stamps, result.R, result.x)
    max_gap = int(np.max(np.diff(result.imu_stamps), initial=0)) if len(poses) > 1 else 0
    ok, at = poses.interpolate(truth.stamps, max_gap)
    if not ok.any():
        return None
    t = truth.stamps[ok]
    v = np.column_stack([np.interp(t, result.imu_stamps, result.v[:, i]) for i in range(3)])
    map_ids = np.zeros(0, np.int64) if true_map is None else true_map.ids
    map_p = np.zeros((0, 3)) if true_map is None else true_map.positions
    row_of = {int(i): r for r, i in enumerate(result.map_ids.tolist())}
    rows = np.array([row_of.get(int(i), -1) for i in map_ids], dtype=np.int64)
    known = rows >= 0
    est_map = np.where(known[:, None], result.map_p[np.maximum(rows, 0)], 0.0).reshape(-1, 3)
    tR, tv, tx = truth.R[ok], truth.v[ok], truth.x[ok]
    settled_from = (int(t[0]) + SETTLED_AFTER_NS) if settled_from_ns is None else settled_from_ns
    sq = np.zeros(6)
    n = n_settled = lm = lm_settled = 0
    final: InstantErrors | None = None
    for lo in range(0, len(t), _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        k = len(t[sl])
        mask = np.broadcast_to(known, (k, len(known)))
        est_p = np.broadcast_to(est_map, (k, *est_map.shape))
        e = block_errors(tR[sl], tv[sl], tx[sl], at.R[sl], v[sl], at.x[sl], map_p, est_p,
                         mask, config.observer)  # fmt: skip
        ids = np.broadcast_to(map_ids[known], (k, int(known.sum())))
        out = cdr_batch.errors_rows(
            t[sl], config.map_frame, reduced_attitude=e.reduced_attitude,
            body_velocity=e.body_velocity, landmark_ids=ids, landmark_errors=e.landmark[:, known],
            lyapunov=e.lyapunov, rpy=e.rpy, position=e.position,
        )  # fmt: skip
        writer.write_fixed_raw(SMOOTHED_ERRORS_TOPIC, typestore.OBSERVER_ERRORS, t[sl], out)
        settled = t[sl] >= settled_from
        for off, sel in ((0, np.ones(k, dtype=bool)), (3, settled)):
            sq[off] += float(np.sum(e.reduced_attitude[sel] ** 2))
            sq[off + 1] += float(np.sum(e.body_velocity[sel] ** 2))
            sq[off + 2] += float(np.sum(e.landmark[sel][:, known] ** 2))
        n += k
        n_settled += int(settled.sum())
        lm += k * int(known.sum())
        lm_settled += int(settled.sum()) * int(known.sum())
        j = k - 1
        final = InstantErrors(
            stamp_ns=int(t[sl][j]), reduced_attitude=float(e.reduced_attitude[j]),
            body_velocity=float(e.body_velocity[j]), landmark_ids=map_ids[known],
            landmark_errors=e.landmark[j][known], lyapunov=float(e.lyapunov[j]),
            roll=float(e.rpy[j, 0]), pitch=float(e.rpy[j, 1]), yaw=float(e.rpy[j, 2]),
            position=e.position[j].copy(),
        )  # fmt: skip
        writer.flush()
    assert final is not None

    def rms(total: float, count: int) -> float:
        return math.sqrt(total / count) if count else math.nan

    return ErrorSummary(
        n, final, rms(sq[0], n), rms(sq[1], n), rms(sq[2], lm),
        SETTLED_AFTER_NS * 1e-9, n_settled, rms(sq[3], n_settled), rms(sq[4], n_settled),
        rms(sq[5], lm_settled),
    )  # fmt: skip
