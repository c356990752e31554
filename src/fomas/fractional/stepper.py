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
from typing import Any, ClassVar, Literal

import numpy as np

from fomas._checks import broadcast, finite_array, fractional_order, one_of, positive_float
from fomas.errors import DivergenceError, InputError, SolverError
from fomas.fractional._kernels import pece_correct, pece_predict
from fomas.fractional.history import Groups, PeceHistory, SingleHistory
from fomas.fractional.noise import BrownianIncrements
from fomas.fractional.reference import NumpyPeceHistory, NumpySingleHistory
from fomas.fractional.start import START_ITERATIONS, StartCorrection, corr_add

__all__ = ["GL", "METHODS", "PECE", "Rect", "Solution", "Stepper", "Trap", "solve"]

HistoryName = Literal["auto", "direct", "soe"]
StartName = Literal["auto", "lubich", "none"]
BackendName = Literal["auto", "numba", "numpy"]
RHS = Callable[[float, np.ndarray], Any]
JAC = Callable[[float, np.ndarray], Any] | np.ndarray  # or a constant Jacobian

AUTO_DIRECT_MAX_STEPS = 512  # "auto" history: the direct sum up to this many steps
NOISE_BLOCK_STEPS = 64  # noise-history sums computed ahead per compiled call (see _noise_sum)


class _Method:
    """A time-stepping scheme. Concrete methods are final; wrap instead of subclassing."""

    name: ClassVar[str]
    order: ClassVar[str]  # description; see declared_order(q)
    rhs_per_step: ClassVar[int]
    strong_order: ClassVar[str] = "q - 1/2 (additive noise)"

    @staticmethod
    def declared_order(q: float) -> float:
        raise NotImplementedError

    def make_history(self, groups, h, n_steps, strategy, window, tol, backend):
        raise NotImplementedError


class Rect(_Method):
    """Product-integration explicit rectangle rule (fractional forward Euler), order 1."""

    name = "rect"
    order = "1"
    rhs_per_step = 1

    @staticmethod
    def declared_order(q: float) -> float:
        return 1.0

    def make_history(self, groups, h, n_steps, strategy, window, tol, backend):
        cls = NumpySingleHistory if backend == "numpy" else SingleHistory
        return cls("rect", groups, h, n_steps, strategy=strategy, window=window, tol=tol)


class PECE(_Method):
    """Adams–Bashforth–Moulton predictor–corrector of Diethelm, Ford and Freed.

    Rectangle predictor, product-trapezoid corrector, one correction (PECE); order
    ``min(2, 1 + q)`` when ``D^q y`` is smooth.
    """

    name = "pece"
    order = "min(2, 1 + q)"
    rhs_per_step = 2

    @staticmethod
    def declared_order(q: float) -> float:
        return min(2.0, 1.0 + q)

    def make_history(self, groups, h, n_steps, strategy, window, tol, backend):
        cls = NumpyPeceHistory if backend == "numpy" else PeceHistory
        return cls(groups, h, n_steps, strategy=strategy, window=window, tol=tol)


class GL(_Method):
    """Explicit Grünwald–Letnikov scheme for ``D^q (y - y_0) = F(t, y)``, order 1.

    ``y_{n+1} = y_0 + h^q F(t_n, y_n) - Σ_{j=1}^{n+1} w_j (y_{n+1-j} - y_0)``, with
    ``w_j = (-1)^j binom(q, j)``. At ``q = 1`` it is the forward Euler method. Additive
    noise enters as ``σ ΔW_n / h`` beside ``F(t_n, y_n)`` (Euler–Maruyama at ``q = 1``).
    """

    name = "gl"
    order = "1"
    rhs_per_step = 1

    @staticmethod
    def declared_order(q: float) -> float:
        return 1.0

    def make_history(self, groups, h, n_steps, strategy, window, tol, backend):
        cls = NumpySingleHistory if backend == "numpy" else SingleHistory
        return cls("gl", groups, h, n_steps, strategy=strategy, window=window, tol=tol)


