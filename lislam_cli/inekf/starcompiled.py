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
(its mean shift ``G_j delta_r``). No array is allocated per landmark or per detection.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.jit import HAVE_NUMBA, jit, refresh
from lislam_cli.inekf.compiled import _cholesky_solve, landmark_step, propagate_step, retract_robot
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
    MP, X, T = np.empty((ROBOT, W16)), np.empty((ROBOT, ROBOT)), np.empty((ROBOT, W16))
    F, piv = np.empty((ROBOT, ROBOT)), np.empty(ROBOT, dtype=np.int64)
    Y, GY = np.zeros((ROBOT, 2 * W16)), np.empty((3, 2 * W16))  # [X^T | 0 | B | 0], G_j Y
    T[:, :ROBOT] = Pref
    T[:, ROBOT] = 0.0
    _mul(M, T, MP)  # M P_ref
    X[:, :] = MP[:, :ROBOT]
    F[:, :] = P
    if not _lu(F, piv):
        G[:n] = np.nan
        W[:n] = np.nan
        return
    _lu_solve(F, piv, X)
    for a in range(ROBOT):
        for c in range(ROBOT):
            Y[a, c] = X[c, a]
            F[a, c] = MP[c, a]
            T[a, c] = X[a, c]
    _mul(F, T, MP)  # (M P_ref)^T X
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
def _update_one(
    R: Array, v: Array, x: Array, b: Array, p: Array, P: Array, G: Array, W: Array, n: int,
    i: int, y: Array, sigma2: float, bound: float, z: Array, Hp: Array, HP: Array, S: Array,
    X: Array, U: Array, V: Array, delta: Array, Q: Array, J: Array, Rn: Array, de: Array,
    dxi: Array, d: Array, F: Array,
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
    for a in range(3):
        for c in range(ROBOT):
            HP[a, c] = 0.0
        for k in range(ROBOT):
            f = Hp[a, k]
            for c in range(ROBOT):
                HP[a, c] += f * P[k, c]
    for a in range(3):
        for c in range(3):
            s = W[i, a, c]
            for k in range(ROBOT):
                s += HP[a, k] * Hp[c, k]
            S[a, c] = s
        S[a, a] += sigma2
    for a in range(3):  # X = S^-1 [HP | z]
        for c in range(ROBOT):
            X[a, c] = HP[a, c]
        X[a, ROBOT] = z[a]
    for a in range(3):
        for c in range(3):
            F[a, c] = S[a, c]  # Cholesky overwrites its matrix: S is kept for K S K^T
    if not _cholesky_solve(F, X):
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
    if not _cholesky_solve(F, V):
        return False
    # P <- P - K HP - HP^T K^T + K S K^T
    for a in range(3):
        for c in range(ROBOT):
            U[a, c] = S[a, 0] * X[0, c] + S[a, 1] * X[1, c] + S[a, 2] * X[2, c] - HP[a, c]
    for r in range(ROBOT):
        for c in range(r, ROBOT):
            s = P[r, c]
            for a in range(3):
                s += X[a, r] * U[a, c] - HP[a, r] * X[a, c]
            P[r, c] = s
            P[c, r] = s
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
    # every landmark: the mean (G_j delta_r for j != i), then the basis change
    # G_j += [hat(p^_j - p^_j+) | 0]
    for j in range(n):
        if j == i:
            for a in range(3):
                de[a] = delta[ROBOT + a]
        else:
            for a in range(3):
                s = 0.0
                for k in range(ROBOT):
                    s += G[j, a, k] * delta[k]
                de[a] = s
        landmark_step(p[j], de, delta, Q, J, dxi, d)
        G[j, 0, 1] -= d[2]
        G[j, 0, 2] += d[1]
        G[j, 1, 0] += d[2]
        G[j, 1, 2] -= d[0]
        G[j, 2, 0] -= d[1]
        G[j, 2, 1] += d[0]
        for a in range(3):
            p[j, a] -= d[a]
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
    Hp, HP, S = np.empty((3, ROBOT)), np.empty((3, ROBOT)), np.empty((3, 3))
    X, U, V = np.empty((3, ROBOT + 1)), np.empty((3, ROBOT)), np.empty((3, ROBOT + 4))
    delta, Q, J, Rn = np.empty(N), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    de, dxi, d, F = np.empty(3), np.empty(3), np.empty(3), np.empty((3, 3))
    for k in range(rows.shape[0]):
        _update_one(R, v, x, b, p, P, G, W, n, rows[k], y[k], sigma2, bound, z[k], Hp, HP, S,
                    X, U, V, delta, Q, J, Rn, de, dxi, d, F)  # fmt: skip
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
    refresh((_lu, _lu_solve, _to_tree, to_blocks, from_blocks, _mul, rebase, _update_one,
             correct_known),
            SOURCES)  # fmt: skip
