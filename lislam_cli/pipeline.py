"""``lislam run``: read a log, run the observer, write estimates and errors to MCAP.

Inputs are merged across topics in header-stamp order through a bounded reordering
window; at equal stamps the order is: true map, IMU, ground truth, landmark frame (so the
estimate published at a stamp does not yet contain that stamp's frame, see
``estimator.py``). Output topics (names and types are part of the interface):

* ``/lislam/pose`` ``geometry_msgs/msg/PoseStamped``: the estimated body (IMU) pose;
* ``/lislam/odometry`` ``nav_msgs/msg/Odometry``: pose, body-frame velocity and gyro;
* ``/lislam/landmarks`` ``lislam_msgs/msg/LandmarkArray``: the map after each frame;
* ``/lislam/errors`` ``lislam_msgs/msg/ObserverErrors``: at ground-truth stamps;
* copies of the ground-truth topics.
"""

from __future__ import annotations

import hashlib
import heapq
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from . import __version__, messages, schemas
from .config import RunConfig, TopicConfig
from .errors import LislamError, LogError
from .estimator import Estimator
from .evaluation import InstantErrors, TruthState, instant_errors
from .events import GroundTruthPose, GroundTruthVelocity, ImuSample, LandmarkFrame, LandmarkMap
from .logread import RawMessage, TopicInfo, find_topics, open_log
from .logwrite import McapLogWriter

__all__ = [
    "ErrorSummary",
    "ResolvedTopics",
    "RunResult",
    "default_output_path",
    "resolve_topics",
    "run_log",
]

POSE_TOPIC = "/lislam/pose"
ODOMETRY_TOPIC = "/lislam/odometry"
LANDMARKS_TOPIC = "/lislam/landmarks"
ERRORS_TOPIC = "/lislam/errors"

ProgressCallback = Callable[[int, int], None]

# Order of events that share a stamp.
_MAP, _IMU, _TRUTH, _FRAME = 0, 1, 2, 3


