"""Small compiled pieces the numba kernels share (``fastcore``, ``fastcorrect``,
``blockkernel``): the decorator, the Taylor-branched SO(3) coefficients and a 3x3 solve.

Every kernel that calls them lists this file among its sources for ``kernelcache``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = ["HAVE_NUMBA", "SMALL", "jit", "so3_coefficients", "solve3"]

F = TypeVar("F", bound=Callable[..., Any])
Array = NDArray[np.float64]

SMALL = 1e-4  # as so3._SMALL: below |phi| = SMALL the Taylor branches

try:  # pragma: no cover - depends on the environment
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False


def jit(f: F) -> F:
    """``numba.njit(cache=True)`` when numba imports; the plain function otherwise."""
    if not HAVE_NUMBA:  # pragma: no cover
        return f
    return numba.njit(cache=True)(f)  # type: ignore[return-value]


@jit
def so3_coefficients(theta2: float) -> tuple[float, float, float, float, float, float]:
    """``(a, b)`` of ``exp = I + a K + b K^2``, ``(b1, c1)`` of ``Gamma1 = I + b1 K + c1 K^2``
    and ``(c2, d2)`` of ``Gamma2 = I/2 + c2 K + d2 K^2`` for ``|phi|^2 = theta2``, with
    ``so3``'s branches."""
    if theta2 < SMALL * SMALL:
        return 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0, 0.5, 1.0 / 6.0, 1.0 / 6.0, 1.0 / 24.0
    th = np.sqrt(theta2)
    s, c = np.sin(th), np.cos(th)
    c2 = (th - s) / (theta2 * th)
    return (
        s / th,
        (1.0 - c) / theta2,
        (1.0 - c) / theta2,
        c2,
        c2,
        (0.5 * theta2 + c - 1.0) / (theta2 * theta2),
    )


@jit
def solve3(A: Array, b: Array, out: Array) -> None:
    """``out = A^-1 b`` by Gaussian elimination with partial pivoting; ``A`` and ``b``
    are overwritten."""
    for col in range(3):
        piv = col
        for r in range(col + 1, 3):
            if abs(A[r, col]) > abs(A[piv, col]):
                piv = r
        if piv != col:
            for k in range(3):
                A[col, k], A[piv, k] = A[piv, k], A[col, k]
            b[col], b[piv] = b[piv], b[col]
        for r in range(col + 1, 3):
            f = A[r, col] / A[col, col]
            for k in range(col, 3):
                A[r, k] -= f * A[col, k]
            b[r] -= f * b[col]
    for r in range(2, -1, -1):
        acc = b[r]
        for k in range(r + 1, 3):
            acc -= A[r, k] * out[k]
        out[r] = acc / A[r, r]
