"""Declarative signals and random draws: disturbances, reference inputs, fault profiles.

No user expression is ever evaluated as code: a scenario composes these few forms.
A signal's ``value`` (or ``amplitude``) is broadcast to the shape it drives, so one
number, one value per agent (``(N, 1)``) or per agent and channel (``(N, k)``) all work.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fomas._checks import finite_array
from fomas.errors import InputError

__all__ = ["Constant", "Dist", "Normal", "Signal", "Sinusoid", "Step", "Sum", "Uniform", "draw"]


class Signal:
    """A deterministic function of time; concrete signals are final dataclasses.

    A signal is called as ``signal(t)`` with ``t`` in seconds and returns an array (a
    number, or one value per agent and channel); ``a + b`` is the :class:`Sum` of two
    signals. The subclasses are :class:`Constant`, :class:`Sinusoid`, :class:`Step` and
    :class:`Sum`.

    Examples
    --------
    >>> s = Constant(1.0) + Step(2.0, t0=1.0)
    >>> type(s).__name__, float(s(0.5)), float(s(1.5))
    ('Sum', 1.0, 3.0)
    """

    def __call__(self, t: float) -> np.ndarray:
        raise NotImplementedError

    def table(self, ts) -> np.ndarray:
        """The signal at each of the times ``ts``, stacked: ``table(ts)[k] == self(ts[k])``.

        The values are those of ``self(t)`` bit for bit (the built-in signals evaluate
        the same elementwise formula over all the times at once; any other signal is
        called time by time).

        Parameters
        ----------
        ts : array_like of float, shape (K,)
            The times (s).

        Returns
        -------
        numpy.ndarray
            Shape ``(K, *shape)``, ``shape`` the shape of ``self(t)``.

        Examples
        --------
        >>> Sinusoid(amplitude=[1.0, 2.0], omega=2.0).table([0.0, 0.25]).round(4)
        array([[0.    , 0.    ],
               [0.4794, 0.9589]])
        """
        fast = self._table(ts)
        if fast is not None:
            return fast
        return np.stack([np.asarray(self(float(t)), dtype=float) for t in np.ravel(ts)])

    def _table(self, ts) -> np.ndarray | None:
        """The table in one elementwise evaluation, or None (then time by time)."""
        return None

    def _own(self, cls: type) -> bool:
        """Whether ``self`` is evaluated by ``cls.__call__`` (a subclass may override it)."""
        return type(self).__call__ is cls.__call__

    def __add__(self, other: Signal) -> Sum:
        return Sum((self, other))


@dataclass(frozen=True)
class Constant(Signal):
    """``value`` for all t.

    Parameters
    ----------
    value : float or array_like, default 0.0
        The value, stored as a float array (finite).

    Raises
    ------
    InputError
        If ``value`` is not finite.

    Examples
    --------
    >>> Constant(0.5)(3.0)
    array(0.5)
    """

    value: Any = 0.0

    def __post_init__(self):
        object.__setattr__(self, "value", finite_array("value", self.value))

    def __call__(self, t: float) -> np.ndarray:
        return self.value

    def _table(self, ts) -> np.ndarray | None:
        if not self._own(Constant):
            return None
        k = np.size(ts)
        return np.ascontiguousarray(np.broadcast_to(self.value, (k, *np.shape(self.value))))


@dataclass(frozen=True)
class Sinusoid(Signal):
    """``offset + amplitude * sin(omega t + phase)``.

    Parameters
    ----------
    amplitude : float or array_like, default 1.0
        Amplitude, stored as a float array.
    omega : float, default 1.0
        Angular frequency (rad/s).
    phase : float or array_like, default 0.0
        Phase (rad).
    offset : float or array_like, default 0.0
        Constant added to the sinusoid.

    Raises
    ------
    InputError
        If a parameter is not finite.

    Examples
    --------
    >>> float(Sinusoid(0.1, 0.5)(np.pi))
    0.1
    >>> Sinusoid(amplitude=[1.0, 2.0], omega=np.pi, phase=np.pi / 2)(1.0).round(12)
    array([-1., -2.])
    """

    amplitude: Any = 1.0
    omega: float = 1.0
    phase: Any = 0.0
    offset: Any = 0.0

    def __post_init__(self):
        for name in ("amplitude", "phase", "offset"):
            object.__setattr__(self, name, finite_array(name, getattr(self, name)))
        object.__setattr__(self, "omega", float(finite_array("omega", self.omega)))

    def __call__(self, t: float) -> np.ndarray:
        return self.offset + self.amplitude * np.sin(self.omega * t + self.phase)

    def _table(self, ts) -> np.ndarray | None:
        if not self._own(Sinusoid):
            return None
        nd = max(np.ndim(self.offset), np.ndim(self.amplitude), np.ndim(self.phase))
        t = np.asarray(ts, dtype=float).reshape(-1, *([1] * nd))
        out = self.offset + self.amplitude * np.sin(self.omega * t + self.phase)
        shape = np.broadcast_shapes(np.shape(self.offset), np.shape(self.amplitude),
                                    np.shape(self.phase))  # fmt: skip
        return np.ascontiguousarray(np.broadcast_to(out, (t.shape[0], *shape)))


@dataclass(frozen=True)
class Step(Signal):
    """``value`` from ``t0`` on (0 before).

    Parameters
    ----------
    value : float or array_like, default 1.0
        The value from ``t0`` on, stored as a float array.
    t0 : float, default 0.0
        Time of the step (s); ``t >= t0`` gives ``value``.

    Raises
    ------
    InputError
        If ``value`` or ``t0`` is not finite.

    Examples
    --------
    >>> float(Step(2.0, t0=1.0)(0.5)), float(Step(2.0, t0=1.0)(1.0))
    (0.0, 2.0)
    """

    value: Any = 1.0
    t0: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "value", finite_array("value", self.value))
        object.__setattr__(self, "t0", float(finite_array("t0", self.t0)))

    def __call__(self, t: float) -> np.ndarray:
        return self.value if t >= self.t0 else np.zeros_like(self.value)

    def _table(self, ts) -> np.ndarray | None:
        if not self._own(Step):
            return None
        t = np.asarray(ts, dtype=float).reshape(-1, *([1] * np.ndim(self.value)))
        return np.where(t >= self.t0, self.value, np.zeros_like(self.value)).astype(float)


@dataclass(frozen=True)
class Sum(Signal):
    """The sum of several signals.

    ``a + b`` of two signals builds one. The value at ``t`` is the sum of the terms'
    values (broadcast together), ``0.0`` without terms.

    Parameters
    ----------
    terms : tuple of Signal, default ()
        The signals added.

    Raises
    ------
    InputError
        If a term is not a :class:`Signal`.

    Examples
    --------
    >>> s = Sum((Constant([1.0, 2.0]), Sinusoid(0.5, omega=np.pi / 2)))
    >>> s(1.0)
    array([1.5, 2.5])
    >>> float(Sum()(3.0))
    0.0
    """

    terms: tuple[Signal, ...] = ()

    def __post_init__(self):
        terms = tuple(self.terms)
        for i, s in enumerate(terms):
            if not isinstance(s, Signal):
                raise InputError(f"`terms[{i}]` must be a Signal, got {type(s).__name__}")
        object.__setattr__(self, "terms", terms)

    def __call__(self, t: float) -> np.ndarray:
        out = np.asarray(0.0)
        for s in self.terms:
            out = out + s(t)
        return out

    def _table(self, ts) -> np.ndarray | None:
        if not self._own(Sum):
            return None
        k = np.size(ts)
        tabs = [s.table(ts) for s in self.terms]
        nd = max([tab.ndim - 1 for tab in tabs], default=0)
        out = np.zeros((k, *([1] * nd)))  # the times first, each term's shape right-aligned
        for tab in tabs:
            out = out + tab.reshape(k, *([1] * (nd + 1 - tab.ndim)), *tab.shape[1:])
        return out


# -- random draws (per realization, from its own generator) ---------------------------
class Dist:
    """A distribution to draw a parameter from (per agent, per realization).

    Wherever a parameter accepts a ``Dist`` (initial states, actuator faults), each
    realization draws its own values from its own generator (see :func:`draw`). The
    subclasses are :class:`Uniform` and :class:`Normal`.

    Examples
    --------
    >>> dist = Uniform(-1.0, 1.0)
    >>> isinstance(dist, Dist), draw("x0", dist, np.random.default_rng(0), (2, 3)).shape
    (True, (2, 3))
    """

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Draw an array of shape ``shape`` (the base class draws nothing).

        Parameters
        ----------
        rng : numpy.random.Generator
            Where the random numbers come from.
        shape : tuple of int
            Shape of the draw.

        Returns
        -------
        numpy.ndarray
            The values drawn.

        Raises
        ------
        NotImplementedError
            In the base class; subclasses implement it.
        """
        raise NotImplementedError


