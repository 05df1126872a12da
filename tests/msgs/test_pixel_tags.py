"""Pixel-corner tags: every type decoded, positions by IPPE, drops counted, covariances."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from lislam_cli.core.camera import PinholeCamera
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.errors import ConfigError, LogError
from lislam_cli.msgs import translate
from lislam_cli.msgs import typestore as schemas
from lislam_cli.msgs.pixel_tags import (
    APRILTAG_ROS2_ARRAY,
    CAMERA_INFO,
    FIDUCIAL_ARRAY,
    TAGSLAM_ARRAY,
    CornerRules,
    TagSizes,
    camera_from_msg,
    camera_info_msg,
    corner_covariance,
    corners_msg,
    frame_from_corners,
    pixel_tags_from_msg,
)

CAMERA = PinholeCamera(540.0, 530.0, 640.0, 512.0, (-0.05, 0.01, 0.0005, -0.0003, 0.0), "cam")
RESOLUTION = (1280, 1024)
TRUTH = LandmarkFrame(
    1_700_000_000_250_000_000,
    np.array([7, 3, 12], dtype=np.int64),
    np.array([[0.5, -0.25, 3.0], [-1.0, 0.4, 4.5], [0.2, 0.1, 1.5]]),
    "cam",
)
RULES = CornerRules(TagSizes(default=0.2))


def _store(ros_version: int) -> Any:
    return schemas.ros1_typestore() if ros_version == 1 else schemas.typestore()


def _message(ros_version: int, noise: float = 0.0, frame: LandmarkFrame = TRUTH) -> tuple[str, Any]:
    rng = np.random.default_rng(0)
    typename, plain = corners_msg(frame, CAMERA, 0.2, RESOLUTION, noise, rng, ros_version)
    return typename, translate.build(plain, typename, _store(ros_version))


@pytest.mark.parametrize("ros_version", [1, 2])
def test_written_corners_give_the_positions_back(ros_version: int) -> None:
    typename, msg = _message(ros_version)
    assert typename == (TAGSLAM_ARRAY if ros_version == 1 else APRILTAG_ROS2_ARRAY)
    tags = pixel_tags_from_msg(typename, msg)
    assert (tags.stamp_ns, tags.frame_id, tags.families) == (TRUTH.stamp_ns, "cam", ("36h11",) * 3)
    assert (tags.homographies is None) == (ros_version == 1)
    frame, drops = frame_from_corners(tags, CAMERA, RULES)
    assert sum(drops.values()) == 0
    np.testing.assert_array_equal(frame.ids, TRUTH.ids)
    assert np.abs(frame.positions - TRUTH.positions).max() < 1e-9
    assert frame.covariances is not None
    assert frame.covariances.shape == (3, 3, 3)


def test_fiducial_vertices_and_the_flat_corner_layout() -> None:
    _, msg = _message(2)
    tags = pixel_tags_from_msg(APRILTAG_ROS2_ARRAY, msg)
    fiducials = [
        {"fiducial_id": int(i), "direction": 0}
        | {f"{c}{k}": float(tags.corners[j, k, n]) for k in range(4) for n, c in enumerate("xy")}
        for j, i in enumerate(tags.ids.tolist())
    ]
    plain = {
        "header": {"stamp": {"sec": 1, "nanosec": 5}, "frame_id": "cam"},
        "fiducials": fiducials,
    }
    for version in (1, 2):
        fid = translate.build(plain, FIDUCIAL_ARRAY, _store(version))
        got = pixel_tags_from_msg(FIDUCIAL_ARRAY, fid)
        np.testing.assert_array_equal(got.corners, tags.corners)
        assert got.families == ("", "", "")
        assert got.stamp_ns == 1_000_000_005

    flat = SimpleNamespace(id=4, family="36h11", corners=[float(c) for c in tags.corners[0].flat])
    old = SimpleNamespace(header=msg.header, detections=[flat])  # apriltag_msgs 1.x: float64[8]
    got = pixel_tags_from_msg(APRILTAG_ROS2_ARRAY, old)
    np.testing.assert_array_equal(got.corners[0], tags.corners[0])


@pytest.mark.parametrize("ros_version", [1, 2])
def test_camera_info_round_trip(ros_version: int) -> None:
    plain = camera_info_msg(CAMERA, RESOLUTION, 5, ros_version)
    msg = translate.build(plain, CAMERA_INFO, _store(ros_version))
    assert camera_from_msg(msg) == CAMERA


def test_tag_sizes_by_id_then_family_then_default() -> None:
    sizes = TagSizes({3: 0.1}, {"36h11": 0.2}, 0.3)
    assert (sizes.size(3, "36h11"), sizes.size(4, "36h11"), sizes.size(4, "")) == (0.1, 0.2, 0.3)
    with pytest.raises(
        ConfigError, match=r"tag 4 \(family '16h5'\) has no size: set config detections.tag_size"
    ):
        TagSizes({3: 0.1}, {"36h11": 0.2}).size(4, "16h5")


def test_bad_tags_are_dropped_and_counted() -> None:
    _, msg = _message(2)
    tags = pixel_tags_from_msg(APRILTAG_ROS2_ARRAY, msg)
    corners = tags.corners.copy()
    corners[1, 2] += (8.0, -6.0)  # not a square any more
    bad = type(tags)(tags.stamp_ns, tags.frame_id, tags.ids, tags.families, corners)
    frame, drops = frame_from_corners(bad, CAMERA, RULES)
    assert drops == {"too small": 0, "not a square": 1, "too oblique": 0}
    assert frame.ids.tolist() == [7, 12]
    far = frame_from_corners(tags, CAMERA, CornerRules(TagSizes(default=0.2), min_side=40.0))
    assert far[1]["too small"] == 2  # tags 7 and 3 are 36 and 24 px wide
    strict = frame_from_corners(tags, CAMERA, CornerRules(TagSizes(default=0.2), max_tilt=5.0))
    assert strict[1]["too oblique"] == 3  # every simulated tag is tilted
    twice = type(tags)(tags.stamp_ns, "cam", np.array([1, 1, 2]), tags.families, tags.corners)
    with pytest.raises(LogError, match="tag id 1 appears twice"):
        frame_from_corners(twice, CAMERA, RULES)


def test_corner_covariance_is_range_squared_along_the_line_of_sight() -> None:
    p = np.array([[0.0, 0.0, 4.0], [3.0, 0.0, 4.0]])
    cov = corner_covariance(p, 500.0, np.array([0.2, 0.2]), 0.5)
    np.testing.assert_allclose(
        np.diag(cov[0]), [(0.5 * 0.5 * 4 / 500) ** 2] * 2 + [(0.5 * 16 / 100) ** 2]
    )
    n = p[1] / 5.0
    assert n @ cov[1] @ n == pytest.approx((0.5 * 25 / 100) ** 2)
    assert np.linalg.eigvalsh(cov[1]).min() == pytest.approx((0.25 * 5 / 500) ** 2)
