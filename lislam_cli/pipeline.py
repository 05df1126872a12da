"""``lislam run``: read a log, run the observer, write estimates and errors to MCAP.

Before streaming, the static transforms (``/tf_static``, then ``frames.transforms`` of the
configuration) and the IMU frame (``frames.imu``, else the first IMU message's frame_id)
are read. Then the inputs are converted as they are read — detections to landmark
frames in the IMU frame (``y_imu = R_IC y_cam + t_IC``, stamps plus
``detections.time_offset``), ground truth to the IMU's truth (``groundtruth.py``) — and
merged across topics in stamp order through a bounded reordering window
(``runblocks.Collector``); at equal stamps the order is: true map, IMU, ground truth,
landmark frame (so the estimate published at a stamp does not yet contain that stamp's
frame, see ``estimator.py``). The merged inputs are processed in blocks
(``runblocks.BlockRun``: the compiled observer core, vectorised errors and output
encoding); in CDR logs the fixed-layout IMU and PoseStamped/Vector3Stamped ground truth
are read straight from their bytes (``fastdecode``, ``truthbatch``). Memory does not
grow with the log's length. Output topics (names and types are part of the interface):

* ``/lislam/pose`` ``geometry_msgs/msg/PoseStamped``: the estimated body (IMU) pose;
* ``/lislam/odometry`` ``nav_msgs/msg/Odometry``: pose, body-frame velocity and gyro;
* ``/lislam/landmarks`` ``lislam_msgs/msg/LandmarkArray``: the map after each frame;
* ``/lislam/errors`` ``lislam_msgs/msg/ObserverErrors``: at ground-truth stamps;
* ``/lislam/groundtruth/pose`` ``geometry_msgs/msg/PoseStamped`` and
  ``/lislam/groundtruth/velocity`` ``geometry_msgs/msg/Vector3Stamped``: the truth of the
  IMU the errors were computed against (after composing body -> IMU);
* copies of the ground-truth topics.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import __version__, detections, fastdecode, messages, runblocks, schemas, so3
from .blockcore import IMU, NonFiniteEstimateError
from .config import RunConfig
from .errors import LislamError, LogError
from .evaluation import InstantErrors, TruthState
from .events import ImuSample, LandmarkFrame, LandmarkMap
from .frames import FrameTree, Transform, frame_to, normalize_frame, transforms_from_tf_msg
from .groundtruth import BodyPose, TruthAssembler, body_poses_from_msg, load_map_file
from .logread import Log, LogReader, RawMessage, TopicInfo, open_log
from .logwrite import McapLogWriter
from .messages import format_stamp
from .resolve import ResolvedTopics, resolve_topics
from .runblocks import (
    ERRORS_TOPIC,
    LANDMARKS_TOPIC,
    ODOMETRY_TOPIC,
    POSE_TOPIC,
    TRUTH_POSE_TOPIC,
    TRUTH_VELOCITY_TOPIC,
    BlockRun,
    Collector,
    Released,
)
from .truthbatch import PoseBatcher

__all__ = [
    "ErrorSummary",
    "ResolvedTopics",
    "RunResult",
    "default_output_path",
    "read_static_transforms",
    "resolve_topics",
    "run_log",
]

__all__ += [
    "ERRORS_TOPIC",
    "LANDMARKS_TOPIC",
    "ODOMETRY_TOPIC",
    "POSE_TOPIC",
    "TRUTH_POSE_TOPIC",
    "TRUTH_VELOCITY_TOPIC",
]
ProgressCallback = Callable[[int, int], None]

# Order of events that share a stamp (the collector releases them in this order).
_MAP, _IMU, _TRUTH, _FRAME = 0, 1, 2, 3

#: Inputs beyond these are corrupt, not physics (docs/bad-input.md): a run stops on them.
MAX_GYRO = 1e3  # [rad/s] (IMUs saturate at about 35)
MAX_ACCEL = 1e4  # [m/s^2] (about 1000 g; IMUs saturate at 16-200 g)
MAX_LANDMARK_RANGE = 1e6  # [m]


def _check_bounds(values: Any, limit: float, what: str, stamp_ns: int) -> None:
    """LogError for a value beyond ``limit`` (absurd: a corrupt sample)."""
    if not float(np.abs(values).max(initial=0.0)) <= limit:
        raise LogError(
            f"{what} at {format_stamp(stamp_ns)} is absurd: {np.asarray(values).tolist()} "
            f"(beyond {limit:g})"
        )


@dataclass(frozen=True)
class ErrorSummary:
    """Final and RMS errors over a run with ground truth."""

    samples: int
    final: InstantErrors
    rms_reduced_attitude: float
    rms_body_velocity: float
    rms_landmark: float


@dataclass(frozen=True)
class RunResult:
    """What a run read and wrote."""

    input_path: Path
    output_path: Path
    topics: ResolvedTopics
    start_ns: int
    end_ns: int
    message_counts: dict[str, int]
    frames_before_imu: int
    landmarks: int
    errors: ErrorSummary | None
    warnings: tuple[str, ...] = ()
    partial: str | None = None  # why the input was read only in part (a damaged file)

    @property
    def duration(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9


def default_output_path(input_path: Path) -> Path:
    """``<stem>.lislam.mcap`` beside the input (a bag directory: beside the directory)."""
    p = Path(input_path)
    return p.with_name(f"{p.stem if p.is_file() else p.name}.lislam.mcap")


@dataclass(frozen=True)
class _Copy:
    """A ground-truth message copied to the output as it is."""

    msgtype: str
    msg: Any


def _header_stamp(raw: RawMessage, path: Path) -> int:
    header = getattr(raw.msg, "header", None)
    if header is None:
        transforms = getattr(raw.msg, "transforms", None)  # tf2_msgs/TFMessage
        if transforms is not None:
            stamps = [messages.stamp_to_ns(t.header.stamp) for t in transforms]
            return max(stamps) if stamps else raw.log_time_ns
        raise LogError(f"{path}: topic {raw.topic}: message of type {raw.msgtype} has no header")
    return messages.stamp_to_ns(header.stamp)


def file_sha256(path: Path) -> str:
    """SHA-256 of a file, or of every file of a bag directory in name order."""
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        with f.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def read_static_transforms(reader: Log, topic: str | None, config: RunConfig) -> FrameTree:
    """The static transforms of ``topic`` (all of its messages) and then the config's."""
    tree = FrameTree()
    if topic is not None:
        for raw in reader.messages([topic]):
            try:
                for edge in transforms_from_tf_msg(raw.msg):
                    tree.add(edge)
            except LogError as err:
                raise LogError(
                    f"{reader.path}: topic {topic} at {format_stamp(raw.log_time_ns)}: {err}"
                ) from err
    for edge in config.frames.transforms:
        tree.add(edge)
    return tree


