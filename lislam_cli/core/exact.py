"""Products whose rounding does not depend on the CPU: sequential fused multiply-adds.

numpy hands ``@`` and ``np.linalg.norm`` to BLAS, whose kernels are chosen per CPU at run
time: the same 3x3 product rounds differently on two x86-64 machines (with and without
FMA kernels, AVX-512 or not). Here every sum of products is
``fma(a[n-1], b[n-1], ... fma(a[1], b[1], a[0] * b[0]))``: each step one correctly
rounded fused multiply-add, always in index order, so the result is the same bits on every
IEEE-754 machine. It is also what the FMA BLAS kernels compute for these small sizes, so
values written before stay the same.

The fused multiply-add is LLVM's ``llvm.fma.f64`` in a numba kernel (an FMA instruction,
or the C library's correctly rounded ``fma`` on a CPU without one); without numba, exact
rational arithmetic (slow, the same bits).
"""

from __future__ import annotations

from fractions import Fraction
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lislam_cli.core.jit import HAVE_NUMBA, compile_lock, jit
from lislam_cli.errors import LislamError

__all__ = ["dot", "fma", "matmul", "norm", "rowdot", "warm"]

Array = NDArray[np.float64]


def _fma_exact(a: float, b: float, c: float) -> float:
    """``a * b + c`` with one rounding (exact rationals; ``float()`` rounds correctly)."""
    return float(Fraction(a) * Fraction(b) + Fraction(c))


if HAVE_NUMBA:  # pragma: no branch - numba is a dependency
    from numba import types
    from numba.extending import intrinsic

    def _fma_typing(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
        """``llvm.fma.f64``: a fused multiply-add, rounded once."""
        del typingctx
        if not all(isinstance(x, types.Float) and x.bitwidth == 64 for x in (a, b, c)):
            return None
        sig = types.float64(types.float64, types.float64, types.float64)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            del context, signature
            return builder.fma(*args)

        return sig, codegen

    _llvm_fma: Any = intrinsic(_fma_typing)

    @jit
    def fma(a: float, b: float, c: float) -> float:
        """``a * b + c``, rounded once (IEEE-754 ``fusedMultiplyAdd``)."""
        out: float = _llvm_fma(a, b, c)
        return out

else:  # pragma: no cover
    fma = _fma_exact


@jit
def _matmul(a: Array, b: Array) -> Array:
    n, k = a.shape
    m = b.shape[1]
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            acc = a[i, 0] * b[0, j]
            for p in range(1, k):
                acc = fma(a[i, p], b[p, j], acc)
            out[i, j] = acc
    return out


@jit
def _rowdot(a: Array, b: Array) -> Array:
    n, k = a.shape
    out = np.empty(n)
    for i in range(n):
        acc = a[i, 0] * b[i, 0]
        for p in range(1, k):
            acc = fma(a[i, p], b[i, p], acc)
        out[i] = acc
    return out


def _as2d(x: ArrayLike, name: str) -> Array:
    arr = np.ascontiguousarray(x, dtype=np.float64)
    if arr.ndim not in (1, 2) or arr.shape[-1] == 0:
        raise LislamError(f"exact.{name}: expected a vector or matrix of rows, got {arr.shape}")
    return arr


def matmul(a: ArrayLike, b: ArrayLike) -> Array:
    """``a @ b`` (matrices or vectors, as numpy's ``@``), each entry a sequential FMA sum."""
    x, y = _as2d(a, "matmul"), _as2d(b, "matmul")
    x2 = x.reshape(1, -1) if x.ndim == 1 else x
    y2 = y.reshape(-1, 1) if y.ndim == 1 else y
    if x2.shape[1] != y2.shape[0] or y2.shape[1] == 0:
        raise LislamError(f"exact.matmul: shapes {x.shape} and {y.shape} do not match")
    out: Array = _matmul(x2, y2)
    if x.ndim == 1 and y.ndim == 1:
        return out.reshape(())
    if x.ndim == 1:
        return out.reshape(-1)
    return out.reshape(-1) if y.ndim == 1 else out


def dot(a: ArrayLike, b: ArrayLike) -> float:
    """``a . b`` of two vectors: ``fma(a[n-1], b[n-1], ... a[0] * b[0])``."""
    return float(matmul(np.ravel(a), np.ravel(b)))


def rowdot(a: ArrayLike, b: ArrayLike) -> Array:
    """``a[k] . b[k]`` for every row ``k`` of two ``(n, m)`` arrays (each as :func:`dot`)."""
    x, y = _as2d(a, "rowdot"), _as2d(b, "rowdot")
    if x.ndim != 2 or x.shape != y.shape:
        raise LislamError(f"exact.rowdot: expected two (n, m) arrays, got {x.shape}, {y.shape}")
    out: Array = _rowdot(x, y)
    return out


def norm(a: ArrayLike) -> float:
    """The Euclidean norm of a vector: ``sqrt(dot(a, a))`` (``sqrt`` rounds correctly)."""
    return float(np.sqrt(dot(a, a)))


def warm() -> None:
    """Compile (or load from numba's cache) the kernels now, not in the middle of a run."""
    x = np.eye(3)
    with compile_lock("exact"):
        matmul(x, x)
        rowdot(x, x)
