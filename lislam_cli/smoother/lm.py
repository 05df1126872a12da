"""One Levenberg-Marquardt solve of the smoother's graph (GTSAM), its start and what a
later segment takes from it (``smoother.solve`` runs these; ``docs/smoother.md``).

* :func:`initial`: the observer's estimate at each keyframe, each landmark at the median
  of its detections seen from there;
* :func:`solve`: one LM solve from a start (the translation held at the start's:
  ``smoother.translation`` finds it);
* :func:`anchor`: the link of the next segment to a solution (held state, marginal priors
  on the landmarks and the calibration); :func:`rotation_sigma`: the rotation's marginal
  standard deviations.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from lislam_cli.config.smoother import SmootherSettings
from lislam_cli.smoother import graph as g
from lislam_cli.smoother.guess import guess
from lislam_cli.smoother.problem import SmootherInput

__all__ = ["Failure", "State", "anchor", "initial", "rotation_sigma", "solve"]

Array = NDArray[np.float64]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Failure:
    """Why a solve has no solution."""

    reason: str
    iterations: int = 0
    initial_cost: float = math.nan
    final_cost: float = math.nan


@dataclass(frozen=True, eq=False)
class State:
    """A solution (or a start) at the keyframes of one offset; ``graph``/``values``: the
    solved graph (for marginals; dropped when no longer needed)."""

    start: g.Start
    cost: float = math.nan
    initial_cost: float = math.nan
    iterations: int = 0
    solves: int = 0  # the solves that made it
    graph: Any = None
    values: Any = None
    landmark_ids: NDArray[np.int64] | None = None  # L(j) of the graph is landmark_ids[j]

    def light(self) -> State:
        """The same without its graph (the memory back)."""
        return replace(self, graph=None, values=None)


def initial(data: SmootherInput, keys: g.Keyframes, settings: SmootherSettings) -> State:
    """The observer's estimate at each keyframe (the first IMU stamp at or after it), the
    gyro's attitude where the observer had not converged (:mod:`smoother.guess`); each
    landmark at the median of its detections seen from there (robust to wrong ids and to
    a landmark the observer misplaced: a robust kernel would keep such a start)."""
    start = guess(data, keys.stamps, keys.det_key, keys.det_ids, keys.det_y)
    if start.replaced.any():
        n_gyro, n_all = int(start.replaced.sum()), len(start.replaced)
        log.info("smoother start: %d of %d keyframes from the gyro and the map", n_gyro, n_all)
    poses = [gtsam.Pose3(gtsam.Rot3(R), x) for R, x in zip(start.R, start.x, strict=True)]
    b0 = g.bias(data.accel_bias, data.gyro_bias)
    world = np.einsum("nij,nj->ni", start.R[keys.det_key], keys.det_y)
    world += start.x[keys.det_key]
    order = np.argsort(keys.det_ids, kind="stable")
    ids, starts = np.unique(keys.det_ids[order], return_index=True)
    groups = np.split(world[order], starts[1:])
    landmarks = {int(i): np.median(w, axis=0) for i, w in zip(ids, groups, strict=True)}
    calibrated = settings.estimate_rotation or settings.estimate_translation
    rotation = np.eye(3) if calibrated else None
    translation = np.zeros(3) if calibrated else None
    n = len(poses)
    return State(g.Start(poses, start.v, [b0] * n, landmarks, rotation, translation))


def solve(
    data: SmootherInput,
    settings: SmootherSettings,
    keys: g.Keyframes,
    init: State,
    R0: Array | None,
    link: g.Anchor | None = None,
) -> State | Failure:
    """One LM solve from ``init``; the solution, or why there is none."""
    built = g.build_graph(data, settings, keys, init.start, R0, link)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(settings.max_iterations)
    # The stop is absolute, in the cost's own unit (half a chi-square; one posterior
    # standard deviation along any direction costs 1/2). A relative stop scales with the
    # log: at 1e-6 it let the 60-s car stop 0.25 above its minimum, in a flat valley, where
    # the two starts ended 0.4 m apart (docs/smoother.md, "Where LM stops").
    params.setRelativeErrorTol(0.0)
    params.setAbsoluteErrorTol(settings.cost_tolerance)
    # Marquardt's damping: each variable damped by its own curvature (the Hessian's
    # diagonal), not one identity for all. The state mixes metres over a kilometre, radians,
    # biases and a 1e-4 gauge, and along a weakly determined direction (a level drive's tilt
    # and drift) identity-damped steps creep: the simulated car with seed 1 did not converge
    # in 400 iterations, with this in 18, to a lower cost (docs/smoother.md).
    params.setDiagonalDamping(True)
    c0 = float(built.graph.error(built.values))
    # Cholesky's steps (fast); a solve not converged in max_iterations goes on from there
    # with QR's, as many again, at the damping it reached (a fresh 1e-5 stopped the car
    # after a step that lowered the cost by 7e-5, below cost_tolerance). The normal
    # equations square the condition number, and on a long level drive their steps are
    # inexact: the car crept for 600 iterations at a damping of 1e-10 where QR's steps
    # converged in 121 (docs/smoother.md, "Cholesky's steps creep"). A solve that
    # converges within max_iterations takes the path it took before.
    values, it = built.values, 0
    try:
        for solver in ("MULTIFRONTAL_CHOLESKY", "MULTIFRONTAL_QR"):
            params.setLinearSolverType(solver)
            opt = gtsam.LevenbergMarquardtOptimizer(built.graph, values, params)
            values = opt.optimize()
            done, c1 = int(opt.iterations()), float(opt.error())
            it += done
            if done < settings.max_iterations or not math.isfinite(c1):
                break
            params.setlambdaInitial(opt.lambda_())
            log.info("smoother: no convergence in %d iterations; on with QR", done)
        del opt
    except RuntimeError as err:
        return Failure(f"the linear system is singular ({err})", it, c0)
    log.info("smoother: cost %.6g -> %.6g in %d iterations", c0, c1, it)
    if not math.isfinite(c1):
        return Failure("the cost is not finite", it, c0, c1)
    if done >= settings.max_iterations:
        n = settings.max_iterations
        why = f"no convergence in {n} iterations (max_iterations), nor in {n} more with QR"
        return Failure(why, it, c0, c1)
    K = len(keys.stamps)
    landmarks = dict(init.start.landmarks)
    for j, i in enumerate(built.landmark_ids.tolist()):
        landmarks[int(i)] = values.atPoint3(g.L(j))
    rotation = translation = None
    if built.R0 is not None:
        tf = values.atPose3(g.T(0))
        rotation = tf.rotation().matrix() @ built.R0.T
        translation = np.asarray(tf.translation(), dtype=np.float64)
    start = g.Start(
        poses=[values.atPose3(g.X(k)) for k in range(K)],
        vel=np.array([values.atVector(g.V(k)) for k in range(K)]),
        biases=[values.atConstantBias(g.B(k)) for k in range(K)],
        landmarks=landmarks,
        rotation=rotation,
        translation=translation,
    )
    return State(start, c1, c0, it, 1, built.graph, values, built.landmark_ids)


def _marginals(state: State) -> Any:
    try:
        return gtsam.Marginals(state.graph, state.values)
    except RuntimeError:
        return None


def _covariance(m: Any, key: int) -> Array | None:
    """The marginal covariance of ``key``, or None when GTSAM finds the system
    indeterminate there (it can while ``Marginals`` itself was built: a nearly singular
    direction, e.g. landmarks seen only far away at the end of a 1-km drive)."""
    try:
        return np.asarray(m.marginalCovariance(key), dtype=np.float64)
    except RuntimeError:
        return None


def rotation_covariance(state: State, R0: Array | None) -> Array | None:
    """Marginal covariance [rad^2] of the rotation correction about the IMU axes (None
    without it or when singular)."""
    if R0 is None or state.graph is None or state.start.rotation is None:
        return None
    m = _marginals(state)
    cov6 = None if m is None else _covariance(m, g.T(0))
    return None if cov6 is None else np.asarray(R0 @ cov6[:3, :3] @ R0.T, dtype=np.float64)


def rotation_sigma(state: State, R0: Array | None) -> Array:
    """Marginal standard deviations [rad] of the rotation correction about the IMU axes
    (NaN without it or when singular)."""
    cov = rotation_covariance(state, R0)
    if cov is None:
        return np.full(3, np.nan)
    return np.asarray(np.sqrt(np.clip(np.diag(cov), 0.0, None)), dtype=np.float64)


def anchor(state: State, at: int, ids: NDArray[np.int64], R0: Array | None) -> g.Anchor | None:
    """The next segment's link: keyframe ``at`` of ``state`` held, marginal priors on the
    landmarks ``ids`` (those the next segment sees) and on the calibration; None when
    the marginals are singular."""
    m = _marginals(state)
    if m is None:
        return None
    s = state.start
    graph_ids = np.zeros(0, np.int64) if state.landmark_ids is None else state.landmark_ids
    row = {int(i): j for j, i in enumerate(graph_ids.tolist())}
    lms = {}
    for i in ids.tolist():
        j = row.get(int(i))
        if j is not None:
            cov = _covariance(m, g.L(j))
            if cov is None:
                return None
            lms[int(i)] = (np.asarray(s.landmarks[int(i)], dtype=np.float64), cov)
    tf = None
    if R0 is not None and s.rotation is not None:
        t = np.zeros(3) if s.translation is None else s.translation
        cov6 = _covariance(m, g.T(0))
        if cov6 is None:
            return None
        tf = (gtsam.Pose3(gtsam.Rot3(s.rotation @ R0), t), cov6)
    return g.Anchor(s.poses[at], np.asarray(s.vel[at]), s.biases[at], lms, tf)
