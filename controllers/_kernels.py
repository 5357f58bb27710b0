"""Compiled per-sample kernels (numba) for the blocks whose numpy form is dominated by call overhead.

Each kernel does exactly the arithmetic of the numpy expression it replaces,
with no allocation; ``cache=True`` keeps the compiled code next to this file.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["fekf_block_update", "state_space_step"]


@nb.njit(cache=True, fastmath=False)
def fekf_block_update(P, W, phi, e, R, Q, forgetting, pphi, s):  # pragma: no cover - compiled
    """Block-diagonal filtered-error Kalman update (3.47)-(3.53), in place.

    P (m, p, p), W (m, p), phi (p,), e (m,), R (m,), Q (m, p, p) or empty (0, 0, 0);
    work arrays pphi (m, p), s (m,).  Returns max_i e_i^2 / s_i.
    """
    m, p = W.shape
    worst = 0.0
    for i in range(m):
        acc = 0.0
        for a in range(p):
            t = 0.0
            for b in range(p):
                t += P[i, a, b] * phi[b]
            pphi[i, a] = t
            acc += t * phi[a]
        s[i] = acc + R[i]
        inv = 1.0 / s[i]
        for a in range(p):
            W[i, a] += pphi[i, a] * inv * e[i]
        for a in range(p):
            ka = pphi[i, a] * inv
            for b in range(p):
                P[i, a, b] -= ka * pphi[i, b]
        if forgetting != 1.0:
            for a in range(p):
                for b in range(p):
                    P[i, a, b] /= forgetting
        if Q.shape[0] > 0:
            for a in range(p):
                for b in range(p):
                    P[i, a, b] += Q[i, a, b]
        r = e[i] * e[i] * inv
        if r > worst:
            worst = r
    return worst


@nb.njit(cache=True, fastmath=False)
def state_space_step(A, B, C, D, x, u, y, ax):  # pragma: no cover - compiled
    """One sample of a SISO/SIMO state space on many channels, in place.

    A (n, n), B (n,), C (q, n), D (q,), x (n, c), u (c,), y (q, c), ax (n, c) work.
    """
    n, c = x.shape
    q = C.shape[0]
    for j in range(c):
        for r in range(q):
            t = D[r] * u[j]
            for k in range(n):
                t += C[r, k] * x[k, j]
            y[r, j] = t
        for r in range(n):
            t = B[r] * u[j]
            for k in range(n):
                t += A[r, k] * x[k, j]
            ax[r, j] = t
    for r in range(n):
        for j in range(c):
            x[r, j] = ax[r, j]
