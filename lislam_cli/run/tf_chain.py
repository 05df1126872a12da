"""Detection frames to the IMU frame through moving joints: dynamic ``/tf`` chains.

A camera on a pan-tilt unit, an arm or a gimbal has its transform on ``/tf``, not
``/tf_static``. :class:`FrameChains` maps a detection frame to the IMU frame: through the
static tree alone when it can (composed once, cached), else through the static tree and
the dynamic transforms of the log's ``/tf`` topics, interpolated at each detection's stamp
(``core.tf_chain``). The dynamic transforms are read on first need, in one pass over the
``/tf`` topics (``read_dynamic_edges``: every transform whose child is not a landmark of
``detections.tf_id_patterns``; 104 bytes a sample held in memory). A detection whose
stamp lies outside the samples of an edge of its chain is skipped and counted per edge.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lislam_cli.core.frames import FrameTree, Transform, normalize_frame
from lislam_cli.core.tf_chain import DynamicEdges, DynamicTransform, Hop, chain_at, find_chain
from lislam_cli.errors import LogError
from lislam_cli.logs.read import Log, open_log
from lislam_cli.logs.types import TopicInfo
from lislam_cli.msgs import typestore
from lislam_cli.msgs.conversions import format_stamp, stamp_to_ns
from lislam_cli.msgs.detections import DETECTION_TYPES
from lislam_cli.msgs.tf_landmarks import TfIdRules
from lislam_cli.run.topics import is_truth_name

__all__ = [
    "SAMPLE_MESSAGES",
    "FrameChains",
    "TfSample",
    "dynamic_tf_topics",
    "read_dynamic_edges",
    "sample_tf_topic",
    "tf_landmark_topics",
]

#: ``/tf`` messages read to find whether a topic carries tag transforms
SAMPLE_MESSAGES = 5000


@dataclass(frozen=True)
class TfSample:
    """What the first messages of a ``TFMessage`` topic hold: landmark ids (and their
    child frames) and the other transforms ``(parent, child)``."""

    topic: str
    messages: int
    ids: tuple[int, ...]
    landmark_children: tuple[str, ...]
    others: tuple[tuple[str, str], ...]


def dynamic_tf_topics(infos: Mapping[str, TopicInfo], static_topic: str | None) -> list[str]:
    """The ``TFMessage`` topics but the static one (and lislam's outputs)."""
    return sorted(
        t
        for t, i in infos.items()
        if typestore.normalize_msgtype(i.msgtype) == typestore.TF_MESSAGE
        and t != static_topic
        and not t.rstrip("/").endswith("tf_static")
        and not t.startswith("/lislam/")
    )


def sample_tf_topic(
    log: Log, topic: str, rules: TfIdRules, limit: int, *, stop_at_landmark: bool = False
) -> TfSample:
    """The landmarks and other transforms of the first ``limit`` messages of ``topic``."""
    ids: set[int] = set()
    children: set[str] = set()
    others: set[tuple[str, str]] = set()
    n = 0
    for raw in itertools.islice(log.messages([topic]), limit):
        n += 1
        for ts in raw.msg.transforms:
            child = normalize_frame(ts.child_frame_id)
            i = rules.landmark_id(child)
            if i is None:
                others.add((normalize_frame(ts.header.frame_id), child))
            else:
                ids.add(i)
                children.add(child)
        if stop_at_landmark and ids:
            break
    return TfSample(topic, n, tuple(sorted(ids)), tuple(sorted(children)), tuple(sorted(others)))


def tf_landmark_topics(
    log: Log, infos: Mapping[str, TopicInfo], static_topic: str | None, rules: TfIdRules
) -> list[str]:
    """The dynamic ``TFMessage`` topics whose first :data:`SAMPLE_MESSAGES` messages hold a
    landmark transform; sampled only when the log has no detection topic."""
    for t, i in infos.items():
        kind = typestore.normalize_msgtype(i.msgtype)
        if kind in DETECTION_TYPES and not (kind == typestore.LANDMARK_ARRAY and is_truth_name(t)):
            return []
    out = []
    for topic in dynamic_tf_topics(infos, static_topic):
        if sample_tf_topic(log, topic, rules, SAMPLE_MESSAGES, stop_at_landmark=True).ids:
            out.append(topic)
    return out


def read_dynamic_edges(path: Path, topics: list[str], rules: TfIdRules) -> DynamicEdges:
    """Every non-landmark transform of ``topics`` (``tf2_msgs/TFMessage``) in ``path``."""
    edges = DynamicEdges()
    with open_log(path) as log:
        for raw in log.messages(topics):
            for ts in raw.msg.transforms:
                child = normalize_frame(ts.child_frame_id)
                if rules.landmark_id(child) is not None:
                    continue
                parent = normalize_frame(ts.header.frame_id)
                tr, q = ts.transform.translation, ts.transform.rotation
                t = np.array([tr.x, tr.y, tr.z], dtype=np.float64)
                quat = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
                stamp = stamp_to_ns(ts.header.stamp)
                if not (np.all(np.isfinite(t)) and np.all(np.isfinite(quat)) and quat @ quat > 0):
                    raise LogError(
                        f"{path}: topic {raw.topic} at {format_stamp(stamp)}: transform "
                        f"{parent} -> {child} is not finite or has a zero quaternion"
                    )
                if parent and child and parent != child:
                    edges.add(parent, child, stamp, Transform.from_quaternion(t, quat))
    return edges


class FrameChains:
    """Detection frame -> IMU frame, at a stamp: static chains cached, dynamic ones
    interpolated (see the module docstring)."""

    def __init__(
        self,
        tree: FrameTree,
        imu_frame: str,
        load_dynamic: Callable[[], DynamicEdges] | None = None,
    ) -> None:
        self.tree = tree
        self.imu_frame = imu_frame
        self._load = load_dynamic
        self._static: dict[str, Transform] = {}
        self._dynamic_chains: dict[str, list[Hop] | None] = {}
        self._edges: dict[str, DynamicTransform] | None = None
        self._conflicts: dict[str, set[str]] = {}
        #: detections skipped, per dynamic edge ``(parent, child)`` whose span missed them
        self.skipped: dict[tuple[str, str], int] = {}
        self.spans: dict[tuple[str, str], tuple[int, int]] = {}

    def dynamic(self) -> dict[str, DynamicTransform]:
        """The dynamic transforms (read on first call; none without a ``/tf`` topic)."""
        if self._edges is None:
            edges = self._load() if self._load is not None else DynamicEdges()
            self._edges = edges.build()
            self._conflicts = edges.conflicts
        return self._edges

    def to_imu(self, frame_id: str, stamp_ns: int) -> Transform | DynamicTransform | None:
        """``T_IC`` at ``stamp_ns``; the dynamic edge whose span misses the stamp (the
        detection is then skipped and counted); ``None`` without any chain."""
        found = self._static.get(frame_id)
        if found is not None:
            return found
        if frame_id not in self._dynamic_chains:
            static = self.tree.lookup(self.imu_frame, frame_id)
            if static is not None:
                self._static[frame_id] = static
                return static
            hops = find_chain(self.tree, self.dynamic(), self.imu_frame, frame_id, self._conflicts)
            self._dynamic_chains[frame_id] = hops
        hops = self._dynamic_chains[frame_id]
        if hops is None:
            return None
        out = chain_at(hops, stamp_ns)
        if isinstance(out, DynamicTransform):
            key = (out.parent, out.child)
            self.skipped[key] = self.skipped.get(key, 0) + 1
            self.spans[key] = out.span
        return out

    def known(self) -> str:
        """The transforms known, for an error message."""
        edges = [f"{e.parent}->{e.child}" for e in self.tree]
        if self._edges:
            edges += [f"{e.parent}->{e.child} (/tf)" for e in self._edges.values()]
        if not edges:
            return "no static transform in the log or the config"
        return f"known: {', '.join(edges)}"

    def skip_warnings(self) -> list[str]:
        """One line per dynamic edge that missed detections."""
        out = []
        for (parent, child), n in sorted(self.skipped.items()):
            lo, hi = self.spans[parent, child]
            out.append(
                f"{n} landmark frames skipped: their stamps lie outside the /tf samples of "
                f"{parent} -> {child} ({format_stamp(lo)} to {format_stamp(hi)})"
            )
        return out
