"""The synchronous observer of Theorem 1, discretised for logs (``docs/observer.md``).

The continuous observer (component form after Theorem 1) is split into

* propagation with the IMU: the exact flow of eq. (2) for the body-frame input held
  constant between two IMU stamps (zero-order hold); the flow preserves ``SE_{n+2}(3)``;
* correction at a landmark frame: ``X^ <- Z exp(h Delta) Z^-1 X^`` (eq. (12)'s term
  ``Z Delta Z^-1 X^`` integrated exactly over ``h`` with ``Delta`` frozen), where ``h`` is
  the time since the previous correction. Its rotational part is the rigid rotation
  ``Q = exp(h Omega_Delta)`` acting on ``R^``, ``v^ - v_Z``, ``x^ - x_Z`` and every ``p^_i``.

On the error this is a Lie-Trotter splitting of eq. (14): propagation leaves the error
dynamics ``dE/dt = [Gamma, E]`` exact, the correction is the exact ``E <- E exp(-h Delta)``.

Two forms (``ObserverForm``): ``SUM`` is the paper's (innovations summed over the ``m``
landmarks of the frame, ``Z`` of eq. (17) with ``n = m``); ``NORMALISED`` divides the
robot-state gains ``k_R, k_v, k_x`` by ``m`` so that ``n k`` and with it ``Z`` stay constant
when visibility changes. Landmarks not in a frame get only the rigid rotation.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.errors import ObserverError
from lislam_cli.observer.gains import Gains, Gravity

__all__ = [
    "BiasSettings",
    "Correction",
    "GateSettings",
    "LandmarkInit",
    "ObserverForm",
    "ObserverSettings",
    "ObserverState",
    "PrepassSettings",
    "correct",
    "effective_gains",
    "held_flow",
    "initial_state",
    "propagate",
    "require_unique_ids",
    "v_z_columns",
]

Array = NDArray[np.float64]
IdArray = NDArray[np.int64]


class ObserverForm(enum.Enum):
    """How the innovations of a frame are combined (see the module docstring)."""

    SUM = "sum"
    NORMALISED = "normalised"


class LandmarkInit(enum.Enum):
    """How a landmark seen for the first time is initialised."""

    MEASUREMENT = "measurement"  # p^ = x^ + R^ y: zero innovation at first sight
    ZERO = "zero"  # p^ = 0, as in the paper's Section 5


@dataclass(frozen=True)
class BiasSettings:
    """IMU bias estimation (``docs/observer.md``, section 5); all zero: the paper.

    ``k_tilt`` [1/s] integrates the paper's own attitude correction (in the body frame)
    into the gyro bias, ``k_map`` [1/s] the map misalignment, ``k_accel``
    [1/s^2] the mean innovation into the accelerometer bias. ``k_rot`` [1/s^2] > 0
    attributes the horizontal accelerometer bias by its correlation with the body
    rotation, ``omega_b x R^T s_h / m``, and ``k_accel`` then integrates the component of
    the mean innovation along gravity only. The estimates are clamped
    to ``gyro_max`` [rad/s] and ``accel_max`` [m/s^2] (anti-windup). ``settle`` [m]: a
    frame whose RMS innovation ``rho`` exceeds it integrates for ``h (settle/rho)^2``
    only, so the transient of a bad start does not wind the integrators up; 0: off.
    ``rot_after`` [s]: the ``k_rot`` step starts once ``elapsed >= rot_after`` (the
    bad-start transient, where its quasi-static regression does not hold, is skipped).
    ``decay`` [s] > 0: every bias gain is multiplied by
    ``max(decay_floor, decay / (decay + max(0, elapsed - decay_after)))`` — the gain of
    a running estimate of a constant (Robbins-Monro), so that the parasitic innovations
    of a long log average out instead of random-walking the estimate; 0: off.
    ``hold`` [s]: no bias update at all while ``elapsed < hold`` (set by the prepass:
    biases already estimated are not moved by a bad start's transient); 0: off.
    """

    k_tilt: float = 0.0
    k_map: float = 0.0
    k_accel: float = 0.0
    k_rot: float = 0.0
    gyro_max: float = 0.2
    accel_max: float = 0.5
    settle: float = 0.0
    rot_after: float = 0.0
    decay: float = 0.0
    decay_floor: float = 0.0
    decay_after: float = 0.0
    hold: float = 0.0

    @property
    def enabled(self) -> bool:
        return self.k_tilt > 0.0 or self.k_map > 0.0 or self.k_accel > 0.0 or self.k_rot > 0.0


@dataclass(frozen=True)
class GateSettings:
    """Innovation gating: reject ``|r_i| > max(min_distance, factor * median |r|)``.

    A landmark rejected ``reinit_after`` frames in a row is re-initialised from its
    measurement (it moved, or its id was reused). ``factor = 0`` disables gating.
    """

    factor: float = 0.0
    min_distance: float = 0.5  # [m]
    reinit_after: int = 3


@dataclass(frozen=True)
class PrepassSettings:
    """The offline bias warm start (``run/prepass.py``, ``docs/observer.md`` section 5).

    The first ``duration`` [s] of the log are run once for the IMU biases (their
    estimates averaged over the last ``average`` fraction of that span); the log is then
    run from its start with them, the bias gains' ``decay`` continued, and the bias
    updates held for the first ``hold`` [s] of corrections (``BiasSettings.hold``).
    ``duration = 0`` (or no bias estimation): off.
    """

    duration: float = 0.0
    hold: float = 4.0
    average: float = 0.25


@dataclass(frozen=True)
class ObserverSettings:
    """Everything the observer equations need besides the state.

    ``warmup`` [s]: landmarks first seen in the first ``warmup`` seconds of corrections
    (the transient, biases not settled) are provisional and re-initialised from their
    first measurement after it (``docs/observer.md`` section 5); 0: off.
    """

    gains: Gains
    gravity: Gravity
    form: ObserverForm = ObserverForm.NORMALISED
    landmark_init: LandmarkInit = LandmarkInit.MEASUREMENT
    max_correction_dt: float = 0.1  # [s] cap on h after a gap without frames
    bias: BiasSettings = BiasSettings()
    gate: GateSettings = GateSettings()
    warmup: float = 0.0  # [s]
    prepass: PrepassSettings = PrepassSettings()


@dataclass(frozen=True)
class ObserverState:
    """The observer state ``X^ = (R^, v^, x^, p^_i)`` at ``stamp_ns`` (eq. (10)).

    ``ids[j]`` is the landmark id of row ``j`` of ``p`` (shape ``(N, 3)``), in the order
    the landmarks were discovered. ``rejected`` (gating) and ``provisional`` (warm-up)
    are aligned with ``ids``; ``elapsed`` [s] is the sum of the correction durations ``h``;
    ``R_last`` is ``R^`` after the last correction with ``h > 0`` (zeros: none yet), from
    which the bias update ``k_rot`` takes the body rate.
    """

    stamp_ns: int
    R: Array
    v: Array
    x: Array
    ids: IdArray
    p: Array
    b_g: Array = field(default_factory=lambda: np.zeros(3))  # gyro bias [rad/s]
    b_a: Array = field(default_factory=lambda: np.zeros(3))  # accelerometer bias [m/s^2]
    rejected: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    provisional: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=np.bool_))
    elapsed: float = 0.0
    R_last: Array = field(default_factory=lambda: np.zeros((3, 3)))

    def landmark_index(self) -> dict[int, int]:
        """Map from landmark id to its row in ``p``."""
        return {int(i): j for j, i in enumerate(self.ids)}


@dataclass(frozen=True)
class Correction:
    """What a landmark frame did: the innovation ``r_i = R^ (y_i - y^_i)`` and terms."""

    stamp_ns: int
    ids: IdArray
    innovations: Array  # (m, 3), world frame, before the correction
    omega_delta: Array  # Omega_Delta of eq. (18)
    h: float  # [s] the duration the correction was applied for
    new_ids: IdArray  # landmarks initialised by this frame
    rejected_ids: IdArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def initial_state(
    stamp_ns: int,
    R: Array | None = None,
    v: Array | None = None,
    x: Array | None = None,
) -> ObserverState:
    """An estimate with no landmark (identity attitude and zeros unless given)."""
    return ObserverState(
        stamp_ns=stamp_ns,
        R=np.eye(3) if R is None else np.asarray(R, dtype=np.float64).copy(),
        v=np.zeros(3) if v is None else np.asarray(v, dtype=np.float64).copy(),
        x=np.zeros(3) if x is None else np.asarray(x, dtype=np.float64).copy(),
        ids=np.zeros(0, dtype=np.int64),
        p=np.zeros((0, 3)),
    )


def propagate(
    state: ObserverState, gyro: Array, accel: Array, stamp_ns: int, gravity: Gravity
) -> ObserverState:
    """Flow eq. (2) from ``state.stamp_ns`` to ``stamp_ns`` with the input held constant.

    ``R+ = R exp(Omega h)``, ``v+ = v + R Gamma1 a h + g h``,
    ``x+ = x + v h + R Gamma2 a h^2 + g h^2 / 2``: exact for a constant body-frame input.
    The input is the IMU sample less the estimated biases (zero in the paper's mode).
    """
    if stamp_ns < state.stamp_ns:
        raise ObserverError(f"cannot propagate backwards from {state.stamp_ns} ns to {stamp_ns} ns")
    h = (stamp_ns - state.stamp_ns) * 1e-9
    if h == 0.0:
        return state
    R, v, x = held_flow(state.R, state.v, state.x, gyro - state.b_g, accel - state.b_a, h,
                        gravity.vector)  # fmt: skip
    return replace(state, stamp_ns=stamp_ns, R=R, v=v, x=x)


def held_flow(
    R: Array, v: Array, x: Array, omega: Array, a: Array, h: float, g: Array
) -> tuple[Array, Array, Array]:
    """Eq. (2) over ``h`` seconds of the body-frame input ``omega``, ``a`` held constant
    (bias-corrected), gravity ``g``: ``R exp(omega h)``, ``v + R Gamma1 a h + g h``,
    ``x + v h + R Gamma2 a h^2 + g h^2 / 2``."""
    phi = omega * h
    return (
        R @ so3.exp(phi),
        v + (R @ (so3.gamma1(phi) @ a)) * h + g * h,
        x + v * h + (R @ (so3.gamma2(phi) @ a)) * (h * h) + g * (0.5 * h * h),
    )


def effective_gains(settings: ObserverSettings, m: int) -> Gains:
    """The per-landmark gains for a frame of ``m`` landmarks (``k/m`` when normalised)."""
    if settings.form is ObserverForm.NORMALISED:
        return settings.gains.scaled(1.0 / m)
    if not settings.gains.admissible(m):
        raise ObserverError(
            f"gains violate k_p + n k_x > 0 for n = {m} landmarks (Theorem 1): "
            f"k_p = {settings.gains.k_p}, k_x = {settings.gains.k_x}"
        )
    return settings.gains


def v_z_columns(gains: Gains, m: int, gravity: Gravity) -> tuple[Array, Array]:
    """``v_Z`` and ``x_Z`` of eq. (17) for ``m`` landmarks (``p_Zi = 0``)."""
    g = gravity.vector
    v_z = (gains.k_p + m * gains.k_x) / (m * gains.k_v) * g
    x_z = g / (m * gains.k_v)
    return v_z, x_z


def _add_landmarks(
    state: ObserverState, ids: IdArray, positions: Array, settings: ObserverSettings
) -> tuple[ObserverState, IdArray]:
    known = state.landmark_index()
    fresh = [j for j, i in enumerate(ids) if int(i) not in known]
    if not fresh:
        return state, np.zeros(0, dtype=np.int64)
    new_ids = ids[fresh]
    if settings.landmark_init is LandmarkInit.MEASUREMENT:
        new_p = state.x + positions[fresh] @ state.R.T
    else:
        new_p = np.zeros((len(fresh), 3))
    grown = replace(
        state,
        ids=np.concatenate([state.ids, new_ids]),
        p=np.concatenate([state.p, new_p]),
        rejected=np.concatenate([_rejected(state), np.zeros(len(fresh), dtype=np.int64)]),
        provisional=np.concatenate(
            [_provisional(state), np.full(len(fresh), state.elapsed < settings.warmup)]
        ),
    )
    return grown, new_ids


def _provisional(state: ObserverState) -> NDArray[np.bool_]:
    if len(state.provisional) == len(state.ids):
        return state.provisional
    return np.zeros(len(state.ids), dtype=np.bool_)


def _end_warmup(
    state: ObserverState, rows: NDArray[np.intp], positions: Array, warmup: float
) -> ObserverState:
    """After the warm-up, re-initialise provisional landmarks in view: ``p^ = x^ + R^ y``."""
    if warmup <= 0.0 or state.elapsed < warmup:
        return state
    flags = _provisional(state)
    again = flags[rows]
    if not np.any(again):
        return state
    p = state.p.copy()
    p[rows[again]] = state.x + positions[again] @ state.R.T
    flags = flags.copy()
    flags[rows[again]] = False
    return replace(state, p=p, provisional=flags)


def _rejected(state: ObserverState) -> NDArray[np.int64]:
    if len(state.rejected) == len(state.ids):
        return state.rejected
    return np.zeros(len(state.ids), dtype=np.int64)


def _gate(
    state: ObserverState, rows: NDArray[np.intp], r: Array, positions: Array, gate: GateSettings
) -> tuple[NDArray[np.bool_], ObserverState]:
    """Which innovations to use; re-initialise landmarks rejected too often in a row."""
    counts = _rejected(state).copy()
    if gate.factor <= 0.0 or len(r) == 0:
        counts[rows] = 0
        return np.ones(len(r), dtype=np.bool_), replace(state, rejected=counts)
    norms = np.linalg.norm(r, axis=1)
    limit = max(gate.min_distance, gate.factor * float(np.median(norms)))
    keep = norms <= limit
    counts[rows[keep]] = 0
    counts[rows[~keep]] += 1
    again = rows[~keep][counts[rows[~keep]] >= gate.reinit_after]
    if len(again) == 0:
        return keep, replace(state, rejected=counts)
    p = state.p.copy()
    where = {int(row): j for j, row in enumerate(rows)}
    for row in again:
        p[row] = state.x + state.R @ positions[where[int(row)]]
        counts[row] = 0
    return keep, replace(state, p=p, rejected=counts)


def _misalignment(y: Array, y_hat: Array) -> Array:
    """Rotation ``eps`` (body frame) that best aligns measured to predicted landmarks.

    With centred vectors, ``sigma = sum y_i x y^_i = -M eps`` to first order, where ``M``
    is the inertia of the measured points (regularised); needs two or more landmarks.
    """
    if len(y) < 2:
        return np.zeros(3)
    yc = y - y.mean(axis=0)
    yhc = y_hat - y_hat.mean(axis=0)
    sigma = np.cross(yc, yhc).sum(axis=0)
    M = float(np.sum(yc * yc)) * np.eye(3) - yc.T @ yc
    reg = 1e-3 * float(np.trace(M)) + 1e-9
    eps: Array = -np.linalg.solve(M + reg * np.eye(3), sigma)
    return eps


def _update_biases(
    state: ObserverState,
    R_new: Array,
    omega: Array,
    r: Array,
    y: Array,
    rows: NDArray[np.intp],
    h: float,
    settings: ObserverSettings,
) -> tuple[Array, Array]:
    """The integral actions of ``docs/observer.md`` section 5, clamped."""
    bias = settings.bias
    if not bias.enabled:
        return state.b_g, state.b_a
    s = r.sum(axis=0)
    rate = _body_rate(state, h) if bias.k_rot > 0.0 else np.zeros(3)
    if bias.settle > 0.0:
        rho2 = float(np.mean(np.sum(r * r, axis=1)))
        if rho2 > bias.settle**2:
            h = h * bias.settle**2 / rho2
    h = 0.0 if state.elapsed < bias.hold else h * _decay(bias, state.elapsed)
    eps = np.zeros(3)
    if bias.k_map > 0.0:
        eps = _misalignment(y, (state.p[rows] - state.x) @ state.R)
    b_g = state.b_g - h * bias.k_tilt * (R_new.T @ omega) + h * bias.k_map * eps
    mean = s / len(rows)
    if bias.k_rot > 0.0:
        # horizontal: -k_rot omega_b x R^T s_h; along gravity: the mean innovation
        d = settings.gravity.d
        along = d * float(d @ mean)
        step = np.cross(rate, R_new.T @ (mean - along))
        k_rot = bias.k_rot if state.elapsed >= bias.rot_after else 0.0
        b_a = state.b_a + h * bias.k_accel * (R_new.T @ along) - h * k_rot * step
    else:
        b_a = state.b_a + h * bias.k_accel * (R_new.T @ mean)
    return _clamp(b_g, bias.gyro_max), _clamp(b_a, bias.accel_max)


def _decay(bias: BiasSettings, elapsed: float) -> float:
    """The gain factor ``max(floor, tau / (tau + max(0, elapsed - after)))`` (1: off)."""
    if bias.decay <= 0.0:
        return 1.0
    since = max(elapsed - bias.decay_after, 0.0)
    return max(bias.decay / (bias.decay + since), bias.decay_floor)


def _body_rate(state: ObserverState, h: float) -> Array:
    """The body rate since the last correction: ``vee(A - A^T) / (2 h)``, ``A = R_last^T R^``.

    First order in the rotation (``sin`` of the angle for its axis); zero before the
    first correction (``R_last = 0``).
    """
    A = state.R_last.T @ state.R
    return np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]]) / (2.0 * h)


def _clamp(v: Array, limit: float) -> Array:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def require_unique_ids(ids: list[int]) -> None:
    """An ``ObserverError`` when a frame measures one landmark twice (eq. (18) sums over
    distinct landmarks); the one check the reference and the compiled core share."""
    if len(set(ids)) != len(ids):
        raise ObserverError("duplicate landmark ids in one frame")


def correct(
    state: ObserverState,
    ids: IdArray,
    positions: Array,
    h: float,
    settings: ObserverSettings,
) -> tuple[ObserverState, Correction]:
    """Apply one landmark frame ``y_i = positions[j]`` (body frame) for a duration ``h``.

    Implements ``X^ <- Z exp(h Delta) Z^-1 X^`` with ``Delta`` of eq. (18):
    ``Omega_Delta = k_R d x sum_i r_i``, ``W_Delta = (r_1 .. r_m) K`` (columns
    ``-k_v sum r``, ``-k_x sum r``, ``k_p r_i``), ``r_i = R^ (y_i - y^_i)``; then the
    bias estimates and gating of ``docs/observer.md`` when enabled in ``settings``.
    """
    m_all = len(ids)
    require_unique_ids(ids.tolist())
    state, new_ids = _add_landmarks(state, ids, positions, settings)
    none = np.zeros(0, dtype=np.int64)
    if m_all == 0 or h <= 0.0:
        empty = np.zeros((0, 3))
        if h > 0.0:
            state = replace(state, elapsed=state.elapsed + h, R_last=state.R)
        return state, Correction(state.stamp_ns, ids, empty, np.zeros(3), 0.0, new_ids, none)
    index = state.landmark_index()
    rows = np.fromiter((index[int(i)] for i in ids), dtype=np.intp, count=m_all)
    state = _end_warmup(state, rows, positions, settings.warmup)

    # r_i = R^ y_i - (p^_i - x^) = R^ (y_i - y^_i)
    r_all = positions @ state.R.T - (state.p[rows] - state.x)
    keep, state = _gate(state, rows, r_all, positions, settings.gate)
    rejected_ids = ids[~keep]
    rows, r, y = rows[keep], r_all[keep], positions[keep]
    m = len(rows)
    if m == 0:
        return replace(state, elapsed=state.elapsed + h, R_last=state.R), Correction(
            state.stamp_ns, ids, r_all, np.zeros(3), 0.0, new_ids, rejected_ids
        )
    gains = effective_gains(settings, m)
    s = r.sum(axis=0)
    d = settings.gravity.d
    omega = gains.k_R * np.cross(d, s)
    v_z, x_z = v_z_columns(gains, m, settings.gravity)

    phi = omega * h
    Q = so3.exp(phi)
    J = so3.gamma1(phi) * h
    w_p = np.zeros_like(state.p)
    w_p[rows] = gains.k_p * r
    R_new = Q @ state.R
    b_g, b_a = _update_biases(state, R_new, omega, r, y, rows, h, settings)
    new = replace(
        state,
        R=R_new,
        v=v_z + Q @ (state.v - v_z) - J @ (gains.k_v * s),
        x=x_z + Q @ (state.x - x_z) - J @ (gains.k_x * s),
        p=state.p @ Q.T + w_p @ J.T,
        b_g=b_g,
        b_a=b_a,
        elapsed=state.elapsed + h,
        R_last=R_new,
    )
    return new, Correction(state.stamp_ns, ids, r_all, omega, h, new_ids, rejected_ids)
