"""The offline batch smoother: the whole log in one Levenberg-Marquardt solve (a long log
in overlapping segments, ``smoother.segments``), started from the observer's estimate
(``docs/smoother.md``).

With the time offset estimated, the graph (the first segment's) is solved at several
offsets of the detection stamps (the keyframes moved, each solve started from the best so
far) and the offset of least cost found by successive parabolas (``time_offset_solves``).
The camera-IMU rotation and translation are a variable of the graph (``smoother.graph``;
one solve in ``smoother.lm``). The result holds the keyframe
states, the state at every IMU stamp from the first keyframe on (preintegrated from the
keyframe before it), the map and the calibration with its standard deviations.
"""

from __future__ import annotations

import importlib.util
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lislam_cli.config.smoother import SmootherSettings
from lislam_cli.errors import LislamError
from lislam_cli.smoother.fit import Fit, Ratios, ratios
from lislam_cli.smoother.problem import SmootherInput, midpoints
from lislam_cli.smoother.segments import Span, spans
from lislam_cli.smoother.significance import decide_rotation

__all__ = ["Calibration", "SmoothResult", "SmootherError", "available", "smooth"]

Array = NDArray[np.float64]
Ints = NDArray[np.int64]

log = logging.getLogger(__name__)

_OFFSET_DONE_NS = 100_000.0  # [ns] the offset search's coarsest end (see _search_offset)


class SmootherError(LislamError):
    """The smoother cannot run (no gtsam, too little data)."""


def available() -> bool:
    """Whether gtsam (the ``smooth`` extra) can be imported."""
    return importlib.util.find_spec("gtsam") is not None


@dataclass(frozen=True)
class Calibration:
    """The camera-IMU calibration the smoother used or found.

    ``rotation`` corrects the configured extrinsic: a detection ``y`` (IMU frame) becomes
    ``rotation @ y``. ``time_offset`` [s] is added to the detections' stamps (beyond
    ``detections.time_offset``). Sigmas are marginal standard deviations given the rest
    of the solution (NaN when not estimated).
    """

    rotation: Array
    rotation_sigma: Array  # (3,) [rad] about the IMU axes
    time_offset: float
    time_offset_sigma: float
    rotation_estimated: bool
    time_offset_estimated: bool
    translation: Array = field(default_factory=lambda: np.zeros(3))  # [m] IMU frame
    translation_sigma: Array = field(default_factory=lambda: np.full(3, np.nan))
    translation_estimated: bool = False
    #: the rotation's significance test (``smoother.significance``): its statistic (NaN
    #: when not tested) and the correction it saw (held at the identity when not significant)
    rotation_statistic: float = math.nan
    rotation_tested: Array = field(default_factory=lambda: np.eye(3))

    @property
    def angle(self) -> float:
        """The rotation's angle [rad]."""
        return _angle(self.rotation)

    @property
    def tested_angle(self) -> float:
        """The angle [rad] of the correction the significance test saw."""
        return _angle(self.rotation_tested)


def _angle(R: Array) -> float:
    c = (float(np.trace(R)) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c)))


@dataclass(frozen=True, eq=False)
class SmoothResult:
    """The smoothed estimate, or why there is none (``converged`` False)."""

    converged: bool
    reason: str  # why not (empty when converged)
    iterations: int  # LM iterations of the last solve
    initial_cost: float
    final_cost: float
    solves: int
    detections: int
    key_stamps: Ints  # keyframes (the detections' stamps plus the time offset)
    key_R: Array
    key_v: Array
    key_x: Array
    key_gyro_bias: Array
    key_accel_bias: Array
    map_ids: Ints
    map_p: Array
    imu_stamps: Ints  # every IMU stamp from the first keyframe on
    R: Array
    v: Array
    x: Array
    omega: Array  # bias-corrected gyro, body frame
    calibration: Calibration
    rests: int = 0  # rests held still (``smoother.rest``)
    rest_seconds: float = 0.0  # their total duration
    fit: Fit = field(default_factory=Fit)  # the residuals against the noise model


def _failed(f: Any, data: SmootherInput) -> SmoothResult:
    """No result: ``f`` a reason or an ``lm.Failure``."""
    if isinstance(f, str):
        reason, it, c0, c1 = f, 0, math.nan, math.nan
    else:
        reason, it, c0, c1 = f.reason, f.iterations, f.initial_cost, f.final_cost
    z3, z33, zi = np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0, np.int64)
    cal = Calibration(np.eye(3), np.full(3, np.nan), 0.0, math.nan, False, False)
    return SmoothResult(False, reason, it, c0, c1, 0, len(data.det_ids), zi, z33, z3, z3, z3,
                        z3, zi, z3, zi, z33, z3, z3, z3, cal)  # fmt: skip