def _imu_frame(reader: Log, topic: str, config: RunConfig) -> str:
    """``frames.imu``, else the frame_id of the first IMU message ('' without one)."""
    if config.frames.imu is not None:
        return config.frames.imu
    for raw in reader.messages([topic]):
        return normalize_frame(raw.msg.header.frame_id)
    return ""


def _known(tree: FrameTree) -> str:
    edges = ", ".join(f"{e.parent}->{e.child}" for e in tree)
    return f"known: {edges}" if edges else "no static transform in the log or the config"


class _Inputs:
    """Converts raw messages to events as they are read (frames, truth)."""

    def __init__(
        self, config: RunConfig, topics: ResolvedTopics, tree: FrameTree, imu_frame: str, path: Path
    ) -> None:
        self.config = config
        self.topics = topics
        self.tree = tree
        self.imu_frame = imu_frame
        self.path = path
        self.rules = config.detections.rules
        self.offset_ns = config.detections.time_offset_ns
        self._to_imu: dict[str, Transform] = {}
        self._assembler = TruthAssembler(topics.ground_truth_velocity is not None)
        self._body: str | None = None  # the ground truth's body frame, once seen

    def events(self, raw: RawMessage, role: str) -> list[tuple[int, int, object]]:
        """``(stamp, order, event)`` of a raw message of ``role``."""
        if role == "imu":
            stamp = _header_stamp(raw, self.path)
            sample = messages.imu_from_msg(raw.msg, stamp)
            _check_bounds(sample.gyro, MAX_GYRO, "IMU angular velocity", stamp)
            _check_bounds(sample.accel, MAX_ACCEL, "IMU linear acceleration", stamp)
            return [(stamp, _IMU, sample)]
        if role == "landmarks":
            frame = self._frame(raw)
            far = np.abs(frame.positions).max(axis=1, initial=0.0) > MAX_LANDMARK_RANGE
            if far.any():
                raise LogError(
                    f"landmark position at {format_stamp(frame.stamp_ns)} is absurd (ids "
                    f"{frame.ids[far].tolist()} beyond {MAX_LANDMARK_RANGE:g} m)"
                )
            return [(frame.stamp_ns, _FRAME, frame)]
        stamp = _header_stamp(raw, self.path)
        out: list[tuple[int, int, object]] = [(stamp, _TRUTH, _Copy(raw.msgtype, raw.msg))]
        if role == "ground_truth_map":
            if self.config.ground_truth.map_file is None:
                out = [(stamp, _MAP, _Copy(raw.msgtype, raw.msg))]
                out.append((stamp, _MAP, messages.landmark_map_from_msg(raw.msg)))
        elif role == "ground_truth_velocity":
            if self.topics.ground_truth_pose is not None:  # a velocity alone is no truth
                self._truth_assembler().add_velocity(messages.velocity_from_msg(raw.msg))
        else:
            gt = self.config.ground_truth
            for pose in body_poses_from_msg(raw.msgtype, raw.msg, gt.world_frame, gt.body_frame):
                assembler = self._truth_assembler(pose)
                out += [(t.stamp_ns, _TRUTH, t) for t in assembler.add_pose(pose)]
        return out

    def finish(self) -> list[tuple[int, int, object]]:
        return [(t.stamp_ns, _TRUTH, t) for t in self._assembler.finish()]

    @property
    def truth_without_velocity(self) -> int:
        return self._assembler.without_velocity

    def _frame(self, raw: RawMessage) -> LandmarkFrame:
        frame = detections.frame_from_msg(raw.msgtype, raw.msg, self.rules)
        frame = LandmarkFrame(
            frame.stamp_ns + self.offset_ns, frame.ids, frame.positions, frame.frame_id
        )
        if frame.frame_id in ("", self.imu_frame):
            return LandmarkFrame(frame.stamp_ns, frame.ids, frame.positions, self.imu_frame)
        to_imu = self._to_imu.get(frame.frame_id)
        if to_imu is None:
            if not self.imu_frame:
                raise LogError(
                    f"at {format_stamp(frame.stamp_ns)}: landmarks are in frame "
                    f"'{frame.frame_id}' but the IMU messages name no frame; set config "
                    "frames.imu"
                )
            found = self.tree.lookup(self.imu_frame, frame.frame_id)
            if found is None:
                raise LogError(
                    f"at {format_stamp(frame.stamp_ns)}: landmarks are in frame "
                    f"'{frame.frame_id}' and no transform from it to the IMU frame "
                    f"'{self.imu_frame}' is known ({_known(self.tree)}; add one to "
                    "/tf_static or config frames.transforms)"
                )
            to_imu = self._to_imu[frame.frame_id] = found
        return frame_to(frame, to_imu, self.imu_frame)

    def pose_batcher(self, stamp_ns: int) -> PoseBatcher:
        """The batched assembler of a PoseStamped truth (body frame checked as the first
        pose's; see ``_truth_assembler``)."""
        assembler = self._truth_assembler(BodyPose(stamp_ns, "", "", np.eye(3), np.zeros(3)))
        return PoseBatcher(self.topics.ground_truth_velocity is not None, assembler.body_to_imu)

    def _truth_assembler(self, pose: BodyPose | None = None) -> TruthAssembler:
        """The assembler; the first pose fixes the body frame and its transform to the IMU."""
        if pose is None or self._body is not None:
            if pose is not None:
                self._check_body(pose)
            return self._assembler
        body = self._check_body(pose)
        if body and not self.imu_frame:
            raise LogError(
                f"at {format_stamp(pose.stamp_ns)}: the ground truth is the pose of frame "
                f"'{body}' but the IMU messages name no frame; set config frames.imu"
            )
        if body and body != self.imu_frame:
            T_BI = self.tree.lookup(body, self.imu_frame)
            if T_BI is None:
                raise LogError(
                    f"at {format_stamp(pose.stamp_ns)}: the ground truth is the pose of frame "
                    f"'{body}' and no transform from it to the IMU frame '{self.imu_frame}' "
                    f"is known ({_known(self.tree)}; add one to config frames.transforms)"
                )
            self._assembler.set_body_to_imu(T_BI)
        self._body = body
        return self._assembler

    def _check_body(self, pose: BodyPose) -> str:
        configured = self.config.ground_truth.body_frame
        if configured is not None and pose.body and pose.body != configured:
            raise LogError(
                f"at {format_stamp(pose.stamp_ns)}: the ground truth is the pose of frame "
                f"'{pose.body}', but config ground_truth.body_frame is '{configured}'"
            )
        body = pose.body or configured or self.imu_frame
        if self._body is not None and body != self._body:
            raise LogError(
                f"at {format_stamp(pose.stamp_ns)}: the ground truth changes its body frame "
                f"from '{self._body}' to '{body}'"
            )
        return body


