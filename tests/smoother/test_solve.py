"""The smoother's solve on simulated logs: calibration recovered, wrong ids and
non-convergence handled (through ``lislam run``, the observer's estimate as the start)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gtsam")

from lislam_cli.config.runconfig import config_from_dict
from lislam_cli.config.smoother import SmootherSettings
from lislam_cli.core import so3
from lislam_cli.core.chi2 import chi2_quantile
from lislam_cli.core.events import Event, GroundTruthPose, LandmarkFrame
from lislam_cli.evaluation.alignment import AlignmentMethod
from lislam_cli.evaluation.metrics import evaluate
from lislam_cli.evaluation.output import read_run
from lislam_cli.run.pipeline import run_log
from lislam_cli.sim.devset import dev_case, simulate_dev
from lislam_cli.sim.scenarios import FORWARD_CAMERA, Figure8Scenario, Simulation, simulate
from lislam_cli.sim.write import write_simulation
from lislam_cli.smoother.problem import Recording
from lislam_cli.smoother.solve import _search_offset, smooth

SCENARIO = Figure8Scenario(duration=20.0, camera_offset=(0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("smoother") / "f8.mcap"
    write_simulation(simulate(SCENARIO), path)
    return path


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_calibration_recovered(log: Path, tmp_path: Path) -> None:
    """A 3 deg error in the configured camera rotation and a 20 ms error in the detection
    stamps: the smoother finds both (within 0.2 deg and 2 ms)."""
    axis = np.array([1.0, 2.0, -1.0]) / math.sqrt(6.0)
    error = so3.exp(math.radians(3.0) * axis)
    q = so3.to_quaternion_xyzw(error @ FORWARD_CAMERA).tolist()
    config = config_from_dict(
        {
            "frames": {"transforms": [{"parent": "imu", "child": "camera", "rotation_xyzw": q}]},
            "detections": {"time_offset": 0.020},
            "smoother": {"enabled": True},
        }
    )
    result = run_log(log, tmp_path / "out.mcap", config)
    s = result.smoothed
    assert s is not None
    assert s.converged, s.reason
    c = s.calibration
    assert c.rotation_estimated
    assert c.rotation_statistic > chi2_quantile(0.999, 3)  # significant: kept
    assert c.time_offset_estimated
    residual = np.linalg.norm(so3.log(c.rotation @ error))  # the correction undoes the error
    assert math.degrees(residual) < 0.2
    assert abs(c.time_offset + 0.020) < 0.002
    assert 0.0 < c.time_offset_sigma < 0.002
    assert np.all(np.isfinite(c.rotation_sigma))
    assert np.all(c.rotation_sigma < math.radians(0.5))
    assert s.errors is not None
    assert result.errors is not None
    assert s.errors.settled_rms_reduced_attitude < result.errors.settled_rms_reduced_attitude


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_rotation_held_where_the_data_do_not_show_one(log: Path, tmp_path: Path) -> None:
    """The right extrinsic configured: the correction the solve finds is noise, not
    significant, so the rotation is held there (rotation_significance 0: kept as before)."""
    fixed = {"enabled": True, "estimate_time_offset": False}  # one solve each (test time)
    held = run_log(log, tmp_path / "held.mcap", config_from_dict({"smoother": fixed}))
    assert held.smoothed is not None
    assert held.smoothed.converged, held.smoothed.reason
    c = held.smoothed.calibration
    assert not c.rotation_estimated
    assert 0.0 <= c.rotation_statistic <= chi2_quantile(0.999, 3)
    assert 0.0 < c.tested_angle < math.radians(0.5)  # what the test saw
    assert np.array_equal(c.rotation, np.eye(3))
    assert np.all(np.isnan(c.rotation_sigma))
    kept = config_from_dict({"smoother": {**fixed, "rotation_significance": 0}})
    old = run_log(log, tmp_path / "kept.mcap", kept)
    assert old.smoothed is not None
    k = old.smoothed.calibration
    assert k.rotation_estimated
    assert math.isnan(k.rotation_statistic)  # not tested
    assert math.isclose(k.angle, c.tested_angle, rel_tol=1e-6)  # the same first solve
    record = read_run(tmp_path / "held.mcap").info.smoother  # what the report shows
    assert record is not None
    assert record.rotation_deg is None
    assert record.rotation_statistic == c.rotation_statistic
    assert record.rotation_held_deg == pytest.approx(math.degrees(c.tested_angle), abs=1e-9)


@dataclass(frozen=True)
class _WrongIds(Simulation):
    """The figure eight with 1 % of its detections given another landmark's id."""

    def events(self) -> Iterator[Event]:
        rng = np.random.default_rng(7)
        n = len(self.true_map.ids)
        for e in super().events():
            if not (isinstance(e, LandmarkFrame) and len(e.ids)):
                yield e
                continue
            ids = e.ids.copy()
            wrong = rng.random(len(ids)) < 0.01
            shift = rng.integers(1, n, int(wrong.sum()))
            ids[wrong] = self.true_map.ids[
                (np.searchsorted(self.true_map.ids, ids[wrong]) + shift) % n
            ]
            keep = np.sort(np.unique(ids, return_index=True)[1])  # one detection per id
            yield LandmarkFrame(e.stamp_ns, ids[keep], e.positions[keep], e.frame_id)


