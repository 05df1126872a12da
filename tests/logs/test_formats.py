"""Every format x detection type: written by the project's writers, read back, same estimate.

The matrix runs the same short figure-eight scenario through every log format and every
detection type (and tag transforms on ``/tf``) and checks that ``lislam run`` gives the same
estimate to 1e-9.
"""

from __future__ import annotations

import itertools
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader, AnyReaderError

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.core.frames import frame_to
from lislam_cli.errors import ConfigError, OutputError
from lislam_cli.logs.formats import FORMATS, open_writer
from lislam_cli.logs.read import open_log
from lislam_cli.msgs import typestore
from lislam_cli.msgs.detections import frame_from_msg
from lislam_cli.msgs.tf_landmarks import TfIdRules, TfLandmarkGrouper
from lislam_cli.run.pipeline import run_log
from lislam_cli.sim.scenarios import Figure8Scenario, Simulation, simulate
from lislam_cli.sim.write import (
    SIM_DETECTIONS,
    default_log_name,
    static_transforms,
    write_simulation,
)

# corners need a tag size in the configuration: tests/run/test_pixels.py runs them
MATRIX = list(itertools.product(FORMATS, [k for k in SIM_DETECTIONS if k != "corners"]))
TYPES = {
    ("lislam", 1): typestore.LANDMARK_ARRAY,
    ("lislam", 2): typestore.LANDMARK_ARRAY,
    ("fiducial", 1): typestore.FIDUCIAL_TRANSFORM_ARRAY,
    ("fiducial", 2): typestore.FIDUCIAL_TRANSFORM_ARRAY,
    ("apriltag", 1): typestore.APRILTAG_ROS_ARRAY,
    ("apriltag", 2): typestore.ISAAC_APRILTAG_ARRAY,
    ("vision", 1): typestore.DETECTION3D_ARRAY,
    ("vision", 2): typestore.DETECTION3D_ARRAY,
    ("tf", 1): typestore.TF_MESSAGE,
    ("tf", 2): typestore.TF_MESSAGE,
}


@pytest.fixture(scope="module")
def sim() -> Simulation:
    return simulate(Figure8Scenario(duration=1.0, seed=4))


def log_path(directory: Path, fmt: str, kind: str) -> Path:
    return directory / default_log_name(f"{fmt}-{kind}", fmt)


@pytest.fixture(scope="module")
def matrix(
    sim: Simulation, tmp_path_factory: pytest.TempPathFactory
) -> dict[tuple[str, str], Path]:
    """Every format x detection type written, and each run once (outputs beside them)."""
    directory = tmp_path_factory.mktemp("matrix")
    out = {}
    for fmt, kind in MATRIX:
        path = log_path(directory, fmt, kind)
        write_simulation(sim, path, fmt=fmt, detections=kind)
        run_log(path, directory / f"{fmt}-{kind}.out.mcap", RunConfig())
        out[fmt, kind] = path
    return out


