"""The benchmark scripts still run (tiny sizes; their numbers are not checked here)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.writer import Writer

from lislam_cli.config.runconfig import DEFAULT_GAINS, config_from_dict
from lislam_cli.core import jit, so3
from lislam_cli.evaluation.output import read_run
from lislam_cli.observer import reference
from lislam_cli.observer.gains import ROS_GRAVITY
from lislam_cli.run.pipeline import run_log
from lislam_cli.sim.devset import dev_case, simulate_dev
from lislam_cli.sim.scenarios import Figure8Scenario, simulate
from lislam_cli.sim.write import write_simulation
from lislam_cli.smoother.problem import SmootherInput
from tests.benchmark_modules import load
from tests.conftest import real_smoother_availability

ROOT = Path(__file__).resolve().parents[2]


def _load_batched() -> Any:
    """``benchmarks/batched.py`` (the batched core the benchmarks compare against)."""
    return load("batched")


fastcore = _load_batched()


def _rotation(rng: np.random.Generator) -> np.ndarray:
    return so3.exp(rng.normal(size=3) * 2.0)


@pytest.mark.slow
@pytest.mark.parametrize(
    "args",
    [["core.py", "--seconds", "0.02"], ["longrun.py", "--minutes", "1", "--seeds", "0"]],
)
def test_benchmark_runs(args: list[str]) -> None:
    script = ROOT / "benchmarks" / args[0]
    done = subprocess.run(
        [sys.executable, str(script), *args[1:]],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip()


@pytest.mark.parametrize("backend", jit.backends())
def test_propagate_batch_matches_reference(backend: str) -> None:
    rng = np.random.default_rng(7)
    k = 500
    gyro = rng.normal(size=(k, 3)) * 2.0
    gyro[:50] *= 1e-7  # the small-angle branches
    accel = rng.normal(size=(k, 3)) * 5.0
    stamps = 10**9 + np.cumsum(rng.integers(0, 20_000_000, size=k))
    start = reference.initial_state(10**9, _rotation(rng), rng.normal(size=3), rng.normal(size=3))
    start = replace(start, b_g=rng.normal(size=3) * 0.01, b_a=rng.normal(size=3) * 0.1)
    Rs, vs, xs = fastcore.propagate_batch(
        start.R, start.v, start.x, stamps, start.stamp_ns, gyro, accel,
        ROS_GRAVITY.vector, start.b_g, start.b_a, backend=backend,
    )  # fmt: skip
    state = start
    for j in range(k):
        state = reference.propagate(state, gyro[j], accel[j], int(stamps[j]), ROS_GRAVITY)
        np.testing.assert_allclose(Rs[j], state.R, rtol=0, atol=1e-12)
        np.testing.assert_allclose(vs[j], state.v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(xs[j], state.x, rtol=0, atol=1e-12)


def test_so3_batch_matches_so3() -> None:
    rng = np.random.default_rng(11)
    phi = np.concatenate([rng.normal(size=(50, 3)) * 3, rng.normal(size=(50, 3)) * 1e-6])
    E, G1, G2 = fastcore.so3_batch(phi)
    for j, p in enumerate(phi):
        np.testing.assert_allclose(E[j], so3.exp(p), rtol=0, atol=1e-15)
        np.testing.assert_allclose(G1[j], so3.gamma1(p), rtol=0, atol=1e-15)
        np.testing.assert_allclose(G2[j], so3.gamma2(p), rtol=0, atol=1e-15)


@pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("form", list(reference.ObserverForm))
@pytest.mark.parametrize("n", [1, 5, 20, 100])
def test_correct_rows_matches_reference(form: reference.ObserverForm, n: int) -> None:
    rng = np.random.default_rng(n)
    settings = reference.ObserverSettings(DEFAULT_GAINS, ROS_GRAVITY, form=form)
    state = reference.initial_state(0, _rotation(rng), rng.normal(size=3), rng.normal(size=3))
    state = replace(state, ids=np.arange(n + 3, dtype=np.int64), p=rng.normal(size=(n + 3, 3)) * 3)
    state = replace(state, rejected=np.zeros(n + 3, dtype=np.int64))
    for _ in range(30):  # each step from the reference's state: one step to 1e-12
        R, v, x, p = state.R.copy(), state.v.copy(), state.x.copy(), state.p.copy()
        ids = rng.choice(n + 3, size=n, replace=False).astype(np.int64)
        y = rng.normal(size=(n, 3)) * 3
        h = float(rng.uniform(0.001, 0.1))
        state, _ = reference.correct(state, ids, y, h, settings)
        g = reference.effective_gains(settings, n)
        v_z, x_z = reference.v_z_columns(g, n, ROS_GRAVITY)
        gains = (g.k_R, g.k_v, g.k_x, g.k_p)
        fastcore.correct_rows(R, v, x, p, ids.astype(np.intp), y, h, gains, ROS_GRAVITY.d, v_z, x_z)
        for fast, ref in ((R, state.R), (v, state.v), (x, state.x), (p, state.p)):
            np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_docs_images_draws_the_layout_scene(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    script = ROOT / "benchmarks" / "docs_images.py"
    done = subprocess.run(
        [sys.executable, str(script), "--chromium", "", "--workdir", str(tmp_path / "w"),
         "--docs", str(tmp_path)],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "foxglove-scene.png").read_bytes().startswith(b"\x89PNG")
    assert "report screenshot not updated" in done.stdout


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_devset_runs_and_caches_its_logs(tmp_path: Path) -> None:
    """``benchmarks/devset.py`` on one short case: a row per start, the log built once."""
    script = str(ROOT / "benchmarks" / "devset.py")
    args = [sys.executable, script, "--out", str(tmp_path), "--cases", "rotation-5deg",
            "--duration", "12", "--realdata", str(tmp_path / "no")]  # fmt: skip
    first = subprocess.run(args, capture_output=True, text=True, timeout=600, check=False)
    assert first.returncode == 0, first.stderr[-2000:]
    table, _, targets = first.stdout.partition("\nTargets (issue 15 item 5) against inekf:")
    rows = [line for line in table.splitlines() if line.startswith("| rotation-5deg")]
    assert [row.split(" | ")[1] for row in sorted(rows)] == ["identity", "truth"]
    rows = [line for line in targets.splitlines() if line.startswith("| rotation-5deg")]
    assert sorted(row.split(" | ")[1:3] for row in rows) == [
        ["identity", "observer"],
        ["truth", "observer"],
    ]  # the observer's targets against the baseline, a row per start
    (log,) = (tmp_path / "logs").glob("*.mcap")
    built = log.stat().st_mtime_ns
    again = subprocess.run(args, capture_output=True, text=True, timeout=600, check=False)
    assert again.returncode == 0, again.stderr[-2000:]
    assert log.stat().st_mtime_ns == built
    assert (tmp_path / "devset.json").is_file()


def _load_devset() -> Any:
    return load("devset")


def _load_devtargets() -> Any:
    _load_devset()  # imports devtargets from benchmarks/, which it puts on sys.path
    return sys.modules["devtargets"]


def test_devset_targets_against_the_baseline() -> None:
    """Issue 16 item 5's targets of a smoothed column against the baseline's, and the table."""
    devset = _load_devtargets()
    base = {"ate_4dof": 0.03, "tilt_deg": 1.0, "map_error": 0.05}
    good = {"ate_4dof": 0.009, "tilt_deg": 1.1, "map_error": 0.02}
    assert devset.targets(good, base) == {
        "ate_below_baseline": True,
        "ate_third": True,
        "ate_2cm": True,
        "map_2.5cm": True,
        "tilt_1.2x": True,
    }
    bad = {"ate_4dof": 0.025, "tilt_deg": 1.3, "map_error": 0.03}
    assert devset.targets(bad, base) == {
        "ate_below_baseline": True,
        "ate_third": False,
        "ate_2cm": False,
        "map_2.5cm": False,
        "tilt_1.2x": False,
    }
    failed = {"error": "no longer finite", "finite": False}
    assert devset.targets(failed, base)["ate_below_baseline"] is False
    assert devset.targets(good, failed)["ate_below_baseline"] is True  # a NaN baseline
    assert devset.targets(good, {"error": "no run", "finite": None})["ate_below_baseline"] is None
    rows = [
        {**r, "case": c, "start": "identity", "estimator": e, "finite": True}
        for c, e, r in (
            ("a", "inekf", base),
            ("a", "default+smoothed", good),
            ("b", "inekf", base),
            ("b", "default+smoothed", bad),
        )
    ]
    text = devset.targets_table(rows, "inekf")
    lines = [line for line in text.splitlines() if line.startswith("| a") or line.startswith("| b")]
    assert [line.split(" | ")[0] for line in lines] == ["| b", "| a"]  # worst ATE first
    assert lines[0].endswith("| **no** |")
    assert lines[1].endswith("| yes |")
    assert "All required targets met on 1/2 runs." in text


def test_devset_observer_targets_against_the_baseline() -> None:
    """Issue 15 item 5's targets of any column against the baseline's, case by case."""
    dt = _load_devtargets()
    base = {"finite": True, "ate_4dof": 0.02, "tilt_deg": 0.5, "body_velocity": 0.05}
    good = {"finite": True, "ate_4dof": 0.029, "tilt_deg": 0.5, "body_velocity": 0.04}
    ok = dt.observer_targets({**good, "rest_drift": 0.009}, base, "broad-05")
    assert ok == {"finite": True, "ate_1.5x": True, "tilt": True, "velocity": True,
                  "rest": True, "moved": None, "case": None}  # fmt: skip
    assert dt.observer_targets({**good, "rest_drift": 0.011}, base, "long-rest")["rest"] is False
    assert dt.observer_targets({**good, "ate_4dof": 0.031}, base, "x")["ate_1.5x"] is False
    assert dt.observer_targets({**good, "tilt_deg": 0.51}, base, "x")["tilt"] is False
    assert dt.observer_targets({**good, "map_movement": 0.021}, base, "x")["moved"] is False
    assert dt.observer_targets({**good, "map_movement": 0.019}, base, "x")["moved"] is True
    # the fast flight and the rotation error have absolute bounds of their own
    assert dt.observer_targets({**good, "tilt_deg": 1.2}, base, "fast-flight")["case"] is False
    assert dt.observer_targets(good, base, "fast-flight-b")["case"] is True
    rotated = dt.observer_targets({**good, "ate_4dof": 0.2}, {**base, "ate_4dof": 1.0},
                                  "euroc-v102-rotation-5deg")  # fmt: skip
    assert rotated["ate_1.5x"] is True
    assert rotated["case"] is False
    # a baseline that diverged is beaten by any finite run
    diverged = {"error": "no longer finite", "finite": False}
    assert all(v is not False for v in dt.observer_targets(good, diverged, "car").values())
    failed = dt.observer_targets(diverged, base, "car")
    assert failed["finite"] is False
    assert failed["ate_1.5x"] is False
    assert failed["rest"] is False  # a failed run meets nothing
    rows = [
        {**r, "case": c, "start": "identity", "estimator": e}
        for c, e, r in (
            ("a", "inekf", base),
            ("a", "default", good),
            ("b", "inekf", base),
            ("b", "default", {**good, "ate_4dof": 0.06}),
        )
    ]
    text = dt.observer_targets_table(rows, "inekf")
    lines = [line for line in text.splitlines() if line.startswith(("| a", "| b"))]
    assert [line.split(" | ")[0] for line in lines] == ["| b", "| a"]  # worst ratio first
    assert lines[0].endswith("| **no** |")
    assert lines[1].endswith("| yes |")
    assert "Every target met: default 1/2 runs." in text


def test_devset_draws_start_attitudes() -> None:
    """``--starts random``: K attitudes from the seed, the first nearly upside down."""
    devset = _load_devset()
    truth = so3.from_rpy(0.3, -0.2, 1.0)
    drawn = devset.attitude_starts(truth, 4, 7)
    assert [a.name for a in drawn] == ["random0", "random1", "random2", "random3"]
    assert abs(drawn[0].tilt_deg - devset.FLIPPED_DEG) < 1e-6
    assert abs(drawn[0].angle_deg - devset.FLIPPED_DEG) < 1e-6
    for a in drawn:
        assert np.allclose(a.R.T @ a.R, np.eye(3), atol=1e-12)
        up = np.array([0.0, 0.0, 1.0])
        cos = float((truth.T @ up) @ (a.R.T @ up))
        assert abs(math.degrees(math.acos(max(-1.0, min(1.0, cos)))) - a.tilt_deg) < 1e-6
        assert 0.0 <= a.tilt_deg <= a.angle_deg + 1e-9  # a tilt is part of the rotation
    again = devset.attitude_starts(truth, 4, 7)
    assert all(np.array_equal(a.R, b.R) for a, b in zip(drawn, again, strict=True))
    other = devset.attitude_starts(truth, 4, 8)
    assert not np.array_equal(drawn[1].R, other[1].R)
    with pytest.raises(ValueError, match="random-starts"):
        devset.attitude_starts(truth, 0, 7)
    facts = {"attitude": {"quaternion_xyzw": list(so3.to_quaternion_xyzw(truth))}, "velocity":
             [1.0, 0.0, 0.0], "position": [0.0, 0.0, 1.0]}  # fmt: skip
    todo = devset.starts(["identity", "truth", "random"], facts, 2, 7)
    assert [name for name, _, _ in todo] == ["identity", "truth", "random0", "random1"]
    assert todo[0][1] == {}
    assert todo[1][1] == facts
    _, initial, info = todo[2]
    q = np.array(initial["attitude"]["quaternion_xyzw"])
    assert np.allclose(so3.from_quaternion_xyzw(q), drawn[0].R, atol=1e-12)
    assert set(initial) == {"attitude"}  # zero velocity and position, as the identity start
    assert info["start_tilt_deg"] == pytest.approx(devset.FLIPPED_DEG)
    with pytest.raises(ValueError, match="unknown start"):
        devset.starts(["upside"], facts, 2, 7)
    rows = [
        {"case": "a", "start": "random0", "estimator": "default", "finite": True,
         "tilt_deg": 2.0, "body_velocity": 0.1, "ate_4dof": 0.3, "map_error": 0.5, **info},
        {"case": "a", "start": "random0", "estimator": "default+smoothed", "finite": True,
         "tilt_deg": 0.2, "body_velocity": 0.01, "ate_4dof": 0.004, "map_error": 0.006,
         "map_shape": 0.005, **info},
        {"case": "a", "start": "identity", "estimator": "default", "finite": True,
         "tilt_deg": 2.0, "body_velocity": 0.1, "ate_4dof": 0.3, "map_error": 0.5},
    ]  # fmt: skip
    text = devset.starts_table(rows, ["default", "default+smoothed"])
    (line,) = [line for line in text.splitlines() if line.startswith("| a")]
    assert line.startswith("| a | random0 | 179.0 | 179.0 |")
    assert "0.20° / 0.010 / 0.004 | 0.6 / 0.5 |" in line  # the map after the path's fit / its own
    assert "0.300 | 50.0 / - |" in line  # no map shape: "-"
    assert devset.starts_table(rows[2:], ["default"]) == ""
    failed = {**rows[0], "start": "random1", "smoother_converged": False,
              "smoother_reason": "no convergence in 100 iterations (max_iterations)"}  # fmt: skip
    text = devset.starts_table([failed], ["default", "default+smoothed"])
    (line,) = [line for line in text.splitlines() if line.startswith("| a")]
    assert line.endswith("| **not converged** (no convergence in 100 iterations "
                         "(max_iterations)) | - |")  # fmt: skip


def _load_benchmark(name: str) -> Any:
    return load(name)


def test_truth_frame_fits_recover_a_tilted_frame() -> None:
    """``benchmarks/truth_frame.py``: a truth frame tilted 0.5 deg from gravity, an
    accelerometer bias, a body misalignment and a lever arm, all recovered from a turning
    body (exact, noise-free synthetic IMU)."""
    tf = _load_benchmark("truth_frame")
    t = np.arange(0.0, 30.0, 1.0 / 200.0)
    rv = np.stack([0.7 * np.sin(0.9 * t), 0.6 * np.sin(0.55 * t + 1.0), 1.2 * np.sin(0.3 * t)], 1)
    R = np.array([so3.exp(v) for v in rv])
    x = np.stack([0.8 * np.sin(0.7 * t), 0.5 * np.cos(0.45 * t), 0.2 * np.sin(1.1 * t)], axis=1)
    rec0 = tf.recording(t, np.zeros((len(t), 3)), np.zeros((len(t), 3)), t, x, R, 0.0)
    phi, bias = np.radians([0.3, -0.4, 0.0]), np.array([0.05, -0.03, 0.08])
    q, lever = np.radians([0.2, -0.1, 0.3]), np.array([0.002, -0.001, 0.008])
    g_m = -9.81 * (so3.exp(phi) @ np.array([0.0, 0.0, 1.0]))  # up tilted by phi
    Qt = so3.exp(q).T
    wdot = np.gradient(rec0.w, rec0.t, axis=0)
    arm = np.cross(wdot, lever) + np.cross(rec0.w, np.cross(rec0.w, lever))
    f = np.einsum("ij,nkj,nk->ni", Qt, rec0.R, rec0.a - g_m) + np.einsum("ij,nj->ni", Qt, arm)
    gyro = np.einsum("ij,nj->ni", Qt, rec0.w) + np.array([0.01, -0.02, 0.005])
    rec = replace(rec0, accel=f + bias, gyro=gyro)
    a, g = tf.fit_accel(rec), tf.fit_gyro(rec)
    assert tf.up_spread_deg(rec) > 20.0
    assert a.tilt_deg == pytest.approx(0.5, abs=0.01)
    assert np.allclose(a.phi_deg, np.degrees(phi[:2]), atol=0.01)
    assert np.allclose(a.bias, bias, atol=2e-3)
    assert np.allclose(a.lever, lever, atol=5e-4)
    assert np.allclose(a.misalignment_deg, np.degrees(q), atol=0.02)  # first order in q
    assert a.gravity == pytest.approx(9.81, abs=2e-3)
    assert np.allclose(g.misalignment_deg, np.degrees(q), atol=0.01)
    assert np.allclose(g.bias, [0.01, -0.02, 0.005], atol=1e-4)


def test_devset_reads_the_smoothers_status(tmp_path: Path) -> None:
    """``smoother_status``: converged or not, and why, from the output's metadata."""
    devset = _load_devset()

    def output(name: str, meta: dict[str, str]) -> Path:
        path = tmp_path / name
        with path.open("wb") as f:
            writer = Writer(f)
            writer.start()
            writer.add_metadata("lislam", meta)
            writer.finish()  # type: ignore[no-untyped-call]
        return path

    reason = "no convergence in 100 iterations (max_iterations)"
    failed = output("a.mcap", {"smoother_converged": "false", "smoother_reason": reason})
    assert devset.smoother_status(failed) == {
        "smoother_converged": False,
        "smoother_reason": reason,
    }
    good = output("b.mcap", {"smoother_converged": "true", "smoother_reason": ""})
    assert devset.smoother_status(good)["smoother_converged"] is True
    assert devset.smoother_status(output("c.mcap", {"version": "1"})) == {}


