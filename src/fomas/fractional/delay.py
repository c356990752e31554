"""Input delay: a buffer of time-stamped samples and delay rules (SPEC §1).

The input applied at time ``t`` is the most recent sample whose time stamp is
``<= t - tau(t)`` (zero-order hold); before any such sample exists it is the
configured initial value (zero by default). ``tau`` may be constant or vary in time
with ``0 <= tau(t) <= tau_max`` and ``tau'(t) <= theta < 1`` (the paper's Assumption 3).
Delays may differ per agent (or per element): every query is vectorized.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from fomas._checks import finite_array, positive_float
from fomas.errors import InputError, SolverError

__all__ = ["ConstantDelay", "DelayBuffer", "VaryingDelay"]


def _nonneg(name: str, value: Any) -> np.ndarray:
    arr = finite_array(name, value)
    if np.any(arr < 0):
        raise InputError(f"`{name}` must be >= 0 (a delay cannot be negative), got {value!r}")
    return arr


@dataclass(frozen=True)
class ConstantDelay:
    """A constant delay, one value or one per agent/element (broadcast on queries).

    Examples
    --------
    >>> ConstantDelay(0.2)(5.0)
    array(0.2)
    """

    tau: Any

    def __post_init__(self):
        object.__setattr__(self, "tau", _nonneg("tau", self.tau))

    @property
    def tau_max(self) -> float:
        return float(np.max(self.tau)) if self.tau.size else 0.0

    def __call__(self, t: float) -> np.ndarray:
        return self.tau

    def check(self, t_end: float, h: float) -> None:
        """Nothing to check for a constant delay beyond ``tau >= 0``."""


@dataclass(frozen=True)
class VaryingDelay:
    """A time-varying delay ``tau(t)`` with bound ``tau_max`` and rate bound ``theta < 1``.

    ``func(t)`` returns the delay(s) at ``t``. :meth:`check` verifies Assumption 3 on a
    grid before any simulation starts. :meth:`sinusoid` builds the declarative form
    ``tau(t) = mean + amplitude * sin(omega t)`` used by scenario files.

    Examples
    --------
    >>> d = VaryingDelay.sinusoid(0.2, 0.05, 2.0)
    >>> d.tau_max, d.theta
    (0.25, 0.1)
    >>> d.check(t_end=10.0, h=1e-3)
    """

    func: Callable[[float], Any]
    tau_max: float
    theta: float

    def __post_init__(self):
        if not callable(self.func):
            raise InputError(f"`func` must be callable as func(t), got {self.func!r}")
        object.__setattr__(self, "tau_max", float(_nonneg("tau_max", self.tau_max)))
        th = float(finite_array("theta", self.theta))
        if not th < 1.0:
            raise InputError(
                f"`theta` (the bound on tau'(t), Assumption 3) must be < 1, got {th!r}"
            )
        object.__setattr__(self, "theta", th)

    @classmethod
    def sinusoid(cls, mean: Any, amplitude: Any, omega: float) -> VaryingDelay:
        mean = _nonneg("mean", mean)
        amplitude = _nonneg("amplitude", amplitude)
        omega = float(_nonneg("omega", omega))
        if np.any(amplitude > mean):
            raise InputError(
                f"`amplitude` must be <= `mean` so that tau(t) >= 0, got {amplitude!r} > {mean!r}"
            )

        def func(t, mean=mean, amplitude=amplitude, omega=omega):
            return mean + amplitude * np.sin(omega * t)

        return cls(func, float(np.max(mean + amplitude)), float(np.max(amplitude) * omega))

    def __call__(self, t: float) -> np.ndarray:
        return np.asarray(self.func(t), dtype=float)

    def check(self, t_end: float, h: float) -> None:
        """Check ``0 <= tau(t) <= tau_max`` and ``tau'(t) <= theta`` on the run's grid."""
        t_end = positive_float("t_end", t_end)
        h = positive_float("h", h)
        n = min(max(2, math.ceil(t_end / h) + 1), 200_001)
        ts = np.linspace(0.0, t_end, n)
        vals = np.stack([np.broadcast_to(self(t), np.shape(self(0.0))) for t in ts])
        if not np.all(np.isfinite(vals)):
            raise InputError("the delay `tau(t)` returned a non-finite value")
        if np.any(vals < 0):
            i = int(np.argwhere(vals < 0)[0][0])
            raise InputError(
                f"the delay `tau(t)` must be >= 0, got {vals.min():g} at t = {ts[i]:g}"
            )
        if np.any(vals > self.tau_max * (1 + 1e-12) + 1e-15):
            raise InputError(
                f"the delay `tau(t)` reaches {vals.max():g} > `tau_max` = {self.tau_max:g}"
            )
        rate = np.diff(vals, axis=0) / np.diff(ts).reshape((-1,) + (1,) * (vals.ndim - 1))
        if np.any(rate > self.theta + 1e-9):
            i = int(np.argwhere(rate > self.theta + 1e-9)[0][0])
            raise InputError(
                f"the delay breaks Assumption 3: tau'(t) = {rate.max():.4g} > theta = "
                f"{self.theta:g} near t = {ts[i]:g}"
            )


class DelayBuffer:
    """Time-stamped samples of an array signal, queried with a (per-element) delay.

    Parameters
    ----------
    shape
        Shape of one sample (for example ``(R, N, m)``: realizations, agents, inputs).
    capacity
        Number of samples kept. For samples pushed every ``h`` and delays up to
        ``tau_max`` use :meth:`for_delay`, which sizes it ``ceil(tau_max / h) + 2``.
    initial
        Value returned before any sample is old enough (broadcast to ``shape``).
    time_tol
        Time stamps within this of ``t - tau`` count as old enough (absorbs round-off
        of grid times).

    Examples
    --------
    >>> buf = DelayBuffer.for_delay((2,), tau_max=0.2, h=0.1)
    >>> for k in range(5):
    ...     buf.push(0.1 * k, np.full(2, float(k)))
    >>> buf.get(0.4, np.array([0.0, 0.2]))
    array([4., 2.])
    >>> buf.get(0.4, 0.25)  # stamp <= 0.15 -> the sample pushed at t = 0.1
    array([1., 1.])
    """

    def __init__(
        self, shape: tuple[int, ...], capacity: int, initial: Any = 0.0, time_tol: float = 1e-9
    ):
        self.shape = tuple(int(s) for s in shape)
        if isinstance(capacity, bool) or not isinstance(capacity, int | np.integer) or capacity < 1:
            raise InputError(f"`capacity` must be an integer >= 1, got {capacity!r}")
        self.capacity = int(capacity)
        self.size = int(np.prod(self.shape, dtype=np.int64))
        self.data = np.zeros((self.capacity, self.size))
        self.stamps = np.full(self.capacity, -np.inf)
        self.initial = np.broadcast_to(finite_array("initial", initial), self.shape).reshape(-1)
        self.time_tol = float(time_tol)
        self.count = 0  # samples pushed so far
        self._cols = np.arange(self.size)

    @classmethod
    def for_delay(cls, shape: tuple[int, ...], tau_max: float, h: float, **kw) -> DelayBuffer:
        tau_max = float(_nonneg("tau_max", tau_max))
        h = positive_float("h", h)
        return cls(shape, math.ceil(tau_max / h - 1e-9) + 2, **kw)

    def push(self, t: float, sample: Any) -> None:
        """Append ``sample`` with time stamp ``t`` (stamps must not decrease)."""
        if self.count and t < self.stamps[(self.count - 1) % self.capacity]:
            raise SolverError(f"delay buffer: time stamp {t} is older than the previous one")
        k = self.count % self.capacity
        self.data[k] = np.asarray(sample, dtype=float).reshape(-1)
        self.stamps[k] = t
        self.count += 1

    def get(self, t: float, tau: Any) -> np.ndarray:
        """Latest sample with stamp ``<= t - tau`` for every element (``tau`` broadcast)."""
        tau = np.asarray(tau, dtype=float)
        if np.any(tau < 0):
            raise InputError(f"`tau` must be >= 0 (a delay cannot be negative), got {tau}")
        n = min(self.count, self.capacity)
        if n == 0:
            return self.initial.reshape(self.shape).copy()
        start = self.count - n
        order = (start + np.arange(n)) % self.capacity  # oldest .. newest
        stamps = self.stamps[order]
        thr = t - tau + self.time_tol
        if tau.ndim == 0:
            j = int(np.searchsorted(stamps, thr, side="right")) - 1
            if j < 0:
                self._check_kept(start)
                return self.initial.reshape(self.shape).copy()
            return self.data[order[j]].reshape(self.shape).copy()
        thr = np.broadcast_to(thr, self.shape).reshape(-1)
        j = np.searchsorted(stamps, thr, side="right") - 1
        if np.any(j < 0):
            self._check_kept(start)
        rows = order[np.maximum(j, 0)]
        out = self.data[rows, self._cols]
        out = np.where(j >= 0, out, self.initial)
        return out.reshape(self.shape)

    def _check_kept(self, start: int) -> None:
        if start > 0:  # samples older than the oldest kept were overwritten
            raise SolverError(
                "delay buffer too short for the requested delay: size it with "
                "DelayBuffer.for_delay(shape, tau_max, h)"
            )