class Trap(_Method):
    r"""Implicit product-trapezoid rule (fractional Adams–Moulton), order 2 on smooth ``F``.

    Step ``n + 1`` solves ``y = y_0 + T_n + c\,F(t_{n+1}, y)`` (``T_n``: the trapezoid
    sum over the known nodes, ``c = h^q / Γ(q + 2)``) by Newton's method with the
    Jacobian ``jac(t, y) = ∂F/∂y`` when the caller gives one, by fixed-point iteration
    otherwise, starting from the rectangle predictor. Use it for stiff closed loops
    (large gains), where the explicit methods need tiny steps to stay stable.

    Parameters
    ----------
    tol
        Stop when ``max |Δy| <= tol · (1 + max |y|)``.
    max_iter
        Iterations allowed per step before a :class:`~fomas.errors.SolverError`.
    start_substeps
        With the start correction on (and no noise), the first step is taken on this
        many substeps of the same corrected rule, so that its error does not dominate
        the run (see :meth:`Stepper._first_step_substeps`); 1 turns this off.
    """

    name = "trap"
    order = "2"
    rhs_per_step = 3  # about: the step's own F, the iterate and the converged check

    def __init__(self, tol: float = 1e-12, max_iter: int = 50, start_substeps: int = 16):
        self.tol = positive_float("tol", tol)
        for name, v in (("max_iter", max_iter), ("start_substeps", start_substeps)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"`{name}` must be an integer >= 1, got {v!r}")
        self.max_iter = int(max_iter)
        self.start_substeps = int(start_substeps)

    @staticmethod
    def declared_order(q: float) -> float:
        return 2.0

    def make_history(self, groups, h, n_steps, strategy, window, tol, backend):
        cls = NumpyPeceHistory if backend == "numpy" else PeceHistory
        return cls(groups, h, n_steps, strategy=strategy, window=window, tol=tol)


METHODS: dict[str, type[_Method]] = {"pece": PECE, "rect": Rect, "gl": GL, "trap": Trap}


@dataclass
class Solution:
    """Result of :func:`solve`: ``t`` (shape ``(M,)``) and ``y`` (shape ``(M, *y0.shape)``).

    ``stats`` holds the method, its declared order, the history strategy, the number of
    steps and right-hand-side evaluations, the history's modes and memory.
    """

    t: np.ndarray
    y: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)


def _resolve_method(method: str | type[_Method] | _Method) -> _Method:
    if isinstance(method, _Method):
        return method
    if isinstance(method, type) and issubclass(method, _Method):
        return method()
    one_of("method", method, METHODS)
    return METHODS[method]()


