"""The whole-run compiled loop, used by :func:`fomas.fractional.solve` when ``f`` is a numba
function: the right-hand side is then called from compiled code and a step costs about
a microsecond.

Each method (:mod:`fomas.fractional.methods`) has a ``run`` kernel,
``run(f, jac, L, W, n0, n1, y, fn, g, k_out) -> (status, step reached, rows saved)``: it
takes the fields of its work tuple ``W`` out once, then steps ``n0 .. n1 - 1`` with the
same kernels as the method's per-step path in Python
(:meth:`~fomas.fractional.methods.Method.step`), and ends each step with :func:`finish`
(here). ``L`` is the :class:`Loop`; ``g`` the block's noise rows (one row of zeros
without noise); ``fn`` is ``f(t_n0, y)`` on entry. Status codes: 0 ok; 1 a non-finite
right-hand side; 2 and up the method's own failures (see ``Method.failure``); a failure
is reported at step ``n + 1``. (Taking the fields out once matters: a tuple of arrays
passed or taken apart at every step costs microseconds of reference counting.)

``f`` and ``jac`` reach the loop as first-class functions of one signature
(:func:`first_class`), not as numba dispatchers: the loop's types are then structural,
so every method's loop is compiled once and cached on disk, and a new process compiles
only the user's ``f``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba as nb
import numpy as np
from numba import types

from fomas.fractional._kernels import first_nonfinite

try:  # numba's wrapper-address protocol (first-class functions)
    from numba.experimental.function_type import WrapperAddressProtocol, _get_wrapper_address
except ImportError:  # pragma: no cover - a numba without it: dispatchers, compiled per process
    WrapperAddressProtocol, _get_wrapper_address = object, None

__all__ = ["LOOP_JIT", "FirstClass", "Loop", "eval_rhs", "finish", "first_class"]

#: Options of the loops that take ``f`` as a first-class function (cached on disk).
LOOP_JIT = {"cache": True, "nogil": True, "error_model": "numpy", "no_cfunc_wrapper": True}


class FirstClass(WrapperAddressProtocol):
    """A numba function as a first-class function value of one signature ``sig``."""

    def __init__(self, fn: Any, sig: Any) -> None:
        self.fn, self.sig = fn, sig

    def __wrapper_address__(self) -> int:
        return _get_wrapper_address(self.fn, self.sig)

    def signature(self) -> Any:
        return self.sig


def first_class(fn: Any, *args: Any) -> Any:
    """``fn`` compiled for the argument types ``args``, as a :class:`FirstClass` value
    (``fn`` itself where numba lacks the protocol: the loops then compile per process)."""
    fn.compile(args)
    if _get_wrapper_address is None:  # pragma: no cover
        return fn
    return FirstClass(fn, fn.overloads[tuple(args)].signature)


def rhs_types(f: Any, y: np.ndarray) -> FirstClass:
    """The user's ``f(t, y)`` (``y`` of the state's shape) as a first-class function."""
    return first_class(f, types.float64, nb.typeof(y))


class Loop(NamedTuple):
    """What a whole run shares: ``shape`` of the state, ``t0``, ``h``, ``y0`` ``(d,)``,
    ``save_every``, the last step ``n_final``, the saved rows ``out`` ``(M, d)`` and the
    count of right-hand-side evaluations ``count`` ``(1,)``."""

    shape: tuple
    t0: float
    h: float
    y0: np.ndarray
    save_every: int
    n_final: int
    out: np.ndarray
    count: np.ndarray


@nb.njit(**LOOP_JIT)
def eval_rhs(f, t, y, L, out):
    """``out = f(t, y)`` (flattened); counts the call; the first non-finite index or -1."""
    L.count[0] += 1
    r = np.ascontiguousarray(f(t, y.reshape(L.shape))).reshape(out.size)
    out[:] = r
    return first_nonfinite(out)


@nb.njit(**LOOP_JIT)
def finish(f, L, n, y, fn, k_out):
    """After step ``n``: ``fn = f(t_{n+1}, y)``, the row saved when due: ``(status, rows)``."""
    if eval_rhs(f, L.t0 + (n + 1) * L.h, y, L, fn) >= 0:
        return 1, k_out
    if (n + 1) % L.save_every == 0 or n + 1 == L.n_final:
        L.out[k_out, :] = y
        k_out += 1
    return 0, k_out
