"""The display messages (markers, paths, static transforms) against rosbags' CDR."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.core.frames import StaticTransform, Transform
from lislam_cli.errors import OutputError
from lislam_cli.msgs import scene
from lislam_cli.msgs import typestore as schemas
from lislam_cli.msgs.cdr_batch import quaternions_xyzw

FRAMES = ("map", "ma", "m", "world", "a_longer_frame")


def _rotations(rng: np.random.Generator, k: int) -> NDArray[np.float64]:
    return np.array([so3.exp(rng.normal(size=3)) for _ in range(k)]).reshape(k, 3, 3)


def _canonical(data: bytes, typename: str) -> object:
    """The message of ``data``; its bytes must be what rosbags writes for it."""
    store = schemas.typestore()
    msg = store.deserialize_cdr(data, typename)
    assert bytes(store.serialize_cdr(msg, typename)) == data
    return msg


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("n", [0, 1, 2, 7])
def test_marker_rows_are_rosbags_bytes_with_spheres_and_text_ids(frame: str, n: int) -> None:
    rng = np.random.default_rng(n)
    ids = rng.choice(np.array([0, 3, 17, 123456, 2**40, -5, 99]), n, replace=False)
    stamps = np.array([7, 1_700_000_000_123_456_789, 2], dtype=np.int64)
    p = rng.normal(size=(3, n, 3))
    rows = scene.marker_rows(stamps, frame, ids, p, scene.ESTIMATE_STYLE)
    style = scene.ESTIMATE_STYLE
    for k in range(3):
        msg = _canonical(rows[k].tobytes(), schemas.MARKER_ARRAY)
        markers = msg.markers  # type: ignore[attr-defined]
        assert len(markers) == 2 * n
        for j, i in enumerate(ids.tolist()):
            sphere, text = markers[j], markers[n + j]
            marker_id = i if abs(i) < 2**31 else j
            assert (sphere.ns, sphere.id, sphere.type, sphere.action) == (
                style.namespace,
                marker_id,
                2,
                0,
            )
            assert (text.ns, text.id, text.type, text.text) == (
                f"{style.namespace}/ids",
                marker_id,
                9,
                str(i),
            )
            for m in (sphere, text):
                assert m.header.frame_id == frame
                assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == stamps[k]
                assert m.pose.orientation.w == 1.0
            pos = sphere.pose.position
            assert [pos.x, pos.y, pos.z] == p[k, j].tolist()
            assert text.pose.position.z > pos.z
            assert sphere.scale.x == style.diameter
            assert sphere.color.a == pytest.approx(style.color[3])


def test_marker_rows_reject_stamps_outside_builtin_time() -> None:
    with pytest.raises(OutputError, match="outside the range"):
        scene.marker_rows(
            np.array([-1]), "map", np.array([1]), np.zeros((1, 1, 3)), scene.TRUTH_STYLE
        )


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("m", [0, 1, 2, 5])
def test_path_message_is_rosbags_bytes(frame: str, m: int) -> None:
    rng = np.random.default_rng(m)
    stamps = np.arange(m, dtype=np.int64) * 100_000_007 + 3
    R, x = _rotations(rng, m), rng.normal(size=(m, 3))
    msg = _canonical(scene.path_message(99, frame, stamps, R, x), schemas.PATH)
    assert msg.header.frame_id == frame  # type: ignore[attr-defined]
    poses = msg.poses  # type: ignore[attr-defined]
    assert len(poses) == m
    q = quaternions_xyzw(R)
    for k, pose in enumerate(poses):
        assert pose.header.frame_id == frame
        assert pose.header.stamp.sec * 10**9 + pose.header.stamp.nanosec == stamps[k]
        p, o = pose.pose.position, pose.pose.orientation
        assert [p.x, p.y, p.z, o.x, o.y, o.z, o.w] == [*x[k].tolist(), *q[k].tolist()]


def test_tf_message_holds_every_transform() -> None:
    rng = np.random.default_rng(2)
    R, x = _rotations(rng, 3), rng.normal(size=(3, 3))
    edges = [
        StaticTransform(f"p{k}" * (k + 1), f"c{k}", Transform.of(R[k], x[k])) for k in range(3)
    ]
    msg = _canonical(scene.tf_message(1_500_000_000, edges), schemas.TF_MESSAGE)
    transforms = msg.transforms  # type: ignore[attr-defined]
    assert [(t.header.frame_id, t.child_frame_id) for t in transforms] == [
        (e.parent, e.child) for e in edges
    ]
    for k, t in enumerate(transforms):
        assert (t.header.stamp.sec, t.header.stamp.nanosec) == (1, 500_000_000)
        v = t.transform.translation
        assert [v.x, v.y, v.z] == x[k].tolist()
        q = t.transform.rotation
        assert [q.x, q.y, q.z, q.w] == quaternions_xyzw(R[k])[0].tolist()
    assert _canonical(scene.tf_message(0, []), schemas.TF_MESSAGE).transforms == []  # type: ignore[attr-defined]


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("n", [0, 1, 3, 7])
def test_cloud_message_is_rosbags_bytes_with_a_point_per_landmark(frame: str, n: int) -> None:
    rng = np.random.default_rng(n)
    ids = rng.choice(np.array([0, 3, 17, 123456, 2**40, -5, 99]), n, replace=False)
    p = rng.normal(size=(n, 3)) * 10
    msg = _canonical(scene.cloud_message(1_700_000_000_5, frame, ids, p), schemas.POINT_CLOUD2)
    m: Any = msg
    assert m.header.frame_id == frame
    assert (m.height, m.width, m.point_step, m.row_step) == (1, n, 16, 16 * n)
    assert [(f.name, f.offset, f.datatype, f.count) for f in m.fields] == [
        ("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("id", 12, 5, 1)
    ]  # fmt: skip
    assert (m.is_bigendian, m.is_dense) == (False, True)
    points = np.frombuffer(m.data.tobytes(), dtype=[("xyz", "<f4", 3), ("id", "<i4")])
    np.testing.assert_allclose(points["xyz"], p, rtol=1e-7)
    assert points["id"].tolist() == [i if abs(i) < 2**31 else j for j, i in enumerate(ids)]
