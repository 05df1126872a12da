"""``lislam run`` on pixel corners: the camera-info topic, the errors, the simulator's
corners log recovered against the truth, and whole runs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from lislam_cli.config.inputs import DetectionConfig, parse_detections
from lislam_cli.config.runconfig import RunConfig, TopicConfig
from lislam_cli.core import so3
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.core.frames import FrameTree, StaticTransform, Transform
from lislam_cli.errors import ConfigError, LogError
from lislam_cli.logs.read import open_log
from lislam_cli.logs.types import TopicInfo
from lislam_cli.msgs.pixel_tags import (
    CAMERA_INFO,
    CornerRules,
    TagSizes,
    camera_from_msg,
    frame_from_corners,
    pixel_tags_from_msg,
)
from lislam_cli.run.inputs import Inputs
from lislam_cli.run.pipeline import run_log
from lislam_cli.run.pixels import camera_info_topic, pixel_detections
from lislam_cli.run.topics import ResolvedTopics
from lislam_cli.sim.scenarios import Figure8Scenario, PaperScenario, simulate
from lislam_cli.sim.write import CORNER_TOPICS, SIM_TAG_SIZE, _events, write_simulation

SC = Figure8Scenario(duration=2.0, seed=4, landmark_noise=0.0)
RULES = CornerRules(TagSizes(default=SIM_TAG_SIZE))
CONFIG = RunConfig(detections=DetectionConfig(corners=RULES))
NOISE = 0.3  # [px]: write_simulation's default


def _infos(**named: str) -> dict[str, TopicInfo]:
    return {
        f"/{k.replace('__', '/')}": TopicInfo(f"/{k.replace('__', '/')}", t, 1)
        for k, t in named.items()
    }


def test_camera_info_topic_by_config_alone_or_namespace() -> None:
    one = _infos(cam__tags="x", cam__camera_info=CAMERA_INFO)
    assert camera_info_topic(one, RunConfig(), "/cam/tags") == "/cam/camera_info"
    two = _infos(left__camera_info=CAMERA_INFO, right__camera_info=CAMERA_INFO)
    assert camera_info_topic(two, RunConfig(), "/right/tags") == "/right/camera_info"
    with pytest.raises(LogError, match=r"choose one with config key topics\.camera_info"):
        camera_info_topic(two, RunConfig(), "/tags")
    chosen = RunConfig(topics=TopicConfig(camera_info="/left/camera_info"))
    assert camera_info_topic(two, chosen, "/tags") == "/left/camera_info"
    with pytest.raises(LogError, match="is not in the log"):
        camera_info_topic(one, chosen, "/tags")
    assert camera_info_topic(_infos(tags="x"), RunConfig(), "/tags") is None


@pytest.fixture(scope="module")
def corners_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("corners") / "f8.mcap"
    write_simulation(simulate(SC), path, detections="corners")
    return path


def test_recovered_positions_match_the_truth_within_the_pixel_noise(corners_log: Path) -> None:
    """The simulator's tags (noise-free 3D positions, 0.3 px corner noise) come back with
    errors of the size ``corner_covariance`` predicts: RMS ratio about 1 along the line of
    sight (sigma d^2 / (f s)) and across it (sigma d / (2 f))."""
    truth = {ev.stamp_ns: ev for ev in _events(simulate(SC)) if isinstance(ev, LandmarkFrame)}
    along, across, seen = [], [], 0
    with open_log(corners_log) as log:
        camera = camera_from_msg(next(iter(log.messages([CORNER_TOPICS[1]]))).msg)
        for raw in log.messages([CORNER_TOPICS[0]]):
            tags = pixel_tags_from_msg(raw.msgtype, raw.msg)
            frame, _ = frame_from_corners(tags, camera, RULES)
            true = truth[frame.stamp_ns]
            seen += len(tags.ids)
            for i, p in zip(frame.ids.tolist(), frame.positions, strict=True):
                t = true.positions[true.ids.tolist().index(i)]
                d = float(np.linalg.norm(t))
                n, e = t / d, p - t
                along.append(float(e @ n) / (NOISE * d * d / (camera.focal * SIM_TAG_SIZE)))
                across.append(
                    float(np.linalg.norm(e - (e @ n) * n))
                    / np.sqrt(2)
                    / (0.5 * NOISE * d / camera.focal)
                )
    assert seen > 200
    assert len(along) > 0.9 * seen
    rms_along, rms_across = np.sqrt(np.mean(np.square(along))), np.sqrt(np.mean(np.square(across)))
    assert 0.5 < rms_along < 1.5, rms_along
    assert 0.5 < rms_across < 1.5, rms_across


def test_a_corners_log_needs_a_tag_size_and_a_camera(corners_log: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"need the tag size, config detections\.tag_size"):
        run_log(corners_log, tmp_path / "o.mcap", RunConfig())
    with open_log(corners_log) as log:
        infos = log.topics()
        no_info = {t: i for t, i in infos.items() if t != CORNER_TOPICS[1]}
        with pytest.raises(
            LogError, match="has no CameraInfo topic: give the intrinsics in config"
        ):
            pixel_detections(log, no_info, CONFIG, CORNER_TOPICS[0])
        camera = camera_from_msg(next(iter(log.messages([CORNER_TOPICS[1]]))).msg)
        configured = RunConfig(detections=DetectionConfig(corners=RULES, camera=camera))
        got = pixel_detections(log, no_info, configured, CORNER_TOPICS[0])
        assert got is not None
        assert got.camera == camera
        assert not got.from_log


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_lislam_run_on_a_corners_log(fmt: str, tmp_path: Path) -> None:
    sc = dataclasses.replace(SC, duration=1.0)
    log = tmp_path / ("f8.bag" if fmt == "ros1" else "f8.mcap")
    write_simulation(simulate(sc), log, fmt=fmt, detections="corners")
    config = dataclasses.replace(
        CONFIG, smoother=dataclasses.replace(CONFIG.smoother, enabled=False)
    )
    result = run_log(log, tmp_path / "o.mcap", config)
    assert result.message_counts[CORNER_TOPICS[0]] == 21
    assert result.landmarks >= 5
    assert result.errors is not None


def test_inputs_give_frames_their_covariances_in_the_imu_frame() -> None:
    """Message or solver covariances are rotated with the detections; detections without
    one get ``detections.noise``'s; ``covariances: false`` drops both."""
    R = so3.exp(np.array([0.3, -0.2, 1.0]))
    tree = FrameTree()
    tree.add(StaticTransform("imu", "cam", Transform(R, np.array([0.1, 0.0, 0.0]))))
    topics = ResolvedTopics("/imu", "/tags", None, None, None)
    p = np.array([[0.0, 0.0, 4.0], [3.0, 0.0, 4.0]])
    cov = np.array([np.diag([1e-4, 2e-4, 3e-4]), np.eye(3) * 1e-3])

    def inputs(detections: dict[str, object]) -> Inputs:
        config = RunConfig(detections=parse_detections(detections))
        return Inputs(config, topics, tree, "imu", Path("log.mcap"))

    given = LandmarkFrame(5, np.array([1, 2]), p, "cam", cov)
    bare = LandmarkFrame(5, np.array([1, 2]), p, "cam")
    moved = inputs({"noise": {"sigma0": 0.01, "d0": 5.0}}).landmark_frame(given)
    assert moved.covariances is not None
    np.testing.assert_allclose(moved.covariances, R @ cov @ R.T, atol=1e-15)
    modelled = inputs({"noise": {"sigma0": 0.01, "d0": 5.0}}).landmark_frame(bare).covariances
    assert modelled is not None
    np.testing.assert_allclose(np.diag(modelled[1]), [0.02**2] * 3, rtol=1e-12)  # d = 5 m
    assert inputs({}).landmark_frame(bare).covariances is None
    off = inputs({"covariances": False, "noise": {"sigma0": 0.01}})
    assert off.landmark_frame(given).covariances is None


def test_inspect_says_a_corners_log_needs_a_tag_size(corners_log: Path) -> None:
    from lislam_cli.run.inspection import inspect_log  # noqa: PLC0415 (run.inspection is heavy)

    insp = inspect_log(corners_log)
    assert insp.resolution.choices["landmarks"].topic == CORNER_TOPICS[0]
    assert insp.run_error is not None
    assert "config detections.tag_size" in insp.run_error
    assert inspect_log(corners_log, CONFIG).run_error is None


def test_corners_need_a_camera(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="needs a camera"):
        write_simulation(simulate(PaperScenario()), tmp_path / "p.mcap", detections="corners")
