"""``handover.start: log``: the filter the hand-over starts, started at the log's first IMU
sample from the hand-over's estimate carried back (``docs/inekf.md``, "The hand-over").

lislam runs logs offline, so the filter need not start where the hand-over test passes.
A first pass (:class:`RewindRun`) runs the observer with the test (``run.handover``) until
it hands over at ``k*`` and records the inputs up to there. :func:`carry_back` turns the
observer's estimate at ``k*`` into one at the first IMU sample ``t0``:

* attitude: ``R(k*)`` carried back by the gyro, corrected by the bias estimate at
  ``k*`` (the input held from each sample's stamp to the next, as in the run);
* biases and map: those at ``k*``, the map only its landmarks whose innovations passed
  the test (the others, seen only during the observer's transient, are mapped again);
* position and velocity: each frame's position from the map (the median of
  ``p - R y`` over its mapped detections, ``smoother.guess.map_fit``), and the
  least-squares ``x(t0), v(t0)`` of ``x_f = x(t0) + v(t0) tau_f + D_f`` over the first
  frames, ``D_f`` the dead reckoning from rest (the carried-back attitude, the
  accelerometer minus its bias, gravity). The frames used span ``window`` seconds from
  the first one with mapped detections (at least two frames): the run passes
  ``run.handover.min_age``, the time over which an attitude error at the hand-over's
  level moves a position by the test's standard deviation.

The run proper then starts the filter at ``t0`` with that estimate and the hand-over's
covariance and runs it over the whole log. The test still decides when the observer's
estimate is good enough (a probability and degrees of freedom, no time).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.inekf.blocks import InekfStart
from lislam_cli.inekf.filter import InekfState
from lislam_cli.observer.blocks import Block
from lislam_cli.observer.reference import held_flow
from lislam_cli.run.handover import HandoverBlockEstimator
from lislam_cli.run.reorder import Released
from lislam_cli.smoother.guess import map_fit

__all__ = ["RewindDone", "RewindRun", "attitudes", "carry_back"]

Array = NDArray[np.float64]
Ints = NDArray[np.int64]

_NO_QUERIES = np.zeros(0, dtype=np.int64)


class RewindDone(Exception):  # noqa: N818 - control flow, not an error
    """Raised by :class:`RewindRun` once the observer has handed over (the reading stops)."""


class RewindRun:
    """A block sink for the reading pipeline (``run.read.Feed``): the observer with the
    hand-over test over the released blocks, their IMU samples and frames recorded;
    raises :class:`RewindDone` at the hand-over."""

    def __init__(self, estimator: HandoverBlockEstimator, window: float) -> None:
        self.estimator = estimator
        self.window = window
        self._stamps: list[Ints] = []
        self._imu: list[Array] = []
        self._frames: list[LandmarkFrame] = []

    def process(self, block: Released) -> None:
        frames = tuple(f for _, f in block.frames)
        g = block.imu_values
        self.estimator.run(Block.merge(block.imu_stamps, g[:, :3], g[:, 3:], _NO_QUERIES, frames))
        self._stamps.append(np.asarray(block.imu_stamps, dtype=np.int64))
        self._imu.append(np.asarray(g, dtype=np.float64).reshape(-1, 6))
        self._frames.extend(frames)
        if self.estimator.handed is not None:
            raise RewindDone

    def start(self) -> InekfStart | None:
        """The filter's start at the first IMU sample (None: the test never passed)."""
        handed = self.estimator.handed
        if handed is None or not self._stamps:
            return None
        stamps = np.concatenate(self._stamps)
        imu = np.concatenate(self._imu)
        g = self.estimator.inekf_settings.gravity.vector
        frames = tuple(self._frames)
        return carry_back(handed, stamps, imu, frames, g, self.window, self.estimator.verified)


def attitudes(R_end: Array, end_ns: int, stamps: Ints, gyro: Array, b_g: Array) -> Array:
    """The attitude at each IMU stamp (all ``<= end_ns``) that the bias-corrected gyro,
    held from each stamp to the next (the last to ``end_ns``), carries to ``R_end``."""
    h = np.diff(np.append(stamps, end_ns)) * 1e-9
    steps = so3.exp_many((np.asarray(gyro, dtype=np.float64) - b_g) * h[:, None])
    out = np.empty((len(stamps), 3, 3))
    R = np.asarray(R_end, dtype=np.float64)
    for j in range(len(stamps) - 1, -1, -1):
        R = R @ steps[j].T
        out[j] = R
    return out


