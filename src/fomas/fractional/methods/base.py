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

    Class attributes: ``name``; ``order`` (a description, see :meth:`declared_order`);
    ``rhs_per_step``; ``history`` (the sums it needs: ``"rect"``, ``"gl"`` or ``"pece"``,
    the rectangle and trapezoid sums of one ring); ``noise_history`` (additive noise
    enters through a rectangle history of its increments, as for the corrector methods,
    rather than beside ``F(t_n, y_n)``); ``start_kind`` (the start correction this method takes:
    ``"rect"``, ``"trap"`` or ``None``, see :mod:`fomas.fractional.start`).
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
        """The convergence order on smooth problems at order ``q``."""
        return float(cls.order)

    def make_history(self, groups, h, n_steps, strategy, window, tol, backend):
        """The history whose ``push`` gives this method's sums (:attr:`history`)."""
        kw = {"strategy": strategy, "window": window, "tol": tol}
        if self.history == "pece":
            cls = NumpyPeceHistory if backend == "numpy" else PeceHistory
            return cls(groups, h, n_steps, **kw)
        cls = NumpySingleHistory if backend == "numpy" else SingleHistory
        return cls(self.history, groups, h, n_steps, **kw)

    def step(self, st, rhs, f: np.ndarray, n: int, jac) -> np.ndarray:
        """``y_{n+1}`` (flattened, a new array) of stepper ``st`` with ``f = rhs(t_n, y_n)``."""
        raise NotImplementedError

    def checks_finite(self, st) -> bool:
        """Whether :meth:`step` checks ``f(t_n, y_n)`` for finiteness itself (in a kernel)."""
        return False

    def work(self, st, jac) -> tuple:
        """The typed tuple ``W`` that :attr:`run` takes for stepper ``st``."""
        raise NotImplementedError

    def failure(self, status: int, t: float, n: int) -> Exception:
        """The error for a compiled step's ``status`` (>= 1) at step ``n`` (time ``t``)."""
        return DivergenceError(f"`f` returned a non-finite value at step {n} (t = {t:.6g})")
