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
    """Direct rectangle (``"rect"``) or Grünwald–Letnikov (``"gl"``) sum."""

    def __init__(self, kind: str, groups: Groups, h: float, n_steps: int, **_ignored):
        self.kind = kind
        if kind == "rect":
            self.w = [rect_weights(q, n_steps + 1) * h**q / math.gamma(q + 1) for q in groups.q]
        else:
            self.w = [gl_weights(q, n_steps + 2) for q in groups.q]
        super().__init__(groups, n_steps)

    def push(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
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
    """Direct predictor (rectangle) and corrector (trapezoid) sums."""

    def __init__(self, groups: Groups, h: float, n_steps: int, **_ignored):
        N = n_steps + 1
        self.b = [rect_weights(q, N) * h**q / math.gamma(q + 1) for q in groups.q]
        self.c = [trap_weights(q, N + 1) for q in groups.q]
        self.A = [trap_first_weights(q, N) for q in groups.q]
        self.st = [h**q / math.gamma(q + 2) for q in groups.q]
        self.newest = np.asarray(self.st)[groups.group]
        super().__init__(groups, n_steps)

    def push(self, f, out_r=None, out_t=None):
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
