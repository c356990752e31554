r"""Implicit product-trapezoid rule (fractional Adams–Moulton), order 2 on smooth ``F``.

Step ``n + 1`` solves ``y = b + c F(t_{n+1}, y)`` with ``b = y_0 + T_n`` (the trapezoid
sum over the known nodes, plus the noise sum) and ``c = h^q/Γ(q+2)``, by Newton's method
with the caller's Jacobian or by fixed-point iteration, from the rectangle predictor.
The Newton matrix ``I - c ∂F/∂y`` is solved block by block (:func:`newton_blocks`).
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from fomas._checks import positive_float
from fomas._jit import NJIT_ALLOC
from fomas.errors import InputError, SolverError
from fomas.fractional._drivers import LOOP_JIT, eval_rhs, finish
from fomas.fractional._kernels import first_nonfinite, push_pece, push_pece_p, push_single
from fomas.fractional.history import _contiguous
from fomas.fractional.methods.base import Method
from fomas.fractional.methods.pece import (
    _NO_NRT,
    _NO_ORDER,
    Sums,
    _Entry,
    make_sums,
    python_sums,
)
from fomas.fractional.start import corr_add, corr_begin

__all__ = ["Trap"]


@nb.njit(**NJIT_ALLOC)
def prepare(n, y0, R, T, newest, Nz, has_noise, C, corr_on, base, c, y):
    """The implicit equation of step ``n + 1`` (``base``, ``c``) and its predictor ``y``.

    ``base = y0 + T (+ start correction) (+ Nz)``, ``c = newest (+ the newest node's
    start weight)``, ``y = y0 + R (+ correction) (+ Nz)``; ``R`` gains its correction.
    """
    d = y.size
    for i in range(d):
        c[i] = newest[i]
        base[i] = y0[i] + T[i]
    if corr_on:
        corr_add(n, C.WR, C, R, R)  # the predictor's weights stop at node n
        # the newest node's weight joins the implicit coefficient, not the known part
        corr_add(n, C.WT, C, np.zeros(d), base)
        for i in range(d):
            g = C.group[i]
            if n + 1 < C.s[g]:
                c[i] += C.WT[g, n + 1]
    for i in range(d):
        v = y0[i] + R[i]
        if has_noise:
            base[i] += Nz[i]
            v += Nz[i]
        y[i] = v


@nb.njit(**NJIT_ALLOC)
def residual(y, base, c, F, r):
    """``r = y - base - c F``: the residual of the implicit equation."""
    for i in range(y.size):
        r[i] = y[i] - base[i] - c[i] * F[i]


@nb.njit(**NJIT_ALLOC)
def update(y, dy, tol, out):
    """``out = y - dy`` (``out`` may be ``y``); converged: ``max|dy| <= tol (1 + max|out|)``."""
    big_dy = 0.0
    big_y = 0.0
    for i in range(y.size):
        v = y[i] - dy[i]
        out[i] = v
        if not abs(dy[i]) <= big_dy:  # also catches NaN
            big_dy = abs(dy[i]) if np.isfinite(dy[i]) else np.inf
        big_y = max(big_y, abs(v))
    return big_dy <= tol * (1.0 + big_y)


@nb.njit(**NJIT_ALLOC)
def begin_step(
    n, f, H, order, use_order, Nz, has_noise, y0, R, T, newest, C, corr_on, base, c, y, check
):
    """Step ``n``'s start in one call from Python, for the fixed-point loop: ``f``
    checked (with ``check``: the index of its first non-finite entry is returned,
    nothing done), the start correction's step begun (``corr_on``), ``f`` pushed as node
    ``n`` (``order``: the history's column order), then :func:`prepare`; else -1."""
    if check:
        bad = first_nonfinite(f)
        if bad >= 0:
            return bad
    if corr_on:
        corr_begin(n, f, C)
    if use_order:
        push_pece_p(order, f, n, H, R, T)
    else:
        push_pece(f, n, H, R, T)
    prepare(n, y0, R, T, newest, Nz, has_noise, C, corr_on, base, c, y)
    return -1


@nb.njit(**_NO_NRT)
def begin_entry(
    n, f, H, order, use_order, Nz, has_noise, y0, R, T, newest, C, corr_on, base, c, y, check
):
    """:func:`begin_step` called from Python without numba's runtime (its arguments are
    only read and written, never kept)."""
    return begin_step(n, f, H, order, use_order, Nz, has_noise, y0, R, T, newest, C, corr_on,
                      base, c, y, check)  # fmt: skip


@nb.njit(**NJIT_ALLOC)
def iteration_step(y, base, c, F, use_jac, J, b, tol, r, dy, out, check):
    """One iteration in one call from Python: ``F = rhs(t_{n+1}, y)`` checked (as in
    :func:`begin_step`), then :func:`residual`, with ``use_jac`` Newton's correction by
    :func:`newton_blocks` (the flattened Jacobian ``J`` in blocks of ``b``; else the
    residual itself, fixed-point), and :func:`update`: -1 converged, -2 not yet, -3 a
    singular Newton matrix."""
    if check:
        bad = first_nonfinite(F)
        if bad >= 0:
            return bad
    residual(y, base, c, F, r)
    if not use_jac:
        return -1 if update(y, r, tol, out) else -2
    if newton_blocks(J, c, r, b, dy):
        return -3
    return -1 if update(y, dy, tol, out) else -2


@nb.njit(**_NO_NRT)
def iteration_entry(y, base, c, F, use_jac, J, b, tol, r, dy, out, check):
    """:func:`iteration_step` called from Python without numba's runtime."""
    return iteration_step(y, base, c, F, use_jac, J, b, tol, r, dy, out, check)


_BEGIN = _Entry(begin_entry, begin_step)
_ITERATE = _Entry(iteration_entry, iteration_step)


@nb.njit(**NJIT_ALLOC)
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


def block_size(J_shape: tuple, shape: tuple) -> int | None:
    """The Newton block of a Jacobian of shape ``J_shape`` for a state of ``shape``."""
    D = int(np.prod(shape))
    if J_shape == (D, D):
        return D
    if J_shape == shape:
        return 1
    if J_shape == (*shape, shape[-1]):
        return shape[-1]
    return None


class TrapWork(NamedTuple):
    S: Sums
    use_jac: bool
    tol: float
    max_iter: int
    base: np.ndarray
    c: np.ndarray
    F: np.ndarray
    r: np.ndarray
    dy: np.ndarray


@nb.njit(**LOOP_JIT)
def _jac_flat(jac, t, y, shape):
    return np.ascontiguousarray(jac(t, y.reshape(shape))).reshape(-1)


@nb.njit(**LOOP_JIT)
def implicit_solve(f, jac, L, use_jac, tol, max_iter, t1, y, B):
    """Solve ``y = base + c F(t1, y)`` in place (``B = (base, c, F, r, dy)``): status 0
    ok, 1 non-finite, 2 no convergence, 3 singular Newton matrix, 4 Jacobian of the
    wrong size."""
    base, c, F, r, dy = B
    d = y.size
    shape = L.shape
    for _ in range(max_iter):
        if eval_rhs(f, t1, y, L, F) >= 0:
            return 1
        residual(y, base, c, F, r)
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
            dy[:] = r
        if update(y, dy, tol, y):
            return 0
    return 2


@nb.njit(**LOOP_JIT)
def run(f, jac, L, W, n0, n1, y, fn, g, k_out):
    H, Z, C, on, noisy, newest, R, T, Nz = W.S
    use_jac, tol, max_iter, y0, last = W.use_jac, W.tol, W.max_iter, L.y0, g.shape[0] - 1
    B = (W.base, W.c, W.F, W.r, W.dy)
    base, c = W.base, W.c
    for n in range(n0, n1):
        if on:
            corr_begin(n, fn, C)
        push_pece(fn, n, H, R, T)
        if noisy:
            push_single(g[min(n - n0, last)], n, Z, Nz)
        prepare(n, y0, R, T, newest, Nz, noisy, C, on, base, c, y)
        st = implicit_solve(f, jac, L, use_jac, tol, max_iter, L.t0 + (n + 1) * L.h, y, B)
        if st == 0:
            st, k_out = finish(f, L, n, y, fn, k_out)
        if st != 0:
            return st, n + 1, k_out
    return 0, n1, k_out


class Trap(Method):
    r"""Implicit product-trapezoid rule (fractional Adams–Moulton), order 2 on smooth ``F``.

    Step ``n + 1`` solves ``y = y_0 + T_n + c\,F(t_{n+1}, y)`` (``T_n``: the trapezoid
    sum over the known nodes, ``c = h^q / Γ(q + 2)``) by Newton's method with the
    Jacobian ``jac(t, y) = ∂F/∂y`` when the caller gives one, by fixed-point iteration
    otherwise, starting from the rectangle predictor. Use it for stiff closed loops
    (large gains), where the explicit methods need tiny steps to stay stable.

    Parameters
    ----------
    tol : float, optional
        Stop when ``max |Δy| <= tol · (1 + max |y|)``; > 0.
    max_iter : int, optional
        Iterations allowed per step before a :class:`~fomas.errors.SolverError`; >= 1.
    start_substeps : int, optional
        With the start correction on (and no noise), the first step is taken on this
        many substeps of the same corrected rule, so that its error does not dominate
        the run (see :meth:`Trap.first_step_substeps`); 1 turns this off.

    Raises
    ------
    fomas.errors.InputError
        If ``tol`` is not a positive number, or ``max_iter`` or ``start_substeps`` is
        not an integer >= 1.

    See Also
    --------
    fomas.fractional.methods.pece.PECE : the explicit predictor–corrector.

    Examples
    --------
    With a (here diagonal) Jacobian the step is solved by Newton's method:

    >>> import numpy as np
    >>> from fomas.fractional import mittag_leffler, solve
    >>> f = lambda t, y: -y
    >>> jac = lambda t, y: -np.ones_like(y)  # ∂f/∂y, shaped like y: diagonal
    >>> sol = solve(f, np.ones(1), 1.0, 0.01, 0.5, method="trap", jac=jac)
    >>> err = abs(sol.y[-1, 0] - mittag_leffler(-1.0, 0.5))  # exact: E_1/2(-t^(1/2))
    >>> bool(err < 2e-6), sol.stats["start"]
    (True, 'lubich')

    An instance sets the options:

    >>> sol = solve(f, np.ones(1), 1.0, 0.01, 0.5, method=Trap(tol=1e-10, start_substeps=1))
    >>> sol.stats["method"], sol.y.shape
    ('trap', (101, 1))
    """

    name = "trap"
    order = "2"
    rhs_per_step = 3  # about: the step's own F, the iterate and the converged check
    noise_history = True
    start_kind = "trap"
    history = "pece"
    run = run

    def __init__(self, tol: float = 1e-12, max_iter: int = 50, start_substeps: int = 16):
        self.tol = positive_float("tol", tol)
        for name, v in (("max_iter", max_iter), ("start_substeps", start_substeps)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"`{name}` must be an integer >= 1, got {v!r}")
        self.max_iter = int(max_iter)
        self.start_substeps = int(start_substeps)

    def substeps_first(self, st) -> bool:
        """Whether stepper ``st``'s first step is taken on substeps (see the class).

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``.

        Returns
        -------
        bool
            True when the start correction is on, there is no noise and
            ``start_substeps > 1``.
        """
        return st.corr is not None and not st.has_noise and self.start_substeps > 1

    # -- the step in Python ------------------------------------------------------------
    def step(self, st, rhs, f, n, jac):
        """Solve ``y = y_0 + T_n + c F(t_{n+1}, y)`` for ``y_{n+1}``.

        From the rectangle predictor, by Newton's method with ``jac`` or by fixed-point
        iteration without it; the first step goes to :meth:`first_step_substeps` when
        :meth:`substeps_first` holds.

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
            ``jac(t, y) = ∂rhs/∂y`` or a constant array, in one of the shapes of
            :meth:`~fomas.fractional.stepper.Stepper.step`; None for fixed-point iteration.

        Returns
        -------
        numpy.ndarray
            Shape ``(D,)``: ``y_{n+1}``, flattened (a new array).
        """
        R, T, Nz = python_sums(st, f)
        d = R.size
        corr = st.corr
        C = st.corr_state
        base, c, y = np.empty(d), np.empty(d), np.empty(d)
        prepare(n, st.y0, R, T, st.hist.newest, Nz, st.has_noise, C, corr is not None, base, c, y)
        if n == 0 and self.substeps_first(st):
            return self.first_step_substeps(st, rhs, jac)
        return self._implicit(st, rhs, jac, st.t0 + (n + 1) * st.h, y, base, c, n + 1)

    def _implicit(self, st, rhs, jac, t1, y, base, c, n1):
        """Solve ``y = base + c F(t1, y)`` by Newton (with ``jac``) or fixed-point steps."""
        r = np.empty_like(y)
        for _ in range(self.max_iter):
            F = st._eval(rhs, t1, y, n1)
            residual(y, base, c, F, r)
            dy = r if jac is None else self._newton(st, jac, t1, y, c, r)
            y_new = np.empty_like(y)
            done = update(y, dy, self.tol, y_new)
            y = y_new
            if done:
                return y
        how = "Newton" if jac is not None else "fixed-point (pass `jac` for Newton's method)"
        raise SolverError(
            f"the implicit step to t = {t1:.6g} (step {n1}) did not converge in "
            f"{self.max_iter} {how} iterations; last correction {np.max(np.abs(dy)):.3g}"
        )

    def first_step_substeps(self, st, rhs, jac):
        """``y_1`` from ``start_substeps`` corrected substeps of the same implicit rule.

        With two nodes the first corrected step can be exact for ``1`` and ``t^q`` only,
        and its ``O(h^{1+q})`` error would dominate the whole run; on substeps it shrinks
        by ``start_substeps^{1+q}``. ``rhs`` (this step's right-hand side) drives them all.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, at step 0; its count of right-hand-side evaluations grows by
            the substeps'.
        rhs : callable
            ``rhs(t, y)``, the step's right-hand side.
        jac : callable or numpy.ndarray or None
            The Jacobian of ``rhs`` (see :meth:`step`), or None.

        Returns
        -------
        numpy.ndarray
            Shape ``(D,)``: ``y_1``, flattened.
        """
        from fomas.fractional.stepper import Stepper

        M = self.start_substeps
        sub = Stepper(
            Trap(tol=self.tol, max_iter=self.max_iter, start_substeps=1),
            q=st.q.reshape(st.shape),
            h=st.h / M,
            n_steps=M,
            history="direct",
            start="lubich",
            check=st.check,
        ).init(st.y.copy(), t0=st.t0)
        for _ in range(M):
            sub.step(rhs, jac=jac)
        st.n_rhs += sub.n_rhs
        return sub.yflat.copy()

    def python_loop(self, st, rhs, n_total, save_every, out, k_out, jac=None):
        """:meth:`Stepper._run_python <fomas.fractional.Stepper._run_python>`:
        :meth:`step`'s arithmetic in the same order, in compiled calls (the step's start,
        then one per iteration, fixed-point or Newton), with everything that does not
        change hoisted out of the loop (a constant ``jac`` is read once).

        An ``rhs`` that returns a C-contiguous float array of the state's shape is taken
        as it is; anything else goes through the stepper's checks and conversion. The
        first step takes its substeps as :meth:`step` does.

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
        jac : callable or numpy.ndarray or None
            As for :meth:`step`: Newton's method with it, fixed-point iteration without.

        Returns
        -------
        int
            The next row of ``out`` to write. ``st`` is left at the step reached.

        Raises
        ------
        fomas.errors.SolverError
            When a step does not converge in ``max_iter`` iterations, or ``jac`` has a
            wrong shape or gives a singular Newton matrix.
        """
        hist, d, shape = st.hist, st.yflat.size, st.shape
        H, newest, y0, noisy, check = hist.state, hist.newest, st.y0, st.has_noise, st.check
        C, corr = st.corr_state, st.corr
        on = corr is not None
        order = hist.order
        use = order is not None
        order = order if use else _NO_ORDER
        flat = len(shape) == 1
        t0, h, tol, max_iter = st.t0, st.h, self.tol, self.max_iter
        subs = self.substeps_first(st)
        R, T, base, c = np.empty(d), np.empty(d), np.empty(d), np.empty(d)
        Nz = y0  # unread without noise
        begin = _BEGIN.resolve(
            0, R, H, order, use, R, noisy, y0, R, T, newest, C, on, base, c, R, check
        )  # fmt: skip
        use_jac, called = jac is not None, callable(jac)
        r, dy = np.empty(d), np.empty(d)
        J, b = (R, 1) if called or not use_jac else self._jacobian(st, jac, t0, y0)
        iterate = _ITERATE.resolve(R, base, c, R, use_jac, R, 1, tol, r, dy, R, check)
        # the Jacobian's accepted shapes and their blocks (block_size's, read once)
        blocks = {(d, d): d, shape: 1, (*shape, shape[-1]): shape[-1]}
        n0, y, calls = st.n, st.yflat, 0
        n_end, done, begun = n0 + n_total, n0, n0
        save = (n0 // save_every + 1) * save_every
        ndarray, f64 = np.ndarray, np.dtype(np.float64)
        t = t0 + n0 * h
        try:
            for n in range(n0, n_end):
                fn = rhs(t, y if flat else y.reshape(shape))
                calls += 1
                # the check is written out for each call of rhs, as in PECE's loop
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
                yk = np.empty(d)
                bad = begin(n, fn, H, order, use, Nz, noisy, y0, R, T, newest, C, on, base, c,
                            yk, check)  # fmt: skip
                if bad >= 0:
                    raise st._nonfinite(fn, bad, n)
                begun = n + 1
                t = t0 + (n + 1) * h
                if n == 0 and subs:
                    st.n_rhs += calls
                    calls = 0
                    y1 = self.first_step_substeps(st, rhs, jac)
                else:
                    for _ in range(max_iter):
                        F = rhs(t, yk if flat else yk.reshape(shape))
                        calls += 1
                        if (
                            type(F) is not ndarray
                            or F.dtype is not f64
                            or F.shape != shape
                            or not F.flags.c_contiguous
                        ):
                            F = _contiguous(st._as_rhs(F, t, n + 1))
                        elif not flat:
                            F = F.reshape(-1)
                        y1 = np.empty(d)
                        if called:
                            J = jac(t, yk if flat else yk.reshape(shape))
                            b = blocks.get(getattr(J, "shape", None), 0)
                            if type(J) is ndarray and J.dtype is f64 and J.flags.c_contiguous and b:
                                J = J.reshape(-1)
                            else:
                                J, b = self._jacobian(st, lambda *_, J=J: J, t, yk)
                        status = iterate(yk, base, c, F, use_jac, J, b, tol, r, dy, y1, check)
                        if status == -3:
                            raise SolverError(f"singular Newton matrix I - c ∂f/∂y at t = {t:.6g}")
                        if status >= 0:
                            raise st._nonfinite(F, status, n + 1)
                        last, yk = yk, y1
                        if status == -1:
                            break
                    else:
                        how = (
                            "Newton" if use_jac else "fixed-point (pass `jac` for Newton's method)"
                        )
                        raise SolverError(
                            f"the implicit step to t = {t:.6g} (step {n + 1}) did not "
                            f"converge in {max_iter} {how} iterations; last correction "
                            f"{np.max(np.abs(last - y1)):.3g}"
                        )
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
            if on:
                corr.hist.count = begun
            st.n_rhs += calls
        return k_out

    @staticmethod
    def _jacobian(st, jac, t1, y) -> tuple[np.ndarray, int]:
        """``jac`` at ``(t1, y)`` flattened (C order), and its Newton block size."""
        # a callable, or a constant Jacobian (an array), as scipy's solve_ivp takes
        J = np.asarray(jac(t1, y.reshape(st.shape)) if callable(jac) else jac, dtype=float)
        b = block_size(J.shape, st.shape)
        if b is None:
            D = y.size
            raise SolverError(
                f"`jac` returned shape {J.shape}; expected {(D, D)} (flattened state), "
                f"{(*st.shape, st.shape[-1])} (blocks over the last axis) or {st.shape} "
                "(diagonal)"
            )
        return np.ascontiguousarray(J).reshape(-1), b

    @staticmethod
    def _newton(st, jac, t1, y, c, r):
        J, b = Trap._jacobian(st, jac, t1, y)
        dy = np.empty(y.size)
        if newton_blocks(J, c, r, b, dy):
            raise SolverError(f"singular Newton matrix I - c ∂f/∂y at t = {t1:.6g}")
        return dy

    # -- the step in compiled code -----------------------------------------------------
    def work(self, st, jac):
        """The typed tuple ``W`` that the compiled loop ``run`` takes for stepper ``st``.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``.
        jac : callable or None
            The compiled Jacobian (Newton's method), or None (fixed-point iteration).

        Returns
        -------
        TrapWork
            The step's sums, the iteration's options and five scratch arrays of shape
            ``(D,)``.
        """
        d = st.yflat.size
        base, c, F, r, dy = (np.empty(d) for _ in range(5))
        return TrapWork(make_sums(st), jac is not None, self.tol, self.max_iter, base, c, F, r, dy)

    def failure(self, status, t, n):
        """The error for a compiled step's ``status`` at step ``n`` (time ``t``).

        Parameters
        ----------
        status : int
            1 a non-finite right-hand side, 2 no convergence in ``max_iter``
            iterations, 3 a singular Newton matrix, 4 a Jacobian of the wrong size.
        t : float
            Time of the step, in seconds.
        n : int
            Index of the step.

        Returns
        -------
        Exception
            A :class:`~fomas.errors.SolverError` for statuses 2 to 4, else the
            :class:`~fomas.errors.DivergenceError` of
            :meth:`~fomas.fractional.methods.base.Method.failure`.
        """
        what = {
            2: f"did not converge in {self.max_iter} iterations (pass `jac`, or reduce `h`)",
            3: "met a singular Newton matrix",
            4: "got a `jac` of the wrong size",
        }.get(status)
        if what is None:
            return super().failure(status, t, n)
        return SolverError(f"the implicit step to t = {t:.6g} (step {n}) {what}")
