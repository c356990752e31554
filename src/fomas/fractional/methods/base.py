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
from fomas.fractional.history import PeceHistory, SingleHistory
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
