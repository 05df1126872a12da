"""The whole of ``observer.reference.correct`` for one landmark frame, compiled (numba).

:func:`correct_frame` does everything the reference does, in place on preallocated
arrays and callable from Python and from other numba code (``observer.compiled.block``),
as compiled helpers named after the reference functions they mirror:
:func:`add_landmarks` (and the warm-up flags), :func:`end_warmup`, :func:`innovations`,
:func:`gate` (with re-initialisation), :func:`effective_gains`, :func:`v_z_columns`,
:func:`update_biases` (settled integrators, the rotation correlation, clamps) and
:func:`apply_correction` (``X^ <- Z exp(h Delta) Z^-1 X^``). Its arguments are grouped:
the estimate (:class:`FrameState`), the frame (:class:`FrameInput`), the settings as one
``float64`` array (:func:`pack_params`, the ``P_*`` indices) with the gravity direction,
and the outputs (:class:`FrameOutput`). :func:`correct_state` wraps it with
``observer.reference.correct``'s exact interface. Tests check it against the reference
to 1e-12 (``tests/observer/compiled/test_correct.py``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import fields, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.jit import HAVE_NUMBA, jit, refresh
from lislam_cli.errors import ObserverError
from lislam_cli.observer import reference
from lislam_cli.observer.compiled.kit import rotation_step, solve3
from lislam_cli.observer.reference import (
    BiasSettings,
    Correction,
    LandmarkInit,
    ObserverForm,
    ObserverSettings,
    ObserverState,
    require_unique_ids,
)

__all__ = [
    "HELPERS",
    "NPARAMS",
    "SOURCES",
    "STATUS_INADMISSIBLE",
    "STATUS_OK",
    "FrameInput",
    "FrameOutput",
    "FrameState",
    "add_landmarks",
    "apply_correction",
    "correct_frame",
    "correct_frame_kernel",
    "correct_frame_tuples",
    "correct_state",
    "effective_gains",
    "end_warmup",
    "gate",
    "innovations",
    "pack_params",
    "update_biases",
    "v_z_columns",
]

Array = NDArray[np.float64]
Ints = NDArray[np.int64]
Bools = NDArray[np.bool_]

# --- the whole landmark frame: observer.correct in one compiled call ---------------------

STATUS_OK = 0  # the frame was applied (h_used = 0.0 when nothing was corrected)
STATUS_INADMISSIBLE = 1  # SUM form: k_p + m k_x <= 0 for the m kept landmarks

# params layout (pack_params): every setting observer.reference.correct reads, as float64 —
# the head below, then BiasSettings' fields in their declaration order (one source: the
# dataclass; its file is among the kernel's cache sources)
_HEAD = (
    "form",  # 0 sum, 1 normalised
    "k_R", "k_v", "k_x", "k_p",
    "g",  # gravity magnitude; its direction d is the kernel's own argument
    "init",  # landmark init: 0 measurement (p = x + R y), 1 zero
    "gate_factor", "gate_min", "gate_reinit",
    "warmup",  # observer warm-up [s]
)  # fmt: skip
BIAS_FIELDS = tuple(f.name for f in fields(BiasSettings))
_INDEX = {name: i for i, name in enumerate(_HEAD + BIAS_FIELDS)}
P_FORM, P_K_R, P_K_V, P_K_X, P_K_P, P_G, P_INIT = (_INDEX[n] for n in _HEAD[:7])
P_GATE_FACTOR, P_GATE_MIN, P_GATE_REINIT, P_WARMUP = (_INDEX[n] for n in _HEAD[7:])
P_K_TILT, P_K_MAP, P_K_ACCEL, P_K_ROT = (_INDEX[n] for n in ("k_tilt", "k_map", "k_accel", "k_rot"))
P_GYRO_MAX, P_ACCEL_MAX, P_SETTLE = (_INDEX[n] for n in ("gyro_max", "accel_max", "settle"))
P_ROT_AFTER = _INDEX["rot_after"]
P_DECAY, P_DECAY_FLOOR, P_DECAY_AFTER, P_HOLD = (
    _INDEX[n] for n in ("decay", "decay_floor", "decay_after", "hold")
)
NPARAMS = len(_INDEX)


def pack_params(settings: ObserverSettings) -> Array:
    """The settings of ``observer.reference.correct`` as the ``params`` of
    ``correct_frame_kernel``: the ``_HEAD`` entries, then every ``BiasSettings`` field
    (indices ``P_*``). The gravity direction ``d`` is the kernel's own argument."""
    g, b, gate = settings.gains, settings.bias, settings.gate
    head = [
        1.0 if settings.form is ObserverForm.NORMALISED else 0.0,
        g.k_R, g.k_v, g.k_x, g.k_p,
        settings.gravity.magnitude,
        1.0 if settings.landmark_init is LandmarkInit.ZERO else 0.0,
        gate.factor, gate.min_distance, float(gate.reinit_after),
        settings.warmup,
    ]  # fmt: skip
    return np.array(head + [float(getattr(b, n)) for n in BIAS_FIELDS], dtype=np.float64)


