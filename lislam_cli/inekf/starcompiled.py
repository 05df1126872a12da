"""The star-covariance filter of :mod:`.star`, compiled (numba): the same equations on
flat arrays updated in place, equal to the reference to rounding (tests: 1e-7 over 30
frames of 5 detections).

State arrays: ``R`` (3, 3), ``v``, ``x`` (3), ``b`` (6), ``p`` (cap, 3), ``P`` (15, 15),
``C`` (cap, 15, 3), ``D`` (cap, 3, 3), ``M`` (15, 15); the first ``n`` landmark rows are
used. Propagation is :func:`.compiled.propagate_step` (robot block, ``M <- Phi M``); a
frame first applies ``M`` to the stored cross blocks (:func:`flush_cross`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.jit import HAVE_NUMBA, jit, refresh
from lislam_cli.inekf.compiled import _cholesky_solve, landmark_step, propagate_step, retract_robot
from lislam_cli.inekf.filter import ROBOT
from lislam_cli.observer.compiled.kit import rotation_step

__all__ = ["HAVE_NUMBA", "SOURCES", "correct_known", "flush_cross", "propagate_step"]

Array = NDArray[np.float64]
Ints = NDArray[np.int64]


@jit
def flush_cross(C: Array, M: Array, n: int) -> None:
    """``C_j <- M C_j`` for the first ``n`` landmarks, ``M <- I``."""
    T = np.empty((ROBOT, 3))
    for j in range(n):
        for a in range(ROBOT):
            for c in range(3):
                s = 0.0
                for k in range(ROBOT):
                    s += M[a, k] * C[j, k, c]
                T[a, c] = s
        C[j] = T
    M[:, :] = 0.0
    for a in range(ROBOT):
        M[a, a] = 1.0


@jit
def _mm(A: Array, B: Array) -> Array:
    """``A @ B`` (numba's matmul needs scipy's BLAS; lislam's kernels loop)."""
    r, k, c = A.shape[0], A.shape[1], B.shape[1]
    out = np.zeros((r, c))
    for i in range(r):
        for q in range(k):
            f = A[i, q]
            if f != 0.0:
                for j in range(c):
                    out[i, j] += f * B[q, j]
    return out


@jit
def _mv(A: Array, w: Array) -> Array:
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        for q in range(A.shape[1]):
            out[i] += A[i, q] * w[q]
    return out


@jit
def _hat(w: Array, out: Array) -> None:
    out[0, 0], out[0, 1], out[0, 2] = 0.0, -w[2], w[1]
    out[1, 0], out[1, 1], out[1, 2] = w[2], 0.0, -w[0]
    out[2, 0], out[2, 1], out[2, 2] = -w[1], w[0], 0.0


@jit
def _update_one(
    R: Array, v: Array, x: Array, b: Array, p: Array, P: Array, C: Array, D: Array, n: int,
    i: int, y: Array, sigma2: float, bound: float, z: Array,
) -> bool:  # fmt: skip
    """:meth:`.star._Work.update` in place (``M`` already flushed); ``z`` the innovation."""
    d = np.empty(3)
    for a in range(3):
        z[a] = R[a, 0] * y[0] + R[a, 1] * y[1] + R[a, 2] * y[2] - (p[i, a] - x[a])
    N = ROBOT + 3
    Sj = np.zeros((N, N))
    Sj[:ROBOT, :ROBOT] = P
    Sj[:ROBOT, ROBOT:] = C[i]
    Sj[ROBOT:, :ROBOT] = C[i].T
    Sj[ROBOT:, ROBOT:] = D[i]
    H = np.zeros((3, N))
    hp = np.empty((3, 3))
    _hat(p[i], hp)
    H[:, 0:3] = hp
    for a in range(3):
        H[a, 6 + a] = -1.0
        H[a, ROBOT + a] = 1.0
    HS = _mm(H, Sj)  # (3, N)
    S = _mm(HS, H.T.copy())
    for a in range(3):
        S[a, a] += sigma2
    Sinv = np.zeros((3, N + 1))  # S^-1 [H Sj | z]
    Sinv[:, :N] = HS
    Sinv[:, N] = z
    if not _cholesky_solve(S.copy(), Sinv):
        return False
    if not (z[0] * Sinv[0, N] + z[1] * Sinv[1, N] + z[2] * Sinv[2, N]) <= bound:
        return False
    K = Sinv[:, :N].T.copy()  # (N, 3)
    A = np.eye(N) - _mm(K, H)
    Sig = _mm(_mm(A, Sj), A.T.copy()) + sigma2 * _mm(K, K.T.copy())
    delta = _mv(K, z)
    Pn = 0.5 * (Sig[:ROBOT, :ROBOT] + Sig[:ROBOT, :ROBOT].T)
    # the other landmarks through the tree: G_j = C_j^T P^-1
    Cf = np.empty((ROBOT, 3 * n))
    for j in range(n):
        Cf[:, 3 * j : 3 * j + 3] = C[j]
    X = Cf  # P^-1 C, (15, 3n)
    _cholesky_solve(P.copy(), X)
    Q, J, Rn = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    rotation_step(delta[0], delta[1], delta[2], 1.0, R, Q, J, Rn)
    dr = delta[:ROBOT].copy()
    de, dxi, L = np.empty(3), np.empty(3), np.empty((3, 3))
    for j in range(n):
        if j == i:
            Cn = Sig[:ROBOT, ROBOT:].copy()
            Dn = Sig[ROBOT:, ROBOT:].copy()
            for a in range(3):
                de[a] = delta[ROBOT + a]
        else:
            G = X[:, 3 * j : 3 * j + 3].T.copy()  # (3, 15)
            Cn = _mm(Pn, G.T.copy())
            Dn = D[j] - _mm(G, C[j].copy()) + _mm(G, Cn)
            de[:] = _mv(G, dr)
        landmark_step(p[j], de, delta, Q, J, dxi, d)
        _hat(d, L)  # hat(p^ - p^+)
        CR = Cn[0:3, :].copy()
        LT = L.T.copy()
        Dn = Dn + _mm(L, CR) + _mm(CR.T.copy(), LT) + _mm(_mm(L, Pn[0:3, 0:3].copy()), LT)
        Cn = Cn + _mm(Pn[:, 0:3].copy(), LT)
        C[j] = Cn
        D[j] = 0.5 * (Dn + Dn.T)
        for a in range(3):
            p[j, a] -= d[a]
    retract_robot(delta, Q, J, Rn, R, v, x, b)
    P[:, :] = Pn
    return True


@jit
def correct_known(
    R: Array, v: Array, x: Array, b: Array, p: Array, P: Array, C: Array, D: Array,
    M: Array, n: int, rows: Ints, y: Array, sigma2: float, bound: float, z: Array,
) -> None:  # fmt: skip
    """The known landmarks ``rows`` of a frame, one detection at a time (``y[k]`` of
    ``rows[k]``; ``z[k]`` its innovation before its update)."""
    flush_cross(C, M, n)
    for k in range(rows.shape[0]):
        _update_one(R, v, x, b, p, P, C, D, n, rows[k], y[k], sigma2, bound, z[k])


_HERE = Path(__file__).resolve().parent
#: What the kernels are built from: their cache is flushed when any of them changes.
SOURCES = (
    _HERE / "starcompiled.py",
    _HERE / "compiled.py",
    _HERE / "filter.py",
    _HERE.parent / "observer" / "compiled" / "kit.py",
)

if HAVE_NUMBA:  # pragma: no cover - depends on the environment
    refresh((flush_cross, _mm, _mv, _hat, _update_one, correct_known), SOURCES)
