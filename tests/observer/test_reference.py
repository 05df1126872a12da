"""The discretised observer against the paper's equations (Theorem 1, component form)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lislam_cli.core import so3
from lislam_cli.errors import ObserverError
from lislam_cli.observer import theory
from lislam_cli.observer.gains import PAPER_GRAVITY, ROS_GRAVITY, Gains, Gravity
from lislam_cli.observer.reference import (
    BiasSettings,
    GateSettings,
    LandmarkInit,
    ObserverForm,
    ObserverSettings,
    ObserverState,
    _misalignment,
    correct,
    initial_state,
    propagate,
)

GRAVITIES = [PAPER_GRAVITY, ROS_GRAVITY, Gravity.from_vector((1.0, -2.0, 9.0))]


def _rotation(rng: np.random.Generator) -> np.ndarray:
    return so3.exp(rng.uniform(-np.pi, np.pi, 3) * 0.5)


def _state(rng: np.random.Generator, n: int) -> ObserverState:
    return ObserverState(
        stamp_ns=0,
        R=_rotation(rng),
        v=rng.normal(size=3),
        x=rng.normal(size=3),
        ids=np.arange(10, 10 + n, dtype=np.int64),
        p=rng.normal(size=(n, 3)) * 3,
    )


def _gains(rng: np.random.Generator) -> Gains:
    k = rng.uniform(0.2, 5.0, 4)
    return Gains(k_R=k[0], k_v=k[1], k_x=k[2], k_p=k[3])


def _matrix(state: ObserverState) -> np.ndarray:
    """X^ in SE_{n+2}(3) (eq. (lie-group_notation))."""
    n = len(state.ids)
    X = np.eye(3 + n + 2)
    X[:3, :3] = state.R
    X[:3, 3:] = theory.translation_matrix(state.v, state.x, state.p)
    return X


def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (test-only)."""
    s = max(0, int(np.ceil(np.log2(max(np.abs(m).sum(), 1e-16)))) + 4)
    a = m / 2**s
    out, term = np.eye(len(m)), np.eye(len(m))
    for k in range(1, 30):
        term = term @ a / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(1, 7),
    st.sampled_from(GRAVITIES),
    st.sampled_from(list(ObserverForm)),
)
def test_correction_is_group_exponential(
    seed: int, n: int, gravity: Gravity, form: ObserverForm
) -> None:
    """X^+ = Z exp(h Delta) Z^-1 X^ with Delta of eq. (18), computed with matrices."""
    rng = np.random.default_rng(seed)
    state = _state(rng, n)
    gains = _gains(rng)
    settings_ = ObserverSettings(gains, gravity, form)
    y = rng.normal(size=(n, 3)) * 3
    h = float(rng.uniform(0.001, 0.2))
    new, corr = correct(state, state.ids, y, h, settings_)

    eff = gains.scaled(1.0 / n) if form is ObserverForm.NORMALISED else gains
    Y = y.T
    Y_hat = state.R.T @ (state.p - state.x).T
    innov = state.R @ (Y - Y_hat)
    omega = eff.k_R * np.cross(gravity.d, innov @ np.ones(n))
    W = innov @ theory.k_matrix(eff, n)
    Delta = np.zeros((n + 5, n + 5))
    Delta[:3, :3] = so3.hat(omega)
    Delta[:3, 3:] = W
    Z = np.eye(n + 5)
    Z[:3, 3:] = theory.v_z(eff, n, gravity)
    expected = Z @ _expm(h * Delta) @ np.linalg.inv(Z) @ _matrix(state)
    assert np.allclose(_matrix(new), expected, atol=1e-9)
    assert np.allclose(corr.innovations, innov.T)
    assert np.allclose(corr.omega_delta, omega)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.sampled_from(GRAVITIES))
def test_correction_rate_is_component_form(seed: int, n: int, gravity: Gravity) -> None:
    """(correct(h) - identity)/h -> the correction terms of the component form."""
    rng = np.random.default_rng(seed)
    state = _state(rng, n)
    gains = _gains(rng)
    truth = _state(rng, n)
    y = (truth.p - truth.x) @ truth.R
    h = 1e-9
    new, _ = correct(state, state.ids, y, h, ObserverSettings(gains, gravity, ObserverForm.SUM))
    zero = np.zeros(3)
    field = theory.observer_vector_field(
        truth.R,
        truth.v,
        truth.x,
        truth.p,
        state.R,
        state.v,
        state.x,
        state.p,
        zero,
        zero,
        gains,
        gravity,
    )
    # with zero inputs the vector field holds only gravity and v^ besides the corrections
    assert np.allclose((new.R - state.R) / h, field.rotation, rtol=1e-4, atol=1e-4)
    assert np.allclose((new.v - state.v) / h, field.velocity - gravity.vector, rtol=1e-4, atol=1e-4)
    assert np.allclose((new.x - state.x) / h, field.position - state.v, rtol=1e-4, atol=1e-4)
    assert np.allclose((new.p - state.p) / h, field.landmarks, rtol=1e-4, atol=1e-4)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(GRAVITIES))
