"""Converting the messages of a log to the observer's inputs (``lislam run``).

:class:`Inputs` turns one decoded message of a role (IMU, landmarks, ground truth, true
map) into ``(stamp, order, event)`` items: detections to landmark frames in the IMU
frame (``y_imu = R_IC y_cam + t_IC``, stamps plus ``detections.time_offset``), ground
truth to the IMU's truth (``run/groundtruth.py``), copies of the ground-truth messages.
Inputs beyond the ``MAX_*`` bounds are corrupt, not physics: a run stops on them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core.events import EventKind, LandmarkFrame
from lislam_cli.core.frames import (
    FrameTree,
    Transform,
    frame_to,
    normalize_frame,
    transforms_from_tf_msg,
)
from lislam_cli.errors import LogError
from lislam_cli.logs.read import Log, RawMessage
from lislam_cli.msgs import conversions as messages
from lislam_cli.msgs import detections
from lislam_cli.msgs.conversions import format_stamp
from lislam_cli.run.groundtruth import BodyPose, TruthAssembler, body_poses_from_msg
from lislam_cli.run.pixels import PixelDetections
from lislam_cli.run.topics import ResolvedTopics
from lislam_cli.run.truth_batch import PoseBatcher

__all__ = [
    "MAX_ACCEL",
    "MAX_GYRO",
    "MAX_LANDMARK_RANGE",
    "Copy",
    "Inputs",
    "imu_frame_of",
    "read_static_transforms",
]

_MAP, _IMU, _TRUTH, _FRAME = EventKind.MAP, EventKind.IMU, EventKind.TRUTH, EventKind.FRAME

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
class Copy:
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


def imu_frame_of(reader: Log, topic: str, config: RunConfig) -> str:
    """``frames.imu``, else the frame_id of the first IMU message ('' without one)."""
    if config.frames.imu is not None:
        return config.frames.imu
    for raw in reader.messages([topic]):
        return normalize_frame(raw.msg.header.frame_id)
    return ""


def _known(tree: FrameTree) -> str:
    edges = ", ".join(f"{e.parent}->{e.child}" for e in tree)
    return f"known: {edges}" if edges else "no static transform in the log or the config"


class Inputs:
    """Converts raw messages to events as they are read (frames, truth)."""

    def __init__(
        self,
        config: RunConfig,
        topics: ResolvedTopics,
        tree: FrameTree,
        imu_frame: str,
        path: Path,
        pixels: PixelDetections | None = None,
    ) -> None:
        self.config = config
        self.topics = topics
        self.tree = tree
        self.imu_frame = imu_frame
        self.path = path
        self.rules = config.detections.rules
        self.offset_ns = config.detections.time_offset_ns
        self.pixels = pixels  # the converter of pixel-corner detections
        self.use_covariances = config.detections.covariances
        self.noise = config.detections.noise if self.use_covariances else None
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
            if self.pixels is not None:
                camera_frame = self.pixels.frame(raw.msgtype, raw.msg)
            else:
                camera_frame = detections.frame_from_msg(raw.msgtype, raw.msg, self.rules)
            frame = self.landmark_frame(camera_frame)
            return [(frame.stamp_ns, _FRAME, frame)]
        stamp = _header_stamp(raw, self.path)
        out: list[tuple[int, int, object]] = [(stamp, _TRUTH, Copy(raw.msgtype, raw.msg))]
        if role == "ground_truth_map":
            if self.config.ground_truth.map_file is None:
                out = [(stamp, _MAP, Copy(raw.msgtype, raw.msg))]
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

    def landmark_frame(self, frame: LandmarkFrame) -> LandmarkFrame:
        """A detection frame (in its header's frame) in the IMU frame, stamp + offset."""
        far = np.abs(frame.positions).max(axis=1, initial=0.0) > MAX_LANDMARK_RANGE
        if far.any():
            raise LogError(
                f"landmark position at {format_stamp(frame.stamp_ns)} is absurd (ids "
                f"{frame.ids[far].tolist()} beyond {MAX_LANDMARK_RANGE:g} m)"
            )
        cov = frame.covariances if self.use_covariances else None
        if cov is None and self.noise is not None:  # the configured range-dependent model
            cov = self.noise.covariances(frame.positions)
        frame = LandmarkFrame(
            frame.stamp_ns + self.offset_ns, frame.ids, frame.positions, frame.frame_id, cov
        )
        if frame.frame_id in ("", self.imu_frame):
            return LandmarkFrame(
                frame.stamp_ns, frame.ids, frame.positions, self.imu_frame, frame.covariances
            )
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