def smooth(data: SmootherInput, settings: SmootherSettings) -> SmoothResult:
    """Smooth the whole log (raises ``SmootherError`` without gtsam).

    With the time offset estimated, the offset minimising the solved cost is found by
    successive parabolas through solves at nearby offsets (each solve started from the
    best one so far); its standard deviation is from the parabola's curvature (the cost
    is half the chi-square: ``sigma = 1 / sqrt(C'')``). A long log is solved in segments
    (``smoother.segments``): the offset is found on the first.
    """
    if not available():
        raise SmootherError("the smoother needs gtsam: pip install '.[smooth]' in the lislam clone")
    from lislam_cli.smoother import graph as g  # noqa: PLC0415 (imports gtsam)
    from lislam_cli.smoother import lm  # noqa: PLC0415 (imports gtsam)

    if len(data.imu_stamps) < 2 or len(data.frame_stamps) < 2:
        return _failed("fewer than two IMU samples or two landmark frames", data)
    margin = round(settings.max_time_offset * 1e9) if settings.estimate_time_offset else 0
    gap = round(settings.max_keyframe_gap * 1e9)
    keys = g.keyframes(data, 0, margin, gap)
    if len(keys.stamps) < 2:
        return _failed("fewer than two landmark frames inside the IMU span", data)
    calibrated = settings.estimate_rotation or settings.estimate_translation
    R0 = g.mean_frame(keys.det_y) if calibrated else None
    parts = spans(keys.stamps, settings.segment_length, settings.segment_overlap)
    first = parts[0]

    head = _first_segment(data, settings, margin, first, R0)
    if isinstance(head, lm.Failure):
        return _failed(head, data)
    best, offset, sigma, tr_sigma, solves, tested = head
    settings, R0 = tested.settings, tested.R0  # the rotation held when not significant
    keys = g.keyframes(data, offset, margin, gap)
    joined = _join(data, settings, keys, parts, best, R0)
    if isinstance(joined, lm.Failure):
        return _failed(joined, data)
    total, last, fits = joined
    rot_sigma = lm.rotation_sigma(last, R0)
    s = total.start
    moved = s.translation is not None and settings.estimate_translation  # else held at 0
    cal = Calibration(
        rotation=np.eye(3) if s.rotation is None else s.rotation,
        rotation_sigma=rot_sigma if settings.estimate_rotation else np.full(3, np.nan),
        time_offset=offset * 1e-9,
        time_offset_sigma=sigma,
        rotation_estimated=s.rotation is not None and settings.estimate_rotation,
        time_offset_estimated=settings.estimate_time_offset,
        translation=np.zeros(3) if s.translation is None or not moved else s.translation,
        translation_sigma=tr_sigma,
        translation_estimated=moved,
        rotation_statistic=tested.statistic,
        rotation_tested=tested.correction,
    )
    return _result(data, settings, keys, total, cal, solves + total.solves - best.solves,
                   fits.fit())  # fmt: skip


def _first_segment(
    data: SmootherInput, settings: SmootherSettings, margin: int, first: Span, R0: Array | None
) -> Any:
    """The first segment solved, the rotation tested, the translation and the time offset
    found on it: the best solve, the offset [ns], its sigma [s], the translation's sigmas
    [m], the solves made and the test (``smoother.significance``); or a failure."""
    from lislam_cli.smoother import graph as g  # noqa: PLC0415 (imports gtsam)
    from lislam_cli.smoother import lm  # noqa: PLC0415 (imports gtsam)
    from lislam_cli.smoother.translation import profile  # noqa: PLC0415 (imports gtsam)

    def keys_at(offset: int) -> g.Keyframes:
        gap = round(settings.max_keyframe_gap * 1e9)
        return g.keyframes(data, offset, margin, gap).window(first.start, first.stop)

    head = keys_at(0)
    state = lm.solve(data, settings, head, lm.initial(data, head, settings), R0)
    if isinstance(state, lm.Failure):
        return state
    tested = decide_rotation(data, settings, head, state, R0)
    if isinstance(tested, lm.Failure):
        return tested
    settings, R0, state = tested.settings, tested.R0, tested.state
    tr_sigma = np.full(3, np.nan)
    if settings.estimate_translation and R0 is not None:
        found_t = profile(settings, state, lambda s: lm.solve(data, settings, head, s, R0))
        if isinstance(found_t, lm.Failure):
            return found_t
        state, tr_sigma = found_t
    solved: dict[int, lm.State] = {0: state}
    sigma = math.nan
    if settings.estimate_time_offset:
        found = _search_offset(settings, margin, solved, lambda o, s: lm.solve(
            data, settings, keys_at(o), s, R0))  # fmt: skip
        if isinstance(found, lm.Failure):
            return found
        sigma = found
    offset = min(solved, key=lambda o: solved[o].cost)
    solves = sum(s.solves for s in solved.values())
    return solved[offset], offset, sigma, tr_sigma, solves, tested