def _dead_reckoning(
    R: Array, stamps: Ints, imu: Array, b: Array, g: Array, at: Ints
) -> tuple[Array, Array]:
    """Attitude and position at the stamps ``at`` (each ``>= stamps[0]``) from rest at
    the origin at ``stamps[0]``: the exact flow of the held, bias-corrected input with
    the attitudes ``R`` at the IMU stamps."""
    w = imu[:, :3] - b[:3]
    a = imu[:, 3:] - b[3:]
    k = len(stamps)
    h = np.diff(stamps) * 1e-9
    v, x = np.zeros((k, 3)), np.zeros((k, 3))
    for j in range(k - 1):
        _, v[j + 1], x[j + 1] = held_flow(R[j], v[j], x[j], w[j], a[j], float(h[j]), g)
    out_R, out_x = np.empty((len(at), 3, 3)), np.empty((len(at), 3))
    for i, t in enumerate(at.tolist()):
        j = int(np.searchsorted(stamps, t, side="right")) - 1
        s = (t - int(stamps[j])) * 1e-9
        out_R[i], _, out_x[i] = held_flow(R[j], v[j], x[j], w[j], a[j], s, g)
    return out_R, out_x


def carry_back(
    handed: InekfStart,
    stamps: Ints,
    imu: Array,
    frames: tuple[LandmarkFrame, ...],
    g: Array,
    window: float,
    verified: frozenset[int] | None = None,
) -> InekfStart:
    """The hand-over's start ``handed`` (at ``k*``) carried back to the last IMU sample at
    or before the first frame that saw two verified landmarks (module docstring):
    ``imu`` (k, 6) the gyro and accelerometer at ``stamps``, ``frames`` the landmark
    frames up to ``k*``; the covariance is the hand-over's. Positions come from
    the ``verified`` landmarks only (None: every mapped one): those whose innovations
    passed the test (a landmark seen only during the observer's transient is where the
    observer put it then)."""
    s = handed.state
    end = s.stamp_ns
    keep = stamps <= end
    stamps, imu = stamps[keep], imu[keep]
    t0 = int(stamps[0])
    b = np.concatenate([s.b_g, s.b_a])
    R = attitudes(s.R, end, stamps, imu[:, :3], s.b_g)
    rows = {
        int(i): j for j, i in enumerate(s.ids.tolist()) if verified is None or int(i) in verified
    }
    used = [f for f in frames if t0 <= f.stamp_ns <= end]
    fits: list[tuple[int, Array, Array]] = []  # (stamp, detections, their map points)
    for f in used:
        mapped = [j for j, i in enumerate(f.ids.tolist()) if int(i) in rows]
        if len(mapped) >= 2 or (mapped and not fits):
            y = np.asarray(f.positions, dtype=np.float64).reshape(-1, 3)[mapped]
            p = s.p[[rows[int(f.ids[j])] for j in mapped]]
            fits.append((f.stamp_ns, y, p))
    if not fits:  # the test passed, so a frame had mapped detections; defensive
        state = _only(replace(s, stamp_ns=t0, R=R[0]), set(rows))
        return InekfStart(state, np.zeros(6), t0, 0.0)
    first = fits[0][0]
    chosen = [f for f in fits if (f[0] - first) * 1e-9 <= window]
    if len(chosen) < 2:
        chosen = fits[:2]
    # the start: the last IMU sample at or before the first frame with verified landmarks
    js = max(int(np.searchsorted(stamps, first, side="right")) - 1, 0)
    stamps, imu, R, t0 = stamps[js:], imu[js:], R[js:], int(stamps[js])
    at = np.array([f[0] for f in chosen], dtype=np.int64)
    R_f, D = _dead_reckoning(R, stamps, imu, b, g, at)
    x_f = np.array([map_fit(Rf, y, p)[0] for Rf, (_, y, p) in zip(R_f, chosen, strict=True)])
    tau = (at - t0) * 1e-9
    if len(chosen) >= 2 and np.ptp(tau) > 0.0:
        A = np.stack([np.ones_like(tau), tau], axis=1)
        sol = np.linalg.lstsq(A, x_f - D, rcond=None)[0]
        x0, v0 = sol[0], sol[1]
    else:  # one frame: at rest at t0
        x0, v0 = (x_f - D)[0], np.zeros(3)
    state = replace(s, stamp_ns=t0, R=so3.project(R[0]), v=v0, x=x0)
    return InekfStart(_only(state, set(rows)), np.zeros(6), t0, 0.0)


def _only(s: InekfState, ids: set[int]) -> InekfState:
    """``s`` with only the landmarks ``ids`` (the others are mapped again when seen)."""
    keep = np.array([int(i) in ids for i in s.ids.tolist()], dtype=np.bool_)
    rows = np.concatenate([np.ones(s.base, dtype=np.bool_), np.repeat(keep, 3)])
    return replace(s, ids=s.ids[keep].copy(), p=s.p[keep].copy(), P=s.P[np.ix_(rows, rows)].copy())