@dataclass(frozen=True)
class ResolvedTopics:
    """The topics a run uses (``None``: absent from the log)."""

    imu: str
    landmarks: str
    ground_truth_pose: str | None
    ground_truth_velocity: str | None
    ground_truth_map: str | None

    def roles(self) -> dict[str, str]:
        """Topic name to role."""
        out = {self.imu: "imu", self.landmarks: "landmarks"}
        for role in ("ground_truth_pose", "ground_truth_velocity", "ground_truth_map"):
            topic = getattr(self, role)
            if topic is not None:
                out[topic] = role
        return out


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

    @property
    def duration(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9


def default_output_path(input_path: Path) -> Path:
    """``<stem>.lislam.mcap`` beside the input (a bag directory: beside the directory)."""
    p = Path(input_path)
    return p.with_name(f"{p.stem if p.is_file() else p.name}.lislam.mcap")


def _is_truth_name(topic: str) -> bool:
    t = topic.lower()
    return any(key in t for key in ("groundtruth", "ground_truth", "mocap", "vicon"))


def _pick(
    role: str,
    key: str,
    configured: str | None,
    topics: dict[str, TopicInfo],
    candidates: list[str],
    required: bool,
    path: Path,
) -> str | None:
    if configured is not None:
        if configured not in topics:
            raise LogError(f"{path}: topic {configured} (config topics.{key}) is not in the log")
        return configured
    if len(candidates) == 1:
        return candidates[0]
    if len(candidates) > 1:
        raise LogError(
            f"{path}: several {role} topics ({', '.join(sorted(candidates))}); "
            f"choose one with config key topics.{key}"
        )
    if required:
        raise LogError(f"{path}: no {role} topic in the log")
    return None


def resolve_topics(topics: dict[str, TopicInfo], cfg: TopicConfig, path: Path) -> ResolvedTopics:
    """Choose the topics by configuration, else by message type (unique candidate).

    Landmark arrays on a topic named like ground truth (``groundtruth``, ``mocap``,
    ``vicon``) are the true map; others are detections. Outputs of an earlier run
    (``/lislam/...``) are never inputs.
    """
    own = {t: i for t, i in topics.items() if not t.startswith("/lislam/")}
    arrays = find_topics(own, schemas.LANDMARK_ARRAY)
    imu = _pick("IMU", "imu", cfg.imu, topics, find_topics(own, schemas.IMU), True, path)
    lms = _pick(
        "landmark",
        "landmarks",
        cfg.landmarks,
        topics,
        [t for t in arrays if not _is_truth_name(t)],
        True,
        path,
    )
    pose = _pick(
        "ground-truth pose",
        "ground_truth_pose",
        cfg.ground_truth_pose,
        topics,
        find_topics(own, schemas.POSE_STAMPED),
        False,
        path,
    )
    vel = _pick(
        "ground-truth velocity",
        "ground_truth_velocity",
        cfg.ground_truth_velocity,
        topics,
        find_topics(own, schemas.VECTOR3_STAMPED),
        False,
        path,
    )
    true_map = _pick(
        "true landmark map",
        "ground_truth_map",
        cfg.ground_truth_map,
        topics,
        [t for t in arrays if _is_truth_name(t)],
        False,
        path,
    )
    if imu is None or lms is None:  # pragma: no cover - _pick raised already
        raise LogError(f"{path}: missing IMU or landmark topic")
    return ResolvedTopics(imu, lms, pose, vel, true_map)


@dataclass(order=True)
class _Queued:
    stamp_ns: int
    order: int
    seq: int
    topic: str = field(compare=False)
    role: str = field(compare=False)
    msgtype: str = field(compare=False)
    msg: object = field(compare=False)


class _Reorder:
    """Release messages in header-stamp order once they are ``window`` older than the
    newest stamp seen; a message older than one already released is an error."""

    def __init__(self, window_ns: int, path: Path) -> None:
        self._heap: list[_Queued] = []
        self._window = window_ns
        self._newest = -(2**63)
        self._released = -(2**63)
        self._seq = 0
        self._path = path

    def push(self, item: _Queued) -> Iterator[_Queued]:
        if item.stamp_ns < self._released:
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


_ORDER = {
    "ground_truth_map": _MAP,
    "imu": _IMU,
    "ground_truth_pose": _TRUTH,
    "ground_truth_velocity": _TRUTH,
    "landmarks": _FRAME,
}


def _header_stamp(raw: RawMessage, path: Path) -> int:
    header = getattr(raw.msg, "header", None)
    if header is None:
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


class _Run:
    """The state of one run: estimator, pending ground truth, accumulated errors."""

    def __init__(
        self, config: RunConfig, topics: ResolvedTopics, writer: McapLogWriter, path: Path
    ) -> None:
        self.config = config
        self.topics = topics
        self.writer = writer
        self.path = path
        self.estimator = Estimator(config.observer, config.initial)
        self.true_map: LandmarkMap | None = None
        self.poses: dict[int, GroundTruthPose] = {}
        self.velocities: dict[int, GroundTruthVelocity] = {}
        self.imu_frame = ""
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.err_sq = np.zeros(3)
        self.err_lm_count = 0
        self.err_samples = 0
        self.last_errors: InstantErrors | None = None

    def handle(self, item: _Queued) -> None:
        try:
            self._handle(item)
        except LogError as err:
            raise LogError(f"{self.path}: topic {item.topic}: {err}") from err
        except LislamError as err:
            raise type(err)(
                f"{self.path}: topic {item.topic}: at {_fmt(item.stamp_ns)}: {err}"
            ) from err

    def _handle(self, item: _Queued) -> None:
        role = item.role
        if role == "imu":
            self._imu(messages.imu_from_msg(item.msg, item.stamp_ns))
        elif role == "landmarks":
            self._frame(messages.landmarks_from_msg(item.msg))
        else:
            self.writer.write(item.topic, item.msgtype, item.msg, item.stamp_ns)
            if role == "ground_truth_map":
                self.true_map = messages.landmark_map_from_msg(item.msg)
            elif role == "ground_truth_pose":
                pose = messages.pose_from_msg(item.msg)
                self.poses[pose.stamp_ns] = pose
                self._truth(pose.stamp_ns)
            else:
                vel = messages.velocity_from_msg(item.msg)
                self.velocities[vel.stamp_ns] = vel
                self._truth(vel.stamp_ns)

    def _imu(self, sample: ImuSample) -> None:
        if self.first_ns is None:
            self.first_ns = sample.stamp_ns
            self.imu_frame = sample.frame_id
        self.last_ns = sample.stamp_ns
        state = self.estimator.on_imu(sample)
        frame = self.config.map_frame
        child = self.imu_frame or "imu"
        self.writer.write(
            POSE_TOPIC,
            schemas.POSE_STAMPED,
            messages.pose_stamped_msg(state.stamp_ns, frame, state.R, state.x),
            state.stamp_ns,
        )
        self.writer.write(
            ODOMETRY_TOPIC,
            schemas.ODOMETRY,
            messages.odometry_msg(
                state.stamp_ns, frame, child, state.R, state.x, state.R.T @ state.v, sample.gyro
            ),
            state.stamp_ns,
        )

    def _frame(self, frame: LandmarkFrame) -> None:
        if self.estimator.started and frame.frame_id not in ("", self.imu_frame):
            raise LogError(
                f"at {_fmt(frame.stamp_ns)}: landmarks are in frame '{frame.frame_id}' but the "
                f"IMU is '{self.imu_frame}', and no transform between them is known"
            )
        if not np.all(np.isfinite(frame.positions)):
            raise LogError(f"at {_fmt(frame.stamp_ns)}: landmark position is NaN or Inf")
        if self.estimator.on_frame(frame) is None:
            return
        state = self.estimator.state
        self.writer.write(
            LANDMARKS_TOPIC,
            schemas.LANDMARK_ARRAY,
            messages.landmarks_to_msg(state.stamp_ns, self.config.map_frame, state.ids, state.p),
            state.stamp_ns,
        )

    def _truth(self, stamp_ns: int) -> None:
        need_velocity = self.topics.ground_truth_velocity is not None
        pose = self.poses.get(stamp_ns)
        vel = self.velocities.get(stamp_ns)
        if pose is None or (need_velocity and vel is None):
            self._trim(stamp_ns)
            return
        del self.poses[stamp_ns]
        self.velocities.pop(stamp_ns, None)
        if not need_velocity or vel is None or not self.estimator.started:
            return
        if stamp_ns < self.estimator.state.stamp_ns:
            return
        state = self.estimator.state_at(stamp_ns)
        truth = TruthState(stamp_ns, pose.rotation, vel.velocity, pose.position)
        errs = instant_errors(truth, state, self.true_map, self.config.observer)
        self._record(errs)

    def _trim(self, stamp_ns: int) -> None:
        """Drop unmatched ground truth older than the reorder window (bounded memory)."""
        horizon = stamp_ns - int(self.config.reorder_window * 1e9) - 1
        for table in (self.poses, self.velocities):
            if len(table) > 64:
                for old in [t for t in table if t < horizon]:
                    del table[old]

    def _record(self, e: InstantErrors) -> None:
        self.err_samples += 1
        self.err_sq[0] += e.reduced_attitude**2
        self.err_sq[1] += e.body_velocity**2
        self.err_sq[2] += float(e.landmark_errors @ e.landmark_errors)
        self.err_lm_count += len(e.landmark_errors)
        self.last_errors = e
        self.writer.write(
            ERRORS_TOPIC,
            schemas.OBSERVER_ERRORS,
            messages.errors_msg(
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
    with open_log(input_path) as reader:
        topics = resolve_topics(reader.topics(), config.topics, input_path)
        roles = topics.roles()
        infos = reader.topics()
        total = sum(infos[t].count for t in roles)
        warnings: list[str] = []
        if topics.ground_truth_pose is not None and topics.ground_truth_velocity is None:
            warnings.append("ground-truth pose without velocity: no /lislam/errors written")
        with McapLogWriter(out, force=force, inputs=(input_path,)) as writer:
            run = _Run(config, topics, writer, input_path)
            counts = dict.fromkeys(roles, 0)
            reorder = _Reorder(int(config.reorder_window * 1e9), input_path)
            done = 0
            for raw in reader.messages(list(roles)):
                role = roles[raw.topic]
                stamp = _header_stamp(raw, input_path)
                counts[raw.topic] += 1
                item = _Queued(stamp, _ORDER[role], done, raw.topic, role, raw.msgtype, raw.msg)
                for ready in reorder.push(item):
                    run.handle(ready)
                done += 1
                if progress is not None and done % 2000 == 0:
                    progress(done, total)
            for ready in reorder.flush():
                run.handle(ready)
            if progress is not None:
                progress(done, total)
            if not run.estimator.started:
                raise LogError(f"{input_path}: topic {topics.imu}: no IMU message")
            if run.estimator.counts().frames == 0:
                raise LogError(f"{input_path}: topic {topics.landmarks}: no landmark frame")
            writer.add_metadata(
                "lislam",
                {
                    "version": __version__,
                    "input": input_path.name,
                    "input_sha256": file_sha256(input_path),
                    "config": yaml.safe_dump(config.as_dict(), sort_keys=True),
                    "imu_topic": topics.imu,
                    "landmark_topic": topics.landmarks,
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
    )
