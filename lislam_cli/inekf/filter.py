"""Right-invariant EKF for landmark-inertial SLAM: the numpy reference.

The state ``X = (R, v, x, p_1..p_n)`` lives in ``SE_{2+n}(3)`` (Barrau & Bonnabel 2017,
eq. (3); Hartley et al. 2020, section IV), with the IMU biases ``b = (b_g, b_a)`` beside
it. The right-invariant error ``X = exp(xi) X^`` gives, to first order,
``R = exp(xi_R) R^``, ``v = v^ + xi_R x v^ + xi_v`` and likewise for ``x`` and every
``p_i``; the bias error is ``zeta = b - b^``. Its dynamics (Hartley 2020, eq. (31)) are

    d xi_R = -R^ zeta_g,                 d xi_v = g x xi_R - v^ x R^ zeta_g - R^ zeta_a,
    d xi_x = xi_v - x^ x R^ zeta_g,      d xi_p = -p^ x R^ zeta_g,

so a landmark's error moves only through the gyro bias (and the gyro noise). Written in
the coordinates ``e = (xi_R, xi_v, xi_x, zeta_g, zeta_a, e_1..e_n)`` with
``e_i = xi_p_i - p^_i x xi_R = p_i - p^_i`` (the landmarks' plain Euclidean errors, a
linear change of basis ``xi = T(p^) e``), the landmark errors are constant during
propagation: the transition matrix is ``blockdiag(Phi, I)`` with the 15x15 robot block
``Phi`` and the process noise enters the robot block only. The covariance ``P`` of ``e``
is therefore propagated per IMU sample in its robot rows and columns alone
(``P_rr <- Phi (P_rr + Q) Phi^T``, ``P_rl <- Phi P_rl``), exactly the right-invariant
filter's ``Phi_xi P_xi Phi_xi^T + Phi_xi G Q_c G^T Phi_xi^T h`` (Hartley's discretisation,
``G`` the adjoint of ``X^``) in the other basis.

A frame of landmark measurements ``y_i = R^T (p_i - x) + n`` is a right-invariant
observation: the innovation ``z_i = R^ y_i - (p^_i - x^) = xi_p_i - xi_x + R^ n``
(Barrau & Bonnabel 2015, eq. (8)), i.e. ``H_i e = p^_i x xi_R - xi_x + e_i``. All known
landmarks of the frame are stacked, the update is Kalman's with Joseph's form, the
state is retracted by ``X^ <- exp(K z) X^``, ``b^ <- b^ + K_b z``, and ``P`` is moved to
the basis of the new landmark estimates. Landmarks seen for the first time are then
added at ``p^ = x^ + R^ y`` with ``e_new = xi_x - p^ x xi_R - R^ n`` (their covariance and
cross terms from it).

The camera-IMU rotation (opt-in, ``InekfSettings.extrinsic_rotation`` > 0). A detection
arrives in the IMU frame through the configured extrinsic; a constant correction ``C``
remains: ``y = C^T R^T (p - x) + n`` (the smoother's model ``X^-1 L = C y``), with the
error ``C = exp(dc) C^`` (about the IMU axes, as the smoother reports it). The
landmarks are seen from the rotated frame ``D = R C``: ``y = D^T (p - x) + n`` is the
same right-invariant observation with ``D`` in place of ``R``. So the invariant error is
taken on ``(D, v, x, p)``, ``D = exp(xi_R) D^`` (``D^ = R^ C^``), and ``C`` enters the
dynamics as the biases do: ``D' = D (C^T w)x``, ``v' = D C^T a + g`` and, to first
order, ``C^T w = C^T (w^ - zeta_g) ~ C^^T (w^ - zeta_g + w^ x dc)`` (likewise ``a``):
``dc`` is a bias error ``zeta_g = -w^ x dc``, ``zeta_a = -a^ x dc``, i.e. the columns
``B_c = -B_g w^x - B_a a^x`` of the bias input (``w^ = gyro - b^_g``, ``a^ = accel -
b^_a``), constant in propagation (no noise: a fixed mount). The innovation
``z = R^ C^ y - (p^ - x^)``, ``H``, the landmarks' initialisation ``p^ = x^ + R^ C^ y``
and the noise ``R^ C^ N C^T R^T`` are the plain filter's with ``D^`` (``H`` has no
``dc`` column: ``dc`` is seen through the IMU); the retraction is ``D^ <- exp(d_R) D^``,
``C^ <- exp(d_c) C^``, i.e. ``R^ <- exp(d_R) R^ exp(-d_c)``. (A first form with the
error on ``R`` and ``dc`` in ``H``, ``(p^ - x^) x R^ dc``, was consistent to first order
but overconfident: on a 10-s figure eight with 1 cm detection noise and no rotation it
reported 0.08 deg standard deviations around a 0.5 deg error.) The robot block is then
18 rows (``dc`` after the biases) whose last three are constant.

Row layout of ``P``: ``xi_R`` 0:3, ``xi_v`` 3:6, ``xi_x`` 6:9, ``zeta_g`` 9:12,
``zeta_a`` 12:15; with the rotation estimated ``dc`` 15:18; then landmark ``j`` at
``base + 3j`` (``base`` = 15, or 18 with ``dc``: :attr:`InekfState.base`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.errors import ConfigError, ObserverError
from lislam_cli.observer.gains import ROS_GRAVITY, Gravity
from lislam_cli.observer.reference import held_flow, require_unique_ids

__all__ = [
    "EXTRINSIC",
    "ROBOT",
    "HandoverSettings",
    "ImuNoise",
    "InekfCorrection",
    "InekfSettings",
    "InekfState",
    "InitialStd",
    "correct",
    "flow",
    "initial_state",
    "measurement_noise",
    "process_noise",
    "propagate",
    "transition",
]

Array = NDArray[np.float64]
IdArray = NDArray[np.int64]

ROBOT = 15  # rows of the robot block: attitude, velocity, position, gyro and accel bias
EXTRINSIC = 3  # rows of the camera-IMU rotation's error dc (ROBOT:ROBOT + 3) when estimated


def _positive(owner: str, values: dict[str, float]) -> None:
    for name, value in values.items():
        if isinstance(value, bool) or not (math.isfinite(value) and value > 0.0):
            raise ConfigError(f"{owner}.{name} must be a finite number > 0, got {value!r}")


@dataclass(frozen=True)
class ImuNoise:
    """The IMU's noise in a datasheet's units (continuous-time densities)."""

    gyro: float = 0.01  # [rad/s/sqrt(Hz)] gyro white noise density
    accel: float = 0.1  # [m/s^2/sqrt(Hz)] accelerometer white noise density
    gyro_bias: float = 1e-4  # [rad/s^2/sqrt(Hz)] gyro bias random walk
    accel_bias: float = 1e-3  # [m/s^3/sqrt(Hz)] accelerometer bias random walk

    def __post_init__(self) -> None:
        _positive("inekf.imu", vars(self))


@dataclass(frozen=True)
class InitialStd:
    """Standard deviations of the initial estimate (the initial ``P``, diagonal)."""

    attitude: float = 1.0  # [rad]
    velocity: float = 1.0  # [m/s]
    position: float = 1.0  # [m]
    gyro_bias: float = math.sqrt(0.1)  # [rad/s]
    accel_bias: float = math.sqrt(0.1)  # [m/s^2]

    def __post_init__(self) -> None:
        _positive("inekf.initial_std", vars(self))


#: ``handover.start``: where the filter the hand-over starts begins (``run.rewind``).
HANDOVER_STARTS = ("frame", "log")


@dataclass(frozen=True)
class HandoverSettings:
    """The filter started from another estimator's estimate (``estimator: observer+inekf``,
    ``docs/inekf.md``): the standard deviations of that estimate's errors (the start's
    ``P``, diagonal; the biases' from ``InitialStd``), the quantile of the chi-square test of
    the innovations against them and the degrees of freedom the test must have seen."""

    attitude: float = 0.1  # [rad]
    velocity: float = 0.5  # [m/s]
    position: float = 0.1  # [m]
    landmark: float = 0.1  # [m] every landmark of the map
    quantile: float = 0.99  # of chi-square(3 m) per frame of m known landmarks
    min_dof: float = 30.0  # consecutive passing frames until 3 m summed over them reaches it
    #: where the filter starts: ``frame`` (the frame where the test passed) or ``log`` (the
    #: log's first IMU sample, from that estimate carried back: ``run.rewind``)
    start: str = "frame"

    def __post_init__(self) -> None:
        _positive("handover", {k: v for k, v in vars(self).items() if k != "start"})
        if self.start not in HANDOVER_STARTS:
            raise ConfigError(
                f"handover.start must be one of {', '.join(HANDOVER_STARTS)}, got {self.start!r}"
            )
        if not self.quantile < 1.0:
            raise ConfigError(f"handover.quantile must be < 1, got {self.quantile!r}")


@dataclass(frozen=True)
class InekfSettings:
    """Everything the filter needs besides the state: gravity and the noise model."""

    gravity: Gravity = ROS_GRAVITY
    imu: ImuNoise = field(default_factory=ImuNoise)
    landmark: float = 0.01  # [m] landmark measurement noise, standard deviation per axis
    initial_std: InitialStd = field(default_factory=InitialStd)
    #: [rad] prior standard deviation of the camera-IMU rotation correction; 0: not estimated
    extrinsic_rotation: float = 0.0

    def __post_init__(self) -> None:
        _positive("inekf", {"landmark": self.landmark})
        e = self.extrinsic_rotation
        if isinstance(e, bool) or not (math.isfinite(e) and e >= 0.0):
            raise ConfigError(f"inekf.extrinsic_rotation must be a finite number >= 0, got {e!r}")

    @property
    def estimates_extrinsic(self) -> bool:
        """Whether the camera-IMU rotation is a state (``extrinsic_rotation`` > 0)."""
        return self.extrinsic_rotation > 0.0


@dataclass(frozen=True, eq=False)
class InekfState:
    """The estimate ``(X^, b^)`` and the covariance ``P`` of ``e`` (module docstring).

    ``ids[j]`` is the landmark of row ``j`` of ``p`` (``(n, 3)``, world frame), in the
    order of discovery; ``P`` is ``(base + 3n, base + 3n)``. ``C`` is the camera-IMU
    rotation estimate ``C^`` when it is estimated (``P`` rows 15:18), else None.
    """

    stamp_ns: int
    R: Array
    v: Array
    x: Array
    b_g: Array
    b_a: Array
    ids: IdArray
    p: Array
    P: Array
    C: Array | None = None

    @property
    def base(self) -> int:
        """The row of ``P`` where the landmarks start (15, or 18 with ``C``)."""
        return ROBOT if self.C is None else ROBOT + EXTRINSIC

    def landmark_index(self) -> dict[int, int]:
        """Map from landmark id to its row in ``p``."""
        return {int(i): j for j, i in enumerate(self.ids)}


@dataclass(frozen=True, eq=False)
class InekfCorrection:
    """What a frame did: ``innovations[j] = R^ y_j - (p^_j - x^)`` (world frame, before
    the update) for the known landmarks ``ids[j]``; ``new_ids`` were added."""

    stamp_ns: int
    ids: IdArray
    innovations: Array
    new_ids: IdArray


def initial_state(
    stamp_ns: int,
    settings: InekfSettings,
    R: Array | None = None,
    v: Array | None = None,
    x: Array | None = None,
    b_g: Array | None = None,
    b_a: Array | None = None,
) -> InekfState:
    """The estimate without landmarks and ``P = diag(initial_std^2)`` (and
    ``extrinsic_rotation^2`` on ``dc``, ``C^ = I``, when it is estimated)."""
    s = settings.initial_std
    std = np.repeat([s.attitude, s.velocity, s.position, s.gyro_bias, s.accel_bias], 3)
    C = None
    if settings.estimates_extrinsic:
        std = np.concatenate([std, np.full(EXTRINSIC, settings.extrinsic_rotation)])
        C = np.eye(3)

    def vec(a: Array | None) -> Array:
        return np.zeros(3) if a is None else np.array(a, dtype=np.float64).reshape(3)

    return InekfState(
        stamp_ns=stamp_ns,
        R=np.eye(3) if R is None else np.array(R, dtype=np.float64).reshape(3, 3),
        v=vec(v),
        x=vec(x),
        b_g=vec(b_g),
        b_a=vec(b_a),
        ids=np.zeros(0, dtype=np.int64),
        p=np.zeros((0, 3)),
        P=np.diag(std * std),
        C=C,
    )


def _nav_flow(h: float, g: Array) -> Array:
    """``exp(A_nn h)`` of the bias-free error dynamics (exact: ``A_nn`` is nilpotent)."""
    gx = so3.hat(g)
    out = np.eye(9)
    out[3:6, 0:3] = gx * h
    out[6:9, 0:3] = 0.5 * h * h * gx
    out[6:9, 3:6] = np.eye(3) * h
    return out


def _bias_input(R: Array, v: Array, x: Array) -> Array:
    """``B``: how the bias errors drive ``(xi_R, xi_v, xi_x)`` (9x6, Hartley eq. (31))."""
    B = np.zeros((9, 6))
    B[0:3, 0:3] = -R
    B[3:6, 0:3] = -so3.hat(v) @ R
    B[3:6, 3:6] = -R
    B[6:9, 0:3] = -so3.hat(x) @ R
    return B


def _extrinsic_input(B: Array, w: Array, a: Array) -> Array:
    """``B_c = -B_g w^x - B_a a^x`` (9x3): how ``dc`` drives the navigation errors."""
    out: Array = -(B[:, 0:3] @ so3.hat(w)) - B[:, 3:6] @ so3.hat(a)
    return out


def transition(
    R0: Array, v0: Array, x0: Array, R1: Array, v1: Array, x1: Array, h: float, g: Array,
    wa: tuple[Array, Array] | None = None,
) -> Array:  # fmt: skip
    """The robot block ``Phi`` (15x15) of one IMU interval of length ``h`` from the
    estimate ``(R0, v0, x0)`` to ``(R1, v1, x1)``; with ``wa`` (the held rate and
    acceleration, bias-corrected) 18x18, the last three columns those of ``dc``.

    Navigation part exact (``exp(A_nn h)``); bias (and ``dc``) columns
    ``int_0^h exp(A_nn (h - s)) B(s) ds`` by the trapezoidal rule (second order in ``h``).
    """
    N = _nav_flow(h, g)
    B0, B1 = _bias_input(R0, v0, x0), _bias_input(R1, v1, x1)
    Phi = np.eye(ROBOT if wa is None else ROBOT + EXTRINSIC)
    Phi[0:9, 0:9] = N
    Phi[0:9, 9:15] = 0.5 * h * (N @ B0 + B1)
    if wa is not None:
        w, a = wa
        Bc0, Bc1 = _extrinsic_input(B0, w, a), _extrinsic_input(B1, w, a)
        Phi[0:9, ROBOT : ROBOT + EXTRINSIC] = 0.5 * h * (N @ Bc0 + Bc1)
    return Phi


def process_noise(v: Array, x: Array, h: float, noise: ImuNoise) -> Array:
    """``G Q_c G^T h`` (15x15) at the start of an interval: ``G`` the adjoint of ``X^``
    on the navigation rows (gyro noise ``R^ n_g`` enters ``xi_R``, ``v^ x R^ n_g`` ``xi_v``,
    ``x^ x R^ n_g`` ``xi_x``; accelerometer noise ``R^ n_a`` enters ``xi_v``), identity on
    the biases (random walks). Isotropic densities make it independent of ``R^``."""
    Gg = np.vstack([np.eye(3), so3.hat(v), so3.hat(x)])  # (9, 3)
    Q = np.zeros((ROBOT, ROBOT))
    Q[0:9, 0:9] = noise.gyro**2 * (Gg @ Gg.T)
    Q[3:6, 3:6] += noise.accel**2 * np.eye(3)
    Q[9:12, 9:12] = noise.gyro_bias**2 * np.eye(3)
    Q[12:15, 12:15] = noise.accel_bias**2 * np.eye(3)
    return Q * h


class _Nav(Protocol):
    @property
    def R(self) -> Array: ...
    @property
    def v(self) -> Array: ...
    @property
    def x(self) -> Array: ...
    @property
    def b_g(self) -> Array: ...
    @property
    def b_a(self) -> Array: ...


def flow(
    state: _Nav, gyro: Array, accel: Array, h: float, g: Array, extrinsic: bool = False
) -> tuple[Array, Array, Array, Array]:
    """The mean after ``h`` seconds of the held input (``R+ = R exp(w h)``,
    ``v+ = v + R Gamma1(w h) a h + g h``, ``x+ = x + v h + R Gamma2(w h) a h^2 + g h^2/2``
    with ``w = gyro - b_g``, ``a = accel - b_a``) and the robot block ``Phi`` of the
    interval (18x18 with the ``extrinsic`` rotation's columns)."""
    w = np.asarray(gyro, dtype=np.float64) - state.b_g
    a = np.asarray(accel, dtype=np.float64) - state.b_a
    R, v, x = state.R, state.v, state.x
    R1, v1, x1 = held_flow(R, v, x, w, a, h, g)
    return R1, v1, x1, transition(R, v, x, R1, v1, x1, h, g, (w, a) if extrinsic else None)


def propagate(
    state: InekfState, gyro: Array, accel: Array, stamp_ns: int, settings: InekfSettings
) -> InekfState:
    """Propagate to ``stamp_ns`` with the input held constant (zero-order hold).

    Mean: the exact flow ``R+ = R exp(w h)``, ``v+ = v + R Gamma1(w h) a h + g h``,
    ``x+ = x + v h + R Gamma2(w h) a h^2 + g h^2/2`` with ``w = gyro - b_g``,
    ``a = accel - b_a``. Covariance: ``P_rr <- Phi (P_rr + Q) Phi^T``, ``P_rl <- Phi P_rl``
    (``r``: the robot rows, ``dc``'s included when it is estimated); the landmark block is
    unchanged.
    """
    if stamp_ns < state.stamp_ns:
        raise ObserverError(f"cannot propagate backwards from {state.stamp_ns} ns to {stamp_ns} ns")
    h = (stamp_ns - state.stamp_ns) * 1e-9
    if h == 0.0:
        return state
    ext = state.C is not None
    R1, v1, x1, Phi = flow(state, gyro, accel, h, settings.gravity.vector, ext)
    P = state.P.copy()
    nr = state.base
    r = slice(0, nr)
    Q = process_noise(state.v, state.x, h, settings.imu)
    if ext:
        Q = np.pad(Q, (0, EXTRINSIC))
    P[r, r] = _symmetric(Phi @ (P[r, r] + Q) @ Phi.T)
    P[r, nr:] = Phi @ P[r, nr:]
    P[nr:, r] = P[r, nr:].T
    return replace(state, stamp_ns=stamp_ns, R=R1, v=v1, x=x1, P=P)


def _symmetric(M: Array) -> Array:
    out: Array = 0.5 * (M + M.T)
    return out


def _observation(state: InekfState, rows: list[int], y: Array) -> tuple[Array, Array]:
    """Stacked innovation ``z`` (3m) and ``H`` (3m x dim) of the known landmarks (``y``
    already rotated by ``C^`` when it is estimated)."""
    m, dim, base = len(rows), state.P.shape[0], state.base
    z = np.empty(3 * m)
    H = np.zeros((3 * m, dim))
    for j, i in enumerate(rows):
        s = slice(3 * j, 3 * j + 3)
        z[s] = state.R @ y[j] - (state.p[i] - state.x)
        H[s, 0:3] = so3.hat(state.p[i])
        H[s, 6:9] = -np.eye(3)
        H[s, base + 3 * i : base + 3 * i + 3] = np.eye(3)
    return z, H


def measurement_noise(R: Array, cov: Array) -> Array:
    """The noise of ``R y`` for ``m`` detections with body-frame covariances ``cov``
    (m, 3, 3): block-diagonal ``R C_j R^T`` (without covariances: ``sigma^2 I``)."""
    m = len(cov)
    N = np.zeros((3 * m, 3 * m))
    for j in range(m):
        N[3 * j : 3 * j + 3, 3 * j : 3 * j + 3] = R @ cov[j] @ R.T
    return N


def _update(
    state: InekfState, rows: list[int], y: Array, sigma: float, cov: Array | None = None
) -> InekfState:
    """Kalman update of the stacked frame (Joseph form), retraction, change of basis."""
    z, H = _observation(state, rows, y)
    P = state.P
    if cov is None:  # the constant noise sigma^2 I
        S = H @ P @ H.T + sigma**2 * np.eye(len(z))
        K = np.linalg.solve(S, H @ P).T  # P H^T S^-1 (S, P symmetric)
        A = np.eye(P.shape[0]) - K @ H
        P_new = A @ P @ A.T + sigma**2 * (K @ K.T)
    else:  # the detections' own noise
        N = measurement_noise(state.R, cov)
        S = H @ P @ H.T + N
        K = np.linalg.solve(S, H @ P).T
        A = np.eye(P.shape[0]) - K @ H
        P_new = A @ P @ A.T + K @ N @ K.T
    delta = K @ z
    # retraction X^ <- exp(delta_xi) X^, with delta_xi_p = delta_e + p^ x delta_R
    dR = delta[0:3]
    Q, J = so3.exp(dR), so3.gamma1(dR)
    n, base = len(state.ids), state.base
    de = delta[base:].reshape(n, 3)
    dxi = de + np.cross(state.p, dR)  # p^_i x delta_R
    p_new = state.p @ Q.T + dxi @ J.T
    # e_i = p_i - p^_i changes with p^_i: e_new = e + (p^ - p^+) x xi_R
    M = np.eye(P.shape[0])
    for i in range(n):
        M[base + 3 * i : base + 3 * i + 3, 0:3] = so3.hat(state.p[i] - p_new[i])
    P_new = M @ P_new @ M.T
    R, C = Q @ state.R, None
    if state.C is not None:  # D^ <- Q D^, C^ <- exp(d_c) C^: R^ <- Q R^ exp(-d_c)
        dc = delta[ROBOT : ROBOT + EXTRINSIC]
        R, C = R @ so3.exp(-dc), so3.exp(dc) @ state.C
    return replace(
        state,
        R=R,
        v=Q @ state.v + J @ delta[3:6],
        x=Q @ state.x + J @ delta[6:9],
        b_g=state.b_g + delta[9:12],
        b_a=state.b_a + delta[12:15],
        p=p_new,
        P=_symmetric(P_new),
        C=C,
    )


def _augment(
    state: InekfState, ids: IdArray, y: Array, sigma: float, cov: Array | None = None
) -> InekfState:
    """Add landmarks at ``p^ = x^ + R^ y``: ``e_new = F e - R^ n`` with
    ``F = [-p^ x, 0, I, 0, 0, 0..]`` (``y`` already rotated by ``C^``), so ``P_new,: = F P``
    and ``P_new,new = F P F^T + sigma^2 I`` (``+ R^ C_j R^^T`` per landmark with
    covariances)."""
    P = state.P
    dim, k = P.shape[0], len(ids)
    p_new = state.x + y @ state.R.T
    F = np.zeros((3 * k, dim))
    for j in range(k):
        F[3 * j : 3 * j + 3, 0:3] = -so3.hat(p_new[j])
        F[3 * j : 3 * j + 3, 6:9] = np.eye(3)
    FP = F @ P
    out = np.zeros((dim + 3 * k, dim + 3 * k))
    out[:dim, :dim] = P
    out[dim:, :dim] = FP
    out[:dim, dim:] = FP.T
    if cov is None:
        out[dim:, dim:] = _symmetric(FP @ F.T) + sigma**2 * np.eye(3 * k)
    else:
        out[dim:, dim:] = _symmetric(FP @ F.T) + measurement_noise(state.R, cov)
    return replace(
        state,
        ids=np.concatenate([state.ids, ids.astype(np.int64)]),
        p=np.concatenate([state.p, p_new]),
        P=out,
    )


def _rotated(C: Array | None, y: Array, cov: Array | None) -> tuple[Array, Array | None]:
    """``C^ y`` and ``C^ cov C^T`` (unchanged when the rotation is not estimated)."""
    if C is None:
        return y, cov
    return y @ C.T, None if cov is None else np.einsum("ab,jbc,dc->jad", C, cov, C)


def correct(
    state: InekfState,
    ids: IdArray,
    positions: Array,
    settings: InekfSettings,
    covariances: Array | None = None,
) -> tuple[InekfState, InekfCorrection]:
    """One landmark frame (``positions[j]`` of ``ids[j]`` in the body frame, with
    body-frame ``covariances`` (m, 3, 3) or the constant ``settings.landmark``): the
    stacked update with the known landmarks, then the new ones added (each with the
    camera-IMU rotation ``C^`` of that moment, when it is estimated)."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    m = len(ids)
    require_unique_ids(ids.tolist())
    y = np.asarray(positions, dtype=np.float64).reshape(m, 3)
    known = state.landmark_index()
    old = [j for j in range(m) if int(ids[j]) in known]
    fresh = [j for j in range(m) if int(ids[j]) not in known]
    rows = [known[int(ids[j])] for j in old]
    innovations = np.zeros((len(old), 3))
    if old:
        y_old, c_old = _rotated(state.C, y[old], None if covariances is None else covariances[old])
        innovations = (y_old @ state.R.T) - (state.p[rows] - state.x)
        state = _update(state, rows, y_old, settings.landmark, c_old)
    if fresh:
        y_new, c_new = _rotated(
            state.C, y[fresh], None if covariances is None else covariances[fresh]
        )
        state = _augment(state, ids[fresh], y_new, settings.landmark, c_new)
    return state, InekfCorrection(state.stamp_ns, ids[old], innovations, ids[fresh])
