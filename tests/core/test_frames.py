"""Rigid transforms and the static frame tree: composition in both directions, no identity."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lislam_cli.core import so3
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.core.frames import (
    FrameTree,
    StaticTransform,
    Transform,
    frame_to,
    normalize_frame,
    transforms_from_tf_msg,
)
from lislam_cli.errors import LogError

vec = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(np.array)


def random_transform(rv: np.ndarray, t: np.ndarray) -> Transform:
    return Transform(so3.exp(rv), t)


@given(vec, vec, vec, vec, vec)
def test_compose_inverse_apply(r1: np.ndarray, t1: np.ndarray, r2: np.ndarray, t2: np.ndarray,
                               p: np.ndarray) -> None:  # fmt: skip
    a, b = random_transform(r1, t1), random_transform(r2, t2)
    assert np.allclose(a.compose(b).apply(p), a.apply(b.apply(p)))
    assert np.allclose(a.inverse().apply(a.apply(p)), p)
    ident = a.compose(a.inverse())
    assert np.allclose(ident.rotation, np.eye(3))
    assert np.allclose(ident.translation, 0.0)


def tree() -> tuple[FrameTree, dict[str, Transform]]:
    """base_link with an imu and a camera mount, the camera's optical frame below it."""
    t = {
        "base_link->imu": Transform(so3.exp(np.array([0.0, 0.0, 0.3])), np.array([0.1, 0, 0.2])),
        "base_link->mount": Transform(so3.exp(np.array([0.2, 0.1, 0.0])), np.array([0.3, 0, 0])),
        "mount->optical": Transform(so3.exp(np.array([-1.2, 0.0, -1.2])), np.array([0, 0.05, 0])),
    }
    edges = [StaticTransform(k.split("->")[0], k.split("->")[1], v) for k, v in t.items()]
    return FrameTree(edges), t


def test_chain_through_a_common_parent() -> None:
    ft, t = tree()
    got = ft.lookup("imu", "optical")
    assert got is not None
    expected = (
        t["base_link->imu"].inverse().compose(t["base_link->mount"]).compose(t["mount->optical"])
    )
    p = np.array([0.4, -0.2, 2.0])
    assert np.allclose(got.apply(p), expected.apply(p))
    back = ft.lookup("optical", "imu")
    assert back is not None
    assert np.allclose(back.apply(got.apply(p)), p)
    assert ft.frames() == ["base_link", "imu", "mount", "optical"]
    assert len(ft) == 3


def test_unknown_frames_are_none_not_identity() -> None:
    ft, _ = tree()
    assert ft.lookup("imu", "camera") is None
    assert ft.lookup("imu", "imu") is not None
    ft.add(StaticTransform("odom", "camera", Transform.identity()))
    assert ft.lookup("imu", "camera") is None  # a separate tree


def test_later_transform_of_a_child_replaces_the_earlier() -> None:
    ft, _ = tree()
    new = Transform(np.eye(3), np.array([9.0, 0.0, 0.0]))
    ft.add(StaticTransform("base_link", "imu", new))
    got = ft.lookup("base_link", "imu")
    assert got is not None
    assert got.translation.tolist() == [9.0, 0.0, 0.0]


def test_bad_edges() -> None:
    with pytest.raises(LogError, match="bad static transform"):
        FrameTree([StaticTransform("a", "a", Transform.identity())])
    with pytest.raises(LogError, match="bad static transform"):
        FrameTree([StaticTransform("", "a", Transform.identity())])


def tf_msg(parent: str, child: str, t: list[float], q: list[float]) -> SimpleNamespace:
    def ns(**kw: object) -> SimpleNamespace:
        return SimpleNamespace(**kw)

    return ns(
        transforms=[
            ns(
                header=ns(frame_id=parent, stamp=ns(sec=0, nanosec=0)),
                child_frame_id=child,
                transform=ns(
                    translation=ns(x=t[0], y=t[1], z=t[2]),
                    rotation=ns(x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
            )
        ]
    )


def test_tf_message() -> None:
    (edge,) = transforms_from_tf_msg(tf_msg("/base", "cam", [1, 2, 3], [0, 0, 0, 2.0]))
    assert (edge.parent, edge.child) == ("base", "cam")
    assert np.allclose(edge.transform.rotation, np.eye(3))
    with pytest.raises(LogError, match="base -> cam is not finite or has a zero quaternion"):
        transforms_from_tf_msg(tf_msg("base", "cam", [1, 2, 3], [0, 0, 0, 0]))
    with pytest.raises(LogError, match="not finite"):
        transforms_from_tf_msg(tf_msg("base", "cam", [float("nan"), 2, 3], [0, 0, 0, 1]))
    assert normalize_frame("/imu") == "imu"


def test_frame_to() -> None:
    f = LandmarkFrame(5, np.array([1, 2]), np.array([[1.0, 0, 0], [0, 1.0, 0]]), "cam")
    t = Transform(so3.exp(np.array([0.0, 0.0, np.pi / 2])), np.array([0.0, 0.0, 1.0]))
    g = frame_to(f, t, "imu")
    assert (g.frame_id, g.stamp_ns, g.ids.tolist()) == ("imu", 5, [1, 2])
    assert np.allclose(g.positions, [[0, 1, 1], [-1, 0, 1]])
    empty = LandmarkFrame(5, np.zeros(0, dtype=np.int64), np.zeros((0, 3)), "cam")
    assert frame_to(empty, t, "imu").positions.shape == (0, 3)


def test_frame_to_rotates_covariances() -> None:
    rng = np.random.default_rng(5)
    A = rng.normal(size=(4, 3, 3))
    cov = np.einsum("mij,mkj->mik", A, A)
    R = so3.exp(np.array([0.4, -1.1, 0.7]))
    frame = LandmarkFrame(1, np.arange(4), rng.normal(size=(4, 3)), "cam", cov)
    moved = frame_to(frame, Transform(R, np.array([1.0, 2.0, 3.0])), "imu")
    assert moved.covariances is not None
    np.testing.assert_allclose(moved.covariances, R @ cov @ R.T, atol=1e-14)
    plain = LandmarkFrame(1, np.arange(4), frame.positions, "cam")
    assert frame_to(plain, Transform(R, np.zeros(3)), "imu").covariances is None