def _ate(path: Path) -> tuple[float, float]:
    """The smoother's 4-DoF ATE and map error."""
    ev = evaluate(read_run(path))
    four = AlignmentMethod.FOUR_DOF
    return ev.smoothed_ate[four].rmse, ev.smoothed_map_error[four].rmse


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_wrong_ids_do_not_bend_the_trajectory(log: Path, tmp_path: Path) -> None:
    fixed = {"enabled": True, "estimate_time_offset": False}  # one solve each (test time)
    config = config_from_dict({"smoother": fixed})
    clean = run_log(log, tmp_path / "clean.mcap", config)
    sim = simulate(SCENARIO)
    bad_log = tmp_path / "wrong.mcap"
    write_simulation(_WrongIds(sim.scenario, sim.true_map), bad_log)
    bad = run_log(bad_log, tmp_path / "bad.mcap", config)
    assert clean.smoothed is not None
    assert bad.smoothed is not None
    assert bad.smoothed.converged, bad.smoothed.reason
    (a_clean, m_clean), (a_bad, m_bad) = _ate(tmp_path / "clean.mcap"), _ate(tmp_path / "bad.mcap")
    assert a_clean < 0.01
    assert m_clean < 0.01
    assert a_bad < 1.2 * a_clean + 0.001  # measured: 0.0033 m both
    assert m_bad < 1.2 * m_clean + 0.001  # the map too (landmarks start at their median)
    plain = config_from_dict({"smoother": {**fixed, "robust": "none"}})
    run_log(bad_log, tmp_path / "plain.mcap", plain)
    assert _ate(tmp_path / "plain.mcap")[0] > 10 * a_bad  # without the kernel they bend it


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_a_start_upside_down_converges(log: Path, tmp_path: Path) -> None:
    """179 degrees from the true attitude: the observer converges, and the smoother from
    its estimate (the transient's keyframes from the gyro and the map, smoother.guess) in
    a few iterations (before: 94 of the 100 allowed, on this log)."""
    truth = next(e for e in simulate(SCENARIO).events() if isinstance(e, GroundTruthPose))
    axis = np.array([math.cos(0.7), math.sin(0.7), 0.0])
    flipped = so3.exp(math.radians(179.0) * axis) @ truth.rotation
    q = [float(c) for c in so3.to_quaternion_xyzw(flipped)]
    config = config_from_dict({"smoother": {"enabled": True},
                               "initial": {"attitude": {"quaternion_xyzw": q}}})  # fmt: skip
    result = run_log(log, tmp_path / "out.mcap", config)
    s = result.smoothed
    assert s is not None
    assert s.converged, s.reason
    assert s.iterations <= 20
    ate, map_error = _ate(tmp_path / "out.mcap")
    assert ate < 0.01
    assert map_error < 0.01


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_the_residuals_measure_the_noise_model(log: Path, tmp_path: Path) -> None:
    """The figure eight's detections have the model's 1 cm of noise: their residuals are
    one model standard deviation (a little less: the estimate absorbs some); with the model
    told 5 mm, two. Its IMU is quieter than the default densities: below one."""
    fixed = {"enabled": True, "estimate_time_offset": False}  # one solve each (test time)
    right = run_log(log, tmp_path / "right.mcap", config_from_dict({"smoother": fixed}))
    tight = {**fixed, "landmark_noise": 0.005}
    half = run_log(log, tmp_path / "half.mcap", config_from_dict({"smoother": tight}))
    assert right.smoothed is not None
    assert half.smoothed is not None
    ok, bad = right.smoothed.fit, half.smoothed.fit
    assert 0.85 < ok.detections < 1.02  # measured 0.99 (1.94 told 5 mm)
    assert bad.detections == pytest.approx(2.0 * ok.detections, rel=0.05)
    assert 0.0 < ok.imu < 0.5  # measured 0.09 (noise 0.005 rad/s at 200 Hz: 3.5e-4 /sqrt(Hz))


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_no_convergence_keeps_the_observer(log: Path, tmp_path: Path) -> None:
    config = config_from_dict({"smoother": {"enabled": True, "max_iterations": 1}})
    result = run_log(log, tmp_path / "out.mcap", config)
    s = result.smoothed
    assert s is not None
    assert not s.converged
    assert "no convergence in 1 iterations" in s.reason
    assert any("the smoother did not converge" in w and "cost" in w for w in result.warnings)
    run = read_run(tmp_path / "out.mcap")
    assert run.smoothed is None
    assert len(run.estimate) > 0


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_a_long_level_drive_converges(tmp_path: Path) -> None:
    """The development set's car (20 s, seed 1: 400 m on a near-level road, the observer's
    start at cost 1.2e10): with one identity damping LM crept on for 100 iterations (not
    converged); with Marquardt's per-variable damping it converges (measured: 23)."""
    path = tmp_path / "car.mcap"
    write_simulation(simulate_dev(dev_case("car", seed=1, duration=20.0)), path)
    config = config_from_dict({"smoother": {"enabled": True, "estimate_time_offset": False}})
    s = run_log(path, tmp_path / "out.mcap", config).smoothed
    assert s is not None
    assert s.converged, s.reason
    assert s.iterations < 50


