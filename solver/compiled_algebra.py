"""Compiled twins of :mod:`solver.algebra`'s product matrices, and the small dense algebra
every chain's kernels share, written as scalar loops for numba (:mod:`solver.jit`).

``G+(g)`` and ``H-(h)`` of the 4-component algebras and of dual quaternions, the axis
rotation ``R(lam, beta)`` of the spherical and spatial frames, ``D = M d'`` with its residual,
and a damped Newton step by Cholesky.  Nothing here knows a chain.
"""

from __future__ import annotations

import numpy as np

from solver.jit import jit
from solver.shared import Array

GPLUS_INDEX = np.array([[3, 2, 1, 0], [2, 3, 0, 1], [1, 0, 3, 2], [0, 1, 2, 3]])

GPLUS_SIGN = np.array([[1, -1, 1, 1], [1, 1, -1, 1], [-1, 1, 1, 1], [-1, -1, -1, 1]], dtype=np.float64)

HMINUS_SIGN = np.array([[1, 1, -1, 1], [-1, 1, 1, 1], [1, -1, 1, 1], [-1, -1, -1, 1]], dtype=np.float64)

DQ_CONJ = np.array([-1.0, -1.0, -1.0, 1.0, -1.0, -1.0, -1.0, 1.0])

@jit
def product_matrix(g: Array, signs: Array, planar: bool) -> Array:
    """``G+(g)`` (``signs = GPLUS_SIGN``) or ``H-(g)`` (``HMINUS_SIGN``) of :mod:`solver.algebra`;
    the planar algebra's has its lower-left block zeroed."""
    out = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            out[i, j] = 0.0 if (planar and i >= 2 and j < 2) else signs[i, j] * g[GPLUS_INDEX[i, j]]
    return out

@jit
def matmul4(a: Array, b: Array) -> Array:
    out = np.zeros((4, 4))
    for i in range(4):
        for k in range(4):
            for j in range(4):
                out[i, j] += a[i, k] * b[k, j]
    return out

@jit
def dq_matrix(g: Array, signs: Array) -> Array:
    """``G+(g)`` or ``H-(g)`` (8, 8) of a dual quaternion: ``[[P(g_r), 0], [P(g_d), P(g_r)]]``."""
    out = np.zeros((8, 8))
    r = product_matrix(g[:4], signs, False)
    d = product_matrix(g[4:], signs, False)
    for i in range(4):
        for j in range(4):
            out[i, j] = out[4 + i, 4 + j] = r[i, j]
            out[4 + i, j] = d[i, j]
    return out

@jit
def matmul(a: Array, b: Array) -> Array:
    n = a.shape[0]
    out = np.zeros((n, n))
    for i in range(n):
        for k in range(n):
            if a[i, k] != 0.0:
                for j in range(n):
                    out[i, j] += a[i, k] * b[k, j]
    return out

@jit
def congruence(A: Array, B: Array) -> Array:
    """``A^T B A`` of square matrices (n, n)."""
    n = A.shape[0]
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for a in range(n):
                for b in range(n):
                    acc += A[a, i] * B[a, b] * A[b, j]
            out[i, j] = acc
    return out

@jit
def zy_rotation_kernel(lam: float, beta: float) -> tuple[Array, Array]:
    """:func:`solver.chains.spherical.family.zy_rotation`."""
    cl, sl = np.cos(lam / 2), np.sin(lam / 2)
    cb, sb = np.cos(beta / 2), np.sin(beta / 2)
    q = np.array([-sl * sb, cl * sb, sl * cb, cl * cb])
    dq = np.empty((2, 4))
    dq[0, 0], dq[0, 1], dq[0, 2], dq[0, 3] = -cl * sb / 2, -sl * sb / 2, cl * cb / 2, -sl * cb / 2
    dq[1, 0], dq[1, 1], dq[1, 2], dq[1, 3] = -sl * cb / 2, cl * cb / 2, -sl * sb / 2, -cl * sb / 2
    return q, dq

@jit
def image_residual(M: Array, d: Array, target: Array, D: Array, r: Array) -> float:
    """``D = M d`` and ``r = D - target`` in place; returns ``|r|^2``."""
    f = 0.0
    for i in range(M.shape[0]):
        acc = 0.0
        for j in range(M.shape[1]):
            acc += M[i, j] * d[j]
        D[i] = acc
        r[i] = acc - target[i]
        f += r[i] * r[i]
    return f

@jit
def cholesky_solve(H: Array, g: Array, shift: float) -> Array | None:
    """``(H - shift I)^-1 g`` by Cholesky, or None where ``H - shift I`` is not positive
    definite (a pivot is not positive)."""
    n = H.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        acc = H[j, j] - shift
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        if not acc > 0.0:
            return None
        L[j, j] = np.sqrt(acc)
        for i in range(j + 1, n):
            acc = H[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    y = np.empty(n)
    for i in range(n):
        acc = g[i]
        for k in range(i):
            acc -= L[i, k] * y[k]
        y[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * y[k]
        y[i] = acc / L[i, i]
    return y

@jit
def newton_step(H: Array, g: Array) -> Array:
    """``-(H + mu I)^-1 g`` with :func:`solver.nearest.refine`'s ``mu``: 0 where the smallest
    eigenvalue of ``H`` is at least ``t = 1e-10 max|H|``, else ``1e-8 max|H| - lambda_min``.
    ``H - t I`` has a Cholesky factor exactly when ``lambda_min > t``, so the eigenvalues are
    computed only where it has none."""
    scale = np.abs(H).max() + 1e-300
    if cholesky_solve(H, g, 1e-10 * scale) is not None:
        x = cholesky_solve(H, g, 0.0)  # H's pivots are above those of H - t I
        if x is not None:
            return -x
    lo = np.linalg.eigvalsh(H)[0]
    Hm = H.copy()
    if lo < 1e-10 * scale:
        for k in range(H.shape[0]):
            Hm[k, k] += 1e-8 * scale - lo
    return -np.linalg.solve(Hm, g)
