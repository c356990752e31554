"""Actuator models that wrap the controller's command: faults and saturation (SPEC §2).

What reaches follower ``i``'s plant is ``rho_i(t) * sat(u_i(t - tau_i)) + f_i(t)``
(+ the state-dependent fault ``Delta_i v_i`` of Assumption 4 after its onset).
Each parameter may be a number, one value per follower (``(N, 1)``) or per follower
and channel (``(N, m)``), or a :class:`~fomas.agents.signals.Dist` drawn per
realization.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fomas._checks import finite_array
from fomas.agents.signals import Dist, Signal, draw
from fomas.errors import InputError

__all__ = ["ActuatorFault", "Saturation"]


@dataclass(frozen=True)
class ActuatorFault:
    """Partial loss of effectiveness, bias and a state-dependent fault, each with an onset.

    Parameters
    ----------
    rho
        Effectiveness in [0, 1] after ``rho_onset`` (1 before).
    bias
        Additive actuator bias ``f_i`` after ``bias_onset``.
    bias_signal
        Optional time profile multiplying the bias (e.g. a :class:`Sinusoid`).
    Delta
        ``(m, n)`` (or ``(N, m, n)``) gain of the state-dependent fault ``Delta v``.

    Examples
    --------
    >>> ActuatorFault(rho=0.8, bias=0.1).rho
    0.8
    """

    rho: Any = 1.0
    rho_onset: float = 0.0
    bias: Any = 0.0
    bias_onset: float = 0.0
    bias_signal: Signal | None = None
    Delta: Any = None
    Delta_onset: float = 0.0

    def __post_init__(self):
        if not isinstance(self.rho, Dist):
            r = finite_array("rho", self.rho)
            if np.any(r < 0) or np.any(r > 1):
                raise InputError(
                    f"`rho` (actuator effectiveness) must be in [0, 1], got {self.rho!r}"
                )
        if not isinstance(self.bias, Dist):
            finite_array("bias", self.bias)
        for name in ("rho_onset", "bias_onset", "Delta_onset"):
            v = float(finite_array(name, getattr(self, name)))
            if v < 0:
                raise InputError(f"`{name}` must be >= 0, got {v!r}")
        if self.Delta is not None:
            object.__setattr__(self, "Delta", finite_array("Delta", self.Delta))

    def draw(self, rng: np.random.Generator, N: int, m: int) -> tuple[np.ndarray, np.ndarray]:
        """``(rho, bias)`` of shape ``(N, m)`` for one realization."""
        rho = draw("rho", self.rho, rng, (N, m))
        if np.any(rho < 0) or np.any(rho > 1):
            rho = np.clip(rho, 0.0, 1.0)  # a distribution reaching past [0, 1] is clipped
        bias = draw("bias", self.bias, rng, (N, m))
        return rho, bias


@dataclass(frozen=True)
class Saturation:
    """Component-wise ``u_min <= u <= u_max`` (symmetric ``±limit`` by default).

    Examples
    --------
    >>> Saturation.symmetric(1.2)(np.array([2.0, -0.5, -3.0]))
    array([ 1.2, -0.5, -1.2])
    >>> Saturation(1.0, -1.0)
    Traceback (most recent call last):
    ...
    fomas.errors.InputError: `u_min` must be <= `u_max`, got u_min = 1.0, u_max = -1.0
    """

    u_min: Any = -np.inf
    u_max: Any = np.inf

    def __post_init__(self):
        lo = np.asarray(self.u_min, dtype=float)
        hi = np.asarray(self.u_max, dtype=float)
        if np.isnan(lo).any() or np.isnan(hi).any():
            raise InputError("`u_min` and `u_max` must be numbers, got NaN")
        if np.any(lo > hi):
            raise InputError(
                f"`u_min` must be <= `u_max`, got u_min = {self.u_min!r}, u_max = {self.u_max!r}"
            )
        if np.any(lo == hi):
            raise InputError(
                f"`u_min` must be < `u_max`: equal bounds leave the input no room (it is the "
                f"constant bound whatever the controller asks), got u_min = {self.u_min!r}, "
                f"u_max = {self.u_max!r}"
            )
        object.__setattr__(self, "u_min", lo)
        object.__setattr__(self, "u_max", hi)

    @classmethod
    def symmetric(cls, limit: Any) -> Saturation:
        lim = finite_array("limit", limit)
        if np.any(lim <= 0):
            raise InputError(
                f"`limit` must be > 0 (a limit of 0 makes the input identically zero), "
                f"got {limit!r}"
            )
        return cls(-lim, lim)

    @property
    def active(self) -> bool:
        return bool(np.isfinite(self.u_min).any() or np.isfinite(self.u_max).any())

    def __call__(self, u: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(u, self.u_min), self.u_max)