# --- the state, frame and outputs of the kernel: named tuples of arrays (numba) ------------


class FrameState(NamedTuple):
    """The estimate the frame kernel updates in place: ``ObserverState``'s arrays."""

    R: Array  # (3, 3)
    v: Array  # (3,)
    x: Array  # (3,)
    p: Array  # (N, 3), grown by the caller for the frame's new landmarks
    b_g: Array  # (3,)
    b_a: Array  # (3,)
    rejected: Ints  # (N,) gate rejections in a row
    provisional: Bools  # (N,) warm-up flags
    elapsed: Array  # (1,) the sum of the correction durations [s]
    R_last: Array  # (3, 3) R after the last correction with h > 0 (zeros: none yet)


class FrameInput(NamedTuple):
    """One landmark frame: ``y[j]`` (body frame) measures row ``rows[j]`` of ``p``."""

    rows: Ints  # (m,)
    y: Array  # (m, 3)
    new: Bools  # (m,) first seen in this frame
    h: float  # [s] the correction's duration


class FrameOutput(NamedTuple):
    """What the frame kernel writes besides the state."""

    r: Array  # (m, 3) the innovations before gating
    keep: Bools  # (m,) the gate's verdict
    omega: Array  # (3,) Omega_Delta


# --- compiled helpers, each named after the observer.reference function it mirrors ---------


@jit
def _rotated(R: Array, y: Array, j: int, c: int) -> float:
    """Entry ``c`` of ``R y[j]``."""
    entry: float = R[c, 0] * y[j, 0] + R[c, 1] * y[j, 1] + R[c, 2] * y[j, 2]
    return entry


@jit
def add_landmarks(state: FrameState, frame: FrameInput, params: Array) -> None:
    """``reference._add_landmarks``: ``p = x + R y`` (or 0) for the landmarks first seen."""
    zero_init = params[P_INIT] != 0.0
    warmup = params[P_WARMUP]
    for j in range(frame.rows.shape[0]):
        if frame.new[j]:
            i = frame.rows[j]
            state.rejected[i] = 0
            state.provisional[i] = state.elapsed[0] < warmup
            for c in range(3):
                Ry = _rotated(state.R, frame.y, j, c)
                state.p[i, c] = 0.0 if zero_init else state.x[c] + Ry


@jit
def end_warmup(state: FrameState, frame: FrameInput, warmup: float) -> None:
    """``reference._end_warmup``: provisional landmarks in view, ``p = x + R y``, once."""
    if not (warmup > 0.0 and state.elapsed[0] >= warmup):
        return
    for j in range(frame.rows.shape[0]):
        i = frame.rows[j]
        if state.provisional[i]:
            state.provisional[i] = False
            for c in range(3):
                state.p[i, c] = state.x[c] + _rotated(state.R, frame.y, j, c)


@jit
def innovations(state: FrameState, frame: FrameInput, r: Array) -> None:
    """``r_i = R y_i - (p_i - x)`` (``reference.correct``'s ``r_all``)."""
    for j in range(frame.rows.shape[0]):
        i = frame.rows[j]
        for c in range(3):
            r[j, c] = _rotated(state.R, frame.y, j, c) - (state.p[i, c] - state.x[c])


