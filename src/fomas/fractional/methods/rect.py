"""Product-integration explicit rectangle rule (fractional forward Euler), order 1.

``y_{n+1} = y_0 + h^q/Γ(q+1) Σ_{j<=n} b_{n-j} (F_j + σ ΔW_j / h)``: one rectangle sum of
the right-hand sides, with the Brownian increments beside them.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from fomas._jit import NJIT_ALLOC
from fomas.fractional._drivers import LOOP_JIT, finish
from fomas.fractional._kernels import SingleState, first_nonfinite, push_single, push_single_p
from fomas.fractional.methods.base import OneCallMethod
from fomas.fractional.methods.pece import _NO_NRT, _Entry
from fomas.fractional.start import CorrState, corr_add, corr_begin

__all__ = ["Rect"]


@nb.njit(**NJIT_ALLOC)
def node(f, g, has_noise, x):
    """The node value: ``x = f + g`` (with noise), ``x = f``."""
    for i in range(x.size):
        x[i] = f[i] + g[i] if has_noise else f[i]


@nb.njit(**NJIT_ALLOC)
def value(y0, S, y):
    """``y = y0 + S``."""
    for i in range(y.size):
        y[i] = y0[i] + S[i]


@nb.njit(**NJIT_ALLOC)
def rect_step(n, f, g, yn, H, order, use_order, W, has_noise, x, S, y0, y, check):
    """A step in one call from Python: ``f`` checked (with ``check``: the index of its
    first non-finite entry is returned, nothing done), the start correction's step
    begun (``W = (C, corr_on)``), the node ``f (+ g)`` pushed as node ``n`` (``order``:
    the history's column order), the correction added, ``y = y0 + S``; else -1. ``yn``
    is unread (the arguments are those of :class:`~fomas.fractional.methods.base.OneCallMethod`).
    """
    C, corr_on = W
    if check:
        bad = first_nonfinite(f)
        if bad >= 0:
            return bad
    if corr_on:
        corr_begin(n, f, C)
    node(f, g, has_noise, x)
    if use_order:
        push_single_p(order, x, n, H, S)
    else:
        push_single(x, n, H, S)
    if corr_on:
        corr_add(n, C.WR, C, f, S)
    value(y0, S, y)
    return -1


@nb.njit(**_NO_NRT)
def rect_entry(n, f, g, yn, H, order, use_order, W, has_noise, x, S, y0, y, check):
    """:func:`rect_step` called from Python without numba's runtime."""
    return rect_step(n, f, g, yn, H, order, use_order, W, has_noise, x, S, y0, y, check)


_STEP = _Entry(rect_entry, rect_step)


class RectWork(NamedTuple):
    H: SingleState
    C: CorrState
    corr_on: bool
    has_noise: bool
    x: np.ndarray
    S: np.ndarray


@nb.njit(**LOOP_JIT)
def run(f, jac, L, W, n0, n1, y, fn, g, k_out):
    H, C, on, noisy, x, S, y0 = W.H, W.C, W.corr_on, W.has_noise, W.x, W.S, L.y0
    WR, last = C.WR, g.shape[0] - 1
    for n in range(n0, n1):
        if on:
            corr_begin(n, fn, C)
        node(fn, g[min(n - n0, last)], noisy, x)
        push_single(x, n, H, S)
        if on:
            corr_add(n, WR, C, fn, S)
        value(y0, S, y)
        st, k_out = finish(f, L, n, y, fn, k_out)
        if st != 0:
            return st, n + 1, k_out
    return 0, n1, k_out


class Rect(OneCallMethod):
    """Product-integration explicit rectangle rule (fractional forward Euler), order 1.

    ``y_{n+1} = y_0 + h^q/Γ(q+1) Σ_{j<=n} b_{n-j} (F_j + σ ΔW_j / h)`` with
    ``b_k = (k+1)^q - k^q``: one rectangle sum of the right-hand sides, with the Brownian
    increments beside them; one right-hand side per step. At ``q = 1`` it is the forward
    Euler method. It takes the rectangle start correction (``start="lubich"``).

    See Also
    --------
    fomas.fractional.methods.pece.PECE : its corrector adds one order.
    fomas.fractional.weights.rect_weights

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.fractional import solve
    >>> sol = solve(lambda t, y: -y, np.ones(1), 1.0, 0.01, 1.0, method="rect")
    >>> round(float(sol.y[-1, 0]), 6), round(0.99**100, 6)  # q = 1: forward Euler
    (0.366032, 0.366032)
    >>> from fomas.fractional import mittag_leffler
    >>> sol = solve(lambda t, y: -y, np.ones(1), 1.0, 0.01, 0.5, method="rect")
    >>> err = abs(sol.y[-1, 0] - mittag_leffler(-1.0, 0.5))  # exact: E_1/2(-t^(1/2))
    >>> bool(err < 1e-3), sol.stats["start"]
    (True, 'none')
    """

    name = "rect"
    order = "1"
    rhs_per_step = 1
    start_kind = "rect"
    history = "rect"
    run = run
    entry = _STEP

    def step(self, st, rhs, f, n, jac):
        """``y_{n+1} = y_0 + R_n`` (``R_n`` the rectangle sum, with its start correction).

        The node pushed is ``F(t_n, y_n)``, plus the step's ``σ ΔW_n / h`` with noise.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, at step ``n`` (state ``y_n``).
        rhs : callable
            ``rhs(t, y)``, the step's right-hand side (``y`` of the state's shape).
            Not called: the step needs only ``f``.
        f : numpy.ndarray, shape (D,)
            ``rhs(t_n, y_n)``, flattened (``D`` the state's size).
        n : int
            Index of the step (from ``t_n`` to ``t_{n+1}``).
        jac : callable or numpy.ndarray or None
            Unused.

        Returns
        -------
        numpy.ndarray
            Shape ``(D,)``: ``y_{n+1}``, flattened (a new array).
        """
        x = np.empty_like(f)
        node(f, st._draw() if st.has_noise else f, st.has_noise, x)
        S = st.hist.push(x)
        if st.corr is not None:
            corr_add(n, st.corr.WR, st.corr.state, f, S)
        y = np.empty_like(S)
        value(st.y0, S, y)
        return y

    def entry_args(self, st) -> tuple:
        """The arguments of :attr:`entry` of this method: the start correction's state
        and whether it is on.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``.

        Returns
        -------
        tuple
            ``(st.corr_state, st.corr is not None)``.
        """
        return (st.corr_state, st.corr is not None)

    def work(self, st, jac):
        """The typed tuple ``W`` that the compiled loop ``run`` takes for stepper ``st``.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``.
        jac : callable or None
            Unused.

        Returns
        -------
        RectWork
            The history and start-correction states, whether the correction and
            noise are on, and two scratch arrays of shape ``(D,)``.
        """
        d = st.yflat.size
        corr = st.corr
        C = st.corr_state
        return RectWork(st.hist.state, C, corr is not None, st.has_noise, np.empty(d), np.empty(d))
