"""The compiled landmark frame (``compiled.correct.correct_state``) equals ``reference.correct``.

Sequences of frames with the state threaded through both (and propagated between frames
by the one reference ``observer.reference.propagate``): new and known ids, gating with outliers
that are rejected and re-initialised, bias estimation, clamps, both forms and inits,
three gravity directions, ``h = 0``, single-landmark frames, frames gated out entirely.
Arrays agree to 1e-12 (relative to their scale), ``Correction`` ids and counts exactly.

Threaded sequences use gains with which the discrete observer is well conditioned: with
gains that rotate the estimate by tens of radians per frame, the reference itself
amplifies round-off by orders of magnitude per frame (chaotic), so any gains are
compared frame by frame from the reference's state.

Gate limits stay away from round-off level (``min_distance >= 0.05``): a landmark
initialised from its measurement has an innovation of ``1e-16`` in both, computed in a
different order, and a gate limit at that level would make the verdicts differ.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from numpy.typing import NDArray

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core import jit, so3
from lislam_cli.errors import ObserverError
from lislam_cli.observer import reference as observer
from lislam_cli.observer.compiled import correct as fastcorrect
from lislam_cli.observer.gains import Gains, Gravity
from lislam_cli.observer.reference import (
    BiasSettings,
    Correction,
    GateSettings,
    LandmarkInit,
    ObserverForm,
    ObserverSettings,
    ObserverState,
)
from tests.harness import (
    STATE_FLOATS,
    assert_close,
    assert_same_frame,
    correct_both,
    flags,
    measure,
    random_state,
)

pytestmark = pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")

Array = NDArray[np.float64]

GRAVITIES = {
    "e3": Gravity(9.81, (0.0, 0.0, 1.0)),
    "-e3": Gravity(9.81, (0.0, 0.0, -1.0)),
    "oblique": Gravity(9.7, (0.3, -0.2, -0.9)),
}


def _discrete(c: tuple[ObserverState, Correction]) -> tuple[object, ...]:
    s, r = c
    return (
        s.ids.tolist(), s.rejected.tolist(), flags(s).tolist(), r.h,
        r.new_ids.tolist(), r.rejected_ids.tolist(),
    )  # fmt: skip


def _sensitivity(a: tuple[ObserverState, Correction], b: tuple[ObserverState, Correction]) -> float:
    """The largest relative difference between two reference results (``assert_close``'s
    scale): how far rounding-level differences in the input state have grown."""
    worst = 0.0
    pairs = [(getattr(a[0], n), getattr(b[0], n)) for n in STATE_FLOATS]
    pairs += [(a[1].innovations, b[1].innovations), (a[1].omega_delta, b[1].omega_delta)]
    for x, y in pairs:
        if x.size:
            scale = max(1.0, float(np.max(np.abs(y))))
            worst = max(worst, float(np.max(np.abs(x - y))) / scale)
    return worst


def _frame(
    rng: np.random.Generator, truth: ObserverState, m_max: int, moved: Array, outlier: float
) -> tuple[NDArray[np.int64], Array]:
    pool = len(truth.p)
    m = int(rng.integers(0, m_max + 1))
    rows = rng.choice(pool, size=min(m, pool), replace=False)
    y = (truth.p[rows] + moved[rows] - truth.x) @ truth.R
    y += rng.normal(size=y.shape) * 0.05
    if len(rows) and rng.random() < 0.3:  # a one-off outlier
        y[int(rng.integers(len(rows)))] += rng.normal(size=3) * outlier
    return rows.astype(np.int64) * 7 - 3, y  # ids are not rows


def _run(
    settings: ObserverSettings, seed: int, frames: int = 20, m_max: int = 8, threaded: bool = True
) -> int:
    """Thread one random sequence through both; the number of frames with a rejection.

    The truth and both estimates are propagated with the same IMU samples (the one
    reference ``observer.reference.propagate``), so that the estimates track the truth. Not
    ``threaded``: every frame starts both from the reference's state.
    """
    rng = np.random.default_rng(seed)
    pool = int(rng.integers(1, 15))
    R0 = so3.exp(rng.normal(size=3))
    truth = observer.initial_state(10**9, R0, rng.normal(size=3), rng.normal(size=3))
    truth = replace(truth, p=truth.x + rng.normal(size=(pool, 3)) * 4.0)
    start = observer.initial_state(
        10**9, R0 @ so3.exp(rng.normal(size=3) * 0.3), truth.v + 0.3, truth.x + 0.5
    )
    if rng.random() < 0.5:  # a biased start
        start = replace(start, b_g=rng.normal(size=3) * 0.05, b_a=rng.normal(size=3) * 0.2)
    moved = np.zeros((pool, 3))
    ref = fast = start
    # threaded, rounding differences grow with the observer's own dynamics (high gains,
    # h up to 0.1 s): a shadow reference started 1e-15 rad away measures that growth, and
    # the two codes must agree within 100 times it (and never worse than 1e-12 needs);
    # where the shadow takes another discrete decision (a gate at its threshold), the
    # reference itself is discontinuous and the comparison ends there
    shadow = replace(start, R=start.R @ so3.exp(np.array([1e-15, -1e-15, 1e-15])))
    rejections = 0
    params = fastcorrect.pack_params(settings)
    gated = settings.gate.factor > 0.0
    for k in range(frames):
        if rng.random() < 0.15:  # a landmark moves for good: rejected, then re-initialised
            moved[int(rng.integers(pool))] += rng.normal(size=3) * (15.0 if gated else 1.0)
        ids, y = _frame(rng, truth, m_max, moved, 5.0 if gated else 1.0)
        h = float(
            rng.choice([0.0, -0.01, 1e-4, 0.02, 0.05, 0.1], p=[0.1, 0.03, 0.1, 0.3, 0.27, 0.2])
        )
        both = correct_both(fast, ref, ids, y, h, settings, params)
        if both is None:  # SUM form, too many landmarks for k_x < 0: the same error raised
            return rejections
        have, want = both
        tol = 1e-12
        if threaded:
            other = observer.correct(shadow, ids, y, h, settings)
            if _discrete(other) != _discrete(want):
                return rejections
            tol = max(tol, 100.0 * _sensitivity(other, want))
        assert_same_frame(have, want, k, tol)
        rejections += len(want[1].rejected_ids) > 0
        gyro, accel = rng.normal(size=3) * 0.5, rng.normal(size=3) * 2.0 - settings.gravity.vector
        stamp = ref.stamp_ns + int(rng.integers(0, 20_000_000))
        truth = observer.propagate(truth, gyro, accel, stamp, settings.gravity)
        ref = observer.propagate(want[0], gyro, accel, stamp, settings.gravity)
        if threaded:
            shadow = observer.propagate(other[0], gyro, accel, stamp, settings.gravity)
        fast = observer.propagate(
            have[0] if threaded else want[0], gyro, accel, stamp, settings.gravity
        )
    return rejections


_gain = st.floats(0.2, 8.0)


@st.composite
def _settings(draw: st.DrawFn, tame: bool = True) -> ObserverSettings:
    """Random settings; ``tame``: gains with which the discrete observer is well
    conditioned (``|h Omega_Delta|`` well below a radian, ``|v_Z|`` of the order of ``g``).
    """
    if tame:
        k_R, k_v, k_p = (
            draw(st.floats(0.2, 3.0)),
            draw(st.floats(2.0, 8.0)),
            draw(st.floats(0.2, 6.0)),
        )
        k_x = draw(st.floats(-0.9 * k_p, 4.0))
    else:
        k_R, k_v, k_p = draw(_gain), draw(_gain), draw(_gain)
        k_x = draw(st.one_of(_gain, st.floats(-0.9, 0.0).map(lambda f: f * k_p)))
    gravity = GRAVITIES[draw(st.sampled_from(sorted(GRAVITIES)))]
    if draw(st.booleans()):
        gravity = Gravity(draw(st.floats(1.0, 20.0)), gravity.direction)
    bias = BiasSettings()
    if draw(st.booleans()):
        on = draw(st.lists(st.booleans(), min_size=3, max_size=3))
        value = st.floats(0.01, 5.0)
        k_tilt, k_map, k_accel = (draw(value) if b else 0.0 for b in on)
        clamp = draw(st.booleans())  # small limits: the clamps act
        bias = BiasSettings(
            k_tilt, k_map, k_accel,
            gyro_max=draw(st.floats(1e-4, 0.01)) if clamp else 0.2,
            accel_max=draw(st.floats(1e-4, 0.01)) if clamp else 0.5,
            settle=draw(st.sampled_from([0.0, 0.05, 0.3, 2.0])),  # 0.05: below the noise
        )  # fmt: skip
    gate = GateSettings()
    if draw(st.booleans()):
        gate = GateSettings(
            factor=draw(st.floats(0.3, 8.0)),  # below 1: whole frames gated out
            min_distance=draw(st.floats(0.05, 2.0)),
            reinit_after=draw(st.integers(1, 4)),
        )
    form = draw(st.sampled_from(list(ObserverForm)))
    init = draw(st.sampled_from(list(LandmarkInit)))
    warmup = draw(st.sampled_from([0.0, 0.05, 0.2, 0.6]))  # frames of h <= 0.1 s
    # drawn last, so that the examples drawn before k_rot existed are still drawn
    if draw(st.booleans()):  # the rotation-correlated accelerometer bias (and with it on)
        bias = replace(bias, k_rot=draw(st.floats(0.1, 30.0)))
    if bias.k_rot > 0.0 and draw(st.booleans()):  # the k_rot step started late
        bias = replace(bias, rot_after=draw(st.sampled_from([0.05, 0.2, 0.6])))
    # drawn last, so that the examples drawn before it existed are still drawn
    if bias.enabled and draw(st.booleans()):  # the decaying bias gains
        bias = replace(
            bias,
            decay=draw(st.floats(0.05, 5.0)),
            decay_floor=draw(st.floats(0.0, 1.0)),
            decay_after=draw(st.sampled_from([0.0, 0.1, 0.5])),
        )
    # drawn last, so that the examples drawn before it existed are still drawn
    if bias.enabled and draw(st.booleans()):  # the bias updates held (a second pass)
        bias = replace(bias, hold=draw(st.sampled_from([0.05, 0.2, 0.6])))
    return ObserverSettings(
        Gains(k_R, k_v, k_x, k_p),
        gravity,
        form=form,
        landmark_init=init,
        bias=bias,
        gate=gate,
        warmup=warmup,
    )


def _m_max(settings: ObserverSettings) -> int:
    return 8 if settings.form is ObserverForm.NORMALISED else 3  # SUM: gains times m


@pytest.mark.slow
@hsettings(max_examples=200)
@given(settings=_settings(), seed=st.integers(0, 2**32 - 1))
def test_sequences_match_reference(settings: ObserverSettings, seed: int) -> None:
    _run(settings, seed, m_max=_m_max(settings))


@pytest.mark.slow
@hsettings(max_examples=100)
@given(settings=_settings(tame=False), seed=st.integers(0, 2**32 - 1))
def test_any_gains_match_reference_frame_by_frame(settings: ObserverSettings, seed: int) -> None:
    """Gains with which the discrete observer is chaotic (rotations of many radians per
    frame) amplify round-off by its own dynamics: compared one frame at a time."""
    _run(settings, seed, threaded=False)


@pytest.mark.parametrize("form", list(ObserverForm))
@pytest.mark.parametrize("init", list(LandmarkInit))
@pytest.mark.parametrize(
    "gravity",  # ROS's (z up) in the default run, the others in the slow one (test-time budget)
    [g if g == "-e3" else pytest.param(g, marks=pytest.mark.slow) for g in sorted(GRAVITIES)],
)
def test_defaults_match_reference(form: ObserverForm, init: LandmarkInit, gravity: str) -> None:
    """lislam's defaults (bias and gate on), with every form, init and gravity."""
    settings = replace(
        RunConfig().observer, form=form, landmark_init=init, gravity=GRAVITIES[gravity]
    )
    m_max = _m_max(settings)
    assert sum(_run(settings, seed, frames=30, m_max=m_max) for seed in range(10)) > 0


