"""The star-covariance filter of :mod:`.star`, compiled (numba): the same equations on
flat arrays updated in place, equal to the reference to rounding (tests).

The covariance is kept in the tree's own coordinates, ``e_j = G_j e_r + w_j``: ``G``
(cap, 3, 15) and ``W = cov(w_j)`` (cap, 3, 3), relative to a robot block ``P_ref``
(15, 15) and the transitions ``M`` (15, 15) since: the reference's blocks are
``C_j = P_ref G_j^T`` (cross block ``M C_j``) and ``D_j = W_j + G_j P_ref G_j^T``
(:func:`to_blocks`, :func:`from_blocks`). Other arrays: ``R`` (3, 3), ``v``, ``x`` (3),
``b`` (6), ``p`` (cap, 3), ``P`` (15, 15); the first ``n`` landmark rows are used.
Propagation is :func:`.compiled.propagate_step` (robot block, ``M <- Phi M``).

A frame first moves every landmark to the current ``P`` (:func:`rebase`: ``O(n)``, 15x3
work per landmark). A detection of landmark ``i`` then leaves every other ``W_j``
unchanged and moves ``G_j`` only by the basis change of the retraction,
``G_j <- G_j + [hat(p^_j - p^_j+) | 0]`` — exactly the reference's ``C_j <- P' G_j^T``,
``D_j <- D_j - G_j C_j + G_j P' G_j^T`` and basis change — and needs no 18x18 joint for
landmark ``i`` either (:func:`_update_one`): ``O(1)`` 3x15 work plus ~80 flops per landmark
(its mean shift ``G_j delta_r``). No array is allocated per landmark.

The loops keep the bits of plain loops (no fastmath) and vectorise anyway: products sum
over ``k`` unrolled and loop over the output's columns (a run-time count, padded with zero
columns to 16 or 32), see :func:`_mul` and docs/observer.md section 7.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.jit import HAVE_NUMBA, jit, refresh
from lislam_cli.inekf.compiled import propagate_step, retract_robot
from lislam_cli.inekf.filter import ROBOT
from lislam_cli.observer.compiled.kit import rotation_step

__all__ = [
    "HAVE_NUMBA",
    "SOURCES",
    "correct_known",
    "from_blocks",
    "propagate_step",
    "rebase",
    "to_blocks",
]

Array = NDArray[np.float64]
Ints = NDArray[np.int64]

N = ROBOT + 3  # the joint (robot, landmark i)


@jit
def _lu(A: Array, piv: Ints) -> bool:
    """``A <- L\\U`` with partial pivoting (LAPACK's ``getrf``, as ``np.linalg.solve``);
    False when singular."""
    n = A.shape[0]
    for k in range(n):
        best, at = abs(A[k, k]), k
        for r in range(k + 1, n):
            if abs(A[r, k]) > best:
                best, at = abs(A[r, k]), r
        piv[k] = at
        if not best > 0.0:
            return False
        r = piv[k]
        if r != k:
            for c in range(n):
                A[k, c], A[r, c] = A[r, c], A[k, c]
        inv = 1.0 / A[k, k]
        for r in range(k + 1, n):
            f = A[r, k] * inv
            A[r, k] = f
            if f != 0.0:
                for c in range(k + 1, n):
                    A[r, c] -= f * A[k, c]
    return True


@jit
def _lu_solve(A: Array, piv: Ints, B: Array) -> None:
    """``B <- A^-1 B`` with the factor of :func:`_lu`."""
    n, cols = A.shape[0], B.shape[1]
    for k in range(n):
        r = piv[k]
        if r != k:
            for c in range(cols):
                B[k, c], B[r, c] = B[r, c], B[k, c]
    for i in range(n):
        for k in range(i):
            f = A[i, k]
            if f != 0.0:
                for c in range(cols):
                    B[i, c] -= f * B[k, c]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            f = A[i, k]
            if f != 0.0:
                for c in range(cols):
                    B[i, c] -= f * B[k, c]
        inv = 1.0 / A[i, i]
        for c in range(cols):
            B[i, c] *= inv


@jit
def _to_tree(
    P: Array, Cj: Array, Dj: Array, F: Array, piv: Ints, ok: bool, X: Array, Gj: Array,
    Wj: Array,
) -> None:  # fmt: skip
    """``G_j = C_j^T P^-1``, ``W_j = D_j - G_j C_j`` (symmetric) with ``F``, ``piv`` the
    LU factor of ``P`` (``ok``: it exists; else NaN, as the reference's singular solve
    would fail); ``X`` (15, 3) scratch."""
    if not ok:
        Gj[:, :] = np.nan
        Wj[:, :] = np.nan
        return
    X[:, :] = Cj
    _lu_solve(F, piv, X)
    for a in range(3):
        for k in range(ROBOT):
            Gj[a, k] = X[k, a]
    for a in range(3):
        for c in range(a, 3):
            s = 0.0
            for k in range(ROBOT):
                s += Gj[a, k] * Cj[k, c]
            Wa = 0.5 * (Dj[a, c] + Dj[c, a]) - s
            Wj[a, c] = Wa
            Wj[c, a] = Wa


@jit
def to_blocks(Pref: Array, G: Array, W: Array, n: int, C: Array, D: Array) -> None:
    """The stored blocks of the first ``n`` landmarks (cross block ``M C_j``):
    ``C_j = P_ref G_j^T``, ``D_j = W_j + G_j C_j`` (symmetric)."""
    for j in range(n):
        for k in range(ROBOT):
            for c in range(3):
                s = 0.0
                for q in range(ROBOT):
                    s += Pref[k, q] * G[j, c, q]
                C[j, k, c] = s
        for a in range(3):
            for c in range(a, 3):
                s = 0.0
                for k in range(ROBOT):
                    s += G[j, a, k] * C[j, k, c]
                d = W[j, a, c] + s
                D[j, a, c] = d
                D[j, c, a] = d


@jit
def from_blocks(
    P: Array, C: Array, D: Array, M: Array, n: int, Pref: Array, G: Array, W: Array
) -> None:
    """The tree's coordinates of the stored blocks (``C``, ``D`` untouched; ``M`` set to
    the identity, ``P_ref`` to ``P``): ``G_j = (M C_j)^T P^-1``, ``W_j = D_j - G_j M C_j``."""
    F, piv = np.empty((ROBOT, ROBOT)), np.empty(ROBOT, dtype=np.int64)
    X, MC = np.empty((ROBOT, 3)), np.empty((ROBOT, 3))
    F[:, :] = P
    ok = _lu(F, piv)
    for j in range(n):
        for a in range(ROBOT):
            for c in range(3):
                s = 0.0
                for k in range(ROBOT):
                    s += M[a, k] * C[j, k, c]
                MC[a, c] = s
        _to_tree(P, MC, D[j], F, piv, ok, X, G[j], W[j])
    Pref[:, :] = P
    M[:, :] = 0.0
    for a in range(ROBOT):
        M[a, a] = 1.0


@jit
def _mul(A: Array, B: Array, out: Array) -> None:
    """``out = A B`` for ``A`` with 15 columns: each entry summed over ``k`` in order from
    0.0, as the plain triple loop (the same bits). The sum over ``k`` is unrolled and the
    loop over ``B``'s columns (a run-time count) vectorised: pad ``B`` to a multiple of 8
    columns."""
    for a in range(A.shape[0]):
        for c in range(B.shape[1]):
            s = 0.0
            for k in range(ROBOT):
                s += A[a, k] * B[k, c]
            out[a, c] = s


@jit
def rebase(P: Array, Pref: Array, M: Array, G: Array, W: Array, n: int) -> None:
    """The tree's coordinates after propagation: with ``X = P^-1 M P_ref``,
    ``G_j <- G_j X^T`` (``= (M P_ref G_j^T)^T P^-1``) and ``W_j <- W_j + G_j B G_j^T``,
    ``B = P_ref - (M P_ref)^T X`` (what the tree loses to the process noise); then
    ``P_ref <- P``, ``M <- I``. Nothing when ``M = I`` and ``P_ref = P``. Per landmark one
    product ``G_j [X^T | 0 | B | 0]`` (:func:`_mul`, 32 columns)."""
    same = True
    for a in range(ROBOT):
        for c in range(ROBOT):
            if M[a, c] != (1.0 if a == c else 0.0) or Pref[a, c] != P[a, c]:
                same = False
    if same:
        return
    W16 = ROBOT + 1
    MP, X, T = np.empty((ROBOT, W16)), np.empty((ROBOT, W16)), np.empty((ROBOT, W16))
    F, piv = np.empty((ROBOT, ROBOT)), np.empty(ROBOT, dtype=np.int64)
    Y, GY = np.zeros((ROBOT, 2 * W16)), np.empty((3, 2 * W16))  # [X^T | 0 | B | 0], G_j Y
    T[:, :ROBOT] = Pref
    T[:, ROBOT] = 0.0
    _mul(M, T, MP)  # M P_ref, and a 16th column of 0
    X[:, :] = MP
    F[:, :] = P
    if not _lu(F, piv):
        G[:n] = np.nan
        W[:n] = np.nan
        return
    _lu_solve(F, piv, X)  # on 16 columns (vectorised), the 16th stays 0
    for a in range(ROBOT):
        for c in range(ROBOT):
            Y[a, c] = X[c, a]
            T[a, c] = MP[c, a]
    _mul(T, X, MP)  # (M P_ref)^T X
    for a in range(ROBOT):
        for c in range(a, ROBOT):
            e = Pref[a, c] - 0.5 * (MP[a, c] + MP[c, a])
            Y[a, W16 + c] = e
            Y[c, W16 + a] = e
    for j in range(n):
        Gj, Wj = G[j], W[j]
        _mul(Gj, Y, GY)
        # W_j += (G_j B) G_j^T, the upper triangle (six sums over k, in order)
        s00 = s01 = s02 = s11 = s12 = s22 = 0.0
        for k in range(ROBOT):
            g0, g1, g2 = Gj[0, k], Gj[1, k], Gj[2, k]
            h0, h1, h2 = GY[0, W16 + k], GY[1, W16 + k], GY[2, W16 + k]
            s00 += h0 * g0
            s01 += h0 * g1
            s02 += h0 * g2
            s11 += h1 * g1
            s12 += h1 * g2
            s22 += h2 * g2
        Wj[0, 0] = Wj[0, 0] + s00
        Wj[0, 1] = Wj[1, 0] = Wj[0, 1] + s01
        Wj[0, 2] = Wj[2, 0] = Wj[0, 2] + s02
        Wj[1, 1] = Wj[1, 1] + s11
        Wj[1, 2] = Wj[2, 1] = Wj[1, 2] + s12
        Wj[2, 2] = Wj[2, 2] + s22
        for a in range(3):
            for k in range(ROBOT):
                Gj[a, k] = GY[a, k]
    Pref[:, :] = P
    M[:, :] = 0.0
    for a in range(ROBOT):
        M[a, a] = 1.0


@jit
def _cholesky3_solve(S: Array, B: Array) -> bool:
    """``compiled._cholesky_solve`` for a 3x3 ``S`` (not overwritten): the same operations
    on every entry (the same bits), the factor in scalars and the columns of ``B`` in one
    vectorised loop. False when ``S`` is not positive definite."""
    d = S[0, 0]
    if not d > 0.0:
        return False
    l00 = np.sqrt(d)
    l10, l20 = S[1, 0] / l00, S[2, 0] / l00
    d = S[1, 1] - l10 * l10
    if not d > 0.0:
        return False
    l11 = np.sqrt(d)
    l21 = (S[2, 1] - l20 * l10) / l11
    d = S[2, 2] - l20 * l20 - l21 * l21
    if not d > 0.0:
        return False
    l22 = np.sqrt(d)
    i0, i1, i2 = 1.0 / l00, 1.0 / l11, 1.0 / l22
    for c in range(B.shape[1]):
        b0 = B[0, c] * i0
        b1 = (B[1, c] - l10 * b0) * i1
        b2 = (B[2, c] - l20 * b0 - l21 * b1) * i2
        b2 = b2 * i2
        b1 = (b1 - l21 * b2) * i1
        B[0, c] = (b0 - l10 * b1 - l20 * b2) * i0
        B[1, c], B[2, c] = b1, b2
    return True


@jit
def _update_one(
    R: Array, v: Array, x: Array, b: Array, p: Array, P: Array, G: Array, W: Array, n: int,
    i: int, y: Array, sigma2: float, bound: float, z: Array, Hp: Array, HP: Array, S: Array,
    X: Array, U: Array, V: Array, delta: Array, Q: Array, J: Array, Rn: Array, E: Array,
    F: Array,
) -> bool:  # fmt: skip
    """:meth:`.star._Work.update` in the tree's coordinates (``G``, ``W``), in place;
    ``z`` the innovation; False when not applied (gated, or ``S`` not positive definite).

    With ``e_i = G_i e_r + w_i`` the detection is ``z = H' e_r + w_i + n``,
    ``H' = H_r + G_i``: the robot's update is Kalman's with ``H'`` and noise
    ``R' = W_i + sigma^2 I`` (the joint's ``S`` and gains, Joseph's form expanded), and
    ``w_i`` given ``(e_r, z)`` has mean ``W_i R'^-1 (z - H' e_r)`` and covariance
    ``W_i - W_i R'^-1 W_i``: ``G_i <- G_i - W_i R'^-1 H'``, ``W_i <- W_i - W_i R'^-1 W_i``,
    ``delta_i = G_i delta_r + W_i R'^-1 (z - H' delta_r)``."""
    for a in range(3):
        z[a] = R[a, 0] * y[0] + R[a, 1] * y[1] + R[a, 2] * y[2] - (p[i, a] - x[a])
    # H' = [hat(p_i), 0, -I, 0, 0] + G_i;  HP = H' P;  S = HP H'^T + W_i + sigma^2 I
    for a in range(3):
        for k in range(ROBOT):
            Hp[a, k] = G[i, a, k]
        Hp[a, 6 + a] -= 1.0
    p0, p1, p2 = p[i, 0], p[i, 1], p[i, 2]
    Hp[0, 1] -= p2
    Hp[0, 2] += p1
    Hp[1, 0] += p2
    Hp[1, 2] -= p0
    Hp[2, 0] -= p1
    Hp[2, 1] += p0
    _mul(Hp, P, HP)  # P's 16th column is 0: so is HP's, then z's place in X
    s00, s01, s02 = W[i, 0, 0], W[i, 0, 1], W[i, 0, 2]
    s10, s11, s12 = W[i, 1, 0], W[i, 1, 1], W[i, 1, 2]
    s20, s21, s22 = W[i, 2, 0], W[i, 2, 1], W[i, 2, 2]
    for k in range(ROBOT):  # nine sums over k, each in order
        h0, h1, h2 = HP[0, k], HP[1, k], HP[2, k]
        g0, g1, g2 = Hp[0, k], Hp[1, k], Hp[2, k]
        s00 += h0 * g0
        s01 += h0 * g1
        s02 += h0 * g2
        s10 += h1 * g0
        s11 += h1 * g1
        s12 += h1 * g2
        s20 += h2 * g0
        s21 += h2 * g1
        s22 += h2 * g2
    S[0, 0], S[0, 1], S[0, 2] = s00 + sigma2, s01, s02
    S[1, 0], S[1, 1], S[1, 2] = s10, s11 + sigma2, s12
    S[2, 0], S[2, 1], S[2, 2] = s20, s21, s22 + sigma2
    for a in range(3):  # X = S^-1 [HP | z]
        for c in range(ROBOT):
            X[a, c] = HP[a, c]
        X[a, ROBOT] = z[a]
    if not _cholesky3_solve(S, X):
        return False
    if not (z[0] * X[0, ROBOT] + z[1] * X[1, ROBOT] + z[2] * X[2, ROBOT]) <= bound:
        return False
    for k in range(ROBOT):  # delta_r = K z, K = X[:, :15]^T
        delta[k] = X[0, k] * z[0] + X[1, k] * z[1] + X[2, k] * z[2]
    # V = R'^-1 [z - H' delta_r | H' | W_i]
    for a in range(3):
        s = z[a]
        for k in range(ROBOT):
            s -= Hp[a, k] * delta[k]
        V[a, 0] = s
        for k in range(ROBOT):
            V[a, 1 + k] = Hp[a, k]
        for c in range(3):
            V[a, 1 + ROBOT + c] = W[i, a, c]
            F[a, c] = W[i, a, c]
        F[a, a] += sigma2
    if not _cholesky3_solve(F, V):
        return False
    # P <- P - K HP - HP^T K^T + K S K^T: every row in full (the loops over columns
    # vectorised over P's 16), then the lower triangle overwritten by the upper one's
    # mirror and the 16th column set to 0 again: the upper triangle's bits, symmetric
    cols = P.shape[1]
    for a in range(3):
        t0, t1, t2 = S[a, 0], S[a, 1], S[a, 2]
        for c in range(cols):
            U[a, c] = t0 * X[0, c] + t1 * X[1, c] + t2 * X[2, c] - HP[a, c]
    for r in range(ROBOT):
        x0, x1, x2, h0, h1, h2 = X[0, r], X[1, r], X[2, r], HP[0, r], HP[1, r], HP[2, r]
        for c in range(cols):
            s = P[r, c]
            s += x0 * U[0, c] - h0 * X[0, c]
            s += x1 * U[1, c] - h1 * X[1, c]
            s += x2 * U[2, c] - h2 * X[2, c]
            P[r, c] = s
    for r in range(ROBOT):
        P[r, ROBOT] = 0.0
        for c in range(r + 1, ROBOT):
            P[c, r] = P[r, c]
    # landmark i: delta_i, then G_i, W_i (W_i R'^-1 = (R'^-1 W_i)^T: both symmetric)
    for a in range(3):
        s = 0.0
        for k in range(ROBOT):
            s += G[i, a, k] * delta[k]
        for c in range(3):
            s += W[i, a, c] * V[c, 0]
        delta[ROBOT + a] = s
    for a in range(3):
        for k in range(ROBOT):
            s = 0.0
            for c in range(3):
                s += W[i, a, c] * V[c, 1 + k]
            G[i, a, k] -= s
    for a in range(3):
        for c in range(3):
            s = 0.0
            for q in range(3):
                s += W[i, a, q] * V[q, 1 + ROBOT + c]
            F[a, c] = W[i, a, c] - s
    for a in range(3):
        for c in range(3):
            W[i, a, c] = 0.5 * (F[a, c] + F[c, a])
    rotation_step(delta[0], delta[1], delta[2], 1.0, R, Q, J, Rn)
    # every landmark: the mean (E_j = G_j delta_r for j != i; three independent sums per
    # landmark, all landmarks before any basis change), then the basis change
    # G_j += [hat(p^_j - p^_j+) | 0]
    for j in range(n):
        s0 = s1 = s2 = 0.0
        for k in range(ROBOT):
            f = delta[k]
            s0 += G[j, 0, k] * f
            s1 += G[j, 1, k] * f
            s2 += G[j, 2, k] * f
        E[j, 0], E[j, 1], E[j, 2] = s0, s1, s2
    for a in range(3):
        E[i, a] = delta[ROBOT + a]
    # landmark_step's arithmetic (the same operations in the same order) on scalars
    r0, r1, r2 = delta[0], delta[1], delta[2]
    q00, q01, q02, q10, q11, q12 = Q[0, 0], Q[0, 1], Q[0, 2], Q[1, 0], Q[1, 1], Q[1, 2]
    q20, q21, q22 = Q[2, 0], Q[2, 1], Q[2, 2]
    j00, j01, j02, j10, j11, j12 = J[0, 0], J[0, 1], J[0, 2], J[1, 0], J[1, 1], J[1, 2]
    j20, j21, j22 = J[2, 0], J[2, 1], J[2, 2]
    for j in range(n):
        p0, p1, p2 = p[j, 0], p[j, 1], p[j, 2]
        x0 = E[j, 0] + p1 * r2 - p2 * r1
        x1 = E[j, 1] + p2 * r0 - p0 * r2
        x2 = E[j, 2] + p0 * r1 - p1 * r0
        d0 = p0 - ((q00 * p0 + q01 * p1 + q02 * p2) + (j00 * x0 + j01 * x1 + j02 * x2))
        d1 = p1 - ((q10 * p0 + q11 * p1 + q12 * p2) + (j10 * x0 + j11 * x1 + j12 * x2))
        d2 = p2 - ((q20 * p0 + q21 * p1 + q22 * p2) + (j20 * x0 + j21 * x1 + j22 * x2))
        G[j, 0, 1] -= d2
        G[j, 0, 2] += d1
        G[j, 1, 0] += d2
        G[j, 1, 2] -= d0
        G[j, 2, 0] -= d1
        G[j, 2, 1] += d0
        p[j, 0], p[j, 1], p[j, 2] = p0 - d0, p1 - d1, p2 - d2
    retract_robot(delta, Q, J, Rn, R, v, x, b)
    return True


@jit
def correct_known(
    R: Array, v: Array, x: Array, b: Array, p: Array, P: Array, Pref: Array, M: Array,
    G: Array, W: Array, n: int, rows: Ints, y: Array, sigma2: float, bound: float, z: Array,
) -> None:  # fmt: skip
    """The known landmarks ``rows`` of a frame, one detection at a time (``y[k]`` of
    ``rows[k]``; ``z[k]`` its innovation before its update), after :func:`rebase`; then
    ``P_ref = P``. The small scratch (``H'``, ``H' P``, ``S``, the solves) is allocated
    once per frame."""
    rebase(P, Pref, M, G, W, n)
    if rows.shape[0] == 0:
        return
    Hp, HP, S = np.empty((3, ROBOT)), np.empty((3, ROBOT + 1)), np.empty((3, 3))
    X, U, V = np.empty((3, ROBOT + 1)), np.empty((3, ROBOT + 1)), np.empty((3, ROBOT + 4))
    delta, Q, J, Rn = np.empty(N), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    E, F = np.empty((n, 3)), np.empty((3, 3))
    Pp = np.empty((ROBOT, ROBOT + 1))  # P and a 16th column of 0 (:func:`_mul`)
    Pp[:, :ROBOT] = P
    Pp[:, ROBOT] = 0.0
    for k in range(rows.shape[0]):
        _update_one(R, v, x, b, p, Pp, G, W, n, rows[k], y[k], sigma2, bound, z[k], Hp, HP, S,
                    X, U, V, delta, Q, J, Rn, E, F)  # fmt: skip
    P[:, :] = Pp[:, :ROBOT]
    Pref[:, :] = P


_HERE = Path(__file__).resolve().parent
#: What the kernels are built from: their cache is flushed when any of them changes.
SOURCES = (
    _HERE / "starcompiled.py",
    _HERE / "compiled.py",
    _HERE / "filter.py",
    _HERE.parent / "observer" / "compiled" / "kit.py",
)

if HAVE_NUMBA:  # pragma: no cover - depends on the environment
    refresh((_lu, _lu_solve, _to_tree, to_blocks, from_blocks, _mul, rebase, _cholesky3_solve,
             _update_one,
             correct_known),
            SOURCES)  # fmt: skip