def test_too_little_data() -> None:
    data = Recording(np.array([0.0, 0.0, -9.81])).freeze()
    result = smooth(data, config_from_dict({}).smoother)
    assert not result.converged
    assert "fewer than two" in result.reason


@pytest.mark.slow
def test_translation_recovered(log: Path, tmp_path: Path) -> None:
    """A 5 cm error in the configured camera translation: the smoother's correction is
    within three of its standard deviations (and 1 mm) of the error's opposite."""
    error = np.array([0.05, -0.02, 0.03])
    q = so3.to_quaternion_xyzw(FORWARD_CAMERA).tolist()
    frames = {"parent": "imu", "child": "camera", "rotation_xyzw": q,
              "translation": error.tolist()}  # fmt: skip
    smoother = {"enabled": True, "estimate_translation": True, "estimate_time_offset": False}
    config = config_from_dict({"frames": {"transforms": [frames]}, "smoother": smoother})
    result = run_log(log, tmp_path / "out.mcap", config)
    s = result.smoothed
    assert s is not None
    assert s.converged, s.reason
    c = s.calibration
    assert c.translation_estimated
    assert np.all(np.isfinite(c.translation_sigma))
    assert np.all(c.translation_sigma > 0.0)
    miss = np.abs(c.translation + error)
    assert np.all(miss < 3.0 * c.translation_sigma + 0.001), (c.translation, c.translation_sigma)
    assert s.solves >= 2  # the range factors' translation settled by a second solve
    assert s.errors is not None
    assert result.errors is not None
    assert s.errors.settled_rms_body_velocity < result.errors.settled_rms_body_velocity


# the segment plan is tested in test_segments.py in the default run
@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_segments_join_continuously(log: Path, tmp_path: Path) -> None:
    """The 20-s log in segments of 6 s (overlap 2 s): the joined trajectory has no jump at
    the joins and is as accurate as one solve; with the rotation estimated
    (``rotation_significance: 0``) the map too. Held (the default here: its correction is
    not significant), this log's segmented map is 1.9x one solve's, within the spread of
    other seeds in either mode (docs/smoother.md, "Long logs: segments")."""
    for significance in (0.999, 0.0):
        held = significance > 0.0
        fixed = {"enabled": True, "estimate_time_offset": False,
                 "rotation_significance": significance}  # fmt: skip
        one_path, cut_path = tmp_path / f"one{held}.mcap", tmp_path / f"cut{held}.mcap"
        one = run_log(log, one_path, config_from_dict({"smoother": fixed}))
        seg = {**fixed, "segment_length": 6.0, "segment_overlap": 2.0}
        cut = run_log(log, cut_path, config_from_dict({"smoother": seg}))
        assert one.smoothed is not None
        assert cut.smoothed is not None
        assert cut.smoothed.converged, cut.smoothed.reason
        assert cut.smoothed.keyframes == one.smoothed.keyframes
        assert cut.smoothed.calibration.rotation_estimated is not held
        # 20 s / 6 s segments; held: the first solved again without the rotation
        assert cut.smoothed.solves == 3 + held
        (a_one, m_one), (a_cut, m_cut) = _ate(one_path), _ate(cut_path)
        assert a_cut < 1.5 * a_one + 0.001
        if not held:
            assert m_cut < 1.5 * m_one + 0.001
        run = read_run(cut_path)
        assert run.smoothed is not None
        steps = np.linalg.norm(np.diff(run.smoothed.x, axis=0), axis=1)
        assert float(np.max(steps)) < 0.05  # 200 Hz: no jump beyond the motion (~1 cm/sample)


