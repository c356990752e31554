"""Readable numpy reference of the history sums: the textbook formulas, O(N^2).

These classes have the same ``push`` interface as :mod:`fomas.fractional.history`
and compute the same sums directly from the formulas of Diethelm, Ford and Freed
(with stably evaluated weights). They are what the compiled histories are tested
against (``backend="numpy"`` in :func:`fomas.fractional.solve`).
"""

from __future__ import annotations

import math

import numpy as np

from fomas.fractional.history import Groups
from fomas.fractional.weights import gl_weights, rect_weights, trap_first_weights, trap_weights

__all__ = ["NumpyPeceHistory", "NumpySingleHistory"]


class _NumpyBase:
    strategy = "direct"

    def __init__(self, groups: Groups, n_steps: int):
        self.groups = groups
        self.cols = [np.flatnonzero(groups.group == g) for g in range(groups.n_groups)]
        self.N = int(n_steps)
        self.window = self.N
        self.soe_error = 0.0
        self.n_modes = np.zeros(groups.n_groups, dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        self.X = np.zeros((self.N + 1, self.groups.group.size))
        self.count = 0

    @property
    def nbytes(self) -> int:
        return int(self.X.nbytes)


class NumpySingleHistory(_NumpyBase):
    """Direct rectangle (``"rect"``) or Grünwald–Letnikov (``"gl"``) sum.

    ``push(x)`` stores node ``n`` and returns ``h^q/Γ(q+1) Σ_{j<=n} b_{n-j} x_j``
    (``"rect"``) or ``Σ_{j=1}^{n+1} w_j x_{n+1-j}`` (``"gl"``), as
    :class:`fomas.fractional.history.SingleHistory` does with ``strategy="direct"``.

    Parameters
    ----------
    kind : {"rect", "gl"}
        The sum (any other value gives the Grünwald–Letnikov sum).
    groups : fomas.fractional.history.Groups
        The orders of the ``d`` states.
    h : float
        Step size in seconds, > 0.
    n_steps : int
        Number of steps of the run: at most ``n_steps + 1`` nodes are stored.
    **_ignored
        Other keywords of the compiled histories (``strategy``, ``window``, ``tol``,
        ``silent``), accepted and ignored.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.fractional.history import Groups
    >>> hist = NumpySingleHistory("gl", Groups.from_orders(np.array([0.5])), 0.1, 10)
    >>> hist.push(np.ones(1))  # w_1 x_0 = -q
    array([-0.5])
    >>> hist.push(np.ones(1))  # w_1 x_1 + w_2 x_0
    array([-0.625])
    """

    def __init__(self, kind: str, groups: Groups, h: float, n_steps: int, **_ignored):
        self.kind = kind
        if kind == "rect":
            self.w = [rect_weights(q, n_steps + 1) * h**q / math.gamma(q + 1) for q in groups.q]
        else:
            self.w = [gl_weights(q, n_steps + 2) for q in groups.q]
        super().__init__(groups, n_steps)

    def push(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Store node ``n = count`` and return the sum for step ``n + 1``.

        Parameters
        ----------
        x : numpy.ndarray, shape (d,)
            The node values ``x_n``, one per state.
        out : numpy.ndarray, shape (d,), optional
            Where to write the sum; a new array by default.

        Returns
        -------
        numpy.ndarray
            Shape ``(d,)``: the sum (see the class), ``out`` when given.
        """
        n = self.count
        self.X[n] = x
        out = np.empty_like(x) if out is None else out
        for w, cols in zip(self.w, self.cols, strict=True):
            if self.kind == "rect":  # Σ_{j=0}^{n} b_{n-j} x_j
                out[cols] = w[n::-1] @ self.X[: n + 1, cols]
            else:  # Σ_{j=1}^{n+1} w_j x_{n+1-j}
                out[cols] = w[1 : n + 2] @ self.X[n::-1, cols]
        self.count += 1
        return out


class NumpyPeceHistory(_NumpyBase):
    """Direct predictor (rectangle) and corrector (trapezoid) sums.

    ``push(f)`` stores node ``n`` and returns the predictor sum
    ``h^q/Γ(q+1) Σ_{j<=n} b_{n-j} f_j`` and the corrector sum
    ``h^q/Γ(q+2) Σ_{j<=n} a_{j,n+1} f_j`` (the newest node ``n + 1`` left out), as
    :class:`fomas.fractional.history.PeceHistory` does with ``strategy="direct"``.

    Parameters
    ----------
    groups : fomas.fractional.history.Groups
        The orders of the ``d`` states.
    h : float
        Step size in seconds, > 0.
    n_steps : int
        Number of steps of the run: at most ``n_steps + 1`` nodes are stored.
    **_ignored
        Other keywords of the compiled history (``strategy``, ``window``, ``tol``),
        accepted and ignored.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.fractional.history import Groups
    >>> hist = NumpyPeceHistory(Groups.from_orders(np.array([1.0])), 0.1, 10)
    >>> rect, trap = hist.push(np.ones(1))
    >>> rect, trap  # q = 1: h f_0 and (h / 2) f_0
    (array([0.1]), array([0.05]))
    """

    def __init__(self, groups: Groups, h: float, n_steps: int, **_ignored):
        N = n_steps + 1
        self.b = [rect_weights(q, N) * h**q / math.gamma(q + 1) for q in groups.q]
        self.c = [trap_weights(q, N + 1) for q in groups.q]
        self.A = [trap_first_weights(q, N) for q in groups.q]
        self.st = [h**q / math.gamma(q + 2) for q in groups.q]
        self.newest = np.asarray(self.st)[groups.group]
        super().__init__(groups, n_steps)

    def push(self, f, out_r=None, out_t=None):
        """Store node ``n = count`` and return the predictor and corrector sums.

        Parameters
        ----------
        f : numpy.ndarray, shape (d,)
            The right-hand side ``F(t_n, y_n)``, one value per state.
        out_r, out_t : numpy.ndarray, shape (d,), optional
            Where to write the two sums; new arrays by default.

        Returns
        -------
        rect : numpy.ndarray
            Shape ``(d,)``: the rectangle (predictor) sum.
        trap : numpy.ndarray
            Shape ``(d,)``: the trapezoid (corrector) sum without the newest node.
        """
        n = self.count
        self.X[n] = f
        out_r = np.empty_like(f) if out_r is None else out_r
        out_t = np.empty_like(f) if out_t is None else out_t
        for g, cols in enumerate(self.cols):
            X = self.X[: n + 1, cols]
            out_r[cols] = self.b[g][n::-1] @ X
            # y_{n+1}: a_{0,n+1} = A_n, a_{j,n+1} = c_{n+1-j} (1 <= j <= n), a_{n+1,n+1} = 1
            a = np.empty(n + 1)
            a[0] = self.A[g][n]
            a[1:] = self.c[g][n:0:-1]
            out_t[cols] = self.st[g] * (a @ X)
        self.count += 1
        return out_r, out_t
