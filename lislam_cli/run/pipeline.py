"""``lislam run``: read a log, run the observer, write estimates and errors to MCAP.

Before streaming, the static transforms (``/tf_static``, then ``frames.transforms`` of the
configuration) and the IMU frame (``frames.imu``, else the first IMU message's frame_id)
are read. Then the inputs are converted as they are read — detections to landmark
frames in the IMU frame (``y_imu = R_IC y_cam + t_IC``, stamps plus
``detections.time_offset``), ground truth to the IMU's truth (``run/groundtruth.py``) — and
merged across topics in stamp order through a bounded reordering window
(``runblocks.Collector``); at equal stamps the order is: true map, IMU, ground truth,
landmark frame (so the estimate published at a stamp does not yet contain that stamp's
frame, see ``observer/estimator.py``). The merged inputs are processed in blocks
(``run.blocks.BlockRun``: the compiled observer core, vectorised errors and output
encoding); in CDR logs the fixed-layout IMU and PoseStamped/Vector3Stamped ground truth
are read straight from their bytes (``msgs.decode``, ``run.truth_batch``). Without the
smoother memory does not grow with the log's length; with it (``smoother:``, the ``smooth``
extra) the run is recorded for it (``smoother.problem.Recording``: linear in the log), and
after the last block it refines the estimate (``run.smoothed``). Output topics (names and
types are part of the interface):

* ``/lislam/pose`` ``geometry_msgs/msg/PoseStamped``: the estimated body (IMU) pose;
* ``/lislam/odometry`` ``nav_msgs/msg/Odometry``: pose, body-frame velocity and gyro;
* ``/tf`` ``tf2_msgs/msg/TFMessage``: ``map_frame -> IMU frame`` at every estimate;
* ``/lislam/landmarks`` ``lislam_msgs/msg/LandmarkArray``: the map after each frame, and
  ``/lislam/landmarks/markers`` ``visualization_msgs/msg/MarkerArray`` (decimated);
* ``/lislam/innovation`` ``lislam_msgs/msg/Innovation`` and ``/lislam/imu_bias``
  ``lislam_msgs/msg/ImuBias``: after each applied frame;
* ``/lislam/errors`` ``lislam_msgs/msg/ObserverErrors``: at ground-truth stamps;
* ``/lislam/groundtruth/pose`` ``geometry_msgs/msg/PoseStamped`` and
  ``/lislam/groundtruth/velocity`` ``geometry_msgs/msg/Vector3Stamped``: the truth of the
  IMU the errors were computed against (after composing body -> IMU), in
  :func:`truth_frame`;
* after the last block (``run.blocks.BlockRun.finish``), stamped at the first log time:
  ``/tf_static`` (``world -> map``, the 4-DoF alignment, with ground truth; the static
  transforms), ``/lislam/path`` and ``/lislam/groundtruth/path`` ``nav_msgs/msg/Path``,
  ``/lislam/groundtruth/landmarks/markers``;
* copies of the ground-truth topics;
* with the smoother: ``/lislam/smoothed/{pose,odometry,landmarks,imu_bias,errors}``
  (``run/smoothed.py``).

MCAP sequence numbers count each channel's messages from 0.
"""

from __future__ import annotations

import contextlib
import hashlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml
from mcap.reader import make_reader

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core import so3
from lislam_cli.core.tf_chain import DynamicEdges
from lislam_cli.errors import ConfigError, LogError
from lislam_cli.inekf.blocks import InekfBlockEstimator, InekfStart
from lislam_cli.inekf.filter import EXTRINSIC, ROBOT
from lislam_cli.logs.bag_index import ChunkedBag, open_chunked_bag
from lislam_cli.logs.db3_index import ChunkedDb3, open_chunked_db3
from lislam_cli.logs.mcap_index import ChunkedMcap, open_chunked
from lislam_cli.logs.read import Log, LogReader, open_log
from lislam_cli.logs.write import McapLogWriter
from lislam_cli.msgs.topics import (
    ERRORS_TOPIC,
    LANDMARKS_TOPIC,
    ODOMETRY_TOPIC,
    POSE_TOPIC,
    TRUTH_POSE_TOPIC,
    TRUTH_VELOCITY_TOPIC,
)
from lislam_cli.run import reorder as collecting
from lislam_cli.run.blocks import (
    SETTLED_AFTER_NS,
    AnyBlockEstimator,
    BlockRun,
    ErrorSummary,
    make_estimator,
)
from lislam_cli.run.chunks import ChunkRead, chunk_readable
from lislam_cli.run.groundtruth import load_map_file
from lislam_cli.run.handover import HandoverBlockEstimator, min_age
from lislam_cli.run.inputs import Inputs, imu_frame_of, read_static_transforms
from lislam_cli.run.pixels import pixel_detections
from lislam_cli.run.prepass import PrepassDone, PrepassResult, PrepassRun, second_pass
from lislam_cli.run.prepass import enabled as prepass_enabled
from lislam_cli.run.read import BlockSink, Feed, ProgressCallback, Read
from lislam_cli.run.reorder import Collector
from lislam_cli.run.rewind import RewindDone, RewindRun
from lislam_cli.run.smoothed import SmoothedRun, concat_truths, summary_of, write_smoothed
from lislam_cli.run.smoothed import metadata as smoothed_metadata
from lislam_cli.run.tf_chain import dynamic_tf_topics, read_dynamic_edges, tf_landmark_topics
from lislam_cli.run.topics import ResolvedTopics, resolve_topics
from lislam_cli.smoother.problem import Recording
from lislam_cli.smoother.solve import available as smoother_available
from lislam_cli.smoother.solve import smooth
from lislam_cli.version import __version__

