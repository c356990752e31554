"""Compiled (numba) kernels of the history convolutions.

One history convolution keeps the last ``K + 1`` node values of every state in a ring
(written twice, at ``slot`` and ``slot + R``, when the run is longer than the ring, so
that the last ``K + 1`` values are always contiguous) and, for the part of the
history older than the window, ``P`` exponential modes per state. A *push* appends
node ``n`` and returns the sum of the history terms that the next value ``y_{n+1}``
needs; with ``K >= N`` there are no modes and the push is the exact direct sum.

Layout: ``ring[slot, i]`` and ``modes[m, i]``, the state index ``i`` fastest.
Every state's sum is accumulated in a fixed sequential order (window nodes oldest
first, then the modes in order, into the same accumulator), so the inner loops over
states vectorize without any reassociation and the result has the same bits on every
CPU, whatever its vector width. Tables are per *group* of states sharing an order
``q``: ``group[i]`` is the row; with a single group the weights are hoisted out of
the state loop.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_SMALL = 8  # up to this many states, the mode loop runs innermost
_JIT = {"cache": True, "nogil": True, "error_model": "numpy", "boundscheck": False}


@nb.njit(**_JIT)
def _write(x, ring, slot, R, wrap):
    d = x.size
    for i in range(d):
        ring[slot, i] = x[i]
    if wrap:
        for i in range(d):
            ring[slot + R, i] = x[i]
        return slot + R
    return slot


@nb.njit(**_JIT)
def _runs(group):
    """Maximal runs of equal group ids: ``(start, end, group)`` arrays (states in order)."""
    d = group.size
    nr = 1
    for i in range(1, d):
        if group[i] != group[i - 1]:
            nr += 1
    st = np.empty(nr, dtype=np.int64)
    en = np.empty(nr, dtype=np.int64)
    gr = np.empty(nr, dtype=np.int64)
    r = 0
    st[0] = 0
    gr[0] = group[0] if d else 0
    for i in range(1, d):
        if group[i] != group[i - 1]:
            en[r] = i
            r += 1
            st[r] = i
            gr[r] = group[i]
    en[r] = d
    return st, en, gr


@nb.njit(**_JIT)
def _window(ring, base, k, off, L, group, single, out):
    """out[i] = Σ_{j<k} L[g_i, off + j] * ring[base + j, i] (sequential in j).

    States of one order come in runs; within a run the weight is hoisted and the state
    loop runs over contiguous views, so it vectorizes (the per-state arithmetic is the
    same either way).
    """
    st, en, gr = _runs(group)
    for r in range(st.size):
        s, e = st[r], en[r]
        g = 0 if single else gr[r]
        o = out[s:e]
        n = e - s
        for i in range(n):
            o[i] = 0.0
        for j in range(k):
            w = L[g, off + j]
            row = ring[base + j, s:e]
            for i in range(n):
                o[i] += w * row[i]


@nb.njit(**_JIT)
def push_single(x, count, ring, R, wrap, K, Lr, group, modes, dec, c0, om, nmodes, out):
    """Push node ``count``: ``out = Σ_m L[m] x_{n-m} (window) + Σ_l om_l M_l (older)``.

    ``Lr`` holds the window weights reversed: ``Lr[g, K-1-m]`` multiplies ``x_{n-m}``.
    Modes advance by ``M <- dec M + c0 x_{n-K}`` once node ``n - K`` leaves the window.
    """
    n = count
    e = _write(x, ring, n % R, R, wrap)
    k = min(n + 1, K)
    single = Lr.shape[0] == 1
    _window(ring, e - k + 1, k, K - k, Lr, group, single, out)
    if n >= K:
        d = x.size
        xo = e - K
        if single and d <= _SMALL:
            # few states: loop over modes innermost (same per-state arithmetic order)
            nm = nmodes[0]
            for i in range(d):
                acc = out[i]
                xi = ring[xo, i]
                for m in range(nm):
                    v = dec[0, m] * modes[m, i] + c0[0, m] * xi
                    modes[m, i] = v
                    acc += om[0, m] * v
                out[i] = acc
            return
        # per run of equal order, the modes in order into each state's accumulator
        st, en, gr = _runs(group)
        for r in range(st.size):
            s, e2 = st[r], en[r]
            g = 0 if single else gr[r]
            ln = e2 - s
            o = out[s:e2]
            xr = ring[xo, s:e2]
            for m in range(nmodes[g]):
                a, b, w = dec[g, m], c0[g, m], om[g, m]
                mm = modes[m, s:e2]
                for i in range(ln):
                    v = a * mm[i] + b * xr[i]
                    mm[i] = v
                    o[i] += w * v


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
    One pass over the window rows feeds both sums; each state's sums keep their order.
    """
    n = count
    d = x.size
    e = _write(x, ring, n % R, R, wrap)
    k = min(n + 1, K)
    off = K - k
    base = e - k + 1
    single = Lr.shape[0] == 1
    st, en, gr = _runs(group)
    for r in range(st.size):
        s, e2 = st[r], en[r]
        g = 0 if single else gr[r]
        ln = e2 - s
        o_r = out_r[s:e2]
        o_t = out_t[s:e2]
        # rectangle: Σ_j Lr[off + j] x_{base + j}; trapezoid: A0(k-1) first, then c_{k-1}..c_1
        w0 = Lr[g, off]
        w1 = A0[g, k - 1]
        row = ring[base, s:e2]
        for i in range(ln):
            xi = row[i]
            o_r[i] = 0.0 + w0 * xi
            o_t[i] = w1 * xi
        for j in range(1, k):
            wr = Lr[g, off + j]
            wt = Cr[g, off + j]
            row = ring[base + j, s:e2]
            for i in range(ln):
                xi = row[i]
                o_r[i] += wr * xi
                o_t[i] += wt * xi
    if n >= K:
        xa = e - K
        xb = e - K + 1
        if single and d <= _SMALL:
            nm = nmodes[0]
            for i in range(d):
                acc_r = out_r[i]
                acc_t = out_t[i]
                fa = ring[xa, i]
                fb = ring[xb, i]
                for m in range(nm):
                    a = dec[0, m]
                    vr = a * modes_r[m, i] + rc0[0, m] * fa
                    vt = a * modes_t[m, i] + tc0[0, m] * fa + tc1[0, m] * fb
                    modes_r[m, i] = vr
                    modes_t[m, i] = vt
                    acc_r += rom[0, m] * vr
                    acc_t += tom[0, m] * vt
                out_r[i] = acc_r
                out_t[i] = acc_t
            return
        for r in range(st.size):
            s, e2 = st[r], en[r]
            g = 0 if single else gr[r]
            ln = e2 - s
            o_r = out_r[s:e2]
            o_t = out_t[s:e2]
            fa_ = ring[xa, s:e2]
            fb_ = ring[xb, s:e2]
            for m in range(nmodes[g]):
                a, b0, t0, t1 = dec[g, m], rc0[g, m], tc0[g, m], tc1[g, m]
                wr, wt = rom[g, m], tom[g, m]
                mr = modes_r[m, s:e2]
                mt = modes_t[m, s:e2]
                for i in range(ln):
                    fa = fa_[i]
                    vr = a * mr[i] + b0 * fa
                    vt = a * mt[i] + t0 * fa + t1 * fb_[i]
                    mr[i] = vr
                    mt[i] = vt
                    o_r[i] += wr * vr
                    o_t[i] += wt * vt


