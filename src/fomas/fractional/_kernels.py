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

from typing import NamedTuple

import numba as nb
import numpy as np

from fomas._jit import NJIT_ALLOC as _JIT
from fomas._jit import linker

_SMALL = 8  # up to this many states, the mode loop runs innermost


class SingleState(NamedTuple):
    """A one-weight history (rectangle or Grünwald–Letnikov), as the kernels take it.

    ``ring`` ``(R or 2R, d)`` node values; ``R`` ring rows (``K + 1``); ``wrap`` whether
    nodes are written twice; ``K`` window; ``Lr`` ``(G, K)`` window weights reversed;
    ``group`` ``(d,)`` group of each column; ``modes`` ``(P, d)``; ``dec``, ``c0``,
    ``om`` ``(G, P)`` mode decay, input and output weights; ``nmodes`` ``(G,)``.
    """

    ring: np.ndarray
    R: int
    wrap: bool
    K: int
    Lr: np.ndarray
    group: np.ndarray
    modes: np.ndarray
    dec: np.ndarray
    c0: np.ndarray
    om: np.ndarray
    nmodes: np.ndarray


class PeceState(NamedTuple):
    """The shared rectangle/trapezoid history, as the kernels take it.

    As :class:`SingleState`, plus ``Cr`` and ``A0`` ``(G, K)`` (trapezoid interior and
    first-node weights) and two mode sets: ``modes_r`` with ``rc0``/``rom`` (rectangle),
    ``modes_t`` with ``tc0``/``tc1``/``tom`` (trapezoid), sharing ``dec``.
    """

    ring: np.ndarray
    R: int
    wrap: bool
    K: int
    Lr: np.ndarray
    Cr: np.ndarray
    A0: np.ndarray
    group: np.ndarray
    modes_r: np.ndarray
    dec: np.ndarray
    rc0: np.ndarray
    rom: np.ndarray
    modes_t: np.ndarray
    tc0: np.ndarray
    tc1: np.ndarray
    tom: np.ndarray
    nmodes: np.ndarray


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
def _run_end(group, s, single):
    """The end of the run of equal group ids that starts at state ``s`` (all states when
    ``single``): the per-step kernels walk the runs without allocating them."""
    d = group.size
    if single:
        return d
    e = s + 1
    while e < d and group[e] == group[s]:
        e += 1
    return e


@nb.njit(**_JIT)
def _window_cols(ring, base, k, w, s, o):
    """``o[i] = Σ_{j<k} w[j] ring[base + j, s + i]``, sequential in ``j``, for ``i < o.size``."""
    n = o.size
    for i in range(n):
        o[i] = 0.0
    for j in range(k):
        wj = w[j]
        row = ring[base + j, s : s + n]
        for i in range(n):
            o[i] += wj * row[i]


@nb.njit(**_JIT)
def _modes_cols(modes, dec, c0, om, nm, g, xr, s, small, o):
    """Advance the modes of columns ``s ..`` by the node ``xr`` leaving the window and add
    their output: ``M <- dec M + c0 x``, ``o += Σ_m om_m M_m``, the modes in order.

    ``small``: the mode loop innermost (few states); the per-state arithmetic is the same.
    """
    ln = o.size
    if small:
        for i in range(ln):
            acc = o[i]
            xi = xr[i]
            for m in range(nm):
                v = dec[g, m] * modes[m, s + i] + c0[g, m] * xi
                modes[m, s + i] = v
                acc += om[g, m] * v
            o[i] = acc
        return
    for m in range(nm):
        a, b, w = dec[g, m], c0[g, m], om[g, m]
        mm = modes[m, s : s + ln]
        for i in range(ln):
            v = a * mm[i] + b * xr[i]
            mm[i] = v
            o[i] += w * v


@nb.njit(**_JIT)
def _window(ring, base, k, off, L, group, single, out):
    """out[i] = Σ_{j<k} L[g_i, off + j] * ring[base + j, i] (sequential in j).

    States of one order come in runs; within a run the weight is hoisted and the state
    loop runs over contiguous views, so it vectorizes (the per-state arithmetic is the
    same either way).
    """
    s, d = 0, group.size
    while s < d:
        e = _run_end(group, s, single)
        g = 0 if single else group[s]
        _window_cols(ring, base, k, L[g, off : off + k], s, out[s:e])
        s = e


