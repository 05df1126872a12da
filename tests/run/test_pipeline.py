"""The streaming parts of ``lislam run``: bounded reordering and bounded truth assembly."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from lislam_cli.config.runconfig import RunConfig, load_config
from lislam_cli.core import jit
from lislam_cli.core.events import GroundTruthVelocity, TruthState
from lislam_cli.errors import LogError
from lislam_cli.evaluation.output import read_run
from lislam_cli.msgs import typestore as schemas
from lislam_cli.msgs.topics import IMU_BIAS_TOPIC
from lislam_cli.run import reorder as collector
from lislam_cli.run.groundtruth import MAX_PENDING_VELOCITIES, BodyPose, TruthAssembler
from lislam_cli.run.pipeline import run_log
from lislam_cli.run.reorder import Collector

ROOT = Path(__file__).resolve().parents[2]


def test_collector_releases_everything_older_than_the_window() -> None:
    c = Collector(window_ns=10, path="x.bag", imu_topic="/imu", block_events=16)
    released: list[int] = []
    for k in range(2000):
        stamp = 3 * k + (2 if k % 2 else 0)  # slightly out of order, within the window
        c.imu("/imu", stamp, (0.0,) * 6)
        if c.full:
            released += c.release().imu_stamps.tolist()
        assert len(released) >= k - 16 - 5  # at most a block and a window are held back
    released += c.release(final=True).imu_stamps.tolist()
    assert released == sorted(released)
    assert len(released) == 2000


def test_collector_rejects_inputs_older_than_the_window_but_skips_late_truth() -> None:
    c = Collector(window_ns=10, path="x.bag", imu_topic="/imu")
    c.imu("/imu", 100, (0.0,) * 6)
    c.imu("/imu", 200, (0.0,) * 6)
    c.imu("/imu", 195, (0.0,) * 6)  # within the window
    c.truth("/gt", TruthState(50, np.eye(3), np.zeros(3), np.zeros(3)))
    assert c.late_truth == 1
    with pytest.raises(LogError, match=r"x\.bag: topic /imu: stamp 0\.000000050 goes back"):
        c.imu("/imu", 50, (0.0,) * 6)
    block = c.release(final=True)
    assert block.imu_stamps.tolist() == [100, 195, 200]
    assert len(block.truths) == 0


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with path.open("rb") as f:
        return [
            (c.topic, m.log_time, m.data)
            for _, c, m in make_reader(f).iter_messages(log_time_order=True)
        ]


@pytest.mark.slow
def test_block_size_does_not_change_the_output(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log = ROOT / "sample_logs" / "figure8.mcap"
    big = run_log(log, tmp_path / "big.mcap", RunConfig())
    monkeypatch.setattr(collector, "BLOCK_EVENTS", 997)
    small = run_log(log, tmp_path / "small.mcap", RunConfig())
    assert _messages(tmp_path / "big.mcap") == _messages(tmp_path / "small.mcap")
    assert big.errors is not None
    assert small.errors is not None
    # the sums of squares are added per block: equal to rounding
    assert big.errors.rms_reduced_attitude == pytest.approx(small.errors.rms_reduced_attitude)
    assert big.errors.rms_landmark == pytest.approx(small.errors.rms_landmark, rel=1e-12)


def test_velocities_without_poses_stay_bounded() -> None:
    a = TruthAssembler(True)
    for k in range(MAX_PENDING_VELOCITIES + 100):
        a.add_velocity(GroundTruthVelocity(k, np.array([1.0, 0.0, 0.0]), "w"))
    pose = BodyPose(MAX_PENDING_VELOCITIES + 99, "w", "", np.eye(3), np.zeros(3))
    assert a.add_pose(pose) == []
    (t,) = a.finish()  # its velocity survived: the oldest were dropped
    assert t.v.tolist() == [1.0, 0.0, 0.0]


def test_the_summary_gives_the_rms_after_the_transient(tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    calls: dict[str, list[tuple[int, int]]] = {"run": [], "prepass": []}
    result = run_log(
        ROOT / "sample_logs" / "figure8.mcap",
        out,
        RunConfig(),
        progress=lambda d, t: calls["run"].append((d, t)),
        prepass_progress=lambda d, t: calls["prepass"].append((d, t)),
    )
    e = result.errors
    assert e is not None
    # both reads report progress; the run's ends at every message of the log
    assert calls["prepass"]
    assert calls["prepass"][-1][0] > 0
    assert calls["run"][-1][0] == calls["run"][-1][1] > 0
    store = schemas.typestore()
    rows = []
    with out.open("rb") as f:
        for _, _, m in make_reader(f).iter_messages(topics=["/lislam/errors"]):
            msg: Any = store.deserialize_cdr(m.data, schemas.OBSERVER_ERRORS)
            rows.append(
                (m.log_time, msg.reduced_attitude_error, list(msg.landmark_errors), msg.lyapunov)
            )
    t0 = rows[0][0]
    late = [r for r in rows if r[0] >= t0 + 10**10]
    assert e.settled_after == 10.0
    assert e.settled_samples == len(late) == 4001
    att = np.sqrt(np.mean([r[1] ** 2 for r in late]))
    lm = np.sqrt(np.mean(np.concatenate([r[2] for r in late]) ** 2))
    assert e.settled_rms_reduced_attitude == pytest.approx(att, rel=1e-12)
    assert e.settled_rms_landmark == pytest.approx(lm, rel=1e-12)
    assert e.settled_rms_reduced_attitude < e.rms_reduced_attitude  # the transient is out
    lyap = [r[3] for r in rows]
    assert e.lyapunov_first == lyap[0]
    assert e.lyapunov_rises == int(np.count_nonzero(np.diff(lyap) > 0.0))


def test_a_simulated_log_run_with_another_gravity_is_flagged(tmp_path: Path) -> None:
    log = ROOT / "sample_logs" / "paper.mcap"  # the paper's convention, z down
    wrong = run_log(log, tmp_path / "a.mcap", RunConfig())
    assert any("simulated with gravity [0.0, 0.0, 9.81]" in w for w in wrong.warnings)
    right = run_log(log, tmp_path / "b.mcap", load_config(ROOT / "sample_logs" / "paper.yaml"))
    assert not any("gravity" in w for w in right.warnings)
    fig8 = run_log(ROOT / "sample_logs" / "figure8.mcap", tmp_path / "c.mcap", RunConfig())
    assert not any("gravity" in w for w in fig8.warnings)


@pytest.mark.slow
@pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")
def _biases(path: Path) -> np.ndarray:
    rows = []
    with AnyReader([path], default_typestore=schemas.typestore()) as reader:
        conns = [c for c in reader.connections if c.topic == IMU_BIAS_TOPIC]
        for c, t, raw in reader.messages(connections=conns):
            m: Any = reader.deserialize(raw, c.msgtype)
            g, a = m.gyro_bias, m.accel_bias
            rows.append([t, g.x, g.y, g.z, a.x, a.y, a.z])
    return np.array(rows)


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_the_numpy_backend_writes_the_same_run(tmp_path: Path) -> None:
    """``backend: numpy`` (the reference observer) and the compiled core: the same
    trajectory and map in the output, to rounding."""
    log = ROOT / "sample_logs" / "figure8.mcap"
    fast = run_log(log, tmp_path / "numba.mcap", RunConfig())
    ref = run_log(log, tmp_path / "numpy.mcap", replace(RunConfig(), backend="numpy"))
    a, b = read_run(tmp_path / "numba.mcap"), read_run(tmp_path / "numpy.mcap")
    np.testing.assert_array_equal(a.estimate.stamps_ns, b.estimate.stamps_ns)
    np.testing.assert_allclose(a.estimate.x, b.estimate.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.estimate.R, b.estimate.R, rtol=0, atol=1e-9)
    assert a.estimated_map is not None
    assert b.estimated_map is not None
    ma, mb = a.estimated_map.final(), b.estimated_map.final()
    np.testing.assert_array_equal(ma.ids, mb.ids)
    np.testing.assert_allclose(ma.positions, mb.positions, rtol=0, atol=1e-9)
    assert fast.errors is not None
    assert ref.errors is not None
    assert fast.errors.rms_landmark == pytest.approx(ref.errors.rms_landmark, rel=1e-9)
    # the bias estimates after every frame (/lislam/imu_bias)
    biases = [_biases(tmp_path / f"{b}.mcap") for b in ("numba", "numpy")]
    assert len(biases[0]) == len(biases[1]) > 0
    np.testing.assert_allclose(biases[0], biases[1], rtol=0, atol=1e-10)