@jit
def gate(state: FrameState, frame: FrameInput, params: Array, r: Array, keep: Bools) -> int:
    """``reference._gate``: the verdicts in ``keep``, landmarks rejected too often in a row
    re-initialised; the number kept."""
    m_all = frame.rows.shape[0]
    factor = params[P_GATE_FACTOR]
    if factor <= 0.0:
        for j in range(m_all):
            keep[j] = True
            state.rejected[frame.rows[j]] = 0
    else:
        norms = np.empty(m_all)
        for j in range(m_all):
            r0, r1, r2 = r[j, 0], r[j, 1], r[j, 2]
            norms[j] = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        # np.median: the middle value, or the mean (a + b) / 2 of the two middle ones
        limit = max(params[P_GATE_MIN], factor * np.median(norms))
        for j in range(m_all):
            i = frame.rows[j]
            keep[j] = norms[j] <= limit
            if keep[j]:
                state.rejected[i] = 0
                continue
            state.rejected[i] += 1
            if state.rejected[i] >= params[P_GATE_REINIT]:  # moved, or its id reused
                for c in range(3):
                    state.p[i, c] = state.x[c] + _rotated(state.R, frame.y, j, c)
                state.rejected[i] = 0
    m = 0
    for j in range(m_all):
        if keep[j]:
            m += 1
    return m


@jit
def effective_gains(params: Array, m: int) -> tuple[bool, float, float, float, float]:
    """``reference.effective_gains``: ``(admissible, k_R, k_v, k_x, k_p)`` for ``m``
    landmarks (SUM form: not admissible when ``k_p + m k_x <= 0``)."""
    k_R, k_v, k_x, k_p = params[P_K_R], params[P_K_V], params[P_K_X], params[P_K_P]
    if params[P_FORM] != 0.0:
        f = 1.0 / m
        return True, k_R * f, k_v * f, k_x * f, k_p
    return k_p + m * k_x > 0.0, k_R, k_v, k_x, k_p


@jit
def v_z_columns(
    k_v: float, k_x: float, k_p: float, m: int, g_mag: float, d: Array
) -> tuple[Array, Array]:
    """``reference.v_z_columns``: ``v_Z`` and ``x_Z`` of eq. (17), ``g = |g| d``."""
    a_z = (k_p + m * k_x) / (m * k_v)
    v_z = np.empty(3)
    x_z = np.empty(3)
    for c in range(3):
        g_c = g_mag * d[c]
        v_z[c] = a_z * g_c
        x_z[c] = g_c / (m * k_v)
    return v_z, x_z


@jit
def _body_rate(R_last: Array, R: Array, h: float) -> Array:
    """``reference._body_rate``: ``vee(A - A^T) / 2h``, ``A = R_last^T R``."""
    rate = np.zeros(3)
    A = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            A[a, b] = R_last[0, a] * R[0, b] + R_last[1, a] * R[1, b] + (R_last[2, a] * R[2, b])
    rate[0] = (A[2, 1] - A[1, 2]) / (2.0 * h)
    rate[1] = (A[0, 2] - A[2, 0]) / (2.0 * h)
    rate[2] = (A[1, 0] - A[0, 1]) / (2.0 * h)
    return rate


@jit
def _decay(params: Array, elapsed: float) -> float:
    """``reference._decay``: ``max(floor, tau / (tau + max(0, elapsed - after)))``, 1: off."""
    tau = params[P_DECAY]
    if tau <= 0.0:
        return 1.0
    fd: float = tau / (tau + max(elapsed - params[P_DECAY_AFTER], 0.0))
    floor: float = params[P_DECAY_FLOOR]
    return max(fd, floor)