@nb.njit(**_JIT)
def push_single(x, count, H, out):
    """Push node ``count``: ``out = Σ_m L[m] x_{n-m} (window) + Σ_l om_l M_l (older)``.

    ``H`` is a :class:`SingleState`. ``Lr`` holds the window weights reversed:
    ``Lr[g, K-1-m]`` multiplies ``x_{n-m}``. Modes advance by
    ``M <- dec M + c0 x_{n-K}`` once node ``n - K`` leaves the window.
    """
    ring, R, wrap, K, Lr, group, modes, dec, c0, om, nmodes = H
    n = count
    e = _write(x, ring, n % R, R, wrap)
    k = min(n + 1, K)
    single = Lr.shape[0] == 1
    _window(ring, e - k + 1, k, K - k, Lr, group, single, out)
    if n >= K:
        d = x.size
        xo = e - K
        if single and d <= _SMALL:  # few states: the mode loop innermost
            _modes_cols(modes, dec, c0, om, nmodes[0], 0, ring[xo], 0, True, out)
            return
        # per run of equal order, the modes in order into each state's accumulator
        s = 0
        while s < d:
            e2 = _run_end(group, s, single)
            g = 0 if single else group[s]
            _modes_cols(modes, dec, c0, om, nmodes[g], g, ring[xo, s:e2], s, False, out[s:e2])
            s = e2


@nb.njit(**_JIT)
def push_pece(x, count, H, out_r, out_t):
    """Push node ``count`` of a :class:`PeceState` ``H``: rectangle and trapezoid sums.

    ``out_r`` is the rectangle (predictor) sum for ``y_{n+1}``; ``out_t`` the trapezoid
    (corrector) sum without the newest node, whose weight the caller adds.
    ``Cr[g, K-m]`` is ``c_m`` (interior weight ``m`` nodes behind ``n+1``),
    ``A0[g, k-1]`` the first-node weight of a window of ``k`` intervals.
    One pass over the window rows feeds both sums; each state's sums keep their order.
    """
    ring, R, wrap, K, Lr, Cr, A0, group = H.ring, H.R, H.wrap, H.K, H.Lr, H.Cr, H.A0, H.group
    modes_r, dec, rc0, rom, modes_t = H.modes_r, H.dec, H.rc0, H.rom, H.modes_t
    tc0, tc1, tom, nmodes = H.tc0, H.tc1, H.tom, H.nmodes
    n = count
    d = x.size
    e = _write(x, ring, n % R, R, wrap)
    k = min(n + 1, K)
    off = K - k
    base = e - k + 1
    single = Lr.shape[0] == 1
    s = 0
    if single and d <= _SMALL:  # few states: two at a time, their four sums in registers
        w0, w1 = Lr[0, off], A0[0, k - 1]
        while s + 1 < d:
            x0, x1 = ring[base, s], ring[base, s + 1]
            ar0, at0, ar1, at1 = 0.0 + w0 * x0, w1 * x0, 0.0 + w0 * x1, w1 * x1
            for j in range(1, k):
                wr, wt = Lr[0, off + j], Cr[0, off + j]
                x0, x1 = ring[base + j, s], ring[base + j, s + 1]
                ar0 += wr * x0
                at0 += wt * x0
                ar1 += wr * x1
                at1 += wt * x1
            out_r[s], out_t[s], out_r[s + 1], out_t[s + 1] = ar0, at0, ar1, at1
            s += 2
    while s < d:
        e2 = _run_end(group, s, single)
        g = 0 if single else group[s]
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
        s = e2
    if n >= K:
        xa = e - K
        xb = e - K + 1
        if single and d <= _SMALL:
            nm = nmodes[0]
            i0 = 0
            while i0 + 1 < d:  # two states at once: four independent sums in flight
                i1 = i0 + 1
                ar0, at0, ar1, at1 = out_r[i0], out_t[i0], out_r[i1], out_t[i1]
                fa0, fb0, fa1, fb1 = ring[xa, i0], ring[xb, i0], ring[xa, i1], ring[xb, i1]
                for m in range(nm):
                    a, b0, c0_, c1_ = dec[0, m], rc0[0, m], tc0[0, m], tc1[0, m]
                    wr, wt = rom[0, m], tom[0, m]
                    vr0 = a * modes_r[m, i0] + b0 * fa0
                    vt0 = a * modes_t[m, i0] + c0_ * fa0 + c1_ * fb0
                    vr1 = a * modes_r[m, i1] + b0 * fa1
                    vt1 = a * modes_t[m, i1] + c0_ * fa1 + c1_ * fb1
                    modes_r[m, i0] = vr0
                    modes_t[m, i0] = vt0
                    modes_r[m, i1] = vr1
                    modes_t[m, i1] = vt1
                    ar0 += wr * vr0
                    at0 += wt * vt0
                    ar1 += wr * vr1
                    at1 += wt * vt1
                out_r[i0], out_t[i0], out_r[i1], out_t[i1] = ar0, at0, ar1, at1
                i0 += 2
            for i in range(i0, d):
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
        s = 0
        while s < d:
            e2 = _run_end(group, s, single)
            g = 0 if single else group[s]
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
            s = e2


