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

    Calling the delay at any time ``t`` returns ``tau`` (as a float array).

    Parameters
    ----------
    tau : float or array_like of float
        Delay(s) in seconds, each >= 0: a scalar, or one per agent (or per element of
        the delayed signal), broadcast against the signal's shape on queries.

    Raises
    ------
    fomas.errors.InputError
        If ``tau`` is negative or not finite.

    See Also
    --------
    VaryingDelay, DelayBuffer

    Examples
    --------
    >>> ConstantDelay(0.2)(5.0)
    array(0.2)
    >>> d = ConstantDelay([0.1, 0.3])  # one delay per agent
    >>> d.tau_max, d(1.0)
    (0.3, array([0.1, 0.3]))
    """

    tau: Any

    def __post_init__(self):
        object.__setattr__(self, "tau", _nonneg("tau", self.tau))

    @property
    def tau_max(self) -> float:
        """The largest delay, in seconds (0 when ``tau`` is empty)."""
        return float(np.max(self.tau)) if self.tau.size else 0.0

    def __call__(self, t: float) -> np.ndarray:
        return self.tau

    def check(self, t_end: float, h: float) -> None:
        """Nothing to check for a constant delay beyond ``tau >= 0``.

        The same interface as :meth:`VaryingDelay.check`; ``tau >= 0`` was checked on
        construction.

        Parameters
        ----------
        t_end : float
            Length of the run in seconds (unused).
        h : float
            Step size in seconds (unused).
        """


@dataclass(frozen=True)
class VaryingDelay:
    """A time-varying delay ``tau(t)`` with bound ``tau_max`` and rate bound ``theta < 1``.

    ``func(t)`` returns the delay(s) at ``t``. :meth:`check` verifies Assumption 3 on a
    grid before any simulation starts. :meth:`sinusoid` builds the declarative form
    ``tau(t) = mean + amplitude * sin(omega t)`` used by scenario files.

    Parameters
    ----------
    func : callable
        ``func(t)`` returns the delay(s) in seconds at time ``t`` (seconds): a scalar, or
        one per agent/element, always of the same shape.
    tau_max : float
        Upper bound of ``tau(t)`` in seconds, >= 0.
    theta : float
        Upper bound of the rate ``tau'(t)`` (dimensionless), < 1.

    Raises
    ------
    fomas.errors.InputError
        If ``func`` is not callable, ``tau_max`` is negative or ``theta >= 1``.

    See Also
    --------
    ConstantDelay, DelayBuffer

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
        """The delay ``tau(t) = mean + amplitude * sin(omega t)``.

        Its bounds are ``tau_max = max(mean + amplitude)`` and
        ``theta = max(amplitude) * omega``.

        Parameters
        ----------
        mean : float or array_like of float
            Mean delay(s) in seconds, >= 0 (a scalar or one per agent/element).
        amplitude : float or array_like of float
            Amplitude(s) in seconds, ``0 <= amplitude <= mean`` (so that ``tau >= 0``).
        omega : float
            Angular frequency in rad/s, >= 0.

        Returns
        -------
        VaryingDelay
            The delay, with its ``tau_max`` and ``theta``.

        Raises
        ------
        fomas.errors.InputError
            If an argument is negative or not finite, ``amplitude > mean``, or the
            resulting ``theta`` is not below 1.

        Examples
        --------
        >>> d = VaryingDelay.sinusoid([0.1, 0.2], 0.05, 2.0)
        >>> d(0.0), d.tau_max, d.theta
        (array([0.1, 0.2]), 0.25, 0.1)
        """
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
        """Check ``0 <= tau(t) <= tau_max`` and ``tau'(t) <= theta`` on the run's grid.

        ``tau`` is sampled at ``ceil(t_end / h) + 1`` evenly spaced times of
        ``[0, t_end]`` (at least 2, at most 200001) and ``tau'`` by the differences
        between neighbouring samples.

        Parameters
        ----------
        t_end : float
            Length of the run in seconds, > 0.
        h : float
            Step size in seconds, > 0.

        Raises
        ------
        fomas.errors.InputError
            If ``tau(t)`` is not finite, negative or above ``tau_max`` at a sample, or
            its rate exceeds ``theta`` (Assumption 3) somewhere.
        """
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
    shape : tuple of int
        Shape of one sample (for example ``(R, N, m)``: realizations, agents, inputs).
    capacity : int
        Number of samples kept (a ring), >= 1. For samples pushed every ``h`` and delays
        up to ``tau_max`` use :meth:`for_delay`, which sizes it ``ceil(tau_max / h) + 2``.
    initial : float or array_like of float, optional
        Value returned before any sample is old enough (broadcast to ``shape``).
    time_tol : float, optional
        Time stamps within this many seconds of ``t - tau`` count as old enough
        (absorbs round-off of grid times).

    Raises
    ------
    fomas.errors.InputError
        If ``capacity`` is not an integer >= 1 or ``initial`` is not finite.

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
        """A buffer just long enough for delays up to ``tau_max`` with samples every ``h``.

        Its capacity is ``ceil(tau_max / h) + 2`` samples.

        Parameters
        ----------
        shape : tuple of int
            Shape of one sample.
        tau_max : float
            Largest delay that will be queried, in seconds, >= 0.
        h : float
            Time between pushed samples, in seconds, > 0.
        **kw
            ``initial`` and ``time_tol``, passed to :class:`DelayBuffer`.

        Returns
        -------
        DelayBuffer
            The empty buffer.

        Raises
        ------
        fomas.errors.InputError
            If ``tau_max`` is negative or ``h`` is not a positive number.

        Examples
        --------
        >>> DelayBuffer.for_delay((2,), tau_max=0.2, h=0.1).capacity
        4
        """
        tau_max = float(_nonneg("tau_max", tau_max))
        h = positive_float("h", h)
        return cls(shape, math.ceil(tau_max / h - 1e-9) + 2, **kw)

    def push(self, t: float, sample: Any) -> None:
        """Append ``sample`` with time stamp ``t`` (stamps must not decrease).

        When the buffer is full, the oldest sample is overwritten.

        Parameters
        ----------
        t : float
            Time stamp in seconds, >= the previous one.
        sample : array_like of float
            The signal at ``t``, with ``prod(shape)`` entries (of shape ``shape``).

        Raises
        ------
        fomas.errors.SolverError
            If ``t`` is older than the previous time stamp.
        """
        if self.count and t < self.stamps[(self.count - 1) % self.capacity]:
            raise SolverError(f"delay buffer: time stamp {t} is older than the previous one")
        k = self.count % self.capacity
        self.data[k] = np.asarray(sample, dtype=float).reshape(-1)
        self.stamps[k] = t
        self.count += 1

    def get(self, t: float, tau: Any) -> np.ndarray:
        """Latest sample with stamp ``<= t - tau`` for every element (``tau`` broadcast).

        Elements for which no sample is old enough get ``initial``.

        Parameters
        ----------
        t : float
            Query time in seconds.
        tau : float or array_like of float
            Delay(s) in seconds, >= 0: a scalar, or an array broadcastable to ``shape``
            (one delay per element, for example per agent).

        Returns
        -------
        numpy.ndarray
            Shape ``shape``: the delayed signal (a new array).

        Raises
        ------
        fomas.errors.InputError
            If a delay is negative.
        fomas.errors.SolverError
            If a delay reaches back past the oldest kept sample after older ones were
            overwritten (the buffer is too short: size it with :meth:`for_delay`).
        """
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
