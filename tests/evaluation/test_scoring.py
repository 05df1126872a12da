"""The development set's scorer against hand-computed cases, and on a real run's output."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lislam_cli.config.runconfig import config_from_dict
from lislam_cli.core import so3
from lislam_cli.errors import LogError
from lislam_cli.evaluation.output import MapSeries
from lislam_cli.evaluation.scoring import (
    map_movement,
    rest_spans,
    score_arrays,
    score_outputs,
    score_run,
    truth_velocity,
)
from lislam_cli.observer.gains import ROS_GRAVITY
from lislam_cli.run.pipeline import run_log
from lislam_cli.sim.devset import dev_case, simulate_dev
from lislam_cli.sim.write import write_simulation
from tests.conftest import real_smoother_availability


def _line(n: int = 200, rate: float = 10.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(n) / rate
    x = np.stack([t, 0.5 * t, np.zeros(n)], axis=1)
    v = np.tile([1.0, 0.5, 0.0], (n, 1))
    return t, x, v


def test_hand_computed_scores() -> None:
    """Yaw and translation are aligned away; 2 deg tilt, 0.5 m/s, 0.1 m are what is left."""
    t, x, v = _line()
    n = len(t)
    R_true = np.tile(np.eye(3), (n, 1, 1))
    yaw = so3.exp(np.array([0.0, 0.0, math.radians(30.0)]))
    wobble = np.where(np.arange(n) % 2 == 0, 0.1, -0.1)
    x_est = (x + np.stack([np.zeros(n), np.zeros(n), wobble], axis=1)) @ yaw + [3.0, -2.0, 1.0]
    R_est = R_true @ so3.exp(np.array([math.radians(2.0), 0.0, 0.0]))
    v_est = v + np.array([0.0, 0.3, 0.4])
    s = score_arrays(t, R_true, x, v, R_est, x_est, v_est, ROS_GRAVITY, after=10.0)
    assert s.finite
    assert s.samples == 100
    assert s.tilt_deg == pytest.approx(2.0, abs=1e-9)
    assert s.body_velocity == pytest.approx(0.5, abs=1e-12)
    assert s.ate_4dof == pytest.approx(0.1, abs=1e-9)
    assert math.isnan(s.rest_drift)
    assert s.rest_span is None


def test_map_error_after_the_trajectory_alignment() -> None:
    """The map goes through the trajectory's yaw and translation: what is left is its error."""
    t, x, v = _line()
    n = len(t)
    R = np.tile(np.eye(3), (n, 1, 1))
    yaw = so3.exp(np.array([0.0, 0.0, math.radians(-40.0)]))
    shift = np.array([1.0, 2.0, -0.5])
    true_map = np.array([[0.0, 3.0, 1.0], [5.0, -1.0, 2.0], [2.0, 2.0, 0.0]])
    off = np.array([[0.03, 0.0, 0.0], [0.0, -0.03, 0.0], [0.0, 0.0, 0.03]])
    est_map = (true_map + off) @ yaw + shift
    s = score_arrays(
        t, R, x, v, R, x @ yaw + shift, v, ROS_GRAVITY, after=0.0, maps=(est_map, true_map)
    )
    assert s.ate_4dof == pytest.approx(0.0, abs=1e-9)
    assert s.map_error == pytest.approx(0.03, abs=1e-9)
    assert math.isnan(score_arrays(t, R, x, v, R, x, v, ROS_GRAVITY).map_error)
    assert s.map_shape <= s.map_error


def test_map_shape_after_the_maps_own_alignment() -> None:
    """A map turned 2 degrees about gravity from the path's alignment: its error after the
    path's alignment is the turn at its range, its shape error none."""
    t, x, v = _line()
    R = np.tile(np.eye(3), (len(t), 1, 1))
    true_map = np.array([[0.0, 3.0, 1.0], [5.0, -1.0, 2.0], [2.0, 2.0, 0.0], [-3.0, 0.0, 1.0]])
    turn = so3.exp(np.array([0.0, 0.0, math.radians(2.0)]))
    est_map = true_map @ turn.T + np.array([0.1, 0.0, 0.0])
    s = score_arrays(t, R, x, v, R, x, v, ROS_GRAVITY, after=0.0, maps=(est_map, true_map))
    assert s.map_error > 0.1
    assert s.map_shape == pytest.approx(0.0, abs=1e-9)


