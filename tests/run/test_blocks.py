"""``lislam run``'s core per block: the output does not depend on where blocks are cut,
every IMU sample gets an estimate and every ground-truth stamp an error; what it writes for
viewers (Foxglove, RViz): transforms, markers, paths, biases."""

from __future__ import annotations

import functools
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.evaluation.alignment import AlignmentMethod
from lislam_cli.evaluation.metrics import evaluate
from lislam_cli.evaluation.output import quaternions_to_matrices, read_run
from lislam_cli.logs.write import LATCHED_QOS_PROFILES, QOS_PROFILES
from lislam_cli.msgs import topics
from lislam_cli.msgs import typestore as schemas
from lislam_cli.run import blocks, pipeline, reorder
from lislam_cli.run.pipeline import run_log, truth_frame
from tests import evalruns
from tests.run import simlogs

ROOT = Path(__file__).resolve().parents[2]
FIGURE8 = ROOT / "sample_logs" / "figure8.mcap"

NEW_TOPICS = {
    topics.TF_TOPIC: schemas.TF_MESSAGE,
    topics.TF_STATIC_TOPIC: schemas.TF_MESSAGE,
    topics.MARKERS_TOPIC: schemas.MARKER_ARRAY,
    topics.CLOUD_TOPIC: schemas.POINT_CLOUD2,
    topics.TRUTH_MARKERS_TOPIC: schemas.MARKER_ARRAY,
    topics.PATH_TOPIC: schemas.PATH,
    topics.TRUTH_PATH_TOPIC: schemas.PATH,
    topics.IMU_BIAS_TOPIC: schemas.IMU_BIAS,
}


@functools.cache
def _figure8() -> Path:
    out = evalruns.workdir() / "figure8-sample.lislam.mcap"
    run_log(FIGURE8, out, RunConfig())
    return out


def _messages(path: Path, wanted: list[str]) -> dict[str, list[tuple[int, Any]]]:
    """Every message of ``wanted`` (log time, decoded by rosbags' type store)."""
    out: dict[str, list[tuple[int, Any]]] = {t: [] for t in wanted}
    with AnyReader([path], default_typestore=schemas.typestore()) as reader:
        conns = [c for c in reader.connections if c.topic in wanted]
        for c, t, raw in reader.messages(connections=conns):
            out[c.topic].append((t, reader.deserialize(raw, c.msgtype)))
    return out


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def test_new_topics_have_their_types_and_decode() -> None:
    path = _figure8()
    with AnyReader([path], default_typestore=schemas.typestore()) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    for topic, typename in NEW_TOPICS.items():
        assert types[topic] == typename, topic
    msgs = _messages(path, list(NEW_TOPICS))
    assert all(msgs[t] for t in NEW_TOPICS)
    for topic in (topics.TF_STATIC_TOPIC, topics.PATH_TOPIC, topics.TRUTH_PATH_TOPIC,
                  topics.TRUTH_MARKERS_TOPIC):  # fmt: skip
        assert len(msgs[topic]) == 1, topic


def test_tf_is_the_estimate_at_every_imu_sample() -> None:
    path = _figure8()
    msgs = _messages(path, [topics.TF_TOPIC, topics.POSE_TOPIC])
    tf, poses = msgs[topics.TF_TOPIC], msgs[topics.POSE_TOPIC]
    assert len(tf) == len(poses) == 6001
    for (t1, m), (t2, p) in zip(tf, poses, strict=True):
        assert t1 == t2
        (ts,) = m.transforms
        assert (ts.header.frame_id, ts.child_frame_id) == ("map", "imu")
        assert _ns(ts.header.stamp) == _ns(p.header.stamp) == t1
        v, q = ts.transform.translation, ts.transform.rotation
        pp, pq = p.pose.position, p.pose.orientation
        assert (v.x, v.y, v.z, q.x, q.y, q.z, q.w) == (pp.x, pp.y, pp.z, pq.x, pq.y, pq.z, pq.w)


def _static(path: Path) -> tuple[int, list[Any]]:
    ((t, msg),) = _messages(path, [topics.TF_STATIC_TOPIC])[topics.TF_STATIC_TOPIC]
    return t, list(msg.transforms)


