"""Which topics of a log lislam uses, and why: by configuration, else by message type.

Roles and the types that fill them:

* ``imu`` — ``sensor_msgs/Imu``;
* ``landmarks`` — a detection type of ``msgs.detections.DETECTION_TYPES`` (a
  ``LandmarkArray`` only on a topic not named like ground truth), else pixel corners of
  ``msgs.pixel_tags.PIXEL_TYPES`` (3D detections win when a log has both);
* ``ground_truth_pose`` — ``PoseStamped`` or ``TransformStamped`` on any topic,
  ``nav_msgs/Odometry`` only on a topic named like ground truth (other odometry is an
  estimate: wheel odometry, VIO), ``tf2_msgs/TFMessage`` (``/tf``) only when
  ``ground_truth.body_frame`` and ``ground_truth.world_frame`` are configured;
* ``ground_truth_velocity`` — ``geometry_msgs/Vector3Stamped``;
* ``ground_truth_map`` — a ``LandmarkArray`` on a topic named like ground truth;
* ``tf_static`` — ``/tf_static`` (``tf2_msgs/TFMessage``).

A role with several candidates takes the single one named like ground truth (for the
ground-truth roles), else it is an error listing them and naming the config key
``topics.<role>``. Outputs of an earlier run (``/lislam/...``) are never inputs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.errors import LogError
from lislam_cli.logs.types import TopicInfo
from lislam_cli.msgs import typestore
from lislam_cli.msgs.detections import DETECTION_TYPES, PIXEL_ONLY_TYPES
from lislam_cli.msgs.pixel_tags import PIXEL_TYPES
from lislam_cli.msgs.topics import POSE_TOPIC

__all__ = [
    "ROLES",
    "Choice",
    "Resolution",
    "ResolvedTopics",
    "is_truth_name",
    "resolve",
    "resolve_topics",
]

ROLES = (
    "imu",
    "landmarks",
    "ground_truth_pose",
    "ground_truth_velocity",
    "ground_truth_map",
    "tf_static",
)
_WHAT = {
    "imu": "IMU",
    "landmarks": "landmark",
    "ground_truth_pose": "ground-truth pose",
    "ground_truth_velocity": "ground-truth velocity",
    "ground_truth_map": "true landmark map",
    "tf_static": "static transform",
}
_TRUTH_WORDS = ("groundtruth", "ground_truth", "mocap", "vicon", "optitrack", "qualisys")


def is_truth_name(topic: str) -> bool:
    """A topic named like ground truth (``groundtruth``, ``mocap``, ``vicon``, ...)."""
    t = topic.lower()
    return any(word in t for word in _TRUTH_WORDS)


@dataclass(frozen=True)
class Choice:
    """The topic of one role (``None``: none), why, or the error that prevents a choice."""

    role: str
    topic: str | None
    reason: str
    error: str | None = None


@dataclass(frozen=True)
class ResolvedTopics:
    """The topics a run uses (``None``: absent from the log) and their types."""

    imu: str
    landmarks: str
    ground_truth_pose: str | None
    ground_truth_velocity: str | None
    ground_truth_map: str | None
    tf_static: str | None = None
    msgtypes: Mapping[str, str] = field(default_factory=dict)

    def roles(self) -> dict[str, str]:
        """Streamed topic name to role (``tf_static`` is read before the stream)."""
        out = {self.imu: "imu", self.landmarks: "landmarks"}
        for role in ("ground_truth_pose", "ground_truth_velocity", "ground_truth_map"):
            topic = getattr(self, role)
            if topic is not None:
                out[topic] = role
        return out


@dataclass(frozen=True)
class Resolution:
    """Every role's choice, and the topics lislam cannot use with the reason."""

    choices: dict[str, Choice]
    unusable: dict[str, str]  # topic -> why it is not used
    lislam_output: bool = False  # the log is an output of lislam run (it has /lislam/pose)

    def topics(self, path: Path) -> ResolvedTopics:
        """The resolved topics; the first error (or a missing IMU/landmark topic) raises."""
        imu, lms = self.choices["imu"], self.choices["landmarks"]
        if self.lislam_output and (imu.error is not None or lms.error is not None):
            raise LogError(
                f"{path}: this is an output of lislam run ({POSE_TOPIC}), not a recording: "
                "lislam report or lislam export read it; run lislam on the log it came from"
            )
        if imu.error is not None and lms.error is not None:  # say both in one line
            raise LogError(f"{path}: {imu.error}; {lms.error}")
        for role in ROLES:
            c = self.choices[role]
            if c.error is not None:
                raise LogError(f"{path}: {c.error}")
        imu_topic, lms_topic = imu.topic, lms.topic
        if imu_topic is None or lms_topic is None:  # pragma: no cover - an error was recorded
            raise LogError(f"{path}: no IMU or landmark topic")
        return ResolvedTopics(
            imu_topic,
            lms_topic,
            self.choices["ground_truth_pose"].topic,
            self.choices["ground_truth_velocity"].topic,
            self.choices["ground_truth_map"].topic,
            self.choices["tf_static"].topic,
        )


