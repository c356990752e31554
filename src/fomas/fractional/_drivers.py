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