__all__ = [
    "ERRORS_TOPIC",
    "LANDMARKS_TOPIC",
    "ODOMETRY_TOPIC",
    "POSE_TOPIC",
    "TRUTH_POSE_TOPIC",
    "TRUTH_VELOCITY_TOPIC",
    "ErrorSummary",
    "ProgressCallback",
    "ResolvedTopics",
    "RunResult",
    "default_output_path",
    "gravity_mismatch",
    "read_static_transforms",
    "resolve_topics",
    "run_log",
]

#: Read indexed MCAP files and ROS 1 bags chunk by chunk, ROS 2 sqlite3 bags in batches of
#: rows (``run.chunks``); off: message by message (the same result; tests compare the two).
CHUNKED_READ = True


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
    prepass: PrepassResult | None = None  # the bias warm start, when one was run
    smoothed: SmoothedRun | None = None  # the smoother after the observer, when it ran
    estimator_notes: tuple[str, ...] = ()  # observer+inekf: its hand-overs, when and why

    @property
    def duration(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9  # one rounding: 30 s is 30.0


def truth_frame(config: RunConfig) -> str:
    """The frame of the ground truth in the output: ``ground_truth.world_frame``, else
    ``world`` (``world_truth`` if the estimate's ``map_frame`` is called ``world``)."""
    name = config.ground_truth.world_frame or "world"
    return name if name != config.map_frame else f"{name}_truth"


def default_output_path(input_path: Path) -> Path:
    """``<stem>.lislam.mcap`` beside the input (a bag directory: beside the directory)."""
    p = Path(input_path)
    return p.with_name(f"{p.stem if p.is_file() else p.name}.lislam.mcap")


def file_sha256(path: Path) -> str:
    """SHA-256 of a file, or of every file of a bag directory in name order."""
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        with f.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def _mcap_storage(path: Path) -> Path | None:
    """The one MCAP file of a log: the file itself, or a ROS 2 bag's only ``.mcap``."""
    if path.is_file():
        return path if path.suffix == ".mcap" else None
    files = sorted(path.glob("*.mcap"))
    return files[0] if len(files) == 1 else None


def _db3_bag(path: Path) -> bool:
    """Whether ``path`` is a ROS 2 bag directory with sqlite3 files (``logs.db3_index``)."""
    return path.is_dir() and any(path.glob("*.db3"))


def gravity_mismatch(path: Path, config: RunConfig) -> str | None:
    """A warning when a log simulated by lislam records another gravity than the run's
    (``sample_logs/paper.mcap`` is in the paper's convention, z down: its errors are
    meaningless with the ROS default)."""
    if not path.is_file():
        return None
    try:
        with path.open("rb") as f:
            for record in make_reader(f).iter_metadata():
                if record.name != "lislam_simulation":
                    continue
                scenario = yaml.safe_load(record.metadata.get("scenario", "")) or {}
                gravity = scenario.get("gravity") if isinstance(scenario, dict) else None
                if gravity is None:
                    return None
                logged = np.asarray(gravity, dtype=np.float64).reshape(3)
                run = config.observer.gravity.vector
                if np.allclose(logged, run, rtol=1e-9, atol=1e-9):
                    return None
                return (
                    f"{path} was simulated with gravity {logged.tolist()} but this run uses "
                    f"{run.tolist()} (observer.gravity): the estimate and its errors are "
                    "meaningless; set observer.gravity (sample_logs/paper.mcap: --config "
                    "sample_logs/paper.yaml)"
                )
    except Exception:  # not an MCAP file with readable metadata: nothing to check
        return None
    return None


class _Stream:
    """One reading of a log into a block sink: topics resolved, the static transforms
    and the IMU frame read, inputs converted and collected; :meth:`attach` the sink
    (it may need the IMU frame) before :meth:`read_all`."""

    def __init__(self, reader: Log, config: RunConfig, input_path: Path) -> None:
        self.reader, self.path = reader, input_path
        self.infos = infos = reader.topics()
        tf_landmarks: list[str] = []
        if config.topics.landmarks is None:
            static = config.topics.tf_static
            tf_landmarks = tf_landmark_topics(reader, infos, static, config.detections.tf_rules)
        self.topics = topics = resolve_topics(infos, config, input_path, tf_landmarks)
        self.roles = roles = topics.roles()
        tree = read_static_transforms(reader, topics.tf_static, config)
        self.imu_frame = imu_frame_of(reader, topics.imu, config)
        pixels = pixel_detections(reader, infos, config, topics.landmarks)
        dynamic = dynamic_tf_topics(infos, topics.tf_static)
        rules = config.detections.tf_rules

        def load_dynamic() -> DynamicEdges:
            return read_dynamic_edges(input_path, dynamic, rules)

        self.inputs = Inputs(
            config,
            topics,
            tree,
            self.imu_frame,
            input_path,
            pixels,
            load_dynamic if dynamic else None,
        )
        self.total = sum(infos[t].count for t in roles)
        self.collector = Collector(
            int(config.reorder_window * 1e9), str(input_path), topics.imu, collecting.BLOCK_EVENTS
        )
        self.counts = dict.fromkeys(roles, 0)
        self.raw_reader = reader if isinstance(reader, LogReader) and reader.cdr else None
        self.chunked_storage: Path | None = None
        self.bag_reader = (
            reader if isinstance(reader, LogReader) and reader.format == "ros1" else None
        )
        storage = _mcap_storage(input_path) if self.raw_reader is not None else None
        self.db3 = self.raw_reader is not None and storage is None and _db3_bag(input_path)
        if self.bag_reader is not None or self.db3:
            storage = input_path
        if storage is not None and CHUNKED_READ:
            types = {t: infos[t].msgtype for t in roles}
            if chunk_readable(topics, types):
                self.chunked_storage = storage

    def attach(self, sink: BlockSink) -> None:
        self.feed = Feed(self.inputs, self.collector, sink, self.path)
        self.read = Read(
            self.reader, self.inputs, self.feed, self.raw_reader, self.topics, self.infos,
            self.path,
        )  # fmt: skip

    def read_all(self, progress: ProgressCallback | None) -> int:
        """Read every message (chunk by chunk where possible), then release the last
        block; the number of messages read."""
        chunked: ChunkedMcap | ChunkedBag | ChunkedDb3 | None = None
        reader = self.raw_reader or self.bag_reader
        if self.chunked_storage is not None:
            if self.bag_reader is not None:
                chunked = open_chunked_bag(self.chunked_storage)
            elif self.db3:
                chunked = open_chunked_db3(self.chunked_storage, self.roles)
            else:
                chunked = open_chunked(self.chunked_storage)
        if chunked is not None and reader is not None:
            try:
                done = ChunkRead(chunked, reader, self.read).all(self.counts, self.total, progress)
            finally:
                chunked.close()
        else:
            done = self.read.all(self.counts, self.roles, self.total, progress)
        self.read.finish()
        self.feed.process(self.collector.release(final=True))
        return done


def _run_prepass(
    reader: Log, input_path: Path, config: RunConfig, progress: ProgressCallback | None
) -> PrepassResult:
    """Read the log's first ``prepass.duration`` seconds into a :class:`PrepassRun` (the
    open log is the run's: opening a large bag once is its index read once)."""
    stream = _Stream(reader, config, input_path)
    sink = PrepassRun(config.observer, config.initial, config.backend)
    stream.attach(sink)
    with contextlib.suppress(PrepassDone):
        stream.read_all(progress)
    return sink.result()


def _rewinds(config: RunConfig) -> bool:
    """Whether the run starts the hand-over's filter at the first IMU sample."""
    handing = config.estimator == "observer+inekf" or config.gain_mode == "information"
    return handing and config.handover.start == "log"


def _run_rewind(
    reader: Log, input_path: Path, config: RunConfig, progress: ProgressCallback | None
) -> InekfStart | None:
    """Read the log until the observer hands over (``run.rewind``); its estimate carried
    back to the first IMU sample (None: no hand-over, the run is the observer's)."""
    stream = _Stream(reader, config, input_path)
    est = make_estimator(
        config.estimator, config.observer, config.inekf, config.initial, config.backend,
        config.handover, config.gain_mode == "information",
    )  # fmt: skip
    assert isinstance(est, HandoverBlockEstimator)
    g = config.observer.gravity.magnitude
    sink = RewindRun(est, min_age(config.handover, config.inekf.landmark, g))
    stream.attach(sink)
    with contextlib.suppress(RewindDone):
        stream.read_all(progress)
    return sink.start()


def run_log(
    input_path: Path,
    output_path: Path | None = None,
    config: RunConfig | None = None,
    *,
    force: bool = False,
    progress: ProgressCallback | None = None,
    prepass_progress: ProgressCallback | None = None,
) -> RunResult:
    """Run the observer over a log and write ``output_path`` (atomically).

    ``progress`` gets ``(messages read, messages)`` as the log is read;
    ``prepass_progress`` the same for the bias prepass (its first seconds, read before).

    Raises ``LogError`` for an unreadable or unsuitable log, ``OutputError`` when the
    output cannot be written; nothing is left behind on failure.
    """
    config = _resolve_smoother(config or RunConfig())
    input_path = Path(input_path)
    out = Path(output_path) if output_path is not None else default_output_path(input_path)
    true_map = None
    if config.ground_truth.map_file is not None:
        world = config.ground_truth.world_frame or "world"
        true_map = load_map_file(config.ground_truth.map_file, world)
    prepass = None
    run_config = config
    with open_log(input_path) as reader:
        if config.estimator in ("observer", "observer+inekf") and prepass_enabled(config.observer):
            prepass = _run_prepass(reader, input_path, config, prepass_progress)
            observer, initial = second_pass(config.observer, config.initial, prepass)
            run_config = replace(config, observer=observer, initial=initial)
        rewound = None
        if _rewinds(config):
            rewound = _run_rewind(reader, input_path, run_config, prepass_progress)
        damage = reader.damage
        stream = _Stream(reader, config, input_path)
        topics, inputs, collector = stream.topics, stream.inputs, stream.collector
        warnings: list[str] = []
        with McapLogWriter(out, force=force, inputs=(input_path,), sequences=True) as writer:
            run = BlockRun(
                run_config, writer, stream.imu_frame, true_map, truth_frame(config), rewound
            )
            if config.smoother.enabled:
                run.recording = Recording(config.observer.gravity.vector)
            stream.attach(run)
            read, counts = stream.read, stream.counts
            done = stream.read_all(progress)
            run.finish(inputs.tree)
            if progress is not None:
                progress(done, stream.total)
            est = run.estimator
            if not est.started:
                raise LogError(f"{input_path}: topic {topics.imu}: no IMU message")
            skipped = inputs.chains.skip_warnings()
            if est.frames == 0:
                why = _no_frames(inputs, config)
                raise LogError(f"{input_path}: topic {topics.landmarks}: no landmark frame{why}")
            warnings += skipped
            if inputs.tf is not None and inputs.tf.late:
                warnings.append(
                    f"{inputs.tf.late} tag transforms on {topics.landmarks} came after their "
                    "stamp's frame was handed over: dropped"
                )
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
            mismatch = gravity_mismatch(input_path, config)
            if mismatch is not None:
                warnings.append(mismatch)
            dropped = None if inputs.pixels is None else inputs.pixels.summary()
            if dropped is not None:
                warnings.append(f"{input_path}: topic {topics.landmarks}: {dropped}")
            partial: dict[str, str] = {}
            if damage is not None:
                warnings.append(f"{input_path}: {damage.describe()}; read up to the damage")
                if damage.partial:
                    partial = {"partial": "true", "partial_reason": damage.describe()}
            smoothed = _smooth(run, writer, config, stream.imu_frame, warnings)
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
                    "imu_frame": stream.imu_frame,
                    **_prepass_metadata(prepass),
                    **(smoothed_metadata(smoothed) if smoothed is not None else {}),
                    **_handover_metadata(run.estimator),
                    **_rotation_metadata(run.estimator),
                },
            )
    samples, last, rms_att, rms_vel, rms_lm = run.summary_values()
    summary = None
    if last is not None:
        n_settled, s_att, s_vel, s_lm = run.settled_values()
        summary = ErrorSummary(
            samples, last, rms_att, rms_vel, rms_lm,
            SETTLED_AFTER_NS * 1e-9, n_settled, s_att, s_vel, s_lm,
            run.lyapunov_first, run.lyapunov_rises,
        )  # fmt: skip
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
        prepass=prepass,
        smoothed=smoothed,
        estimator_notes=_notes(run.estimator),
    )