@pytest.mark.parametrize("m_max", [1, 40])
def test_single_and_many_landmark_frames(m_max: int) -> None:
    settings = RunConfig().observer
    for seed in range(5):
        _run(settings, seed, frames=20, m_max=m_max)


def test_moved_landmark_rejected_then_reinitialised() -> None:
    """``reinit_after`` rejections in a row re-initialise from the measurement."""
    settings = RunConfig().observer  # gate: factor 5, min 0.5 m, reinit after 3
    ref = fast = random_state(6)
    rows = np.arange(6, dtype=np.int64)
    moved = np.array([0.0, 30.0, 0.0])
    for k in range(4):
        y = measure(ref, rows)
        y[2] += moved
        want = observer.correct(ref, ref.ids, y, 0.05, settings)
        have = fastcorrect.correct_state(fast, fast.ids, y, 0.05, settings)
        assert_same_frame(have, want, k)
        np.testing.assert_array_equal(want[1].rejected_ids, [102])
        ref, fast = want[0], have[0]
        assert int(ref.rejected[2]) == (k + 1) % 3
    # re-initialised at the third frame, consistent since: its innovation is small
    assert np.linalg.norm(want[1].innovations[2]) < 30.0


def test_every_landmark_gated_out() -> None:
    """``factor < 1``: every landmark of a frame rejected, no correction (``h = 0``)."""
    settings = replace(RunConfig().observer, gate=GateSettings(0.5, 0.1, 5))
    ref = fast = random_state(2)
    y = measure(ref, np.arange(2, dtype=np.int64)) + np.array([[1.0, 0, 0], [0, 1.1, 0]])
    want = observer.correct(ref, ref.ids, y, 0.05, settings)
    have = fastcorrect.correct_state(fast, fast.ids, y, 0.05, settings)
    assert_same_frame(have, want, 0)
    assert want[1].h == 0.0
    assert len(want[1].rejected_ids) == 2
    np.testing.assert_array_equal(have[0].rejected, [1, 1])


