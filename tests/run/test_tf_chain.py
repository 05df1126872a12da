"""Landmarks from /tf and moving cameras, through ``lislam run``: every reader, the same run.

A figure-eight flight written with its detections as tag transforms on ``/tf`` must give
the run of the same flight with ``LandmarkArray`` detections (the same measurements); a
camera on a pan joint (its pose on ``/tf``) must give the accuracy of a fixed camera.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core.frames import FrameTree, StaticTransform, Transform
from lislam_cli.core.tf_chain import DynamicEdges
from lislam_cli.errors import LogError
from lislam_cli.evaluation.output import RunData
from lislam_cli.logs.formats import open_writer
from lislam_cli.logs.read import open_log
from lislam_cli.msgs.tf_landmarks import TfIdRules
from lislam_cli.run import pipeline, reorder
from lislam_cli.run.tf_chain import (
    FrameChains,
    dynamic_tf_topics,
    read_dynamic_edges,
    tf_landmark_topics,
)
from lislam_cli.sim.scenarios import Figure8Scenario, simulate
from lislam_cli.sim.write import pan_joint, write_simulation
from tests.run import simlogs

SCENARIO = Figure8Scenario(duration=1.0, seed=5)
#: a narrow view: some frames see no tag (no /tf message), gaps longer than the window
SPARSE = replace(SCENARIO, duration=3.0, fov=40.0, max_range=5.0)
PAN = replace(SCENARIO, camera_pan=30.0, camera_pan_rate=0.2)


def _log(tmp: Path, sc: Figure8Scenario, fmt: str, kind: str) -> Path:
    path = tmp / f"{kind}-{fmt}{simlogs.SUFFIX[fmt]}"
    write_simulation(simulate(sc), path, fmt=fmt, detections=kind)
    return path


def _same(a: RunData, b: RunData, tol: float = 0.0) -> None:
    np.testing.assert_array_equal(a.estimate.stamps_ns, b.estimate.stamps_ns)
    np.testing.assert_allclose(a.estimate.x, b.estimate.x, rtol=0, atol=tol)
    np.testing.assert_allclose(a.estimate.R, b.estimate.R, rtol=0, atol=tol)


@pytest.mark.parametrize("fmt", ["mcap", "ros1", "ros2-sqlite3"])
def test_tf_landmarks_give_the_run_of_detections(tmp_path: Path, fmt: str) -> None:
    ref, ref_data = simlogs.run(_log(tmp_path, SCENARIO, "mcap", "lislam"), tmp_path / "r.mcap")
    res, data = simlogs.run(_log(tmp_path, SCENARIO, fmt, "tf"), tmp_path / "t.mcap")
    assert res.topics.landmarks == "/tf"
    assert res.landmarks == ref.landmarks
    _same(data, ref_data, 1e-9)


@pytest.mark.slow
def test_every_reader_gives_the_same_sparse_tf_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Frames with no tag, gaps longer than the reorder window, small blocks (released
    while a stamp's tags wait for the next stamp): the chunk reader, the message reader
    and the ROS 1 chunk reader give the run of the LandmarkArray log."""
    monkeypatch.setattr(reorder, "BLOCK_EVENTS", 50)
    mcap = _log(tmp_path, SPARSE, "mcap", "tf")
    with open_log(mcap) as log:
        tf_count = log.topics()["/tf"].count
    assert tf_count < 61  # some frames saw nothing
    _, ref_data = simlogs.run(_log(tmp_path, SPARSE, "mcap", "lislam"), tmp_path / "r.mcap")
    _, chunked = simlogs.run(mcap, tmp_path / "a.mcap")
    _same(chunked, ref_data)
    _, ros1 = simlogs.run(_log(tmp_path, SPARSE, "ros1", "tf"), tmp_path / "b.mcap")
    _same(ros1, ref_data)
    monkeypatch.setattr(pipeline, "CHUNKED_READ", False)
    _, by_message = simlogs.run(mcap, tmp_path / "c.mcap")
    _same(by_message, ref_data)