class _Feed:
    """Converted inputs into the collector; a block is processed whenever one is full."""

    def __init__(self, inputs: _Inputs, collector: Collector, run: BlockRun, path: Path) -> None:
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
            elif isinstance(event, _Copy):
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
            raise LogError(
                f"{self.path}: topic {topic}: at {format_stamp(err.stamp_ns)}: the estimate is "
                f"no longer finite after this {what} (absurd input values?); nothing written"
            ) from err
        except LislamError as err:
            raise type(err)(f"{self.path}: {err}") from err


def _serialise(msg: Any, msgtype: str) -> bytes:
    return bytes(schemas.typestore().serialize_cdr(msg, msgtype))


class _Read:
    """The read loop: each message to its converter; the fixed-layout types of CDR logs
    (IMU, PoseStamped ground truth and its velocity) straight from their bytes."""

    def __init__(
        self,
        reader: Log,
        inputs: _Inputs,
        feed: _Feed,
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
        self.path = path
        self.window_ns = int(inputs.config.reorder_window * 1e9)
        pose_type = None if topics.ground_truth_pose is None else infos[topics.ground_truth_pose]
        self.batch_truth = (
            raw_reader is not None
            and pose_type is not None
            and schemas.normalize_msgtype(pose_type.msgtype) == schemas.POSE_STAMPED
        )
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
                self.generic(decode(topic, msgtype, log_time, raw), roles[topic], raw)
        if self.batcher is not None:
            self.collector.truths(self.batcher.complete(final=True))
        elif pose_topic is not None:
            self.feed.events(pose_topic, self.inputs.finish(), None)
        return done

    def raw_messages_decoded(self, roles: dict[str, str]) -> Iterator[RawMessage]:
        return self.reader.messages(list(roles))

    def generic(self, message: RawMessage, role: str, raw: bytes | None) -> None:
        try:
            events = self.inputs.events(message, role)
        except LogError as err:
            raise LogError(f"{self.path}: topic {message.topic}: {err}") from err
        self.feed.events(message.topic, events, raw)
        if self.collector.full:
            self.release()

    def release(self) -> None:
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
        if self.collector.full:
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
        if self.collector.full:
            self.release()


def run_log(
    input_path: Path,
    output_path: Path | None = None,
    config: RunConfig | None = None,
    *,
    force: bool = False,
    progress: ProgressCallback | None = None,
) -> RunResult:
    """Run the observer over a log and write ``output_path`` (atomically).

    Raises ``LogError`` for an unreadable or unsuitable log, ``OutputError`` when the
    output cannot be written; nothing is left behind on failure.
    """
    config = config or RunConfig()
    input_path = Path(input_path)
    out = Path(output_path) if output_path is not None else default_output_path(input_path)
    true_map = None
    if config.ground_truth.map_file is not None:
        world = config.ground_truth.world_frame or "world"
        true_map = load_map_file(config.ground_truth.map_file, world)
    with open_log(input_path) as reader:
        damage = reader.damage
        infos = reader.topics()
        topics = resolve_topics(infos, config, input_path)
        roles = topics.roles()
        tree = read_static_transforms(reader, topics.tf_static, config)
        imu_frame = _imu_frame(reader, topics.imu, config)
        inputs = _Inputs(config, topics, tree, imu_frame, input_path)
        total = sum(infos[t].count for t in roles)
        warnings: list[str] = []
        with McapLogWriter(out, force=force, inputs=(input_path,)) as writer:
            run = BlockRun(config, writer, imu_frame, true_map)
            collector = Collector(
                int(config.reorder_window * 1e9),
                str(input_path),
                topics.imu,
                runblocks.BLOCK_EVENTS,
            )
            feed = _Feed(inputs, collector, run, input_path)
            counts = dict.fromkeys(roles, 0)
            raw_reader = reader if isinstance(reader, LogReader) and reader.cdr else None
            read = _Read(reader, inputs, feed, raw_reader, topics, infos, input_path)
            done = read.all(counts, roles, total, progress)
            feed.process(collector.release(final=True))
            if progress is not None:
                progress(done, total)
            est = run.estimator
            if not est.started:
                raise LogError(f"{input_path}: topic {topics.imu}: no IMU message")
            if est.frames == 0:
                raise LogError(f"{input_path}: topic {topics.landmarks}: no landmark frame")
            without = inputs.truth_without_velocity + read.without_velocity
            if topics.ground_truth_pose is not None and without > 2:
                warnings.append(
                    f"{without} ground-truth poses had no velocity "
                    "(no velocity at their stamp, or a gap): no errors at their stamps"
                )
            if collector.late_truth:
                warnings.append(
                    f"{collector.late_truth} ground-truth samples completed after the reorder "
                    "window passed them: no errors at their stamps"
                )
            partial: dict[str, str] = {}
            if damage is not None:
                warnings.append(f"{input_path}: {damage.describe()}; read up to the damage")
                if damage.partial:
                    partial = {"partial": "true", "partial_reason": damage.describe()}
            writer.add_metadata(
                "lislam",
                {
                    **partial,
                    "version": __version__,
                    "input": input_path.name,
                    "input_sha256": file_sha256(input_path),
                    "config": yaml.safe_dump(config.as_dict(), sort_keys=True),
                    "imu_topic": topics.imu,
                    "landmark_topic": topics.landmarks,
                    "imu_frame": imu_frame,
                },
            )
    samples, last, rms_att, rms_vel, rms_lm = run.summary_values()
    summary = None
    if last is not None:
        summary = ErrorSummary(samples, last, rms_att, rms_vel, rms_lm)
    return RunResult(
        input_path=input_path,
        output_path=out,
        topics=topics,
        start_ns=run.first_ns or 0,
        end_ns=run.last_ns or 0,
        message_counts=counts,
        frames_before_imu=run.estimator.frames_before_imu,
        landmarks=run.estimator.landmarks,
        errors=summary,
        warnings=tuple(warnings),
        partial=partial.get("partial_reason"),
    )