def test_propagation_is_an_exact_flow(seed: int, gravity: Gravity) -> None:
    """Constant input: one step equals a hundred steps, and matches the ODE (eq. (2))."""
    rng = np.random.default_rng(seed)
    state = _state(rng, 2)
    gyro, accel = rng.normal(size=3), rng.normal(size=3) * 5
    t = 10**9 // 2
    one = propagate(state, gyro, accel, t, gravity)
    many = state
    for k in range(1, 101):
        many = propagate(many, gyro, accel, k * t // 100, gravity)
    for a, b in ((one.R, many.R), (one.v, many.v), (one.x, many.x)):
        assert np.allclose(a, b, atol=1e-11)
    assert one.p is state.p
    fld = theory.system_vector_field(state.R, state.v, state.x, state.p, gyro, accel, gravity)
    eps = 1e-7
    short = propagate(state, gyro, accel, 100, gravity)  # 100 ns
    assert np.allclose((short.R - state.R) / eps, fld.rotation, atol=1e-5)
    assert np.allclose((short.v - state.v) / eps, fld.velocity, atol=1e-5)
    assert np.allclose((short.x - state.x) / eps, fld.position, atol=1e-5)


def test_propagation_reproduces_the_paper_circle() -> None:
    R = np.eye(3)
    state = initial_state(0, R, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 1.0]))
    gyro, accel = np.array([0.0, 0.0, 1.0]), np.array([-1.0, 0.0, -9.81])
    for k in range(1, 501):
        state = propagate(state, gyro, accel, k * 2_000_000, PAPER_GRAVITY)
    t = 1.0
    assert np.allclose(state.x, [np.cos(t), np.sin(t), 1.0], atol=1e-12)
    assert np.allclose(state.v, [-np.sin(t), np.cos(t), 0.0], atol=1e-12)
    assert np.allclose(state.R, so3.exp(np.array([0.0, 0.0, t])), atol=1e-12)


def test_propagation_refuses_to_go_back() -> None:
    with pytest.raises(ObserverError):
        propagate(initial_state(10), np.zeros(3), np.zeros(3), 5, ROS_GRAVITY)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 8))
