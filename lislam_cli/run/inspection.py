"""``lislam inspect``: what a log holds and what ``lislam run`` would make of it.

:func:`inspect_log` reads the log once without decoding (counts, rates, time span), then
decodes only ``/tf_static``, the first message of the IMU and landmark topics (their
frames) and the first messages of ``/tf`` (its frame pairs). :func:`format_inspection`
renders the result as lines of text; the CLI prints them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core.frames import FrameTree, normalize_frame
from lislam_cli.errors import LislamError, LogError
from lislam_cli.logs.read import Log, open_log
from lislam_cli.msgs import typestore
from lislam_cli.msgs.conversions import format_stamp
from lislam_cli.msgs.detections import DETECTION_TYPES
from lislam_cli.run.pipeline import gravity_mismatch, read_static_transforms
from lislam_cli.run.pixels import pixel_detections
from lislam_cli.run.topics import ROLES, Resolution, resolve

__all__ = ["Inspection", "TopicSummary", "format_inspection", "inspect_log"]

_TF_SAMPLE = 200  # /tf messages decoded to list its frame pairs
_FORMATS = {"mcap": "MCAP file", "ros1": "ROS 1 bag", "rosbag2": "ROS 2 bag"}
_LABELS = {
    "imu": "IMU",
    "landmarks": "landmarks",
    "ground_truth_pose": "ground-truth pose",
    "ground_truth_velocity": "ground-truth velocity",
    "ground_truth_map": "true map",
    "tf_static": "static transforms",
}


@dataclass(frozen=True)
class TopicSummary:
    """One topic: type, message count, first and last log time, mean rate."""

    name: str
    msgtype: str
    count: int
    first_ns: int
    last_ns: int

    @property
    def rate_hz(self) -> float | None:
        span = (self.last_ns - self.first_ns) * 1e-9
        return (self.count - 1) / span if self.count > 1 and span > 0.0 else None


@dataclass(frozen=True)
class Inspection:
    """Everything ``lislam inspect`` reports."""

    path: Path
    format: str
    start_ns: int
    end_ns: int
    message_count: int
    topics: tuple[TopicSummary, ...]
    resolution: Resolution
    tree: FrameTree | None  # None: /tf_static could not be read
    tree_error: str | None
    frames: dict[str, str]  # role -> frame_id of its first message
    tf_pairs: tuple[tuple[str, str], ...]  # (parent, child) seen on dynamic /tf topics
    run_error: str | None  # why ``lislam run`` would stop before streaming, if it would
    run_warning: str | None = None  # what it would warn about (a gravity convention)
    damage: str | None = None  # where a damaged file stops being readable, and how much was


def _first_frame(log: Log, topic: str) -> str | None:
    for raw in log.messages([topic]):
        header = getattr(raw.msg, "header", None)
        return None if header is None else normalize_frame(header.frame_id)
    return None


def inspect_log(path: Path, config: RunConfig | None = None) -> Inspection:
    """Inspect ``path`` (LogError only if it cannot be read at all)."""
    config = config or RunConfig()
    with open_log(path) as log:
        infos = log.topics()
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        for topic, stamp in log.log_times(list(infos)):
            first.setdefault(topic, stamp)
            last[topic] = stamp
        topics = tuple(
            TopicSummary(n, i.msgtype, i.count, first.get(n, 0), last.get(n, 0))
            for n, i in infos.items()
        )
        resolution = resolve(infos, config)
        static = resolution.choices["tf_static"].topic
        tree: FrameTree | None = None
        tree_error = None
        try:
            tree = read_static_transforms(log, static, config)
        except LogError as err:
            tree_error = str(err)
        frames: dict[str, str] = {}
        for role in ("imu", "landmarks"):
            chosen = resolution.choices[role].topic
            if chosen is not None:
                first_frame = _first_frame(log, chosen)
                if first_frame is not None:
                    frames[role] = first_frame
        if config.frames.imu is not None:
            frames["imu"] = config.frames.imu
        pairs: set[tuple[str, str]] = set()
        for name, info in infos.items():
            if typestore.normalize_msgtype(info.msgtype) == typestore.TF_MESSAGE and name != static:
                for raw in itertools.islice(log.messages([name]), _TF_SAMPLE):
                    for ts in raw.msg.transforms:
                        parent = normalize_frame(ts.header.frame_id)
                        pairs.add((parent, normalize_frame(ts.child_frame_id)))
        run_error = None
        try:
            resolved = resolution.topics(Path(path))
            pixel_detections(log, infos, config, resolved.landmarks)  # tag size, camera
        except LislamError as err:
            run_error = str(err)
        return Inspection(
            path=Path(path),
            format=log.format,
            start_ns=log.start_ns,
            end_ns=log.end_ns,
            message_count=log.message_count,
            topics=topics,
            resolution=resolution,
            damage=None if log.damage is None else log.damage.describe(),
            tree=tree,
            tree_error=tree_error,
            frames=frames,
            tf_pairs=tuple(sorted(pairs)),
            run_error=run_error,
            run_warning=gravity_mismatch(Path(path), config),
        )


def _frame_lines(insp: Inspection) -> list[str]:
    """The static transforms, and whether the landmarks' frame reaches the IMU's."""
    out = []
    static = insp.resolution.choices["tf_static"].topic
    if insp.tree_error is not None:
        out.append(f"static transforms: cannot be read: {insp.tree_error}")
    elif insp.tree is not None and len(insp.tree):
        source = static or "config"
        out.append(f"static transforms ({source} and config frames.transforms):")
        for e in insp.tree:
            t = e.transform.translation
            out.append(
                f"  {e.parent} -> {e.child}: translation [{t[0]:.4g}, {t[1]:.4g}, {t[2]:.4g}] m"
            )
    else:
        out.append("static transforms: none (no /tf_static, no config frames.transforms)")
    if insp.tf_pairs:
        listed = ", ".join(f"{p} -> {c}" for p, c in insp.tf_pairs)
        out.append(f"dynamic transforms (first {_TF_SAMPLE} /tf messages): {listed}")
    imu, lms = insp.frames.get("imu"), insp.frames.get("landmarks")
    if imu is not None and lms is not None and insp.tree is not None:
        if lms in ("", imu):
            out.append(f"landmarks are in the IMU frame '{imu}': no transform needed")
        elif not imu:
            out.append(
                f"landmarks are in frame '{lms}' but the IMU messages name no frame: "
                "set config frames.imu"
            )
        elif insp.tree.lookup(imu, lms) is None:
            out.append(
                f"landmark frame '{lms}' -> IMU frame '{imu}': NO TRANSFORM KNOWN "
                "(lislam run will stop; add one to config frames.transforms)"
            )
        else:
            out.append(f"landmark frame '{lms}' -> IMU frame '{imu}': transform known")
    return out


def format_inspection(insp: Inspection) -> list[str]:
    """The inspection as lines of text (no trailing newlines)."""
    span = (insp.end_ns - insp.start_ns) * 1e-9
    lines = [
        f"log: {insp.path} ({_FORMATS.get(insp.format, insp.format)})",
        f"{insp.message_count} messages over {span:.3f} s, from {format_stamp(insp.start_ns)} "
        f"to {format_stamp(insp.end_ns)} (log time)",
    ]
    if insp.damage is not None:
        lines.append(
            f"this file is {insp.damage}; counts and rates below are of the part read "
            "(lislam run reads up to the damage and exits 5)"
        )
    lines.append("topics:")
    width = max((len(t.name) for t in insp.topics), default=5)
    twidth = max((len(t.msgtype) for t in insp.topics), default=4)
    for t in insp.topics:
        rate = f"{t.rate_hz:8.2f} Hz" if t.rate_hz is not None else "       - Hz"
        lines.append(f"  {t.name:<{width}}  {t.msgtype:<{twidth}}  {t.count:>8}  {rate}")
    if not insp.topics:
        lines.append("  (none)")
    lines.append("lislam would use:")
    for role in ROLES:
        c = insp.resolution.choices[role]
        label = f"{_LABELS[role]}:"
        if c.error is not None:
            lines.append(f"  {label:<23} none: {c.error}")
        elif c.topic is None:
            lines.append(f"  {label:<23} none ({c.reason})")
        else:
            frame = insp.frames.get(role)
            where = f"; frame '{frame}'" if frame else ""
            lines.append(f"  {label:<23} {c.topic}: {c.reason}{where}")
    if insp.resolution.unusable:
        lines.append("not used:")
        lines += [f"  {t}: {why}" for t, why in insp.resolution.unusable.items()]
    lines += _frame_lines(insp)
    if insp.run_error is not None:
        lines.append(f"lislam run would stop: {insp.run_error}")
        if insp.resolution.choices["landmarks"].topic is None and not insp.resolution.lislam_output:
            lines.append("lislam reads landmarks from: " + ", ".join(DETECTION_TYPES))
    elif insp.run_warning is not None:
        lines.append(f"lislam run would warn: {insp.run_warning}")
    else:
        lines.append("lislam run can use this log")
    return lines