class Stepper:
    """Advance a Caputo system one step at a time (see the module docstring).

    Parameters
    ----------
    method
        ``"pece"``, ``"rect"``, ``"gl"`` or the implicit ``"trap"`` (or a method class
        from :data:`METHODS`, or an instance such as ``Trap(tol=1e-10)``).
    q
        Order(s) in (0, 1]; a scalar or an array broadcastable to the state's shape
        (physical states of order ``q``, controller states of order 1).
    h
        Step size > 0.
    n_steps
        Number of steps the stepper will be asked for (sizes the history).
    history
        ``"direct"`` (exact sum, the reference), ``"soe"`` (sum-of-exponentials
        compression, O(1) memory per state) or ``"auto"`` (direct up to
        ``AUTO_DIRECT_MAX_STEPS`` steps, then soe).
    window
        Number of most recent steps kept exactly by the ``"soe"`` history.
    tol
        Relative accuracy of the ``"soe"`` kernel approximation.
    sigma
        Additive noise intensity ``σ`` (scalar or broadcastable to the state); the
        term ``σ dW`` is discretized with ``dW/ds ≈ ΔW_n / h`` on each step and
        product-rectangle weights (Euler–Maruyama at ``q = 1``). Needs ``q > 1/2``
        wherever ``σ > 0``.
    backend
        ``"numba"`` (compiled histories; ``"auto"``) or ``"numpy"`` (the readable
        O(N^2) reference; only ``history="direct"``).
    start
        ``"lubich"``: starting weights that make ``pece``, ``rect`` and ``trap`` exact
        for the ``t^{kq}`` terms of the solution at ``t = 0`` (see
        :mod:`fomas.fractional.start`); ``"none"``: the plain schemes; ``"auto"``:
        ``"lubich"`` for ``trap``, where it pays at every order tried, ``"none"`` for the
        explicit methods (their predictor keeps the start error near ``h^{2q}`` anyway).
        With ``"lubich"`` a numba ``f`` runs ``pece`` and ``rect`` through the per-step
        loop.
    check
        Check every right-hand side for shape and finiteness.

    Examples
    --------
    >>> import numpy as np
    >>> st = Stepper("pece", q=0.8, h=0.01, n_steps=100).init(np.ones(2))
    >>> for _ in range(100):
    ...     y = st.step(lambda t, y: -y)
    >>> round(st.t, 12), y.shape
    (1.0, (2,))
    """

    def __init__(
        self,
        method: str | type[_Method] | _Method = "pece",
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
        if start == "lubich" and self.method.name not in ("pece", "rect", "trap"):
            raise InputError(
                f"`start` = 'lubich' is available for methods 'pece', 'rect' and 'trap', "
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
        if self.has_noise:
            if rng is None:
                raise InputError("`rng` is required when `sigma` > 0: pass a numpy Generator")
            self.noise = BrownianIncrements(rng, self.shape)
            self.g_scale = sigma / math.sqrt(self.h)  # σ ΔW/h = σ ξ / sqrt(h)
            if isinstance(m, PECE | Trap):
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
                m.name, self.groups, self.h, self.n_steps, self.hist.strategy, self.window, self.tol
            )
            if corr.active:
                corr.fstore = np.zeros((corr.S, self.yflat.size))
                self.corr = corr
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

    def _eval(self, rhs: RHS, t: float, yflat: np.ndarray, n: int) -> np.ndarray:
        self.n_rhs += 1
        out = rhs(t, yflat.reshape(self.shape))
        try:
            out = np.asarray(out, dtype=float)
        except (TypeError, ValueError) as exc:
            raise SolverError(
                f"`f` returned {type(out).__name__} {_short(out)} at step {n} (t = {t:.6g}), "
                f"not an array of numbers of the state's shape {self.shape} ({exc})"
            ) from None
        if not self.check:
            return out.reshape(-1)
        if out.shape != self.shape:
            raise SolverError(
                f"`f` returned an array of shape {out.shape} at step {n} (t = {t:.6g}); "
                f"it must return the state's shape {self.shape}"
            )
        out = out.reshape(-1)
        if not np.isfinite(out).all():
            i = int(np.flatnonzero(~np.isfinite(out))[0])
            raise DivergenceError(
                f"`f` returned a non-finite value ({out[i]}) at step {n} (t = {t:.6g}), "
                f"state index {tuple(int(j) for j in np.unravel_index(i, self.shape))}"
            )
        return out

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
        if self._nz_pos >= self._nz_block.shape[0]:
            B = max(1, min(NOISE_BLOCK_STEPS, self.n_steps - self.n))
            G = self.g_scale * self.noise.take(B)
            self._nz_block = self.noise_hist.push_block(G)
            self._nz_pos = 0
        out = self._nz_block[self._nz_pos]
        self._nz_pos += 1
        return out

    # -- stepping -----------------------------------------------------------------
    def step(self, rhs: RHS, fn: np.ndarray | None = None, jac: JAC | None = None) -> np.ndarray:
        """Advance from ``t_n`` to ``t_{n+1}``; return ``y_{n+1}`` (state shape).

        ``fn`` may pass ``rhs(t_n, y_n)`` when the caller has already evaluated it.
        ``jac(t, y)`` (or a constant array), used by the implicit method ``"trap"``
        only, returns ``∂rhs/∂y``: a ``(D, D)`` array over the flattened state (``D = y.size``),
        blocks of shape ``(*y.shape, y.shape[-1])`` when only the entries along the last
        axis are coupled (agents or realizations along the leading axes), or an array
        shaped like ``y`` when every entry is uncoupled (a diagonal Jacobian).
        """
        if self.hist is None:
            raise SolverError("call `init(y0)` before `step`")
        n = self.n
        if n >= self.n_steps:
            raise SolverError(f"the stepper was sized for `n_steps` = {self.n_steps} steps")
        t = self.t
        if fn is None:
            f = self._eval(rhs, t, self.yflat, n)
        else:
            f = np.asarray(fn, dtype=float).reshape(-1)
            if f.size != self.yflat.size:
                raise SolverError(f"`fn` has {f.size} entries, the state has {self.yflat.size}")
        m = self.method
        corr = self.corr
        if corr is not None:
            if n < corr.S:
                corr.fstore[n] = f
            corr.weights(n)
        if isinstance(m, PECE) and corr is None and isinstance(self.hist, PeceHistory):
            # the plain scheme, with the arithmetic of the general branch below fused
            R, T = self.hist.push(f)
            Nz = self._noise_sum() if self.has_noise else R
            yp = np.empty_like(R)
            pece_predict(self.y0, R, Nz, self.has_noise, yp)
            fp = self._eval(rhs, self.t0 + (n + 1) * self.h, yp, n + 1)
            y = np.empty_like(R)
            pece_correct(self.y0, T, self.hist.newest, fp, Nz, self.has_noise, y)
        elif isinstance(m, PECE):
            R, T = self.hist.push(f)
            if corr is not None:
                corr_add(n, corr.WR, corr.s, self.groups.group, corr.fstore, f, R)
            yp = self.y0 + R
            if self.has_noise:
                Nz = self._noise_sum()
                yp += Nz
            t1 = self.t0 + (n + 1) * self.h
            fp = self._eval(rhs, t1, yp, n + 1)
            iters = 1 + (START_ITERATIONS if corr is not None and n + 1 <= corr.S else 0)
            y = yp
            for it in range(iters):
                if it:  # start: iterate the corrector (the first s steps are implicit)
                    fp = self._eval(rhs, t1, y, n + 1)
                Tc = T
                if corr is not None:
                    Tc = T.copy()
                    corr_add(n, corr.WT, corr.s, self.groups.group, corr.fstore, fp, Tc)
                y = self.y0 + Tc + self.hist.newest * fp
                if self.has_noise:
                    y += Nz
        elif isinstance(m, Trap):
            R, T = self.hist.push(f)
            c = self.hist.newest
            base = self.y0 + T
            if corr is not None:
                g = self.groups.group
                corr_add(n, corr.WR, corr.s, g, corr.fstore, f, R)
                # the newest node's correction weight joins the implicit coefficient
                corr_add(n, corr.WT, corr.s, g, corr.fstore, np.zeros_like(f), base)
                if n + 1 < corr.S:
                    w_new = np.where(n + 1 < corr.s, corr.WT[:, n + 1], 0.0)
                    c = c + w_new[g]
            y = self.y0 + R
            if self.has_noise:
                Nz = self._noise_sum()
                base += Nz
                y += Nz
            if n == 0 and corr is not None and not self.has_noise and m.start_substeps > 1:
                y = self._first_step_substeps(rhs, jac)
            else:
                y = self._implicit(rhs, jac, self.t0 + (n + 1) * self.h, y, base, c, n + 1)
        elif isinstance(m, GL):
            S = self.hist.push(self.yflat - self.y0)
            drive = f + self._draw() if self.has_noise else f
            y = self.y0 + self.hq * drive - S
        else:
            x = f + self._draw() if self.has_noise else f
            R = self.hist.push(x)
            if corr is not None:
                corr_add(n, corr.WR, corr.s, self.groups.group, corr.fstore, f, R)
            y = self.y0 + R
        self.yflat = y
        self.n = n + 1
        return y.reshape(self.shape)

    def _implicit(self, rhs, jac, t1, y, base, c, n1):
        """Solve ``y = base + c F(t1, y)`` by Newton (with ``jac``) or fixed-point steps."""
        m = self.method
        for _ in range(m.max_iter):
            F = self._eval(rhs, t1, y, n1)
            r = y - base - c * F
            dy = r if jac is None else self._newton(jac, t1, y, c, r)
            y = y - dy
            if np.max(np.abs(dy)) <= m.tol * (1.0 + np.max(np.abs(y))):
                return y
        how = "Newton" if jac is not None else "fixed-point (pass `jac` for Newton's method)"
        raise SolverError(
            f"the implicit step to t = {t1:.6g} (step {n1}) did not converge in "
            f"{m.max_iter} {how} iterations; last correction {np.max(np.abs(dy)):.3g}"
        )

    def _first_step_substeps(self, rhs, jac):
        """``y_1`` from ``start_substeps`` corrected substeps of the same implicit rule.

        With two nodes the first corrected step can be exact for ``1`` and ``t^q`` only,
        and its ``O(h^{1+q})`` error would dominate the whole run; on substeps it shrinks
        by ``start_substeps^{1+q}``. ``rhs`` (this step's right-hand side) drives them all.
        """
        m = self.method
        M = m.start_substeps
        sub = Stepper(
            Trap(tol=m.tol, max_iter=m.max_iter, start_substeps=1),
            q=self.q.reshape(self.shape),
            h=self.h / M,
            n_steps=M,
            history="direct",
            start="lubich",
            check=self.check,
        ).init(self.y.copy(), t0=self.t0)
        for _ in range(M):
            sub.step(rhs, jac=jac)
        self.n_rhs += sub.n_rhs
        return sub.yflat.copy()

    def _newton(self, jac, t1, y, c, r):
        from fomas.fractional._drivers import newton_blocks

        D = y.size
        # a callable, or a constant Jacobian (an array), as scipy's solve_ivp takes
        J = np.asarray(jac(t1, y.reshape(self.shape)) if callable(jac) else jac, dtype=float)
        b = self.shape[-1]
        if J.shape == (D, D):
            b = D
        elif J.shape == self.shape:
            b = 1
        elif J.shape != (*self.shape, b):
            raise SolverError(
                f"`jac` returned shape {J.shape}; expected {(D, D)} (flattened state), "
                f"{(*self.shape, b)} (blocks over the last axis) or {self.shape} (diagonal)"
            )
        dy = np.empty(D)
        if newton_blocks(np.ascontiguousarray(J).reshape(-1), c, r, b, dy):
            raise SolverError(f"singular Newton matrix I - c ∂f/∂y at t = {t1:.6g}")
        return dy

    # -- whole runs in compiled code ---------------------------------------------
    def _drive_trap(self, f, jac, fn, y, n0, n1, g, save_every, n_final, out, k_out):
        from fomas.fractional import _drivers

        z2, z1 = np.zeros((1, 1)), np.zeros(1, dtype=np.int64)
        if self.has_noise:
            zargs = self.noise_hist.kernel_args()
        else:  # typed placeholders, never read
            zargs = (z2, 1, False, 1, z2, z1, z2, z2, z2, z2, z1)
        corr = self.corr
        if corr is not None:
            pargs = corr.hist.kernel_args()
            cargs = (
                corr.s,
                corr.probe,
                corr.probe_gamma,
                corr.probe_exp,
                corr.cI,
                corr.newest,
                corr.Minv,
                corr.pR,
                corr.pT,
                corr.WR,
                corr.WT,
                corr.x,
                self.groups.group,
            )
            fstore = corr.fstore
        else:
            z0 = np.zeros(1)
            pargs = (z2, 1, False, 1, z2, z2, z2, z1, z2, z2, z2, z2, z2, z2, z2, z2, z1)
            z4 = np.zeros((1, 1, 1, 1))
            cargs = (z1, z2.astype(np.int64), z0, z0, z0, z0, z4, z0, z0, z2, z2, z0, z1)
            fstore = z2
        m = self.method
        st, n_at, k_out = _drivers.drive_trap(
            f,
            f if jac is None else jac,
            jac is not None,
            self.shape,
            self.t0,
            self.h,
            n0,
            n1,
            self.y0,
            y,
            fn,
            self.hist.kernel_args(),
            self.hist.newest,
            self.has_noise,
            g,
            zargs,
            corr is not None,
            pargs,
            cargs,
            fstore,
            m.tol,
            m.max_iter,
            save_every,
            n_final,
            out,
            k_out,
        )
        if corr is not None:
            corr.hist.count = n_at
        if st > 1:
            self.yflat = y
            self.n = n_at
            what = {
                2: f"did not converge in {m.max_iter} iterations (pass `jac`, or reduce `h`)",
                3: "met a singular Newton matrix",
                4: "got a `jac` of the wrong size",
            }[st]
            raise SolverError(f"the implicit step to t = {self.t:.6g} (step {n_at}) {what}")
        self.n_rhs += n_at - n0  # at least; the iterations are not counted here
        return st, n_at, k_out

    def _run_compiled(
        self, f, n_total: int, save_every: int, out: np.ndarray, k_out: int, jac=None
    ) -> int:
        """Advance ``n_total`` steps with a numba ``f`` entirely in compiled code."""
        from fomas.fractional import _drivers

        self.hist.natural()  # the whole-run loops address the states in their own order
        if self.noise_hist is not None:
            self.noise_hist.natural()
        if self._nz_pos < self._nz_block.shape[0]:  # pragma: no cover - solve() never mixes
            raise SolverError("a block of noise sums is pending: finish it with `step`")

        shape = self.shape
        fn = np.empty(self.yflat.size)
        status = _drivers._eval(f, self.t, self.yflat.copy(), shape, fn)
        self.n_rhs += 1
        if status >= 0:
            self._raise_nonfinite(self.n)
        y = self.yflat.copy()
        block = self.noise.block if self.has_noise else n_total
        empty_g = np.zeros((1, y.size))
        m = self.method
        n_final = self.n + n_total
        while self.n < n_final:
            n0 = self.n
            n1 = min(n_final, n0 + block)
            g = self.g_scale * self.noise.take(n1 - n0) if self.has_noise else empty_g
            if isinstance(m, Trap):
                st, n_at, k_out = self._drive_trap(
                    f, jac, fn, y, n0, n1, g, save_every, n_final, out, k_out
                )
            elif isinstance(m, PECE):
                if self.has_noise:
                    zargs = self.noise_hist.kernel_args()
                else:  # typed placeholders, never read
                    z2, z1 = np.zeros((1, 1)), np.zeros(1, dtype=np.int64)
                    zargs = (z2, 1, False, 1, z2, z1, z2, z2, z2, z2, z1)
                st, n_at, k_out = _drivers.drive_pece(
                    f,
                    shape,
                    self.t0,
                    self.h,
                    n0,
                    n1,
                    self.y0,
                    y,
                    fn,
                    *self.hist.kernel_args(),
                    self.hist.newest,
                    self.has_noise,
                    g,
                    *zargs,
                    save_every,
                    n_final,
                    out,
                    k_out,
                )
                self.n_rhs += 2 * (n_at - n0)
            else:
                st, n_at, k_out = _drivers.drive_single(
                    f,
                    shape,
                    self.t0,
                    self.h,
                    n0,
                    n1,
                    self.y0,
                    y,
                    fn,
                    isinstance(m, GL),
                    self.hq,
                    *self.hist.kernel_args(),
                    self.has_noise,
                    g,
                    save_every,
                    n_final,
                    out,
                    k_out,
                )
                self.n_rhs += n_at - n0
            if st != 0:
                self.yflat = y
                self.n = n_at
                self._raise_nonfinite(n_at)
            self.n = n1
            self.hist.count = n1
            if self.noise_hist is not None:
                self.noise_hist.count = n1
        self.yflat = y
        return k_out

    def _raise_nonfinite(self, n: int):
        t = self.t0 + n * self.h
        raise DivergenceError(f"`f` returned a non-finite value at step {n} (t = {t:.6g})")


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
    f
        ``f(t, y)`` returns an array shaped like ``y``. If ``f`` is a numba-compiled
        function (``@numba.njit``), the whole run is done in compiled code.
    y0
        Initial state, any shape; leading axes are batches (realizations, agents) and
        are advanced together, without a Python loop over them.
    t_end, h
        Length of the interval and the largest step: the run takes
        ``N = ceil(t_end / h)`` steps of ``t_end / N``.
    q
        Order(s) in (0, 1], a scalar or an array broadcastable to ``y0``'s shape.
    method, history, window, tol, sigma, backend, start, check
        See :class:`Stepper`.
    jac
        ``jac(t, y) = ∂f/∂y`` for the implicit method ``"trap"`` (Newton's method);
        see :meth:`Stepper.step` for its shapes. Without it ``"trap"`` iterates to a
        fixed point, which fails on stiff problems.
    rng
        ``numpy.random.Generator`` (or one per realization along the leading axis) for
        the Brownian increments; required when ``sigma > 0``.
    save_every
        Keep every ``save_every``-th step (and the last one).

    Returns
    -------
    Solution
        ``t`` of shape ``(M,)`` and ``y`` of shape ``(M, *y0.shape)``; ``M = N + 1``
        with ``save_every = 1``.

    Raises
    ------
    DivergenceError
        When ``f`` returns a non-finite value; its ``solution`` holds the saved steps
        before the blow-up.
    SolverError
        When ``f`` returns something that is not an array of numbers of ``y0``'s shape.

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
    if isinstance(st.method, Trap):
        compiled = compiled and (jac is None or _is_numba_function(jac))
    else:  # the explicit whole-run loops do not carry the start correction yet
        compiled = compiled and st.corr is None
    k = 1
    try:
        if compiled:
            m = st.method
            substeps = isinstance(m, Trap) and m.start_substeps > 1
            if substeps and st.corr is not None and not st.has_noise:
                st.step(f, jac=jac)  # the substepped first step runs in Python
                if save_every == 1 or n_steps == 1:
                    out[k] = st.yflat
                    k += 1
            if st.n < n_steps:
                k = st._run_compiled(f, n_steps - st.n, save_every, out, k, jac=jac)
            assert k == idx.size
        else:
            for n in range(n_steps):
                st.step(f, jac=jac)
                if (n + 1) % save_every == 0 or n + 1 == n_steps:
                    out[k] = st.yflat
                    k += 1
    except DivergenceError as exc:
        # keep the saved steps before the blow-up: the Python loop has written k rows,
        # the compiled loop every saved step before the one that failed
        kept = max(1, int(np.searchsorted(idx, st.n, side="left"))) if compiled else k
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
