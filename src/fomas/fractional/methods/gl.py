"""Explicit Grünwald–Letnikov scheme for ``D^q (y - y_0) = F(t, y)``, order 1.

``y_{n+1} = y_0 + h^q F(t_n, y_n) - Σ_{j=1}^{n+1} w_j (y_{n+1-j} - y_0)``, with
``w_j = (-1)^j binom(q, j)``; the history holds the nodes ``y_j - y_0``.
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

__all__ = ["GL"]


@nb.njit(**NJIT_ALLOC)
def node(y, y0, x):
    """The node value ``x = y - y0``."""
    for i in range(x.size):
        x[i] = y[i] - y0[i]


@nb.njit(**NJIT_ALLOC)
def value(y0, hq, f, g, has_noise, S, y):
    """``y = y0 + h^q (f + g) - S`` (``g``: the noise term, read only ``has_noise``)."""
    for i in range(y.size):
        drive = f[i] + g[i] if has_noise else f[i]
        y[i] = y0[i] + hq[i] * drive - S[i]


@nb.njit(**NJIT_ALLOC)
def gl_step(n, f, g, yn, H, order, use_order, W, has_noise, x, S, y0, y, check):
    """A step in one call from Python: ``f`` checked (with ``check``: the index of its
    first non-finite entry is returned, nothing done), the node ``y_n - y0`` pushed as
    node ``n`` (``order``: the history's column order), then :func:`value` with
    ``W = (hq,)``; else -1."""
    hq = W[0]
    if check:
        bad = first_nonfinite(f)
        if bad >= 0:
            return bad
    node(yn, y0, x)
    if use_order:
        push_single_p(order, x, n, H, S)
    else:
        push_single(x, n, H, S)
    value(y0, hq, f, g, has_noise, S, y)
    return -1


@nb.njit(**_NO_NRT)
def gl_entry(n, f, g, yn, H, order, use_order, W, has_noise, x, S, y0, y, check):
    """:func:`gl_step` called from Python without numba's runtime."""
    return gl_step(n, f, g, yn, H, order, use_order, W, has_noise, x, S, y0, y, check)


_STEP = _Entry(gl_entry, gl_step)


class GLWork(NamedTuple):
    H: SingleState
    hq: np.ndarray
    has_noise: bool
    x: np.ndarray
    S: np.ndarray


@nb.njit(**LOOP_JIT)
def run(f, jac, L, W, n0, n1, y, fn, g, k_out):
    H, hq, noisy, x, S, y0, last = W.H, W.hq, W.has_noise, W.x, W.S, L.y0, g.shape[0] - 1
    for n in range(n0, n1):
        node(y, y0, x)
        push_single(x, n, H, S)
        value(y0, hq, fn, g[min(n - n0, last)], noisy, S, y)
        st, k_out = finish(f, L, n, y, fn, k_out)
        if st != 0:
            return st, n + 1, k_out
    return 0, n1, k_out


class GL(OneCallMethod):
    """Explicit Grünwald–Letnikov scheme for ``D^q (y - y_0) = F(t, y)``, order 1.

    ``y_{n+1} = y_0 + h^q F(t_n, y_n) - Σ_{j=1}^{n+1} w_j (y_{n+1-j} - y_0)``, with
    ``w_j = (-1)^j binom(q, j)``. At ``q = 1`` it is the forward Euler method. Additive
    noise enters as ``σ ΔW_n / h`` beside ``F(t_n, y_n)`` (Euler–Maruyama at ``q = 1``).
    The history holds the nodes ``y_j - y_0``; one right-hand side per step.

    See Also
    --------
    fomas.fractional.methods.rect.Rect : the product-rectangle rule, also of order 1.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.fractional import solve
    >>> sol = solve(lambda t, y: -y, np.ones(1), 1.0, 0.01, 1.0, method="gl")
    >>> round(float(sol.y[-1, 0]), 6), round(0.99**100, 6)  # q = 1: forward Euler
    (0.366032, 0.366032)
    >>> from fomas.fractional import mittag_leffler
    >>> sol = solve(lambda t, y: -y, np.ones(1), 1.0, 0.01, 0.5, method="gl")
    >>> err = abs(sol.y[-1, 0] - mittag_leffler(-1.0, 0.5))  # exact: E_1/2(-t^(1/2))
    >>> bool(err < 1e-3), sol.stats["n_rhs"]
    (True, 100)
    """

    name = "gl"
    order = "1"
    rhs_per_step = 1
    history = "gl"
    run = run
    entry = _STEP

    def step(self, st, rhs, f, n, jac):
        """``y_{n+1} = y_0 + h^q F(t_n, y_n) - Σ_j w_j (y_{n+1-j} - y_0)``.

        With noise, the step's ``σ ΔW_n / h`` is added to ``F(t_n, y_n)``.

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
        node(st.yflat, st.y0, x)
        S = st.hist.push(x)
        y = np.empty_like(S)
        value(st.y0, st.hq, f, st._draw() if st.has_noise else f, st.has_noise, S, y)
        return y

    def entry_args(self, st) -> tuple:
        """The arguments of :attr:`entry` of this method: the weight ``h^q`` per state.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``.

        Returns
        -------
        tuple
            ``(st.hq,)``.
        """
        return (st.hq,)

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
        GLWork
            The history state, ``h^q`` per state, whether there is noise, and two
            scratch arrays of shape ``(D,)``.
        """
        d = st.yflat.size
        return GLWork(st.hist.state, st.hq, st.has_noise, np.empty(d), np.empty(d))