def _join(
    data: SmootherInput,
    settings: SmootherSettings,
    keys: Any,
    parts: list[Span],
    first: Any,
    R0: Array | None,
) -> Any:
    """Every segment after the first solved from its link to the one before; the joined
    state (costs and solves summed), the last segment's (for the calibration's marginals)
    and the residuals' ratios of every segment (``smoother.fit``), or a failure."""
    from lislam_cli.smoother import graph as g  # noqa: PLC0415 (imports gtsam)
    from lislam_cli.smoother import lm  # noqa: PLC0415 (imports gtsam)

    prev, span = first, parts[0]
    fits = [_ratios(first)]
    poses, vel, biases = list(prev.start.poses), [prev.start.vel], list(prev.start.biases)
    landmarks = dict(prev.start.landmarks)
    cost, c0, it, solves = prev.cost, prev.initial_cost, prev.iterations, prev.solves
    keep = span.keep - span.start
    del poses[keep:], biases[keep:]
    vel[0] = vel[0][:keep]
    for nxt in parts[1:]:
        win = keys.window(nxt.start, nxt.stop)
        link = lm.anchor(prev, nxt.start - span.start, np.unique(win.det_ids), R0)
        if link is None:
            return lm.Failure(f"singular marginals at the join at keyframe {nxt.start}")
        prev = prev.light()  # its graph no longer needed
        init = lm.initial(data, win, settings)
        over = span.stop - nxt.start  # keyframes both segments solve
        p = prev.start
        start = g.Start(
            poses=[*p.poses[nxt.start - span.start :], *init.start.poses[over:]],
            vel=np.concatenate([p.vel[nxt.start - span.start :], init.start.vel[over:]]),
            biases=[*p.biases[nxt.start - span.start :], *init.start.biases[over:]],
            landmarks=init.start.landmarks | {i: landmarks[i] for i in init.start.landmarks
                                              if i in landmarks},
            rotation=p.rotation,
            translation=p.translation,
        )  # fmt: skip
        state = lm.solve(data, settings, win, lm.State(start), R0, link)
        if isinstance(state, lm.Failure):
            return state
        fits.append(_ratios(state))
        keep = nxt.keep - nxt.start
        s = state.start
        poses += s.poses[:keep]
        biases += s.biases[:keep]
        vel.append(s.vel[:keep])
        landmarks |= s.landmarks
        cost, c0 = cost + state.cost, c0 + state.initial_cost
        it, solves = it + state.iterations, solves + state.solves
        prev, span = state, nxt
    p = prev.start
    total = lm.State(
        g.Start(poses, np.concatenate(vel), biases, landmarks, p.rotation, p.translation),
        cost, c0, it, solves,
    )  # fmt: skip
    return total, prev, Ratios.join(fits)


def _ratios(state: Any) -> Ratios:
    """The residuals' ratios of a solved state (none once its graph was dropped)."""
    if state.graph is None:
        return Ratios.join([])
    return ratios(state.graph, state.values)