@pytest.mark.slow
def test_a_rest_is_held_still(tmp_path: Path) -> None:
    """A flight with 16 s still (3-s ramps in it): the smoother finds the rest, and the
    smoothed position over the still part moves less than without the rest priors."""
    sc = dataclasses.replace(dev_case("long-rest"), duration=30.0, rests=((8.0, 24.0),))
    path = tmp_path / "rest.mcap"
    write_simulation(simulate_dev(sc), path)
    moved = {}
    for on in (True, False):
        smoother = {"enabled": True, "estimate_time_offset": False, "detect_rest": on}
        out = tmp_path / f"{on}.mcap"
        s = run_log(path, out, config_from_dict({"smoother": smoother})).smoothed
        assert s is not None
        assert s.converged, s.reason
        assert (s.rests > 0) == on
        if on:
            assert 9.0 < s.rest_seconds < 16.0  # the still part is 10 s, the ramps' ends slow
        run = read_run(out)
        assert run.smoothed is not None
        t = (run.smoothed.stamps_ns - run.smoothed.stamps_ns[0]) * 1e-9
        x = run.smoothed.x[(t > 11.5) & (t < 20.5)]  # still exactly, in the truth
        moved[on] = float(np.max(np.linalg.norm(x - x[0], axis=1)))
    assert moved[True] < 0.5 * moved[False]
    assert moved[True] < 1e-3


@dataclass(frozen=True)
class _Profile:
    """A stand-in for a solve at one offset: its cost only."""

    cost: float

    def light(self) -> _Profile:
        return self


def _search(cost: Callable[[int], float]) -> tuple[int, float]:
    """The offset search on a cost profile with the default settings: the best offset
    [ns] it solved and the standard deviation [s] it states."""
    settings = SmootherSettings()
    solved: dict[int, object] = {0: _Profile(cost(0))}
    sigma = _search_offset(settings, 200_000_000, solved, lambda o, _s: _Profile(cost(o)))
    assert len(solved) <= settings.time_offset_solves
    return min(solved, key=lambda o: solved[o].cost), sigma  # type: ignore[attr-defined]


@pytest.mark.parametrize("minimum_ms", [4.2, -3.1, 0.0, 0.6])
def test_offset_search_finds_a_robust_costs_minimum(minimum_ms: float) -> None:
    """A cost that is a parabola only near its minimum (a Cauchy kernel's
    ``K log(1 + u^2)``, ``u`` in 1 ms): the search ends at the minimum to its resolution,
    not at the first step's solved offset where the wide parabola's vertex fell (before,
    4.2 ms gave 5.0 ms), and the standard deviation is the local curvature's."""
    k, width = 1.0e4, 1.0e-3

    def cost(offset_ns: int) -> float:
        u = (offset_ns * 1e-9 - minimum_ms * 1e-3) / width
        return k * math.log1p(u * u)

    found, sigma = _search(cost)
    assert abs(found * 1e-6 - minimum_ms) < 0.2
    local = width / math.sqrt(2.0 * k)  # cost ~ k u^2 near the minimum
    assert 0.5 * local < sigma < 2.0 * local


@pytest.mark.parametrize("minimum_ms", [1.2345, -2.71, 4.2, 0.3])
@pytest.mark.parametrize("k", [1.0e4, 1.0e5])
def test_offset_search_ends_within_half_its_sigma(minimum_ms: float, k: float) -> None:
    """A skewed cost (``k (u^2 + 0.3 u^3)`` above the minimum, ``k u^2`` below; ``u`` in
    1 ms): wide parabolas put their vertices beside the minimum, and the search goes on
    until the offset it returns is within half its stated standard deviation of the
    minimum (before, a vertex within a fixed 0.1 ms of a solved offset ended it: 20 us off
    at a sigma of 2-7 us)."""

    def cost(offset_ns: int) -> float:
        u = (offset_ns * 1e-9 - minimum_ms * 1e-3) / 1e-3
        return 2.0e4 + k * (u * u + (0.3 * u**3 if u > 0.0 else 0.0))

    found, sigma = _search(cost)
    local = 1e-3 / math.sqrt(2.0 * k)  # cost ~ k u^2 at the minimum
    assert 0.9 * local < sigma < 1.1 * local
    assert abs(found * 1e-9 - minimum_ms * 1e-3) <= 0.5 * sigma