def _of(topics: Mapping[str, TopicInfo], types: tuple[str, ...]) -> list[str]:
    return sorted(n for n, t in topics.items() if typestore.normalize_msgtype(t.msgtype) in types)


def _type(topics: Mapping[str, TopicInfo], topic: str) -> str:
    return typestore.normalize_msgtype(topics[topic].msgtype)


def _pick(
    role: str,
    configured: str | None,
    allowed: tuple[str, ...],
    candidates: list[str],
    topics: Mapping[str, TopicInfo],
    *,
    required: bool,
    prefer_truth: bool = False,
    missing_hint: str = "",
) -> Choice:
    what = _WHAT[role]
    key = f"topics.{role}"
    if configured is not None:
        return _configured(role, configured, allowed, topics)
    if prefer_truth and len(candidates) > 1:
        named = [c for c in candidates if is_truth_name(c)]
        if len(named) == 1:
            return Choice(
                role,
                named[0],
                f"the only {what} topic named like ground truth ({_type(topics, named[0])})",
            )
    if len(candidates) == 1:
        only = candidates[0]
        return Choice(role, only, f"the only {what} topic ({_type(topics, only)})")
    if candidates:
        listed = ", ".join(f"{c} ({_type(topics, c)})" for c in candidates)
        return Choice(
            role, None, "", f"several {what} topics: {listed}; choose one with config key {key}"
        )
    if required:
        return Choice(role, None, "", f"no {what} topic in the log{missing_hint}")
    return Choice(role, None, f"no {what} topic")


def _configured(
    role: str, configured: str, allowed: tuple[str, ...], topics: Mapping[str, TopicInfo]
) -> Choice:
    key = f"topics.{role}"
    if configured not in topics:
        return Choice(role, None, "", f"topic {configured} (config {key}) is not in the log")
    have = _type(topics, configured)
    if have not in allowed:
        return Choice(
            role,
            None,
            "",
            f"topic {configured} (config {key}) has type {have}, not a {_WHAT[role]} type "
            f"({', '.join(allowed)})",
        )
    return Choice(role, configured, f"config {key}")