_CHUNK = 512  # states per chunk of a block push (their ring columns and modes stay in cache)


@nb.njit(**_JIT)
def push_single_block(
    X, count, ring, R, wrap, K, Lr, group, modes, dec, c0, om, nmodes, OUT, order, use_order
):
    """``OUT[b] = push_single(X[b])`` for nodes ``count .. count + B - 1``, in one call.

    For inputs known ahead (noise increments), chunk by chunk of states: each chunk's ring
    columns and modes stay in cache over the block's steps. Every state sees exactly the
    per-step arithmetic of :func:`push_single`, so the sums have the same bits.
    ``use_order``: internal column ``j`` holds state ``order[j]`` (see ``push_single_p``).
    """
    B = X.shape[0]
    d = X.shape[1]
    single = Lr.shape[0] == 1
    small = single and d <= _SMALL
    st, en, gr = _runs(group)
    for r in range(st.size):
        g = 0 if single else gr[r]
        nm = nmodes[g]
        for c_s in range(st[r], en[r], _CHUNK):
            c_e = min(c_s + _CHUNK, en[r])
            ln = c_e - c_s
            acc = np.empty(ln)
            for b in range(B):
                n = count + b
                slot = n % R
                xrow = X[b]
                for i in range(ln):
                    col = c_s + i
                    v = xrow[order[col]] if use_order else xrow[col]
                    ring[slot, col] = v
                    if wrap:
                        ring[slot + R, col] = v
                e = slot + R if wrap else slot
                k = min(n + 1, K)
                off = K - k
                base = e - k + 1
                for i in range(ln):
                    acc[i] = 0.0
                for j in range(k):
                    w = Lr[g, off + j]
                    row = ring[base + j, c_s:c_e]
                    for i in range(ln):
                        acc[i] += w * row[i]
                if n >= K:
                    xr = ring[e - K, c_s:c_e]
                    if small:
                        for i in range(ln):
                            a_i = acc[i]
                            xi = xr[i]
                            for m in range(nm):
                                v = dec[0, m] * modes[m, c_s + i] + c0[0, m] * xi
                                modes[m, c_s + i] = v
                                a_i += om[0, m] * v
                            acc[i] = a_i
                    else:
                        for m in range(nm):
                            a, bb, w = dec[g, m], c0[g, m], om[g, m]
                            mm = modes[m, c_s:c_e]
                            for i in range(ln):
                                v = a * mm[i] + bb * xr[i]
                                mm[i] = v
                                acc[i] += w * v
                orow = OUT[b]
                for i in range(ln):
                    col = c_s + i
                    if use_order:
                        orow[order[col]] = acc[i]
                    else:
                        orow[col] = acc[i]


