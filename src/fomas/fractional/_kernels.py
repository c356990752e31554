"""Compiled (numba) kernels of the history convolutions.

One history convolution keeps the last ``K + 1`` node values of every state in a ring
(written twice, at ``slot`` and ``slot + R``, when the run is longer than the ring, so
that the last ``K + 1`` values are always contiguous) and, for the part of the
history older than the window, ``P`` exponential modes per state. A *push* appends
node ``n`` and returns the sum of the history terms that the next value ``y_{n+1}``
needs; with ``K >= N`` there are no modes and the push is the exact direct sum.

Layout: ``ring[i, :]`` and ``modes[i, :]`` hold state ``i`` contiguously. The tables
are per *group* of states that share an order ``q``: ``group[i]`` is the row.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@nb.njit(**_JIT)
def push_single(x, count, ring, R, wrap, K, Lr, group, modes, dec, c0, om, nmodes, out):
    """Push node ``count``: ``out = Σ_m L[m] x_{n-m} (window) + Σ_l om_l M_l (older)``.

    ``Lr`` holds the window weights reversed: ``Lr[g, K-1-m]`` multiplies ``x_{n-m}``.
    Modes advance by ``M <- dec M + c0 x_{n-K}`` once node ``n - K`` leaves the window.
    """
    n = count
    slot = n % R
    k = min(n + 1, K)
    off = K - k
    for i in range(x.size):
        xi = x[i]
        ring[i, slot] = xi
        e = slot
        if wrap:
            ring[i, slot + R] = xi
            e = slot + R
        g = group[i]
        acc = 0.0
        base = e - k + 1
        for j in range(k):
            acc += Lr[g, off + j] * ring[i, base + j]
        if n >= K:
            xo = ring[i, e - K]
            hist = 0.0
            for m in range(nmodes[g]):
                v = dec[g, m] * modes[i, m] + c0[g, m] * xo
                modes[i, m] = v
                hist += om[g, m] * v
            acc += hist
        out[i] = acc


@nb.njit(**_JIT)
def push_pece(
    x,
    count,
    ring,
    R,
    wrap,
    K,
    Lr,
    Cr,
    A0,
    group,
    modes_r,
    dec,
    rc0,
    rom,
    modes_t,
    tc0,
    tc1,
    tom,
    nmodes,
    out_r,
    out_t,
):
    """Push node ``count`` into a shared ring for the rectangle and trapezoid sums.

    ``out_r`` is the rectangle (predictor) sum for ``y_{n+1}``; ``out_t`` the trapezoid
    (corrector) sum without the newest node, whose weight the caller adds.
    ``Cr[g, K-m]`` is ``c_m`` (interior weight ``m`` nodes behind ``n+1``),
    ``A0[g, k-1]`` the first-node weight of a window of ``k`` intervals.
    """
    n = count
    slot = n % R
    k = min(n + 1, K)
    off = K - k
    for i in range(x.size):
        xi = x[i]
        ring[i, slot] = xi
        e = slot
        if wrap:
            ring[i, slot + R] = xi
            e = slot + R
        g = group[i]
        base = e - k + 1
        acc_r = 0.0
        for j in range(k):
            acc_r += Lr[g, off + j] * ring[i, base + j]
        acc_t = A0[g, k - 1] * ring[i, base]
        for j in range(1, k):
            acc_t += Cr[g, off + j] * ring[i, base + j]
        if n >= K:
            xa = ring[i, e - K]
            xb = ring[i, e - K + 1]
            hr = 0.0
            ht = 0.0
            for m in range(nmodes[g]):
                d = dec[g, m]
                vr = d * modes_r[i, m] + rc0[g, m] * xa
                vt = d * modes_t[i, m] + tc0[g, m] * xa + tc1[g, m] * xb
                modes_r[i, m] = vr
                modes_t[i, m] = vt
                hr += rom[g, m] * vr
                ht += tom[g, m] * vt
            acc_r += hr
            acc_t += ht
        out_r[i] = acc_r
        out_t[i] = acc_t


@nb.njit(**_JIT)
def first_nonfinite(a):
    """Index of the first non-finite entry of a 1-d array, or -1."""
    for i in range(a.size):
        if not np.isfinite(a[i]):
            return i
    return -1