def test_tilt_ignores_yaw_and_body_velocity_uses_the_true_attitude() -> None:
    t, x, v = _line()
    n = len(t)
    R_true = np.tile(so3.exp(np.array([0.0, 0.0, 1.0])), (n, 1, 1))
    R_est = np.tile(so3.exp(np.array([0.0, 0.0, -2.0])), (n, 1, 1))  # yaw only: no tilt
    v_body = np.einsum("nji,nj->ni", R_true, v)
    s = score_arrays(t, R_true, x, v, R_est, x, v_body, ROS_GRAVITY, after=0.0)
    assert s.tilt_deg == pytest.approx(0.0, abs=1e-6)
    assert s.body_velocity == pytest.approx(0.0, abs=1e-12)
    assert s.ate_4dof == pytest.approx(0.0, abs=1e-9)


def test_not_finite() -> None:
    t, x, v = _line()
    R = np.tile(np.eye(3), (len(t), 1, 1))
    bad = x.copy()
    bad[150, 0] = np.nan
    s = score_arrays(t, R, x, v, R, bad, v, ROS_GRAVITY)
    assert not s.finite
    assert math.isnan(s.ate_4dof)


def test_truth_velocity_central_differences_and_gaps() -> None:
    stamps = np.arange(0, 20) * 10_000_000
    stamps[12:] += 50_000_000  # a 60 ms gap between samples 11 and 12
    t = stamps * 1e-9
    x = np.stack([t**2, 3.0 * t, np.ones_like(t)], axis=1)
    ok, v = truth_velocity(stamps.astype(np.int64), x)
    assert not ok[0]
    assert not ok[-1]
    assert not ok[11]
    assert not ok[12]
    assert ok[1:11].all()
    assert ok[13:-1].all()
    np.testing.assert_allclose(v[ok], np.stack([2 * t, 3 + 0 * t, 0 * t], axis=1)[ok], atol=1e-12)


def test_rest_drift_in_cm_per_minute() -> None:
    """Still truth from 20 to 50 s; the estimate sinks 1 cm/s: 60 cm/min."""
    rate = 20.0
    t = np.arange(0.0, 70.0, 1.0 / rate)
    tau = t - np.clip(t - 20.0, 0.0, 30.0)  # time stops over [20, 50]
    x = np.stack([3 * np.sin(0.2 * tau), 2 * np.sin(0.4 * tau), np.zeros_like(t)], axis=1)
    v = np.gradient(x, t, axis=0)
    R = np.tile(np.eye(3), (len(t), 1, 1))
    sink = np.clip(t - 20.0, 0.0, 30.0) * 0.01
    x_est = x - np.stack([0 * t, 0 * t, sink], axis=1)
    s = score_arrays(t, R, x, v, R, x_est, v, ROS_GRAVITY, after=10.0)
    assert s.rest_span is not None
    a, b = s.rest_span
    assert 20.0 <= a < 20.5
    assert 49.5 < b <= 50.0
    assert s.rest_drift == pytest.approx(0.6, rel=1e-6)
    stamps = np.round(t * 1e9).astype(np.int64)
    assert len(rest_spans(stamps, x, R, min_duration=31.0)) == 0


def test_map_movement() -> None:
    nan = np.nan
    positions = np.array(
        [
            [[0.0, 0.0, 0.0], [nan, nan, nan], [nan, nan, nan]],
            [[1.0, 0.0, 0.0], [5.0, 5.0, 5.0], [nan, nan, nan]],
            [[1.0, 0.03, 0.04], [5.0, 5.0, 5.1], [7.0, 7.0, 7.0]],
        ]
    )
    maps = MapSeries(np.array([0, 10, 20], dtype=np.int64), np.array([1, 2, 3]), positions)
    # before 15: the map at 10; landmarks 1 and 2 moved 0.05 and 0.1 m
    assert map_movement(maps, 15) == pytest.approx(math.sqrt((0.05**2 + 0.1**2) / 2))
    assert math.isnan(map_movement(maps, 0))


