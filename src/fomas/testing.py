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
    """A problem ``D^q y = f(t, y)``, ``y(0) = y0``, whose exact solution ``y(t)`` is known.

    Parameters
    ----------
    name : str
        A readable label, for test ids and reports.
    q : float
        Fractional order, in (0, 1].
    y0 : numpy.ndarray, shape (n,)
        Initial state.
    f : callable
        The right-hand side ``f(t, y)`` (``t`` in seconds, ``y`` of shape ``(n,)``), as
        :func:`~fomas.fractional.stepper.solve` takes it.
    y : callable
        The exact solution: ``y(t)`` for an array of times ``t`` in seconds.

    See Also
    --------
    power_solution

    Examples
    --------
    >>> import numpy as np
    >>> ms = power_solution(0.5)  # y(t) = t^2
    >>> ms.name, ms.q, ms.y0
    ('t^2 (linear, q=0.5)', 0.5, array([0.]))
    >>> ms.y(np.array([0.5, 2.0]))
    array([0.25, 4.  ])
    """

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

    Parameters
    ----------
    q : float
        Fractional order, in (0, 1].
    p : float, optional
        Power of the solution, > 0.
    lam : float, optional
        Gain of the stabilizing term ``-lam (y - t^p)`` (in 1/s^q), which vanishes on
        the exact solution.
    nonlinear : bool, optional
        Use ``-lam (y^3 - t^{3p})`` instead, a nonlinear right-hand side.

    Returns
    -------
    ManufacturedSolution
        The problem, with ``y0 = [0.0]`` (one state) and ``y(t) = t^p``.

    Raises
    ------
    fomas.errors.InputError
        If ``q`` is outside (0, 1] or ``p <= 0``.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.fractional import solve
    >>> ms = power_solution(q=0.5, p=1.5)
    >>> sol = solve(ms.f, ms.y0, 1.0, 0.01, ms.q, method="pece")
    >>> bool(np.abs(sol.y[:, 0] - ms.y(sol.t)).max() < 1e-3)
    True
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
    ``orders`` the slopes between consecutive pairs. ``str(rec)`` is a table of the
    pairs and orders.

    Parameters
    ----------
    h : list of float, optional
        Step sizes recorded so far, in seconds.
    error : list of float, optional
        The errors at those step sizes (positive).

    See Also
    --------
    assert_order

    Examples
    --------
    >>> rec = OrderRecorder()
    >>> for h in (0.1, 0.05, 0.025):
    ...     rec.add(h, 3.0 * h**2)
    >>> rec.orders.round(6), round(rec.order, 6)
    (array([2., 2.]), 2.0)
    """

    h: list[float] = field(default_factory=list)
    error: list[float] = field(default_factory=list)

    def add(self, h: float, error: float) -> None:
        """Record one ``(h, error)`` pair.

        Parameters
        ----------
        h : float
            Step size in seconds.
        error : float
            The error at that step size, > 0 (its log is taken).
        """
        self.h.append(float(h))
        self.error.append(float(error))

    @property
    def orders(self) -> np.ndarray:
        """Slopes of ``log(error)`` against ``log(h)`` between consecutive pairs.

        Shape ``(k - 1,)`` for ``k`` recorded pairs.
        """
        h, e = np.log(self.h), np.log(self.error)
        return np.diff(e) / np.diff(h)

    @property
    def order(self) -> float:
        """Least-squares slope of ``log(error)`` against ``log(h)``, over all pairs.

        Raises ``ValueError`` with fewer than two pairs.
        """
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
    """Raise ``AssertionError`` unless the observed order is ``>= expected - slack``.

    Parameters
    ----------
    rec : OrderRecorder
        The recorded pairs (at least two).
    expected : float
        The expected order of convergence.
    slack : float, optional
        How far below ``expected`` the observed order may be.

    Raises
    ------
    AssertionError
        If ``rec.order < expected - slack``; the message holds the table of ``rec``.

    Examples
    --------
    >>> rec = OrderRecorder([0.1, 0.05], [1e-2, 2.5e-3])  # order 2
    >>> assert_order(rec, 2.0)
    >>> assert_order(rec, 3.0)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    AssertionError: observed order 2.000 < expected 3.000 - 0.25
    ...
    """
    if not rec.order >= expected - slack:
        raise AssertionError(
            f"observed order {rec.order:.3f} < expected {expected:.3f} - {slack}\n{rec}"
        )