def test_tf_static_copies_the_input_and_aligns_world_to_map_at_the_start() -> None:
    path = _figure8()
    t, transforms = _static(path)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert summary.statistics is not None
    assert t == summary.statistics.message_start_time
    assert [(s.header.frame_id, s.child_frame_id) for s in transforms] == [
        ("world", "map"),
        ("imu", "camera"),
    ]
    camera = transforms[1].transform
    assert (camera.translation.x, camera.translation.y, camera.translation.z) == (0.1, 0.0, 0.0)
    channels = {c.topic: c for c in summary.channels.values()}
    assert channels[topics.TF_STATIC_TOPIC].metadata["offered_qos_profiles"] == LATCHED_QOS_PROFILES
    assert channels[topics.TF_TOPIC].metadata["offered_qos_profiles"] == QOS_PROFILES
    qos = yaml.safe_load(LATCHED_QOS_PROFILES)[0]
    assert (qos["history"], qos["depth"], qos["durability"]) == (1, 1, 1)  # transient local


def test_world_to_map_overlays_truth_and_estimate_with_the_4dof_ate() -> None:
    """After ``world -> map`` the estimate's RMS distance to the truth is the 4-DoF ATE."""
    path = _figure8()
    _, transforms = _static(path)
    tf = transforms[0].transform
    q = tf.rotation
    R = quaternions_to_matrices(np.array([[q.x, q.y, q.z, q.w]]))[0]
    t = np.array([tf.translation.x, tf.translation.y, tf.translation.z])
    run = read_run(path)
    ev = evaluate(run)
    assert ev.pairs is not None
    overlaid = ev.pairs.estimate.x @ R.T + t
    rms = math.sqrt(float(np.mean(np.sum((overlaid - ev.pairs.truth.x) ** 2, axis=1))))
    assert rms == pytest.approx(ev.ate[AlignmentMethod.FOUR_DOF].rmse, rel=1e-9, abs=1e-12)
    assert rms < 0.05
    # the rotation is about gravity (z up) only
    assert R[2, 2] == pytest.approx(1.0, abs=1e-12)


def test_truth_is_in_world_and_the_estimate_in_map() -> None:
    msgs = _messages(
        _figure8(),
        [topics.TRUTH_POSE_TOPIC, topics.TRUTH_VELOCITY_TOPIC, topics.TRUTH_PATH_TOPIC,
         topics.TRUTH_MARKERS_TOPIC, topics.PATH_TOPIC, topics.MARKERS_TOPIC, topics.POSE_TOPIC],
    )  # fmt: skip
    for topic in (topics.TRUTH_POSE_TOPIC, topics.TRUTH_VELOCITY_TOPIC, topics.TRUTH_PATH_TOPIC):
        assert {m.header.frame_id for _, m in msgs[topic]} == {"world"}, topic
    for topic in (topics.PATH_TOPIC, topics.POSE_TOPIC):
        assert {m.header.frame_id for _, m in msgs[topic]} == {"map"}, topic
    for topic, frame in ((topics.MARKERS_TOPIC, "map"), (topics.TRUTH_MARKERS_TOPIC, "world")):
        frames = {mk.header.frame_id for _, m in msgs[topic] for mk in m.markers}
        assert frames == {frame}, topic
    assert truth_frame(RunConfig()) == "world"


def test_paths_are_the_trajectories_at_ten_hertz() -> None:
    path = _figure8()
    msgs = _messages(path, [topics.PATH_TOPIC, topics.TRUTH_PATH_TOPIC, topics.POSE_TOPIC])
    ((_, est),) = msgs[topics.PATH_TOPIC]
    poses = dict(msgs[topics.POSE_TOPIC])
    stamps = [_ns(p.header.stamp) for p in est.poses]
    first, last = min(poses), max(poses)
    period = blocks.PATH_PERIOD_NS
    assert (stamps[0], stamps[-1]) == (first, last)
    assert len(stamps) == (last - first) // period + 1 + ((last - first) % period != 0)
    assert np.all(np.diff(stamps) > 0)
    for p in est.poses:
        assert p.pose == poses[_ns(p.header.stamp)].pose
    ((_, truth),) = msgs[topics.TRUTH_PATH_TOPIC]
    assert len(truth.poses) == len(stamps)