_CHUNK = 512  # states per chunk of a block push (their ring columns and modes stay in cache)


@nb.njit(**_JIT)
def push_single_block(X, count, H, OUT, order, use_order):
    """``OUT[b] = push_single(X[b])`` for nodes ``count .. count + B - 1``, in one call.

    For inputs known ahead (noise increments), chunk by chunk of states: each chunk's ring
    columns and modes stay in cache over the block's steps. Every state sees exactly the
    per-step arithmetic of :func:`push_single`, so the sums have the same bits.
    ``use_order``: internal column ``j`` holds state ``order[j]`` (see ``push_single_p``).
    A silent group (no modes, zero weights: the noise-free states of a noise history,
    whose nodes are all zero) gets its sums, +0.0, without touching its ring columns.
    """
    ring, R, wrap, K, Lr, group, modes, dec, c0, om, nmodes = H
    B = X.shape[0]
    d = X.shape[1]
    single = Lr.shape[0] == 1
    small = single and d <= _SMALL
    st, en, gr = _runs(group)
    for r in range(st.size):
        g = 0 if single else gr[r]
        nm = nmodes[g]
        if nm == 0 and Lr[g, K - 1] == 0.0:
            # the newest node's weight is nonzero for every order: only a silent group
            # has a zero one. Its sums are 0.0 + 0.0 * (+-0.0) + ... = +0.0.
            for b in range(B):
                orow = OUT[b]
                for col in range(st[r], en[r]):
                    if use_order:
                        orow[order[col]] = 0.0
                    else:
                        orow[col] = 0.0
            continue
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
                _window_cols(ring, base, k, Lr[g, off : off + k], c_s, acc)
                if n >= K:
                    xr = ring[e - K, c_s:c_e]
                    _modes_cols(modes, dec, c0, om, nm, g, xr, c_s, small, acc)
                orow = OUT[b]
                for i in range(ln):
                    col = c_s + i
                    if use_order:
                        orow[order[col]] = acc[i]
                    else:
                        orow[col] = acc[i]


@linker
@nb.njit(**_JIT)
def push_single_p(order, x, count, H, out):
    """:func:`push_single` on a history that keeps state ``order[j]`` in column ``j``."""
    d = x.size
    xb = np.empty(d)
    ob = np.empty(d)
    for j in range(d):
        xb[j] = x[order[j]]
    push_single(xb, count, H, ob)
    for j in range(d):
        out[order[j]] = ob[j]


@linker
@nb.njit(**_JIT)
def push_pece_p(order, x, count, H, out_r, out_t):
    """:func:`push_pece` on a history that keeps state ``order[j]`` in column ``j``."""
    d = x.size
    xb = np.empty(d)
    rb = np.empty(d)
    tb = np.empty(d)
    for j in range(d):
        xb[j] = x[order[j]]
    push_pece(xb, count, H, rb, tb)
    for j in range(d):
        out_r[order[j]] = rb[j]
        out_t[order[j]] = tb[j]


@nb.njit(**_JIT)
def first_nonfinite(a):
    """Index of the first non-finite entry of a 1-d array, or -1."""
    for i in range(a.size):
        if not np.isfinite(a[i]):
            return i
    return -1
