"""Run the estimator over an in-memory event stream with ground truth, and score it.

For simulations and semi-real logs (``simulate``, ``sim.euroc``): no files, the same
estimator and the same errors as ``lislam run``. Used by the benchmarks and the tests of
the robustness claims (``docs/robustness.md``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.events import (
    Event,
    GroundTruthPose,
    GroundTruthVelocity,
    ImuSample,
    LandmarkFrame,
    LandmarkMap,
    TruthState,
)
from lislam_cli.errors import ObserverError
from lislam_cli.evaluation.alignment import align_4dof
from lislam_cli.evaluation.instant import instant_errors
from lislam_cli.evaluation.instant_batch import MapSnapshots, block_errors
from lislam_cli.inekf.filter import HandoverSettings, InekfSettings
from lislam_cli.inekf.star import StarSettings
from lislam_cli.observer.blocks import Block, BlockEstimator, NonFiniteEstimateError
from lislam_cli.observer.estimator import Estimator
from lislam_cli.observer.gains import Gravity
from lislam_cli.observer.initial import InitialEstimate
from lislam_cli.observer.reference import LandmarkInit, ObserverSettings
from lislam_cli.run import prepass
from lislam_cli.run.blocks import AnyBlockEstimator, make_estimator
from lislam_cli.run.handover import HandoverBlockEstimator

__all__ = ["Replay", "Scores", "replay"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Scores:
    """RMS errors from ``t_eval`` on (seconds after the first ground truth)."""

    finite: bool
    tilt_deg: float  # reduced attitude error
    body_velocity: float  # [m/s]
    landmark: float  # [m] relative landmark errors, every estimated landmark
    position_4dof: float  # [m] after the 4-DoF alignment over the scored span
    seconds_per_imu: float


@dataclass(frozen=True)
class Replay:
    """Per ground-truth stamp: time [s], errors, estimated and true positions."""

    t: Array
    tilt: Array  # [rad]
    body_velocity: Array
    landmark_rms: Array
    landmark_max: Array
    estimate_x: Array  # (n, 3)
    truth_x: Array
    seconds_per_imu: float
    gravity: Gravity
    notes: tuple[str, ...] = ()  # what the estimator said (``observer+inekf``: its hand-overs)

    def converged_at(self, threshold: float, window: float = 1.0) -> float | None:
        """First ``t`` where the tilt RMS over ``[t, t + window]`` is below ``threshold``
        [rad] and stays so: the RMS from ``t`` to the end is below it too (a noisy
        estimate dips under a threshold long before it has converged)."""
        tilt2 = self.tilt**2
        for k in range(len(self.t)):
            sel = (self.t >= self.t[k]) & (self.t < self.t[k] + window)
            if np.sqrt(np.mean(tilt2[sel])) < threshold:
                if np.sqrt(np.mean(tilt2[k:])) < threshold:
                    return float(self.t[k])
                return None
        return None

    def scores(self, t_eval: float = 10.0) -> Scores:
        sel = self.t >= t_eval
        finite = bool(
            np.all(np.isfinite(self.tilt))
            and np.all(np.isfinite(self.estimate_x))
            and np.all(np.isfinite(self.landmark_rms))
        )
        if not finite or not np.any(sel):
            nan = math.nan
            return Scores(finite, nan, nan, nan, nan, self.seconds_per_imu)
        est, ref = self.estimate_x[sel], self.truth_x[sel]
        tf = align_4dof(est, ref, self.gravity)
        pos = float(np.sqrt(np.mean(np.sum((ref - tf.points(est)) ** 2, axis=1))))
        return Scores(
            finite=True,
            tilt_deg=math.degrees(float(np.sqrt(np.mean(self.tilt[sel] ** 2)))),
            body_velocity=float(np.sqrt(np.mean(self.body_velocity[sel] ** 2))),
            landmark=float(np.sqrt(np.mean(self.landmark_rms[sel] ** 2))),
            position_4dof=pos,
            seconds_per_imu=self.seconds_per_imu,
        )


def replay(
    events: Iterable[Event],
    true_map: LandmarkMap,
    observer: ObserverSettings,
    initial: InitialEstimate,
    backend: str = "auto",
    estimator: str = "observer",
    inekf: InekfSettings | None = None,
    handover: HandoverSettings | None = None,
) -> Replay:
    """Feed ``events`` (landmark frames in the IMU frame, stamp order) to an estimator.

    Errors are taken at every ground-truth stamp that has both a pose and a velocity.
    A non-finite estimate stops the replay (the scores say ``finite=False``). The
    ``backend`` is ``observer.blocks``'s: the whole stream in one compiled block (``auto``,
    ``numba``), or the reference ``Estimator`` one event at a time (``numpy``); the same
    errors to rounding. With ``observer.prepass`` the biases are first estimated over
    the log's beginning, as ``lislam run`` does (``run/prepass.py``); ``seconds_per_imu``
    includes that time. ``estimator="inekf"`` replays the invariant-EKF baseline instead
    (``inekf``: its noise model, default ``InekfSettings()``; gravity the observer's; no
    prepass), as ``estimator: inekf`` in a run's configuration; ``"observer+inekf"`` the
    hand-over (``run.handover``; ``handover``: its settings; the observer's prepass as
    the observer's), its hand-overs in ``notes``; ``"information"`` the observer with
    gains from information (``observer.gains: information``: the same hand-over, to
    ``inekf.star``'s filter).
    """
    events = list(events)
    if estimator == "inekf":
        est = make_estimator("inekf", observer, inekf or InekfSettings(), initial, backend)
        try:
            return _replay_block(events, true_map, observer, est)
        except NonFiniteEstimateError:
            nan = np.full(1, np.nan)
            return Replay(nan, nan, nan, nan, nan, np.full((1, 3), np.nan),
                          np.zeros((1, 3)), math.nan, observer.gravity)  # fmt: skip
    if estimator not in ("observer", "observer+inekf", "information"):
        raise ObserverError(
            f"unknown estimator {estimator!r} (observer, inekf, observer+inekf or information)"
        )
    spent = 0.0
    if prepass.enabled(observer):
        tic = time.perf_counter()
        result = _prepass(events, observer, initial, backend)
        spent = time.perf_counter() - tic
        observer, initial = prepass.second_pass(observer, initial, result)
    n_imu = max(sum(isinstance(e, ImuSample) for e in events), 1)
    if estimator in ("observer+inekf", "information"):
        inekf = inekf or InekfSettings()
        info = StarSettings(inekf) if estimator == "information" else None
        hand = HandoverBlockEstimator(observer, inekf, handover or HandoverSettings(), initial,
                                      backend, info)  # fmt: skip
        run = _replay_block(events, true_map, observer, hand)
        notes = tuple(e.describe() for e in hand.events)
        return replace(run, seconds_per_imu=run.seconds_per_imu + spent / n_imu, notes=notes)
    run = _replay(events, true_map, observer, initial, backend)
    return replace(run, seconds_per_imu=run.seconds_per_imu + spent / n_imu)


def _imu_and_frames(events: list[Event]) -> tuple[list[ImuSample], tuple[LandmarkFrame, ...]]:
    imu = [e for e in events if isinstance(e, ImuSample)]
    return imu, tuple(e for e in events if isinstance(e, LandmarkFrame))


def _prepass(
    events: list[Event], observer: ObserverSettings, initial: InitialEstimate, backend: str
) -> prepass.PrepassResult:
    """``run.prepass.PrepassEstimator`` over the events, as ``lislam run``'s prepass."""
    imu, frames = _imu_and_frames(events)
    est = prepass.PrepassEstimator(observer, initial, backend)
    values = np.array([[*e.gyro, *e.accel] for e in imu], dtype=np.float64).reshape(-1, 6)
    try:
        est.feed(np.array([e.stamp_ns for e in imu], dtype=np.int64), values, frames)
    except NonFiniteEstimateError:  # the replay proper reports it
        return prepass.PrepassResult((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0)
    return est.result()


def _replay(
    events: list[Event],
    true_map: LandmarkMap,
    observer: ObserverSettings,
    initial: InitialEstimate,
    backend: str,
) -> Replay:
    if backend != "numpy":
        try:
            est = BlockEstimator(observer, initial, backend)
            return _replay_block(events, true_map, observer, est)
        except NonFiniteEstimateError:
            pass  # the reference says where it stopped
    return _replay_reference(events, true_map, observer, initial)


def _replay_block(
    events: list[Event],
    true_map: LandmarkMap,
    observer: ObserverSettings,
    est: AnyBlockEstimator,
) -> Replay:
    imu, frames = _imu_and_frames(events)
    truths: list[tuple[int, GroundTruthPose, Array]] = []
    pose: GroundTruthPose | None = None
    for ev in events:
        if isinstance(ev, GroundTruthPose):
            pose = ev
        elif (
            isinstance(ev, GroundTruthVelocity)
            and pose is not None
            and pose.stamp_ns == ev.stamp_ns
        ):
            truths.append((ev.stamp_ns, pose, ev.velocity))
    block = Block.merge(
        np.array([e.stamp_ns for e in imu], dtype=np.int64),
        np.array([e.gyro for e in imu], dtype=np.float64).reshape(-1, 3),
        np.array([e.accel for e in imu], dtype=np.float64).reshape(-1, 3),
        np.array([t[0] for t in truths], dtype=np.int64),
        frames,
    )
    tic = time.perf_counter()
    result = est.run(block)
    spent = time.perf_counter() - tic
    sel = np.flatnonzero(result.query_valid)
    t_R = np.array([truths[j][1].rotation for j in sel]).reshape(-1, 3, 3)
    t_x = np.array([truths[j][1].position for j in sel]).reshape(-1, 3)
    t_v = np.array([truths[j][2] for j in sel]).reshape(-1, 3)
    zero_init = observer.landmark_init is LandmarkInit.ZERO
    est_p, mask = MapSnapshots(result, true_map.ids, zero_init).at(sel)
    x = result.query_x[sel]
    e = block_errors(
        t_R, t_v, t_x, result.query_R[sel], result.query_v[sel], x, true_map.positions,
        est_p, mask, observer,
    )  # fmt: skip
    count = mask.sum(axis=1)
    sq = np.where(mask, e.landmark**2, 0.0).sum(axis=1)
    rms = np.sqrt(np.divide(sq, count, out=np.zeros_like(sq), where=count > 0))
    stamps = block.query_stamps[sel]
    t = (stamps - stamps[0]) * 1e-9 if len(stamps) else np.zeros(0)
    return Replay(
        t=t,
        tilt=e.reduced_attitude,
        body_velocity=e.body_velocity,
        landmark_rms=rms,
        landmark_max=np.where(mask, e.landmark, 0.0).max(axis=1, initial=0.0),
        estimate_x=x,
        truth_x=t_x,
        seconds_per_imu=spent / max(len(imu), 1),
        gravity=observer.gravity,
    )


def _replay_reference(
    events: list[Event],
    true_map: LandmarkMap,
    observer: ObserverSettings,
    initial: InitialEstimate,
) -> Replay:
    est = Estimator(observer, initial)
    pose: GroundTruthPose | None = None
    rows: list[tuple[float, ...]] = []
    xs: list[Array] = []
    truths: list[Array] = []
    t0: int | None = None
    spent = 0.0
    n_imu = 0
    for ev in events:
        if isinstance(ev, ImuSample):
            tic = time.perf_counter()
            est.on_imu(ev)
            spent += time.perf_counter() - tic
            n_imu += 1
        elif isinstance(ev, LandmarkFrame):
            tic = time.perf_counter()
            est.on_frame(ev)
            spent += time.perf_counter() - tic
        elif isinstance(ev, GroundTruthPose):
            pose = ev
        elif pose is not None and pose.stamp_ns == ev.stamp_ns and est.started:
            if ev.stamp_ns < est.state.stamp_ns:
                continue
            state = est.state_at(ev.stamp_ns)
            truth = TruthState(ev.stamp_ns, pose.rotation, ev.velocity, pose.position)
            e = instant_errors(truth, state, true_map, observer)
            t0 = ev.stamp_ns if t0 is None else t0
            lm = e.landmark_errors
            rms = float(np.sqrt(np.mean(lm**2))) if len(lm) else 0.0
            rows.append(
                (
                    (ev.stamp_ns - t0) * 1e-9,
                    e.reduced_attitude,
                    e.body_velocity,
                    rms,
                    e.max_landmark,
                )
            )
            xs.append(state.x)
            truths.append(pose.position)
            if not np.all(np.isfinite(state.x)):
                break
    data = np.array(rows, dtype=np.float64).reshape(-1, 5)
    return Replay(
        t=data[:, 0],
        tilt=data[:, 1],
        body_velocity=data[:, 2],
        landmark_rms=data[:, 3],
        landmark_max=data[:, 4],
        estimate_x=np.array(xs, dtype=np.float64).reshape(-1, 3),
        truth_x=np.array(truths, dtype=np.float64).reshape(-1, 3),
        seconds_per_imu=spent / max(n_imu, 1),
        gravity=observer.gravity,
    )