def test_markers_show_every_estimated_landmark_with_its_id() -> None:
    path = _figure8()
    msgs = _messages(path, [topics.MARKERS_TOPIC, topics.LANDMARKS_TOPIC])
    maps = dict(msgs[topics.LANDMARKS_TOPIC])
    markers = msgs[topics.MARKERS_TOPIC]
    assert 0 < len(markers) < len(maps)
    times = [t for t, _ in markers]
    for (t, m), prev in zip(markers, [None, *times], strict=False):
        lm = maps[t].landmarks
        spheres = [mk for mk in m.markers if mk.type == 2]
        texts = [mk for mk in m.markers if mk.type == 9]
        assert [mk.id for mk in spheres] == [mk.id for mk in texts] == [x.id for x in lm]
        assert [mk.text for mk in texts] == [str(x.id) for x in lm]
        assert [mk.pose.position for mk in spheres] == [x.position for x in lm]
        if prev is not None:  # decimated, except when a landmark is added
            grew = len(lm) != len(maps[max(s for s in maps if s < t)].landmarks)
            assert grew or t - prev >= blocks.MARKER_PERIOD_NS


def test_cloud_is_the_markers_map_as_points() -> None:
    """``/lislam/landmarks/cloud``: at the markers' stamps, a float32 point and the id per
    landmark of the map, in ``map``."""
    msgs = _messages(_figure8(), [topics.CLOUD_TOPIC, topics.MARKERS_TOPIC, topics.LANDMARKS_TOPIC])
    maps = dict(msgs[topics.LANDMARKS_TOPIC])
    clouds = msgs[topics.CLOUD_TOPIC]
    assert [t for t, _ in clouds] == [t for t, _ in msgs[topics.MARKERS_TOPIC]]
    for t, c in clouds:
        lm = maps[t].landmarks
        assert c.header.frame_id == "map"
        assert _ns(c.header.stamp) == t
        pts = np.frombuffer(c.data.tobytes(), dtype=[("xyz", "<f4", 3), ("id", "<i4")])
        assert pts["id"].tolist() == [x.id for x in lm]
        xyz = [[x.position.x, x.position.y, x.position.z] for x in lm]
        np.testing.assert_allclose(pts["xyz"], np.array(xyz).reshape(-1, 3), rtol=1e-6, atol=1e-6)


def test_imu_bias_after_every_frame_ends_at_the_run_s_biases() -> None:
    path = _figure8()
    msgs = _messages(path, [topics.IMU_BIAS_TOPIC, topics.INNOVATION_TOPIC])
    bias = msgs[topics.IMU_BIAS_TOPIC]
    assert [t for t, _ in bias] == [t for t, _ in msgs[topics.INNOVATION_TOPIC]]
    assert {m.header.frame_id for _, m in bias} == {"imu"}
    g = np.array([[m.gyro_bias.x, m.gyro_bias.y, m.gyro_bias.z] for _, m in bias])
    a = np.array([[m.accel_bias.x, m.accel_bias.y, m.accel_bias.z] for _, m in bias])
    assert np.all(np.abs(g) < 0.2)  # the clamps
    assert np.all(np.abs(a) < 0.5)
    assert np.ptp(g, axis=0).max() > 0.0  # estimated, not constant


def test_messages_are_numbered_per_channel() -> None:
    with _figure8().open("rb") as f:
        seqs: dict[str, list[int]] = {}
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            seqs.setdefault(channel.topic, []).append(message.sequence)
    for topic, values in seqs.items():
        assert sorted(values) == list(range(len(values))), topic