def _no_frames(inputs: Inputs, config: RunConfig) -> str:
    """Why a run saw no landmark frame, when it can say."""
    skipped = inputs.chains.skip_warnings()
    if skipped:
        return f" ({'; '.join(skipped)})"
    if inputs.tf is not None:
        others = ", ".join(f"{p} -> {c}" for p, c in sorted(inputs.tf.others)[:8])
        patterns = ", ".join(config.detections.tf_id_patterns)
        return (
            f" (no transform's child frame matches detections.tf_id_patterns: {patterns}; "
            f"transforms seen: {others or 'none'})"
        )
    return ""


def _resolve_smoother(config: RunConfig) -> RunConfig:
    """``smoother.enabled`` decided: on by default when gtsam is installed."""
    have = smoother_available()
    if config.smoother.enabled and not have:
        raise ConfigError(
            "smoother.enabled is true but gtsam is not installed: "
            "pip install '.[smooth]' in the lislam clone"
        )
    on = config.smoother.active(have)
    if config.smoother.enabled is on:
        return config
    return replace(config, smoother=replace(config.smoother, enabled=on))


def _smooth(
    run: BlockRun, writer: McapLogWriter, config: RunConfig, imu_frame: str, warnings: list[str]
) -> SmoothedRun | None:
    """The smoother over the recorded run; its topics written when it converged."""
    if run.recording is None:
        return None
    result = smooth(run.recording.freeze(), config.smoother)
    run.recording = None  # the memory back
    errors = None
    if result.converged:
        truth = concat_truths(run.truth_parts)
        errors = write_smoothed(
            writer, result, config, imu_frame, truth, run.true_map, run.settled_from_ns
        )
    else:
        warnings.append(
            f"the smoother did not converge: {result.reason} (cost {result.initial_cost:.6g} "
            f"-> {result.final_cost:.6g} after {result.iterations} iterations); "
            "only the observer's estimate is written"
        )
    return summary_of(result, errors)