@jit
def _misalignment(state: FrameState, frame: FrameInput, keep: Bools, m: int, eps: Array) -> None:
    """``reference._misalignment`` of the kept landmarks into ``eps`` (``m >= 2``)."""
    R, x, p, y, rows = state.R, state.x, state.p, frame.y, frame.rows
    yh = np.empty((m, 3))  # y^ = R^T (p - x)
    yc = np.empty((m, 3))
    k = 0
    for j in range(rows.shape[0]):
        if keep[j]:
            i = rows[j]
            for c in range(3):
                yh[k, c] = (
                    (p[i, 0] - x[0]) * R[0, c]
                    + (p[i, 1] - x[1]) * R[1, c]
                    + (p[i, 2] - x[2]) * R[2, c]
                )
                yc[k, c] = y[j, c]
            k += 1
    for c in range(3):
        my, mh = 0.0, 0.0
        for k in range(m):
            my += yc[k, c]
            mh += yh[k, c]
        my, mh = my / m, mh / m
        for k in range(m):
            yc[k, c] -= my
            yh[k, c] -= mh
    sigma = np.zeros(3)
    A = np.zeros((3, 3))
    ss = 0.0
    for k in range(m):
        sigma[0] += yc[k, 1] * yh[k, 2] - yc[k, 2] * yh[k, 1]
        sigma[1] += yc[k, 2] * yh[k, 0] - yc[k, 0] * yh[k, 2]
        sigma[2] += yc[k, 0] * yh[k, 1] - yc[k, 1] * yh[k, 0]
        for a in range(3):
            ss += yc[k, a] * yc[k, a]
            for b in range(3):
                A[a, b] += yc[k, a] * yc[k, b]
    for a in range(3):  # M = ss I - yc^T yc
        for b in range(3):
            A[a, b] = (ss if a == b else 0.0) - A[a, b]
    reg = 1e-3 * (A[0, 0] + A[1, 1] + A[2, 2]) + 1e-9
    for a in range(3):
        A[a, a] += reg
    solve3(A, sigma, eps)  # (M + reg I) e = sigma
    for c in range(3):
        eps[c] = -eps[c]


@jit
def _clamp(vec: Array, lim: float) -> None:
    """``reference._clamp``, in place."""
    nrm = np.sqrt(vec[0] * vec[0] + vec[1] * vec[1] + vec[2] * vec[2])
    if nrm > lim:
        scale = lim / nrm
        for c in range(3):
            vec[c] = vec[c] * scale


@jit
def update_biases(
    state: FrameState,
    frame: FrameInput,
    params: Array,
    d: Array,
    out: FrameOutput,
    m: int,
    s: Array,
    omega: Array,
    Rn: Array,
) -> None:
    """``reference._update_biases`` from the estimate before the correction (``Rn``: the
    corrected attitude): ``b_g`` and ``b_a`` in place."""
    k_tilt, k_map, k_acc = params[P_K_TILT], params[P_K_MAP], params[P_K_ACCEL]
    k_rot = params[P_K_ROT]
    if not (k_tilt > 0.0 or k_map > 0.0 or k_acc > 0.0 or k_rot > 0.0):
        return
    h, elapsed, r, keep = frame.h, state.elapsed[0], out.r, out.keep
    rate = _body_rate(state.R_last, state.R, h) if k_rot > 0.0 else np.zeros(3)
    hb = h  # settled: h (settle / rho)^2 while the RMS innovation rho > settle
    settle = params[P_SETTLE]
    if settle > 0.0:
        rho2 = 0.0
        for j in range(frame.rows.shape[0]):
            if keep[j]:
                r0, r1, r2 = r[j, 0], r[j, 1], r[j, 2]
                rho2 += r0 * r0 + r1 * r1 + r2 * r2
        rho2 = rho2 / m
        if rho2 > settle**2:
            hb = h * settle**2 / rho2
    if elapsed < params[P_HOLD]:  # held
        hb = 0.0
    if params[P_DECAY] > 0.0:
        hb = hb * _decay(params, elapsed)
    wt = np.empty(3)  # R_new^T omega
    wa = np.empty(3)  # R_new^T s / m
    for c in range(3):
        wt[c] = Rn[0, c] * omega[0] + Rn[1, c] * omega[1] + Rn[2, c] * omega[2]
        wa[c] = Rn[0, c] * (s[0] / m) + Rn[1, c] * (s[1] / m) + Rn[2, c] * (s[2] / m)
    eps = np.zeros(3)
    if k_map > 0.0 and m >= 2:
        _misalignment(state, frame, keep, m, eps)
    b_g, b_a = state.b_g, state.b_a
    for c in range(3):
        b_g[c] = b_g[c] - (hb * k_tilt) * wt[c] + (hb * k_map) * eps[c]
    if k_rot > 0.0:  # along gravity: the mean innovation; horizontal: the rotation
        ds = (d[0] * s[0] + d[1] * s[1] + d[2] * s[2]) / m
        wv = np.empty(3)  # R_new^T (d d.s/m)
        wh = np.empty(3)  # R_new^T (s/m - d d.s/m)
        for c in range(3):
            wv[c] = Rn[0, c] * (d[0] * ds) + Rn[1, c] * (d[1] * ds) + Rn[2, c] * (d[2] * ds)
            wh[c] = wa[c] - wv[c]
        cr = np.empty(3)
        cr[0] = rate[1] * wh[2] - rate[2] * wh[1]
        cr[1] = rate[2] * wh[0] - rate[0] * wh[2]
        cr[2] = rate[0] * wh[1] - rate[1] * wh[0]
        k_on = k_rot if elapsed >= params[P_ROT_AFTER] else 0.0
        for c in range(3):
            b_a[c] = b_a[c] + (hb * k_acc) * wv[c] - (hb * k_on) * cr[c]
    else:
        for c in range(3):
            b_a[c] = b_a[c] + (hb * k_acc) * wa[c]
    _clamp(b_g, params[P_GYRO_MAX])
    _clamp(b_a, params[P_ACCEL_MAX])