@pytest.mark.parametrize("init", list(LandmarkInit))
@pytest.mark.parametrize("h", [0.0, -0.5, 0.05])
def test_new_landmarks_initialised_whatever_h(init: LandmarkInit, h: float) -> None:
    settings = replace(RunConfig().observer, landmark_init=init)
    ref = fast = random_state(3)
    ids = np.array([101, 7, 100, 9], dtype=np.int64)
    y = np.random.default_rng(1).normal(size=(4, 3))
    want = observer.correct(ref, ids, y, h, settings)
    have = fastcorrect.correct_state(fast, ids, y, h, settings)
    assert_same_frame(have, want, 0)
    np.testing.assert_array_equal(have[1].new_ids, [7, 9])


def test_nothing_to_do_returns_the_state() -> None:
    settings = RunConfig().observer
    state = replace(random_state(3), rejected=np.zeros(0, np.int64))  # as before gating existed
    for ids, h in ((np.zeros(0, np.int64), 0.05), (state.ids[:2], 0.0)):
        got, corr = fastcorrect.correct_state(state, ids, measure(state, ids - 100), h, settings)
        assert got is state or (h > 0.0 and got.elapsed == state.elapsed + h)  # only the clock
        want = observer.correct(state, ids, measure(state, ids - 100), h, settings)
        assert_same_frame((got, corr), want, 0)
    # an old state without counts: they start at zero
    want = observer.correct(state, state.ids, measure(state, np.arange(3)), 0.05, settings)
    have = fastcorrect.correct_state(state, state.ids, measure(state, np.arange(3)), 0.05, settings)
    assert_same_frame(have, want, 0)