def _notes(est: AnyBlockEstimator) -> tuple[str, ...]:
    rotation = _filter_rotation(est)
    found: tuple[str, ...] = ()
    if rotation is not None:
        C, sigma = rotation
        phi = np.degrees(so3.log(C))
        found = (
            "camera-IMU rotation estimated by the filter: "
            f"[{', '.join(f'{c:.3f}' for c in phi)}] deg (rotation vector, IMU axes), "
            f"sigma [{', '.join(f'{c:.3f}' for c in np.degrees(sigma))}] deg",
        )
    if not isinstance(est, HandoverBlockEstimator):
        return found
    if not est.events:
        return ("no hand-over: the observer's innovations never passed the test", *found)
    return (*(e.describe() for e in est.events), *found)


def _filter_rotation(est: AnyBlockEstimator) -> tuple[np.ndarray, np.ndarray] | None:
    """The dense filter's camera-IMU rotation ``C^`` and its standard deviations [rad]
    at the end of the run (``inekf.extrinsic_rotation`` > 0), else None."""
    f = est.filter if isinstance(est, HandoverBlockEstimator) else est
    if not isinstance(f, InekfBlockEstimator) or not f.started:
        return None
    s = f.state()
    if s.C is None:
        return None
    rows = slice(ROBOT, ROBOT + EXTRINSIC)
    return s.C, np.sqrt(np.diag(s.P[rows, rows]))


