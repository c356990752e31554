"""Whole-run compiled loops, used by :func:`fomas.fractional.solve` when ``f`` is a numba
function: the right-hand side is then called from compiled code and a step costs
about a microsecond. They perform exactly the same arithmetic, in the same order, as
the per-step path of :class:`fomas.fractional.Stepper`.

Status codes returned: 0 ok; 1 non-finite right-hand side (the step index is
returned too).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from fomas.fractional._kernels import first_nonfinite, push_pece, push_single
from fomas.fractional.start import corr_add, corr_weights, probe_nodes

_JIT = {"nogil": True, "error_model": "numpy"}


@nb.njit(**_JIT)
def _eval(f, t, y, shape, out):
    r = np.ascontiguousarray(f(t, y.reshape(shape))).reshape(out.size)
    out[:] = r
    return first_nonfinite(out)


@nb.njit(**_JIT)
def drive_pece(
    f,
    shape,
    t0,
    h,
    n0,
    n1,
    y0,
    y,
    fn,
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
    newest,
    has_noise,
    g,
    z_ring,
    z_R,
    z_wrap,
    z_K,
    z_Lr,
    z_group,
    z_modes,
    z_dec,
    z_c0,
    z_om,
    z_nmodes,
    save_every,
    n_final,
    out,
    k_out,
):
    d = y.size
    Rs = np.empty(d)
    Ts = np.empty(d)
    Nz = np.zeros(d)
    yp = np.empty(d)
    fp = np.empty(d)
    for n in range(n0, n1):
        t0 + n * h
        push_pece(
            fn,
            n,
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
            Rs,
            Ts,
        )
        if has_noise:
            push_single(
                g[n - n0],
                n,
                z_ring,
                z_R,
                z_wrap,
                z_K,
                z_Lr,
                z_group,
                z_modes,
                z_dec,
                z_c0,
                z_om,
                z_nmodes,
                Nz,
            )
        for i in range(d):
            yp[i] = y0[i] + Rs[i] + Nz[i]
        t1 = t0 + (n + 1) * h
        if _eval(f, t1, yp, shape, fp) >= 0:
            return 1, n, k_out
        for i in range(d):
            y[i] = y0[i] + Ts[i] + newest[i] * fp[i] + Nz[i]
        if _eval(f, t1, y, shape, fn) >= 0:
            return 1, n + 1, k_out
        if (n + 1) % save_every == 0 or n + 1 == n_final:
            out[k_out, :] = y
            k_out += 1
    return 0, n1, k_out


@nb.njit(**_JIT)
def drive_single(
    f,
    shape,
    t0,
    h,
    n0,
    n1,
    y0,
    y,
    fn,
    is_gl,
    hq,
    ring,
    R,
    wrap,
    K,
    Lr,
    group,
    modes,
    dec,
    c0,
    om,
    nmodes,
    has_noise,
    g,
    save_every,
    n_final,
    out,
    k_out,
):
    d = y.size
    S = np.empty(d)
    x = np.empty(d)
    for n in range(n0, n1):
        if is_gl:
            for i in range(d):
                x[i] = y[i] - y0[i]
        else:
            for i in range(d):
                x[i] = fn[i] + (g[n - n0, i] if has_noise else 0.0)
        push_single(x, n, ring, R, wrap, K, Lr, group, modes, dec, c0, om, nmodes, S)
        if is_gl:
            for i in range(d):
                gi = g[n - n0, i] if has_noise else 0.0
                y[i] = y0[i] + hq[i] * (fn[i] + gi) - S[i]
        else:
            for i in range(d):
                y[i] = y0[i] + S[i]
        if _eval(f, t0 + (n + 1) * h, y, shape, fn) >= 0:
            return 1, n + 1, k_out
        if (n + 1) % save_every == 0 or n + 1 == n_final:
            out[k_out, :] = y
            k_out += 1
    return 0, n1, k_out


@nb.njit(**_JIT)
def newton_blocks(J, c, r, b, dy):
    """``dy = (I - diag(c) J)^{-1} r`` for ``J`` given as blocks of size ``b``, flattened.

    ``J[(k b + i) b + j]`` is ``∂F_{kb+i}/∂y_{kb+j}``; a dense Jacobian is one block
    (``b = r.size``). Gaussian elimination with partial pivoting; returns 1 when a
    block is singular, else 0.
    """
    d = r.size
    M = np.empty((b, b))
    v = np.empty(b)
    for k in range(d // b):
        o = k * b
        for i in range(b):
            ci = c[o + i]
            for j in range(b):
                M[i, j] = (1.0 if i == j else 0.0) - ci * J[(o + i) * b + j]
            v[i] = r[o + i]
        for p in range(b):
            piv = p
            big = abs(M[p, p])
            for i in range(p + 1, b):
                if abs(M[i, p]) > big:
                    big = abs(M[i, p])
                    piv = i
            if big == 0.0:
                return 1
            if piv != p:
                for j in range(b):
                    M[p, j], M[piv, j] = M[piv, j], M[p, j]
                v[p], v[piv] = v[piv], v[p]
            for i in range(p + 1, b):
                m = M[i, p] / M[p, p]
                if m != 0.0:
                    for j in range(p, b):
                        M[i, j] -= m * M[p, j]
                    v[i] -= m * v[p]
        for i in range(b - 1, -1, -1):
            acc = v[i]
            for j in range(i + 1, b):
                acc -= M[i, j] * v[j]
            v[i] = acc / M[i, i]
        for i in range(b):
            dy[o + i] = v[i]
    return 0


@nb.njit(**_JIT)
def _jac_flat(jac, t, y, shape):
    return np.ascontiguousarray(jac(t, y.reshape(shape))).reshape(-1)


@nb.njit(**_JIT)
def implicit_solve(f, jac, use_jac, shape, t1, y, base, c, tol, max_iter, F, r, dy):
    """Solve ``y = base + c F(t1, y)`` in place; status 0 ok, 1 non-finite, 2 no convergence,
    3 singular Newton matrix, 4 Jacobian of the wrong size."""
    d = y.size
    for _ in range(max_iter):
        if _eval(f, t1, y, shape, F) >= 0:
            return 1
        for i in range(d):
            r[i] = y[i] - base[i] - c[i] * F[i]
        if use_jac:
            J = _jac_flat(jac, t1, y, shape)
            if J.size == d * d:
                b = d
            elif J.size == d * shape[-1]:
                b = shape[-1]
            elif J.size == d:
                b = 1
            else:
                return 4
            if newton_blocks(J, c, r, b, dy) != 0:
                return 3
        else:
            for i in range(d):
                dy[i] = r[i]
        big_dy = 0.0
        big_y = 0.0
        for i in range(d):
            y[i] -= dy[i]
            if not abs(dy[i]) <= big_dy:  # also catches NaN
                big_dy = abs(dy[i]) if np.isfinite(dy[i]) else np.inf
            big_y = max(big_y, abs(y[i]))
        if big_dy <= tol * (1.0 + big_y):
            return 0
    return 2


@nb.njit(**_JIT)
def drive_trap(
    f,
    jac,
    use_jac,
    shape,
    t0,
    h,
    n0,
    n1,
    y0,
    y,
    fn,
    hargs,
    newest,
    has_noise,
    g,
    zargs,
    corr_on,
    pargs,
    cargs,
    fstore,
    tol,
    max_iter,
    save_every,
    n_final,
    out,
    k_out,
):
    """Whole-run loop of the implicit trapezoid, with the optional start correction.

    ``pargs``: the probes' history arguments; ``cargs``: ``(s, probe, gamma, expo, cI,
    probe_newest, Minv, pR, pT, WR, WT, x, group)`` of the start correction.
    """
    d = y.size
    Rs = np.empty(d)
    Ts = np.empty(d)
    Nz = np.zeros(d)
    base = np.empty(d)
    c = np.empty(d)
    F = np.empty(d)
    r = np.empty(d)
    dy = np.empty(d)
    zero = np.zeros(d)
    s, probe, pgam, pexp, cI, pnew, Minv, pR, pT, WR, WT, x, group = cargs
    S = fstore.shape[0]
    for n in range(n0, n1):
        if corr_on:
            if n < S:
                fstore[n, :] = fn
            probe_nodes(n, h, pgam, x)
            push_pece(x, n, *pargs, pR, pT)
            corr_weights(n, h, s, probe, pgam, pexp, cI, pnew, Minv, pR, pT, WR, WT)
        push_pece(fn, n, *hargs, Rs, Ts)
        for i in range(d):
            c[i] = newest[i]
            base[i] = y0[i] + Ts[i]
        if corr_on:
            corr_add(n, WR, s, group, fstore, fn, Rs)
            corr_add(n, WT, s, group, fstore, zero, base)
            if n + 1 < S:
                for i in range(d):
                    gi = group[i]
                    if n + 1 < s[gi]:
                        c[i] += WT[gi, n + 1]
        if has_noise:
            push_single(g[n - n0], n, *zargs, Nz)
        for i in range(d):
            base[i] += Nz[i]
            y[i] = y0[i] + Rs[i] + Nz[i]
        t1 = t0 + (n + 1) * h
        st = implicit_solve(f, jac, use_jac, shape, t1, y, base, c, tol, max_iter, F, r, dy)
        if st != 0:
            return st, n + 1, k_out
        if _eval(f, t1, y, shape, fn) >= 0:
            return 1, n + 1, k_out
        if (n + 1) % save_every == 0 or n + 1 == n_final:
            out[k_out, :] = y
            k_out += 1
    return 0, n1, k_out