def test_inadmissible_sum_gains_raise_the_same_error() -> None:
    """SUM form: ``k_p + m k_x <= 0`` for the frame's ``m`` landmarks (Theorem 1)."""
    settings = ObserverSettings(Gains(2.0, 6.0, -1.5, 4.0), GRAVITIES["-e3"], form=ObserverForm.SUM)
    state = random_state(4)
    y = measure(state, np.arange(4, dtype=np.int64))
    with pytest.raises(ObserverError) as want:
        observer.correct(state, state.ids, y, 0.05, settings)
    with pytest.raises(ObserverError) as have:
        fastcorrect.correct_state(state, state.ids, y, 0.05, settings)
    assert str(have.value) == str(want.value)
    assert "n = 4 landmarks" in str(have.value)
    # two landmarks are admissible (4 - 2 * 1.5 > 0)
    assert_same_frame(
        fastcorrect.correct_state(state, state.ids[:2], y[:2], 0.05, settings),
        observer.correct(state, state.ids[:2], y[:2], 0.05, settings),
        0,
    )


def test_duplicate_ids_raise_the_same_error() -> None:
    state = random_state(2)
    ids = np.array([100, 100], dtype=np.int64)
    with pytest.raises(ObserverError, match="duplicate landmark ids in one frame"):
        fastcorrect.correct_state(state, ids, np.zeros((2, 3)), 0.05, RunConfig().observer)


