"""Tag transforms on /tf: ids from child frame names, grouping by stamp, the writer."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from lislam_cli.core.events import LandmarkFrame
from lislam_cli.errors import ConfigError, LogError
from lislam_cli.msgs import translate, typestore
from lislam_cli.msgs.tf_landmarks import (
    DEFAULT_ID_PATTERNS,
    TfIdRules,
    TfLandmarkGrouper,
    check_patterns,
    tf_items,
    tf_items_cdr,
    tf_landmarks_msg,
)


def _ts(stamp_ns: int, parent: str, child: str, xyz: tuple[float, float, float]) -> dict[str, Any]:
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return {
        "header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": parent},
        "child_frame_id": child,
        "transform": {
            "translation": dict(zip("xyz", xyz, strict=True)),
            "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        },
    }


def tf_msg(*transforms: dict[str, Any]) -> Any:
    return translate.build(
        {"transforms": list(transforms)}, typestore.TF_MESSAGE, typestore.typestore()
    )


@pytest.mark.parametrize(
    ("child", "expected"),
    [
        ("tag36h11:3", 3),
        ("36h11:17", 17),
        ("tag_5", 5),
        ("/tag_5", 5),  # ROS 1's leading slash
        ("aruco_12", 12),
        ("marker_0", 0),
        ("camera", None),
        ("tag36h11:x", None),
        ("tag16h5:3", None),  # another family: not by default
        ("my_tag_3", None),  # matched in full
        ("tag_3_link", None),
    ],
)
def test_default_patterns(child: str, expected: int | None) -> None:
    assert TfIdRules().landmark_id(child) == expected


def test_configured_patterns() -> None:
    rules = TfIdRules(check_patterns("k", [r"tag16h5:(\d+)", r"bundle_(\d+)"]))
    assert rules.landmark_id("tag16h5:3") == 3
    assert rules.landmark_id("bundle_40") == 40
    assert rules.landmark_id("tag36h11:3") is None
    assert check_patterns("k", DEFAULT_ID_PATTERNS) == DEFAULT_ID_PATTERNS


@pytest.mark.parametrize(
    ("given", "match"),
    [
        (["tag_(\\d+"], "is not a regular expression"),
        (["tag_\\d+"], "exactly one group"),
        (["(a)(\\d+)"], "exactly one group"),
        ([3], "must be a regular expression"),
        ([], "at least one pattern"),
    ],
)
def test_bad_patterns(given: list[Any], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        check_patterns("detections.tf_id_patterns", given)


def test_one_message_per_stamp_is_one_frame() -> None:
    """ROS 2 apriltag_ros: every tag of an image in one TFMessage."""
    g = TfLandmarkGrouper(TfIdRules())
    t0 = 10**9
    first = g.add(
        tf_msg(_ts(t0, "cam", "tag36h11:3", (1, 2, 3)), _ts(t0, "cam", "tag36h11:1", (4, 5, 6)))
    )
    assert first == []  # held until a later stamp (another tag may follow)
    (frame,) = g.add(tf_msg(_ts(t0 + 50_000_000, "cam", "tag36h11:3", (1, 1, 1))))
    assert (frame.stamp_ns, frame.frame_id) == (t0, "cam")
    assert frame.ids.tolist() == [3, 1]
    assert frame.positions.tolist() == [[1, 2, 3], [4, 5, 6]]
    (last,) = g.flush()
    assert last.stamp_ns == t0 + 50_000_000
    assert g.pending == 0


def test_one_message_per_tag_is_grouped() -> None:
    """ROS 1 apriltag_ros: one TFMessage per tag, all at the image's stamp; a joint's
    transform in between is not a landmark."""
    g = TfLandmarkGrouper(TfIdRules())
    t0 = 2 * 10**9
    out: list[LandmarkFrame] = []
    out += g.add(tf_msg(_ts(t0, "/cam", "/tag_4", (1, 0, 0))))
    out += g.add(tf_msg(_ts(t0 + 7, "base", "pan_link", (0, 0, 0))))
    out += g.add(tf_msg(_ts(t0, "/cam", "/tag_9", (2, 0, 0))))
    assert out == []
    out += g.add(tf_msg(_ts(t0 + 10**8, "/cam", "/tag_4", (3, 0, 0))))
    (frame,) = out
    assert frame.ids.tolist() == [4, 9]
    assert frame.frame_id == "cam"
    assert g.others == {("base", "pan_link")}


def test_flush_before_a_bound_and_late_transforms() -> None:
    g = TfLandmarkGrouper(TfIdRules())
    g.add(tf_msg(_ts(100, "cam", "tag_1", (1, 0, 0))))
    g.add(tf_msg(_ts(200, "cam2", "tag_2", (1, 0, 0))))  # completes stamp 100
    assert g.flush(150) == []
    (f,) = g.flush(201)
    assert f.stamp_ns == 200
    assert g.add(tf_msg(_ts(200, "cam2", "tag_3", (1, 0, 0)))) == []  # its frame is gone
    assert g.late == 1
    assert g.flush() == []


def test_two_cameras_at_one_stamp_are_two_frames() -> None:
    g = TfLandmarkGrouper(TfIdRules())
    g.add(tf_msg(_ts(100, "left", "tag_1", (1, 0, 0)), _ts(100, "right", "tag_1", (2, 0, 0))))
    frames = g.flush()
    assert [(f.stamp_ns, f.frame_id) for f in frames] == [(100, "left"), (100, "right")]


def test_bad_transforms() -> None:
    g = TfLandmarkGrouper(TfIdRules())
    with pytest.raises(LogError, match="landmark id 1 appears twice"):
        g.add(tf_msg(_ts(100, "cam", "tag_1", (1, 0, 0)), _ts(100, "cam", "tag36h11:1", (1, 0, 0))))
    with pytest.raises(LogError, match=r"not finite \(ids \[2\]\)"):
        g.add(tf_msg(_ts(300, "cam", "tag_2", (np.nan, 0, 0))))


@pytest.mark.parametrize(("version", "child"), [(1, "tag_7"), (2, "tag36h11:7")])
def test_writer_round_trip(version: int, child: str) -> None:
    frame = LandmarkFrame(
        5 * 10**9 + 3, np.array([7, 2]), np.array([[0.1, 0.2, 3.0], [-1.0, 0.5, 4.25]]), "camera"
    )
    typename, plain = tf_landmarks_msg(frame, version)
    assert typename == typestore.TF_MESSAGE
    store = typestore.ros1_typestore() if version == 1 else typestore.typestore()
    msg = translate.build(plain, typename, store)
    assert msg.transforms[0].child_frame_id == child
    g = TfLandmarkGrouper(TfIdRules())
    g.add(msg)
    (back,) = g.flush()
    assert back.stamp_ns == frame.stamp_ns
    assert back.frame_id == "camera"
    assert np.array_equal(back.ids, frame.ids)
    assert np.array_equal(back.positions, frame.positions)


@pytest.mark.parametrize("names", [("camera", "tag36h11:12"), ("c", "tag_7"), ("cam_x", "a")])
def test_cdr_items_equal_the_decoded_message(names: tuple[str, str]) -> None:
    """Strings of every length modulo the alignments, several transforms."""
    store = typestore.typestore()
    parent, child = names
    msg = tf_msg(
        _ts(10**9 + 5, parent, child, (0.25, -1.5, 3.0)),
        _ts(10**9 + 5, parent + "_b", child + "1", (1e-3, 2.0, -7.0)),
        _ts(2 * 10**9, "x", "tag_3", (4.0, 5.0, 6.0)),
    )
    raw = bytes(store.serialize_cdr(msg, typestore.TF_MESSAGE))
    assert tf_items_cdr(raw) == tf_items(msg)
    assert tf_items_cdr(raw[:-9]) is None  # truncated
    assert tf_items_cdr(b"\x01" + raw[1:]) is None  # big-endian: not read here
    empty = bytes(store.serialize_cdr(tf_msg(), typestore.TF_MESSAGE))
    assert tf_items_cdr(empty) == []