def test_unseen_landmarks_only_rotate_and_new_ones_start_at_measurement(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    state = _state(rng, n)
    settings_ = ObserverSettings(_gains(rng), ROS_GRAVITY)
    seen = np.array([0], dtype=np.intp)
    ids = np.concatenate([state.ids[seen], np.array([999], dtype=np.int64)])
    y = rng.normal(size=(2, 3))
    new, corr = correct(state, ids, y, 0.05, settings_)
    Q = new.R @ state.R.T
    assert np.allclose(new.p[1:n], state.p[1:n] @ Q.T, atol=1e-12)
    assert list(corr.new_ids) == [999]
    assert list(new.ids) == [*state.ids, 999]
    # the new landmark entered with zero innovation, then was only rotated
    assert np.allclose(corr.innovations[1], 0.0, atol=1e-12)
    assert np.allclose(new.p[n], Q @ (state.x + state.R @ y[1]), atol=1e-12)


def test_zero_init_starts_landmarks_at_origin() -> None:
    settings_ = ObserverSettings(
        Gains(2, 2, 1, 4), PAPER_GRAVITY, ObserverForm.SUM, LandmarkInit.ZERO
    )
    state, corr = correct(initial_state(0), np.array([3, 4]), np.ones((2, 3)), 0.0, settings_)
    assert np.allclose(state.p, 0.0)
    assert list(corr.new_ids) == [3, 4]


@given(st.integers(1, 50), st.integers(1, 50), st.sampled_from(GRAVITIES))
def test_normalised_form_keeps_z_constant(m1: int, m2: int, gravity: Gravity) -> None:
    gains = Gains(0.7, 2.0, 1.5, 3.0)
    z1 = theory.v_z(gains.scaled(1.0 / m1), m1, gravity)[:, :2]
    z2 = theory.v_z(gains.scaled(1.0 / m2), m2, gravity)[:, :2]
    assert np.allclose(z1, z2)


def test_sum_form_rejects_inadmissible_n() -> None:
    settings_ = ObserverSettings(Gains(1.0, 1.0, -1.0, 2.5), ROS_GRAVITY, ObserverForm.SUM)
    state = _state(np.random.default_rng(0), 3)
    correct(state, state.ids[:2], np.zeros((2, 3)), 0.01, settings_)  # 2.5 - 2 > 0
    with pytest.raises(ObserverError, match="k_p \\+ n k_x"):
        correct(state, state.ids, np.zeros((3, 3)), 0.01, settings_)  # 2.5 - 3 < 0


def test_duplicate_ids_are_an_error() -> None:
    state = _state(np.random.default_rng(1), 3)
    with pytest.raises(ObserverError, match="duplicate"):
        correct(
            state,
            np.array([10, 10]),
            np.zeros((2, 3)),
            0.01,
            ObserverSettings(Gains(1, 1, 1, 1), ROS_GRAVITY),
        )


def _run_equal_rates(seed: int, n: int, gravity: Gravity, steps: int) -> list[float]:
    """Truth and observer at 500 Hz (the paper's setting); L at every step."""
    rng = np.random.default_rng(seed)
    gains = Gains(*rng.uniform(0.5, 4.0, 4))
    settings_ = ObserverSettings(gains, gravity, ObserverForm.SUM, LandmarkInit.ZERO)
    truth = _state(rng, n)
    est = initial_state(0, _rotation(rng))
    est, _ = correct(est, truth.ids, (truth.p - truth.x) @ truth.R, 0.0, settings_)
    gyro, accel = rng.normal(size=3) * 0.5, rng.normal(size=3) - gravity.vector @ truth.R
    dt = 2_000_000
    values = []
    for k in range(1, steps + 1):
        values.append(
            theory.lyapunov_of_states(
                truth.R, truth.v, truth.x, truth.p, est.R, est.v, est.x, est.p, gains, gravity
            )
        )
        y = (truth.p - truth.x) @ truth.R
        est, _ = correct(est, truth.ids, y, dt * 1e-9, settings_)
        est = propagate(est, gyro, accel, k * dt, gravity)
        truth = propagate(truth, gyro, accel, k * dt, gravity)
    return values


@pytest.mark.slow
@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.sampled_from(GRAVITIES))
def test_discrete_lyapunov_decreases_at_equal_rates(seed: int, n: int, gravity: Gravity) -> None:
    values = np.array(_run_equal_rates(seed, n, gravity, 400))
    steps = np.diff(values)
    assert np.all(steps <= 1e-12 * values[0]), steps.max()
    assert values[-1] < values[0]


def _frame_state(n: int = 6) -> tuple[ObserverState, np.ndarray]:
    """An estimate equal to a truth with ``n`` landmarks, and their exact measurements."""
    rng = np.random.default_rng(5)
    state = _state(rng, n)
    return state, (state.p - state.x) @ state.R


def test_gate_rejects_an_outlier_and_keeps_the_rest() -> None:
    state, y = _frame_state()
    y_bad = y.copy()
    y_bad[2] += np.array([100.0, 0.0, 0.0])
    settings_ = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY, gate=GateSettings(5.0, 0.5, 3))
    new, corr = correct(state, state.ids, y_bad, 0.05, settings_)
    assert list(corr.rejected_ids) == [int(state.ids[2])]
    # the other innovations are zero: the estimate does not move
    assert np.allclose(new.x, state.x)
    assert np.allclose(new.p, state.p)
    plain = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY)
    dragged, _ = correct(state, state.ids, y_bad, 0.05, plain)
    assert np.linalg.norm(dragged.x - state.x) > 1.0


def test_gate_reinitialises_a_landmark_that_moved() -> None:
    state, y = _frame_state()
    moved = y.copy()
    moved[1] += np.array([0.0, 50.0, 0.0])
    settings_ = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY, gate=GateSettings(5.0, 0.5, 3))
    for _k in range(3):
        state, corr = correct(state, state.ids, moved, 0.05, settings_)
        assert list(corr.rejected_ids) == [int(state.ids[1])]
    # re-initialised from its measurement after the third rejection
    assert np.allclose(state.p[1], state.x + state.R @ moved[1])
    state, corr = correct(state, state.ids, moved, 0.05, settings_)
    assert len(corr.rejected_ids) == 0