def _search_offset(
    settings: SmootherSettings,
    margin: int,
    solved: dict[int, Any],
    solve_at: Callable[[int, Any], Any],
) -> Any:
    """Solves at more offsets into ``solved`` until the parabola's vertex settles (within
    half the offset's standard deviation, and 0.1 ms, of a solved offset); the offset's standard
    deviation [s] (or why the search failed). ``solve_at(offset, start)``: a solve
    (``lm.State``) or a ``lm.Failure``."""
    from lislam_cli.smoother import lm  # noqa: PLC0415 (imports gtsam)

    h = round(settings.time_offset_step * 1e9)
    todo = [h, -h]
    a = math.nan
    while len(solved) < settings.time_offset_solves:
        if todo:
            offset = todo.pop(0)
        else:
            near = sorted(solved, key=lambda o: solved[o].cost)[:3]
            x = np.array(near, dtype=np.float64) * 1e-9
            y = np.array([solved[o].cost for o in near])
            a, b, _ = np.polyfit(x, y, 2)
            best = near[0]
            if a <= 0.0:  # not convex here: go further down
                offset = best + 2 * (best - near[1])
                done = _OFFSET_DONE_NS
            else:
                offset = round(-b / (2.0 * a) * 1e9)
                offset = max(best - 4 * h, min(best + 4 * h, offset))
                # half the parabola's standard deviation [ns]: a vertex this near a
                # solved offset is that offset to within the cost's 1/8 (of half chi^2);
                # at most _OFFSET_DONE_NS, where a wide fit's sigma overstates the local one
                done = min(0.5e9 / math.sqrt(2.0 * a), _OFFSET_DONE_NS)
            if min(abs(offset - o) for o in solved) < done:
                # the vertex is a solved offset: the end, if the parabola is a local one
                # (its points within half the first step of the best); else probe the
                # best's neighbourhood at a quarter of that step (a cost that is not a
                # parabola over the whole step, e.g. under the robust kernel, puts the
                # wide parabola's vertex on a solved offset that is not the minimum)
                span = max(abs(o - best) for o in near)
                probes = [best + h // 4, best - h // 4]
                probes = [o for o in probes if min(abs(o - q) for q in solved) >= done]
                if 2 * span <= h or not probes:
                    break
                todo = probes
                offset = todo.pop(0)
        if abs(offset) > margin:
            last = solved[min(solved, key=lambda o: solved[o].cost)]
            return lm.Failure(
                f"the time offset left +-{settings.max_time_offset} s (max_time_offset)",
                last.iterations, last.initial_cost, last.cost,
            )  # fmt: skip
        best_offset = min(solved, key=lambda o: solved[o].cost)
        state = solve_at(offset, solved[best_offset])
        if isinstance(state, lm.Failure):
            return state
        solved[offset] = state
        keep = min(solved, key=lambda o: solved[o].cost)
        for o, s in list(solved.items()):  # only the best keeps its graph (the marginals)
            if o != keep:
                solved[o] = s.light()
    near = sorted(solved, key=lambda o: solved[o].cost)[:3]
    a = float(np.polyfit(np.array(near, dtype=np.float64) * 1e-9,
                         [solved[o].cost for o in near], 2)[0])  # fmt: skip
    return 1.0 / math.sqrt(2.0 * a) if a > 0.0 else math.nan


def _result(
    data: SmootherInput,
    settings: SmootherSettings,
    keys: Any,
    best: Any,
    cal: Calibration,
    solves: int,
    fit: Fit,
) -> SmoothResult:
    import gtsam  # noqa: PLC0415 (the optional dependency, imported when used)

    from lislam_cli.smoother.graph import preintegration_params, rests  # noqa: PLC0415 (gtsam)

    st = best.start
    poses, vel, biases, landmarks = st.poses, st.vel, st.biases, st.landmarks
    gyro, accel = midpoints(data)
    params = preintegration_params(settings, data.gravity)
    t = data.imu_stamps
    ks = keys.stamps
    K = len(ks)
    start = int(np.searchsorted(t, ks[0]))
    n = len(t) - start
    R, v, x, om = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    k = -1
    pim = nav = b = None
    prev = 0
    for m in range(n):
        i = start + m
        ti = int(t[i])
        while k + 1 < K and ks[k + 1] <= ti:
            k += 1
            b = biases[k]
            nav = gtsam.NavState(poses[k], vel[k])
            pim = gtsam.PreintegratedCombinedMeasurements(params, b)
            prev = int(ks[k])
            if i > 0 and prev < ti:  # the sample before the keyframe, held until ti
                pim.integrateMeasurement(accel[i - 1], gyro[i - 1], (ti - prev) * 1e-9)
                prev = ti
        assert pim is not None
        assert nav is not None
        assert b is not None
        if ti > prev:
            pim.integrateMeasurement(accel[i - 1], gyro[i - 1], (ti - prev) * 1e-9)
            prev = ti
        s = pim.predict(nav, b)
        R[m] = s.attitude().matrix()
        v[m] = s.velocity()
        x[m] = s.position()
        om[m] = data.gyro[i] - b.gyroscope()
    ids = np.array(sorted(int(i) for i in np.unique(keys.det_ids)), dtype=np.int64)
    still = rests(data, settings, keys) if settings.detect_rest else []
    return SmoothResult(
        converged=True,
        reason="",
        iterations=best.iterations,
        initial_cost=best.initial_cost,
        final_cost=best.cost,
        solves=solves,
        detections=len(keys.det_ids),
        key_stamps=ks.copy(),
        key_R=np.array([p.rotation().matrix() for p in poses]),
        key_v=np.asarray(vel, dtype=np.float64),
        key_x=np.array([p.translation() for p in poses]),
        key_gyro_bias=np.array([bb.gyroscope() for bb in biases]),
        key_accel_bias=np.array([bb.accelerometer() for bb in biases]),
        map_ids=ids,
        map_p=np.array([landmarks[int(i)] for i in ids], dtype=np.float64).reshape(-1, 3),
        imu_stamps=t[start:].copy(),
        R=R,
        v=v,
        x=x,
        omega=om,
        calibration=cal,
        rests=len(still),
        rest_seconds=float(sum(float(ks[r.last] - ks[r.first]) * 1e-9 for r in still)),
        fit=fit,
    )