def test_small_and_large_rotation_branches() -> None:
    """``|h Omega_Delta|`` below and above ``so3._SMALL``."""
    settings = replace(RunConfig().observer, gate=GateSettings())
    state = random_state(5)
    y = measure(state, np.arange(5, dtype=np.int64))
    for h, offset in ((1e-9, 1e-3), (0.5, 3.0)):
        yy = y + offset
        assert_same_frame(
            fastcorrect.correct_state(state, state.ids, yy, h, settings),
            observer.correct(state, state.ids, yy, h, settings),
            0,
        )


def test_pack_params_layout() -> None:
    s = RunConfig().observer
    p = fastcorrect.pack_params(s)
    assert p.shape == (fastcorrect.NPARAMS,)
    assert p[fastcorrect.P_FORM] == 1.0  # normalised
    f = fastcorrect
    assert (p[f.P_K_R], p[f.P_K_V], p[f.P_K_X], p[f.P_K_P]) == (
        s.gains.k_R, s.gains.k_v, s.gains.k_x, s.gains.k_p,
    )  # fmt: skip
    assert p[fastcorrect.P_G] == s.gravity.magnitude
    assert p[fastcorrect.P_INIT] == 0.0  # measurement
    assert p[fastcorrect.P_K_MAP] == s.bias.k_map
    assert p[fastcorrect.P_GATE_REINIT] == s.gate.reinit_after
    assert (p[f.P_DECAY], p[f.P_DECAY_FLOOR], p[f.P_DECAY_AFTER], p[f.P_HOLD]) == (
        s.bias.decay, s.bias.decay_floor, s.bias.decay_after, s.bias.hold,
    )  # fmt: skip


def test_kernel_called_from_numba_code() -> None:
    """What a whole-block kernel does: call the frame kernel in a compiled loop."""
    import numba  # noqa: PLC0415

    kernel = fastcorrect.correct_frame_kernel()

    def body(frames: int, *args: object) -> float:
        total = 0.0
        for _ in range(frames):
            status, h = kernel(*args)
            total += h + status
        return total

    loop: Callable[..., float] = numba.njit()(body)

    settings = RunConfig().observer
    state = random_state(6)
    y = measure(state, np.arange(6, dtype=np.int64)) + 0.1

    def arrays() -> tuple[fastcorrect.FrameState, fastcorrect.FrameInput, fastcorrect.FrameOutput]:
        state_arrays = fastcorrect.FrameState(
            state.R.copy(), state.v.copy(), state.x.copy(), state.p.copy(), np.zeros(3),
            np.zeros(3), np.zeros(6, np.int64), np.zeros(6, np.bool_), np.zeros(1),
            np.zeros((3, 3)),
        )  # fmt: skip
        frame = fastcorrect.FrameInput(np.arange(6, dtype=np.int64), y, np.zeros(6, np.bool_), 0.05)
        out = fastcorrect.FrameOutput(np.zeros((6, 3)), np.zeros(6, np.bool_), np.zeros(3))
        return state_arrays, frame, out

    params, d = fastcorrect.pack_params(settings), settings.gravity.d
    (in_numba, frame, out), (from_python, frame2, out2) = arrays(), arrays()
    assert loop(3, in_numba, frame, params, d, out) == pytest.approx(0.15)
    ref = state
    for _ in range(3):
        kernel(from_python, frame2, params, d, out2)
        ref, _ = observer.correct(ref, ref.ids, y, 0.05, settings)
    for name in ("R", "v", "x", "p", "b_g", "b_a", "R_last"):
        np.testing.assert_array_equal(getattr(in_numba, name), getattr(from_python, name))
        assert_close(getattr(from_python, name), getattr(ref, name), name)
    np.testing.assert_array_equal(out.r, out2.r)
