"""Metrics: known values on constructed cases, and the paper's log end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lislam_cli.core import so3
from lislam_cli.evaluation.alignment import AlignmentMethod
from lislam_cli.evaluation.metrics import (
    EvaluationSettings,
    PosePairs,
    Stats,
    aligned_errors,
    ate_errors,
    convergence_time,
    evaluate,
    map_shape,
    rpe_errors,
)
from lislam_cli.evaluation.output import LandmarkSet, Poses
from tests.evalruns import figure8_with_innovation, no_truth_output, paper_output, run_data


def _line(n: int, speed: float, dt_ns: int, yaw_rate: float = 0.0) -> Poses:
    """Straight flight along x at ``speed``, heading turning at ``yaw_rate``."""
    stamps = np.arange(n, dtype=np.int64) * dt_ns
    t = stamps * 1e-9
    x = np.stack([speed * t, np.zeros(n), np.ones(n)], axis=1)
    R = np.array([so3.exp(np.array([0.0, 0.0, yaw_rate * tk])) for tk in t])
    return Poses(stamps, R, x)


def test_stats_of_known_values() -> None:
    s = Stats.of(np.array([3.0, 4.0, np.nan, 0.0]))
    assert s is not None
    assert s.count == 3
    assert s.rmse == pytest.approx(math.sqrt(25.0 / 3.0))
    assert s.mean == pytest.approx(7.0 / 3.0)
    assert (s.median, s.min, s.max) == (3.0, 0.0, 4.0)
    assert Stats.of(np.array([np.nan])) is None


def test_rpe_of_a_scale_drift() -> None:
    """An estimate flying 10 % too fast: 0.1 m error per metre and 0.2 m per 2 s."""
    truth = _line(201, 1.0, 100_000_000)  # 20 s at 10 Hz, 1 m/s
    est = _line(201, 1.1, 100_000_000)
    trans, rot = rpe_errors(est, truth, 1.0, "distance")
    assert len(trans) == 201 - 10
    assert np.allclose(trans, 0.1, atol=1e-9)
    assert np.allclose(rot, 0.0, atol=1e-9)
    trans, _ = rpe_errors(est, truth, 2.0, "time")
    assert len(trans) == 201 - 20
    assert np.allclose(trans, 0.2, atol=1e-9)


def test_rpe_of_a_heading_drift() -> None:
    """A heading error growing at 0.01 rad/s: rotation RPE 0.01 rad per second."""
    truth = _line(101, 1.0, 100_000_000)
    est = Poses(truth.stamps_ns, _line(101, 1.0, 100_000_000, yaw_rate=0.01).R, truth.x)
    trans, rot = rpe_errors(est, truth, 1.0, "time")
    assert np.allclose(rot, 0.01, atol=1e-9)
    # the estimated body frame is turned, so the body-frame displacement differs
    expected = np.array(
        [
            np.linalg.norm(
                so3.exp(np.array([0, 0, -0.01 * k / 10])) @ [1, 0, 0] - np.array([1.0, 0.0, 0.0])
            )
            for k in range(91)
        ]
    )
    assert np.allclose(trans, expected, atol=1e-9)


def test_rpe_is_invariant_to_a_rigid_transform_of_the_estimate() -> None:
    truth = _line(50, 1.0, 100_000_000, yaw_rate=0.3)
    rng = np.random.default_rng(1)
    est_x = truth.x + rng.normal(scale=0.05, size=truth.x.shape)
    est = Poses(truth.stamps_ns, truth.R, est_x)
    q, t = so3.exp(rng.normal(size=3)), rng.normal(size=3)
    moved = Poses(truth.stamps_ns, np.matmul(q, truth.R), est_x @ q.T + t)
    a, _ = rpe_errors(est, truth, 0.5, "distance")
    b, _ = rpe_errors(moved, truth, 0.5, "distance")
    assert np.allclose(a, b, atol=1e-12)


def test_convergence_time() -> None:
    t = np.arange(6, dtype=float)
    assert convergence_time(t, np.array([5, 3, 0.5, 2, 0.5, 0.1]), 1.0) == 4.0
    assert convergence_time(t, np.array([0.5] * 6), 1.0) == 0.0
    assert convergence_time(t, np.array([0.5, 0.5, 0.5, 0.5, 0.5, 2.0]), 1.0) is None
    assert convergence_time(t, np.array([2, 2, np.nan, 0.1, 0.1, 0.1]), 1.0) == 3.0
    assert convergence_time(np.zeros(0), np.zeros(0), 1.0) is None


def test_interpolation_of_the_truth() -> None:
    truth = _line(11, 1.0, 100_000_000, yaw_rate=1.0)
    stamps = np.array([-5, 0, 50_000_000, 100_000_000, 1_050_000_000], dtype=np.int64)
    ok, at = truth.interpolate(stamps, 100_000_000)
    assert ok.tolist() == [False, True, True, True, False]
    assert np.allclose(at.x[:, 0], [0.0, 0.05, 0.1])
    assert np.allclose(at.R[1], so3.exp(np.array([0.0, 0.0, 0.05])), atol=1e-12)  # slerp
    ok, _ = truth.interpolate(stamps, 10_000_000)  # gaps too long: exact stamps only
    assert ok.tolist() == [False, True, False, True, False]


def test_aligned_errors_are_roll_pitch_yaw_and_position() -> None:
    truth = _line(5, 1.0, 100_000_000)
    tilt = so3.from_rpy(0.01, -0.02, 0.3)
    est = Poses(truth.stamps_ns, np.matmul(tilt.T, truth.R), truth.x - [0.0, 0.5, 0.0])
    from lislam_cli.evaluation.alignment import Similarity  # noqa: PLC0415

    rpy, pos = aligned_errors(PosePairs(est, truth), Similarity.identity())
    assert np.allclose(rpy, [[0.01, -0.02, 0.3]] * 5, atol=1e-12)
    assert np.allclose(pos, [[0.0, 0.5, 0.0]] * 5)
    assert np.allclose(ate_errors(est.x, truth.x, Similarity.identity()), 0.5)


def test_paper_alignment_agrees_with_4dof_on_the_paper_log() -> None:
    """Both align the converged estimate onto the truth: near-zero errors at the end."""
    run = run_data(paper_output())
    assert np.allclose(run.info.gravity.d, [0.0, 0.0, 1.0])  # from the run's config
    ev = evaluate(run, EvaluationSettings(align_from=9.0))
    assert ev.pairs is not None
    assert len(ev.pairs) == 5001
    four, paper = ev.alignments[AlignmentMethod.FOUR_DOF], ev.alignments[AlignmentMethod.PAPER]
    for s in (four, paper):
        rpy, pos = aligned_errors(ev.pairs, s)
        assert np.linalg.norm(pos[-1]) < 1e-4
        assert np.max(np.abs(rpy[-1])) < 1e-4
        assert np.allclose(s.rotation @ run.info.gravity.d, run.info.gravity.d)
    assert np.allclose(four.rotation, paper.rotation, atol=1e-4)
    assert np.allclose(four.translation, paper.translation, atol=1e-4)
    for method in (AlignmentMethod.FOUR_DOF, AlignmentMethod.PAPER):
        assert ev.map_error[method].max < 1e-4
    assert ev.map_shape is not None
    assert ev.map_shape.max <= ev.map_error[AlignmentMethod.FOUR_DOF].max + 1e-12
    # the paper's estimate starts far off: the convergence times say when it is not
    assert 1.0 < (ev.convergence["reduced_attitude"] or 0.0) < 6.0
    assert ev.final["lyapunov"] < 1e-6


def test_align_from_converged_on_the_paper_log() -> None:
    run = run_data(paper_output())
    whole = evaluate(run)
    converged = evaluate(run, EvaluationSettings(align_from="converged"))
    assert whole.align_start == 0.0
    assert converged.align_start is not None
    assert 1.0 < converged.align_start < 6.0
    assert converged.as_dict()["settings"]["align_from"] == "converged"
    # the transient biases the whole-trajectory fit; fitting after convergence fixes it
    end = [
        ate_errors(e.pairs.estimate.x[-1:], e.pairs.truth.x[-1:], e.alignment)[0]
        for e in (whole, converged)
        if e.pairs is not None and e.alignment is not None
    ]
    assert end[1] < end[0] / 5


def test_evaluation_without_ground_truth() -> None:
    ev = evaluate(run_data(no_truth_output()))
    assert ev.pairs is None
    assert ev.ate == {}
    assert ev.alignment is None
    assert ev.final == {}
    assert ev.rpe == ()
    doc = ev.as_dict()
    assert doc["pairs"] == 0
    # lislam run writes /lislam/innovation: its statistics need no ground truth
    assert ev.innovation is not None
    assert ev.innovation.count > 0


def test_evaluation_with_innovations() -> None:
    ev = evaluate(run_data(figure8_with_innovation()))
    assert ev.innovation is not None
    assert ev.innovation.count > 100
    assert 0.0 < ev.innovation.median < 0.5
    assert "innovation" in ev.convergence
    assert set(ev.ate) == set(AlignmentMethod)
    assert [(r.kind, r.delta) for r in ev.rpe] == [("distance", 1.0), ("time", 1.0)]


def test_map_shape_is_the_map_aligned_on_itself() -> None:
    """A map turned and shifted as a whole has no shape error; a moved landmark has."""
    ids = np.array([1, 2, 3, 4], dtype=np.int64)
    true = np.array([[0.0, 3.0, 1.0], [5.0, -1.0, 2.0], [2.0, 2.0, 0.0], [-3.0, 0.0, 1.0]])
    turn = so3.exp(np.array([0.0, 0.0, 0.4]))
    gravity = run_data(paper_output()).info.gravity
    truth = LandmarkSet(ids, true)
    whole = LandmarkSet(ids, true @ turn.T + [1.0, -2.0, 0.5])
    shape = map_shape(whole, truth, gravity)
    assert shape is not None
    assert shape.max < 1e-12
    moved = true.copy()
    moved[0, 2] += 0.1  # vertically: no rotation about gravity can take it back
    shape = map_shape(LandmarkSet(ids, moved), truth, gravity)
    assert shape is not None
    assert shape.max > 0.05
    assert map_shape(LandmarkSet(ids[:1], true[:1]), truth, gravity) is None
    assert map_shape(None, truth, gravity) is None
