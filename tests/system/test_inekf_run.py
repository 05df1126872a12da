"""``lislam run`` with ``estimator: inekf`` end to end on a simulated log, and the
baseline in ``run.replay``: finite, small errors, the observer's output topics."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from typer.testing import CliRunner

from lislam_cli.cli import app
from lislam_cli.config.runconfig import RunConfig, load_config
from lislam_cli.core import so3
from lislam_cli.evaluation.output import quaternions_to_matrices, read_run
from lislam_cli.msgs.topics import (
    ERRORS_TOPIC,
    IMU_BIAS_TOPIC,
    LANDMARKS_TOPIC,
    ODOMETRY_TOPIC,
    POSE_TOPIC,
    TRUTH_POSE_TOPIC,
    TRUTH_VELOCITY_TOPIC,
)
from lislam_cli.observer.initial import InitialEstimate
from lislam_cli.run.pipeline import run_log
from lislam_cli.run.replay import replay
from lislam_cli.sim.scenarios import Figure8Scenario, simulate

runner = CliRunner()


@pytest.fixture(scope="module")
def figure8(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("inekf") / "f8.mcap"
    res = runner.invoke(app, ["simulate", "figure8", "-o", str(path), "--duration", "25"])
    assert res.exit_code == 0, res.output
    return path


def test_lislam_run_with_the_inekf(figure8: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "inekf.yaml"
    cfg.write_text(yaml.safe_dump({"estimator": "inekf", "inekf": {"landmark": 0.02}}))
    out = tmp_path / "out.mcap"
    res = runner.invoke(app, ["run", str(figure8), "-o", str(out), "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    assert "RMS errors from 10 s after the first error on" in res.output
    run = read_run(out)
    assert {POSE_TOPIC, ODOMETRY_TOPIC, LANDMARKS_TOPIC, ERRORS_TOPIC, IMU_BIAS_TOPIC} <= {
        t.name for t in run.topics
    }
    meta = yaml.safe_load(run.info.config_yaml)
    assert meta["estimator"] == "inekf"
    assert meta["inekf"]["landmark"] == 0.02
    result = run_log(figure8, tmp_path / "again.mcap", load_config(cfg))
    assert result.prepass is None  # the observer's bias warm start is not the baseline's
    s = result.errors
    assert s is not None
    assert s.settled_samples > 2000
    values = (s.settled_rms_reduced_attitude, s.settled_rms_body_velocity, s.settled_rms_landmark)
    assert all(math.isfinite(v) for v in values)
    assert math.degrees(s.settled_rms_reduced_attitude) < 0.5
    assert s.settled_rms_body_velocity < 0.05
    assert s.settled_rms_landmark < 0.05
    assert (tmp_path / "again.mcap").read_bytes() == out.read_bytes()  # deterministic


def test_odometry_covariances_are_the_filters(figure8: Path, tmp_path: Path) -> None:
    """With the filter's noise model the simulator's (figure8: 0.005 rad/s and 0.05 m/s²
    per 200-Hz sample, 0.01 m per detection), the odometry's covariances are honest."""
    per_sample = 1.0 / math.sqrt(200.0)  # density = per-sample std / sqrt(rate)
    noise = {"imu": {"gyro": 0.005 * per_sample, "accel": 0.05 * per_sample}, "landmark": 0.01}
    cfg = tmp_path / "inekf.yaml"
    cfg.write_text(yaml.safe_dump({"estimator": "inekf", "inekf": noise}))
    out = tmp_path / "out.mcap"
    res = runner.invoke(app, ["run", str(figure8), "-o", str(out), "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    _check_covariances(out, figure8)


def _quat(q: Any) -> np.ndarray:
    R: np.ndarray = quaternions_to_matrices(np.array([[q.x, q.y, q.z, q.w]]))[0]
    return R


def _vec(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def _check_covariances(out: Path, log: Path) -> None:
    """The odometry's covariances are the filter's (read with rosbags, no lislam code):
    symmetric positive definite, the twist's rate the bias-corrected gyro, and honest:
    after 10 s the normalised squared errors of the roll/pitch part of the attitude
    (truth moved to the map by ``/tf_static``'s ``world -> map``) and of the body velocity
    average within a factor of two of their dimensions (2 and 3)."""
    odo: dict[int, tuple[Any, ...]] = {}
    gyro: dict[int, np.ndarray] = {}
    true_R: dict[int, np.ndarray] = {}
    true_v: dict[int, np.ndarray] = {}
    R_wm = np.eye(3)
    topics = (ODOMETRY_TOPIC, "/tf_static", TRUTH_POSE_TOPIC, TRUTH_VELOCITY_TOPIC)
    with AnyReader([log]) as reader:
        for conn, t, raw in reader.messages([c for c in reader.connections if c.topic == "/imu"]):
            gyro[t] = _vec(reader.deserialize(raw, conn.msgtype).angular_velocity)  # type: ignore[attr-defined]
    with AnyReader([out]) as reader:
        for conn, t, raw in reader.messages([c for c in reader.connections if c.topic in topics]):
            m: Any = reader.deserialize(raw, conn.msgtype)
            if conn.topic == ODOMETRY_TOPIC:
                tw = m.twist.twist
                odo[t] = (
                    _quat(m.pose.pose.orientation),
                    _vec(tw.linear),
                    _vec(tw.angular),
                    m.pose.covariance.reshape(6, 6),
                    m.twist.covariance.reshape(6, 6),
                )
            elif conn.topic == TRUTH_POSE_TOPIC:
                true_R[t] = _quat(m.pose.orientation)
            elif conn.topic == TRUTH_VELOCITY_TOPIC:
                true_v[t] = _vec(m.vector)
            else:
                for tf in m.transforms:
                    if (tf.header.frame_id, tf.child_frame_id) == ("world", "map"):
                        R_wm = _quat(tf.transform.rotation)
    assert len(odo) > 2000
    for _, _, _, pc, tc in odo.values():
        for c in (pc, tc):
            np.testing.assert_array_equal(c, c.T)
            assert np.linalg.eigvalsh(c).min() > 0.0
    # the corrected rate differs from the raw gyro by the (slowly varying) bias estimate
    t0 = min(odo) + 10**10
    bias = np.array([gyro[t] - w for t, (_, _, w, _, _) in sorted(odo.items()) if t >= t0])
    assert np.abs(np.diff(bias, axis=0)).max() < 2e-3
    assert 0.0 < np.abs(bias).max() < 0.1
    tilt, vel = [], []
    for t, (R, v, _, pc, tc) in odo.items():
        if t < t0 or t not in true_R or t not in true_v:
            continue
        dth = so3.log(R_wm.T @ true_R[t] @ R.T)  # in the map's axes
        tilt.append(dth[:2] @ np.linalg.solve(pc[3:5, 3:5], dth[:2]))
        dv = true_R[t].T @ true_v[t] - v  # body velocity: no alignment
        vel.append(dv @ np.linalg.solve(tc[0:3, 0:3], dv))
    assert len(tilt) > 1000
    print(f"mean NEES: tilt {np.mean(tilt):.2f} (2 dof), body velocity {np.mean(vel):.2f} (3)")
    assert 1.0 < np.mean(tilt) < 4.0  # measured: 1.45
    assert 1.5 < np.mean(vel) < 6.0  # measured: 4.00


@pytest.mark.slow
def test_replay_takes_the_estimator() -> None:
    sim = simulate(Figure8Scenario(duration=14.0, seed=2))
    observer = RunConfig().observer
    scores = {
        backend: replay(
            sim.events(), sim.true_map, observer, InitialEstimate(), backend, estimator="inekf"
        ).scores()
        for backend in ("numba", "numpy")
    }
    fast, ref = scores["numba"], scores["numpy"]
    assert fast.finite
    assert ref.finite
    assert fast.tilt_deg < 0.5
    assert fast.body_velocity < 0.05
    assert fast.position_4dof < 0.05
    for name in ("tilt_deg", "body_velocity", "landmark", "position_4dof"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-8)


def test_the_camera_imu_rotation_is_estimated_and_reported(tmp_path: Path) -> None:
    """``inekf: {extrinsic_rotation: 0.1}`` on the development set's 5-degree rotation
    (20 s): the rotation found (its angle within 0.5 deg of 5 deg; measured 4.999 deg),
    printed and in the metadata with its sigmas; the tilt after 10 s below 0.5 deg
    (measured 0.133 deg; the plain filter's 5 deg)."""
    log = tmp_path / "r5.mcap"
    res = runner.invoke(app, ["simulate", "rotation-5deg", "-o", str(log), "--duration", "20"])
    assert res.exit_code == 0, res.output
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {"estimator": "inekf", "smoother": False, "inekf": {"extrinsic_rotation": 0.1}}
        )
    )
    out = tmp_path / "out.mcap"
    res = runner.invoke(app, ["run", str(log), "-o", str(out), "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    assert "estimator: camera-IMU rotation estimated by the filter" in res.output
    with out.open("rb") as f:
        meta = next(m.metadata for m in make_reader(f).iter_metadata() if m.name == "lislam")
    q = np.array([float(v) for v in meta["inekf_rotation_xyzw"].split()])
    sigma = np.array([float(v) for v in meta["inekf_rotation_sigma"].split()])
    angle = math.degrees(2.0 * math.atan2(float(np.linalg.norm(q[:3])), abs(float(q[3]))))
    assert abs(angle - 5.0) < 0.5
    assert np.all(np.isfinite(sigma))
    assert np.all(sigma < math.radians(2.0))
    assert yaml.safe_load(meta["config"])["inekf"]["extrinsic_rotation"] == 0.1
    s = run_log(log, tmp_path / "again.mcap", load_config(cfg)).errors
    assert s is not None
    assert math.degrees(s.settled_rms_reduced_attitude) < 0.5