@jit
def apply_correction(
    state: FrameState,
    frame: FrameInput,
    out: FrameOutput,
    gains: tuple[float, float, float],
    s: Array,
    v_z: Array,
    x_z: Array,
    Q: Array,
    J: Array,
    Rn: Array,
) -> None:
    """``reference.correct``'s step ``X <- Z exp(h Delta) Z^-1 X``: ``R = Q R`` (``Rn``),
    ``v``, ``x`` about ``v_Z``, ``x_Z``, every ``p <- Q p``, the kept ones ``+ J k_p r``;
    ``gains = (k_v, k_x, k_p)``."""
    k_v, k_x, k_p = gains
    R, v, x, p = state.R, state.v, state.x, state.p
    dv = np.empty(3)
    dx = np.empty(3)
    for c in range(3):
        dv[c] = v[c] - v_z[c]
        dx[c] = x[c] - x_z[c]
    for a in range(3):
        Qdv = Q[a, 0] * dv[0] + Q[a, 1] * dv[1] + Q[a, 2] * dv[2]
        Qdx = Q[a, 0] * dx[0] + Q[a, 1] * dx[1] + Q[a, 2] * dx[2]
        Jv = J[a, 0] * (k_v * s[0]) + J[a, 1] * (k_v * s[1]) + J[a, 2] * (k_v * s[2])
        Jx = J[a, 0] * (k_x * s[0]) + J[a, 1] * (k_x * s[1]) + J[a, 2] * (k_x * s[2])
        v[a] = v_z[a] + Qdv - Jv
        x[a] = x_z[a] + Qdx - Jx
    for a in range(3):
        for b in range(3):
            R[a, b] = Rn[a, b]
    q = np.empty(3)
    for i in range(p.shape[0]):  # every landmark: the rigid rotation p <- Q p
        for a in range(3):
            q[a] = Q[a, 0] * p[i, 0] + Q[a, 1] * p[i, 1] + Q[a, 2] * p[i, 2]
        p[i, 0], p[i, 1], p[i, 2] = q[0], q[1], q[2]
    r, keep = out.r, out.keep
    for j in range(frame.rows.shape[0]):  # the kept ones also + J k_p r
        if keep[j]:
            i = frame.rows[j]
            w0, w1, w2 = k_p * r[j, 0], k_p * r[j, 1], k_p * r[j, 2]
            for a in range(3):
                p[i, a] += J[a, 0] * w0 + J[a, 1] * w1 + J[a, 2] * w2


@jit
def _advance(state: FrameState, h: float) -> None:
    """The clock of a correction of duration ``h``: ``elapsed += h``, ``R_last = R``."""
    state.elapsed[0] += h
    state.R_last[:, :] = state.R


