"""The right-invariant EKF of :mod:`.filter`, compiled (numba): the same equations on flat
arrays updated in place, equal to the reference to rounding (tests: 1e-10).

Per IMU sample only the robot block is touched: ``P_rr <- Phi (P_rr + Q) Phi^T`` and the
product of the transitions since the last frame is accumulated in ``acc`` (15x15); a
frame first applies it to the robot-landmark cross terms once (``P_rl <- acc P_rl``,
:func:`flush`), so a sample costs the same for any number of landmarks. The update
exploits the sparsity of ``H`` (``p^ x`` on the attitude, ``-I`` on the position, ``I``
on the landmark): ``H P`` and ``P H^T`` cost ``O(m dim)``, the Joseph form
``(I - K H) P (I - K H)^T + K N K^T`` two ``dim^2 x 3m`` products, ``S`` is solved by
Cholesky.

State arrays: ``R`` (3, 3), ``v``, ``x`` (3), ``b`` (6: ``b_g``, ``b_a``), ``p`` (cap, 3),
``P`` (base + 3 cap, base + 3 cap) of which ``[:base + 3n, :base + 3n]`` is used, ``acc``
(base, base), ``C`` (3, 3) the camera-IMU rotation estimate. ``base`` (= ``acc``'s size) is
the robot block and the first landmark row: 15, or 18 when the rotation is estimated (its
error ``dc`` in rows 15:18, :mod:`.filter`'s docstring); with 15 ``C`` is unused and the
arithmetic is that of the filter without it. ``noise`` is :func:`pack_noise`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.jit import HAVE_NUMBA, jit, refresh
from lislam_cli.inekf.filter import ROBOT, InekfSettings
from lislam_cli.observer.compiled.kit import flow, rotation_step

__all__ = [
    "HAVE_NUMBA",
    "SOURCES",
    "block_loop",
    "correct_frame",
    "flush",
    "pack_noise",
    "propagate_step",
]

Array = NDArray[np.float64]
Ints = NDArray[np.int64]
Bools = NDArray[np.bool_]


def pack_noise(settings: InekfSettings) -> Array:
    """``[gyro^2, accel^2, gyro_bias^2, accel_bias^2, landmark^2]`` (variances, densities)."""
    n = settings.imu
    return np.array([n.gyro, n.accel, n.gyro_bias, n.accel_bias, settings.landmark]) ** 2


@jit
def _hat_mul_left(q: Array, M: Array, cols: int, out: Array, sign: float) -> None:
    """``out[0:3, :] += sign * q^x M[0:3, :]`` over the first ``cols`` columns."""
    for c in range(cols):
        m0, m1, m2 = M[0, c], M[1, c], M[2, c]
        out[0, c] += sign * (q[1] * m2 - q[2] * m1)
        out[1, c] += sign * (q[2] * m0 - q[0] * m2)
        out[2, c] += sign * (q[0] * m1 - q[1] * m0)


@jit
def _bias_input(R: Array, v: Array, x: Array, B: Array) -> None:
    """``filter._bias_input`` into ``B`` (9x6)."""
    B[:, :] = 0.0
    for a in range(3):
        for c in range(3):
            B[a, c] = -R[a, c]
            B[3 + a, 3 + c] = -R[a, c]
    for c in range(3):  # -(v x R[:, c]), -(x x R[:, c])
        r0, r1, r2 = R[0, c], R[1, c], R[2, c]
        B[3, c] = -(v[1] * r2 - v[2] * r1)
        B[4, c] = -(v[2] * r0 - v[0] * r2)
        B[5, c] = -(v[0] * r1 - v[1] * r0)
        B[6, c] = -(x[1] * r2 - x[2] * r1)
        B[7, c] = -(x[2] * r0 - x[0] * r2)
        B[8, c] = -(x[0] * r1 - x[1] * r0)


@jit
def _extrinsic_input(B: Array, w: Array, a: Array, Bc: Array) -> None:
    """``filter._extrinsic_input`` into ``Bc`` (9x3): ``-B_g w^x - B_a a^x``."""
    for r in range(9):  # row r of -B_g w^x - B_a a^x, written out
        g0, g1, g2 = B[r, 0], B[r, 1], B[r, 2]
        a0, a1, a2 = B[r, 3], B[r, 4], B[r, 5]
        Bc[r, 0] = -(g1 * w[2] - g2 * w[1]) - (a1 * a[2] - a2 * a[1])
        Bc[r, 1] = -(g2 * w[0] - g0 * w[2]) - (a2 * a[0] - a0 * a[2])
        Bc[r, 2] = -(g0 * w[1] - g1 * w[0]) - (a0 * a[1] - a1 * a[0])


@jit
def _transition(
    R0: Array, v0: Array, x0: Array, R1: Array, v1: Array, x1: Array, h: float, g: Array,
    Phi: Array, wh: Array, ah: Array,
) -> None:  # fmt: skip
    """``filter.transition`` into ``Phi`` (15x15, or 18x18 with the columns of ``dc`` for
    the held bias-corrected input ``wh``, ``ah``)."""
    nr = Phi.shape[0]
    Phi[:, :] = 0.0
    for i in range(nr):
        Phi[i, i] = 1.0
    gx = (0.0, -g[2], g[1], g[2], 0.0, -g[0], -g[1], g[0], 0.0)  # g^x by rows
    for a in range(3):
        for c in range(3):
            Phi[3 + a, c] = gx[3 * a + c] * h
            Phi[6 + a, c] = 0.5 * h * h * gx[3 * a + c]
        Phi[6 + a, 3 + a] = h
    B0 = np.empty((9, 6))
    B1 = np.empty((9, 6))
    _bias_input(R0, v0, x0, B0)
    _bias_input(R1, v1, x1, B1)
    _input_columns(Phi, B0, B1, 9, h)
    if nr > ROBOT:
        C0, C1 = np.empty((9, 3)), np.empty((9, 3))
        _extrinsic_input(B0, wh, ah, C0)
        _extrinsic_input(B1, wh, ah, C1)
        _input_columns(Phi, C0, C1, ROBOT, h)


@jit
def _input_columns(Phi: Array, A0: Array, A1: Array, col: int, h: float) -> None:
    """The trapezoid of an input's columns into ``Phi[:9, col:]``: ``h/2 (A1 + Phi_nav A0)``
    (``A0``, ``A1``: the input matrix at the interval's two ends)."""
    for r in range(9):
        for c in range(A0.shape[1]):
            s = A1[r, c]
            for k in range(9):
                s += Phi[r, k] * A0[k, c]
            Phi[r, col + c] = 0.5 * h * s


@jit
def _add_process_noise(P: Array, v: Array, x: Array, h: float, noise: Array) -> None:
    """``P_rr += filter.process_noise(v, x, h)``."""
    sg, sa = noise[0] * h, noise[1] * h
    G = np.zeros((9, 3))
    for a in range(3):
        G[a, a] = 1.0
    G[3, 1], G[3, 2], G[4, 0], G[4, 2], G[5, 0], G[5, 1] = -v[2], v[1], v[2], -v[0], -v[1], v[0]
    G[6, 1], G[6, 2], G[7, 0], G[7, 2], G[8, 0], G[8, 1] = -x[2], x[1], x[2], -x[0], -x[1], x[0]
    for a in range(9):
        for c in range(9):
            P[a, c] += sg * (G[a, 0] * G[c, 0] + G[a, 1] * G[c, 1] + G[a, 2] * G[c, 2])
    for a in range(3):
        P[3 + a, 3 + a] += sa
        P[9 + a, 9 + a] += noise[2] * h
        P[12 + a, 12 + a] += noise[3] * h


@jit
def propagate_step(
    R: Array, v: Array, x: Array, b: Array, w_in: Array, a_in: Array, h: float, g: Array,
    noise: Array, P: Array, acc: Array,
) -> None:  # fmt: skip
    """``filter.propagate`` over ``h`` with the raw input ``w_in, a_in``, in place; the
    cross terms wait in ``acc`` (``acc <- Phi acc``)."""
    if h == 0.0:
        return
    w = np.empty(3)
    a = np.empty(3)
    for c in range(3):
        w[c] = w_in[c] - b[c]
        a[c] = a_in[c] - b[3 + c]
    R1, v1, x1 = np.empty((3, 3)), np.empty(3), np.empty(3)
    flow(R, v, x, w, a, h, g, R1, v1, x1)
    nr = acc.shape[0]  # the robot block: 15, or 18 with dc
    Phi = np.empty((nr, nr))
    _transition(R, v, x, R1, v1, x1, h, g, Phi, w, a)
    _add_process_noise(P, v, x, h, noise)
    T = np.zeros((nr, nr))  # Phi P_rr
    for i in range(nr):
        for k in range(nr):
            f = Phi[i, k]
            if f != 0.0:
                for j in range(nr):
                    T[i, j] += f * P[k, j]
    U = np.zeros((nr, nr))  # Phi T^T = Phi P_rr Phi^T
    for i in range(nr):
        for k in range(nr):
            f = Phi[i, k]
            if f != 0.0:
                for j in range(nr):
                    U[i, j] += f * T[j, k]
    for i in range(nr):
        for j in range(i, nr):
            s = 0.5 * (U[i, j] + U[j, i])
            P[i, j] = s
            P[j, i] = s
    A = np.zeros((nr, nr))  # Phi acc
    for i in range(nr):
        for k in range(nr):
            f = Phi[i, k]
            if f != 0.0:
                for j in range(nr):
                    A[i, j] += f * acc[k, j]
    acc[:, :] = A
    R[:, :] = R1
    v[:] = v1
    x[:] = x1


@jit
def flush(P: Array, acc: Array, dim: int) -> None:
    """``P_rl <- acc P_rl`` (and ``P_lr`` its transpose), ``acc <- I`` (``r``: ``acc``'s
    rows)."""
    nr = acc.shape[0]
    T = np.zeros(nr)
    for j in range(nr, dim):
        for i in range(nr):
            s = 0.0
            for k in range(nr):
                s += acc[i, k] * P[k, j]
            T[i] = s
        for i in range(nr):
            P[i, j] = T[i]
            P[j, i] = T[i]
    acc[:, :] = 0.0
    for i in range(nr):
        acc[i, i] = 1.0


@jit
def _cholesky_solve(S: Array, B: Array) -> bool:
    """``B <- S^-1 B`` for symmetric positive definite ``S`` (overwritten by its
    Cholesky factor); False when ``S`` is not positive definite."""
    n = S.shape[0]
    for j in range(n):
        d = S[j, j]
        for k in range(j):
            d -= S[j, k] * S[j, k]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        S[j, j] = d
        for i in range(j + 1, n):
            s = S[i, j]
            for k in range(j):
                s -= S[i, k] * S[j, k]
            S[i, j] = s / d
    cols = B.shape[1]
    for i in range(n):  # forward: L Y = B
        for k in range(i):
            f = S[i, k]
            for c in range(cols):
                B[i, c] -= f * B[k, c]
        inv = 1.0 / S[i, i]
        for c in range(cols):
            B[i, c] *= inv
    for i in range(n - 1, -1, -1):  # back: L^T X = Y
        for k in range(i + 1, n):
            f = S[k, i]
            for c in range(cols):
                B[i, c] -= f * B[k, c]
        inv = 1.0 / S[i, i]
        for c in range(cols):
            B[i, c] *= inv
    return True


@jit
def _h_rows(M: Array, rows: Ints, p: Array, dim: int, out: Array, base: int) -> None:
    """``out = H M`` (3m x dim) for a ``dim``-row ``M``: block ``j`` is
    ``p^_i x M[0:3] - M[6:9] + M[L_i]`` (``L_i = base + 3 i``)."""
    for j in range(rows.shape[0]):
        li = base + 3 * rows[j]
        blk = out[3 * j : 3 * j + 3]
        for a in range(3):
            for c in range(dim):
                blk[a, c] = M[li + a, c] - M[6 + a, c]
        _hat_mul_left(p[rows[j]], M, dim, blk, 1.0)


@jit
def _world_noise(R: Array, C: Array, out: Array) -> None:
    """``out = R C R^T`` (3x3): the noise of ``R y`` for a body-frame covariance ``C``."""
    for a in range(3):
        for c in range(3):
            s = 0.0
            for k in range(3):
                s += R[a, k] * (C[k, 0] * R[c, 0] + C[k, 1] * R[c, 1] + C[k, 2] * R[c, 2])
            out[a, c] = s


@jit
def retract_robot(
    delta: Array, Q: Array, J: Array, Rn: Array, R: Array, v: Array, x: Array, b: Array
) -> None:
    """``X^ <- exp(delta_xi) X^`` on the robot and ``b^ <- b^ + delta_b``, in place, with
    ``Q = exp(delta_R)``, ``J`` its left Jacobian and ``Rn = Q R`` (``rotation_step``)."""
    R[:, :] = Rn
    v0, x0 = v.copy(), x.copy()
    for a in range(3):
        v[a] = Q[a, 0] * v0[0] + Q[a, 1] * v0[1] + Q[a, 2] * v0[2]
        x[a] = Q[a, 0] * x0[0] + Q[a, 1] * x0[1] + Q[a, 2] * x0[2]
        for c in range(3):
            v[a] += J[a, c] * delta[3 + c]
            x[a] += J[a, c] * delta[6 + c]
    for c in range(6):
        b[c] += delta[9 + c]


@jit
def landmark_step(
    p: Array, de: Array, delta: Array, Q: Array, J: Array, dxi: Array, d: Array
) -> None:
    """``d = p^ - p^+`` of a landmark retracted by ``exp(delta_xi)``: its Euclidean
    correction ``de`` moved to ``xi_p = de + p^ x delta_R`` (``dxi``, scratch), then
    ``p^+ = Q p^ + J xi_p``."""
    dxi[0] = de[0] + p[1] * delta[2] - p[2] * delta[1]
    dxi[1] = de[1] + p[2] * delta[0] - p[0] * delta[2]
    dxi[2] = de[2] + p[0] * delta[1] - p[1] * delta[0]
    for a in range(3):
        new = Q[a, 0] * p[0] + Q[a, 1] * p[1] + Q[a, 2] * p[2]
        new += J[a, 0] * dxi[0] + J[a, 1] * dxi[1] + J[a, 2] * dxi[2]
        d[a] = p[a] - new


@jit
def _update(
    R: Array, v: Array, x: Array, b: Array, p: Array, P: Array, n: int, rows: Ints, y: Array,
    sigma2: float, cov: Array, full: Bools, z: Array, base: int, C: Array,
) -> bool:  # fmt: skip
    """The stacked update of ``filter._update``; ``z`` (3m) receives the innovation.
    Detection ``j`` has noise ``R cov[j] R^T`` where ``full[j]``, else ``sigma2 I`` (``y``,
    ``cov`` already rotated by ``C`` when ``base > 15``; ``C`` is then retracted too)."""
    m = rows.shape[0]
    dim = base + 3 * n
    q = 3 * m
    for j in range(m):
        i = rows[j]
        for a in range(3):
            Ry = R[a, 0] * y[j, 0] + R[a, 1] * y[j, 1] + R[a, 2] * y[j, 2]
            z[3 * j + a] = Ry - (p[i, a] - x[a])
    HP = np.empty((q, dim))
    _h_rows(P, rows, p, dim, HP, base)
    HPt = np.ascontiguousarray(HP[:, :].T)  # P H^T (dim x q): P symmetric
    S = np.empty((q, q))
    _h_rows(HPt, rows, p, q, S, base)  # H (P H^T)
    N = np.zeros((m, 3, 3))  # the world-frame noise blocks of the full detections
    for j in range(m):
        if full[j]:
            _world_noise(R, cov[j], N[j])
            for a in range(3):
                for c in range(3):
                    S[3 * j + a, 3 * j + c] += N[j, a, c]
        else:
            for a in range(3):
                S[3 * j + a, 3 * j + a] += sigma2
    X = HP.copy()  # S^-1 H P = K^T
    if not _cholesky_solve(S, X):
        return False
    delta = np.zeros(dim)
    for c in range(q):
        zc = z[c]
        for a in range(dim):
            delta[a] += X[c, a] * zc
    # Joseph: A = P - K (H P); P+ = A - (A H^T - sigma2 K) K^T
    A = P[:dim, :dim].copy()
    for c in range(q):
        for a in range(dim):
            k = X[c, a]
            if k != 0.0:
                for bb in range(dim):
                    A[a, bb] -= k * HP[c, bb]
    AHt = np.empty((q, dim))  # (A H^T)^T = H A^T
    At = np.ascontiguousarray(A.T)
    _h_rows(At, rows, p, dim, AHt, base)
    for c in range(q):
        j = c // 3
        if full[j]:
            r, o = c - 3 * j, 3 * j
            for a in range(dim):
                AHt[c, a] -= (
                    N[j, r, 0] * X[o, a] + N[j, r, 1] * X[o + 1, a] + N[j, r, 2] * X[o + 2, a]
                )
        else:
            for a in range(dim):
                AHt[c, a] -= sigma2 * X[c, a]
    for c in range(q):
        for a in range(dim):
            w = AHt[c, a]
            if w != 0.0:
                for bb in range(dim):
                    A[a, bb] -= w * X[c, bb]
    P[:dim, :dim] = A
    # retraction X^ <- exp(delta_xi) X^
    Q, J, Rn = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    rotation_step(delta[0], delta[1], delta[2], 1.0, R, Q, J, Rn)
    retract_robot(delta, Q, J, Rn, R, v, x, b)
    if base > ROBOT:  # C^ <- exp(d_c) C^, R^ <- (Q R^) exp(-d_c)
        Qc, Jc, Cn = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
        rotation_step(delta[ROBOT], delta[ROBOT + 1], delta[ROBOT + 2], 1.0, C, Qc, Jc, Cn)
        C[:, :] = Cn
        R0 = R.copy()
        for a in range(3):
            for c in range(3):
                R[a, c] = R0[a, 0] * Qc[c, 0] + R0[a, 1] * Qc[c, 1] + R0[a, 2] * Qc[c, 2]
    D = np.empty((n, 3))  # p^ - p^+
    dxi = np.empty(3)
    for i in range(n):
        o = base + 3 * i
        landmark_step(p[i], delta[o : o + 3], delta, Q, J, dxi, D[i])
        for a in range(3):
            p[i, a] -= D[i, a]
    # change of basis M P M^T, M: landmark rows += (p^ - p^+) x (attitude rows)
    for i in range(n):
        o = base + 3 * i
        _hat_mul_left(D[i], P[0:3], dim, P[o : o + 3], 1.0)
    for i in range(n):
        o = base + 3 * i
        for r in range(dim):
            c0, c1, c2 = P[r, 0], P[r, 1], P[r, 2]
            d = D[i]
            P[r, o] += d[1] * c2 - d[2] * c1
            P[r, o + 1] += d[2] * c0 - d[0] * c2
            P[r, o + 2] += d[0] * c1 - d[1] * c0
    for a in range(dim):
        for bb in range(a + 1, dim):
            s = 0.5 * (P[a, bb] + P[bb, a])
            P[a, bb] = s
            P[bb, a] = s
    return True


@jit
def _augment(
    R: Array, x: Array, p: Array, P: Array, n: int, y: Array, sigma2: float, cov: Array,
    full: bool, base: int,
) -> None:  # fmt: skip
    """``filter._augment`` of one landmark measured at ``y`` as row ``n`` of ``p`` (noise
    ``R cov R^T`` when ``full``, else ``sigma2 I``), the landmarks from row ``base``."""
    dim = base + 3 * n
    for a in range(3):
        p[n, a] = x[a] + R[a, 0] * y[0] + R[a, 1] * y[1] + R[a, 2] * y[2]
    q = p[n]
    FP = np.empty((3, dim))  # -q x P[0:3] + P[6:9]
    for a in range(3):
        for c in range(dim):
            FP[a, c] = P[6 + a, c]
    _hat_mul_left(q, P[0:3], dim, FP, -1.0)
    for a in range(3):
        for c in range(dim):
            P[dim + a, c] = FP[a, c]
            P[c, dim + a] = FP[a, c]
    FPt = np.ascontiguousarray(FP[:, 0:9].T)  # (9, 3): columns 0:9 of F P, transposed
    blk = np.empty((3, 3))
    for a in range(3):
        for c in range(3):
            blk[a, c] = FPt[6 + a, c]
    _hat_mul_left(q, FPt[0:3], 3, blk, -1.0)  # F (F P)^T
    if full:
        N = np.empty((3, 3))
        _world_noise(R, cov, N)
        for a in range(3):
            for c in range(3):
                P[dim + a, dim + c] = 0.5 * (blk[a, c] + blk[c, a]) + N[a, c]
        return
    for a in range(3):
        for c in range(3):
            P[dim + a, dim + c] = 0.5 * (blk[a, c] + blk[c, a]) + (sigma2 if a == c else 0.0)


@jit
def _rotate_detection(C: Array, y: Array, cov: Array, y_out: Array, cov_out: Array) -> None:
    """``C y`` and ``C cov C^T``: a detection moved by the camera-IMU rotation estimate."""
    for a in range(3):
        y_out[a] = C[a, 0] * y[0] + C[a, 1] * y[1] + C[a, 2] * y[2]
    _world_noise(C, cov, cov_out)


@jit
def correct_frame(
    R: Array, v: Array, x: Array, b: Array, p: Array, P: Array, acc: Array, n: int,
    rows: Ints, y: Array, new: Bools, cov: Array, full: Bools, noise: Array, z_out: Array,
    C: Array,
) -> int:  # fmt: skip
    """One frame: ``rows[j]`` the row of ``p`` measured at ``y[j]`` (covariance ``cov[j]``
    where ``full[j]``, else the constant noise), ``new[j]`` the
    landmarks first seen (rows ``n, n+1, ..`` in order; ``p`` and ``P`` have room).
    ``z_out`` (m, 3) receives the innovations (zero for new ones). With the rotation
    estimated (``acc`` 18x18) the detections are rotated by ``C`` (the known ones before
    the update, the new ones by the updated ``C``). Returns the number of landmarks after
    the frame, or -1 when ``S`` is not positive definite."""
    m = rows.shape[0]
    base = acc.shape[0]
    ext = base > ROBOT
    flush(P, acc, base + 3 * n)
    known = 0
    for j in range(m):
        if not new[j]:
            known += 1
    z_out[:, :] = 0.0
    if known > 0:
        k_rows = np.empty(known, dtype=np.int64)
        k_y = np.empty((known, 3))
        k_cov = np.empty((known, 3, 3))
        k_full = np.empty(known, dtype=np.bool_)
        c = 0
        for j in range(m):
            if not new[j]:
                k_rows[c] = rows[j]
                if ext:
                    _rotate_detection(C, y[j], cov[j], k_y[c], k_cov[c])
                else:
                    k_y[c] = y[j]
                    k_cov[c] = cov[j]
                k_full[c] = full[j]
                c += 1
        z = np.empty(3 * known)
        if not _update(R, v, x, b, p, P, n, k_rows, k_y, noise[4], k_cov, k_full, z, base, C):
            return -1
        c = 0
        for j in range(m):
            if not new[j]:
                z_out[j, 0], z_out[j, 1], z_out[j, 2] = z[3 * c], z[3 * c + 1], z[3 * c + 2]
                c += 1
    y_new, cov_new = np.empty(3), np.empty((3, 3))
    for j in range(m):
        if new[j]:
            if ext:
                _rotate_detection(C, y[j], cov[j], y_new, cov_new)
                _augment(R, x, p, P, n, y_new, noise[4], cov_new, full[j], base)
            else:
                _augment(R, x, p, P, n, y[j], noise[4], cov[j], full[j], base)
            n += 1
    return n


_IMU, _QUERY = 1, 2


@jit
def block_loop(
    kinds: NDArray[np.int8], index: Ints, imu_stamps: Ints, gyro: Array, accel: Array,
    query_stamps: Ints, frame_stamps: Ints, applied: Bools, offsets: Ints, det_rows: Ints,
    det_new: Bools, det_y: Array, det_cov: Array, det_full: Bools, n_after: Ints,
    snap_off: Ints,
    R: Array, v: Array, x: Array, b: Array, p: Array, P: Array, acc: Array, inp: Array,
    clock: Ints, noise: Array, g: Array, C: Array,
    imu_R: Array, imu_v: Array, imu_x: Array, query_R: Array, query_v: Array, query_x: Array,
    query_valid: Bools, query_frame: Ints, z_out: Array, h_out: Array, state_stamp: Ints,
    snap: Array, fail: Ints, imu_P: Array, imu_bg: Array, frame_b: Array,
) -> int:  # fmt: skip
    """A block of events (``observer.blocks.Block`` order) through the filter, state in place.

    ``clock``: stamp, last frame stamp, started, have input, landmarks; ``C`` the
    camera-IMU rotation (used when ``acc`` is 18x18: module docstring). An IMU sample
    propagates with the held input to its stamp and becomes the held input; a query
    propagates a copy of the mean; an applied frame propagates, then
    :func:`correct_frame`. ``imu_P`` (k, 15, 15) and ``imu_bg`` (k, 3) receive the robot
    covariance and the gyro bias at every IMU sample, ``frame_b`` (frames, 6) the biases
    after every applied frame. Returns 0, or 2 (not finite, or ``S``
    not positive definite, at event ``fail[0]``).
    """
    last_frame = -1
    R1, v1, x1 = np.empty((3, 3)), np.empty(3), np.empty(3)
    w, a = np.empty(3), np.empty(3)
    for e in range(kinds.shape[0]):
        kind = kinds[e]
        j = index[e]
        if kind == _IMU:
            t = imu_stamps[j]
            if clock[2] == 0:
                clock[0], clock[1], clock[2] = t, t, 1
            elif clock[3] == 1:
                propagate_step(R, v, x, b, inp[0:3], inp[3:6], (t - clock[0]) * 1e-9, g,
                               noise, P, acc)  # fmt: skip
            clock[0] = t
            inp[0:3] = gyro[j]
            inp[3:6] = accel[j]
            clock[3] = 1
            imu_R[j] = R
            imu_v[j] = v
            imu_x[j] = x
            imu_P[j] = P[:ROBOT, :ROBOT]
            imu_bg[j] = b[0:3]
            if not _finite(R, v, x):
                fail[0] = e
                return 2
        elif kind == _QUERY:
            query_frame[j] = last_frame
            if clock[2] == 1:
                t = query_stamps[j]
                h = (t - clock[0]) * 1e-9
                if clock[3] == 0 or h == 0.0:
                    query_R[j], query_v[j], query_x[j] = R, v, x
                else:
                    for c in range(3):
                        w[c] = inp[c] - b[c]
                        a[c] = inp[3 + c] - b[3 + c]
                    flow(R, v, x, w, a, h, g, R1, v1, x1)
                    query_R[j], query_v[j], query_x[j] = R1, v1, x1
                query_valid[j] = True
        else:
            last_frame = j
            if not applied[j]:
                continue
            t = frame_stamps[j]
            if clock[3] == 1 and t > clock[0]:
                propagate_step(R, v, x, b, inp[0:3], inp[3:6], (t - clock[0]) * 1e-9, g,
                               noise, P, acc)  # fmt: skip
                clock[0] = t
            lo, hi = offsets[j], offsets[j + 1]
            n = correct_frame(R, v, x, b, p, P, acc, clock[4], det_rows[lo:hi], det_y[lo:hi],
                              det_new[lo:hi], det_cov[lo:hi], det_full[lo:hi], noise,
                              z_out[lo:hi], C)  # fmt: skip
            if n < 0:
                fail[0] = e
                return 2
            clock[4] = n
            frame_b[j] = b
            h_out[j] = (t - clock[1]) * 1e-9
            clock[1] = t
            state_stamp[j] = t
            s0 = snap_off[j]
            ok = _finite(R, v, x)
            for i in range(n):
                for c in range(3):
                    snap[s0 + i, c] = p[i, c]
                    ok = ok and np.isfinite(p[i, c])
            if not ok:
                fail[0] = e
                return 2
    flush(P, acc, acc.shape[0] + 3 * clock[4])
    return 0


@jit
def _finite(R: Array, v: Array, x: Array) -> bool:
    total = 0.0
    for r in range(3):
        total += v[r] + x[r] + R[r, 0] + R[r, 1] + R[r, 2]
    return bool(np.isfinite(total))


_HERE = Path(__file__).resolve().parent
#: What the kernels are built from: their cache is flushed when any of them changes.
SOURCES = (
    _HERE / "compiled.py",
    _HERE / "filter.py",
    _HERE.parent / "observer" / "compiled" / "kit.py",
)

if HAVE_NUMBA:  # pragma: no cover - depends on the environment
    refresh(
        (
            _hat_mul_left, _bias_input, _extrinsic_input, _transition, _add_process_noise,
            propagate_step, flush,
            _cholesky_solve, _h_rows, _world_noise, _update, _augment, _rotate_detection,
            correct_frame, _finite, block_loop,
        ),
        SOURCES,
    )  # fmt: skip
