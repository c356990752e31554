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
from fomas.fractional.history import SingleHistory, _contiguous
from fomas.fractional.methods.base import Method
from fomas.fractional.methods.pece import _NO_NRT, _NO_ORDER, _Entry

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
def gl_step(n, f, g, yn, H, order, use_order, hq, has_noise, x, S, y0, y, check):
    """A step in one call from Python: ``f`` checked (with ``check``: the index of its
    first non-finite entry is returned, nothing done), the node ``y_n - y0`` pushed as
    node ``n`` (``order``: the history's column order), then :func:`value`; else -1."""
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
def gl_entry(n, f, g, yn, H, order, use_order, hq, has_noise, x, S, y0, y, check):
    """:func:`gl_step` called from Python without numba's runtime."""
    return gl_step(n, f, g, yn, H, order, use_order, hq, has_noise, x, S, y0, y, check)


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


class GL(Method):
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

    def lean(self, st, jac) -> bool:
        """Whether ``solve``'s Python-``f`` run may take :meth:`python_loop`: on the
        compiled history.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``.
        jac : callable or numpy.ndarray or None
            Unused.

        Returns
        -------
        bool
            Whether :meth:`python_loop` may run ``st``.
        """
        return isinstance(st.hist, SingleHistory)

    def python_loop(self, st, rhs, n_total, save_every, out, k_out, jac=None):
        """:meth:`Stepper._run_python <fomas.fractional.Stepper._run_python>`:
        :meth:`step`'s arithmetic in the same order, in one compiled call a step, with
        everything that does not change hoisted out of the loop.

        An ``rhs`` that returns a C-contiguous float array of the state's shape is taken
        as it is; anything else goes through the stepper's checks and conversion.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``, with the compiled history.
        rhs : callable
            ``rhs(t, y)``, ``y`` of the state's shape.
        n_total : int
            The number of steps to take.
        save_every : int
            Every ``save_every``-th state (and the last) is kept.
        out : numpy.ndarray, shape (rows, D)
            Where the kept states go, from row ``k_out``.
        k_out : int
            The first row to write.
        jac : None
            Unused.

        Returns
        -------
        int
            The next row of ``out`` to write. ``st`` is left at the step reached.
        """
        hist, d, shape = st.hist, st.yflat.size, st.shape
        H, y0, hq, noisy, check = hist.state, st.y0, st.hq, st.has_noise, st.check
        order = hist.order
        use = order is not None
        order = order if use else _NO_ORDER
        flat = len(shape) == 1
        t0, h = st.t0, st.h
        x, S = np.empty(d), np.empty(d)
        step = _STEP.resolve(0, x, x, x, H, order, use, hq, noisy, x, S, y0, x, check)
        n0, y, calls = st.n, st.yflat, 0
        n_end, done = n0 + n_total, n0
        save = (n0 // save_every + 1) * save_every
        ndarray, f64 = np.ndarray, np.dtype(np.float64)
        try:
            for n in range(n0, n_end):
                t = t0 + n * h
                fn = rhs(t, y if flat else y.reshape(shape))
                calls += 1
                # the check is written out, as in PECE's loop
                if (
                    type(fn) is not ndarray
                    or fn.dtype is not f64
                    or fn.shape != shape
                    or not fn.flags.c_contiguous
                ):
                    fn = _contiguous(st._as_rhs(fn, t, n))
                elif not flat:
                    fn = fn.reshape(-1)
                g = _contiguous(st._draw()) if noisy else fn
                y1 = np.empty(d)
                bad = step(n, fn, g, y, H, order, use, hq, noisy, x, S, y0, y1, check)
                if bad >= 0:
                    raise st._nonfinite(fn, bad, n)
                done = n + 1
                y = y1
                if (done == save) | (done == n_end):  # no tuple built at each step
                    out[k_out] = y
                    k_out += 1
                    st._rows = k_out
                    if done == save:
                        save += save_every
        finally:
            st.n, st.yflat, hist.count = done, y, done
            st.n_rhs += calls
        return k_out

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