def test_a_tf_without_tags_is_no_landmark_topic(tmp_path: Path) -> None:
    path = _log(tmp_path, PAN, "mcap", "lislam")  # /tf holds the joint only
    with open_log(path) as log:
        infos = log.topics()
        assert dynamic_tf_topics(infos, "/tf_static") == ["/tf"]
        assert tf_landmark_topics(log, infos, None, TfIdRules()) == []  # a detection topic
        del infos["/landmarks"]
        assert tf_landmark_topics(log, infos, None, TfIdRules()) == []  # no tag on /tf
    tags = _log(tmp_path, PAN, "mcap", "tf")
    with open_log(tags) as log:
        assert tf_landmark_topics(log, log.topics(), None, TfIdRules()) == ["/tf"]


def test_dynamic_edges_of_a_panning_camera(tmp_path: Path) -> None:
    path = _log(tmp_path, PAN, "ros1", "tf")  # joint and tags on one /tf
    edges = read_dynamic_edges(path, ["/tf"], TfIdRules()).build()
    assert list(edges) == ["camera_pan"]  # the tags are not edges
    joint = edges["camera_pan"]
    assert joint.parent == "imu"
    assert len(joint.stamps) == 32  # 30 Hz over 1 s, and one period beyond
    stamp = int(joint.stamps[7])
    at = joint.at(stamp)
    assert at is not None
    exact = pan_joint(PAN, stamp).transform
    np.testing.assert_allclose(at.rotation, exact.rotation, atol=1e-15)
    between = joint.at(stamp + 10_000_000)  # interpolated: close to the exact joint
    assert between is not None
    err = np.linalg.norm(between.rotation - pan_joint(PAN, stamp + 10_000_000).transform.rotation)
    assert err < 1e-4


def test_frame_chains_load_once_and_count_skips() -> None:
    calls = []

    def load() -> DynamicEdges:
        calls.append(1)
        edges = DynamicEdges()
        for stamp in (100, 200):
            edges.add("imu", "pan", stamp, Transform.of(np.eye(3), [0.0, 0.0, stamp * 1e-3]))
        return edges

    tree = FrameTree([StaticTransform("pan", "camera", Transform.identity())])
    tree.add(StaticTransform("imu", "fixed", Transform.of(np.eye(3), [1.0, 0.0, 0.0])))
    chains = FrameChains(tree, "imu", load)
    fixed = chains.to_imu("fixed", 5)
    assert isinstance(fixed, Transform)
    assert calls == []  # a static chain reads no /tf
    moving = chains.to_imu("camera", 150)
    assert isinstance(moving, Transform)
    np.testing.assert_allclose(moving.translation, [0.0, 0.0, 0.15])
    assert not isinstance(chains.to_imu("camera", 250), Transform)  # beyond the samples
    assert not isinstance(chains.to_imu("camera", 50), Transform)
    assert chains.to_imu("elsewhere", 150) is None
    assert calls == [1]
    (line,) = chains.skip_warnings()
    assert line.startswith("2 landmark frames skipped: their stamps lie outside the /tf samples")
    assert "imu -> pan" in line
    assert "pan->camera" in chains.known()
    assert "imu->pan (/tf)" in chains.known()


def test_tf_and_panning_camera_together(tmp_path: Path) -> None:
    """Tags and the joint on one /tf, ROS 1 and MCAP: the run of the LandmarkArray log of
    the same panning flight (the joint's samples cover the flight: nothing skipped)."""
    _, ref = simlogs.run(_log(tmp_path, PAN, "mcap", "lislam"), tmp_path / "r.mcap")
    for fmt in ("mcap", "ros1"):
        res, data = simlogs.run(_log(tmp_path, PAN, fmt, "tf"), tmp_path / f"{fmt}.mcap")
        assert res.topics.landmarks == "/tf"
        assert not res.warnings
        _same(data, ref, 1e-9)