def resolve(topics: Mapping[str, TopicInfo], config: RunConfig) -> Resolution:
    """Choose every role's topic (errors are recorded, not raised: see ``inspect``)."""
    cfg = config.topics
    own = {t: i for t, i in topics.items() if not t.startswith("/lislam/")}
    unusable: dict[str, str] = {}
    for name, info in own.items():
        why = PIXEL_ONLY_TYPES.get(typestore.normalize_msgtype(info.msgtype))
        if why is not None:
            unusable[name] = f"{why}: lislam needs 3D landmark positions"
    choices: dict[str, Choice] = {}
    choices["imu"] = _pick(
        "imu", cfg.imu, (typestore.IMU,), _of(own, (typestore.IMU,)), topics, required=True
    )

    det_types = (*DETECTION_TYPES, *PIXEL_TYPES)
    dets = [
        t
        for t in _of(own, det_types)
        if not (_type(own, t) == typestore.LANDMARK_ARRAY and is_truth_name(t))
    ]
    pixels = [t for t in dets if _type(own, t) in PIXEL_TYPES]
    if pixels and len(pixels) < len(dets) and cfg.landmarks is None:  # 3D detections win
        for t in pixels:
            unusable[t] = (
                "pixel corners: used when the log has no 3D detection topic, or with "
                "config topics.landmarks"
            )
        dets = [t for t in dets if t not in pixels]
    hint = ""
    if unusable:
        listed = "; ".join(
            f"{t} ({_type(own, t)}) has {w.split(':')[0]}" for t, w in unusable.items()
        )
        hint = f" ({listed})"
    choices["landmarks"] = _pick(
        "landmarks", cfg.landmarks, det_types, dets, topics, required=True, missing_hint=hint
    )

    gt = config.ground_truth
    tf_truth = gt.body_frame is not None and gt.world_frame is not None
    static = _pick_static(cfg.tf_static, topics, own)
    choices["tf_static"] = static
    poses = _of(own, (typestore.POSE_STAMPED, typestore.TRANSFORM_STAMPED))
    for t in _of(own, (typestore.ODOMETRY,)):
        if is_truth_name(t):
            poses.append(t)
        else:
            unusable[t] = (
                "odometry not named like ground truth is taken for an estimate; "
                "set topics.ground_truth_pose to use it as ground truth"
            )
    for t in _of(own, (typestore.TF_MESSAGE,)):
        if t == static.topic:
            continue
        if tf_truth:
            poses.append(t)
        else:
            unusable[t] = (
                "dynamic transforms; used as ground truth only with ground_truth.world_frame "
                "and ground_truth.body_frame"
            )
    pose_types = (
        typestore.POSE_STAMPED,
        typestore.TRANSFORM_STAMPED,
        typestore.ODOMETRY,
        typestore.TF_MESSAGE,
    )
    choices["ground_truth_pose"] = _pick(
        "ground_truth_pose",
        cfg.ground_truth_pose,
        pose_types,
        sorted(poses),
        topics,
        required=False,
        prefer_truth=True,
    )
    unusable.pop(choices["ground_truth_pose"].topic or "", None)
    vel = (typestore.VECTOR3_STAMPED,)
    choices["ground_truth_velocity"] = _pick(
        "ground_truth_velocity",
        cfg.ground_truth_velocity,
        vel,
        _of(own, vel),
        topics,
        required=False,
        prefer_truth=True,
    )
    maps = [t for t in _of(own, (typestore.LANDMARK_ARRAY,)) if is_truth_name(t)]
    if gt.map_file is not None:
        choices["ground_truth_map"] = Choice(
            "ground_truth_map", None, f"config ground_truth.map_file ({gt.map_file})"
        )
    else:
        choices["ground_truth_map"] = _pick(
            "ground_truth_map",
            cfg.ground_truth_map,
            (typestore.LANDMARK_ARRAY,),
            maps,
            topics,
            required=False,
            prefer_truth=True,
        )
    return Resolution(choices, dict(sorted(unusable.items())), POSE_TOPIC in topics)


def _pick_static(
    configured: str | None, topics: Mapping[str, TopicInfo], own: Mapping[str, TopicInfo]
) -> Choice:
    tf_types = (typestore.TF_MESSAGE,)
    if configured is not None:
        return _pick("tf_static", configured, tf_types, [], topics, required=False)
    statics = [t for t in _of(own, tf_types) if t.rstrip("/").endswith("tf_static")]
    if "/tf_static" in statics:
        return Choice("tf_static", "/tf_static", "the standard topic (tf2_msgs/msg/TFMessage)")
    return _pick("tf_static", None, tf_types, statics, topics, required=False)


def resolve_topics(
    topics: Mapping[str, TopicInfo], config: RunConfig, path: Path
) -> ResolvedTopics:
    """The topics of a run (LogError for a missing IMU or landmark topic, or ambiguity)."""
    resolved = resolve(topics, config).topics(path)
    used = [*resolved.roles(), *([resolved.tf_static] if resolved.tf_static else [])]
    types = {t: _type(topics, t) for t in used}
    return ResolvedTopics(
        resolved.imu,
        resolved.landmarks,
        resolved.ground_truth_pose,
        resolved.ground_truth_velocity,
        resolved.ground_truth_map,
        resolved.tf_static,
        types,
    )
