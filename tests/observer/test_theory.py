"""Properties of Theorem 1 and its proof (``observer.theory``), for d = e3, -e3 and random d."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.errors import ObserverError
from lislam_cli.observer import theory
from lislam_cli.observer.gains import PAPER_GRAVITY, ROS_GRAVITY, Gains, Gravity

Array = NDArray[np.float64]
State = tuple[Array, Array, Array, Array]  # (R, v, x, p) with p of shape (n, 3)
Problem = tuple[int, Gains, Gravity, np.random.Generator]

DIRECTIONS = ("e3", "-e3", "random")
N_EXAMPLES = 40
SETTINGS = settings(max_examples=N_EXAMPLES, deadline=None, database=None)


# --------------------------------------------------------------------------------------
# Strategies and helpers
# --------------------------------------------------------------------------------------


def make_gravity(kind: str, rng: np.random.Generator) -> Gravity:
    g = float(rng.uniform(1.0, 20.0))
    if kind == "e3":
        return Gravity(g, (0.0, 0.0, 1.0))
    if kind == "-e3":
        return Gravity(g, (0.0, 0.0, -1.0))
    while True:
        d = rng.normal(size=3)
        if np.linalg.norm(d) > 0.1:
            return Gravity.from_vector(g * d / np.linalg.norm(d))


@st.composite
def gains_for(draw: st.DrawFn, n: int, hi: float = 5.0) -> Gains:
    """Admissible gains for n landmarks, k_x possibly negative (k_p + n k_x > 0)."""
    k_R = draw(st.floats(0.1, hi))
    k_v = draw(st.floats(0.1, hi))
    k_p = draw(st.floats(0.1, hi))
    k_x = draw(st.floats(-0.9 * k_p / n, hi))
    return Gains(k_R, k_v, k_x, k_p)


@st.composite
def problems(draw: st.DrawFn, n_max: int = 6) -> Problem:
    n = draw(st.integers(1, n_max))
    gains = draw(gains_for(n))
    kind = draw(st.sampled_from(DIRECTIONS))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return n, gains, make_gravity(kind, rng), rng


def random_state(rng: np.random.Generator, n: int, scale: float = 2.0) -> State:
    R = so3.exp(rng.normal(size=3))
    return (
        R,
        scale * rng.normal(size=3),
        scale * rng.normal(size=3),
        scale * rng.normal(size=(n, 3)),
    )


def rotation_about(d: Array, theta: float) -> Array:
    return so3.exp(theta * d)


def kron_lyapunov(A: Array) -> Array:
    m = A.shape[0]
    eye = np.eye(m)
    op = np.kron(eye, A) + np.kron(A, eye)
    return np.asarray(np.linalg.solve(op, -eye.reshape(-1)).reshape(m, m), dtype=np.float64)


class Scenario(NamedTuple):
    """A true state, an estimate, constant inputs, gains and gravity."""

    true: State
    est: State
    omega: Array
    a: Array
    gains: Gains
    gravity: Gravity


def random_scenario(problem: Problem) -> Scenario:
    n, gains, gravity, rng = problem
    true, est = random_state(rng, n), random_state(rng, n)
    return Scenario(true, est, rng.normal(size=3), 3.0 * rng.normal(size=3), gains, gravity)


def step(state: State, deriv: theory.StateDerivative, eps: float) -> State:
    """A step along the vector field; the attitude uses the exact exponential."""
    R, v, x, p = state
    body = so3.vee(R.T @ deriv.rotation)
    return (
        R @ so3.exp(eps * body),
        v + eps * deriv.velocity,
        x + eps * deriv.position,
        p + eps * deriv.landmarks,
    )


def fields(sc: Scenario) -> tuple[theory.StateDerivative, theory.StateDerivative]:
    sys = theory.system_vector_field(*sc.true, sc.omega, sc.a, sc.gravity)
    obs = theory.observer_vector_field(*sc.true, *sc.est, sc.omega, sc.a, sc.gains, sc.gravity)
    return sys, obs


def flow_derivative(f: Callable[[State, State], float], sc: Scenario) -> float:
    """d/dt f(X(t), X_hat(t)) at t = 0 by Richardson-extrapolated central differences.

    Both states move along their own vector fields (eq. (system_dynamics) and the observer);
    the step is scaled to the fastest rate so the truncation error is ~(h rate)^4.
    """
    sys, obs = fields(sc)
    rates = [
        float(np.linalg.norm(so3.vee(sc.true[0].T @ sys.rotation))),
        float(np.linalg.norm(so3.vee(sc.est[0].T @ obs.rotation))),
    ]
    size = 1.0 + max(
        float(np.abs(np.concatenate([c.ravel() for c in s[1:]])).max()) for s in (sc.true, sc.est)
    )
    speed = max(
        float(np.abs(np.concatenate([c.ravel() for c in dd[1:]])).max()) for dd in (sys, obs)
    )
    h = 1e-3 / (1.0 + max(rates) + speed / size)

    def central(eps: float) -> float:
        plus = f(step(sc.true, sys, eps), step(sc.est, obs, eps))
        minus = f(step(sc.true, sys, -eps), step(sc.est, obs, -eps))
        return (plus - minus) / (2.0 * eps)

    return (4.0 * central(h / 2.0) - central(h)) / 3.0


def errors_of(true: State, est: State, gains: Gains, gravity: Gravity) -> tuple[Array, Array]:
    n = true[3].shape[0]
    V = theory.translation_matrix(*true[1:])
    V_hat = theory.translation_matrix(*est[1:])
    VZ = theory.v_z(gains, n, gravity)
    R_E, _ = theory.total_error(true[0], V, est[0], V_hat, VZ)
    return theory.base_error(R_E, V, V_hat, VZ, gravity)


# --------------------------------------------------------------------------------------
# Structural identities
# --------------------------------------------------------------------------------------


@settings(max_examples=12, deadline=None, database=None)
@given(st.integers(1, 12))
def test_structural_identities(n: int) -> None:
    Pi, Cp, C = theory.pi_matrix(n), theory.c_prime(n), theory.c_matrix(n)
    np.testing.assert_array_equal(Pi @ Cp, C)
    np.testing.assert_array_equal(Pi @ theory.s_n_prime(n), theory.s_n(n) @ Pi)
    gains = Gains(1.0, 2.0, -0.5 / n, 1.0)
    np.testing.assert_array_equal(theory.k_z_matrix(gains, n) @ Pi, np.zeros((n + 2, n + 1)))
    # A = C' K Pi - S_N' (proof of item 2)
    expected = Cp @ theory.k_matrix(gains, n) @ Pi - theory.s_n_prime(n)
    np.testing.assert_allclose(theory.a_matrix(gains, n), expected, atol=1e-15)


@SETTINGS
@given(problems())
def test_projection_matrix_form(problem: Problem) -> None:
    n, _, gravity, rng = problem
    R, v, x, p = random_state(rng, n)
    V = theory.translation_matrix(v, x, p)
    base = theory.project(R, v, x, p, gravity)
    body = -R.T @ V @ theory.pi_matrix(n)
    np.testing.assert_allclose(body[:, 0], base.velocity, atol=1e-12)
    np.testing.assert_allclose(body[:, 1:].T, base.landmarks, atol=1e-12)
    np.testing.assert_allclose(base.eta, R.T @ gravity.d, atol=1e-15)
    # Y = -R^T V C = (-R^T V Pi) C'  (eq. (lie-group_measurements), eq. (Y_matrix_dfn))
    Y = -R.T @ V @ theory.c_matrix(n)
    np.testing.assert_allclose(Y, body @ theory.c_prime(n), atol=1e-12)
    np.testing.assert_allclose(Y.T, (p - x) @ R, atol=1e-12)


# --------------------------------------------------------------------------------------
# Item 1: Z constant
# --------------------------------------------------------------------------------------


@SETTINGS
@given(problems(n_max=12))
def test_v_z_makes_z_constant(problem: Problem) -> None:
    n, gains, gravity, _ = problem
    VZ = theory.v_z(gains, n, gravity)
    WG = theory.w_g(n, gravity)
    M = theory.c_matrix(n) @ theory.k_matrix(gains, n) + theory.k_z_matrix(gains, n)
    scale = float(np.abs(VZ).max()) * float(np.abs(M).max()) + gravity.magnitude
    np.testing.assert_allclose(VZ @ (M - theory.s_n(n)), -WG, atol=1e-13 * scale)
    dVZ = WG - theory.w_gamma(gains, n, gravity) - VZ @ theory.s_n(n)
    np.testing.assert_allclose(dVZ, 0.0, atol=1e-13 * scale)
    # V_Z = -W_G (CK + K_Z - S_N)^-1, the unique constant solution (proof of item 1)
    solved = np.linalg.solve((M - theory.s_n(n)).T, -WG.T).T
    np.testing.assert_allclose(solved, VZ, atol=1e-9 * float(np.abs(VZ).max()))
    # V_Z is d times a row (proof of item 4)
    np.testing.assert_allclose(np.cross(gravity.d, VZ.T), 0.0, atol=1e-12 * scale)


# --------------------------------------------------------------------------------------
# Item 2: A, its spectrum, P
# --------------------------------------------------------------------------------------


def expected_charpoly(gains: Gains, n: int) -> Array:
    poly = np.array([1.0])
    for _ in range(n - 1):
        poly = np.polymul(poly, [1.0, gains.k_p])
    return np.asarray(
        np.polymul(poly, [1.0, gains.k_p + n * gains.k_x, n * gains.k_v]), dtype=np.float64
    )


@settings(max_examples=60, deadline=None, database=None)
@given(st.integers(1, 8).flatmap(lambda n: st.tuples(st.just(n), gains_for(n))))
def test_characteristic_polynomial_small(case: tuple[int, Gains]) -> None:
    n, gains = case
    got = np.real(np.poly(theory.a_matrix(gains, n)))
    want = expected_charpoly(gains, n)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-9 * float(np.abs(want).max()))


@settings(max_examples=30, deadline=None, database=None)
@given(
    st.integers(9, 50).flatmap(lambda n: st.tuples(st.just(n), gains_for(n))),
    st.complex_numbers(max_magnitude=10.0, allow_nan=False, allow_infinity=False),
)
def test_characteristic_polynomial_large(case: tuple[int, Gains], s: complex) -> None:
    n, gains = case
    A = theory.a_matrix(gains, n).astype(np.complex128)
    sign, logabs = np.linalg.slogdet(s * np.eye(n + 1) - A)
    quad = s * s + (gains.k_p + n * gains.k_x) * s + n * gains.k_v
    lin = s + gains.k_p
    if abs(quad) < 1e-8 or abs(lin) < 1e-8:
        return
    want = (n - 1) * np.log(lin) + np.log(quad)
    assert logabs == pytest.approx(want.real, rel=1e-9, abs=1e-8)
    assert np.angle(sign * np.exp(-1j * want.imag)) == pytest.approx(0.0, abs=1e-7)


@settings(max_examples=60, deadline=None, database=None)
@given(st.integers(1, 50).flatmap(lambda n: st.tuples(st.just(n), gains_for(n))))
def test_a_is_hurwitz(case: tuple[int, Gains]) -> None:
    n, gains = case
    eig = np.linalg.eigvals(theory.a_matrix(gains, n))
    assert float(eig.real.max()) < 0.0


def defective_gains(n: int, k_p: float, kind: str) -> Gains:
    """Gains making A defective (double root) or k_p a root of the quadratic."""
    if kind == "double":  # (k_p + n k_x)^2 = 4 n k_v
        k_x = 0.3
        a = k_p + n * k_x
        return Gains(1.0, a * a / (4.0 * n), k_x, k_p)
    if kind == "kp_root":  # k_p^2 - (k_p + n k_x) k_p + n k_v = 0
        k_x = 0.7
        return Gains(1.0, k_p * k_x, k_x, k_p)
    # both: a double root at -k_p, so -k_p has multiplicity n+1
    return Gains(1.0, k_p * k_p / n, k_p / n, k_p)


def check_p(gains: Gains, n: int) -> Array:
    A = theory.a_matrix(gains, n)
    P = theory.lyapunov_p(gains, n)
    assert P.shape == (n + 1, n + 1)
    np.testing.assert_array_equal(P, P.T)
    residual = A @ P + P @ A.T + np.eye(n + 1)
    scale = 1.0 + float(np.abs(A).max()) * float(np.abs(P).max())
    assert float(np.abs(residual).max()) <= 1e-12 * scale
    assert float(np.linalg.eigvalsh(P).min()) > 0.0
    return P


@settings(max_examples=60, deadline=None, database=None)
@given(st.integers(1, 40).flatmap(lambda n: st.tuples(st.just(n), gains_for(n, hi=20.0))))
def test_lyapunov_p_solves_equation(case: tuple[int, Gains]) -> None:
    n, gains = case
    check_p(gains, n)


@pytest.mark.parametrize("kind", ["double", "kp_root", "both"])
@pytest.mark.parametrize("n", [1, 2, 3, 5, 6, 40])
@pytest.mark.parametrize("k_p", [0.5, 4.0])
def test_lyapunov_p_defective(kind: str, n: int, k_p: float) -> None:
    gains = defective_gains(n, k_p, kind)
    P = check_p(gains, n)
    if n <= 6:
        np.testing.assert_allclose(
            P, kron_lyapunov(theory.a_matrix(gains, n)), rtol=1e-9, atol=1e-12
        )


@settings(max_examples=60, deadline=None, database=None)
@given(st.integers(1, 6).flatmap(lambda n: st.tuples(st.just(n), gains_for(n, hi=20.0))))
def test_lyapunov_p_matches_kronecker(case: tuple[int, Gains]) -> None:
    n, gains = case
    P = theory.lyapunov_p(gains, n)
    ref = kron_lyapunov(theory.a_matrix(gains, n))
    np.testing.assert_allclose(P, ref, rtol=1e-8, atol=1e-10 * float(np.abs(ref).max()))


@pytest.mark.slow
def test_lyapunov_p_large_n_costs_like_a_pass_over_the_matrix() -> None:
    """The structured solve is O(n^2): measured against one elementwise pass over an
    (n+1)^2 array in the same run (a ratio, not a time; a dense O(n^3) solve would be
    about 1000 such passes at n = 1000)."""
    gains = Gains(2.0, 2.0, -0.0039, 4.0)  # k_p + n k_x = 0.1 > 0
    solve, sweep = [], []
    for n in (1000, 1001, 1002):  # distinct n: lyapunov_p caches by (gains, n)
        A = theory.a_matrix(gains, n)
        start = time.perf_counter()
        _ = A + A.T  # the baseline: one pass over the matrix
        sweep.append(time.perf_counter() - start)
        start = time.perf_counter()
        theory.lyapunov_p(gains, n)
        solve.append(time.perf_counter() - start)
    assert min(solve) < 100.0 * min(sweep)
    n = 1000
    P = theory.lyapunov_p(gains, n)
    A = theory.a_matrix(gains, n)
    residual = A @ P + P @ A.T + np.eye(n + 1)
    assert float(np.abs(residual).max()) <= 1e-11 * float(np.abs(P).max())
    assert float(np.linalg.eigvalsh(P).min()) > 0.0
    assert not P.flags.writeable
    assert theory.lyapunov_p(gains, n) is P  # cached


def test_inadmissible_gains_rejected() -> None:
    gains = Gains(1.0, 1.0, -0.5, 1.0)  # k_p + 2 k_x = 0
    with pytest.raises(ObserverError):
        theory.lyapunov_p(gains, 2)
    with pytest.raises(ObserverError):
        theory.c_matrix(0)


@SETTINGS
@given(problems(n_max=20))
def test_lyapunov_v_matches_dense(problem: Problem) -> None:
    n, gains, _, rng = problem
    V_e = rng.normal(size=(3, n + 1))
    P = theory.lyapunov_p(gains, n)
    dense = float(np.trace(V_e @ P @ V_e.T))
    assert theory.lyapunov_v(V_e, gains, n) == pytest.approx(dense, rel=1e-11)


# --------------------------------------------------------------------------------------
# Error dynamics along the flows of the system and the observer
# --------------------------------------------------------------------------------------


@SETTINGS
@given(problems())
def test_component_form_matches_matrix_form(problem: Problem) -> None:
    """The component form after Theorem 1 expands eq. (observer_arch) and eq. (correction_terms)."""
    sc = random_scenario(problem)
    n, gains, gravity = problem[0], sc.gains, sc.gravity
    obs = theory.observer_vector_field(*sc.true, *sc.est, sc.omega, sc.a, gains, gravity)
    R, v, x, p = sc.true
    R_hat = sc.est[0]
    V_hat = theory.translation_matrix(*sc.est[1:])
    C, K = theory.c_matrix(n), theory.k_matrix(gains, n)
    Y = -R.T @ theory.translation_matrix(v, x, p) @ C
    Y_hat = -R_hat.T @ V_hat @ C
    inn = R_hat @ (Y - Y_hat)
    np.testing.assert_allclose(
        theory.innovation(Y.T, R_hat, sc.est[2], sc.est[3]),
        inn.T,
        atol=1e-12 * (1 + np.abs(inn).max()),
    )
    omega_delta = gains.k_R * so3.hat(gravity.d) @ inn @ np.ones(n)
    W_delta = inn @ K
    W_U = np.zeros((3, n + 2))
    W_U[:, 0] = sc.a
    VZ = theory.v_z(gains, n, gravity)
    # dX_hat = X_hat U + G X_hat + [N, X_hat] + Z Delta Z^-1 X_hat with Z = (I, V_Z, I)
    dV_hat = (
        R_hat @ W_U
        + theory.w_g(n, gravity)
        - V_hat @ theory.s_n(n)
        + so3.hat(omega_delta) @ (V_hat - VZ)
        + W_delta
    )
    dR_hat = R_hat @ so3.hat(sc.omega) + so3.hat(omega_delta) @ R_hat
    np.testing.assert_allclose(obs.rotation, dR_hat, atol=1e-10 * (1 + np.abs(dR_hat).max()))
    got = theory.translation_matrix(obs.velocity, obs.position, obs.landmarks)
    np.testing.assert_allclose(got, dV_hat, atol=1e-10 * (1 + np.abs(dV_hat).max()))


def entry(which: int, i: int, j: int, VZ: Array) -> Callable[[State, State], float]:
    """The (i, j) entry of R_E (which = 0) or V_E (which = 1) as a function of the states."""

    def f(t: State, e: State) -> float:
        errs = theory.total_error(
            t[0], theory.translation_matrix(*t[1:]), e[0], theory.translation_matrix(*e[1:]), VZ
        )
        return float(errs[which][i, j])

    return f


@SETTINGS
@given(problems())
def test_total_error_dynamics(problem: Problem) -> None:
    """eq. (total_error_dyn) in components (proof of item 2).

    dR_E/dt = -R_E Omega_Delta^x and dV_E/dt = -V_E S_N + (I - R_E) W_Gamma - R_E W_Delta.
    """
    sc = random_scenario(problem)
    n, gains, gravity = problem[0], sc.gains, sc.gravity
    VZ = theory.v_z(gains, n, gravity)
    R_E, V_E = theory.total_error(
        sc.true[0],
        theory.translation_matrix(*sc.true[1:]),
        sc.est[0],
        theory.translation_matrix(*sc.est[1:]),
        VZ,
    )
    y = (sc.true[3] - sc.true[2]) @ sc.true[0]
    inn = theory.innovation(y, sc.est[0], sc.est[2], sc.est[3])
    omega_delta = gains.k_R * np.cross(gravity.d, inn.sum(axis=0))
    W_delta = inn.T @ theory.k_matrix(gains, n)
    dR_want = -R_E @ so3.hat(omega_delta)
    dV_want = (
        -V_E @ theory.s_n(n) + (np.eye(3) - R_E) @ theory.w_gamma(gains, n, gravity) - R_E @ W_delta
    )
    for which, want in ((0, dR_want), (1, dV_want)):
        tol = 1e-6 * (1.0 + float(np.abs(want).max()))
        for i, j in np.ndindex(*want.shape):
            got = flow_derivative(entry(which, i, j, VZ), sc)
            assert got == pytest.approx(want[i, j], abs=tol)


@SETTINGS
@given(problems())
def test_lyapunov_v_decrease(problem: Problem) -> None:
    """eq. (L_V_dyn): dL_V/dt = -|V_e^o|^2 along the flows."""
    sc = random_scenario(problem)
    n, gains, gravity = problem[0], sc.gains, sc.gravity

    def lv(t: State, e: State) -> float:
        return theory.lyapunov_v(errors_of(t, e, gains, gravity)[1], gains, n)

    _, V_e = errors_of(sc.true, sc.est, gains, gravity)
    want = -float(np.sum(V_e * V_e))
    assert flow_derivative(lv, sc) == pytest.approx(want, rel=1e-5)


@SETTINGS
@given(problems())
def test_lyapunov_decrease_bound(problem: Problem) -> None:
    """Proof of item 3: the exact dL/dt and the bound on it."""
    sc = random_scenario(problem)
    n, gains, gravity = problem[0], sc.gains, sc.gravity
    d, g = gravity.d, gravity.magnitude
    kR, kv = gains.k_R, gains.k_v

    def lyap(t: State, e: State) -> float:
        eta_e, V_e = errors_of(t, e, gains, gravity)
        return theory.lyapunov(eta_e, V_e, gains, n, gravity)

    eta, V_e = errors_of(sc.true, sc.est, gains, gravity)
    got = flow_derivative(lyap, sc)
    d_eta = np.cross(d, eta)
    d_sum = np.cross(d, V_e @ theory.c_prime(n) @ np.ones(n))
    q = theory.q_weight(gains, n, gravity)
    norm_v2 = float(np.sum(V_e * V_e))
    exact = -(kR * g / kv) * float(d_eta @ d_eta) + kR * float(d_eta @ d_sum) - q * norm_v2
    scale = (kR * g / kv) * float(d_eta @ d_eta) + q * norm_v2
    assert got == pytest.approx(exact, abs=1e-5 * scale)
    norm_v = math.sqrt(norm_v2)
    bound = (
        -(kR * g / kv) * (float(np.linalg.norm(d_eta)) - math.sqrt(n) * kv / g * norm_v) ** 2
        - n * kv * kR / g * norm_v2
    )
    assert got <= bound + 1e-5 * scale


# --------------------------------------------------------------------------------------
# Invariance, alignment, Lyapunov values
# --------------------------------------------------------------------------------------


def random_s(rng: np.random.Generator, gravity: Gravity) -> tuple[Array, Array]:
    return rotation_about(gravity.d, float(rng.uniform(-np.pi, np.pi))), 3.0 * rng.normal(size=3)


@SETTINGS
@given(problems())
def test_pi_invariant_under_alpha(problem: Problem) -> None:
    n, _, gravity, rng = problem
    X = random_state(rng, n)
    RS, xS = random_s(rng, gravity)
    moved = theory.alpha(RS, xS, *X)
    for a, b in zip(theory.project(*X, gravity), theory.project(*moved, gravity), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-11)
    # a rotation not about d does change pi (eta)
    axis = np.cross(gravity.d, rng.normal(size=3))
    tilted = theory.alpha(so3.exp(0.5 * axis / np.linalg.norm(axis)), xS, *X)
    assert float(np.linalg.norm(theory.project(*tilted, gravity).eta - X[0].T @ gravity.d)) > 1e-3


@SETTINGS
@given(problems())
def test_lyapunov_invariant_under_common_alpha(
    problem: Problem,
) -> None:
    n, gains, gravity, rng = problem
    X, X_hat = random_state(rng, n), random_state(rng, n)
    RS, xS = random_s(rng, gravity)
    before = theory.lyapunov_of_states(*X, *X_hat, gains, gravity)
    after = theory.lyapunov_of_states(
        *theory.alpha(RS, xS, *X), *theory.alpha(RS, xS, *X_hat), gains, gravity
    )
    assert after == pytest.approx(before, rel=1e-10)


@SETTINGS
@given(problems())
def test_alignment_recovers_frame_change(
    problem: Problem,
) -> None:
    n, gains, gravity, rng = problem
    X = random_state(rng, n)
    RS, xS = random_s(rng, gravity)
    X_hat = theory.alpha(RS, xS, *X)
    VZ = theory.v_z(gains, n, gravity)
    V = theory.translation_matrix(*X[1:])
    R_E, V_E = theory.total_error(X[0], V, X_hat[0], theory.translation_matrix(*X_hat[1:]), VZ)
    np.testing.assert_allclose(R_E, RS, atol=1e-12)  # R_E = R_S; (I - R_E) V_Z = 0
    np.testing.assert_allclose(V_E[:, 0], 0.0, atol=1e-11)
    np.testing.assert_allclose(V_E[:, 1:], np.tile(xS[:, None], (1, n + 1)), atol=1e-11)
    al = theory.alignment(R_E, V_E[:, 1], gravity)
    np.testing.assert_allclose(al.rotation, RS, atol=1e-12)
    np.testing.assert_allclose(al.translation, xS, atol=1e-12)
    for got, want in zip(al.apply(*X_hat), X, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)
    eta, V_e = theory.base_error(R_E, V, theory.translation_matrix(*X_hat[1:]), VZ, gravity)
    assert theory.lyapunov(eta, V_e, gains, n, gravity) == pytest.approx(0.0, abs=1e-18)


@SETTINGS
@given(problems())
def test_alignment_is_about_d(problem: Problem) -> None:
    _, _, gravity, rng = problem
    R_E = so3.exp(rng.normal(size=3))
    al = theory.alignment(R_E, rng.normal(size=3), gravity)
    np.testing.assert_allclose(al.rotation @ gravity.d, gravity.d, atol=1e-12)
    np.testing.assert_allclose(al.rotation.T @ al.rotation, np.eye(3), atol=1e-12)
    theta = theory.yaw_about(R_E, gravity)
    assert 0.0 <= theta < 2.0 * np.pi
    if np.allclose(gravity.d, [0.0, 0.0, 1.0]):
        paper = math.atan2(R_E[1, 0], R_E[0, 0]) % (2.0 * np.pi)
        assert math.cos(theta - paper) == pytest.approx(1.0, abs=1e-12)
    # the angle is additive for rotations about d: yaw(exp(phi d^x) R_E) = phi + yaw(R_E)
    phi = float(rng.uniform(-np.pi, np.pi))
    shifted = theory.yaw_about(rotation_about(gravity.d, phi) @ R_E, gravity)
    assert math.cos(shifted - theta - phi) == pytest.approx(1.0, abs=1e-10)


@SETTINGS
@given(problems())
def test_lyapunov_values(problem: Problem) -> None:
    n, gains, gravity, rng = problem
    X, X_hat = random_state(rng, n), random_state(rng, n)
    assert theory.lyapunov_of_states(*X, *X, gains, gravity) == pytest.approx(0.0, abs=1e-20)
    assert theory.lyapunov_of_states(*X, *X_hat, gains, gravity) >= 0.0
    zero = np.zeros((3, n + 1))
    assert theory.lyapunov(-gravity.d, zero, gains, n, gravity) == pytest.approx(2.0)
    # 1/2 |eta - d|^2 <= 2 on the sphere, with its maximum at -d
    eta = so3.exp(rng.normal(size=3)) @ gravity.d
    assert theory.lyapunov(eta, zero, gains, n, gravity) <= 2.0 + 1e-12
    # pi(E) = (R_E^T d, -R_E^T V_E Pi) (eq. (base_space_error))
    VZ = theory.v_z(gains, n, gravity)
    V, V_hat = theory.translation_matrix(*X[1:]), theory.translation_matrix(*X_hat[1:])
    R_E, V_E = theory.total_error(X[0], V, X_hat[0], V_hat, VZ)
    eta_e, V_e = theory.base_error(R_E, V, V_hat, VZ, gravity)
    np.testing.assert_allclose(V_e, -R_E.T @ V_E @ theory.pi_matrix(n), atol=1e-10)
    np.testing.assert_allclose(eta_e, R_E.T @ gravity.d, atol=1e-15)


# --------------------------------------------------------------------------------------
# Section 5's initial value
# --------------------------------------------------------------------------------------

SECTION5_LANDMARKS = np.array(
    [[0.5, 0.5, 0.0], [0.5, -0.5, 0.0], [-1.0, 0.5, 0.0], [1.0, 1.0, 0.0], [-1.2, -1.2, 0.0]]
)
SECTION5_GAINS = Gains(k_R=2.0, k_v=2.0, k_x=1.0, k_p=4.0)


def section5_l0(axis: Array) -> float:
    zero = np.zeros(3)
    return theory.lyapunov_of_states(
        np.eye(3),
        np.array([0.0, 1.0, 0.0]),
        np.array([1.0, 0.0, 1.0]),
        SECTION5_LANDMARKS,
        so3.exp(0.25 * np.pi * axis),
        zero,
        zero,
        np.zeros((5, 3)),
        SECTION5_GAINS,
        PAPER_GRAVITY,
    )


def test_section5_initial_lyapunov_value() -> None:
    """L(0) = 213.26 with R_hat(0) = exp(0.25 pi a^x), a = (1, 1, 1) not normalised."""
    assert section5_l0(np.ones(3)) == pytest.approx(213.26, abs=0.01)
    # the normalised axis does not reproduce the paper's value
    assert section5_l0(np.ones(3) / math.sqrt(3.0)) == pytest.approx(100.50, abs=0.01)


def test_section5_flipped_frame_same_value() -> None:
    """The same problem expressed z-up (ROS) gives the same L(0): L is frame-covariant."""
    flip = np.diag([1.0, -1.0, -1.0])  # rotation by pi about e1 maps e3 -> -e3
    zero = np.zeros(3)
    value = theory.lyapunov_of_states(
        flip,
        flip @ np.array([0.0, 1.0, 0.0]),
        flip @ np.array([1.0, 0.0, 1.0]),
        SECTION5_LANDMARKS @ flip.T,
        flip @ so3.exp(0.25 * np.pi * np.ones(3)),
        zero,
        zero,
        np.zeros((5, 3)),
        SECTION5_GAINS,
        ROS_GRAVITY,
    )
    assert value == pytest.approx(section5_l0(np.ones(3)), rel=1e-12)