def test_frames_outside_the_joint_samples_are_skipped(tmp_path: Path) -> None:
    """A joint whose /tf starts late (its first second cut): those frames are skipped
    and the run says how many."""
    path = _log(tmp_path, replace(PAN, duration=2.0), "mcap", "lislam")
    cut = tmp_path / "cut.mcap"
    start = PAN.start_ns + 10**9
    with open_log(path) as log, open_writer(cut, "mcap") as w:
        topics = log.topics()
        for raw in log.messages(list(topics)):
            if raw.topic == "/tf" and raw.log_time_ns < start:
                continue
            w.write(raw.topic, raw.msgtype, raw.msg, raw.log_time_ns)
    res, _ = simlogs.run(cut, tmp_path / "o.mcap")
    (warning,) = [w for w in res.warnings if "skipped" in w]
    assert warning.startswith("20 landmark frames skipped")
    assert "imu -> camera_pan" in warning


def test_no_chain_through_tf_is_an_error(tmp_path: Path) -> None:
    path = _log(tmp_path, PAN, "mcap", "lislam")
    cfg = replace(simlogs.CONFIG, frames=replace(RunConfig().frames, imu="body"))
    with pytest.raises(LogError, match=r"imu->camera_pan \(/tf\)"):
        simlogs.run(path, tmp_path / "o.mcap", cfg)


@pytest.mark.slow
def test_a_panning_camera_is_as_accurate_as_a_fixed_one(tmp_path: Path) -> None:
    """30 s figure eight, default noise: a camera panning +-30 deg at 0.2 Hz (its joint on
    /tf at 30 Hz, interpolated) against the same flight with a fixed camera."""
    fixed = replace(Figure8Scenario(), duration=30.0)
    panning = replace(fixed, camera_pan=30.0, camera_pan_rate=0.2)
    config = RunConfig()
    out = {}
    for name, sc in (("fixed", fixed), ("panning", panning)):
        (tmp_path / name).mkdir()
        log = _log(tmp_path / name, sc, "mcap", "tf")
        res = pipeline.run_log(log, tmp_path / f"{name}.mcap", config)
        assert res.errors is not None
        out[name] = res.errors
    a, b = out["fixed"], out["panning"]
    assert b.settled_samples == a.settled_samples > 3000
    # [deg], [m/s], [m]: within a factor 1.5 of the fixed camera (other tags are seen)
    assert b.settled_rms_reduced_attitude < 1.5 * a.settled_rms_reduced_attitude
    assert b.settled_rms_body_velocity < 1.5 * a.settled_rms_body_velocity
    assert b.settled_rms_landmark < 1.5 * a.settled_rms_landmark


def test_a_time_offset_moves_tf_frames_as_detections(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(reorder, "BLOCK_EVENTS", 50)  # pending frames flushed on the IMU clock
    cfg = replace(simlogs.CONFIG, detections=replace(RunConfig().detections, time_offset=0.3))
    _, ref = simlogs.run(_log(tmp_path, SPARSE, "mcap", "lislam"), tmp_path / "r.mcap", cfg)
    _, got = simlogs.run(_log(tmp_path, SPARSE, "mcap", "tf"), tmp_path / "t.mcap", cfg)
    _same(got, ref)


def test_tf_chosen_by_config_without_tags_says_why(tmp_path: Path) -> None:
    path = _log(tmp_path, PAN, "mcap", "lislam")  # /tf holds the pan joint only
    cfg = replace(simlogs.CONFIG, topics=replace(RunConfig().topics, landmarks="/tf"))
    with pytest.raises(LogError, match="no landmark frame") as info:
        simlogs.run(path, tmp_path / "o.mcap", cfg)
    assert "no transform's child frame matches detections.tf_id_patterns" in str(info.value)
    assert "transforms seen: imu -> camera_pan" in str(info.value)