@jit
def correct_frame(
    state: FrameState, frame: FrameInput, params: Array, d: Array, out: FrameOutput
) -> tuple[int, float]:
    """``reference.correct`` of one frame, in place (see :func:`correct_frame_kernel`)."""
    for c in range(3):
        out.omega[c] = 0.0
    add_landmarks(state, frame, params)
    h = frame.h
    if frame.rows.shape[0] == 0 or h <= 0.0:
        if h > 0.0:
            _advance(state, h)
        return STATUS_OK, 0.0
    end_warmup(state, frame, params[P_WARMUP])
    innovations(state, frame, out.r)
    m = gate(state, frame, params, out.r, out.keep)
    if m == 0:
        _advance(state, h)
        return STATUS_OK, 0.0
    admissible, k_R, k_v, k_x, k_p = effective_gains(params, m)
    if not admissible:
        return STATUS_INADMISSIBLE, 0.0
    s = np.zeros(3)
    for j in range(frame.rows.shape[0]):
        if out.keep[j]:
            for c in range(3):
                s[c] += out.r[j, c]
    omega = np.empty(3)  # Omega_Delta = k_R d x s
    omega[0] = k_R * (d[1] * s[2] - d[2] * s[1])
    omega[1] = k_R * (d[2] * s[0] - d[0] * s[2])
    omega[2] = k_R * (d[0] * s[1] - d[1] * s[0])
    v_z, x_z = v_z_columns(k_v, k_x, k_p, m, params[P_G], d)
    # Q = so3.exp(phi), J = so3.gamma1(phi) h, Rn = Q R
    Q = np.empty((3, 3))
    J = np.empty((3, 3))
    Rn = np.empty((3, 3))
    rotation_step(omega[0] * h, omega[1] * h, omega[2] * h, h, state.R, Q, J, Rn)
    update_biases(state, frame, params, d, out, m, s, omega, Rn)
    apply_correction(state, frame, out, (k_v, k_x, k_p), s, v_z, x_z, Q, J, Rn)
    for c in range(3):
        out.omega[c] = omega[c]
    _advance(state, h)
    return STATUS_OK, h


@jit
def correct_frame_tuples(
    state: tuple[Any, ...], frame: tuple[Any, ...], params: Array, d: Array, out: tuple[Any, ...]
) -> tuple[int, float]:
    """:func:`correct_frame` with its groups as plain tuples in their fields' order (named
    ones work too): the fast call from Python, as numba unboxes a plain tuple some 20 us
    faster than a named one."""
    return correct_frame(FrameState(*state), FrameInput(*frame), params, d, FrameOutput(*out))


#: The compiled helpers of :func:`correct_frame` (their disk caches follow ``SOURCES``).
HELPERS = (
    _rotated, add_landmarks, end_warmup, innovations, gate, effective_gains, v_z_columns,
    _body_rate, _decay, _misalignment, _clamp, update_biases, apply_correction,
    _advance, correct_frame, correct_frame_tuples,
)  # fmt: skip


_HERE = Path(__file__).resolve().parent
#: What the kernel is built from: its helpers' caches are flushed when any of them changes.
SOURCES = (_HERE / "correct.py", _HERE / "kit.py", Path(reference.__file__).resolve())


@functools.cache
def correct_frame_kernel() -> Callable[..., tuple[int, float]]:
    """The compiled ``observer.reference.correct`` of one frame: :func:`correct_frame_tuples`
    (numba, compiled on first call, cached on disk; its cache refreshed here, once);
    numba code calls :func:`correct_frame` with the named tuples.

    ``kernel(state, frame, params, d, out) -> (status, h_used)`` updates the arrays of
    ``state`` (:class:`FrameState`: ``R`` (3, 3), ``v, x, b_g, b_a`` (3), ``p`` (N, 3),
    ``rejected`` (N,) int64, ``provisional`` (N,) bool (the warm-up flags), ``elapsed``
    (1,) (the sum of the correction durations), ``R_last`` (3, 3) (``R`` after the last
    correction with ``h > 0``, zeros before)) in place. ``frame`` (:class:`FrameInput`):
    ``rows`` (m,) int64 are the rows of ``p`` measured at ``y`` (m, 3), body frame;
    ``new`` (m,) marks the landmarks first seen in this frame (the caller has grown
    ``p``, ``rejected`` and ``provisional`` for them), which the kernel initialises first,
    as ``observer.reference._add_landmarks``; ``h`` the duration. ``params`` is
    :func:`pack_params`, ``d`` the unit gravity direction. ``out`` (:class:`FrameOutput`):
    ``r`` (m, 3) the innovations before gating, ``keep`` (m,) the gate's verdict,
    ``omega`` (3) ``Omega_Delta``. ``h_used`` is ``h``, or 0.0 when nothing was corrected
    (no landmark, ``h <= 0`` — then ``r`` and ``keep`` are not written — or all gated
    out). ``status`` is :data:`STATUS_OK` or :data:`STATUS_INADMISSIBLE` (SUM form,
    ``k_p + m k_x <= 0`` for the ``m`` kept landmarks: the arrays are then partly updated
    — new landmarks, gate — and must be discarded, as ``observer.reference.correct``
    raises). Callable from Python and from numba code.
    """
    if not HAVE_NUMBA:
        raise ObserverError("the compiled correction needs numba (pip install numba)")
    refresh(HELPERS, SOURCES)
    return correct_frame_tuples


