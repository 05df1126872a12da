"""``lislam run``: read a log, run the observer, write estimates and errors to MCAP.

Before streaming, the static transforms (``/tf_static``, then ``frames.transforms`` of the
configuration) and the IMU frame (``frames.imu``, else the first IMU message's frame_id)
are read. Then the inputs are converted as they are read — detections to landmark
frames in the IMU frame (``y_imu = R_IC y_cam + t_IC``, stamps plus
``detections.time_offset``), ground truth to the IMU's truth (``groundtruth.py``) — and
merged across topics in stamp order through a bounded reordering window; at equal stamps
the order is: true map, IMU, ground truth, landmark frame (so the estimate published at a
stamp does not yet contain that stamp's frame, see ``estimator.py``). Memory does not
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
import heapq
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import __version__, cdr, detections, messages, schemas
from .config import RunConfig
from .errors import LislamError, LogError
from .estimator import Estimator
from .evaluation import InstantErrors, TruthState, instant_errors
from .events import ImuSample, LandmarkFrame, LandmarkMap
from .frames import FrameTree, Transform, frame_to, normalize_frame, transforms_from_tf_msg
from .groundtruth import BodyPose, TruthAssembler, body_poses_from_msg, load_map_file
from .innovation import INNOVATION_TOPIC, innovation_msg
from .logread import Log, RawMessage, open_log
from .logwrite import McapLogWriter
from .messages import format_stamp
from .resolve import ResolvedTopics, resolve_topics

__all__ = [
    "ErrorSummary",
    "ResolvedTopics",
    "RunResult",
    "default_output_path",
    "read_static_transforms",
    "resolve_topics",
    "run_log",
]

POSE_TOPIC = "/lislam/pose"
ODOMETRY_TOPIC = "/lislam/odometry"
LANDMARKS_TOPIC = "/lislam/landmarks"
ERRORS_TOPIC = "/lislam/errors"
TRUTH_POSE_TOPIC = "/lislam/groundtruth/pose"
TRUTH_VELOCITY_TOPIC = "/lislam/groundtruth/velocity"

ProgressCallback = Callable[[int, int], None]

# Order of events that share a stamp.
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


@dataclass(order=True)
class _Queued:
    stamp_ns: int
    order: int
    seq: int
    topic: str = field(compare=False)
    event: object = field(compare=False)


class _Reorder:
    """Release items in stamp order once they are ``window`` older than the newest stamp
    seen; an input message older than one already released is an error."""

    def __init__(self, window_ns: int, path: Path) -> None:
        self._heap: list[_Queued] = []
        self._window = window_ns
        self._newest = -(2**63)
        self._released = -(2**63)
        self._path = path
        self.late_truth = 0

    def push(self, item: _Queued) -> Iterator[_Queued]:
        if item.stamp_ns < self._released:
            if isinstance(item.event, TruthState):  # completed one pose late: skip it
                self.late_truth += 1
                return
            late = (self._released - item.stamp_ns) * 1e-9
            raise LogError(
                f"{self._path}: topic {item.topic}: stamp {_fmt(item.stamp_ns)} goes back "
                f"{late:.6f} s, more than the reorder window {self._window * 1e-9:g} s"
            )
        heapq.heappush(self._heap, item)
        self._newest = max(self._newest, item.stamp_ns)
        while self._heap and self._newest - self._heap[0].stamp_ns > self._window:
            yield self._pop()

    def flush(self) -> Iterator[_Queued]:
        while self._heap:
            yield self._pop()

    def _pop(self) -> _Queued:
        item = heapq.heappop(self._heap)
        self._released = item.stamp_ns
        return item


def _fmt(stamp_ns: int) -> str:
    return f"{stamp_ns // 10**9}.{stamp_ns % 10**9:09d}"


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


class _Run:
    """The state of one run: estimator, true map, accumulated errors."""

    def __init__(
        self, config: RunConfig, writer: McapLogWriter, path: Path, imu_frame: str
    ) -> None:
        self.config = config
        self.writer = writer
        self.path = path
        self.estimator = Estimator(config.observer, config.initial)
        self.true_map: LandmarkMap | None = None
        self.imu_frame = imu_frame
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.err_sq = np.zeros(3)
        self.err_lm_count = 0
        self.err_samples = 0
        self.last_errors: InstantErrors | None = None

    def handle(self, item: _Queued) -> None:
        try:
            self._handle(item)
            if isinstance(item.event, (ImuSample, LandmarkFrame)):
                self._check_finite(item)
        except LogError as err:
            raise LogError(f"{self.path}: topic {item.topic}: {err}") from err
        except LislamError as err:
            raise type(err)(
                f"{self.path}: topic {item.topic}: at {_fmt(item.stamp_ns)}: {err}"
            ) from err

    def _check_finite(self, item: _Queued) -> None:
        """Refuse a non-finite estimate (absurd inputs): never write garbage."""
        if not self.estimator.started:
            return
        s = self.estimator.state
        total = float(s.R.sum() + s.v.sum() + s.x.sum() + s.p.sum())
        if not math.isfinite(total):
            raise LogError(
                f"at {format_stamp(item.stamp_ns)}: the estimate is no longer finite after this "
                f"{'IMU sample' if isinstance(item.event, ImuSample) else 'landmark frame'} "
                "(absurd input values?); nothing written"
            )

    def _handle(self, item: _Queued) -> None:
        ev = item.event
        if isinstance(ev, ImuSample):
            self._imu(ev)
        elif isinstance(ev, LandmarkFrame):
            self._frame(ev)
        elif isinstance(ev, _Copy):
            self.writer.write(
                item.topic, schemas.normalize_msgtype(ev.msgtype), ev.msg, item.stamp_ns
            )
        elif isinstance(ev, LandmarkMap):
            self.true_map = ev
        elif isinstance(ev, TruthState):
            self._truth(ev)

    def _imu(self, sample: ImuSample) -> None:
        if self.first_ns is None:
            self.first_ns = sample.stamp_ns
        self.last_ns = sample.stamp_ns
        state = self.estimator.on_imu(sample)
        frame = self.config.map_frame
        child = self.imu_frame or "imu"
        # pre-serialised CDR (cdr.py: the bytes of messages.*_msg, without the objects)
        pose = cdr.pose_bytes(state.R, state.x)
        stamp = state.stamp_ns
        self.writer.write_raw(
            POSE_TOPIC,
            schemas.POSE_STAMPED,
            cdr.pose_stamped(stamp, frame, state.R, state.x, pose),
            stamp,
        )
        odometry = cdr.odometry(
            stamp, frame, child, state.R, state.x, state.R.T @ state.v, sample.gyro, pose
        )
        self.writer.write_raw(ODOMETRY_TOPIC, schemas.ODOMETRY, odometry, stamp)

    def _frame(self, frame: LandmarkFrame) -> None:
        correction = self.estimator.on_frame(frame)
        if correction is None:
            return
        state = self.estimator.state
        self.writer.write_raw(
            LANDMARKS_TOPIC,
            schemas.LANDMARK_ARRAY,
            cdr.landmark_array(state.stamp_ns, self.config.map_frame, state.ids, state.p),
            state.stamp_ns,
        )
        self.writer.write(
            INNOVATION_TOPIC,
            schemas.INNOVATION,
            innovation_msg(correction, self.config.map_frame),
            state.stamp_ns,
        )

    def _truth(self, truth: TruthState) -> None:
        world = self.config.map_frame
        stamp = truth.stamp_ns
        self.writer.write_raw(
            TRUTH_POSE_TOPIC,
            schemas.POSE_STAMPED,
            cdr.pose_stamped(stamp, world, truth.R, truth.x),
            stamp,
        )
        self.writer.write_raw(
            TRUTH_VELOCITY_TOPIC,
            schemas.VECTOR3_STAMPED,
            cdr.vector3_stamped(stamp, world, truth.v),
            stamp,
        )
        if not self.estimator.started or stamp < self.estimator.state.stamp_ns:
            return
        state = self.estimator.state_at(stamp)
        self._record(instant_errors(truth, state, self.true_map, self.config.observer))

    def _record(self, e: InstantErrors) -> None:
        self.err_samples += 1
        self.err_sq[0] += e.reduced_attitude**2
        self.err_sq[1] += e.body_velocity**2
        self.err_sq[2] += float(e.landmark_errors @ e.landmark_errors)
        self.err_lm_count += len(e.landmark_errors)
        self.last_errors = e
        self.writer.write_raw(
            ERRORS_TOPIC,
            schemas.OBSERVER_ERRORS,
            cdr.observer_errors(
                e.stamp_ns,
                self.config.map_frame,
                reduced_attitude_error=e.reduced_attitude,
                body_velocity_error=e.body_velocity,
                landmark_ids=e.landmark_ids,
                landmark_errors=e.landmark_errors,
                max_landmark_error=e.max_landmark,
                lyapunov=e.lyapunov,
                roll_error=e.roll,
                pitch_error=e.pitch,
                yaw_error=e.yaw,
                position_error=e.position,
            ),
            e.stamp_ns,
        )

    def summary(self) -> ErrorSummary | None:
        if self.last_errors is None:
            return None
        n = self.err_samples
        return ErrorSummary(
            samples=n,
            final=self.last_errors,
            rms_reduced_attitude=math.sqrt(self.err_sq[0] / n),
            rms_body_velocity=math.sqrt(self.err_sq[1] / n),
            rms_landmark=math.sqrt(self.err_sq[2] / max(self.err_lm_count, 1)),
        )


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
            run = _Run(config, writer, input_path, imu_frame)
            run.true_map = true_map
            counts = dict.fromkeys(roles, 0)
            reorder = _Reorder(int(config.reorder_window * 1e9), input_path)
            seq = 0
            done = 0

            def push(topic: str, events: list[tuple[int, int, object]]) -> None:
                nonlocal seq
                for stamp, order, event in events:
                    for ready in reorder.push(_Queued(stamp, order, seq, topic, event)):
                        run.handle(ready)
                    seq += 1

            for raw in reader.messages(list(roles)):
                role = roles[raw.topic]
                counts[raw.topic] += 1
                try:
                    events = inputs.events(raw, role)
                except LogError as err:
                    raise LogError(f"{input_path}: topic {raw.topic}: {err}") from err
                push(raw.topic, events)
                done += 1
                if progress is not None and done % 2000 == 0:
                    progress(done, total)
            if topics.ground_truth_pose is not None:
                push(topics.ground_truth_pose, inputs.finish())
            for ready in reorder.flush():
                run.handle(ready)
            if progress is not None:
                progress(done, total)
            if not run.estimator.started:
                raise LogError(f"{input_path}: topic {topics.imu}: no IMU message")
            if run.estimator.counts().frames == 0:
                raise LogError(f"{input_path}: topic {topics.landmarks}: no landmark frame")
            if topics.ground_truth_pose is not None and inputs.truth_without_velocity > 2:
                warnings.append(
                    f"{inputs.truth_without_velocity} ground-truth poses had no velocity "
                    "(no velocity at their stamp, or a gap): no errors at their stamps"
                )
            if reorder.late_truth:
                warnings.append(
                    f"{reorder.late_truth} ground-truth samples completed after the reorder "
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
    est = run.estimator.counts()
    return RunResult(
        input_path=input_path,
        output_path=out,
        topics=topics,
        start_ns=run.first_ns or 0,
        end_ns=run.last_ns or 0,
        message_counts=counts,
        frames_before_imu=est.frames_before_imu,
        landmarks=est.landmarks,
        errors=run.summary(),
        warnings=tuple(warnings),
        partial=partial.get("partial_reason"),
    )
