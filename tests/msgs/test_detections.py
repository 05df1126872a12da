"""Detection types to landmark frames: ids, positions, frames, and the rules' errors."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from lislam_cli.core.events import LandmarkFrame
from lislam_cli.errors import ConfigError, LogError
from lislam_cli.msgs import translate
from lislam_cli.msgs import typestore as schemas
from lislam_cli.msgs.detections import (
    DETECTION_KINDS,
    DetectionRules,
    detection_msg,
    frame_from_msg,
)

FRAME = LandmarkFrame(
    1_700_000_000_250_000_000,
    np.array([7, 3], dtype=np.int64),
    np.array([[0.5, -0.25, 3.0], [1.0, 2.0, 4.5]]),
    "camera_optical",
)


def message(kind: str, ros_version: int, frame: LandmarkFrame = FRAME) -> tuple[str, Any]:
    """A real message object of the ROS 1 or ROS 2 store, built by the simulator's code."""
    typename, plain = detection_msg(kind, frame, ros_version)
    store = schemas.ros1_typestore() if ros_version == 1 else schemas.typestore()
    return typename, translate.build(plain, typename, store)


@pytest.mark.parametrize("kind", DETECTION_KINDS)
@pytest.mark.parametrize("ros_version", [1, 2])
def test_every_type_gives_ids_positions_frame_and_stamp(kind: str, ros_version: int) -> None:
    typename, msg = message(kind, ros_version)
    got = frame_from_msg(typename, msg)
    assert got.stamp_ns == FRAME.stamp_ns
    assert got.frame_id == "camera_optical"
    assert got.ids.tolist() == [7, 3]
    assert np.array_equal(got.positions, FRAME.positions)


def test_ros1_type_names_are_accepted() -> None:
    _, msg = message("fiducial", 1)
    assert frame_from_msg("fiducial_msgs/FiducialTransformArray", msg).ids.tolist() == [7, 3]


def test_apriltag_bundle_is_one_landmark_with_its_first_id() -> None:
    _, msg = message("apriltag", 1)
    msg.detections[0].id = np.array([11, 12, 13], dtype=np.int32)
    assert frame_from_msg(schemas.APRILTAG_ROS_ARRAY, msg).ids.tolist() == [11, 3]
    msg.detections[0].id = np.zeros(0, dtype=np.int32)
    with pytest.raises(
        LogError, match=r"t=1700000000\.250000000 s: an AprilTag detection has no id"
    ):
        frame_from_msg(schemas.APRILTAG_ROS_ARRAY, msg)


@pytest.mark.parametrize(("kind", "version"), [("apriltag", 1), ("apriltag", 2), ("vision", 2)])
def test_a_detection_in_another_frame_is_an_error(kind: str, version: int) -> None:
    typename, msg = message(kind, version)
    det = msg.detections[1]
    (det.pose if kind == "apriltag" else det).header.frame_id = "other_camera"
    with pytest.raises(
        LogError, match="is in frame 'other_camera' but the array in 'camera_optical'"
    ):
        frame_from_msg(typename, msg)


def test_vision_id_rules() -> None:
    typename, msg = message("vision", 2)
    msg.detections[0].id = "42"
    assert frame_from_msg(typename, msg).ids.tolist() == [7, 3]  # class_id (default)
    assert frame_from_msg(typename, msg, DetectionRules("id")).ids.tolist() == [42, 3]
    msg.detections[1].results[0].hypothesis.class_id = "chair"
    with pytest.raises(
        LogError, match=r"class_id 'chair' is not an integer.*detections\.vision_id"
    ):
        frame_from_msg(typename, msg)
    msg.detections[1].results = []
    with pytest.raises(LogError, match="no results"):
        frame_from_msg(typename, msg)
    # the id rule and the bbox position need no results
    got = frame_from_msg(typename, msg, DetectionRules("id", "bbox"))
    assert got.ids.tolist() == [42, 3]
    with pytest.raises(LogError, match="vision_position"):
        frame_from_msg(typename, msg, DetectionRules("id", "hypothesis"))


def test_vision_position_rules() -> None:
    typename, msg = message("vision", 2)
    msg.detections[0].results[0].pose.pose.position.x = 9.0
    assert frame_from_msg(typename, msg).positions[0, 0] == 0.5  # bbox centre
    rules = DetectionRules("class_id", "hypothesis")
    assert frame_from_msg(typename, msg, rules).positions[0, 0] == 9.0


def test_ros1_vision_has_no_detection_id() -> None:
    typename, msg = message("vision", 1)
    with pytest.raises(LogError, match="no id field"):
        frame_from_msg(typename, msg, DetectionRules("id"))


def test_duplicate_ids_and_non_finite_positions() -> None:
    frame = LandmarkFrame(FRAME.stamp_ns, np.array([5, 5]), FRAME.positions, "c")
    typename, msg = message("fiducial", 2, frame)
    with pytest.raises(LogError, match="landmark id 5 appears twice"):
        frame_from_msg(typename, msg)
    typename, msg = message("lislam", 2)
    msg.landmarks[1].position.y = float("nan")
    with pytest.raises(LogError, match=r"not finite \(ids \[3\]\)"):
        frame_from_msg(typename, msg)


def test_empty_frames_and_unknown_types() -> None:
    empty = LandmarkFrame(FRAME.stamp_ns, np.zeros(0, dtype=np.int64), np.zeros((0, 3)), "c")
    for kind in DETECTION_KINDS:
        typename, msg = message(kind, 2, empty)
        assert frame_from_msg(typename, msg).positions.shape == (0, 3)
    with pytest.raises(LogError, match="not a landmark detection type"):
        frame_from_msg("apriltag_msgs/msg/ApriltagArrayStamped", msg)
    with pytest.raises(ConfigError, match="unknown detection kind"):
        detection_msg("aruco", FRAME, 2)


def test_leading_slash_frames_are_normalised() -> None:
    typename, msg = message("lislam", 1)
    msg.header.frame_id = "/camera_optical"
    assert frame_from_msg(typename, msg).frame_id == "camera_optical"


@pytest.mark.parametrize("ros_version", [1, 2])
def test_pose_covariances_are_read_where_every_detection_has_one(ros_version: int) -> None:
    typename, msg = message("apriltag", ros_version)
    assert frame_from_msg(typename, msg).covariances is None  # all zero: unknown
    cov = np.zeros(36)
    cov[[0, 7, 14, 21, 28, 35]] = [1e-4, 2e-4, 9e-4, 1.0, 1.0, 1.0]
    cov[2] = cov[12] = 1e-5
    for d in msg.detections:
        d.pose.pose.covariance = cov.copy()
    got = frame_from_msg(typename, msg).covariances
    assert got is not None
    np.testing.assert_array_equal(got[1], [[1e-4, 0, 1e-5], [0, 2e-4, 0], [1e-5, 0, 9e-4]])
    msg.detections[0].pose.pose.covariance = np.zeros(36)
    assert frame_from_msg(typename, msg).covariances is None  # not every detection has one
    vtype, vmsg = message("vision", ros_version)
    for d in vmsg.detections:
        d.results[0].pose.covariance = cov.copy()
    assert frame_from_msg(vtype, vmsg).covariances is None  # bbox positions have none
    hyp = frame_from_msg(vtype, vmsg, DetectionRules(vision_position="hypothesis"))
    assert hyp.covariances is not None