def _rotation_metadata(est: AnyBlockEstimator) -> dict[str, str]:
    """``inekf_rotation_xyzw`` and ``inekf_rotation_sigma`` [rad] when estimated."""
    rotation = _filter_rotation(est)
    if rotation is None:
        return {}
    C, sigma = rotation
    return {
        "inekf_rotation_xyzw": " ".join(repr(float(v)) for v in so3.to_quaternion_xyzw(C)),
        "inekf_rotation_sigma": " ".join(repr(float(v)) for v in sigma),
    }


def _handover_metadata(est: AnyBlockEstimator) -> dict[str, str]:
    """``observer+inekf``: every change of estimator (stamp, to, reason), one per line."""
    if not isinstance(est, HandoverBlockEstimator):
        return {}
    lines = [f"{e.stamp_ns} {e.to} {e.reason}" for e in est.events]
    return {"handover": "\n".join(lines), "handover_final": est.active}


def _prepass_metadata(prepass: PrepassResult | None) -> dict[str, str]:
    if prepass is None:
        return {}
    return {
        "prepass_gyro_bias": " ".join(repr(c) for c in prepass.gyro_bias),
        "prepass_accel_bias": " ".join(repr(c) for c in prepass.accel_bias),
        "prepass_elapsed": repr(prepass.elapsed),
    }
