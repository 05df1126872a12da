"""The development set's scores of a run (issue 15; ``../shared/peers.md``'s scoring).

From ``after`` seconds after the first estimate on, at the ground-truth stamps:

* **tilt**: RMS of the angle between the true and the estimated gravity direction in the
  body frame, ``angle(R^T d, R_hat^T d)``;
* **body velocity**: RMS of ``|R^T v - v_hat_body|``, the true velocity ``v`` by central
  differences of the true positions (stamps more than 2.5 median periods apart are a gap);
* **4-DoF ATE**: RMS position error after *one* least-squares rotation about gravity and
  translation over that whole span (``evaluation.alignment.align_4dof``).

Two more for the development set's special cases:

* **rest drift** [m/min]: over the longest span (at least ``min_rest`` s, after ``after``)
  where the truth is still (speed over 0.5 s windows below 2 cm/s and attitude rate below
  0.02 rad/s), ``|rot(dx_hat) - dx| / duration`` with ``rot`` the 4-DoF alignment's rotation;
* **map movement** [m]: RMS over the landmarks estimated before a blackout of how far each
  moved from the last map before the blackout to the final map.

And the **map error** [m]: RMS distance of the final map's landmarks from the true ones
after the trajectory's 4-DoF alignment (the same rotation and translation as the ATE);
the **map shape** [m]: the same after the map's own 4-DoF alignment. The first needs
the path to fix the alignment's yaw: a path that spans a few centimetres (a device
turned in place) fixes it only to about its position error over its extent, and a
landmark at range ``r`` then moves ``r`` times that angle (``docs/robustness.md``).

:func:`score_arrays` does the arithmetic on arrays; :func:`score_run` reads a run's output
(``/lislam/pose``, ``/lislam/odometry``, ``/lislam/landmarks`` and the IMU truth), or its
smoother's (``/lislam/smoothed/pose``, ``.../odometry``, ``.../landmarks``);
:func:`score_outputs` scores both from one reading (:func:`score_data`: of a run already read).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lislam_cli.errors import LogError
from lislam_cli.evaluation.alignment import align_4dof
from lislam_cli.evaluation.metrics import map_shape_errors
from lislam_cli.evaluation.output import LandmarkSet, MapSeries, Poses, RunData, read_run
from lislam_cli.logs.read import open_log
from lislam_cli.msgs.conversions import stamp_to_ns
from lislam_cli.msgs.topics import ODOMETRY_TOPIC, SMOOTHED_ODOMETRY_TOPIC
from lislam_cli.observer.gains import Gravity

__all__ = [
    "RunScore",
    "map_movement",
    "rest_spans",
    "score_arrays",
    "score_data",
    "score_outputs",
    "score_run",
    "truth_velocity",
]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

REST_SPEED = 0.02  # [m/s] the truth is still below this (over 0.5 s windows)
REST_RATE = 0.02  # [rad/s] and turning slower than this


@dataclass(frozen=True)
class RunScore:
    """The scores of one run (NaN where a score does not apply or the run is not finite)."""

    finite: bool
    tilt_deg: float
    body_velocity: float  # [m/s]
    ate_4dof: float  # [m]
    samples: int
    rest_drift: float = math.nan  # [m/min] over the longest rest
    rest_span: tuple[float, float] | None = None  # [s] after the first estimate
    map_movement: float = math.nan  # [m] RMS after the blackout
    map_error: float = math.nan  # [m] RMS of the final map after the 4-DoF alignment
    map_shape: float = math.nan  # [m] the same after the map's own 4-DoF alignment


def truth_velocity(stamps_ns: IntArray, x: Array) -> tuple[NDArray[np.bool_], Array]:
    """Central differences of the true positions; the mask says where they are defined
    (an interior sample whose neighbours are at most 2.5 median periods apart)."""
    n = len(stamps_ns)
    v = np.full((n, 3), np.nan)
    ok = np.zeros(n, dtype=bool)
    if n < 3:
        return ok, v
    t = stamps_ns.astype(np.float64) * 1e-9
    dt = np.diff(t)
    limit = 2.5 * float(np.median(dt))
    inner = (dt[:-1] <= limit) & (dt[1:] <= limit)
    v[1:-1] = (x[2:] - x[:-2]) / (t[2:] - t[:-2])[:, None]
    ok[1:-1] = inner
    return ok, v


def _tilt(R_true: Array, R_est: Array, gravity: Gravity) -> Array:
    a = np.einsum("nji,j->ni", R_true, gravity.d)
    b = np.einsum("nji,j->ni", R_est, gravity.d)
    cross = np.linalg.norm(np.cross(a, b), axis=1)
    return np.asarray(np.arctan2(cross, np.einsum("ni,ni->n", a, b)), dtype=np.float64)


def rest_spans(
    stamps_ns: IntArray, x: Array, R: Array, min_duration: float = 10.0
) -> list[tuple[int, int]]:
    """Index spans ``[i, j]`` where the truth is still for at least ``min_duration`` s."""
    n = len(stamps_ns)
    if n < 3:
        return []
    t = (stamps_ns - stamps_ns[0]) * 1e-9
    lo = np.searchsorted(t, t - 0.25)
    hi = np.minimum(np.searchsorted(t, t + 0.25, side="right") - 1, n - 1)
    span = np.maximum(t[hi] - t[lo], 1e-9)
    speed = np.linalg.norm(x[hi] - x[lo], axis=1) / span
    turn = np.einsum("nji,njk->nik", R[lo], R[hi])
    angle = np.arccos(np.clip((np.trace(turn, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    still = (speed < REST_SPEED) & (angle / span < REST_RATE) & (hi > lo)
    spans: list[tuple[int, int]] = []
    k = 0
    while k < n:
        if not still[k]:
            k += 1
            continue
        j = k
        while j + 1 < n and still[j + 1]:
            j += 1
        if t[j] - t[k] >= min_duration:
            spans.append((k, j))
        k = j + 1
    return spans


def map_movement(maps: MapSeries, before_ns: int) -> float:
    """RMS displacement [m] from the last map before ``before_ns`` to the final map of the
    landmarks in both (NaN when there is no map before)."""
    earlier = np.flatnonzero(maps.stamps_ns < before_ns)
    if len(earlier) == 0:
        return math.nan
    a, b = maps.positions[earlier[-1]], maps.positions[-1]
    both = ~np.isnan(a[:, 0]) & ~np.isnan(b[:, 0])
    if not np.any(both):
        return math.nan
    return float(np.sqrt(np.mean(np.sum((b[both] - a[both]) ** 2, axis=1))))


def score_arrays(
    t: Array,
    R_true: Array,
    x_true: Array,
    v_true: Array,
    R_est: Array,
    x_est: Array,
    v_body_est: Array,
    gravity: Gravity,
    after: float = 10.0,
    min_rest: float = 10.0,
    maps: tuple[Array, Array] | None = None,
) -> RunScore:
    """The scores from time ``after`` on of an estimate at the truth's times ``t`` [s from
    the first estimate]; samples whose true velocity is NaN are left out of the velocity.
    ``maps``: the final estimated and the true positions of the same landmarks (row by row),
    for the map error."""
    finite = bool(np.all(np.isfinite(R_est)) and np.all(np.isfinite(x_est)))
    finite &= bool(np.all(np.isfinite(v_body_est)))
    sel = t >= after
    n = int(sel.sum())
    if not finite or n < 2:
        return RunScore(finite, math.nan, math.nan, math.nan, n)
    tilt = _tilt(R_true[sel], R_est[sel], gravity)
    v_body = np.einsum("nji,nj->ni", R_true[sel], v_true[sel])
    dv = np.linalg.norm(v_body - v_body_est[sel], axis=1)
    dv = dv[np.isfinite(dv)]
    tf = align_4dof(x_est[sel], x_true[sel], gravity)
    ate = float(np.sqrt(np.mean(np.sum((x_true[sel] - tf.points(x_est[sel])) ** 2, axis=1))))
    drift, span = math.nan, None
    idx = np.flatnonzero(sel)
    stamps = np.round(t[sel] * 1e9).astype(np.int64)
    rests = rest_spans(stamps, x_true[sel], R_true[sel], min_rest)
    if rests:
        i, j = max(rests, key=lambda s: t[idx[s[1]]] - t[idx[s[0]]])
        i, j = idx[i], idx[j]
        moved = tf.rotation @ (x_est[j] - x_est[i]) - (x_true[j] - x_true[i])
        drift = float(np.linalg.norm(moved)) / ((t[j] - t[i]) / 60.0)
        span = (float(t[i]), float(t[j]))
    map_error = map_shape = math.nan
    if maps is not None and len(maps[0]) > 0:
        err = tf.points(maps[0]) - maps[1]
        map_error = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
        shape = map_shape_errors(maps[0], maps[1], gravity)
        map_shape = math.nan if shape is None else float(np.sqrt(np.mean(shape**2)))
    return RunScore(
        finite=True,
        tilt_deg=math.degrees(float(np.sqrt(np.mean(tilt**2)))),
        body_velocity=float(np.sqrt(np.mean(dv**2))) if len(dv) else math.nan,
        ate_4dof=ate,
        samples=n,
        rest_drift=drift,
        rest_span=span,
        map_error=map_error,
        map_shape=map_shape,
    )


def _body_velocities(path: Path, topic: str = ODOMETRY_TOPIC) -> tuple[IntArray, Array]:
    """Stamps and body-frame linear velocities of an odometry topic of a run output."""
    stamps: list[int] = []
    rows: list[tuple[float, float, float]] = []
    with open_log(path) as reader:
        if topic not in reader.topics():
            raise LogError(f"{path}: no {topic} (not a lislam run output?)")
        for raw in reader.messages([topic]):
            lin = raw.msg.twist.twist.linear
            stamps.append(stamp_to_ns(raw.msg.header.stamp))
            rows.append((float(lin.x), float(lin.y), float(lin.z)))
    order = np.argsort(np.array(stamps, dtype=np.int64), kind="stable")
    return (
        np.array(stamps, dtype=np.int64)[order],
        np.array(rows, dtype=np.float64).reshape(-1, 3)[order],
    )


def _matched(est: LandmarkSet | None, true: LandmarkSet | None) -> tuple[Array, Array] | None:
    if est is None or true is None:
        return None
    _, a, b = est.matched(true)
    return a, b


def _score(
    run: RunData,
    poses: Poses,
    odometry: str,
    est_map: LandmarkSet | None,
    after: float,
    blackout: tuple[float, float] | None,
    min_rest: float,
    shift_ns: int = 0,
) -> RunScore:
    if run.truth is None:
        raise LogError(f"{run.path}: no ground truth to score against")
    truth: Poses = run.truth
    gap = int(0.1e9)
    ok, est = poses.interpolate(truth.stamps_ns - shift_ns, gap)
    vt_ok, v_true = truth_velocity(truth.stamps_ns, truth.x)
    v_true = np.where(vt_ok[:, None], v_true, np.nan)
    stamps_v, v_body = _body_velocities(run.path, odometry)
    t_ok = truth.stamps_ns[ok]
    at, own = (t_ok - shift_ns).astype(np.float64), stamps_v.astype(np.float64)
    vb = np.stack([np.interp(at, own, v_body[:, k]) for k in range(3)], axis=1)
    t = np.asarray((t_ok - run.start_ns) * 1e-9, dtype=np.float64)
    score = score_arrays(
        t, truth.R[ok], truth.x[ok], v_true[ok], est.R, est.x, vb, run.info.gravity, after,
        min_rest, _matched(est_map, run.true_map),
    )  # fmt: skip
    maps = run.estimated_map if odometry == ODOMETRY_TOPIC else None
    if blackout is not None and maps is not None and score.finite:
        before = run.start_ns + round(blackout[0] * 1e9)
        score = dataclasses.replace(score, map_movement=map_movement(maps, before))
    return score


def score_outputs(
    path: Path,
    after: float = 10.0,
    blackout: tuple[float, float] | None = None,
    min_rest: float = 10.0,
    time_shift: float = 0.0,
) -> dict[str, RunScore]:
    """The scores of a ``lislam run`` output with ground truth: ``"estimate"`` (the
    estimator's) and, when the run has the smoother's output, ``"smoothed"``.
    ``blackout``: its span in seconds after the first estimate, for the map movement (of
    the estimate only: the smoother writes one, final, map). ``time_shift`` [s]: added to
    the estimates' stamps before they meet the truth's (a truth on another clock than the
    IMU's; 0: the log's stamps as they are)."""
    return score_data(read_run(Path(path)), after, blackout, min_rest, time_shift)


def score_data(
    run: RunData,
    after: float = 10.0,
    blackout: tuple[float, float] | None = None,
    min_rest: float = 10.0,
    time_shift: float = 0.0,
) -> dict[str, RunScore]:
    """:func:`score_outputs` of an output already read (``read_run``): several shifts of
    one run without reading it again."""
    final = run.estimated_map.final() if run.estimated_map is not None else None
    shift = round(time_shift * 1e9)
    out = {
        "estimate": _score(
            run, run.estimate, ODOMETRY_TOPIC, final, after, blackout, min_rest, shift
        )
    }
    if run.smoothed is not None:
        out["smoothed"] = _score(
            run, run.smoothed, SMOOTHED_ODOMETRY_TOPIC, run.smoothed_map, after, None, min_rest,
            shift,
        )  # fmt: skip
    return out


def score_run(
    path: Path,
    after: float = 10.0,
    blackout: tuple[float, float] | None = None,
    min_rest: float = 10.0,
    smoothed: bool = False,
    time_shift: float = 0.0,
) -> RunScore:
    """The scores of a ``lislam run`` output with ground truth (``blackout``: its span in
    seconds after the first estimate, for the map movement); ``smoothed``: of the
    smoother's output (a ``LogError`` when the run has none); ``time_shift``: as
    :func:`score_outputs`."""
    scores = score_outputs(path, after, blackout, min_rest, time_shift)
    key = "smoothed" if smoothed else "estimate"
    if key not in scores:
        raise LogError(f"{path}: no smoothed output (/lislam/smoothed/pose) to score")
    return scores[key]
