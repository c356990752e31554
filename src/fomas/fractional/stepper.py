r"""Steppers for Caputo systems ``D^q y = F(t, y)`` and the :func:`solve` driver.

The system is solved in its Volterra form

.. math:: y(t) = y_0 + \frac{1}{\Gamma(q)} \int_0^t (t-s)^{q-1} F(s, y(s))\, ds

on the uniform grid ``t_n = t_0 + n h``.

Stepper contract
----------------
``Stepper(method, q=..., h=..., n_steps=...)`` fixes the scheme; ``init(y0)`` sets the
initial state (any shape; leading axes are batches: realizations, agents);
``step(rhs)`` advances one step, from ``t_n`` to ``t_{n+1}``, and returns
``y_{n+1}``. ``rhs(t, y)`` must return an array shaped like ``y``; it is the
right-hand side *for this step*, so a closed loop computes its input from
:attr:`Stepper.y` between steps and hands in a right-hand side that holds it.
The optional ``fn`` argument of :meth:`Stepper.step` passes ``rhs(t_n, y_n)`` when the
caller already has it. Each method declares its ``order`` (on smooth problems) and
how many right-hand-side evaluations a step takes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from fomas._checks import broadcast, finite_array, fractional_order, one_of, positive_float
from fomas.errors import DivergenceError, InputError, SolverError
from fomas.fractional.history import Groups, SingleHistory
from fomas.fractional.methods import GL, METHODS, PECE, Method, Rect, Trap
from fomas.fractional.noise import BrownianIncrements
from fomas.fractional.reference import NumpySingleHistory
from fomas.fractional.start import StartCorrection

__all__ = ["GL", "METHODS", "PECE", "Rect", "Solution", "Stepper", "Trap", "solve"]

HistoryName = Literal["auto", "direct", "soe"]
StartName = Literal["auto", "lubich", "none"]
BackendName = Literal["auto", "numba", "numpy"]
RHS = Callable[[float, np.ndarray], Any]
JAC = Callable[[float, np.ndarray], Any] | np.ndarray  # or a constant Jacobian

AUTO_DIRECT_MAX_STEPS = 512  # "auto" history: the direct sum up to this many steps
#: Noise-history sums computed ahead per compiled call (see _noise_sum): at most this
#: many steps, and at most this many numbers a block (any size gives the same sums).
NOISE_BLOCK_STEPS, NOISE_BLOCK_NUMBERS = 256, 1 << 20


@dataclass
class Solution:
    """Result of :func:`solve`: ``t`` (shape ``(M,)``) and ``y`` (shape ``(M, *y0.shape)``).

    ``stats`` holds the method, its declared order, the history strategy, the number of
    steps and right-hand-side evaluations, the history's modes and memory.

    Parameters
    ----------
    t : numpy.ndarray, shape (M,)
        Times of the saved steps, in seconds (``t0`` first, ``t0 + t_end`` last).
    y : numpy.ndarray
        The state at those times, shape ``(M, *y0.shape)``; for a state of shape
        ``(n,)`` this is ``(n_steps + 1, n)`` when every step is saved.
    stats : dict, optional
        Keys ``"method"``, ``"order"`` (the method's order, as a description),
        ``"history"``, ``"window"``, ``"n_modes"``, ``"soe_max_rel_error"``,
        ``"history_nbytes"``, ``"n_steps"``, ``"h"`` (the step used, in seconds),
        ``"n_rhs"``, ``"compiled_loop"``, ``"backend"`` and ``"start"``. The partial
        solution of a :class:`~fomas.errors.DivergenceError` holds ``"n_steps"``,
        ``"h"`` and ``"diverged_at_step"`` only.

    Examples
    --------
    >>> import numpy as np
    >>> sol = solve(lambda t, y: -y, np.ones((2, 3)), 0.1, 0.01, 0.5, save_every=3)
    >>> sol.t.round(6).tolist(), sol.y.shape  # steps 0, 3, 6, 9 and the last one
    ([0.0, 0.03, 0.06, 0.09, 0.1], (5, 2, 3))
    >>> sol.stats["method"], sol.stats["n_steps"], sol.stats["history"]
    ('pece', 10, 'direct')
    """

    t: np.ndarray
    y: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)


def _resolve_method(method: str | type[Method] | Method) -> Method:
    if isinstance(method, Method):
        return method
    if isinstance(method, type) and issubclass(method, Method):
        return method()
    one_of("method", method, METHODS)
    return METHODS[method]()


class Stepper:
    """Advance a Caputo system one step at a time (see the module docstring).

    Parameters
    ----------
    method : str or type or Method, optional
        ``"pece"``, ``"rect"``, ``"gl"`` or the implicit ``"trap"`` (or a method class
        from ``fomas.fractional.METHODS``, or an instance such as ``Trap(tol=1e-10)``).
    q : float or array_like of float
        Order(s) in (0, 1]; a scalar or an array broadcastable to the state's shape
        (physical states of order ``q``, controller states of order 1).
    h : float
        Step size in seconds, > 0.
    n_steps : int
        Number of steps the stepper will be asked for (sizes the history), >= 1.
    history : {"auto", "direct", "soe"}, optional
        ``"direct"`` (exact sum, the reference), ``"soe"`` (sum-of-exponentials
        compression, O(1) memory per state) or ``"auto"`` (direct up to
        ``AUTO_DIRECT_MAX_STEPS`` = 512 steps, then soe).
    window : int, optional
        Number of most recent steps kept exactly by the ``"soe"`` history, >= 2.
    tol : float, optional
        Relative accuracy of the ``"soe"`` kernel approximation, in ``[1e-15, 1e-2)``.
    sigma : float or array_like of float, optional
        Additive noise intensity ``σ >= 0`` (scalar or broadcastable to the state); the
        term ``σ dW`` is discretized with ``dW/ds ≈ ΔW_n / h`` on each step and
        product-rectangle weights (Euler–Maruyama at ``q = 1``). Needs ``q > 1/2``
        wherever ``σ > 0``.
    backend : {"auto", "numba", "numpy"}, optional
        ``"numba"`` (compiled histories; ``"auto"``) or ``"numpy"`` (the readable
        O(N^2) reference; only ``history="direct"``).
    start : {"auto", "lubich", "none"}, optional
        ``"lubich"``: starting weights that make ``pece``, ``rect`` and ``trap`` exact
        for the ``t^{kq}`` terms of the solution at ``t = 0`` (see
        :mod:`fomas.fractional.start`); ``"none"``: the plain schemes; ``"auto"``:
        ``"lubich"`` for ``trap``, where it pays at every order tried, ``"none"`` for the
        explicit methods (their predictor keeps the start error near ``h^{2q}`` anyway).
    check : bool, optional
        Check every right-hand side for shape and finiteness.

    Attributes
    ----------
    n : int
        Index of the current step: the state is ``y_n`` at ``t_n = t0 + n h``.
    n_rhs : int
        Right-hand-side evaluations so far.
    shape : tuple of int
        Shape of the state (set by :meth:`init`).

    Raises
    ------
    fomas.errors.InputError
        If an option is outside what is allowed (an unknown method, history, backend or
        start; ``q`` outside (0, 1]; ``h``, ``n_steps``, ``window``, ``tol`` or
        ``sigma`` out of range; ``start="lubich"`` for ``"gl"``; ``history="soe"`` with
        ``backend="numpy"``).

    See Also
    --------
    solve : a whole run.

    Examples
    --------
    >>> import numpy as np
    >>> st = Stepper("pece", q=0.8, h=0.01, n_steps=100).init(np.ones(2))
    >>> for _ in range(100):
    ...     y = st.step(lambda t, y: -y)
    >>> round(st.t, 12), y.shape
    (1.0, (2,))

    A closed loop computes its input from :attr:`y` between steps:

    >>> st = Stepper("rect", q=[0.5, 1.0], h=0.1, n_steps=2).init([1.0, 2.0])
    >>> u = -st.y  # the input, held over the step
    >>> st.step(lambda t, y: u)
    array([0.64317518, 1.8       ])
    """

    def __init__(
        self,
        method: str | type[Method] | Method = "pece",
        *,
        q: Any,
        h: float,
        n_steps: int,
        history: HistoryName = "auto",
        window: int = 32,
        tol: float = 1e-12,
        sigma: Any = 0.0,
        backend: BackendName = "auto",
        start: StartName = "auto",
        check: bool = True,
    ):
        self.method = _resolve_method(method)
        self._q_in = fractional_order("q", q)
        self.h = positive_float("h", h)
        if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer) or n_steps < 1:
            raise InputError(f"`n_steps` must be an integer >= 1, got {n_steps!r}")
        self.n_steps = int(n_steps)
        one_of("history", history, ("auto", "direct", "soe"))
        one_of("backend", backend, ("auto", "numba", "numpy"))
        one_of("start", start, ("auto", "lubich", "none"))
        if start == "lubich" and self.method.start_kind is None:
            takes = [k for k, m in METHODS.items() if m.start_kind is not None]
            raise InputError(
                f"`start` = 'lubich' is available for methods {', '.join(map(repr, takes))}, "
                f"not {self.method.name!r}"
            )
        if start == "auto":  # the implicit trapezoid gains at every q < 1 (measured)
            start = "lubich" if self.method.name == "trap" else "none"
        self.start_name = start
        if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 2:
            raise InputError(f"`window` must be an integer >= 2, got {window!r}")
        tol = positive_float("tol", tol)
        if not 1e-15 <= tol < 1e-2:
            raise InputError(f"`tol` must be in [1e-15, 1e-2), got {tol!r}")
        self.backend = "numba" if backend == "auto" else backend
        if history == "auto":
            history = "direct" if self.n_steps <= AUTO_DIRECT_MAX_STEPS else "soe"
        if self.backend == "numpy" and history == "soe":
            raise InputError(
                "`history` = 'soe' needs the compiled backend; the numpy backend is the "
                "direct reference: use history='direct' or backend='numba'"
            )
        self.history_name = history
        self.window = int(window)
        self.tol = tol
        self._sigma_in = finite_array("sigma", sigma)
        if np.any(self._sigma_in < 0):
            raise InputError(f"`sigma` must be >= 0, got {self._sigma_in}")
        self.check = bool(check)
        self.hist = None

    # -- set-up -----------------------------------------------------------------
    def init(
        self,
        y0: Any,
        t0: float = 0.0,
        rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
    ) -> Stepper:
        """Set the initial state ``y0`` at time ``t0`` and reset the history.

        ``rng`` draws the Brownian increments (needed when ``sigma > 0``): one
        ``Generator``, or one per index of the leading (realization) axis.

        Parameters
        ----------
        y0 : array_like of float
            Initial state, any non-empty shape (a scalar becomes shape ``(1,)``); leading
            axes are batches (realizations, agents), for example ``(n,)`` or
            ``(n_realizations, n)``.
        t0 : float, optional
            Initial time in seconds.
        rng : numpy.random.Generator or sequence of numpy.random.Generator, optional
            Source of the Brownian increments; required when ``sigma > 0``.

        Returns
        -------
        Stepper
            The stepper itself, at step 0.

        Raises
        ------
        fomas.errors.InputError
            If ``y0`` or ``t0`` is not finite, ``y0`` is empty, ``q`` or ``sigma`` does
            not broadcast to ``y0``'s shape, ``sigma > 0`` where ``q <= 1/2``, or
            ``rng`` is missing (or does not match the leading axis) with noise.

        Examples
        --------
        >>> import numpy as np
        >>> st = Stepper("pece", q=0.5, h=0.1, n_steps=5).init(np.zeros((2, 3)), t0=1.0)
        >>> st.n, st.t, st.y.shape
        (0, 1.0, (2, 3))
        """
        y0 = finite_array("y0", y0)
        if y0.ndim == 0:
            y0 = y0.reshape(1)
        if y0.size == 0:
            raise InputError(
                f"`y0` must hold at least one value, got an empty array of shape {y0.shape}"
            )
        self.shape = y0.shape
        self.t0 = float(finite_array("t0", t0))
        q = np.ascontiguousarray(
            fractional_order("q", self._q_in, self.shape), dtype=float
        ).reshape(-1)
        sigma = np.ascontiguousarray(
            broadcast("sigma", self._sigma_in, self.shape), dtype=float
        ).reshape(-1)
        noisy = sigma > 0
        if np.any(noisy & (q <= 0.5)):
            i = int(np.flatnonzero(noisy & (q <= 0.5))[0])
            raise InputError(
                f"`sigma` > 0 needs q > 1/2 (the stochastic convolution has infinite "
                f"variance for q <= 1/2), got q = {q[i]:g} with sigma = {sigma[i]:g} at "
                f"state index {tuple(int(j) for j in np.unravel_index(i, self.shape))}"
            )
        self.q = q
        self.groups = Groups.from_orders(q)
        self.y0 = y0.reshape(-1).copy()
        self.yflat = self.y0.copy()
        self.n = 0
        self.n_rhs = 0
        m = self.method
        self.hist = m.make_history(
            self.groups,
            self.h,
            self.n_steps,
            self.history_name,
            self.window,
            self.tol,
            self.backend,
        )
        if self.backend == "numba":
            self.hist.set_order(_grouped_order(self.groups.group))
        self.has_noise = bool(np.any(noisy))
        self.noise = None
        self.noise_hist = None
        self._nz_block = np.zeros((0, self.yflat.size))
        self._nz_pos = 0
        self._nz_next = None  # the next block of noise sums, being computed (a Future)
        if self.has_noise:
            if rng is None:
                raise InputError("`rng` is required when `sigma` > 0: pass a numpy Generator")
            self.noise = BrownianIncrements(rng, self.shape)
            self.g_scale = sigma / math.sqrt(self.h)  # σ ΔW/h = σ ξ / sqrt(h)
            if m.noise_history:
                kw = {"strategy": self.history_name, "window": self.window, "tol": self.tol}
                if self.backend == "numpy":
                    self.noise_hist = NumpySingleHistory(
                        "rect", self.groups, self.h, self.n_steps, **kw
                    )
                else:
                    groups, silent = _noise_groups(q, noisy)
                    self.noise_hist = SingleHistory(
                        "rect", groups, self.h, self.n_steps, silent=silent, **kw
                    )
                    self.noise_hist.set_order(_grouped_order(groups.group))
        self.hq = self.h**q
        self.corr = None
        use = self.start_name == "lubich"
        if use:
            corr = StartCorrection(
                m.start_kind, self.groups, self.h, self.n_steps, self.hist.strategy, self.window,
                self.tol,
            )  # fmt: skip
            if corr.active:
                self.corr = corr
        d = self.yflat.size
        self.corr_state = self.corr.state if self.corr else StartCorrection.placeholder(d)
        self._kernel_checks = m.checks_finite(self)
        return self

    # -- state --------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Current time ``t_n``."""
        return self.t0 + self.n * self.h

    @property
    def y(self) -> np.ndarray:
        """Current state ``y_n`` (a view; copy it to keep it)."""
        return self.yflat.reshape(self.shape)

    @property
    def history_nbytes(self) -> int:
        """Memory held by the history (nodes and modes), in bytes."""
        total = self.hist.nbytes
        if self.noise_hist is not None:
            total += self.noise_hist.nbytes
        return int(total)

    def _eval(
        self, rhs: RHS, t: float, yflat: np.ndarray, n: int, finite: bool = True
    ) -> np.ndarray:
        """``rhs(t, y)`` flattened, checked (with :attr:`check`) for type and shape, and for
        finiteness unless ``finite`` is false (the caller's kernel checks it)."""
        self.n_rhs += 1
        out = self._as_rhs(rhs(t, yflat.reshape(self.shape)), t, n)
        if finite and self.check and not np.isfinite(out).all():
            raise self._nonfinite(out, int(np.flatnonzero(~np.isfinite(out))[0]), n)
        return out

    def _as_rhs(self, out: Any, t: float, n: int) -> np.ndarray:
        """What ``rhs`` returned at step ``n`` as a flat float array, its type and (with
        :attr:`check`) its shape checked."""
        try:
            out = np.asarray(out, dtype=float)
        except (TypeError, ValueError) as exc:
            raise SolverError(
                f"`f` returned {type(out).__name__} {_short(out)} at step {n} (t = {t:.6g}), "
                f"not an array of numbers of the state's shape {self.shape} ({exc})"
            ) from None
        if self.check and out.shape != self.shape:
            raise SolverError(
                f"`f` returned an array of shape {out.shape} at step {n} (t = {t:.6g}); "
                f"it must return the state's shape {self.shape}"
            )
        return out.reshape(-1)

    def _nonfinite(self, out: np.ndarray, i: int, n: int) -> DivergenceError:
        """The error for the non-finite entry ``i`` of a right-hand side at step ``n``."""
        t = self.t0 + n * self.h
        return DivergenceError(
            f"`f` returned a non-finite value ({out[i]}) at step {n} (t = {t:.6g}), "
            f"state index {tuple(int(j) for j in np.unravel_index(i, self.shape))}"
        )

    def _draw(self) -> np.ndarray:
        return self.g_scale * self.noise.next()

    def _noise_sum(self) -> np.ndarray:
        """The noise history's sum for this step (PECE, trap).

        The increments do not depend on the state, so the compiled history takes them
        a block of steps at a time (:meth:`SingleHistory.push_block`, same bits as one
        push per step) and the steps are served from the block.
        """
        if not isinstance(self.noise_hist, SingleHistory):
            return self.noise_hist.push(self._draw())
        block, pos = self.noise_block()
        self._nz_pos += 1
        return block[pos]

    def noise_block(self) -> tuple[np.ndarray, int]:
        """The pending block of noise sums and the row of step ``n`` (computed if need be).

        A caller that takes ``k`` rows at once (the engine's compiled block) adds ``k``
        to ``_nz_pos`` itself; rows are computed ahead exactly as :meth:`_noise_sum`
        computes them, so the sums are the same whoever takes them.

        Returns
        -------
        block : numpy.ndarray, shape (rows, D)
            The noise history's sums of the pending steps, one row each.
        pos : int
            The row of step ``n``.
        """
        if self._nz_pos >= self._nz_block.shape[0]:
            if self._nz_next is not None:
                nxt, self._nz_next = self._nz_next, None
                self._nz_block = nxt.result()
            else:
                self._nz_block = self._noise_rows(self.n)
            self._nz_pos = 0
        return self._nz_block, self._nz_pos

    def _noise_rows(self, n: int) -> np.ndarray:
        """The noise history's sums of the block of steps from ``n``: the next draws,
        pushed (the draws and the history are used by nothing else)."""
        D = self.yflat.size
        B = max(1, min(NOISE_BLOCK_STEPS, NOISE_BLOCK_NUMBERS // D, self.n_steps - n))
        G = self.g_scale * self.noise.take(B)
        return self.noise_hist.push_block(G)

    def prefetch_noise(self, pool: Any) -> None:
        """Start computing the block of noise sums after the pending one in ``pool``
        (a ``concurrent.futures`` executor of one thread), unless it is started already
        or there is none.

        The draws and the noise history release the GIL, so a caller that runs the
        pending block's steps meanwhile (the engine's compiled blocks) has the next
        block at no cost on a free core. The blocks are computed in the same order,
        with the same draws, so the sums have the same bits.

        Parameters
        ----------
        pool : concurrent.futures.Executor
            Where the block is computed (one worker thread: the blocks must follow
            each other).
        """
        if not self.has_noise or self._nz_next is not None:
            return
        n_next = self.n + self._nz_block.shape[0] - self._nz_pos
        if self._nz_block.shape[0] == 0 or n_next >= self.n_steps:
            return
        self._nz_next = pool.submit(self._noise_rows, n_next)

    def drop_prefetch(self) -> None:
        """Wait for the block of noise sums being computed, if any, and forget it (a run
        that ends early: its draws are not used)."""
        if self._nz_next is not None:
            nxt, self._nz_next = self._nz_next, None
            nxt.exception()  # waits; an error there means nothing for an ended run

    # -- stepping -----------------------------------------------------------------
    def step(self, rhs: RHS, fn: np.ndarray | None = None, jac: JAC | None = None) -> np.ndarray:
        """Advance from ``t_n`` to ``t_{n+1}``; return ``y_{n+1}`` (state shape).

        ``fn`` may pass ``rhs(t_n, y_n)`` when the caller has already evaluated it.
        ``jac(t, y)`` (or a constant array), used by the implicit method ``"trap"``
        only, returns ``∂rhs/∂y``: a ``(D, D)`` array over the flattened state
        (``D = y.size``), blocks of shape ``(*y.shape, y.shape[-1])`` when only the
        entries along the last axis are coupled (agents or realizations along the
        leading axes), or an array shaped like ``y`` when every entry is uncoupled (a
        diagonal Jacobian).

        Parameters
        ----------
        rhs : callable
            ``rhs(t, y)`` with ``t`` in seconds and ``y`` of the state's shape; returns
            an array of that shape. It is the right-hand side for this step only.
        fn : array_like of float, optional
            ``rhs(t_n, y_n)``, when the caller has it (``D`` entries, any shape).
        jac : callable or array_like of float, optional
            The Jacobian ``∂rhs/∂y`` (see above), for ``"trap"``.

        Returns
        -------
        numpy.ndarray
            ``y_{n+1}``, of the state's shape.

        Raises
        ------
        fomas.errors.SolverError
            If :meth:`init` was not called, the ``n_steps`` steps are used up, ``fn``
            has the wrong size, ``rhs`` returns something that is not an array of the
            state's shape (with ``check``), or the implicit step fails.
        fomas.errors.DivergenceError
            If ``rhs`` returns a non-finite value.

        Examples
        --------
        >>> import numpy as np
        >>> st = Stepper("rect", q=1.0, h=0.1, n_steps=2).init(np.ones(2))
        >>> st.step(lambda t, y: -y)  # forward Euler at q = 1
        array([0.9, 0.9])
        >>> st.step(lambda t, y: -y, fn=-st.y), round(st.t, 12)
        (array([0.81, 0.81]), 0.2)
        """
        if self.hist is None:
            raise SolverError("call `init(y0)` before `step`")
        n = self.n
        if n >= self.n_steps:
            raise SolverError(f"the stepper was sized for `n_steps` = {self.n_steps} steps")
        t = self.t
        if fn is None:
            f = self._eval(rhs, t, self.yflat, n, finite=not self._kernel_checks)
        else:
            f = np.asarray(fn, dtype=float).reshape(-1)
            if f.size != self.yflat.size:
                raise SolverError(f"`fn` has {f.size} entries, the state has {self.yflat.size}")
        if self.corr is not None:
            self.corr.begin(n, f)
        y = self.method.step(self, rhs, f, n, jac)
        self.yflat = y
        self.n = n + 1
        return y.reshape(self.shape)

    # -- whole runs ---------------------------------------------------------------
    def _run_python(
        self, f, n_total: int, save_every: int, out: np.ndarray, k_out: int, jac=None
    ) -> int:
        """Advance ``n_total`` steps with a Python ``f``, saving every ``save_every``-th
        state (and the last) into ``out`` from row ``k_out``; return the next row.

        The method's own loop where it has one and may take it (:meth:`PECE.python_loop`,
        :meth:`Trap.python_loop`, :meth:`Rect.python_loop`, :meth:`GL.python_loop`),
        else one :meth:`step` at a time. :attr:`_rows` follows the rows written, so that a
        failure mid-run knows what was saved.
        """
        self._rows = k_out
        loop = getattr(self.method, "python_loop", None)
        if loop is not None and self.method.lean(self, jac):
            return loop(self, f, n_total, save_every, out, k_out, jac)
        n_end = self.n + n_total
        for n in range(self.n, n_end):
            self.step(f, jac=jac)
            if (n + 1) % save_every == 0 or n + 1 == n_end:
                out[k_out] = self.yflat
                k_out += 1
                self._rows = k_out
        return k_out

    # -- whole runs in compiled code ---------------------------------------------
    def _run_compiled(
        self, f, n_total: int, save_every: int, out: np.ndarray, k_out: int, jac=None
    ) -> int:
        """Advance ``n_total`` steps with a numba ``f`` entirely in compiled code."""
        from fomas.fractional._drivers import Loop, eval_rhs, rhs_types

        self.hist.natural()  # the whole-run loop addresses the states in their own order
        if self.noise_hist is not None:
            self.noise_hist.natural()
        if self._nz_pos < self._nz_block.shape[0]:  # pragma: no cover - solve() never mixes
            raise SolverError("a block of noise sums is pending: finish it with `step`")
        m = self.method
        n_final = self.n + n_total
        L = Loop(self.shape, self.t0, self.h, self.y0, save_every, n_final, out, np.zeros(1, int))
        fn = np.empty(self.yflat.size)
        y = self.yflat.copy()
        F = rhs_types(f, self.y)
        J = F if jac is None else rhs_types(jac, self.y)
        if eval_rhs(F, self.t, y, L, fn) >= 0:
            self.n_rhs += 1
            raise m.failure(1, self.t, self.n)
        W = m.work(self, jac)
        block = self.noise.block if self.has_noise else n_total
        no_noise = np.zeros((1, y.size))
        try:
            while self.n < n_final:
                n0, n1 = self.n, min(n_final, self.n + block)
                g = self.g_scale * self.noise.take(n1 - n0) if self.has_noise else no_noise
                st, n_at, k_out = type(m).run(F, J, L, W, n0, n1, y, fn, g, k_out)
                self.n = n_at
                for hist in (self.hist, self.noise_hist, self.corr and self.corr.hist):
                    if hist is not None:
                        hist.count = n_at
                if st != 0:
                    raise m.failure(st, self.t, n_at)
        finally:
            self.yflat = y
            self.n_rhs += int(L.count[0])
        return k_out


def _short(x: Any) -> str:
    text = repr(x)
    return text if len(text) <= 60 else text[:57] + "..."


GROUPED_MIN_STATES = 256  # from this many states, interleaved orders are regrouped


def _grouped_order(group: np.ndarray) -> np.ndarray | None:
    """A stable order that makes the states of each group contiguous, when they are not.

    A batch of realizations repeats the per-realization layout (orders interleave:
    ``q, q, 1, q, q, 1, ...``); regrouped, the kernels' state loops run long.
    """
    if group.size < GROUPED_MIN_STATES:
        return None
    runs = 1 + int(np.count_nonzero(group[1:] != group[:-1]))
    if runs <= int(np.unique(group).size):
        return None
    return np.argsort(group, kind="stable")


def _noise_groups(q: np.ndarray, noisy: np.ndarray) -> tuple[Groups, np.ndarray | None]:
    """Groups of the noise history: the noisy states by order, the noise-free ones apart.

    The noise-free states' increments are zero, so their group (``silent``) needs no
    modes and no weights; the noisy states' sums are those of the plain grouping.
    """
    if noisy.all():
        return Groups.from_orders(q), None
    qs, inv = np.unique(q[noisy], return_inverse=True)
    group = np.full(q.size, qs.size, dtype=np.int64)
    group[noisy] = inv.ravel()
    silent = np.zeros(qs.size + 1, dtype=bool)
    silent[-1] = True
    return Groups(np.append(qs, 1.0), group), silent


def _is_numba_function(f: Any) -> bool:
    try:
        from numba.extending import is_jitted
    except ImportError:  # pragma: no cover
        return False
    return bool(is_jitted(f))


def solve(
    f: RHS,
    y0: Any,
    t_end: float,
    h: float,
    q: Any,
    *,
    method: str = "pece",
    history: HistoryName = "auto",
    window: int = 32,
    tol: float = 1e-12,
    sigma: Any = 0.0,
    rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
    t0: float = 0.0,
    save_every: int = 1,
    backend: BackendName = "auto",
    start: StartName = "auto",
    check: bool = True,
    jac: JAC | None = None,
) -> Solution:
    """Solve ``D^q y = f(t, y)``, ``y(t0) = y0``, on ``[t0, t0 + t_end]``.

    Parameters
    ----------
    f : callable
        ``f(t, y)`` (``t`` in seconds) returns an array shaped like ``y``. If ``f`` is a
        numba-compiled function (``@numba.njit``), the whole run is done in compiled
        code.
    y0 : array_like of float
        Initial state, any shape, for example ``(n,)``; leading axes are batches
        (realizations, agents) and are advanced together, without a Python loop over
        them.
    t_end : float
        Length of the interval in seconds, > 0.
    h : float
        The largest step in seconds, > 0: the run takes ``N = ceil(t_end / h)`` steps of
        ``t_end / N``.
    q : float or array_like of float
        Order(s) in (0, 1], a scalar or an array broadcastable to ``y0``'s shape.
    method : str or type or Method, optional
        ``"pece"``, ``"rect"``, ``"gl"`` or ``"trap"``, or a method class or instance;
        see :class:`Stepper`.
    history : {"auto", "direct", "soe"}, optional
        Memory strategy; see :class:`Stepper`.
    window : int, optional
        Steps kept exactly by the ``"soe"`` history; see :class:`Stepper`.
    tol : float, optional
        Relative accuracy of the ``"soe"`` kernel; see :class:`Stepper`.
    sigma : float or array_like of float, optional
        Additive noise intensity, >= 0; see :class:`Stepper`.
    rng : numpy.random.Generator or sequence of numpy.random.Generator, optional
        ``numpy.random.Generator`` (or one per realization along the leading axis) for
        the Brownian increments; required when ``sigma > 0``.
    t0 : float, optional
        Initial time in seconds: the run covers ``[t0, t0 + t_end]``.
    save_every : int, optional
        Keep every ``save_every``-th step (and the last one), >= 1.
    backend : {"auto", "numba", "numpy"}, optional
        Compiled histories or the numpy reference; see :class:`Stepper`.
    start : {"auto", "lubich", "none"}, optional
        Start correction; see :class:`Stepper`.
    check : bool, optional
        Check every right-hand side for shape and finiteness.
    jac : callable or array_like of float, optional
        ``jac(t, y) = ∂f/∂y`` for the implicit method ``"trap"`` (Newton's method);
        see :meth:`Stepper.step` for its shapes. Without it ``"trap"`` iterates to a
        fixed point, which fails on stiff problems.

    Returns
    -------
    Solution
        ``t`` of shape ``(M,)`` and ``y`` of shape ``(M, *y0.shape)``; ``M = N + 1``
        with ``save_every = 1`` (so ``(n_steps + 1, n)`` for a state of shape ``(n,)``).

    Raises
    ------
    fomas.errors.InputError
        If an argument is outside what is allowed (see :class:`Stepper`), ``f`` is not
        callable, or ``save_every`` is not an integer >= 1.
    fomas.errors.DivergenceError
        When ``f`` returns a non-finite value; its ``solution`` holds the saved steps
        before the blow-up.
    fomas.errors.SolverError
        When ``f`` returns something that is not an array of numbers of ``y0``'s shape,
        or an implicit step fails.

    See Also
    --------
    Stepper : one step at a time, for closed loops.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.fractional import solve
    >>> from fomas.testing import mittag_leffler
    >>> sol = solve(lambda t, y: -y, np.array([1.0]), 1.0, 1e-3, 0.5)
    >>> bool(abs(sol.y[-1, 0] - mittag_leffler(-1.0, 0.5)) < 1e-4)
    True
    """
    t_end = positive_float("t_end", t_end)
    h = positive_float("h", h)
    if not callable(f):
        raise InputError(f"`f` must be callable as f(t, y), got {type(f).__name__}")
    if isinstance(save_every, bool) or not isinstance(save_every, int) or save_every < 1:
        raise InputError(f"`save_every` must be an integer >= 1, got {save_every!r}")
    n_steps = max(1, math.ceil(t_end / h - 1e-9))
    h_used = t_end / n_steps
    st = Stepper(
        method,
        q=q,
        h=h_used,
        n_steps=n_steps,
        history=history,
        window=window,
        tol=tol,
        sigma=sigma,
        backend=backend,
        start=start,
        check=check,
    )
    st.init(y0, t0=t0, rng=rng)
    idx = np.arange(0, n_steps + 1, save_every)
    if idx[-1] != n_steps:
        idx = np.append(idx, n_steps)
    out = np.empty((idx.size, st.yflat.size))
    out[0] = st.y0
    compiled = _is_numba_function(f) and st.backend == "numba"
    compiled = compiled and (jac is None or _is_numba_function(jac))
    k = 1
    try:
        if compiled:
            if isinstance(st.method, Trap) and st.method.substeps_first(st):
                st.step(f, jac=jac)  # the substepped first step runs in Python
                if save_every == 1 or n_steps == 1:
                    out[k] = st.yflat
                    k += 1
            if st.n < n_steps:
                k = st._run_compiled(f, n_steps - st.n, save_every, out, k, jac=jac)
            assert k == idx.size
        else:
            k = st._run_python(f, n_steps, save_every, out, k, jac=jac)
    except DivergenceError as exc:
        # keep the saved steps before the blow-up: the Python loop has written
        # ``_rows`` rows, the compiled loop every saved step before the one that failed
        kept = max(1, int(np.searchsorted(idx, st.n, side="left"))) if compiled else st._rows
        exc.solution = Solution(
            t=st.t0 + idx[:kept] * h_used,
            y=out[:kept].reshape((kept, *st.shape)).copy(),
            stats={"n_steps": n_steps, "h": h_used, "diverged_at_step": int(st.n)},
        )
        raise
    stats = {
        "method": st.method.name,
        "order": st.method.order,
        "history": st.hist.strategy,
        "window": st.hist.window,
        "n_modes": int(st.hist.n_modes.max(initial=0)),
        "soe_max_rel_error": float(st.hist.soe_error),
        "history_nbytes": st.history_nbytes,
        "n_steps": n_steps,
        "h": h_used,
        "n_rhs": st.n_rhs,
        "compiled_loop": compiled,
        "backend": st.backend,
        "start": "lubich" if st.corr is not None else "none",
    }
    return Solution(t=st.t0 + idx * h_used, y=out.reshape((idx.size, *st.shape)), stats=stats)