def test_without_ground_truth_no_world_frame() -> None:
    path = evalruns.no_truth_output()
    _, transforms = _static(path)
    assert [(s.header.frame_id, s.child_frame_id) for s in transforms] == [("imu", "camera")]
    with AnyReader([path], default_typestore=schemas.typestore()) as reader:
        names = {c.topic for c in reader.connections}
    assert {topics.PATH_TOPIC, topics.MARKERS_TOPIC} <= names
    assert not names & {topics.TRUTH_PATH_TOPIC, topics.TRUTH_MARKERS_TOPIC}
    run = read_run(path)  # lislam's own reader still reads it
    assert run.truth is None
    assert len(run.estimate) > 0


def _field(typename: str, path: list[str]) -> bool:
    """Whether ``typename`` has the (nested) field ``path``."""
    store = schemas.typestore()
    for name in path:
        fields = dict(store.fielddefs[typename][1])
        if name not in fields:
            return False
        _, ref = fields[name]
        typename = ref if isinstance(ref, str) else ""
    return True


def test_the_foxglove_layout_uses_what_a_run_writes() -> None:
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    with AnyReader([_figure8()], default_typestore=schemas.typestore()) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    panels = layout["configById"]
    assert {k.split("!")[0] for k in panels} == {"3D", "Plot"}
    three_d = panels["3D!lislam"]
    assert three_d["followTf"] == "map"
    for topic in three_d["topics"]:
        assert topic in types, topic
    plotted = 0
    for key, config in panels.items():
        for entry in config.get("paths", []):
            topic, _, field = entry["value"].partition(".")
            assert topic in types, key
            assert _field(types[topic], field.split(".")), entry["value"]
            plotted += 1
    assert plotted >= 10

    def leaves(node: object) -> list[str]:
        if isinstance(node, str):
            return [node]
        assert isinstance(node, dict)
        return leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)


def test_block_boundaries_do_not_change_the_output(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[int] = []
    real = blocks.BlockRun.process

    def spy(self: blocks.BlockRun, block: reorder.Released) -> None:
        calls.append(len(block.imu_stamps))
        real(self, block)

    monkeypatch.setattr(blocks.BlockRun, "process", spy)
    monkeypatch.setattr(pipeline, "CHUNKED_READ", False)  # blocks cut at any message
    path = simlogs.log("ros2-sqlite3")
    config = replace(simlogs.CONFIG, reorder_window=0.05)
    whole, one = simlogs.run(path, tmp_path / "one.mcap", config)
    n_whole = len(calls)
    monkeypatch.setattr(reorder, "BLOCK_EVENTS", 100)  # blocks of ~70 inputs
    cut, many = simlogs.run(path, tmp_path / "many.mcap", config)
    assert n_whole == 1
    assert 5 < len(calls) - n_whole < 20
    np.testing.assert_array_equal(one.estimate.stamps_ns, many.estimate.stamps_ns)
    np.testing.assert_array_equal(one.estimate.x, many.estimate.x)
    assert one.errors is not None
    assert many.errors is not None
    np.testing.assert_array_equal(one.errors.stamps_ns, many.errors.stamps_ns)
    np.testing.assert_array_equal(one.errors.position, many.errors.position)
    assert whole.errors is not None
    assert cut.errors is not None
    assert whole.errors.samples == cut.errors.samples
    assert whole.errors.rms_landmark == pytest.approx(cut.errors.rms_landmark, rel=1e-12)


def test_every_input_has_its_output(tmp_path: Path) -> None:
    result, data = simlogs.run(simlogs.log("ros2-sqlite3"), tmp_path / "out.mcap")
    counts = {t.name: t.count for t in data.topics}
    imu = result.message_counts[result.topics.imu]
    assert counts[topics.POSE_TOPIC] == counts[topics.ODOMETRY_TOPIC] == len(data.estimate) == imu
    assert result.topics.ground_truth_pose is not None
    truth = result.message_counts[result.topics.ground_truth_pose]
    # an error per truth stamp after the first IMU sample
    assert 0 < counts[topics.ERRORS_TOPIC] <= truth
    assert counts[topics.LANDMARKS_TOPIC] > 0
    assert result.errors is not None
    assert result.errors.samples == counts[topics.ERRORS_TOPIC]
    assert math.isfinite(result.errors.rms_landmark)
    assert np.all(np.diff(data.estimate.stamps_ns) > 0)
