"""One solve: QR's steps after Cholesky's budget; an indeterminate marginal is a NaN sigma
or no link, not a crash."""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np
import pytest

gtsam = pytest.importorskip("gtsam")

from lislam_cli.config.smoother import SmootherSettings  # noqa: E402 (after the skip)
from lislam_cli.smoother import graph as g  # noqa: E402
from lislam_cli.smoother import lm  # noqa: E402

_REAL_LM = gtsam.LevenbergMarquardtOptimizer
_CHOLESKY, _QR = "MULTIFRONTAL_CHOLESKY", "MULTIFRONTAL_QR"


class _Budgeted:
    """GTSAM's optimizer, recording what each one is made with; those with a solver in
    ``spent`` report their whole budget used (as Cholesky's steps on the car's poor start)."""

    spent: ClassVar[tuple[str, ...]] = ()
    made: ClassVar[list[tuple[str, float, float]]] = []  # solver, initial damping, the start's cost

    def __init__(self, graph: Any, values: Any, params: Any) -> None:
        self.solver = str(params.getLinearSolverType())
        self.budget = int(params.getMaxIterations())
        _Budgeted.made.append((self.solver, params.getlambdaInitial(), graph.error(values)))
        self.opt = _REAL_LM(graph, values, params)

    def optimize(self) -> Any:
        return self.opt.optimize()

    def iterations(self) -> int:
        return self.budget if self.solver in self.spent else int(self.opt.iterations())

    def error(self) -> float:
        return float(self.opt.error())

    def lambda_(self) -> float:
        return 1e-9 if self.solver in self.spent else float(self.opt.lambda_())


def _one_keyframe(monkeypatch: pytest.MonkeyPatch, spent: tuple[str, ...]) -> Any:
    """``lm.solve`` of one keyframe whose priors put it at x = (1, 2, 3), v = 0, started at
    the origin moving at 1 m/s; the optimizers are :class:`_Budgeted`."""
    sigma = gtsam.noiseModel.Isotropic.Sigma
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    bias = gtsam.imuBias.ConstantBias()
    there = gtsam.Pose3(gtsam.Rot3(), [1.0, 2.0, 3.0])
    graph.add(gtsam.PriorFactorPose3(g.X(0), there, sigma(6, 0.1)))
    graph.add(gtsam.PriorFactorVector(g.V(0), np.zeros(3), sigma(3, 0.1)))
    graph.add(gtsam.PriorFactorConstantBias(g.B(0), bias, sigma(6, 0.1)))
    values.insert(g.X(0), gtsam.Pose3())
    values.insert(g.V(0), np.ones(3))
    values.insert(g.B(0), bias)
    keys = g.Keyframes(np.array([0]), np.zeros(0, np.intp), np.zeros(0, np.int64),
                       np.zeros((0, 3)), np.zeros(0, np.int64))  # fmt: skip
    built = g.Graph(graph, values, keys, np.zeros(0, np.int64), None)
    monkeypatch.setattr(g, "build_graph", lambda *_a, **_k: built)  # lm.g is this module
    monkeypatch.setattr(gtsam, "LevenbergMarquardtOptimizer", _Budgeted)
    monkeypatch.setattr(_Budgeted, "spent", spent)
    monkeypatch.setattr(_Budgeted, "made", [])
    start = g.Start([gtsam.Pose3()], np.ones((1, 3)), [bias], {}, None)
    settings = dataclasses.replace(SmootherSettings(), max_iterations=5)
    return lm.solve(None, settings, keys, lm.State(start), None)  # type: ignore[arg-type]


def test_a_solve_cholesky_converges_on_is_cholesky_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    s = _one_keyframe(monkeypatch, spent=())
    assert isinstance(s, lm.State)
    assert [m[0] for m in _Budgeted.made] == [_CHOLESKY]
    assert np.allclose(s.start.poses[0].translation(), [1.0, 2.0, 3.0])


def test_qr_goes_on_where_cholesky_spent_its_budget(monkeypatch: pytest.MonkeyPatch) -> None:
    """From Cholesky's values (its cost, not the start's) and its damping (a fresh 1e-5
    stopped the car after a step that lowered the cost by 7e-5)."""
    s = _one_keyframe(monkeypatch, spent=(_CHOLESKY,))
    assert isinstance(s, lm.State)
    (first, lam0, c_start), (second, lam1, c_from) = _Budgeted.made
    assert (first, second) == (_CHOLESKY, _QR)
    assert lam0 == pytest.approx(1e-5)  # GTSAM's default
    assert lam1 == pytest.approx(1e-9)  # Cholesky's last
    assert c_from < 1e-6 * c_start  # Cholesky had solved it: QR starts from there
    assert s.iterations > 5  # both budgets counted
    assert np.allclose(s.start.poses[0].translation(), [1.0, 2.0, 3.0])
    assert np.allclose(s.start.vel[0], 0.0, atol=1e-9)


def test_no_convergence_with_either_solver_is_a_failure(monkeypatch: pytest.MonkeyPatch) -> None:
    f = _one_keyframe(monkeypatch, spent=(_CHOLESKY, _QR))
    assert isinstance(f, lm.Failure)
    assert f.reason == "no convergence in 5 iterations (max_iterations), nor in 5 more with QR"
    assert f.iterations == 10
    assert [m[0] for m in _Budgeted.made] == [_CHOLESKY, _QR]


class _Indeterminate:
    """A ``gtsam.Marginals`` built, whose covariances then raise as GTSAM does for a
    nearly singular system (seen on the simulated ``car`` with seed 2)."""

    def __init__(self, *_: Any) -> None:
        pass

    def marginalCovariance(self, key: int) -> Any:
        raise RuntimeError("Indeterminate linear system detected while working near variable")


def _state() -> lm.State:
    start = g.Start(
        poses=[gtsam.Pose3()],
        vel=np.zeros((1, 3)),
        biases=[gtsam.imuBias.ConstantBias()],
        landmarks={7: np.array([1.0, 2.0, 3.0])},
        rotation=np.eye(3),
    )
    return lm.State(start, graph=object(), values=object(), landmark_ids=np.array([7]))


def test_an_indeterminate_marginal_is_no_sigma(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gtsam, "Marginals", _Indeterminate)
    assert np.all(np.isnan(lm.rotation_sigma(_state(), np.eye(3))))


def test_an_indeterminate_marginal_is_no_link(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gtsam, "Marginals", _Indeterminate)
    assert lm.anchor(_state(), 0, np.array([7]), np.eye(3)) is None
    assert lm.anchor(_state(), 0, np.array([], dtype=np.int64), np.eye(3)) is None  # T only