def test_devset_case_seed_draws_other_logs(tmp_path: Path) -> None:
    """``--case-seed N``: the same kinds of log with another seed, named ``-sN``, each with
    its own definition (so its own cache key); seed 0 is the development set itself."""
    devset = _load_devset()
    base = devset.cases(None, True, None)
    other = devset.cases(None, True, None, 7)
    assert [c.name for c in other] == [f"{c.name}-s7" for c in base]
    assert all(a.spec != b.spec for a, b in zip(base, other, strict=True))
    assert [c.spec for c in devset.cases(None, True, None, 0)] == [c.spec for c in base]
    folder = tmp_path / "euroc_v1_02_medium"
    folder.mkdir()
    real = [c for c in devset.cases(tmp_path, True, None, 7) if c.inputs]
    assert {c.name for c in real if c.holdout} == {
        "euroc-v102-s7-layout18",
        "euroc-v102-rotation-5deg-s7-layout18",
    }  # the held-out sparse layouts are seeded anew too


def test_smoother_truth_puts_the_truth_in_the_smoothers_start() -> None:
    """``benchmarks/smoother_truth.py``: the smoother's input with the observer's estimate
    replaced by the truth at every IMU stamp, the true map (landmarks the truth has) and
    the simulator's initial biases; the log itself untouched."""
    st = _load_benchmark("smoother_truth")
    sim = simulate_dev(dev_case("car", 0, 5.0))
    stamps = sim.imu_stamps[:50]
    n = len(stamps)
    ids = np.array([int(sim.true_map.ids[0]), 10_000], dtype=np.int64)
    data = SmootherInput(
        imu_stamps=stamps, gyro=np.zeros((n, 3)), accel=np.zeros((n, 3)),
        est_R=np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), est_v=np.zeros((n, 3)),
        est_x=np.zeros((n, 3)), frame_stamps=stamps[:1], det_frame=np.zeros(0, dtype=np.intp),
        det_ids=np.zeros(0, dtype=np.int64), det_y=np.zeros((0, 3)), map_ids=ids,
        map_p=np.ones((2, 3)), gyro_bias=np.zeros(3), accel_bias=np.zeros(3),
        gravity=np.array([0.0, 0.0, -9.81]),
    )  # fmt: skip
    out = st.from_truth(data, sim)
    truth = sim.truth(stamps)
    assert np.array_equal(out.est_R, truth.R)
    assert np.array_equal(out.est_v, truth.v)
    assert np.array_equal(out.est_x, truth.x)
    assert np.array_equal(out.map_p[0], sim.true_map.positions[0])
    assert np.array_equal(out.map_p[1], np.ones(3))  # not in the true map: kept
    assert np.array_equal(out.gyro_bias, sim.scenario.imu.gyro_bias)
    assert np.array_equal(out.accel_bias, sim.scenario.imu.accel_bias)
    assert np.array_equal(out.gyro, data.gyro)
    assert np.array_equal(data.est_x, np.zeros((n, 3)))