def correct_state(
    state: ObserverState,
    ids: NDArray[np.int64],
    positions: Array,
    h: float,
    settings: ObserverSettings,
    params: Array | None = None,
) -> tuple[ObserverState, Correction]:
    """``observer.reference.correct`` through the compiled kernel: same results (to rounding),
    same ``Correction``, same ``ObserverError``s. ``params`` (:func:`pack_params` of
    ``settings``) may be passed to save packing them per frame.
    """
    m_all = len(ids)
    require_unique_ids(ids.tolist())
    none = np.zeros(0, dtype=np.int64)
    known = state.landmark_index()
    n = len(state.ids)
    rows = np.empty(m_all, dtype=np.int64)
    fresh: list[int] = []
    for j, i in enumerate(ids.tolist()):
        row = known.get(int(i))
        if row is None:
            row = n + len(fresh)
            fresh.append(j)
        rows[j] = row
    if not fresh and (m_all == 0 or h <= 0.0):
        empty = np.zeros((0, 3))
        if h > 0.0:
            state = replace(state, elapsed=state.elapsed + h, R_last=state.R)
        return state, Correction(state.stamp_ns, ids, empty, np.zeros(3), 0.0, none, none)
    new = np.zeros(m_all, dtype=np.bool_)
    new[fresh] = True
    grow = len(fresh)
    p = np.concatenate([np.asarray(state.p, dtype=np.float64).reshape(n, 3), np.zeros((grow, 3))])
    old = state.rejected if len(state.rejected) == n else np.zeros(n, dtype=np.int64)
    rejected = np.concatenate([np.asarray(old, dtype=np.int64), np.zeros(grow, dtype=np.int64)])
    flags = state.provisional if len(state.provisional) == n else np.zeros(n, dtype=np.bool_)
    provisional = np.concatenate([np.asarray(flags, dtype=np.bool_), np.zeros(grow, np.bool_)])
    elapsed = np.array([state.elapsed], dtype=np.float64)
    R_last = np.array(state.R_last, dtype=np.float64).reshape(3, 3)
    R = np.array(state.R, dtype=np.float64)
    v = np.array(state.v, dtype=np.float64)
    x = np.array(state.x, dtype=np.float64)
    b_g = np.array(state.b_g, dtype=np.float64)
    b_a = np.array(state.b_a, dtype=np.float64)
    y = np.ascontiguousarray(positions, dtype=np.float64).reshape(m_all, 3)
    r = np.zeros((m_all, 3))
    keep = np.ones(m_all, dtype=np.bool_)
    omega = np.zeros(3)
    packed = pack_params(settings) if params is None else params
    arrays = (R, v, x, p, b_g, b_a, rejected, provisional, elapsed, R_last)
    frame = (rows, y, new, float(h))  # plain tuples in FrameState's, FrameInput's and
    out = (r, keep, omega)  # FrameOutput's field order: the fast call from Python
    status, h_used = correct_frame_kernel()(arrays, frame, packed, settings.gravity.d, out)
    if status == STATUS_INADMISSIBLE:
        raise ObserverError(
            f"gains violate k_p + n k_x > 0 for n = {int(keep.sum())} landmarks (Theorem 1): "
            f"k_p = {settings.gains.k_p}, k_x = {settings.gains.k_x}"
        )
    new_ids = ids[fresh]
    grown = replace(
        state,
        ids=np.concatenate([state.ids, new_ids]),
        p=p,
        rejected=rejected,
        provisional=provisional,
        elapsed=float(elapsed[0]),
        R_last=R_last,
    )
    if h <= 0.0:
        empty = np.zeros((0, 3))
        return grown, Correction(state.stamp_ns, ids, empty, np.zeros(3), 0.0, new_ids, none)
    rejected_ids = ids[~keep]
    if h_used == 0.0:  # every landmark gated out
        return grown, Correction(state.stamp_ns, ids, r, omega, 0.0, new_ids, rejected_ids)
    after = replace(grown, R=R, v=v, x=x, b_g=b_g, b_a=b_a)
    return after, Correction(state.stamp_ns, ids, r, omega, float(h), new_ids, rejected_ids)
