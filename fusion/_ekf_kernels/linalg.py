"""Small dense linear algebra of the EKF's kernels: SPD solves by Cholesky, no LAPACK calls on the usual path."""

from __future__ import annotations

import math

import numpy as np

from .jit import jit


@jit
def cholesky(A, n, L):
    """Lower Cholesky factor of the SPD top-left n x n of A into L. False if not positive definite."""
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
        for j in range(i + 1, n):
            L[i, j] = 0.0
    return True


@jit
def quad_inv(L, n, v, w):
    """v' A^-1 v with A = L L' (forward substitution; w scratch (n,))."""
    acc = 0.0
    for i in range(n):
        s = v[i]
        for k in range(i):
            s -= L[i, k] * w[k]
        w[i] = s / L[i, i]
        acc += w[i] * w[i]
    return acc


@jit
def nis_of(S, n, L, v, w):
    """v' S^-1 v of the top-left n x n of S (Cholesky into L, w scratch (n,)); a general solve when S is not
    positive definite."""
    if cholesky(S, n, L):
        return quad_inv(L, n, v, w)
    return np.dot(v[:n], np.linalg.solve(S[:n, :n].copy(), v[:n]))


@jit
def inverse_spd(A, n, L, Li, out):
    """out = A^-1 for SPD A (top-left n x n) via Cholesky (Li scratch); general LU when not positive definite."""
    if cholesky(A, n, L):
        # invert L (lower), then A^-1 = L^-T L^-1
        for i in range(n):
            for j in range(i + 1, n):
                Li[i, j] = 0.0
        for i in range(n):
            Li[i, i] = 1.0 / L[i, i]
            for j in range(i):
                s = 0.0
                for k in range(j, i):
                    s -= L[i, k] * Li[k, j]
                Li[i, j] = s / L[i, i]
        for i in range(n):
            for j in range(i + 1):
                s = 0.0
                for k in range(i, n):
                    s += Li[k, i] * Li[k, j]
                out[i, j] = s
                out[j, i] = s
        return True
    out[:n, :n] = np.linalg.inv(A[:n, :n].copy())
    return False