@nb.njit(**_JIT)
def push_single_p(order, x, count, ring, R, wrap, K, Lr, group, modes, dec, c0, om, nmodes, out):
    """:func:`push_single` on a history that keeps state ``order[j]`` in column ``j``."""
    d = x.size
    xb = np.empty(d)
    ob = np.empty(d)
    for j in range(d):
        xb[j] = x[order[j]]
    push_single(xb, count, ring, R, wrap, K, Lr, group, modes, dec, c0, om, nmodes, ob)
    for j in range(d):
        out[order[j]] = ob[j]


@nb.njit(**_JIT)
def push_pece_p(
    order,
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
    """:func:`push_pece` on a history that keeps state ``order[j]`` in column ``j``."""
    d = x.size
    xb = np.empty(d)
    rb = np.empty(d)
    tb = np.empty(d)
    for j in range(d):
        xb[j] = x[order[j]]
    push_pece(
        xb,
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
        rb,
        tb,
    )
    for j in range(d):
        out_r[order[j]] = rb[j]
        out_t[order[j]] = tb[j]


@nb.njit(**_JIT)
def pece_predict(y0, R, Nz, has_noise, out):
    """``out = y0 + R (+ Nz)``: the PECE predictor, in numpy's order."""
    for i in range(out.size):
        v = y0[i] + R[i]
        if has_noise:
            v += Nz[i]
        out[i] = v


@nb.njit(**_JIT)
def pece_correct(y0, T, newest, fp, Nz, has_noise, out):
    """``out = y0 + T + newest * fp (+ Nz)``: the PECE corrector, in numpy's order."""
    for i in range(out.size):
        v = y0[i] + T[i] + newest[i] * fp[i]
        if has_noise:
            v += Nz[i]
        out[i] = v


@nb.njit(**_JIT)
def first_nonfinite(a):
    """Index of the first non-finite entry of a 1-d array, or -1."""
    for i in range(a.size):
        if not np.isfinite(a[i]):
            return i
    return -1
