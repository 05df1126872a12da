"""The EuRoC semi-real generator: spans, geometry of the synthetic frames, errors, real data."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lislam_cli.cli import app
from lislam_cli.core import so3
from lislam_cli.core.events import GroundTruthPose, GroundTruthVelocity, ImuSample, LandmarkFrame
from lislam_cli.errors import ConfigError, LogError
from lislam_cli.logs.read import open_log
from lislam_cli.sim.euroc import EurocScenario, load_camera, load_euroc
from lislam_cli.sim.scenarios import FORWARD_CAMERA, Figure8Scenario, figure8_truth
from tests.realdata import need

T0 = 1_403_715_523_912_140_000  # EuRoC-like epoch stamps [ns]

CAMERA_YAML = """%YAML:1.0
sensor_type: camera
T_BS:
  cols: 4
  rows: 4
  data: [0.0, 0.0, 1.0, -0.02,
         -1.0, 0.0, 0.0, -0.06,
         0.0, -1.0, 0.0, 0.01,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 20
resolution: [752, 480]
intrinsics: [458.654, 457.296, 367.215, 248.375]
"""


def write_sequence(directory: Path, imu_seconds: float = 6.0, gt_delay: float = 1.0) -> Path:
    """A figure-eight flight in EuRoC ASL format: IMU from T0, ground truth from T0 + delay."""
    sc = Figure8Scenario()
    imu = ["#timestamp [ns],w_RS_S_x,w_RS_S_y,w_RS_S_z,a_RS_S_x,a_RS_S_y,a_RS_S_z"]
    gt = ["#timestamp, p_RS_R_x, ..., b_a_RS_S_z"]
    for k in range(round(imu_seconds * 200) + 1):
        t = k / 200.0
        s = figure8_truth(sc, t)
        stamp = T0 + k * 5_000_000
        imu.append(",".join([str(stamp), *(repr(float(c)) for c in (*s.gyro, *s.accel))]))
        if t >= gt_delay:
            q = so3.to_quaternion_xyzw(s.R)
            wxyz = (q[3], q[0], q[1], q[2])
            row = (*s.x, *wxyz, *s.v, 0.001, 0.002, 0.003, 0.01, 0.02, 0.03)
            gt.append(",".join([str(stamp + 3168), *(repr(float(c)) for c in row)]))
    (directory / "imu0.csv").write_text("\n".join(imu) + "\n")
    (directory / "groundtruth.csv").write_text("\n".join(gt) + "\n")
    (directory / "cam0_sensor.yaml").write_text(CAMERA_YAML)
    return directory


def scenario(directory: Path, **kw: object) -> EurocScenario:
    return EurocScenario(
        directory / "imu0.csv",
        directory / "groundtruth.csv",
        directory / "cam0_sensor.yaml",
        **kw,  # type: ignore[arg-type]
    )


def test_span_is_where_imu_and_ground_truth_overlap(tmp_path: Path) -> None:
    sim = load_euroc(scenario(write_sequence(tmp_path)))
    assert sim.gt_stamps[0] == T0 + 200 * 5_000_000 + 3168
    assert sim.imu_stamps[0] == T0 + 201 * 5_000_000  # first IMU sample at or after the GT
    assert sim.imu_stamps[-1] == T0 + 1200 * 5_000_000
    assert sim.gt_stamps[-1] <= sim.imu_stamps[-1]
    events = list(sim.events())
    stamps = [e.stamp_ns for e in events]
    assert stamps == sorted(stamps)
    frames = [e for e in events if isinstance(e, LandmarkFrame)]
    assert len(frames) == 100  # 20 Hz over the 4.995 s of ground truth
    assert np.all(np.diff([f.stamp_ns for f in frames]) == 50_000_000)
    assert sum(isinstance(e, ImuSample) for e in events) == 1000
    assert sum(isinstance(e, GroundTruthPose) for e in events) == 1000
    assert sum(isinstance(e, GroundTruthVelocity) for e in events) == 1000
    assert {f.frame_id for f in frames} == {"cam0"}
    # the real IMU values pass through unchanged
    first = next(e for e in events if isinstance(e, ImuSample))
    assert first.gyro.tolist() == figure8_truth(Figure8Scenario(), 201 / 200).gyro.tolist()


def test_ground_truth_biases_are_read(tmp_path: Path) -> None:
    """Columns 11-16 of groundtruth.csv are the dataset's bias estimates b_w, b_a."""
    sim = load_euroc(scenario(write_sequence(tmp_path)))
    n = len(sim.gt_stamps)
    assert sim.gt_gyro_bias.shape == sim.gt_accel_bias.shape == (n, 3)
    assert np.array_equal(sim.gt_gyro_bias, np.tile([0.001, 0.002, 0.003], (n, 1)))
    assert np.array_equal(sim.gt_accel_bias, np.tile([0.01, 0.02, 0.03], (n, 1)))


def test_ground_truth_without_biases(tmp_path: Path) -> None:
    """An 11-column ground truth (pose and velocity only) reads with zero biases."""
    d = write_sequence(tmp_path)
    lines = (d / "groundtruth.csv").read_text().splitlines()
    short = [lines[0]] + [",".join(row.split(",")[:11]) for row in lines[1:]]
    (d / "groundtruth.csv").write_text("\n".join(short) + "\n")
    sim = load_euroc(scenario(d))
    assert not np.any(sim.gt_gyro_bias)
    assert not np.any(sim.gt_accel_bias)
    assert sim.gt_gyro_bias.shape == (len(sim.gt_stamps), 3)


def test_ground_truth_rows_must_keep_their_width(tmp_path: Path) -> None:
    """A row shorter than the first (bias columns missing) is an error naming the line."""
    d = write_sequence(tmp_path)
    lines = (d / "groundtruth.csv").read_text().splitlines()
    lines[5] = ",".join(lines[5].split(",")[:11])
    (d / "groundtruth.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match="line 6: 11 columns"):
        load_euroc(scenario(d))


def test_frames_are_camera_frame_positions_of_visible_landmarks(tmp_path: Path) -> None:
    sim = load_euroc(scenario(write_sequence(tmp_path), landmark_noise=0.0, n_landmarks=60))
    R_BS = sim.camera.transform.rotation
    assert np.allclose(R_BS, FORWARD_CAMERA)  # the camera looks along the body x axis
    counts = []
    for frame in (e for e in sim.events() if isinstance(e, LandmarkFrame)):
        R, x = sim.pose_at(frame.stamp_ns)
        truth = sim.true_map.positions[frame.ids - 1]
        y_imu = (truth - x) @ R
        expected = (y_imu - sim.camera.transform.translation) @ R_BS
        assert np.allclose(frame.positions, expected, atol=1e-12)
        depth = frame.positions[:, 2]
        assert np.all(depth > 0.1)
        assert np.all(np.linalg.norm(frame.positions, axis=1) < 6.0)
        u = 458.654 * frame.positions[:, 0] / depth + 367.215
        assert np.all((u >= 0) & (u < 752))
        counts.append(len(frame.ids))
    assert 0 < np.median(counts) < 60
    # the IMU-frame view is what the estimator takes
    imu_frames = [e for e in sim.imu_frame_events() if isinstance(e, LandmarkFrame)]
    R, x = sim.pose_at(imu_frames[5].stamp_ns)
    truth = sim.true_map.positions[imu_frames[5].ids - 1]
    assert np.allclose(imu_frames[5].positions, (truth - x) @ R, atol=1e-12)
    assert imu_frames[5].frame_id == "imu0"


def test_pose_interpolation_matches_the_trajectory(tmp_path: Path) -> None:
    sim = load_euroc(scenario(write_sequence(tmp_path)))
    stamp = int(sim.gt_stamps[10]) + 2_500_000  # half-way between two samples
    R, x = sim.pose_at(stamp)
    s = figure8_truth(Figure8Scenario(), (stamp - 3168 - T0) * 1e-9)
    assert np.allclose(x, s.x, atol=1e-4)
    assert np.linalg.norm(so3.log(R.T @ s.R)) < 1e-5


def test_landmarks_on_the_walls_and_floor_and_seeded(tmp_path: Path) -> None:
    d = write_sequence(tmp_path)
    a, b = load_euroc(scenario(d, seed=1)), load_euroc(scenario(d, seed=1))
    c = load_euroc(scenario(d, seed=2))
    assert np.array_equal(a.true_map.positions, b.true_map.positions)
    assert not np.array_equal(a.true_map.positions, c.true_map.positions)
    lo, hi = np.array(a.room[0]), np.array(a.room[1])
    p = a.true_map.positions
    on_surface = (
        np.isclose(p[:, 0], lo[0]) | np.isclose(p[:, 0], hi[0])
        | np.isclose(p[:, 1], lo[1]) | np.isclose(p[:, 1], hi[1])
        | np.isclose(p[:, 2], lo[2])
    )  # fmt: skip
    assert on_surface.all()
    assert np.all(a.gt_positions.min(axis=0) > lo)
    assert np.all(a.gt_positions.max(axis=0) < hi)
    fa = [e.positions for e in a.events() if isinstance(e, LandmarkFrame)]
    fb = [e.positions for e in b.events() if isinstance(e, LandmarkFrame)]
    assert all(np.array_equal(x, y) for x, y in zip(fa, fb, strict=True))


def test_cone_without_camera_file(tmp_path: Path) -> None:
    d = write_sequence(tmp_path)
    sim = load_euroc(EurocScenario(d / "imu0.csv", d / "groundtruth.csv", n_landmarks=80))
    assert np.array_equal(sim.camera.transform.rotation, np.eye(3))
    cos45 = math.cos(math.radians(45.0))
    for f in (e for e in sim.events() if isinstance(e, LandmarkFrame)):
        dist = np.linalg.norm(f.positions, axis=1)
        assert np.all(f.positions[:, 2] > cos45 * dist - 0.05)  # noise 1 cm


def test_camera_file(tmp_path: Path) -> None:
    path = write_sequence(tmp_path) / "cam0_sensor.yaml"
    cam = load_camera(path)
    assert cam.intrinsics == (458.654, 457.296, 367.215, 248.375)
    assert cam.resolution == (752, 480)
    assert cam.T_BS.translation.tolist() == [-0.02, -0.06, 0.01]


@pytest.mark.parametrize(
    ("file", "text", "needle"),
    [
        ("imu0.csv", "#h\n1,2,3\n", "line 2: 3 columns"),
        ("imu0.csv", "#h\n1,0,0,0,0,0,x\n", "line 2: not a number"),
        ("imu0.csv", "1,0,0,0,0,0,nan\n2,0,0,0,0,0,0\n", "line 1: value is not finite"),
        ("imu0.csv", "2,0,0,0,0,0,0\n1,0,0,0,0,0,0\n", "line 2: timestamp 1 does not increase"),
        ("groundtruth.csv", "#only a header\n", "fewer than 2 samples"),
        ("cam0_sensor.yaml", "T_BS: {data: [1, 2]}\n", "T_BS must be a list of 16 numbers"),
        ("cam0_sensor.yaml", "T_BS: [" + ", ".join(["2"] * 16) + "]\n", "not a rigid"),
        ("cam0_sensor.yaml", "[1, 2\n", "not valid YAML"),
    ],
)
def test_bad_input_files(tmp_path: Path, file: str, text: str, needle: str) -> None:
    d = write_sequence(tmp_path)
    (d / file).write_text(text)
    with pytest.raises(LogError, match=needle) as info:
        load_euroc(scenario(d))
    assert str(info.value).startswith(str(d / file))
    assert "\n" not in str(info.value)


def test_missing_file_and_no_overlap(tmp_path: Path) -> None:
    d = write_sequence(tmp_path, imu_seconds=1.5)
    with pytest.raises(LogError, match="overlap for less than 1 s"):
        load_euroc(scenario(d))
    with pytest.raises(LogError, match=r"nope\.csv: cannot read"):
        load_euroc(EurocScenario(d / "nope.csv", d / "groundtruth.csv"))


def test_bad_settings() -> None:
    with pytest.raises(ConfigError, match="fov"):
        EurocScenario(Path("a"), Path("b"), fov=180.0)
    with pytest.raises(ConfigError, match="n_landmarks"):
        EurocScenario(Path("a"), Path("b"), n_landmarks=0)
    with pytest.raises(ConfigError, match="max_range"):
        EurocScenario(Path("a"), Path("b"), max_range=0.0)


def test_real_v1_02_medium() -> None:
    """The real sequence: 39 s of overlap, 780 frames, about 4 landmarks in view."""
    d = need("euroc_v1_02_medium")
    sim = load_euroc(EurocScenario(d / "imu0.csv", d / "groundtruth.csv", d / "cam0_sensor.yaml"))
    assert 38.9 < (sim.end_ns - sim.start_ns) * 1e-9 < 39.1
    frames = [e for e in sim.events() if isinstance(e, LandmarkFrame)]
    sizes = np.array([len(f.ids) for f in frames])
    assert len(frames) == 780
    assert 3 <= np.median(sizes) <= 6
    assert len({int(i) for f in frames for i in f.ids}) >= 25
    # EuRoC's camera looks along the IMU's z axis, as T_BS says
    assert sim.camera.transform.rotation[2, 2] > 0.99
    # the dataset's bias estimates: gyro about 0.08 rad/s, accelerometer about 0.1 m/s^2
    assert 0.05 < float(np.linalg.norm(sim.gt_gyro_bias[0])) < 0.15
    assert 0.05 < float(np.linalg.norm(sim.gt_accel_bias[0])) < 0.3


# -- the command line -------------------------------------------------------------------------


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_simulate_euroc_and_run(tmp_path: Path) -> None:
    d = write_sequence(tmp_path)
    log = tmp_path / "semi.bag"
    args = ["--imu", str(d / "imu0.csv"), "--groundtruth", str(d / "groundtruth.csv")]
    args += ["--camera", str(d / "cam0_sensor.yaml"), "-o", str(log), "--format", "ros1"]
    res = CliRunner().invoke(app, ["simulate", "euroc", *args, "--detections", "apriltag"])
    assert res.exit_code == 0, res.output
    assert res.output == f"wrote {log} (3102 messages)\n"  # 1000 IMU, 2 x 1000 GT, 100, map, tf
    with open_log(log) as reader:
        topics = reader.topics()
        (tf,) = [r.msg for r in reader.messages(["/tf_static"])]
    assert topics["/tag_detections"].msgtype == "apriltag_ros/msg/AprilTagDetectionArray"
    assert (tf.transforms[0].header.frame_id, tf.transforms[0].child_frame_id) == ("imu0", "cam0")
    res = CliRunner().invoke(app, ["run", str(log), "-o", str(tmp_path / "out.mcap")])
    assert res.exit_code == 0, res.output
    assert "RMS errors over 999 samples" in res.output  # the first GT is before the IMU
    again = CliRunner().invoke(app, ["simulate", "euroc", *args])
    assert again.exit_code == 4
    assert "exists" in again.output


def test_simulate_euroc_errors(tmp_path: Path) -> None:
    d = write_sequence(tmp_path)
    base = ["simulate", "euroc", "--imu", str(d / "nope.csv"), "--groundtruth"]
    res = CliRunner().invoke(
        app, [*base, str(d / "groundtruth.csv"), "-o", str(tmp_path / "x.mcap")]
    )
    assert res.exit_code == 3
    assert res.output.count("\n") == 1
    assert "nope.csv: cannot read EuRoC IMU data" in res.output
    res = CliRunner().invoke(
        app,
        ["simulate", "euroc", "--imu", str(d / "imu0.csv"), "--groundtruth",
         str(d / "groundtruth.csv"), "--fov", "200", "-o", str(tmp_path / "x.mcap")],
    )  # fmt: skip
    assert res.exit_code == 2
    assert "euroc fov must be in (0, 180)" in res.output
    assert not (tmp_path / "x.mcap").exists()


def test_real_v1_02_medium_log(tmp_path: Path) -> None:
    """The semi-real log of the real sequence: sizes and rates (the run is issue 4's)."""
    d = need("euroc_v1_02_medium")
    log = tmp_path / "v1_02.mcap"
    args = ["--imu", str(d / "imu0.csv"), "--groundtruth", str(d / "groundtruth.csv")]
    res = CliRunner().invoke(
        app, ["simulate", "euroc", *args, "--camera", str(d / "cam0_sensor.yaml"), "-o", str(log)]
    )
    assert res.exit_code == 0, res.output
    with open_log(log) as reader:
        topics = reader.topics()
        span = (reader.end_ns - reader.start_ns) * 1e-9
    assert {t: i.count for t, i in topics.items()} == {
        "/groundtruth/landmarks": 1,
        "/groundtruth/pose": 7799,
        "/groundtruth/velocity": 7799,
        "/imu": 7799,
        "/landmarks": 780,
        "/tf_static": 1,
    }
    assert 38.9 < span < 39.1
    assert log.stat().st_size < 3 * 2**20


def test_rotation_error_and_blackout(tmp_path: Path) -> None:
    """The true camera is ``T_BS exp(e)`` while /tf_static keeps ``T_BS``; a blackout's
    frames are empty and the others unchanged."""
    d = write_sequence(tmp_path)
    e = np.array([0.0, 0.0, math.radians(5.0)])
    plain = load_euroc(scenario(d, landmark_noise=0.0, n_landmarks=60))
    sim = load_euroc(
        scenario(d, landmark_noise=0.0, n_landmarks=60, rotation_error=tuple(e),
                 blackouts=((1.0, 2.0),))
    )  # fmt: skip
    T = sim.camera.transform
    np.testing.assert_array_equal(T.rotation, plain.camera.transform.rotation)
    np.testing.assert_array_equal(T.translation, plain.camera.transform.translation)
    true_camera = (T.rotation @ so3.exp(e), T.translation)
    frames = [f for f in sim.events() if isinstance(f, LandmarkFrame)]
    empty = 0
    for frame in frames:
        t = (frame.stamp_ns - sim.start_ns) * 1e-9
        if 1.0 <= t <= 2.0:
            assert len(frame.ids) == 0
            empty += 1
            continue
        R, x = sim.pose_at(frame.stamp_ns)
        y_imu = (sim.true_map.positions[frame.ids - 1] - x) @ R
        expected = (y_imu - true_camera[1]) @ true_camera[0]
        np.testing.assert_allclose(frame.positions, expected, atol=1e-12)
    assert empty == 21  # 1.0 to 2.0 s inclusive at 20 Hz
    assert sum(len(f.ids) for f in frames) > 0


def test_simulate_euroc_defects_from_the_command_line(tmp_path: Path) -> None:
    d = write_sequence(tmp_path)
    args = ["simulate", "euroc", "--imu", str(d / "imu0.csv"), "--groundtruth",
            str(d / "groundtruth.csv"), "--camera", str(d / "cam0_sensor.yaml"),
            "--rotation-error", "0", "0", "5", "--blackout", "1:2",
            "-o", str(tmp_path / "x.mcap")]  # fmt: skip
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    with open_log(tmp_path / "x.mcap") as reader:
        counts = [len(r.msg.landmarks) for r in reader.messages(["/landmarks"])]
    assert counts.count(0) >= 20
    bad = CliRunner().invoke(app, [*args[:-4], "--blackout", "2", "-o", str(tmp_path / "y.mcap")])
    assert bad.exit_code == 2
    assert "START:END" in bad.output
