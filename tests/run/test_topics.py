"""Topic choice: by configuration, else by type; ambiguity and absence are clear errors."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from lislam_cli.config.inputs import GroundTruthConfig
from lislam_cli.config.runconfig import RunConfig, TopicConfig
from lislam_cli.errors import LogError
from lislam_cli.logs.types import TopicInfo
from lislam_cli.msgs import typestore
from lislam_cli.run.topics import is_truth_name, resolve, resolve_topics

P = Path("log.bag")


def topics(**named: str) -> dict[str, TopicInfo]:
    return {
        f"/{k.replace('__', '/')}": TopicInfo(f"/{k.replace('__', '/')}", t, 10)
        for k, t in named.items()
    }


BASE = topics(imu=typestore.IMU, tags=typestore.ISAAC_APRILTAG_ARRAY)


def test_unique_types_are_found_with_reasons() -> None:
    t = {
        **BASE,
        **topics(
            tf_static=typestore.TF_MESSAGE,
            mocap__pose=typestore.POSE_STAMPED,
            mocap__velocity=typestore.VECTOR3_STAMPED,
            groundtruth__landmarks=typestore.LANDMARK_ARRAY,
        ),
    }
    r = resolve_topics(t, RunConfig(), P)
    assert (r.imu, r.landmarks, r.tf_static) == ("/imu", "/tags", "/tf_static")
    assert (r.ground_truth_pose, r.ground_truth_velocity) == ("/mocap/pose", "/mocap/velocity")
    assert r.ground_truth_map == "/groundtruth/landmarks"
    assert r.msgtypes["/tags"] == typestore.ISAAC_APRILTAG_ARRAY
    assert "/tf_static" not in r.roles()  # read before streaming
    reason = resolve(t, RunConfig()).choices["landmarks"].reason
    assert reason == f"the only landmark topic ({typestore.ISAAC_APRILTAG_ARRAY})"


def test_several_candidates_name_the_config_key() -> None:
    t = {**BASE, **topics(fiducial_transforms=typestore.FIDUCIAL_TRANSFORM_ARRAY)}
    with pytest.raises(LogError) as info:
        resolve_topics(t, RunConfig(), P)
    text = str(info.value)
    assert text.startswith("log.bag: several landmark topics: /fiducial_transforms (")
    assert "choose one with config key topics.landmarks" in text
    cfg = RunConfig(topics=TopicConfig(landmarks="/tags"))
    assert resolve_topics(t, cfg, P).landmarks == "/tags"
    assert resolve(t, cfg).choices["landmarks"].reason == "config topics.landmarks"


@pytest.mark.parametrize(
    ("cfg", "needle"),
    [
        (TopicConfig(imu="/nope"), "topic /nope (config topics.imu) is not in the log"),
        (TopicConfig(landmarks="/imu"), "has type sensor_msgs/msg/Imu, not a landmark type"),
    ],
)
def test_configured_topics_are_checked(cfg: TopicConfig, needle: str) -> None:
    with pytest.raises(LogError, match=re.escape(needle)):
        resolve_topics(BASE, RunConfig(topics=cfg), P)


def test_missing_imu_and_landmarks_in_one_line() -> None:
    t = topics(cam__boxes="vision_msgs/msg/Detection2DArray")
    with pytest.raises(LogError) as info:
        resolve_topics(t, RunConfig(), P)
    assert str(info.value) == (
        "log.bag: no IMU topic in the log; no landmark topic in the log (/cam/boxes "
        "(vision_msgs/msg/Detection2DArray) has 2D image detections, no 3D position)"
    )
    assert "/cam/boxes" in resolve(t, RunConfig()).unusable


def test_pixel_corners_are_landmarks_unless_3d_detections_exist() -> None:
    pixels = topics(pg__tags="apriltag_msgs/msg/ApriltagArrayStamped")
    alone = resolve({**topics(imu=typestore.IMU), **pixels}, RunConfig())
    assert alone.choices["landmarks"].topic == "/pg/tags"
    both = resolve({**BASE, **pixels}, RunConfig())
    assert both.choices["landmarks"].topic == "/tags"
    assert "used when the log has no 3D detection topic" in both.unusable["/pg/tags"]
    chosen = RunConfig(topics=TopicConfig(landmarks="/pg/tags"))
    assert resolve_topics({**BASE, **pixels}, chosen, P).landmarks == "/pg/tags"


def test_ground_truth_rules() -> None:
    t = {**BASE, **topics(odom=typestore.ODOMETRY, tf=typestore.TF_MESSAGE)}
    r = resolve(t, RunConfig())
    assert r.choices["ground_truth_pose"].topic is None  # wheel odometry is no truth
    assert "taken for an estimate" in r.unusable["/odom"]
    assert "ground_truth.world_frame" in r.unusable["/tf"]
    gt = GroundTruthConfig(body_frame="marker", world_frame="world")
    assert resolve(t, RunConfig(ground_truth=gt)).choices["ground_truth_pose"].topic == "/tf"
    forced = RunConfig(topics=TopicConfig(ground_truth_pose="/odom"))
    assert resolve_topics(t, forced, P).ground_truth_pose == "/odom"
    named = {**t, **topics(vicon__odom=typestore.ODOMETRY, pose=typestore.POSE_STAMPED)}
    choice = resolve(named, RunConfig()).choices["ground_truth_pose"]
    assert choice.topic == "/vicon/odom"
    assert choice.reason.startswith("the only ground-truth pose topic named like ground truth")
    two = {**BASE, **topics(a=typestore.POSE_STAMPED, b=typestore.TRANSFORM_STAMPED)}
    with pytest.raises(
        LogError, match=r"several ground-truth pose topics.*topics\.ground_truth_pose"
    ):
        resolve_topics(two, RunConfig(), P)


def test_landmark_arrays_named_like_truth_are_maps_and_outputs_are_ignored() -> None:
    t = {
        **topics(imu=typestore.IMU, landmarks=typestore.LANDMARK_ARRAY),
        **topics(groundtruth__landmarks=typestore.LANDMARK_ARRAY),
        **topics(lislam__landmarks=typestore.LANDMARK_ARRAY, lislam__pose=typestore.POSE_STAMPED),
    }
    r = resolve_topics(t, RunConfig(), P)
    assert (r.landmarks, r.ground_truth_map, r.ground_truth_pose) == (
        "/landmarks",
        "/groundtruth/landmarks",
        None,
    )
    with_file = RunConfig(ground_truth=GroundTruthConfig(map_file=Path("m.yaml")))
    assert resolve_topics(t, with_file, P).ground_truth_map is None


def test_tf_static_choice() -> None:
    t = {**BASE, **topics(robot__tf_static=typestore.TF_MESSAGE)}
    assert resolve_topics(t, RunConfig(), P).tf_static == "/robot/tf_static"
    cfg = RunConfig(topics=TopicConfig(tf_static="/imu"))
    with pytest.raises(LogError, match="not a static transform type"):
        resolve_topics(t, cfg, P)


def test_truth_names() -> None:
    assert is_truth_name("/vicon/drone/pose")
    assert is_truth_name("/MoCap/x")
    assert not is_truth_name("/odom")
