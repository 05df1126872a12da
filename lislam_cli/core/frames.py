"""Coordinate frames: rigid transforms and the static transform tree of a log.

A :class:`Transform` ``T_AB`` maps coordinates in frame ``B`` to frame ``A``:
``p_A = T_AB.rotation @ p_B + T_AB.translation`` (the pose of ``B`` in ``A``, as
``geometry_msgs/TransformStamped`` with ``header.frame_id = A``, ``child_frame_id = B``).
The :class:`FrameTree` holds static transforms (``/tf_static`` and the configuration)
and composes chains through the tree in both directions, e.g. a camera frame to the
IMU frame through a common ``base_link``. A lookup between frames with no known chain
is ``None``, never a silent identity.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lislam_cli.core import so3
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.errors import LogError

__all__ = [
    "FrameTree",
    "StaticTransform",
    "Transform",
    "frame_to",
    "normalize_frame",
    "rotate_covariances",
    "transforms_from_tf_msg",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Transform:
    """``p_A = rotation @ p_B + translation`` (the pose of frame B in frame A)."""

    rotation: Array
    translation: Array

    @staticmethod
    def identity() -> Transform:
        return Transform(np.eye(3), np.zeros(3))

    @staticmethod
    def of(rotation: ArrayLike, translation: ArrayLike) -> Transform:
        """A transform from any array-likes (copied to float64)."""
        r = np.array(rotation, dtype=np.float64).reshape(3, 3)
        t = np.array(translation, dtype=np.float64).reshape(3)
        return Transform(r, t)

    @staticmethod
    def from_quaternion(translation: ArrayLike, quaternion_xyzw: ArrayLike) -> Transform:
        """From a translation and a non-zero quaternion in ROS order (normalised)."""
        return Transform(
            so3.from_quaternion_xyzw(np.asarray(quaternion_xyzw, dtype=np.float64)),
            np.array(translation, dtype=np.float64).reshape(3),
        )

    def compose(self, other: Transform) -> Transform:
        """``T_AC = T_AB ∘ T_BC`` for ``self = T_AB``, ``other = T_BC``."""
        return Transform(
            self.rotation @ other.rotation, self.rotation @ other.translation + self.translation
        )

    def inverse(self) -> Transform:
        """``T_BA`` for ``self = T_AB``."""
        rt = self.rotation.T
        return Transform(rt, -(rt @ self.translation))

    def apply(self, points: Array) -> Array:
        """``p_A`` of points ``p_B`` (shape ``(m, 3)`` or ``(3,)``)."""
        out: Array = points @ self.rotation.T + self.translation
        return out


@dataclass(frozen=True)
class StaticTransform:
    """A named edge of the tree: the pose of ``child`` in ``parent``."""

    parent: str
    child: str
    transform: Transform


class FrameTree:
    """Static transforms; :meth:`lookup` composes chains in both directions.

    As in tf, every frame has at most one parent: a later transform of the same child
    replaces the earlier one (so configuration added after ``/tf_static`` overrides it).
    """

    def __init__(self, transforms: Iterable[StaticTransform] = ()) -> None:
        self._by_child: dict[str, StaticTransform] = {}
        for t in transforms:
            self.add(t)

    def add(self, edge: StaticTransform) -> None:
        """Add (or replace) the transform of ``edge.child``."""
        if not edge.parent or not edge.child or edge.parent == edge.child:
            msg = f"bad static transform {edge.parent!r} -> {edge.child!r}"
            raise LogError(msg)
        self._by_child[edge.child] = edge

    def __iter__(self) -> Iterator[StaticTransform]:
        """The edges, sorted by child frame."""
        return iter(sorted(self._by_child.values(), key=lambda e: (e.child, e.parent)))

    def __len__(self) -> int:
        return len(self._by_child)

    def frames(self) -> list[str]:
        """Every frame named by an edge, sorted."""
        names = {e.child for e in self._by_child.values()}
        names |= {e.parent for e in self._by_child.values()}
        return sorted(names)

    def lookup(self, target: str, source: str) -> Transform | None:
        """``T_target_source`` (``p_target = T p_source``), or ``None`` without a chain."""
        if target == source:
            return Transform.identity()
        # Breadth-first search over the undirected tree, from source to target.
        neighbours: dict[str, list[tuple[str, Transform]]] = {}
        for e in self._by_child.values():
            # p_parent = T p_child, and p_child = T^-1 p_parent
            neighbours.setdefault(e.child, []).append((e.parent, e.transform))
            neighbours.setdefault(e.parent, []).append((e.child, e.transform.inverse()))
        # reached[f] = T_f_source
        reached: dict[str, Transform] = {source: Transform.identity()}
        queue = deque([source])
        while queue:
            frame = queue.popleft()
            for nxt, t_nxt_frame in sorted(neighbours.get(frame, []), key=lambda n: n[0]):
                if nxt in reached:
                    continue
                reached[nxt] = t_nxt_frame.compose(reached[frame])
                if nxt == target:
                    return reached[nxt]
                queue.append(nxt)
        return None


def normalize_frame(name: str) -> str:
    """A frame id without the leading ``/`` that ROS 1 tf allowed (``/base_link``)."""
    return str(name).lstrip("/")


def frame_to(frame: LandmarkFrame, transform: Transform, frame_id: str) -> LandmarkFrame:
    """The landmark frame expressed in ``frame_id`` (``transform`` maps its frame there)."""
    cov = frame.covariances
    return LandmarkFrame(
        stamp_ns=frame.stamp_ns,
        ids=frame.ids,
        positions=transform.apply(frame.positions).reshape(-1, 3),
        frame_id=frame_id,
        covariances=None if cov is None else rotate_covariances(transform.rotation, cov),
    )


def rotate_covariances(R: Array, cov: Array) -> Array:
    """``R C_j R^T`` for covariances ``(m, 3, 3)``: sums in index order (CPU-independent)."""
    C = np.asarray(cov, dtype=np.float64).reshape(-1, 3, 3)
    RC = R[None, :, 0, None] * C[:, None, 0, :] + R[None, :, 1, None] * C[:, None, 1, :]
    RC = RC + R[None, :, 2, None] * C[:, None, 2, :]
    out = RC[:, :, None, 0] * R[None, None, :, 0] + RC[:, :, None, 1] * R[None, None, :, 1]
    out = out + RC[:, :, None, 2] * R[None, None, :, 2]
    return np.asarray(0.5 * (out + out.transpose(0, 2, 1)), dtype=np.float64)


def transforms_from_tf_msg(msg: Any) -> list[StaticTransform]:
    """The edges of a ``tf2_msgs/TFMessage`` (non-finite or zero rotations: LogError)."""
    out = []
    for ts in msg.transforms:
        parent = normalize_frame(ts.header.frame_id)
        child = normalize_frame(ts.child_frame_id)
        tr, q = ts.transform.translation, ts.transform.rotation
        t = np.array([tr.x, tr.y, tr.z], dtype=np.float64)
        quat = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(quat)) and quat @ quat > 0.0):
            msg_ = f"transform {parent} -> {child} is not finite or has a zero quaternion"
            raise LogError(msg_)
        out.append(StaticTransform(parent, child, Transform.from_quaternion(t, quat)))
    return out
