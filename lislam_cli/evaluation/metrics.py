"""Trajectory and map metrics of a run: ATE, RPE, map error, convergence, innovations.

* Pairs: the truth at the estimate's stamps (exact where the stamps coincide, else
  interpolated between truth samples at most ``max_gap`` apart).
* ATE: ``|x_k - S(x^_k)|`` after an alignment ``S`` (``evaluation/alignment.py``), fitted on the
  pairs from ``align_from`` seconds on (default all; ``"converged"``: from when the
  base-space errors stay below their thresholds, since before that no transform
  explains the estimate); RMSE, mean, median, std, min, max. With ``se3``
  and ``sim3`` over all pairs it is what ``evo_ape -a`` / ``-as`` report (translation part).
* RPE over distance and over time deltas, all pairs: for each ``i``, ``j`` is the first
  pair at least ``delta`` metres of true path (or seconds) later (``evo_rpe
  --all_pairs`` instead takes the pair nearest to ``delta`` metres within a tolerance;
  over time with equally spaced stamps both are every ``(i, i + k)``, and agree with
  ``evo_rpe --delta k --delta_unit f --all_pairs``, tested); translation error
  ``|R^_i^T (x^_j - x^_i) - R_i^T (x_j - x_i)|`` and rotation
  error the angle of ``(R_i^T R_j)^T (R^_i^T R^_j)``. Invariant under any rigid
  transform of the estimate, so no alignment is needed.
* Map error: ``|p_i - S(p^_i)|`` of the final estimated map, ids in the true map; and the
  map's shape: the same after the map's own 4-DoF alignment (the trajectory's yaw is
  poorly fixed by a path of a few centimetres, and a landmark at range ``r`` moves ``r``
  times its error).
* Convergence time: the first time after which an error stays below its threshold
  (``None``: not below at the end). Base-space errors from ``/lislam/errors``, the
  aligned position error from the pairs, the innovation from ``/lislam/innovation``.
* Innovation statistics: norms of every innovation (available without ground truth).

Times are seconds from the run's first estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from lislam_cli.errors import LogError
from lislam_cli.evaluation.alignment import AlignmentMethod, Similarity, align, align_4dof
from lislam_cli.evaluation.output import InnovationSeries, LandmarkSet, Poses, RunData
from lislam_cli.observer.gains import Gravity

__all__ = [
    "Evaluation",
    "EvaluationSettings",
    "PosePairs",
    "RpeResult",
    "Stats",
    "Thresholds",
    "aligned_errors",
    "ate_errors",
    "convergence_time",
    "evaluate",
    "landmark_errors_over_time",
    "map_shape",
    "map_shape_errors",
    "pair_poses",
    "rpe_errors",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Stats:
    """Summary statistics of a set of non-negative errors."""

    count: int
    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float

    @classmethod
    def of(cls, values: Array) -> Stats | None:
        """Statistics of ``values`` (NaN ignored); ``None`` when there is none."""
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        v = v[~np.isnan(v)]
        if len(v) == 0:
            return None
        return cls(
            count=len(v),
            rmse=math.sqrt(float(np.mean(v * v))),
            mean=float(np.mean(v)),
            median=float(np.median(v)),
            std=float(np.std(v)),
            min=float(np.min(v)),
            max=float(np.max(v)),
        )

    def as_dict(self) -> dict[str, float | int]:
        return dict(vars(self))


@dataclass(frozen=True)
class Thresholds:
    """Error levels for the convergence times."""

    reduced_attitude: float = math.radians(1.0)  # [rad]
    body_velocity: float = 0.1  # [m/s]
    landmark: float = 0.1  # [m] largest relative landmark error
    position: float = 0.1  # [m] aligned position error
    innovation: float = 0.05  # [m] mean innovation norm of a frame


@dataclass(frozen=True)
class EvaluationSettings:
    """How a run is evaluated."""

    alignment: AlignmentMethod = AlignmentMethod.FOUR_DOF  # for aligned errors and figures
    # [s] fit the least-squares alignments on the pairs from this time on; "converged":
    # from when the base-space errors have converged (all pairs if they have not)
    align_from: float | Literal["converged"] = 0.0
    rpe_distances: tuple[float, ...] = (1.0,)  # [m]
    rpe_times: tuple[float, ...] = (1.0,)  # [s]
    max_gap: float = 0.1  # [s] largest truth gap interpolated over
    thresholds: Thresholds = field(default_factory=Thresholds)

    def as_dict(self) -> dict[str, Any]:
        return {
            "alignment": self.alignment.value,
            "align_from": self.align_from,
            "rpe_distances": list(self.rpe_distances),
            "rpe_times": list(self.rpe_times),
            "max_gap": self.max_gap,
            "thresholds": dict(vars(self.thresholds)),
        }


@dataclass(frozen=True, eq=False)
class PosePairs:
    """Estimate and truth at the same stamps."""

    estimate: Poses
    truth: Poses

    def __len__(self) -> int:
        return len(self.estimate)


@dataclass(frozen=True)
class RpeResult:
    """RPE for one delta: ``kind`` is ``"distance"`` [m] or ``"time"`` [s]."""

    kind: str
    delta: float
    translation: Stats | None  # [m]
    rotation: Stats | None  # [rad]

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "delta": self.delta,
            "translation": None if self.translation is None else self.translation.as_dict(),
            "rotation": None if self.rotation is None else self.rotation.as_dict(),
        }


@dataclass(frozen=True, eq=False)
class Evaluation:
    """The metrics of one run (``evaluate``); ``None`` and empty where not computable."""

    settings: EvaluationSettings
    pairs: PosePairs | None
    alignments: dict[AlignmentMethod, Similarity]
    ate: dict[AlignmentMethod, Stats]
    rpe: tuple[RpeResult, ...]
    map_error: dict[AlignmentMethod, Stats]
    convergence: dict[str, float | None]
    final: dict[str, float]
    innovation: Stats | None
    align_start: float | None = None  # [s] the least-squares alignments use pairs from here
    notes: tuple[str, ...] = ()
    # the smoother's trajectory and map (its own alignments, fitted from align_start)
    smoothed_ate: dict[AlignmentMethod, Stats] = field(default_factory=dict)
    smoothed_map_error: dict[AlignmentMethod, Stats] = field(default_factory=dict)
    smoothed_alignment: Similarity | None = None  # of ``settings.alignment``
    # the final maps after their own 4-DoF alignment (None: fewer than 2 landmarks matched)
    map_shape: Stats | None = None
    smoothed_map_shape: Stats | None = None

    @property
    def alignment(self) -> Similarity | None:
        """The alignment of ``settings.alignment`` (``None`` without ground truth)."""
        return self.alignments.get(self.settings.alignment)

    def as_dict(self) -> dict[str, Any]:
        """A JSON-serialisable view (``metrics.json``)."""
        return {
            "settings": self.settings.as_dict(),
            "pairs": 0 if self.pairs is None else len(self.pairs),
            "align_start": self.align_start,
            "alignment": {m.value: s.as_dict() for m, s in self.alignments.items()},
            "ate": {m.value: s.as_dict() for m, s in self.ate.items()},
            "rpe": [r.as_dict() for r in self.rpe],
            "map_error": {m.value: s.as_dict() for m, s in self.map_error.items()},
            "map_shape": None if self.map_shape is None else self.map_shape.as_dict(),
            "convergence_time": dict(self.convergence),
            "final_errors": dict(self.final),
            "innovation": None if self.innovation is None else self.innovation.as_dict(),
            "notes": list(self.notes),
            **(
                {
                    "smoothed": {
                        "ate": {m.value: s.as_dict() for m, s in self.smoothed_ate.items()},
                        "map_error": {
                            m.value: s.as_dict() for m, s in self.smoothed_map_error.items()
                        },
                        "map_shape": None
                        if self.smoothed_map_shape is None
                        else self.smoothed_map_shape.as_dict(),
                    }
                }
                if self.smoothed_ate
                else {}
            ),
        }


# -- building blocks ----------------------------------------------------------------------


def pair_poses(estimate: Poses, truth: Poses, max_gap: float) -> PosePairs:
    """The estimate at the stamps where the truth is known (interpolated, see module)."""
    ok, at = truth.interpolate(estimate.stamps_ns, round(max_gap * 1e9))
    return PosePairs(estimate.take(ok), at)


def ate_errors(est_x: Array, ref_x: Array, transform: Similarity) -> Array:
    """Position errors ``|ref_k - S(est_k)|``."""
    diff = np.asarray(ref_x, dtype=np.float64) - transform.points(est_x)
    return np.asarray(np.linalg.norm(diff, axis=1), dtype=np.float64)


def _rotation_angles(R: Array) -> Array:
    cos = np.clip(0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    return np.asarray(np.arccos(cos), dtype=np.float64)


def rpe_errors(estimate: Poses, truth: Poses, delta: float, kind: str) -> tuple[Array, Array]:
    """Translation [m] and rotation [rad] RPE of every pair ``(i, j(i))`` (module docstring)."""
    n = len(truth)
    if kind == "distance":
        steps = np.linalg.norm(np.diff(truth.x, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(steps)])
        j = np.searchsorted(s, s + (delta - 1e-9), side="left")  # 1 nm: rounding of the sum
    elif kind == "time":
        stamps = truth.stamps_ns
        j = np.searchsorted(stamps, stamps + round(delta * 1e9), side="left")
    else:
        raise ValueError(f"RPE kind must be 'distance' or 'time', got {kind!r}")
    i = np.nonzero(j < n)[0]
    j = j[i]
    d_true = np.einsum("nji,nj->ni", truth.R[i], truth.x[j] - truth.x[i])
    d_est = np.einsum("nji,nj->ni", estimate.R[i], estimate.x[j] - estimate.x[i])
    trans = np.linalg.norm(d_est - d_true, axis=1)
    rel_true = np.matmul(np.swapaxes(truth.R[i], 1, 2), truth.R[j])
    rel_est = np.matmul(np.swapaxes(estimate.R[i], 1, 2), estimate.R[j])
    rot = _rotation_angles(np.matmul(np.swapaxes(rel_true, 1, 2), rel_est))
    return np.asarray(trans, dtype=np.float64), rot


def convergence_time(times: Array, values: Array, threshold: float) -> float | None:
    """The first time after which ``values`` stay below ``threshold``.

    ``None`` if the last value is not below it (NaN counts as not below).
    """
    v = np.asarray(values, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if len(v) == 0:
        return None
    above = np.nonzero(~(v < threshold))[0]
    if len(above) == 0:
        return float(t[0])
    k = int(above[-1]) + 1
    return float(t[k]) if k < len(v) else None


def aligned_errors(pairs: PosePairs, transform: Similarity) -> tuple[Array, Array]:
    """Inertial-frame errors after alignment: roll, pitch, yaw ``(N, 3)`` and ``x - S(x^)``.

    Attitude error ``R (R_S R^)^T = Rz(yaw) Ry(pitch) Rx(roll)`` (ROS convention).
    """
    R_E = np.matmul(pairs.truth.R, np.swapaxes(transform.rotations(pairs.estimate.R), 1, 2))
    pitch = np.arcsin(np.clip(-R_E[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(R_E[:, 2, 1], R_E[:, 2, 2])
    yaw = np.arctan2(R_E[:, 1, 0], R_E[:, 0, 0])
    position = pairs.truth.x - transform.points(pairs.estimate.x)
    return np.stack([roll, pitch, yaw], axis=1), np.asarray(position, dtype=np.float64)


def landmark_errors_over_time(run: RunData, transform: Similarity) -> tuple[Array, Array]:
    """``|p_i - S(p^_i(t_k))|`` of the estimated map snapshots: times ``(K,)``, ``(K, L)``.

    Columns follow the true map's ids; NaN where a landmark is not yet estimated.
    """
    maps, true = run.estimated_map, run.true_map
    if maps is None or true is None:
        return np.zeros(0), np.zeros((0, 0))
    index = {int(i): k for k, i in enumerate(maps.ids)}
    cols = [index.get(int(i), -1) for i in true.ids]
    out = np.full((len(maps.stamps_ns), len(true.ids)), np.nan)
    for c, k in enumerate(cols):
        if k >= 0:
            aligned = transform.points(maps.positions[:, k, :])
            out[:, c] = np.linalg.norm(true.positions[c] - aligned, axis=1)
    times = (maps.stamps_ns - run.start_ns).astype(np.float64) * 1e-9
    return times, out


def innovation_norms_per_frame(series: InnovationSeries) -> Array:
    """Mean innovation norm of each frame (NaN for a frame without innovation)."""
    return series.per_frame()[0]


# -- the whole evaluation -------------------------------------------------------------------


def _base_convergence(run: RunData, th: Thresholds) -> float | None:
    """When all base-space errors have converged (``None``: not, or no errors topic)."""
    e = run.errors
    if e is None or len(e.stamps_ns) == 0:
        return None
    t = (e.stamps_ns - run.start_ns).astype(np.float64) * 1e-9
    times = [
        convergence_time(t, e.reduced_attitude, th.reduced_attitude),
        convergence_time(t, e.body_velocity, th.body_velocity),
    ]
    if len(e.landmark_ids):
        times.append(convergence_time(t, e.max_landmark, th.landmark))
    return None if None in times else max(v for v in times if v is not None)


def _alignments(
    run: RunData, pairs: PosePairs, settings: EvaluationSettings, notes: list[str]
) -> tuple[dict[AlignmentMethod, Similarity], float]:
    t = (pairs.estimate.stamps_ns - run.start_ns).astype(np.float64) * 1e-9
    start: float | None
    if settings.align_from == "converged":
        start = _base_convergence(run, settings.thresholds)
        if start is None:
            notes.append("align_from converged: the errors have not converged; fitted on all")
            start = 0.0
    else:
        start = float(settings.align_from)
    fit = t >= start
    if not fit.any():
        notes.append(f"no pose pair after t = {start:g} s: alignment fitted on all pairs")
        start = 0.0
        fit[:] = True
    est, ref = pairs.estimate.take(fit), pairs.truth.take(fit)
    out: dict[AlignmentMethod, Similarity] = {}
    for method in AlignmentMethod:
        try:
            out[method] = align(method, est.R, est.x, ref.R, ref.x, run.info.gravity)
        except LogError as err:
            notes.append(f"{method.value} alignment: {err}")
    return out, start


def _final(run: RunData) -> dict[str, float]:
    e = run.errors
    if e is None or len(e.stamps_ns) == 0:
        return {}
    return {
        "time": float(e.stamps_ns[-1] - run.start_ns) * 1e-9,
        "reduced_attitude": float(e.reduced_attitude[-1]),
        "body_velocity": float(e.body_velocity[-1]),
        "max_landmark": float(e.max_landmark[-1]),
        "lyapunov": float(e.lyapunov[-1]),
        "roll": float(e.roll[-1]),
        "pitch": float(e.pitch[-1]),
        "yaw": float(e.yaw[-1]),
    }


def _convergence(
    run: RunData, pairs: PosePairs | None, chosen: Similarity | None, th: Thresholds
) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    e = run.errors
    if e is not None:
        t = (e.stamps_ns - run.start_ns).astype(np.float64) * 1e-9
        out["reduced_attitude"] = convergence_time(t, e.reduced_attitude, th.reduced_attitude)
        out["body_velocity"] = convergence_time(t, e.body_velocity, th.body_velocity)
        if len(e.landmark_ids):
            out["landmark"] = convergence_time(t, e.max_landmark, th.landmark)
    if pairs is not None and chosen is not None:
        t = (pairs.estimate.stamps_ns - run.start_ns).astype(np.float64) * 1e-9
        errs = ate_errors(pairs.estimate.x, pairs.truth.x, chosen)
        out["position"] = convergence_time(t, errs, th.position)
    if run.innovation is not None:
        t = (run.innovation.stamps_ns - run.start_ns).astype(np.float64) * 1e-9
        mean = innovation_norms_per_frame(run.innovation)
        keep = ~np.isnan(mean)
        out["innovation"] = convergence_time(t[keep], mean[keep], th.innovation)
    return out


def evaluate(run: RunData, settings: EvaluationSettings | None = None) -> Evaluation:
    """All metrics of ``run`` (module docstring); parts needing ground truth are empty
    without it."""
    settings = settings or EvaluationSettings()
    notes: list[str] = []
    pairs: PosePairs | None = None
    alignments: dict[AlignmentMethod, Similarity] = {}
    ate: dict[AlignmentMethod, Stats] = {}
    map_error: dict[AlignmentMethod, Stats] = {}
    rpe: list[RpeResult] = []
    if run.truth is not None:
        pairs = pair_poses(run.estimate, run.truth, settings.max_gap)
        if len(pairs) == 0:
            notes.append("no estimate within the ground truth's time span: no ATE")
            pairs = None
    align_start: float | None = None
    final_map = run.estimated_map.final() if run.estimated_map is not None else None
    if pairs is not None:
        alignments, align_start = _alignments(run, pairs, settings, notes)
        for method, s in alignments.items():
            stats = Stats.of(ate_errors(pairs.estimate.x, pairs.truth.x, s))
            if stats is not None:
                ate[method] = stats
            if final_map is not None and run.true_map is not None:
                _, p_est, p_true = final_map.matched(run.true_map)
                m = Stats.of(np.linalg.norm(p_true - s.points(p_est), axis=1))
                if m is not None:
                    map_error[method] = m
        for kind, deltas in (("distance", settings.rpe_distances), ("time", settings.rpe_times)):
            for delta in deltas:
                trans, rot = rpe_errors(pairs.estimate, pairs.truth, delta, kind)
                rpe.append(RpeResult(kind, delta, Stats.of(trans), Stats.of(rot)))
    smoothed_ate, smoothed_map, smoothed_fits = _smoothed(run, settings, align_start, notes)
    chosen = alignments.get(settings.alignment)
    innovation = Stats.of(run.innovation.norms) if run.innovation is not None else None
    if run.innovation is None:
        notes.append("no /lislam/innovation topic: no innovation statistics")
    return Evaluation(
        settings=settings,
        pairs=pairs,
        alignments=alignments,
        ate=ate,
        rpe=tuple(rpe),
        map_error=map_error,
        convergence=_convergence(run, pairs, chosen, settings.thresholds),
        final=_final(run),
        innovation=innovation,
        align_start=align_start,
        notes=tuple(notes),
        smoothed_ate=smoothed_ate,
        smoothed_map_error=smoothed_map,
        smoothed_alignment=smoothed_fits.get(settings.alignment),
        map_shape=map_shape(final_map, run.true_map, run.info.gravity),
        smoothed_map_shape=map_shape(run.smoothed_map, run.true_map, run.info.gravity),
    )


def map_shape(est: LandmarkSet | None, true: LandmarkSet | None, gravity: Gravity) -> Stats | None:
    """:func:`map_shape_errors` of the landmarks in both maps (``None`` without a map or a
    true map)."""
    if est is None or true is None:
        return None
    _, p_est, p_true = est.matched(true)
    errors = map_shape_errors(p_est, p_true, gravity)
    return None if errors is None else Stats.of(errors)


def map_shape_errors(p_est: Array, p_true: Array, gravity: Gravity) -> Array | None:
    """``|p_i - S(p^_i)|`` of matched landmarks (row by row), ``S`` the 4-DoF alignment of
    the map on itself (``None`` with fewer than two)."""
    if len(p_est) < 2:
        return None
    s = align_4dof(p_est, p_true, gravity)
    return np.asarray(np.linalg.norm(p_true - s.points(p_est), axis=1), dtype=np.float64)


def _smoothed(
    run: RunData, settings: EvaluationSettings, start: float | None, notes: list[str]
) -> tuple[
    dict[AlignmentMethod, Stats], dict[AlignmentMethod, Stats], dict[AlignmentMethod, Similarity]
]:
    """ATE, map error and alignments of the smoother's estimate, aligned as the
    observer's (its own fit, on the pairs from the observer's ``align_start`` on)."""
    ate: dict[AlignmentMethod, Stats] = {}
    maps: dict[AlignmentMethod, Stats] = {}
    fits: dict[AlignmentMethod, Similarity] = {}
    if run.smoothed is None or run.truth is None:
        return ate, maps, fits
    pairs = pair_poses(run.smoothed, run.truth, settings.max_gap)
    t = (pairs.estimate.stamps_ns - run.start_ns).astype(np.float64) * 1e-9
    fit = t >= (start or 0.0)
    if not fit.any():
        return ate, maps, fits
    est, ref = pairs.estimate.take(fit), pairs.truth.take(fit)
    for method in AlignmentMethod:
        try:
            s = align(method, est.R, est.x, ref.R, ref.x, run.info.gravity)
        except LogError as err:
            notes.append(f"smoother {method.value} alignment: {err}")
            continue
        fits[method] = s
        stats = Stats.of(ate_errors(pairs.estimate.x, pairs.truth.x, s))
        if stats is not None:
            ate[method] = stats
        if run.smoothed_map is not None and run.true_map is not None:
            _, p_est, p_true = run.smoothed_map.matched(run.true_map)
            m = Stats.of(np.linalg.norm(p_true - s.points(p_est), axis=1))
            if m is not None:
                maps[method] = m
    return ate, maps, fits