def test_score_run_on_an_output(tmp_path: Path) -> None:
    """On a lislam run output: the tilt is the run's settled reduced-attitude RMS."""
    sim = simulate_dev(dev_case("blackout", duration=16.0))
    log = tmp_path / "b.mcap"
    write_simulation(sim, log)
    errors = run_log(log, tmp_path / "b.lislam.mcap").errors
    assert errors is not None
    s = score_run(tmp_path / "b.lislam.mcap", after=10.0, blackout=(12.0, 14.0))
    assert s.finite
    assert s.samples == errors.settled_samples
    assert s.tilt_deg == pytest.approx(math.degrees(errors.settled_rms_reduced_attitude), rel=1e-6)
    assert s.body_velocity == pytest.approx(errors.settled_rms_body_velocity, rel=0.05)
    assert 0.0 <= s.map_movement < 1.0
    assert 0.0 < s.ate_4dof < 1.0
    assert 0.0 < s.map_error < 1.0


def test_time_shift_pairs_the_estimate_with_the_truth_later(tmp_path: Path) -> None:
    """``time_shift``: the estimate stamped ``t`` meets the truth at ``t + shift``. On a fast
    flight (6 rad/s) whose truth is on the IMU's clock, 20 ms either way is degrees of
    tilt more than unshifted, and the pairs are the same but at the ends."""
    sim = simulate_dev(dev_case("fast-flight", duration=14.0))
    log = tmp_path / "f.mcap"
    write_simulation(sim, log)
    out = tmp_path / "f.lislam.mcap"
    run_log(log, out, config_from_dict({"smoother": False}))
    plain = score_run(out, after=10.0)
    assert score_run(out, after=10.0, time_shift=0.0) == plain
    later = score_run(out, after=10.0, time_shift=0.02)
    earlier = score_run(out, after=10.0, time_shift=-0.02)
    for moved in (later, earlier):  # 6 rad/s: 0.02 s of it is several degrees
        assert moved.finite
        assert moved.tilt_deg > plain.tilt_deg + 1.0
        assert abs(moved.samples - plain.samples) <= 4  # the pairs at the ends only
    assert later != earlier


@pytest.mark.slow
def test_score_outputs_scores_the_smoother(tmp_path: Path) -> None:
    """A run with the smoother: its output scored like the estimate, from the same reading;
    a run without it has no smoothed score."""
    pytest.importorskip("gtsam")
    sim = simulate_dev(dev_case("blackout", duration=16.0))
    log = tmp_path / "b.mcap"
    write_simulation(sim, log)
    with real_smoother_availability():
        run_log(log, tmp_path / "s.lislam.mcap", config_from_dict({"smoother": True}))
    scores = score_outputs(tmp_path / "s.lislam.mcap", after=10.0, blackout=(12.0, 14.0))
    est, smooth = scores["estimate"], scores["smoothed"]
    assert est == score_run(tmp_path / "s.lislam.mcap", after=10.0, blackout=(12.0, 14.0))
    assert smooth.finite
    assert smooth.samples == est.samples
    assert 0.0 < smooth.ate_4dof < est.ate_4dof
    assert 0.0 < smooth.map_error < 0.1
    assert math.isnan(smooth.map_movement)  # one final map: no movement to score
    run_log(log, tmp_path / "o.lislam.mcap", config_from_dict({"smoother": False}))
    assert list(score_outputs(tmp_path / "o.lislam.mcap")) == ["estimate"]
    with pytest.raises(LogError, match="no smoothed output"):
        score_run(tmp_path / "o.lislam.mcap", smoothed=True)
