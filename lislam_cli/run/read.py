"""The read loop of ``lislam run``: every message of the log to the collector.

Three ways, fastest first: an indexed MCAP file chunk by chunk (``logs.mcap_index``: the
fixed-layout messages of a chunk decoded as arrays, ``run.chunks``); a CDR log message by
message, the fixed-layout IMU and PoseStamped/Vector3Stamped ground truth straight from
their bytes (``msgs.decode``, ``run.truth_batch``); any log through its decoded messages.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

from lislam_cli.core import so3
from lislam_cli.core.events import ImuSample, LandmarkFrame, LandmarkMap, TruthState
from lislam_cli.errors import LislamError, LogError
from lislam_cli.logs.read import Log, LogReader, RawMessage, TopicInfo
from lislam_cli.msgs import conversions as messages
from lislam_cli.msgs import decode as fastdecode
from lislam_cli.msgs import typestore as schemas
from lislam_cli.msgs.conversions import format_stamp
from lislam_cli.msgs.tf_landmarks import TfItem, tf_items, tf_items_cdr
from lislam_cli.observer.blocks import IMU, NonFiniteEstimateError
from lislam_cli.run.groundtruth import body_poses_from_msg
from lislam_cli.run.inputs import MAX_ACCEL, MAX_GYRO, Copy, Inputs
from lislam_cli.run.reorder import Collector, Released
from lislam_cli.run.topics import ResolvedTopics
from lislam_cli.run.truth_batch import PoseBatcher

__all__ = ["BlockSink", "Feed", "ProgressCallback", "Read"]

ProgressCallback = Callable[[int, int], None]


class BlockSink(Protocol):
    """What the collected blocks go to (``run.blocks.BlockRun``, ``run.prepass.PrepassRun``)."""

    def process(self, block: Released) -> None: ...


class Feed:
    """Converted inputs into the collector; a block is processed whenever one is full."""

    def __init__(self, inputs: Inputs, collector: Collector, run: BlockSink, path: Path) -> None:
        self.inputs = inputs
        self.collector = collector
        self.run = run
        self.path = path

    def events(self, topic: str, events: list[tuple[int, int, object]], raw: bytes | None) -> None:
        c = self.collector
        for stamp, _, event in events:
            if isinstance(event, ImuSample):
                c.imu(topic, stamp, (*event.gyro.tolist(), *event.accel.tolist()))
            elif isinstance(event, LandmarkFrame):
                c.frame(topic, event)
            elif isinstance(event, TruthState):
                c.truth(topic, event)
            elif isinstance(event, LandmarkMap):
                c.true_map(topic, stamp, event)
            elif isinstance(event, Copy):
                msgtype = schemas.normalize_msgtype(event.msgtype)
                data = raw if raw is not None else _serialise(event.msg, msgtype)
                c.copy(topic, stamp, msgtype, data)

    def process(self, block: Released) -> None:
        try:
            self.run.process(block)
        except NonFiniteEstimateError as err:
            topic = block.imu_topic
            if err.kind != IMU:
                topic = next(t for t, f in block.frames if f.stamp_ns == err.stamp_ns)
            what = "IMU sample" if err.kind == IMU else "landmark frame"
            why = (
                f"{err.diverged} diverged: a local filter, lost by a start far from the truth "
                "or by long stretches with little in view; the observer converges from any start"
                if err.diverged
                else "absurd input values?"
            )
            raise LogError(
                f"{self.path}: topic {topic}: at {format_stamp(err.stamp_ns)}: the estimate is "
                f"no longer finite after this {what} ({why}); nothing written"
            ) from err
        except LislamError as err:
            raise type(err)(f"{self.path}: {err}") from err


def _serialise(msg: Any, msgtype: str) -> bytes:
    return bytes(schemas.typestore().serialize_cdr(msg, msgtype))


class Read:
    """The read loop: each message to its converter; the fixed-layout types of CDR logs
    (IMU, PoseStamped ground truth and its velocity) straight from their bytes."""

    def __init__(
        self,
        reader: Log,
        inputs: Inputs,
        feed: Feed,
        raw_reader: LogReader | None,
        topics: ResolvedTopics,
        infos: dict[str, TopicInfo],
        path: Path,
    ) -> None:
        self.reader = reader
        self.inputs = inputs
        self.feed = feed
        self.collector = feed.collector
        self.raw_reader = raw_reader
        self.topics = topics
        self.roles = topics.roles()
        self.infos = infos
        self.path = path
        self.window_ns = int(inputs.config.reorder_window * 1e9)
        pose_type = None if topics.ground_truth_pose is None else infos[topics.ground_truth_pose]
        #: PoseStamped ground truth: batched where the messages' bytes are read
        self.pose_stamped_truth = (
            pose_type is not None
            and schemas.normalize_msgtype(pose_type.msgtype) == schemas.POSE_STAMPED
        )
        self.batch_truth = raw_reader is not None and self.pose_stamped_truth
        self.batcher: PoseBatcher | None = None

    @property
    def without_velocity(self) -> int:
        return 0 if self.batcher is None else self.batcher.without_velocity

    def all(
        self,
        counts: dict[str, int],
        roles: dict[str, str],
        total: int,
        progress: ProgressCallback | None,
    ) -> int:
        """Read every message of ``roles``' topics; the number read."""
        done = 0
        imu_topic, pose_topic = self.topics.imu, self.topics.ground_truth_pose
        velocity_topic = self.topics.ground_truth_velocity
        if self.raw_reader is None:
            for message in self.raw_messages_decoded(roles):
                counts[message.topic] += 1
                done += 1
                if progress is not None and done % 4096 == 0:
                    progress(done, total)
                self.generic(message, roles[message.topic], None)
        else:
            decode = self.raw_reader.decode
            collector = self.collector
            for topic, msgtype, log_time, raw in self.raw_reader.raw_messages(list(roles)):
                counts[topic] += 1
                done += 1
                if progress is not None and done % 4096 == 0:
                    progress(done, total)
                if topic == imu_topic:
                    fast = fastdecode.imu(raw, MAX_GYRO, MAX_ACCEL)
                    if fast is not None:
                        collector.imu(topic, fast[0], fast[1])
                        if collector.full:
                            self.release()
                        continue
                elif self.batch_truth and topic == pose_topic:
                    self.pose(topic, msgtype, log_time, raw)
                    continue
                elif self.batch_truth and topic == velocity_topic:
                    self.velocity(topic, msgtype, log_time, raw)
                    continue
                elif topic == self.topics.landmarks and self.tf_fast(topic, raw):
                    if self.collector.full and not self.collector.prechecked:
                        self.release()
                    continue
                self.generic(decode(topic, msgtype, log_time, raw), roles[topic], raw)
        return done

    def finish(self) -> None:
        """The last truth samples and /tf landmark frames, after the last message."""
        self.flush_tf(None)
        pose_topic = self.topics.ground_truth_pose
        if self.batcher is not None:
            self.collector.truths(self.batcher.complete(final=True))
        elif pose_topic is not None:
            self.feed.events(pose_topic, self.inputs.finish(), None)

    def raw_messages_decoded(self, roles: dict[str, str]) -> Iterator[RawMessage]:
        return self.reader.messages(list(roles))

    def generic(self, message: RawMessage, role: str, raw: bytes | None) -> None:
        if role == "landmarks" and self.inputs.tf is not None:
            self.tf_message(message, raw)
        else:
            try:
                events = self.inputs.events(message, role)
            except LogError as err:
                raise LogError(f"{self.path}: topic {message.topic}: {err}") from err
            self.feed.events(message.topic, events, raw)
        if self.collector.full and not self.collector.prechecked:
            self.release()  # the chunk reader releases at the end of a chunk

    def tf_message(self, message: RawMessage, raw: bytes | None) -> None:
        """A decoded ``/tf`` message of the landmark topic (and its ground truth, when the
        topic is that too): see :meth:`tf_items`."""
        events: list[tuple[int, int, object]] = []
        try:
            items = tf_items(message.msg)
            if message.topic == self.topics.ground_truth_pose:
                events = self.inputs.events(message, "ground_truth_pose")
        except LogError as err:
            raise LogError(f"{self.path}: topic {message.topic}: {err}") from err
        self.tf_items(message.topic, items)
        self.feed.events(message.topic, events, raw)

    def tf_fast(self, topic: str, raw: bytes) -> bool:
        """A CDR ``/tf`` message of tag transforms only read from its bytes, if it can be."""
        if self.inputs.tf is None or topic == self.topics.ground_truth_pose:
            return False
        items = tf_items_cdr(raw)
        if items is None:
            return False
        self.tf_items(topic, items)
        return True

    def tf_items(self, topic: str, items: list[TfItem]) -> None:
        """The transforms of a ``/tf`` message of the landmark topic: its stamp (the first
        transform's, plus the time offset) checked against the window, the frames it
        completes collected."""
        try:
            if items:
                self.collector.check(topic, items[0][0] + self.inputs.offset_ns)
            frames = self.inputs.tf_frames(items)
        except LogError as err:
            raise LogError(f"{self.path}: topic {topic}: {err}") from err
        for frame in frames:
            self.collector.frame(topic, frame, checked=True)

    def flush_tf(self, before_ns: int | None) -> None:
        """The pending ``/tf`` landmark frames older than ``before_ns`` (``None``: all)
        collected: before a block is released past them."""
        if self.inputs.tf is None:
            return
        topic = self.topics.landmarks
        try:
            frames = self.inputs.flush_tf(before_ns)
        except LogError as err:
            raise LogError(f"{self.path}: topic {topic}: {err}") from err
        for frame in frames:
            self.collector.frame(topic, frame, checked=True)

    def release(self) -> None:
        self.flush_tf(self.collector.oldest)
        if self.batcher is not None:
            self.collector.truths(self.batcher.complete())
        self.feed.process(self.collector.release())

    def pose(self, topic: str, msgtype: str, log_time: int, raw: bytes) -> None:
        fast = fastdecode.pose_stamped(raw)
        if fast is None:  # decode it generically: the error, or its values
            assert self.raw_reader is not None
            message = self.raw_reader.decode(topic, msgtype, log_time, raw)
            try:
                (pose,) = body_poses_from_msg(msgtype, message.msg)
            except LogError as err:
                raise LogError(f"{self.path}: topic {topic}: {err}") from err
            stamp = pose.stamp_ns
            values = (*pose.position.tolist(), *so3.to_quaternion_xyzw(pose.rotation).tolist())
            fast = stamp, tuple(values)
        stamp, values = fast
        batcher = self.batcher
        if batcher is None:
            batcher = self.batcher = self.inputs.pose_batcher(stamp)
        batcher.add_pose(stamp, values)
        self.collector.copy(topic, stamp, schemas.POSE_STAMPED, raw)
        first = batcher.first_pending_ns
        if batcher.pending >= 64 or (first is not None and stamp - first > self.window_ns // 4):
            self.collector.truths(batcher.complete())
        if self.collector.full and not self.collector.prechecked:
            self.release()

    def velocity(self, topic: str, msgtype: str, log_time: int, raw: bytes) -> None:
        fast = fastdecode.vector3_stamped(raw)
        if fast is None:
            assert self.raw_reader is not None
            message = self.raw_reader.decode(topic, msgtype, log_time, raw)
            try:
                v = messages.velocity_from_msg(message.msg)
            except LogError as err:
                raise LogError(f"{self.path}: topic {topic}: {err}") from err
            fast = v.stamp_ns, (float(v.velocity[0]), float(v.velocity[1]), float(v.velocity[2]))
        stamp, vector = fast
        if self.batcher is None:
            self.batcher = self.inputs.pose_batcher(stamp)
        self.batcher.add_velocity(stamp, vector)
        self.collector.copy(topic, stamp, schemas.normalize_msgtype(msgtype), raw)
        if self.collector.full and not self.collector.prechecked:
            self.release()
