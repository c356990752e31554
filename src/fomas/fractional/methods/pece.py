"""Adams–Bashforth–Moulton predictor–corrector (PECE) of Diethelm, Ford and Freed.

Predictor: ``y^P = y_0 + R_n`` (the rectangle sum of ``F_0..F_n``); corrector:
``y_{n+1} = y_0 + T_n + c F(t_{n+1}, y^P)`` (``T_n`` the trapezoid sum over the known
nodes, ``c = h^q/Γ(q+2)`` the newest node's weight). Additive noise adds the rectangle
sum of its increments to both. With the start correction, the first ``s`` steps'
corrector is iterated (their correction involves the newest node).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from fomas._jit import NJIT_ALLOC, Bound, linker
from fomas.fractional._drivers import LOOP_JIT, eval_rhs, finish
from fomas.fractional._kernels import (
    PeceState,
    SingleState,
    first_nonfinite,
    push_pece,
    push_pece_p,
    push_single,
)
from fomas.fractional.history import PeceHistory, SingleHistory, _contiguous
from fomas.fractional.methods.base import Method
from fomas.fractional.start import (
    START_ITERATIONS,
    CorrState,
    corr_add,
    corr_begin,
)

__all__ = ["PECE"]


@nb.njit(**NJIT_ALLOC)
def predict(y0, R, Nz, has_noise, out):
    """``out = y0 + R (+ Nz)``: the predictor."""
    for i in range(out.size):
        v = y0[i] + R[i]
        if has_noise:
            v += Nz[i]
        out[i] = v


@nb.njit(**NJIT_ALLOC)
def correct(y0, T, newest, fp, Nz, has_noise, out):
    """``out = y0 + T + newest * fp (+ Nz)``: the corrector."""
    for i in range(out.size):
        v = y0[i] + T[i] + newest[i] * fp[i]
        if has_noise:
            v += Nz[i]
        out[i] = v


@linker
@nb.njit(**NJIT_ALLOC)
def predict_step(n, f, H, order, use_order, Nz, has_noise, y0, R, T, yp, check):
    """The plain predictor in one call from Python: ``f`` checked (with ``check``: the
    index of its first non-finite entry is returned, nothing pushed), pushed as node
    ``n`` (``order``: the history's column order), ``yp = y0 + R (+ Nz)``; else -1."""
    if check:
        bad = first_nonfinite(f)
        if bad >= 0:
            return bad
    if use_order:
        push_pece_p(order, f, n, H, R, T)
    else:
        push_pece(f, n, H, R, T)
    predict(y0, R, Nz, has_noise, yp)
    return -1


@linker
@nb.njit(**NJIT_ALLOC)
def correct_step(fp, y0, T, newest, Nz, has_noise, y, check):
    """The plain corrector in one call from Python: ``fp`` checked (as in
    :func:`predict_step`), ``y = y0 + T + newest fp (+ Nz)``; -1 when done."""
    if check:
        bad = first_nonfinite(fp)
        if bad >= 0:
            return bad
    correct(y0, T, newest, fp, Nz, has_noise, y)
    return -1


_NO_NRT = {**NJIT_ALLOC, "_nrt": False}


@linker
@nb.njit(**_NO_NRT)
def predict_entry(n, f, H, order, use_order, Nz, has_noise, y0, R, T, yp, check):
    """:func:`predict_step` called from Python without numba's runtime.

    Its arguments are only read and written, never kept, so they cross without the
    runtime's bookkeeping (about 45 ns per array otherwise, which is most of a small
    state's step); the callee allocates its scratch with the runtime as before.
    """
    return predict_step(n, f, H, order, use_order, Nz, has_noise, y0, R, T, yp, check)


@linker
@nb.njit(**_NO_NRT)
def correct_entry(fp, y0, T, newest, Nz, has_noise, y, check, out, k):
    """:func:`correct_step` called from Python without numba's runtime; ``y`` is also
    written to row ``k`` of ``out`` (the saved states, ``(rows, D)``) when ``k >= 0``."""
    bad = correct_step(fp, y0, T, newest, Nz, has_noise, y, check)
    if bad < 0 and k >= 0:
        row = out[k]
        for i in range(y.size):
            row[i] = y[i]
    return bad


class _Entry(Bound):
    """A :class:`~fomas._jit.Bound` runtime-free entry whose runtime callee is compiled
    first, for the same types, as its own function (compiled inside the entry's
    compilation, it would be compiled without the runtime it needs)."""

    def __init__(self, fn, callee) -> None:
        super().__init__(fn)
        self.callee = callee

    def _compile(self, sig, args) -> None:
        if hasattr(self.callee, "compile"):
            n = self.callee.py_func.__code__.co_argcount  # its arguments come first
            self.callee.compile(tuple(self.callee.typeof_pyval(a) for a in args[:n]))
        super()._compile(sig, args)


_PREDICT, _CORRECT = _Entry(predict_entry, predict_step), _Entry(correct_entry, correct_step)
_NO_ORDER = np.zeros(1, dtype=np.int64)  # typed placeholder for the column order, never read
_NO_ROWS = np.zeros((1, 1))  # typed placeholder for the saved states, never written


def iterations(corr, n: int) -> int:
    """Corrector passes of step ``n + 1``: more while the start correction is implicit."""
    return 1 + (START_ITERATIONS if corr is not None and n + 1 <= corr.S else 0)


class Sums(NamedTuple):
    """The sums of a corrector step, shared by :class:`PECE` and the implicit trapezoid.

    ``H`` the history, ``Z`` the noise history, ``C`` the start correction (``corr_on``
    whether it is on), ``newest`` ``(d,)`` the newest node's weight; ``R``, ``T``, ``Nz``
    ``(d,)`` the rectangle, trapezoid and noise sums of the step.
    """

    H: PeceState
    Z: SingleState
    C: CorrState
    corr_on: bool
    has_noise: bool
    newest: np.ndarray
    R: np.ndarray
    T: np.ndarray
    Nz: np.ndarray


def make_sums(st) -> Sums:
    """The :class:`Sums` of stepper ``st`` (placeholders where noise or correction are off)."""
    d = st.yflat.size
    Z = st.noise_hist.state if st.has_noise else SingleHistory.placeholder()
    on = st.corr is not None
    R, T, Nz = np.empty(d), np.empty(d), np.zeros(d)
    return Sums(st.hist.state, Z, st.corr_state, on, st.has_noise, st.hist.newest, R, T, Nz)


class PeceWork(NamedTuple):
    S: Sums
    Tc: np.ndarray
    yp: np.ndarray
    fp: np.ndarray


def python_sums(st, f):
    """The per-step path's ``(R, T, Nz)`` (``Nz`` is ``R``, unread, without noise)."""
    R, T = st.hist.push(f)
    return R, T, (st._noise_sum() if st.has_noise else R)


@nb.njit(**LOOP_JIT)
def run(f, jac, L, W, n0, n1, y, fn, g, k_out):
    H, Z, C, on, noisy, newest, R, T, Nz = W.S
    Tc, yp, fp, y0, last = W.Tc, W.yp, W.fp, L.y0, g.shape[0] - 1
    WR, WT, S = C.WR, C.WT, C.fstore.shape[0]
    for n in range(n0, n1):
        if on:
            corr_begin(n, fn, C)
        push_pece(fn, n, H, R, T)
        if noisy:
            push_single(g[min(n - n0, last)], n, Z, Nz)
        if on:
            corr_add(n, WR, C, fn, R)
        predict(y0, R, Nz, noisy, yp)
        t1 = L.t0 + (n + 1) * L.h
        if eval_rhs(f, t1, yp, L, fp) >= 0:
            return 1, n + 1, k_out
        for it in range(1 + (START_ITERATIONS if on and n + 1 <= S else 0)):
            if it and eval_rhs(f, t1, y, L, fp) >= 0:
                return 1, n + 1, k_out
            if on:
                Tc[:] = T
                corr_add(n, WT, C, fp, Tc)
                correct(y0, Tc, newest, fp, Nz, noisy, y)
            else:
                correct(y0, T, newest, fp, Nz, noisy, y)
        st, k_out = finish(f, L, n, y, fn, k_out)
        if st != 0:
            return st, n + 1, k_out
    return 0, n1, k_out


class PECE(Method):
    """Adams–Bashforth–Moulton predictor–corrector of Diethelm, Ford and Freed.

    Rectangle predictor, product-trapezoid corrector, one correction (PECE); order
    ``min(2, 1 + q)`` when ``D^q y`` is smooth. Two right-hand sides per step:
    ``F(t_n, y_n)`` and ``F(t_{n+1}, y^P)`` at the predictor ``y^P = y_0 + R_n``; then
    ``y_{n+1} = y_0 + T_n + c F(t_{n+1}, y^P)`` with ``c = h^q/Γ(q+2)``. Additive noise
    adds the rectangle sum of its increments to both. With the start correction
    (``start="lubich"``) the corrector of the first steps is iterated.

    See Also
    --------
    fomas.fractional.methods.trap.Trap : the same corrector solved exactly (implicit).
    fomas.fractional.history.PeceHistory : the predictor and corrector sums.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.fractional import mittag_leffler, solve
    >>> sol = solve(lambda t, y: -y, np.ones(1), 1.0, 0.01, 0.5, method="pece")
    >>> err = abs(sol.y[-1, 0] - mittag_leffler(-1.0, 0.5))  # exact: E_1/2(-t^(1/2))
    >>> bool(err < 1e-4), sol.stats["n_rhs"]
    (True, 200)
    """

    name = "pece"
    order = "min(2, 1 + q)"
    rhs_per_step = 2
    noise_history = True
    start_kind = "trap"
    history = "pece"
    run = run

    @classmethod
    def declared_order(cls, q: float) -> float:
        """The convergence order ``min(2, 1 + q)`` on smooth problems.

        Parameters
        ----------
        q : float
            Fractional order, in (0, 1].

        Returns
        -------
        float
            ``min(2, 1 + q)``.
        """
        return min(2.0, 1.0 + q)

    def checks_finite(self, st) -> bool:
        """Whether :meth:`step` checks the right-hand sides for finiteness in its kernels.

        True without the start correction and with the compiled history: the plain
        step then runs as two compiled calls that check ``F`` themselves.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``.

        Returns
        -------
        bool
            Whether the stepper may leave the finiteness check of ``f`` to the step.
        """
        return st.corr is None and isinstance(st.hist, PeceHistory)

    def step(self, st, rhs, f, n, jac):
        """Predict, evaluate, correct: ``y_{n+1} = y_0 + T_n + c F(t_{n+1}, y^P)``.

        ``rhs`` is evaluated at ``t_{n+1}`` once at the predictor, and again at each
        further corrector iterate while the start correction is implicit.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, at step ``n`` (state ``y_n``).
        rhs : callable
            ``rhs(t, y)``, the step's right-hand side (``y`` of the state's shape).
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
        if st._kernel_checks:
            return self._plain_step(st, rhs, f, n)
        corr = st.corr
        R, T, Nz = python_sums(st, f)
        if corr is not None:
            corr_add(n, corr.WR, corr.state, f, R)
        y = np.empty_like(R)
        predict(st.y0, R, Nz, st.has_noise, y)
        t1 = st.t0 + (n + 1) * st.h
        fp = st._eval(rhs, t1, y, n + 1)
        for it in range(iterations(corr, n)):
            if it:
                fp = st._eval(rhs, t1, y, n + 1)
            Tc = T
            if corr is not None:
                Tc = T.copy()
                corr_add(n, corr.WT, corr.state, fp, Tc)
            y = np.empty_like(R)
            correct(st.y0, Tc, st.hist.newest, fp, Nz, st.has_noise, y)
        return y

    def lean(self, st, jac) -> bool:
        """Whether ``solve``'s Python-``f`` run may take :meth:`python_loop`: without the
        start correction, on the compiled history (:meth:`checks_finite`).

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
        return st._kernel_checks

    @staticmethod
    def python_loop(st, rhs, n_total, save_every, out, k_out, jac=None):
        """:meth:`Stepper._run_python <fomas.fractional.Stepper._run_python>` for PECE
        without the start correction: :meth:`_plain_step`'s kernels in the same order,
        with everything that does not change hoisted out of the loop.

        An ``rhs`` that returns a C-contiguous float array of the state's shape is taken
        as it is; anything else goes through the stepper's checks and conversion. Each
        state handed to ``rhs`` (and each one returned) is a new array.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``, without the start correction.
        rhs : callable
            ``rhs(t, y)``, ``y`` of the state's shape.
        n_total : int
            The number of steps to take.
        save_every : int
            Every ``save_every``-th state (and the last) is kept.
        out : numpy.ndarray, shape (rows, D)
            Where the kept states go (C-contiguous), from row ``k_out``.
        k_out : int
            The first row to write.
        jac : None
            Unused.

        Returns
        -------
        int
            The next row of ``out`` to write. ``st`` is left at the step reached (also
            when a right-hand side fails: the error says where).
        """
        hist, d, shape = st.hist, st.yflat.size, st.shape
        H, newest, y0, noisy, check = hist.state, hist.newest, st.y0, st.has_noise, st.check
        order = hist.order
        use = order is not None
        order = order if use else _NO_ORDER
        flat = len(shape) == 1
        t0, h = st.t0, st.h
        R, T = np.empty(d), np.empty(d)
        Nz = y0  # unread without noise
        # the compiled entries, kept in local names (typed on arrays like the loop's)
        pred = _PREDICT.resolve(0, R, H, order, use, R, noisy, y0, R, T, R, check)
        corr = _CORRECT.resolve(R, y0, T, newest, R, noisy, R, check, out, 0)
        n0, y, calls = st.n, st.yflat, 0
        n_end, done = n0 + n_total, n0
        save = (n0 // save_every + 1) * save_every  # the next step whose state is kept
        ndarray, f64 = np.ndarray, np.dtype(np.float64)
        t = t0 + n0 * h
        try:
            for n in range(n0, n_end):
                fn = rhs(t, y if flat else y.reshape(shape))
                calls += 1
                # the check is written out for both calls of rhs: a helper's call would
                # cost a tenth of the step
                if (
                    type(fn) is not ndarray
                    or fn.dtype is not f64
                    or fn.shape != shape
                    or not fn.flags.c_contiguous
                ):
                    fn = _contiguous(st._as_rhs(fn, t, n))
                elif not flat:
                    fn = fn.reshape(-1)
                if noisy:
                    Nz = st._noise_sum()
                yp = np.empty(d)
                bad = pred(n, fn, H, order, use, Nz, noisy, y0, R, T, yp, check)
                if bad >= 0:
                    raise st._nonfinite(fn, bad, n)
                t = t0 + (n + 1) * h
                fp = rhs(t, yp if flat else yp.reshape(shape))
                calls += 1
                if (
                    type(fp) is not ndarray
                    or fp.dtype is not f64
                    or fp.shape != shape
                    or not fp.flags.c_contiguous
                ):
                    fp = _contiguous(st._as_rhs(fp, t, n + 1))
                elif not flat:
                    fp = fp.reshape(-1)
                y1 = np.empty(d)
                done = n + 1
                keep = (done == save) | (done == n_end)  # no tuple built at each step
                bad = corr(fp, y0, T, newest, Nz, noisy, y1, check, out, k_out if keep else -1)
                if bad >= 0:
                    done = n
                    raise st._nonfinite(fp, bad, n + 1)
                y = y1
                if keep:
                    k_out += 1
                    st._rows = k_out
                    if done == save:
                        save += save_every
        finally:
            st.n, st.yflat, hist.count = done, y, done
            st.n_rhs += calls
        return k_out

    @staticmethod
    def _plain_step(st, rhs, f, n):
        """:meth:`step` without the start correction, two compiled calls around ``f``.

        The same kernels in the same order (push, predict; correct); the right-hand sides
        are checked for finiteness inside them.
        """
        hist, d = st.hist, st.yflat.size
        Nz = st._noise_sum() if st.has_noise else st.y0
        R, T, yp, y = np.empty(d), np.empty(d), np.empty(d), np.empty(d)
        order = hist.order
        use = order is not None
        f = _contiguous(f)
        bad = _PREDICT.call(
            n, f, hist.state, order if use else _NO_ORDER, use, Nz, st.has_noise,
            st.y0, R, T, yp, st.check,
        )  # fmt: skip
        if bad >= 0:
            raise st._nonfinite(f, bad, n)
        t1 = st.t0 + (n + 1) * st.h
        fp = _contiguous(st._eval(rhs, t1, yp, n + 1, finite=False))
        bad = _CORRECT.call(fp, st.y0, T, hist.newest, Nz, st.has_noise, y, st.check, _NO_ROWS, -1)
        if bad >= 0:
            raise st._nonfinite(fp, bad, n + 1)
        return y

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
        PeceWork
            The step's sums (``Sums``) and three scratch arrays of shape ``(D,)``.
        """
        d = st.yflat.size
        return PeceWork(make_sums(st), np.empty(d), np.empty(d), np.empty(d))