def test_bias_estimates_are_clamped_and_enter_propagation() -> None:
    state, y = _frame_state()
    bias = BiasSettings(k_tilt=1.0, k_map=1.0, k_accel=100.0, gyro_max=0.01, accel_max=0.02)
    settings_ = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY, bias=bias)
    shifted = y + np.array([0.5, -0.3, 0.2])
    new, _ = correct(state, state.ids, shifted, 0.1, settings_)
    assert 0.0 < np.linalg.norm(new.b_a) <= 0.02 + 1e-15
    assert np.linalg.norm(new.b_g) <= 0.01 + 1e-15
    gyro, accel = np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.0, 9.81])
    a = propagate(new, gyro, accel, 10**8, ROS_GRAVITY)
    b = propagate(
        replace(new, b_g=np.zeros(3), b_a=np.zeros(3)),
        gyro - new.b_g,
        accel - new.b_a,
        10**8,
        ROS_GRAVITY,
    )
    assert np.allclose(a.R, b.R)
    assert np.allclose(a.v, b.v)
    assert np.allclose(a.x, b.x)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 8))
def test_misalignment_recovers_a_small_rotation(seed: int, n: int) -> None:
    """eps of the centred landmark vectors is the body rotation between them (1st order)."""
    rng = np.random.default_rng(seed)
    y = rng.normal(size=(n, 3)) * 3
    if np.linalg.matrix_rank(y - y.mean(axis=0)) < 2:
        return
    eps = rng.normal(size=3) * 1e-4
    y_hat = y @ so3.exp(eps)  # y^ = exp(-eps) y: the estimate is rotated by eps
    est = _misalignment(y, y_hat)
    if np.linalg.matrix_rank(y - y.mean(axis=0)) == 3:
        # the regularisation (1e-3 trace M) biases it by at most reg / lambda_min(M)
        yc = y - y.mean(axis=0)
        M = np.sum(yc * yc) * np.eye(3) - yc.T @ yc
        bias = 1e-3 * np.trace(M) / np.linalg.eigvalsh(M)[0]
        assert np.linalg.norm(est - eps) < (bias + 1e-3) * np.linalg.norm(eps)


def _bias_step(state: ObserverState, y: np.ndarray, bias: BiasSettings) -> ObserverState:
    settings_ = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY, bias=bias)
    new, _ = correct(state, state.ids, y, 0.05, settings_)
    return new


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.01, 1.0))
def test_settle_scales_the_bias_integrators_by_settle_over_rho_squared(
    seed: int, settle: float
) -> None:
    """Below ``settle`` nothing changes; above, the bias step is ``(settle/rho)^2`` of it."""
    rng = np.random.default_rng(seed)
    state, y = _frame_state()
    state = replace(state, b_g=rng.normal(size=3) * 1e-3, b_a=rng.normal(size=3) * 1e-3)
    shifted = y + rng.normal(size=y.shape) * rng.uniform(0.001, 2.0)
    r = shifted @ state.R.T - (state.p - state.x)
    rho = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
    base = BiasSettings(k_tilt=0.3, k_map=0.5, k_accel=2.0, gyro_max=1e9, accel_max=1e9)
    free = _bias_step(state, shifted, base)
    held = _bias_step(state, shifted, replace(base, settle=settle))
    w = min(1.0, (settle / rho) ** 2)
    for b in ("b_g", "b_a"):
        step_free = getattr(free, b) - getattr(state, b)
        step_held = getattr(held, b) - getattr(state, b)
        assert np.allclose(step_held, w * step_free, rtol=1e-9, atol=1e-15)
    # the robot state and the map do not depend on it
    assert np.array_equal(held.R, free.R)
    assert np.array_equal(held.p, free.p)