@dataclass(frozen=True)
class Uniform(Dist):
    """Uniform on ``[low, high]``.

    Parameters
    ----------
    low : float or array_like, default 0.0
        Lower end, one number or an array broadcasting to the drawn shape.
    high : float or array_like, default 1.0
        Upper end, ``>= low`` everywhere.

    Raises
    ------
    InputError
        If an end is not finite or ``low > high`` somewhere.

    Examples
    --------
    >>> x = Uniform(1.0, 2.0).sample(np.random.default_rng(0), (3,))
    >>> bool(((1 <= x) & (x <= 2)).all())
    True
    """

    low: Any = 0.0
    high: Any = 1.0

    def __post_init__(self):
        lo, hi = finite_array("low", self.low), finite_array("high", self.high)
        if np.any(lo > hi):
            raise InputError(
                f"`low` must be <= `high`, got low = {self.low!r}, high = {self.high!r}"
            )
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    def sample(self, rng, shape):
        """Draw ``low + (high - low) * U`` with ``U`` uniform on ``[0, 1)``.

        Parameters
        ----------
        rng : numpy.random.Generator
            Where the random numbers come from (``rng.random(shape)``).
        shape : tuple of int
            Shape of the draw; ``low`` and ``high`` broadcast against it.

        Returns
        -------
        numpy.ndarray
            The values drawn.
        """
        return self.low + (self.high - self.low) * rng.random(shape)


