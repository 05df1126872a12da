"""A simulation written as a log: every event once, in the camera frame, in every format."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from lislam_cli.core.events import LandmarkFrame
from lislam_cli.errors import ConfigError
from lislam_cli.logs.read import open_log
from lislam_cli.msgs import typestore as schemas
from lislam_cli.msgs.detections import DETECTION_KINDS
from lislam_cli.sim.scenarios import FORWARD_CAMERA, Figure8Scenario, PaperScenario, simulate
from lislam_cli.sim.write import (
    SIM_DETECTIONS,
    SIM_TOPICS,
    default_log_name,
    pan_joint,
    static_transforms,
    write_simulation,
)

FIGURE8 = simulate(Figure8Scenario(duration=0.3, seed=1))
PAPER = simulate(PaperScenario(duration=0.05))


def test_default_names() -> None:
    assert default_log_name("fly", "mcap") == Path("fly.mcap")
    assert default_log_name("fly", "mcap-json") == Path("fly.mcap")
    assert default_log_name("fly", "ros1") == Path("fly.bag")
    assert default_log_name("fly", "ros2-sqlite3") == Path("fly")


def test_figure8_has_a_camera_the_paper_none() -> None:
    (camera,) = static_transforms(FIGURE8)
    assert (camera.parent, camera.child) == ("imu", "camera")
    np.testing.assert_array_equal(camera.transform.rotation, FORWARD_CAMERA)
    np.testing.assert_array_equal(camera.transform.translation, FIGURE8.scenario.camera_offset)  # type: ignore[union-attr]
    assert static_transforms(PAPER) == ()


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_every_event_is_written_once(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / default_log_name("f8", fmt)
    count = write_simulation(FIGURE8, path, fmt=fmt)
    events = list(FIGURE8.events())
    kinds = {
        k: sum(type(e).__name__ == k for e in events)
        for k in ("ImuSample", "LandmarkFrame", "GroundTruthPose", "GroundTruthVelocity")
    }
    with open_log(path) as log:
        counts = {name: t.count for name, t in log.topics().items()}
        assert counts == {
            SIM_TOPICS["imu"]: kinds["ImuSample"],
            SIM_TOPICS["landmarks"]: kinds["LandmarkFrame"],
            SIM_TOPICS["ground_truth_pose"]: kinds["GroundTruthPose"],
            SIM_TOPICS["ground_truth_velocity"]: kinds["GroundTruthVelocity"],
            SIM_TOPICS["ground_truth_map"]: 1,
            SIM_TOPICS["tf_static"]: 1,
        }
        assert count == sum(counts.values())
        assert log.topics()[SIM_TOPICS["landmarks"]].msgtype == schemas.LANDMARK_ARRAY


def test_landmarks_are_written_in_the_camera_frame(tmp_path: Path) -> None:
    from lislam_cli.msgs import conversions  # noqa: PLC0415

    path = tmp_path / "f8.mcap"
    write_simulation(FIGURE8, path)
    (camera,) = static_transforms(FIGURE8)
    first = next(e for e in FIGURE8.events() if isinstance(e, LandmarkFrame) and len(e.ids))
    with open_log(path) as log:
        raw = next(
            r for r in log.messages([SIM_TOPICS["landmarks"]]) if r.log_time_ns == first.stamp_ns
        )
    got = conversions.landmarks_from_msg(raw.msg)
    assert got.frame_id == "camera"
    np.testing.assert_array_equal(got.ids, first.ids)
    back = (
        got.positions @ camera.transform.rotation.T + camera.transform.translation
    )  # into the IMU frame
    np.testing.assert_allclose(back, first.positions, atol=1e-12)


@pytest.mark.parametrize("kind", sorted(DETECTION_KINDS))
def test_every_detection_type_is_written_on_its_topic(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "p.mcap"
    write_simulation(PAPER, path, detections=kind)
    with open_log(path) as log:
        topics = log.topics()
    frames = sum(isinstance(e, LandmarkFrame) for e in PAPER.events())
    assert topics[DETECTION_KINDS[kind]].count == frames
    assert SIM_TOPICS["tf_static"] not in topics  # the paper's landmarks stay in the IMU frame


def test_bad_format_and_detection_type(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown log format 'csv'"):
        write_simulation(PAPER, tmp_path / "x", fmt="csv")
    with pytest.raises(ConfigError, match="unknown detection type 'aruco'"):
        write_simulation(PAPER, tmp_path / "x", detections="aruco")
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(("fmt", "child"), [("ros1", "tag_"), ("mcap", "tag36h11:")])
def test_tf_detections_are_tag_transforms(tmp_path: Path, fmt: str, child: str) -> None:
    sim = simulate(Figure8Scenario(duration=3.0, seed=5, fov=30.0, max_range=4.0))
    path = tmp_path / default_log_name("t", fmt)
    write_simulation(sim, path, fmt=fmt, detections="tf")
    frames = [e for e in sim.events() if isinstance(e, LandmarkFrame)]
    with open_log(path) as log:
        msgs = [r.msg for r in log.messages([SIM_DETECTIONS["tf"]])]
    assert len(msgs) == sum(1 for f in frames if len(f.ids))  # nothing for a frame of no tag
    assert len(msgs) < len(frames)
    for m in msgs:
        assert {t.header.frame_id.lstrip("/") for t in m.transforms} == {"camera"}
        assert all(t.child_frame_id.startswith(child) for t in m.transforms)


def test_a_panning_camera_has_its_joint_on_tf(tmp_path: Path) -> None:
    sc = Figure8Scenario(duration=0.5, seed=1, camera_pan=30.0, camera_pan_rate=0.5)
    sim = simulate(sc)
    (mount,) = static_transforms(sim)
    assert (mount.parent, mount.child) == ("camera_pan", "camera")
    np.testing.assert_array_equal(mount.transform.rotation, FORWARD_CAMERA)
    path = tmp_path / "pan.mcap"
    write_simulation(sim, path)
    with open_log(path) as log:
        joints = [r.msg.transforms[0] for r in log.messages(["/tf"])]
        dets = [r.msg for r in log.messages(["/landmarks"])]
    assert len(joints) == 17  # 30 Hz over 0.5 s, and one period beyond
    stamps = [j.header.stamp.sec * 10**9 + j.header.stamp.nanosec for j in joints]
    assert stamps == sorted(stamps)
    assert {(j.header.frame_id, j.child_frame_id) for j in joints} == {("imu", "camera_pan")}
    # the detections are in the camera frame of the joint at their stamp
    ev = [e for e in sim.events() if isinstance(e, LandmarkFrame) and len(e.ids)][-1]
    (msg,) = [d for d in dets if d.header.stamp.sec * 10**9 + d.header.stamp.nanosec == ev.stamp_ns]
    T = pan_joint(sc, ev.stamp_ns).transform.compose(mount.transform)
    y = np.array([[lm.position.x, lm.position.y, lm.position.z] for lm in msg.landmarks])
    np.testing.assert_allclose(T.apply(y), ev.positions, atol=1e-12)


def test_a_fixed_camera_scenario_records_no_pan(tmp_path: Path) -> None:
    """The scenario metadata of a fixed camera is as before the pan existed."""

    def scenario(sc: Figure8Scenario) -> str:
        path = tmp_path / "m.mcap"
        write_simulation(simulate(sc), path, force=True)
        with path.open("rb") as f:
            (record,) = make_reader(f).iter_metadata()
        return str(record.metadata["scenario"])

    assert "camera_pan" not in scenario(Figure8Scenario(duration=0.1))
    assert "camera_pan: 30.0" in scenario(Figure8Scenario(duration=0.1, camera_pan=30.0))