def _random_frames(
    rng: np.random.Generator, n_ids: int, frames: int
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    out = []
    for _ in range(frames):
        ids = np.flatnonzero(rng.random(n_ids) < 0.4).astype(np.int64) + 1
        out.append((ids, rng.normal(size=(len(ids), 3)) * 3.0, float(rng.uniform(0.0, 0.3))))
    return out


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 3.0))
def test_warmup_reinitialises_each_provisional_landmark_once(seed: int, warmup: float) -> None:
    """Landmarks first seen before ``warmup`` s of corrections are provisional; the first
    frame after it that sees one re-initialises it (zero innovation) and clears the flag;
    later landmarks are never provisional; ``elapsed`` is the sum of the ``h``."""
    rng = np.random.default_rng(seed)
    settings_ = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY, warmup=warmup)
    state = initial_state(0, so3.exp(rng.normal(size=3)), rng.normal(size=3), rng.normal(size=3))
    total = 0.0
    for ids, y, h in _random_frames(rng, 8, 40):
        before = state.landmark_index()
        was = {int(i): bool(state.provisional[j]) for i, j in before.items()}
        after_warmup = state.elapsed >= warmup
        state, corr = correct(state, ids, y, h, settings_)
        total += h
        assert state.elapsed == pytest.approx(total, abs=1e-12)
        assert len(state.provisional) == len(state.ids)
        index = state.landmark_index()
        for k, i in enumerate(ids.tolist()):
            flag = bool(state.provisional[index[i]])
            if i not in before:
                assert flag == (warmup > 0.0 and not after_warmup)
            elif was[i] and after_warmup and warmup > 0.0:
                assert not flag
                if h > 0.0:
                    assert np.allclose(corr.innovations[k], 0.0, atol=1e-12)
            else:
                assert flag == was[i]


def test_warmup_zero_is_the_correction_without_it() -> None:
    rng = np.random.default_rng(3)
    on = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY, warmup=0.0)
    state = initial_state(0)
    for ids, y, h in _random_frames(rng, 6, 30):
        state, _ = correct(state, ids, y, h, on)
        assert not np.any(state.provisional)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.1, 30.0))
def test_k_rot_attributes_the_horizontal_innovation_by_the_body_rate(
    seed: int, k_rot: float
) -> None:
    """``k_rot > 0``: the mean innovation along gravity goes to ``b^_a`` (``k_accel``), the
    horizontal part as ``-k_rot omega_b x R^T s_h``, with the body rate ``omega_b`` since the
    last correction, ``vee(A - A^T) / 2h``, ``A = R_last^T R^`` (docs/observer.md, 5)."""
    rng = np.random.default_rng(seed)
    state, y = _frame_state()
    phi = rng.normal(size=3) * 0.05
    state = replace(state, R_last=state.R @ so3.exp(-phi), b_a=rng.normal(size=3) * 1e-3)
    shifted = y + rng.normal(size=y.shape) * 0.05
    bias = BiasSettings(k_accel=2.0, k_rot=k_rot, gyro_max=1e9, accel_max=1e9)
    settings_ = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY, bias=bias)
    h = 0.05
    new, corr = correct(state, state.ids, shifted, h, settings_)
    mean = corr.innovations.mean(axis=0)
    d = ROS_GRAVITY.d
    along = d * (d @ mean)
    angle = float(np.linalg.norm(phi))
    rate = np.sin(angle) * phi / angle / h
    want = h * 2.0 * (new.R.T @ along) - h * k_rot * np.cross(rate, new.R.T @ (mean - along))
    assert np.allclose(new.b_a - state.b_a, want, rtol=1e-9, atol=1e-15)
    # no rotation since the last correction: only the component along gravity
    still, corr = correct(replace(state, R_last=state.R), state.ids, shifted, h, settings_)
    step = still.R @ (still.b_a - state.b_a)
    assert np.allclose(np.cross(step, d), 0.0, atol=1e-15)
    assert np.linalg.norm(step) > 0.0


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.01, 10.0))
def test_rot_after_starts_the_k_rot_step_late(seed: int, after: float) -> None:
    """``rot_after``: no ``k_rot`` step while ``elapsed < rot_after`` (only the component
    along gravity, ``k_accel``), the plain one from then on."""
    rng = np.random.default_rng(seed)
    state, y = _frame_state()
    phi = rng.normal(size=3) * 0.05
    state = replace(state, R_last=state.R @ so3.exp(-phi))
    shifted = y + rng.normal(size=y.shape) * 0.05
    late = BiasSettings(k_accel=2.0, k_rot=5.0, gyro_max=1e9, accel_max=1e9, rot_after=after)
    now = replace(late, rot_after=0.0)
    on = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY, bias=late)
    early, _ = correct(replace(state, elapsed=0.99 * after), state.ids, shifted, 0.05, on)
    step = early.R @ (early.b_a - state.b_a)
    assert np.allclose(np.cross(step, ROS_GRAVITY.d), 0.0, atol=1e-15)
    then, _ = correct(replace(state, elapsed=after), state.ids, shifted, 0.05, on)
    ref, _ = correct(replace(state, elapsed=after), state.ids, shifted, 0.05, replace(on, bias=now))
    assert np.array_equal(then.b_a, ref.b_a)
    assert not np.allclose(then.b_a, early.b_a)


