"""The contract of a time-stepping method (one file per method in this package).

A method owns four things:

* its **history** (:meth:`Method.make_history`): which convolution sums it needs
  (:mod:`fomas.fractional.history`);
* its **step in Python** (:meth:`Method.step`): ``y_{n+1}`` from the sums, for a
  right-hand side that is a Python callable (closed loops, plain functions);
* its **steps in compiled code** (:attr:`Method.run`, with :meth:`Method.work`): the
  same step in a loop over a block of steps, ended by
  :func:`fomas.fractional._drivers.finish`, when ``f`` is a numba function;
* its **failures** (:meth:`Method.failure`) beyond a non-finite right-hand side.

Both steps call the same compiled kernels, defined in the method's file, for every
piece of arithmetic (predictor, corrector, implicit update); only the order of calls
is written twice, once in Python around a Python ``f`` and once in compiled code.
Adding a method is one file: a subclass here, and a line in :data:`METHODS`.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from fomas.errors import DivergenceError
from fomas.fractional.history import PeceHistory, SingleHistory, _contiguous
from fomas.fractional.reference import NumpyPeceHistory, NumpySingleHistory

__all__ = ["Method"]


class Method:
    """A time-stepping scheme. Concrete methods are final; wrap instead of subclassing.

    A method is stateless apart from its options: the state of a run (history, noise,
    start correction) lives in the :class:`~fomas.fractional.stepper.Stepper` that it is handed
    (``st`` below).

    Attributes
    ----------
    name : str
        The method's name in ``fomas.fractional.METHODS``.
    order : str
        The convergence order on smooth problems, as a description (for example
        ``"min(2, 1 + q)"``); see :meth:`declared_order` for its value.
    rhs_per_step : int
        Right-hand-side evaluations per step (about, for the implicit method).
    history : str
        The sums it needs: ``"rect"``, ``"gl"`` or ``"pece"`` (the rectangle and
        trapezoid sums of one ring).
    strong_order : str
        The strong order of convergence with additive noise, as a description.
    noise_history : bool
        Whether additive noise enters through a rectangle history of its increments,
        as for the corrector methods, rather than beside ``F(t_n, y_n)``.
    start_kind : str or None
        The start correction this method takes: ``"rect"``, ``"trap"`` or ``None``
        (see :mod:`fomas.fractional.start`).
    run : numba function
        The compiled loop ``run(f, jac, L, W, n0, n1, y, fn, g, k_out)`` over a block of
        steps.

    See Also
    --------
    fomas.fractional.methods.pece.PECE, fomas.fractional.methods.rect.Rect
    fomas.fractional.methods.gl.GL, fomas.fractional.methods.trap.Trap

    Examples
    --------
    >>> from fomas.fractional.methods import METHODS
    >>> sorted(METHODS)
    ['gl', 'pece', 'rect', 'trap']
    >>> for m in METHODS.values():
    ...     print(m.name, m.order, m.rhs_per_step, m.history, m.start_kind)
    pece min(2, 1 + q) 2 pece trap
    rect 1 1 rect rect
    gl 1 1 gl None
    trap 2 3 pece trap
    """

    name: ClassVar[str]
    order: ClassVar[str]
    rhs_per_step: ClassVar[int]
    history: ClassVar[str]
    strong_order: ClassVar[str] = "q - 1/2 (additive noise)"
    noise_history: ClassVar[bool] = False
    start_kind: ClassVar[str | None] = None
    #: the compiled loop: ``run(f, jac, L, W, n0, n1, y, fn, g, k_out)`` (see ``_drivers``)
    run: ClassVar[Any]

    @classmethod
    def declared_order(cls, q: float) -> float:
        """The convergence order on smooth problems at order ``q``.

        Parameters
        ----------
        q : float
            Fractional order, in (0, 1].

        Returns
        -------
        float
            The order of convergence in ``h`` (``float(order)`` unless a method
            overrides it).

        Examples
        --------
        >>> from fomas.fractional.methods import PECE, Rect
        >>> Rect.declared_order(0.5), PECE.declared_order(0.5)
        (1.0, 1.5)
        """
        return float(cls.order)

    def make_history(self, groups, h, n_steps, strategy, window, tol, backend):
        """The history whose ``push`` gives this method's sums (``history``).

        Parameters
        ----------
        groups : fomas.fractional.history.Groups
            The orders of the ``d`` states.
        h : float
            Step size in seconds.
        n_steps : int
            Number of steps of the run.
        strategy : {"direct", "soe"}
            Strategy of the compiled history.
        window : int
            Number of most recent nodes kept exactly by ``"soe"``.
        tol : float
            Relative accuracy of the ``"soe"`` kernel.
        backend : {"numba", "numpy"}
            ``"numpy"``: the direct reference history of
            :mod:`fomas.fractional.reference` (``strategy``, ``window`` and ``tol``
            ignored).

        Returns
        -------
        SingleHistory or PeceHistory or NumpySingleHistory or NumpyPeceHistory
            A :class:`~fomas.fractional.history.PeceHistory` (or its numpy reference)
            when ``history`` is ``"pece"``, else a
            :class:`~fomas.fractional.history.SingleHistory` of that kind (or its
            reference).
        """
        kw = {"strategy": strategy, "window": window, "tol": tol}
        if self.history == "pece":
            cls = NumpyPeceHistory if backend == "numpy" else PeceHistory
            return cls(groups, h, n_steps, **kw)
        cls = NumpySingleHistory if backend == "numpy" else SingleHistory
        return cls(self.history, groups, h, n_steps, **kw)

    def step(self, st, rhs, f: np.ndarray, n: int, jac) -> np.ndarray:
        """``y_{n+1}`` (flattened, a new array) of stepper ``st`` with ``f = rhs(t_n, y_n)``.

        Called by :meth:`~fomas.fractional.stepper.Stepper.step`, which then stores the result
        as the stepper's state; the method advances the stepper's histories.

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
            The Jacobian of ``rhs`` (see :meth:`~fomas.fractional.stepper.Stepper.step`); only
            the implicit method uses it.

        Returns
        -------
        numpy.ndarray
            Shape ``(D,)``: ``y_{n+1}``, flattened.
        """
        raise NotImplementedError

    def checks_finite(self, st) -> bool:
        """Whether :meth:`step` checks ``f(t_n, y_n)`` for finiteness itself (in a kernel).

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``.

        Returns
        -------
        bool
            True when the stepper may skip its own finiteness check of ``f`` (false
            here).
        """
        return False

    def lean(self, st, jac) -> bool:
        """Whether ``solve``'s Python-``f`` run may take the method's own loop
        (``python_loop``, where it has one): on the compiled history, not the numpy
        reference.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``.
        jac : callable or numpy.ndarray or None
            The Jacobian, if any (the methods' loops take every kind).

        Returns
        -------
        bool
            Whether the method's loop may run ``st``.
        """
        return isinstance(st.hist, (PeceHistory, SingleHistory))

    def work(self, st, jac) -> tuple:
        """The typed tuple ``W`` that :attr:`run` takes for stepper ``st``.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``.
        jac : callable or None
            The compiled Jacobian, or None.

        Returns
        -------
        tuple
            A named tuple of the stepper's history states and scratch arrays.
        """
        raise NotImplementedError

    def failure(self, status: int, t: float, n: int) -> Exception:
        """The error for a compiled step's ``status`` (>= 1) at step ``n`` (time ``t``).

        Parameters
        ----------
        status : int
            The status of the compiled loop: 1 a non-finite right-hand side, 2 and up
            the method's own failures.
        t : float
            Time of the step, in seconds.
        n : int
            Index of the step.

        Returns
        -------
        Exception
            The error to raise: here a :class:`~fomas.errors.DivergenceError` for any
            status.
        """
        return DivergenceError(f"`f` returned a non-finite value at step {n} (t = {t:.6g})")


class OneCallMethod(Method):
    """An explicit method on one history whose step, from Python, is one compiled call.

    :attr:`entry` is that call (a :class:`~fomas._jit.Bound`),
    ``entry(n, f, g, y_n, H, order, use_order, W, has_noise, x, S, y0, y, check)``, with
    ``W = entry_args(st)`` the method's own arguments; it checks ``f`` (with ``check``:
    the index of its first non-finite entry is returned, nothing done) and writes
    ``y_{n+1}`` into ``y``, else it returns -1.
    """

    entry: ClassVar[Any] = None

    def entry_args(self, st) -> tuple:
        """The method's own arguments ``W`` of :attr:`entry` for stepper ``st``.

        Parameters
        ----------
        st : fomas.fractional.Stepper
            The stepper, after ``init``.

        Returns
        -------
        tuple
            ``W``.
        """
        raise NotImplementedError

    def python_loop(self, st, rhs, n_total, save_every, out, k_out, jac=None):
        """:meth:`Stepper._run_python <fomas.fractional.Stepper._run_python>`: per step one
        call of ``rhs`` and one of :attr:`entry`, with :meth:`step`'s arithmetic in its
        order and everything that does not change hoisted out of the loop.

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
        W = self.entry_args(st)
        hist, d, shape = st.hist, st.yflat.size, st.shape
        H, y0, noisy, check, corr = hist.state, st.y0, st.has_noise, st.check, st.corr
        order = hist.order
        use = order is not None
        order = order if use else np.zeros(1, dtype=np.int64)  # typed, never read
        flat = len(shape) == 1
        t0, h = st.t0, st.h
        x, S = np.empty(d), np.empty(d)
        step = self.entry.resolve(0, x, x, x, H, order, use, W, noisy, x, S, y0, x, check)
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
                bad = step(n, fn, g, y, H, order, use, W, noisy, x, S, y0, y1, check)
                if bad >= 0:  # nothing was done: the correction's step did not begin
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
            if corr is not None:
                corr.hist.count = done
            st.n_rhs += calls
        return k_out
