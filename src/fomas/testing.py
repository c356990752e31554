"""Test helpers that users need too: exact references, manufactured solutions, orders.

Examples
--------
>>> import numpy as np
>>> from fomas.fractional import solve
>>> from fomas.testing import OrderRecorder, power_solution
>>> ms = power_solution(q=0.5, p=2.5)
>>> rec = OrderRecorder()
>>> for n in (20, 40, 80):
...     sol = solve(ms.f, ms.y0, 1.0, 1.0 / n, ms.q, method="rect")
...     rec.add(1.0 / n, np.abs(sol.y[:, 0] - ms.y(sol.t)).max())
>>> rec.order > 0.75
True
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fomas.errors import InputError
from fomas.fractional.mittag_leffler import linear_solution, mittag_leffler

__all__ = [
    "ManufacturedSolution",
    "OrderRecorder",
    "assert_order",
    "linear_solution",
    "mittag_leffler",
    "power_solution",
]


@dataclass(frozen=True)
class ManufacturedSolution:
    """A problem ``D^q y = f(t, y)``, ``y(0) = y0``, whose exact solution ``y(t)`` is known."""

    name: str
    q: float
    y0: np.ndarray
    f: Callable[[float, np.ndarray], np.ndarray]
    y: Callable[[np.ndarray], np.ndarray]


def power_solution(
    q: float, p: float = 2.0, lam: float = 1.0, nonlinear: bool = False
) -> ManufacturedSolution:
    r"""``y(t) = t^p`` (one state) for ``D^q y = f(t, y)``.

    ``f(t, y) = Γ(p+1)/Γ(p+1-q) t^{p-q} - lam (y - t^p)`` (or ``- lam (y^3 - t^{3p})``
    with ``nonlinear=True``), since ``D^q t^p = Γ(p+1)/Γ(p+1-q) t^{p-q}``. With
    ``p = 2`` this is the classic ``D^q t^2 = 2 t^{2-q}/Γ(3-q)``. The product-integration
    schemes reach their full order when ``D^q y`` is smooth, for example ``p = 2 + q``
    (then ``D^q y ∝ t^2``) or ``p = 1 + q``.
    """
    if not 0 < q <= 1:
        raise InputError(f"`q` must be in (0, 1], got {q!r}")
    if p <= 0:
        raise InputError(f"`p` must be > 0, got {p!r}")
    c = math.gamma(p + 1) / math.gamma(p + 1 - q)

    def exact(t):
        return np.asarray(t, dtype=float) ** p

    if nonlinear:

        def f(t, y):
            return c * t ** (p - q) - lam * (y**3 - t ** (3 * p))
    else:

        def f(t, y):
            return c * t ** (p - q) - lam * (y - t**p)

    kind = "nonlinear" if nonlinear else "linear"
    return ManufacturedSolution(f"t^{p:g} ({kind}, q={q:g})", float(q), np.zeros(1), f, exact)


@dataclass
class OrderRecorder:
    """Record ``(h, error)`` pairs and report the observed order of convergence.

    ``order`` is the least-squares slope of ``log(error)`` against ``log(h)``;
    ``orders`` the slopes between consecutive pairs.
    """

    h: list[float] = field(default_factory=list)
    error: list[float] = field(default_factory=list)

    def add(self, h: float, error: float) -> None:
        self.h.append(float(h))
        self.error.append(float(error))

    @property
    def orders(self) -> np.ndarray:
        h, e = np.log(self.h), np.log(self.error)
        return np.diff(e) / np.diff(h)

    @property
    def order(self) -> float:
        if len(self.h) < 2:
            raise ValueError("need at least two (h, error) pairs")
        slope, _ = np.polyfit(np.log(self.h), np.log(self.error), 1)
        return float(slope)

    def __str__(self) -> str:
        lines = [f"{'h':>12} {'error':>12} {'order':>7}"]
        for i, (h, e) in enumerate(zip(self.h, self.error, strict=True)):
            o = "" if i == 0 else f"{self.orders[i - 1]:7.3f}"
            lines.append(f"{h:12.4e} {e:12.4e} {o}")
        lines.append(f"least-squares order: {self.order:.3f}")
        return "\n".join(lines)


def assert_order(rec: OrderRecorder, expected: float, slack: float = 0.25) -> None:
    """Raise ``AssertionError`` unless the observed order is ``>= expected - slack``."""
    if not rec.order >= expected - slack:
        raise AssertionError(
            f"observed order {rec.order:.3f} < expected {expected:.3f} - {slack}\n{rec}"
        )