@dataclass(frozen=True)
class Normal(Dist):
    """Normal with mean ``mean`` and standard deviation ``std`` (not the variance).

    Parameters
    ----------
    mean : float or array_like, default 0.0
        Mean, one number or an array broadcasting to the drawn shape.
    std : float or array_like, default 1.0
        Standard deviation, ``>= 0``.

    Raises
    ------
    InputError
        If a parameter is not finite or ``std`` is negative somewhere.

    Examples
    --------
    >>> x = Normal(mean=1.0, std=0.1).sample(np.random.default_rng(0), (1000,))
    >>> x.shape, bool(abs(x.mean() - 1.0) < 0.01)
    ((1000,), True)
    >>> Normal([1.0, 2.0], 0.0).sample(np.random.default_rng(0), (2, 2))
    array([[1., 2.],
           [1., 2.]])
    """

    mean: Any = 0.0
    std: Any = 1.0

    def __post_init__(self):
        m, s = finite_array("mean", self.mean), finite_array("std", self.std)
        if np.any(s < 0):
            raise InputError(f"`std` must be >= 0, got {self.std!r}")
        object.__setattr__(self, "mean", m)
        object.__setattr__(self, "std", s)

    def sample(self, rng, shape):
        """Draw ``mean + std * Z`` with ``Z`` standard normal.

        Parameters
        ----------
        rng : numpy.random.Generator
            Where the random numbers come from (``rng.standard_normal(shape)``).
        shape : tuple of int
            Shape of the draw; ``mean`` and ``std`` broadcast against it.

        Returns
        -------
        numpy.ndarray
            The values drawn.
        """
        return self.mean + self.std * rng.standard_normal(shape)


def draw(name: str, value: Any, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` broadcast to ``shape``, or drawn from it when it is a :class:`Dist`.

    Parameters
    ----------
    name : str
        The parameter's name, for the error message.
    value : float, array_like or Dist
        A fixed value (broadcast, no random number consumed) or a distribution.
    rng : numpy.random.Generator
        The generator a :class:`Dist` samples from.
    shape : tuple of int
        The shape wanted, e.g. ``(N, n)`` for initial states.

    Returns
    -------
    numpy.ndarray
        A float array: ``value`` broadcast to ``shape`` (a copy), or the distribution's
        sample of that shape.

    Raises
    ------
    InputError
        If a fixed ``value`` is not finite or does not broadcast to ``shape``.

    Examples
    --------
    >>> draw("x0", [1.0, 2.0], np.random.default_rng(0), (2, 2))
    array([[1., 2.],
           [1., 2.]])
    >>> draw("x0", [1.0, 2.0], np.random.default_rng(0), (2, 3))
    Traceback (most recent call last):
    ...
    fomas.errors.InputError: `x0` of shape (2,) does not fit the shape (2, 3)
    """
    if isinstance(value, Dist):
        return np.asarray(value.sample(rng, shape), dtype=float)
    arr = finite_array(name, value)
    try:
        return np.broadcast_to(arr, shape).astype(float)
    except ValueError:
        raise InputError(f"`{name}` of shape {arr.shape} does not fit the shape {shape}") from None
