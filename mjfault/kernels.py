"""Compiled row kernels shared by a single run and the batched engine.

A batch of N runs keeps each run's numbers in row i of (N, ...) arrays; a single run
is the batch with N = 1 (views of its own arrays). Both call the same compiled code,
elementwise over rows with a fixed order of operations inside a row, so run i of a
batch computes bit for bit what the single run computes.

Why not numpy for the linear algebra: ``np.dot`` hands a matrix-vector product to
OpenBLAS, whose kernel is chosen per CPU at run time (this build: DYNAMIC_ARCH) and
uses fused multiply-adds where the CPU has them. Its result then depends on the
machine, and a batched ``matmul`` takes another path than the single run's ``dot``
(measured: 1000 of 1000 random 2x2..8x8 cases differ in the last bits). A loop
compiled without fast-math and without contraction rounds every product and sum,
in the written order, on every machine.
"""

from __future__ import annotations

import math

import numba

__all__ = ["compiled", "dot", "mv", "matvec", "norms", "solve", "gather", "scatter"]


def compiled(fn):
    """Compile a row kernel: cached on disk (compiled once per machine), numpy's error
    model (a division by zero gives inf/nan for the divergence checks, not an exception
    from inside a batch), no fast-math, so IEEE arithmetic is kept exactly."""
    return numba.njit(cache=True, error_model="numpy", nogil=True)(fn)


@compiled
def gather(src, index, out):
    """``out[j] = src[index[j]]`` (``ndarray.take(out=)`` spends more on its argument checks than on a few entries)."""
    for j in range(index.shape[0]):
        out[j] = src[index[j]]


@compiled
def scatter(src, index, out):
    """``out[index[j]] = src[j]`` for j < len(index)."""
    for j in range(index.shape[0]):
        out[index[j]] = src[j]


@compiled
def dot(a, b):
    """a[0] b[0] + a[1] b[1] + ... summed in order from the first product (len(a) >= 1)."""
    s = a[0] * b[0]
    for j in range(1, a.shape[0]):
        s += a[j] * b[j]
    return s


@compiled
def mv(A, x, out):
    """``out = A @ x`` for one row: A (m, n), x (n,), each entry a :func:`dot`."""
    for i in range(A.shape[0]):
        out[i] = dot(A[i], x)


@compiled
def matvec(A, x, out):
    """``out[r] = A[r] @ x[r]`` for every row r: A (N, m, n), x (N, n), out (N, m), n >= 1
    (unchecked: the callers' shapes are fixed at construction)."""
    for r in range(A.shape[0]):
        mv(A[r], x[r], out[r])


@compiled
def norms(x, out):
    """``out[r] = ||x[r]||`` (Euclidean) for every row r of x (N, m), m >= 1, squares summed in order."""
    for r in range(x.shape[0]):
        out[r] = math.sqrt(dot(x[r], x[r]))


@compiled
def solve(M, b, out, work):
    """``out[r] = M[r]^-1 b[r]`` for every row r: M (N, n, n), b and out (N, n), ``work`` (n, n + 1)
    scratch. n = 2 by Cramer's rule; larger n by Gaussian elimination with partial pivoting
    (the first largest pivot), both in a fixed order."""
    n = M.shape[1]
    for r in range(M.shape[0]):
        if n == 2:
            a, c, d, e = M[r, 0, 0], M[r, 0, 1], M[r, 1, 0], M[r, 1, 1]
            det = a * e - c * d
            b0, b1 = b[r, 0], b[r, 1]
            out[r, 0] = (e * b0 - c * b1) / det
            out[r, 1] = (a * b1 - d * b0) / det
            continue
        for i in range(n):
            for j in range(n):
                work[i, j] = M[r, i, j]
            work[i, n] = b[r, i]
        for col in range(n):
            piv, best = col, abs(work[col, col])
            for i in range(col + 1, n):
                if abs(work[i, col]) > best:
                    piv, best = i, abs(work[i, col])
            if piv != col:
                for j in range(n + 1):
                    work[col, j], work[piv, j] = work[piv, j], work[col, j]
            for i in range(col + 1, n):
                f = work[i, col] / work[col, col]
                for j in range(col, n + 1):
                    work[i, j] -= f * work[col, j]
        for i in range(n - 1, -1, -1):
            s = work[i, n]
            for j in range(i + 1, n):
                s -= work[i, j] * out[r, j]
            out[r, i] = s / work[i, i]
