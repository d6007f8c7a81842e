"""Exact non-negative least squares for up to three unknowns: every active set is tried.

The one NNLS of the package: the scene fits (phongval.fitting.optimum, per channel at each (n, sigma_model)) and the
intrinsic BSDF-space fits (phongval.bsdf.intrinsic) both solve their linear K >= 0 with `nnls3`."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _solve_sub(G, h, mask, th):
    """Solve G_FF theta_F = h_F for the set F = bits of mask (<= 3 unknowns), Gaussian elimination. False if
    singular (a pivot below 1e-14 of the largest diagonal entry, or not positive)."""
    idx = np.empty(3, np.int64)
    m = 0
    scale = 0.0
    for i in range(3):
        if mask & (1 << i):
            idx[m] = i
            m += 1
            scale = max(scale, abs(G[i, i]))
    a = np.empty((3, 4))
    for r in range(m):
        for c in range(m):
            a[r, c] = G[idx[r], idx[c]]
        a[r, m] = h[idx[r]]
    for col in range(m):
        piv = col
        for r in range(col + 1, m):
            if abs(a[r, col]) > abs(a[piv, col]):
                piv = r
        if abs(a[piv, col]) <= max(1e-300, 1e-14 * scale):
            return False
        if piv != col:
            for c in range(m + 1):
                a[col, c], a[piv, c] = a[piv, c], a[col, c]
        for r in range(col + 1, m):
            f = a[r, col] / a[col, col]
            for c in range(col, m + 1):
                a[r, c] -= f * a[col, c]
    for i in range(3):
        th[i] = 0.0
    for r in range(m - 1, -1, -1):
        v = a[r, m]
        for c in range(r + 1, m):
            v -= a[r, c] * th[idx[c]]
        th[idx[r]] = v / a[r, r]
    return True


@nb.njit(cache=True)
def centred_value(G, g, th0, th):
    """chi^2 - sum w r^2 at theta: d^T G d - 2 d^T g with d = theta - theta0 (small numbers, no cancellation)."""
    val = 0.0
    for i in range(3):
        di = th[i] - th0[i]
        for j in range(3):
            val += di * G[i, j] * (th[j] - th0[j])
        val -= 2.0 * di * g[i]
    return val


@nb.njit(cache=True)
def nnls3(G, g, th0, free_mask, best):
    """Exact non-negative least squares over the terms in free_mask: every active set is tried (<= 7) and theta = 0.
    g is centred (sum w b r); returns chi^2 - sum w r^2 at the best theta (written to best)."""
    th = np.empty(3)
    h = np.empty(3)
    for i in range(3):
        h[i] = g[i]
        for j in range(3):
            h[i] += G[i, j] * th0[j]
        best[i] = 0.0
    best_val = centred_value(G, g, th0, best)
    for mask in range(1, 8):
        if mask & ~free_mask:
            continue
        if not _solve_sub(G, h, mask, th):
            continue
        ok = True
        for i in range(3):
            if th[i] < 0.0:
                ok = False
        if not ok:
            continue
        val = centred_value(G, g, th0, th)
        if val < best_val:
            best_val = val
            for i in range(3):
                best[i] = th[i]
    return best_val
