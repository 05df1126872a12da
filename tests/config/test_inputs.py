"""The frames, detections and ground_truth sections: parsed, validated, written back."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lislam_cli.config.inputs import (
    DetectionConfig,
    FrameConfig,
    GroundTruthConfig,
    parse_detections,
    parse_frames,
    parse_ground_truth,
)
from lislam_cli.errors import ConfigError
from lislam_cli.msgs.detections import VISION_IDS, VISION_POSITIONS, DetectionRules


def test_empty_sections_are_the_defaults() -> None:
    assert parse_frames({}) == FrameConfig()
    assert parse_detections({}) == DetectionConfig()
    assert parse_ground_truth({}) == GroundTruthConfig()
    assert DetectionConfig().vision_id == VISION_IDS[0]
    assert DetectionConfig().vision_position == VISION_POSITIONS[0]


def test_a_static_transform_is_parsed_and_normalised() -> None:
    half = np.sqrt(0.5)
    frames = parse_frames(
        {
            "imu": "/imu_link",  # the ROS 1 leading slash is dropped
            "transforms": [
                {"parent": "imu_link", "child": "camera", "translation": [0.1, 0, 0],
                 "rotation_xyzw": [0, 0, 2 * half, 2 * half]},  # not unit: normalised
            ],
        }
    )  # fmt: skip
    assert frames.imu == "imu_link"
    (t,) = frames.transforms
    assert (t.parent, t.child) == ("imu_link", "camera")
    np.testing.assert_allclose(t.transform.translation, [0.1, 0.0, 0.0])
    np.testing.assert_allclose(t.transform.rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    back = frames.as_dict()
    assert back["imu"] == "imu_link"
    assert back["transforms"][0]["rotation_matrix"][0] == pytest.approx([0.0, -1.0, 0.0], abs=1e-12)


def test_a_transform_defaults_to_identity() -> None:
    (t,) = parse_frames({"transforms": [{"parent": "a", "child": "b"}]}).transforms
    np.testing.assert_array_equal(t.transform.rotation, np.eye(3))
    np.testing.assert_array_equal(t.transform.translation, np.zeros(3))


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"imu": "x", "extra": 1}, r"unknown config key frames\.extra"),
        ({"imu": ""}, r"frames\.imu must be a frame name"),
        ({"transforms": {"parent": "a"}}, r"frames\.transforms must be a list"),
        ({"transforms": [{"child": "b"}]}, r"frames\.transforms\[0\] needs parent"),
        ({"transforms": [{"parent": "a", "child": "/a"}]}, r"parent and child are both 'a'"),
        ({"transforms": [{"parent": "a", "child": "b", "translation": [1, 2]}]},
         r"translation must be a list of 3 numbers"),
        ({"transforms": [{"parent": "a", "child": "b", "translation": [1, 2, float("nan")]}]},
         r"translation\[2\] must be finite"),
        ({"transforms": [{"parent": "a", "child": "b", "rotation_xyzw": [0, 0, 0, True]}]},
         r"rotation_xyzw\[3\] must be a number"),
        ({"transforms": [{"parent": "a", "child": "b", "rotation_xyzw": [0, 0, 0, 0]}]},
         r"rotation_xyzw must be nonzero"),
        ({"transforms": ["a"]}, r"frames\.transforms\[0\] must be a mapping"),
    ],
)  # fmt: skip
def test_bad_frames_name_the_key(data: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_frames(data)


def test_detections() -> None:
    d = parse_detections(
        {"time_offset": -0.0125, "vision_id": "id", "vision_position": VISION_POSITIONS[-1]}
    )
    assert d.time_offset_ns == -12_500_000
    assert d.rules == DetectionRules("id", VISION_POSITIONS[-1])
    assert parse_detections(d.as_dict()) == d
    for bad, message in (
        ({"time_offset": True}, "time_offset must be a number"),
        ({"time_offset": float("inf")}, "time_offset must be a number"),
        ({"vision_id": "name"}, "vision_id must be one of class_id, id"),
        ({"offset": 1}, r"unknown config key detections\.offset"),
    ):
        with pytest.raises(ConfigError, match=message):
            parse_detections(bad)


def test_ground_truth_map_file_is_relative_to_the_config(tmp_path: Path) -> None:
    g = parse_ground_truth(
        {"body_frame": "/marker", "world_frame": "world", "map_file": "map.yaml"}, tmp_path
    )
    assert g == GroundTruthConfig("marker", "world", tmp_path / "map.yaml")
    assert g.as_dict() == {
        "body_frame": "marker",
        "world_frame": "world",
        "map_file": str(tmp_path / "map.yaml"),
    }
    absolute = parse_ground_truth({"map_file": "/data/map.csv"}, tmp_path)
    assert absolute.map_file == Path("/data/map.csv")
    assert absolute.as_dict() == {"map_file": "/data/map.csv"}  # unset frames left out
    assert parse_ground_truth({"map_file": "m.csv"}).map_file == Path("m.csv")
    with pytest.raises(ConfigError, match="map_file must be a path"):
        parse_ground_truth({"map_file": ""})
    with pytest.raises(ConfigError, match="world_frame must be a frame name"):
        parse_ground_truth({"world_frame": 3})


def test_pixel_corner_keys() -> None:
    d = parse_detections(
        {
            "tag_size": {"default": 0.16, "36h11": 0.2, 5: 0.05},
            "camera": {"intrinsics": [600, 610, 640, 512], "distortion": [0.1, -0.01, 0, 0]},
            "pixel_noise": 0.8,
            "max_tilt": 60,
        }
    )
    sizes = d.corners.sizes
    assert (sizes.by_id, sizes.by_family, sizes.default) == ({5: 0.05}, {"36h11": 0.2}, 0.16)
    assert (d.corners.pixel_noise, d.corners.max_tilt, d.corners.min_side) == (0.8, 60.0, 10.0)
    assert d.camera is not None
    assert (d.camera.fx, d.camera.fy, d.camera.distortion) == (600.0, 610.0, (0.1, -0.01, 0, 0, 0))
    assert parse_detections(d.as_dict()) == d
    assert parse_detections({"tag_size": 0.1}).corners.sizes.default == 0.1
    # the old sections' metadata is unchanged: no pixel-corner key unless set
    assert set(DetectionConfig().as_dict()) == {"time_offset", "vision_id", "vision_position"}
    for bad, message in (
        ({"tag_size": -0.1}, "tag_size must be positive"),
        ({"tag_size": {"a": "b"}}, r"tag_size\.a must be a number"),
        ({"camera": {"distortion": [0.1]}}, "needs intrinsics"),
        ({"camera": {"intrinsics": [1, 1, 1, 1], "distortion_model": "fisheye"}}, "not supported"),
        ({"max_tilt": 95}, "below 90 degrees"),
        ({"min_tag_side": 0}, "min_tag_side must be positive"),
    ):
        with pytest.raises(ConfigError, match=message):
            parse_detections(bad)