@settings(max_examples=20, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.floats(0.5, 100.0),
    st.floats(0.0, 1.0),
    st.floats(0.0, 30.0),
    st.floats(0.0, 200.0),
)
def test_decay_scales_every_bias_step(
    seed: int, tau: float, floor: float, after: float, elapsed: float
) -> None:
    """``decay``: every bias increment is the undecayed one times
    ``max(floor, tau / (tau + max(0, elapsed - after)))`` (clamps out of reach)."""
    rng = np.random.default_rng(seed)
    state, y = _frame_state()
    state = replace(state, R_last=state.R @ so3.exp(rng.normal(size=3) * 0.05), elapsed=elapsed)
    shifted = y + rng.normal(size=y.shape) * 0.05
    held = BiasSettings(k_tilt=0.5, k_map=0.3, k_accel=2.0, k_rot=5.0, gyro_max=1e9, accel_max=1e9)
    decayed = replace(held, decay=tau, decay_floor=floor, decay_after=after)
    base = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY, bias=held)
    a, _ = correct(state, state.ids, shifted, 0.05, base)
    b, _ = correct(state, state.ids, shifted, 0.05, replace(base, bias=decayed))
    factor = max(floor, tau / (tau + max(elapsed - after, 0.0)))
    assert np.allclose(b.b_g - state.b_g, factor * (a.b_g - state.b_g), rtol=1e-9, atol=1e-15)
    assert np.allclose(b.b_a - state.b_a, factor * (a.b_a - state.b_a), rtol=1e-9, atol=1e-15)
    assert np.array_equal(b.R, a.R)  # the robot and the map are not affected
    assert np.array_equal(b.p, a.p)
    assert not np.allclose(a.b_a, state.b_a)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.01, 10.0))
def test_hold_keeps_the_biases_until_it_ends(seed: int, hold: float) -> None:
    """``hold``: no bias update while ``elapsed < hold``, the unheld one from then on;
    the robot and the map are not affected."""
    rng = np.random.default_rng(seed)
    state, y = _frame_state()
    state = replace(state, R_last=state.R @ so3.exp(rng.normal(size=3) * 0.05))
    shifted = y + rng.normal(size=y.shape) * 0.05
    free = BiasSettings(k_tilt=0.5, k_map=0.3, k_accel=2.0, k_rot=5.0)
    on = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY, bias=replace(free, hold=hold))
    off = replace(on, bias=free)
    early = replace(state, elapsed=0.99 * hold)
    held, _ = correct(early, state.ids, shifted, 0.05, on)
    moved, _ = correct(early, state.ids, shifted, 0.05, off)
    assert np.array_equal(held.b_g, state.b_g)
    assert np.array_equal(held.b_a, state.b_a)
    assert not np.array_equal(moved.b_a, state.b_a)
    for name in ("R", "v", "x", "p"):
        assert np.array_equal(getattr(held, name), getattr(moved, name))
    late = replace(state, elapsed=hold)
    a, _ = correct(late, state.ids, shifted, 0.05, on)
    b, _ = correct(late, state.ids, shifted, 0.05, off)
    assert np.array_equal(a.b_g, b.b_g)
    assert np.array_equal(a.b_a, b.b_a)


def test_r_last_is_the_attitude_after_each_correction() -> None:
    """``R_last`` follows every correction with ``h > 0`` (also empty or gated-out frames),
    not a frame of ``h = 0``; a new state has none (zeros: no body rate)."""
    state, y = _frame_state()
    assert not np.any(state.R_last)
    settings_ = ObserverSettings(Gains(1, 2, 2, 2), ROS_GRAVITY, bias=BiasSettings(k_rot=5.0))
    new, _ = correct(state, state.ids, y + 0.1, 0.05, settings_)
    assert np.array_equal(new.R_last, new.R)
    assert not np.array_equal(new.R, state.R)
    moved = replace(new, R=new.R @ so3.exp(np.array([0.0, 0.0, 0.01])))
    same, _ = correct(moved, moved.ids, y, 0.0, settings_)
    assert np.array_equal(same.R_last, new.R)
    empty, _ = correct(moved, np.zeros(0, np.int64), np.zeros((0, 3)), 0.05, settings_)
    assert np.array_equal(empty.R_last, moved.R)
