"""``lislam run`` with the smoother: its topics beside the observer's, errors, metadata,
export, report, the command line, and the outputs of runs without it unchanged."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from typer.testing import CliRunner

pytest.importorskip("gtsam")

from lislam_cli.cli import app
from lislam_cli.config.runconfig import config_from_dict
from lislam_cli.core.chi2 import chi2_quantile
from lislam_cli.evaluation.output import read_run
from lislam_cli.msgs import typestore as schemas
from lislam_cli.msgs.topics import (
    IMU_BIAS_TOPIC,
    SMOOTHED_BIAS_TOPIC,
    SMOOTHED_ERRORS_TOPIC,
    SMOOTHED_LANDMARKS_TOPIC,
    SMOOTHED_ODOMETRY_TOPIC,
    SMOOTHED_POSE_TOPIC,
)
from lislam_cli.report.export import export_tum
from lislam_cli.report.page import make_report
from lislam_cli.run.pipeline import run_log
from lislam_cli.sim.scenarios import Figure8Scenario, simulate
from lislam_cli.sim.write import write_simulation
from tests.conftest import real_smoother_availability

runner = CliRunner()


@pytest.fixture(scope="module", autouse=True)
def _smoother_on() -> Iterator[None]:
    with real_smoother_availability():
        yield


ON = config_from_dict({"smoother": {"enabled": True, "time_offset_solves": 3}})  # test time
OFF = config_from_dict({"smoother": False})


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("smoothed") / "f8.mcap"
    write_simulation(simulate(Figure8Scenario(duration=15.0, seed=3)), path)
    return path


@pytest.fixture(scope="module")
def smoothed(log: Path) -> Path:
    out = log.with_name("on.lislam.mcap")
    run_log(log, out, ON)
    return out


def _counts(path: Path) -> dict[str, int]:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert summary.statistics is not None
    counts = summary.statistics.channel_message_counts
    return {c.topic: counts.get(i, 0) for i, c in summary.channels.items()}


def _metadata(path: Path) -> dict[str, str]:
    with path.open("rb") as f:
        for record in make_reader(f).iter_metadata():
            if record.name == "lislam":
                return dict(record.metadata)
    raise AssertionError("no lislam metadata")


def test_topics_beside_the_observers(log: Path, smoothed: Path) -> None:
    counts = _counts(smoothed)
    imu = counts["/lislam/pose"]
    assert 0.9 * imu < counts[SMOOTHED_POSE_TOPIC] <= imu  # from the first keyframe on
    assert counts[SMOOTHED_ODOMETRY_TOPIC] == counts[SMOOTHED_POSE_TOPIC]
    assert counts[SMOOTHED_LANDMARKS_TOPIC] == 1
    assert counts[SMOOTHED_BIAS_TOPIC] > 100  # one per keyframe
    assert counts[SMOOTHED_ERRORS_TOPIC] > 0.9 * counts["/lislam/errors"]
    meta = _metadata(smoothed)
    assert meta["smoother_converged"] == "true"
    assert float(meta["smoother_time_offset_sigma"]) > 0.0
    assert len(meta["smoother_rotation_xyzw"].split()) == 4
    assert meta["smoother_translation_estimated"] == "false"  # off by default
    assert (meta["smoother_rests"], meta["smoother_rest_seconds"]) == ("0", "0.0")  # never still
    assert 0.5 < float(meta["smoother_residual_scale_detections"]) < 1.5  # the sim's 1 cm
    assert 0.0 < float(meta["smoother_residual_scale_imu"]) < 1.0  # quieter than the model
    assert [float(v) for v in meta["smoother_translation"].split()] == [0.0, 0.0, 0.0]
    assert "smoother:" in meta["config"]
    run = read_run(smoothed)
    assert run.smoothed is not None
    assert run.smoothed_map is not None
    assert len(run.smoothed_map.ids) == len(run.estimated_map.final().ids)  # type: ignore[union-attr]


def test_smoothed_biases_are_imu_bias_messages(smoothed: Path) -> None:
    """``/lislam/smoothed/imu_bias`` has the type of ``/lislam/imu_bias``, in the IMU frame."""
    wanted = {SMOOTHED_BIAS_TOPIC, IMU_BIAS_TOPIC}
    with AnyReader([smoothed], default_typestore=schemas.typestore()) as reader:
        conns = [c for c in reader.connections if c.topic in wanted]
        assert {c.topic: c.msgtype for c in conns} == dict.fromkeys(wanted, schemas.IMU_BIAS)
        frames: dict[str, set[str]] = {t: set() for t in wanted}
        rows = []
        for c, t, raw in reader.messages(connections=conns):
            msg: Any = reader.deserialize(raw, c.msgtype)
            frames[c.topic].add(msg.header.frame_id)
            assert int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec) == t
            if c.topic == SMOOTHED_BIAS_TOPIC:
                g, a = msg.gyro_bias, msg.accel_bias
                rows.append([g.x, g.y, g.z, a.x, a.y, a.z])
    assert frames[SMOOTHED_BIAS_TOPIC] == frames[IMU_BIAS_TOPIC]
    assert len(rows) > 100
    assert np.isfinite(rows).all()


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_errors_and_summary(log: Path, tmp_path: Path) -> None:
    result = run_log(log, tmp_path / "out.mcap", ON)
    s = result.smoothed
    assert s is not None
    assert s.converged
    assert s.errors is not None
    assert result.errors is not None
    assert s.errors.settled_rms_reduced_attitude < result.errors.settled_rms_reduced_attitude
    assert s.errors.settled_rms_body_velocity < result.errors.settled_rms_body_velocity
    assert s.errors.settled_rms_landmark < 0.03
    # deterministic: the same bytes twice
    again = run_log(log, tmp_path / "again.mcap", ON)
    assert again.smoothed is not None
    assert (tmp_path / "out.mcap").read_bytes() == (tmp_path / "again.mcap").read_bytes()


def test_without_the_smoother_nothing_changes(log: Path, tmp_path: Path) -> None:
    """``smoother: false`` writes what a run without gtsam writes: no smoother topic, no
    smoother key in the metadata (the bytes of earlier versions)."""
    result = run_log(log, tmp_path / "off.mcap", OFF)
    assert result.smoothed is None
    assert not any(t.startswith("/lislam/smoothed/") for t in _counts(tmp_path / "off.mcap"))
    meta = _metadata(tmp_path / "off.mcap")
    assert not any(k.startswith("smoother") for k in meta)
    assert "smoother" not in meta["config"]


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_export_and_report(smoothed: Path, tmp_path: Path) -> None:
    exported = export_tum(read_run(smoothed), tmp_path)
    assert exported.smoothed is not None
    lines = exported.smoothed.read_text().splitlines()
    assert len(lines) == exported.smoothed_poses > 0.9 * exported.poses
    truth = {line.split()[0] for line in exported.truth.read_text().splitlines()}  # type: ignore[union-attr]
    assert {line.split()[0] for line in lines} <= truth  # stamps evo associates
    _, ev = make_report(smoothed, tmp_path / "report")
    page = (tmp_path / "report" / "index.html").read_text()
    assert "smoother, " in page
    assert "observer, " in page
    assert "<h2>Smoother</h2>" in page
    assert "detection time offset" in page
    assert "residuals in the noise model" in page
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    four = metrics["smoothed"]["ate"]["4dof"]["rmse"]
    assert four < metrics["ate"]["4dof"]["rmse"]
    assert math.isfinite(four)
    assert metrics["smoother"]["converged"] is True
    assert 0.5 < metrics["smoother"]["residual_scale_detections"] < 1.5
    # the configured rotation is right: the correction the data suggest is small and not
    # significant, so the rotation is held (smoother.significance) and the page says so
    assert metrics["smoother"]["rotation_deg"] is None
    assert metrics["smoother"]["rotation_held_deg"] < 1.0
    assert 0.0 <= metrics["smoother"]["rotation_statistic"] <= chi2_quantile(0.999, 3)
    assert "camera-IMU rotation</td><td>held: the " in page
    assert np.isfinite(ev.smoothed_map_error[next(iter(ev.smoothed_map_error))].rmse)


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_command_line(log: Path, tmp_path: Path) -> None:
    res = runner.invoke(app, ["run", str(log), "-o", str(tmp_path / "a.mcap")])
    assert res.exit_code == 0, res.output
    assert "smoother:" in res.output
    assert "detection time offset" in res.output
    assert "smoother RMS errors from 10 s after the first error on" in res.output
    res = runner.invoke(app, ["run", str(log), "-o", str(tmp_path / "b.mcap"), "--no-smooth"])
    assert res.exit_code == 0, res.output
    assert "smoother" not in res.output
    res = runner.invoke(app, ["export", str(tmp_path / "a.mcap")])
    assert res.exit_code == 0, res.output
    assert "a.smoothed.tum" in res.output