def estimates(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """All estimated poses (x, quaternion) and the final map of a run's output."""
    poses, final = [], None
    with open_log(path) as log:
        for raw in log.messages(["/lislam/pose", "/lislam/landmarks"]):
            if raw.topic == "/lislam/pose":
                p, q = raw.msg.pose.position, raw.msg.pose.orientation
                poses.append([p.x, p.y, p.z, q.x, q.y, q.z, q.w])
            else:
                final = [
                    [lm.id, lm.position.x, lm.position.y, lm.position.z] for lm in raw.msg.landmarks
                ]
    assert final is not None
    return np.array(poses), np.array(final)


@pytest.mark.slow
def test_same_estimate_in_every_format_and_detection_type(
    matrix: dict[tuple[str, str], Path],
) -> None:
    ref_poses, ref_map = estimates(matrix["mcap", "lislam"].with_name("mcap-lislam.out.mcap"))
    assert len(ref_poses) == 201
    assert len(ref_map) > 3
    for (fmt, kind), path in matrix.items():
        poses, final = estimates(path.with_name(f"{fmt}-{kind}.out.mcap"))
        assert poses.shape == ref_poses.shape, (fmt, kind)
        assert np.max(np.abs(poses - ref_poses)) < 1e-9, (fmt, kind)
        assert np.array_equal(final[:, 0], ref_map[:, 0]), (fmt, kind)
        assert np.max(np.abs(final - ref_map)) < 1e-9, (fmt, kind)


@pytest.mark.parametrize(("fmt", "kind"), MATRIX)
def test_round_trip(
    matrix: dict[tuple[str, str], Path], sim: Simulation, fmt: str, kind: str
) -> None:
    """The log holds the simulation's frames in the camera frame, in the kind's type."""
    (camera,) = static_transforms(sim)
    expected = [
        frame_to(e, camera.transform.inverse(), "camera")
        for e in sim.events()
        if isinstance(e, LandmarkFrame)
    ]
    version = 1 if fmt == "ros1" else 2
    with open_log(matrix[fmt, kind]) as log:
        topics = log.topics()
        topic = SIM_DETECTIONS[kind]
        assert typestore.normalize_msgtype(topics[topic].msgtype) == TYPES[kind, version]
        assert topics["/imu"].count == 201
        assert topics["/tf_static"].count == 1
        if kind == "tf":  # tag transforms, one message a frame: grouped by stamp
            grouper = TfLandmarkGrouper(TfIdRules())
            got = [f for r in log.messages([topic]) for f in grouper.add(r.msg)]
            got += grouper.flush()
        else:
            got = [frame_from_msg(r.msgtype, r.msg) for r in log.messages([topic])]
        (tf,) = [r.msg for r in log.messages(["/tf_static"])]
    assert len(got) == len(expected) == 21
    for g, e in zip(got, expected, strict=True):
        assert (g.stamp_ns, g.frame_id) == (e.stamp_ns, "camera")
        assert np.array_equal(g.ids, e.ids)
        assert np.array_equal(g.positions, e.positions)  # float64 all the way
    (edge,) = tf.transforms
    assert (edge.header.frame_id, edge.child_frame_id) == ("imu", "camera")
    assert edge.transform.translation.x == 0.1


@pytest.mark.parametrize("fmt", [f for f in FORMATS if f != "mcap-json"])
def test_bags_read_with_rosbags_alone(matrix: dict[tuple[str, str], Path], fmt: str) -> None:
    """Each log carries its own definitions: rosbags decodes it with no lislam type store."""
    with AnyReader([matrix[fmt, "vision"]]) as reader:
        conns = [c for c in reader.connections if c.topic == "/detections"]
        first = next(reader.messages(connections=conns))
        msg: Any = reader.deserialize(first[2], conns[0].msgtype)
    assert len(msg.detections) > 0


@pytest.mark.parametrize("fmt", FORMATS)
def test_writers_are_deterministic(sim: Simulation, tmp_path: Path, fmt: str) -> None:
    def digest(path: Path) -> list[tuple[str, bytes]]:
        files = sorted(path.rglob("*")) if path.is_dir() else [path]
        return [(f.name, f.read_bytes()) for f in files if f.is_file()]

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    short = simulate(Figure8Scenario(duration=0.5))
    pa, pb = log_path(a, fmt, "apriltag"), log_path(b, fmt, "apriltag")
    write_simulation(short, pa, fmt=fmt, detections="apriltag")
    write_simulation(short, pb, fmt=fmt, detections="apriltag")
    assert digest(pa) == digest(pb)
    assert not [p for p in a.iterdir() if p.name.startswith(".")]  # no temporary left


def test_ros2_sqlite3_bag_without_definitions(sim: Simulation, tmp_path: Path) -> None:
    """A Humble sqlite3 bag stores no definitions: the shipped .msg files decode it."""
    bag = tmp_path / "humble"
    write_simulation(sim, bag, fmt="ros2-sqlite3", detections="fiducial")
    with sqlite3.connect(bag / "humble.db3") as db:
        db.execute("DELETE FROM message_definitions")
    with pytest.raises(AnyReaderError, match="no type definitions"), AnyReader([bag]):
        pass  # rosbags alone cannot decode it ...
    with open_log(bag) as log:  # ... lislam can
        frames = [frame_from_msg(r.msgtype, r.msg) for r in log.messages(["/fiducial_transforms"])]
    assert len(frames) == 21
    result = run_log(bag, tmp_path / "out.mcap", RunConfig())
    assert result.errors is not None
    assert result.topics.landmarks == "/fiducial_transforms"


def test_ros2_sqlite3_bag_with_some_definitions(sim: Simulation, tmp_path: Path) -> None:
    """Definitions missing for some types only: the rest come from the default store."""
    bag = tmp_path / "partial"
    write_simulation(sim, bag, fmt="ros2-sqlite3", detections="vision")
    with sqlite3.connect(bag / "partial.db3") as db:
        db.execute("DELETE FROM message_definitions WHERE topic_type LIKE 'vision_msgs/%'")
    with open_log(bag) as log:
        frames = [frame_from_msg(r.msgtype, r.msg) for r in log.messages(["/detections"])]
    assert len(frames) == 21


def test_writer_refuses_to_clobber(tmp_path: Path, sim: Simulation) -> None:
    short = simulate(Figure8Scenario(duration=0.2))
    target = tmp_path / "bag"
    target.mkdir()
    (target / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="exists"):
        write_simulation(short, target, fmt="ros2-mcap")
    with pytest.raises(OutputError, match="not a ROS 2 bag directory"):
        write_simulation(short, target, fmt="ros2-mcap", force=True)
    assert (target / "notes.txt").read_text() == "mine"
    bag = tmp_path / "real_bag"
    write_simulation(short, bag, fmt="ros2-mcap")
    write_simulation(short, bag, fmt="ros2-sqlite3", force=True)  # a bag may be replaced
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "real_bag.db3"]
    with pytest.raises(OutputError, match="does not exist"):
        write_simulation(short, tmp_path / "no" / "x.bag", fmt="ros1")


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    path = tmp_path / "x.bag"
    with pytest.raises(OutputError, match="unknown message type"), open_writer(path, "ros1") as w:
        w.write("/x", "nope_msgs/msg/Nope", object(), 1)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(OutputError, match="outside"), open_writer(tmp_path / "b", "ros2-mcap") as w:
        w.write("/x", typestore.IMU, None, -1)
    assert list(tmp_path.iterdir()) == []


def test_bad_format_and_detection_names(tmp_path: Path, sim: Simulation) -> None:
    with pytest.raises(ConfigError, match="unknown log format 'ros3'"):
        write_simulation(sim, tmp_path / "x", fmt="ros3")
    with pytest.raises(ConfigError, match="unknown detection type 'aruco'"):
        write_simulation(sim, tmp_path / "x.mcap", detections="aruco")
    with pytest.raises(OutputError, match="unknown log format"):
        open_writer(tmp_path / "x", "ros3")


def test_ros1_headers_are_numbered_per_topic(matrix: dict[tuple[str, str], Path]) -> None:
    seqs: dict[str, list[int]] = {}
    with AnyReader([matrix["ros1", "lislam"]]) as reader:
        for c, _, raw in reader.messages():
            msg: Any = reader.deserialize(raw, c.msgtype)
            if hasattr(msg, "header"):
                seqs.setdefault(c.topic, []).append(int(msg.header.seq))
    assert {"/imu", "/groundtruth/pose"} <= set(seqs)
    for topic, values in seqs.items():
        assert values == list(range(len(values))), topic
