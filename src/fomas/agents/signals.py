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
    """A deterministic function of time; concrete signals are final dataclasses."""

    def __call__(self, t: float) -> np.ndarray:
        raise NotImplementedError

    def __add__(self, other: Signal) -> Sum:
        return Sum((self, other))


@dataclass(frozen=True)
class Constant(Signal):
    """``value`` for all t.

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


@dataclass(frozen=True)
class Sinusoid(Signal):
    """``offset + amplitude * sin(omega t + phase)``.

    Examples
    --------
    >>> float(Sinusoid(0.1, 0.5)(np.pi))
    0.1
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


@dataclass(frozen=True)
class Step(Signal):
    """``value`` from ``t0`` on (0 before).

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


@dataclass(frozen=True)
class Sum(Signal):
    """The sum of several signals."""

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


# -- random draws (per realization, from its own generator) ---------------------------
class Dist:
    """A distribution to draw a parameter from (per agent, per realization)."""

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        raise NotImplementedError


@dataclass(frozen=True)
class Uniform(Dist):
    """Uniform on ``[low, high]``.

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
        return self.low + (self.high - self.low) * rng.random(shape)


@dataclass(frozen=True)
class Normal(Dist):
    """Normal with mean ``mean`` and standard deviation ``std`` (not the variance)."""

    mean: Any = 0.0
    std: Any = 1.0

    def __post_init__(self):
        m, s = finite_array("mean", self.mean), finite_array("std", self.std)
        if np.any(s < 0):
            raise InputError(f"`std` must be >= 0, got {self.std!r}")
        object.__setattr__(self, "mean", m)
        object.__setattr__(self, "std", s)

    def sample(self, rng, shape):
        return self.mean + self.std * rng.standard_normal(shape)


def draw(name: str, value: Any, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` broadcast to ``shape``, or drawn from it when it is a :class:`Dist`."""
    if isinstance(value, Dist):
        return np.asarray(value.sample(rng, shape), dtype=float)
    arr = finite_array(name, value)
    try:
        return np.broadcast_to(arr, shape).astype(float)
    except ValueError:
        raise InputError(f"`{name}` of shape {arr.shape} does not fit the shape {shape}") from None
