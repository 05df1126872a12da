"""``lislam inspect`` and ``lislam run`` on the real ROS 1 bags and on simulated logs."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lislam_cli.cli import app
from lislam_cli.config.runconfig import RunConfig
from lislam_cli.logs.formats import open_writer
from lislam_cli.logs.read import open_log
from lislam_cli.msgs import conversions
from lislam_cli.msgs import typestore as schemas
from lislam_cli.msgs.topics import POSE_TOPIC
from lislam_cli.run.inspection import format_inspection, inspect_log
from lislam_cli.sim.scenarios import Figure8Scenario, simulate
from lislam_cli.sim.write import write_simulation
from tests.realdata import need
from tests.run.test_inputs import SC, write_log

runner = CliRunner()


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("insp") / "f8.bag"
    write_simulation(
        simulate(Figure8Scenario(duration=1.0)), path, fmt="ros1", detections="fiducial"
    )
    return path


def test_inspect_a_simulated_bag(sim_bag: Path) -> None:
    res = runner.invoke(app, ["inspect", str(sim_bag)])
    assert res.exit_code == 0, res.output
    out = res.output
    assert f"log: {sim_bag} (ROS 1 bag)" in out
    assert "/imu                    sensor_msgs/msg/Imu" in out
    assert "200.00 Hz" in out
    assert "20.00 Hz" in out
    assert (
        "  landmarks:              /fiducial_transforms: the only landmark topic "
        "(fiducial_msgs/msg/FiducialTransformArray); frame 'camera'"
    ) in out
    assert "  imu -> camera: translation [0.1, 0, 0] m" in out
    assert "landmark frame 'camera' -> IMU frame 'imu': transform known" in out
    assert out.rstrip().endswith("lislam run can use this log")


def test_inspect_reports_a_missing_transform(sim_bag: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text("topics: {tf_static: /groundtruth/pose}\n")  # not a TFMessage topic
    res = runner.invoke(app, ["inspect", str(sim_bag), "-c", str(cfg)])
    assert res.exit_code == 0
    assert "not a static transform type" in res.output
    assert "lislam run would stop:" in res.output
    cfg.write_text("frames: {imu: body}\n")
    insp = inspect_log(sim_bag, RunConfig())
    assert insp.frames == {"imu": "imu", "landmarks": "camera"}
    res = runner.invoke(app, ["inspect", str(sim_bag), "-c", str(cfg)])
    assert "landmark frame 'camera' -> IMU frame 'body': NO TRANSFORM KNOWN" in res.output


def test_inspect_unreadable_log(tmp_path: Path) -> None:
    res = runner.invoke(app, ["inspect", str(tmp_path / "nope.bag")])
    assert res.exit_code == 3
    assert res.output.count("\n") == 1
    assert "no such file" in res.output


def test_dynamic_tf_pairs_are_listed(tmp_path: Path) -> None:
    path = write_log(tmp_path / "tf.mcap", simulate(SC), gt="tf")
    lines = format_inspection(inspect_log(path))
    assert "dynamic transforms (first 200 /tf messages): world -> marker, world -> table" in lines
    (unused,) = [line for line in lines if line.startswith("  /tf:")]
    assert "ground_truth.world_frame" in unused


# -- the real bags ----------------------------------------------------------------------------

BAGS = {
    "jackal_imu_odom.bag": ("/imu/data", "base_link", 50.0),
    "phidgets_imu_upside_down.bag": ("/imu/data_raw", "imu", 248.3),
}


@pytest.mark.parametrize("name", sorted(BAGS))
def test_real_imu_bags(name: str, tmp_path: Path) -> None:
    bag = need("bags", name)
    imu_topic, frame, rate = BAGS[name]
    insp = inspect_log(bag)
    assert insp.format == "ros1"
    (imu,) = [t for t in insp.topics if t.name == imu_topic]
    assert abs((imu.rate_hz or 0.0) - rate) < 0.5
    assert insp.resolution.choices["imu"].topic == imu_topic
    assert insp.frames["imu"] == frame
    assert insp.run_error == f"{bag}: no landmark topic in the log"
    res = runner.invoke(app, ["run", str(bag), "-o", str(tmp_path / "o.mcap")])
    assert res.exit_code == 3
    assert res.output == f"lislam: error: {bag}: no landmark topic in the log\n"
    assert not (tmp_path / "o.mcap").exists()
    with open_log(bag) as log:  # every message decodes
        assert sum(1 for _ in log.messages(list(log.topics()))) == log.message_count


def test_real_jackal_odometry_is_not_ground_truth() -> None:
    insp = inspect_log(need("bags", "jackal_imu_odom.bag"))
    assert insp.resolution.choices["ground_truth_pose"].topic is None
    assert "taken for an estimate" in insp.resolution.unusable["/jackal_velocity_controller/odom"]


def test_real_apriltag_bag_has_pixel_landmarks_and_no_imu(tmp_path: Path) -> None:
    bag = need("bags", "apriltag_detections.bag")
    res = runner.invoke(app, ["inspect", str(bag)])
    assert res.exit_code == 0
    assert "/pg_16061245/tags  apriltag_msgs/msg/ApriltagArrayStamped" in res.output
    assert "3.44 Hz" in res.output
    insp = inspect_log(bag)
    assert insp.resolution.choices["landmarks"].topic == "/pg_16061245/tags"
    res = runner.invoke(app, ["run", str(bag), "-o", str(tmp_path / "o.mcap")])
    assert res.exit_code == 3
    assert res.output.count("\n") == 1
    assert "no IMU topic in the log" in res.output
    with open_log(bag) as log:  # every message decodes, with the bag's own definitions
        tags = [r.msg for r in log.messages(["/pg_16061245/tags"])]
    assert len(tags) == 269
    assert sum(len(t.apriltags) for t in tags) > 0


def test_commands_are_listed_and_documented() -> None:
    root = Path(__file__).resolve().parents[2]
    res = runner.invoke(app, ["--help"])
    assert re.search(r"^  inspect\s+\S", res.output, re.MULTILINE)
    res = runner.invoke(app, ["simulate", "--help"])
    assert re.search(r"^  euroc\s+\S", res.output, re.MULTILINE)
    readme = (root / "README.md").read_text(encoding="utf-8")
    for text in ("lislam inspect LOG", "lislam simulate euroc --imu", "docs/inputs.md"):
        assert text in readme
    inputs = (root / "docs" / "inputs.md").read_text(encoding="utf-8")
    for type_ in (
        "fiducial_msgs/FiducialTransformArray",
        "apriltag_ros/AprilTagDetectionArray",
        "isaac_ros_apriltag_interfaces/AprilTagDetectionArray",
        "vision_msgs/Detection3DArray",
        "detections.time_offset",
        "ground_truth.map_file",
        "frames.transforms",
    ):
        assert type_ in inputs


def test_inspect_says_a_file_is_damaged(tmp_path: Path) -> None:
    data = (Path(__file__).resolve().parents[2] / "sample_logs" / "figure8.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    res = runner.invoke(app, ["inspect", str(cut)])
    assert res.exit_code == 0, res.output
    assert "this file is damaged at byte" in res.output
    assert "exits 5" in res.output


def test_inspect_and_run_agree_on_the_gravity_convention() -> None:
    """The paper's log with ROS gravity: inspect says run would warn, not "can use"."""
    log = Path(__file__).resolve().parents[2] / "sample_logs" / "paper.mcap"
    res = runner.invoke(app, ["inspect", str(log)])
    assert res.exit_code == 0, res.output
    assert "lislam run can use this log" not in res.output
    assert "lislam run would warn: " in res.output
    assert "observer.gravity" in res.output
    yaml = log.with_name("paper.yaml")
    res = runner.invoke(app, ["inspect", str(log), "--config", str(yaml)])
    assert res.output.rstrip().endswith("lislam run can use this log")


def test_a_lislam_output_is_named_as_one(tmp_path: Path) -> None:
    """Run and inspect on an output say what it is (not "no IMU topic")."""
    out = tmp_path / "x.lislam.mcap"
    with open_writer(out, "mcap") as w:
        pose = conversions.pose_stamped_msg(SC.start_ns, "map", np.eye(3), np.zeros(3))
        w.write(POSE_TOPIC, schemas.POSE_STAMPED, pose, SC.start_ns)
    for args, code in ((["run", str(out)], 3), (["inspect", str(out)], 0)):
        res = runner.invoke(app, args)
        assert res.exit_code == code, res.output
        assert "this is an output of lislam run" in res.output, res.output
    assert "no IMU topic" not in res.output.splitlines()[-1]