@pytest.mark.slow
def test_smoother_truth_reaches_the_same_minimum(tmp_path: Path) -> None:
    """The script end to end on a shortened car log: the smoother started from the
    observer and from the truth end at the same cost (the model's least-squares estimate)."""
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "smoother_truth.py"), "--out",
         str(tmp_path), "--cases", "car", "--duration", "20", "--realdata", str(tmp_path)],
        capture_output=True, text=True, timeout=900, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    rows = json.loads((tmp_path / "smoother_truth.json").read_text())
    costs = {r["start"]: r["cost"] for r in rows}
    assert set(costs) == {"observer", "truth"}
    assert costs["truth"] == pytest.approx(costs["observer"], rel=1e-3)


def test_clock_shift_scores_at_minus_the_detections_offset() -> None:
    """``benchmarks/clock_shift.py``'s shifts: the log's stamps, the given ones [ms], and
    minus the detections' whole time offset when the run has one."""
    cs = _load_benchmark("clock_shift")
    assert cs.shifts(None, []) == [("log stamps", 0.0)]
    assert cs.shifts(0.0044, [-1.5]) == [
        ("log stamps", 0.0),
        ("-1.5 ms", -0.0015),
        ("-offset (-4.400 ms)", -0.0044),
    ]


@pytest.mark.slow
def test_clock_shift_adds_the_configured_and_the_estimated_offsets(tmp_path: Path) -> None:
    """End to end on a 20-s figure eight whose detections are configured 20 ms off: the
    smoother takes the 20 ms back, so the whole offset, and the shift, is about zero, and
    the smoothed scores there are those at the log's stamps to a few percent."""
    pytest.importorskip("gtsam")
    log, out = tmp_path / "f8.mcap", tmp_path / "f8.lislam.mcap"
    write_simulation(simulate(Figure8Scenario(duration=20.0)), log)
    config = config_from_dict({"detections": {"time_offset": 0.020}, "smoother": True})
    with real_smoother_availability():
        run_log(log, out, config)
    cs = _load_benchmark("clock_shift")
    offset = cs.detection_offset(read_run(out))
    assert offset is not None
    assert abs(offset) < 0.002
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "clock_shift.py"), str(out), "--shift",
         "20", "--json", str(tmp_path / "rows.json")],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    rows = {(r["estimate"], r["label"].split(" (")[0]): r for r in json.loads(
        (tmp_path / "rows.json").read_text())}  # fmt: skip
    plain, back = rows["smoothed", "log stamps"], rows["smoothed", "-offset"]
    assert back["shift"] == pytest.approx(-offset)
    assert back["tilt_deg"] == pytest.approx(plain["tilt_deg"], rel=0.05, abs=0.01)
    assert rows["smoothed", "+20 ms"]["tilt_deg"] > plain["tilt_deg"]
