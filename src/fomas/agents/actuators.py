"""Actuator models that wrap the controller's command: faults and saturation (SPEC §2).

What reaches follower ``i``'s plant is ``rho_i(t) * sat(u_i(t - tau_i)) + f_i(t)``
(+ the state-dependent fault ``Delta_i v_i`` of Assumption 4 after its onset): the
stages delay (:mod:`fomas.agents.delay`), :class:`Saturation` and
:class:`ActuatorFault`, each a :class:`fomas.parts.Part` with its kernel, in this order.
Each parameter may be a number, one value per follower (``(N, 1)``) or per follower
and channel (``(N, m)``), or a :class:`~fomas.agents.signals.Dist` drawn per
realization.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from fomas._checks import finite_array, fits
from fomas._jit import kernel, mn, mx, row_dot
from fomas.agents.signals import Dist, Signal, draw
from fomas.errors import InputError
from fomas.parts import Context, Part

__all__ = ["ActuatorFault", "Saturation"]


class FaultParams(NamedTuple):
    rho: np.ndarray  # (R, N, m), in force from rho_onset
    rho_onset: float
    bias: np.ndarray  # (R, N, m), from bias_onset
    bias_onset: float
    profile: np.ndarray  # (N or 1, m or 1): bias_signal(t), updated every step
    has_profile: bool
    Delta: np.ndarray  # (N or 1, m, n)
    has_delta: bool
    Delta_onset: float
    Dv: np.ndarray  # (m,) scratch


@kernel
def fault_stage(p, t, r, i, u_in, out):
    """``rho u + f`` (``rho = 1`` before its onset, ``f = 0`` before its own)."""
    pi = i if p.profile.shape[0] > 1 else 0
    for k in range(out.shape[0]):
        rho = p.rho[r, i, k] if t >= p.rho_onset else 1.0
        b = 0.0
        if t >= p.bias_onset:
            b = p.bias[r, i, k]
            if p.has_profile:
                b = b * p.profile[pi, k if p.profile.shape[1] > 1 else 0]
        out[k] = rho * u_in[k] + b


@kernel
def fault_state(p, t, i, v, B, acc):
    """``acc += B (Delta v)`` after ``Delta_onset`` (the state-dependent fault)."""
    if not p.has_delta or t < p.Delta_onset:
        return
    D = p.Delta[i if p.Delta.shape[0] > 1 else 0]
    for k in range(D.shape[0]):
        p.Dv[k] = row_dot(v, D, k)
    for k in range(acc.shape[0]):
        acc[k] = acc[k] + row_dot(p.Dv, B, k)


@dataclass(frozen=True)
class ActuatorFault(Part):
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
    slot: ClassVar[str] = "fault"
    kernels: ClassVar = {"fault": fault_stage, "fault_state": fault_state}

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

    def check(self, ctx: Context) -> None:
        m = ctx.m
        for name, v in (("fault.rho", self.rho), ("fault.bias", self.bias)):
            if not isinstance(v, Dist):
                fits(name, v, (ctx.N, m), f"one value or one per input (m = {m})")
        if self.bias_signal is not None:
            fits(
                "fault.bias_signal", self.bias_signal(0.0), (ctx.N, m), "one value or one per input"
            )
        if self.Delta is not None and self.Delta.shape[-2:] != (ctx.m, ctx.n):
            raise InputError(
                f"`Delta` must have shape (m, n) = ({ctx.m}, {ctx.n}), got {self.Delta.shape}"
            )

    def pack(self, ctx: Context) -> FaultParams:
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        R, N, m, n = ctx.R, ctx.N, ctx.m, ctx.n
        prof = self._profile(0.0) if self.bias_signal is not None else np.ones((1, 1))
        D = np.zeros((1, m, n)) if self.Delta is None else f64(self.Delta).reshape(-1, m, n)
        return FaultParams(
            rho=f64(np.broadcast_to(ctx.rho, (R, N, m))),
            rho_onset=float(self.rho_onset),
            bias=f64(np.broadcast_to(ctx.bias, (R, N, m))),
            bias_onset=float(self.bias_onset),
            profile=prof,
            has_profile=self.bias_signal is not None,
            Delta=D,
            has_delta=self.Delta is not None,
            Delta_onset=float(self.Delta_onset),
            Dv=np.zeros(m),
        )

    def _profile(self, t: float) -> np.ndarray:
        a = np.asarray(self.bias_signal(t), dtype=float)
        return np.ascontiguousarray(a.reshape(1, -1) if a.ndim < 2 else a)

    def hook(self, ctx: Context, p: FaultParams):
        """With a ``bias_signal``: its value at every step's ``t``."""
        if self.bias_signal is None:
            return None

        def at(t: float, nstep: int) -> None:
            p.profile[...] = self._profile(t)

        return at


class SaturationParams(NamedTuple):
    lo: np.ndarray  # (N, m)
    hi: np.ndarray  # (N, m)
    active: bool


@kernel
def saturation_stage(p, i, u_in, out, saturated):
    """``min(max(u, u_min), u_max)``; ``saturated[k] = 1`` where ``u`` was beyond a bound."""
    for k in range(out.shape[0]):
        u = u_in[k]
        if p.active:
            out[k] = mn(mx(u, p.lo[i, k]), p.hi[i, k])
            saturated[k] = 1.0 if (u > p.hi[i, k]) or (u < p.lo[i, k]) else 0.0
        else:
            out[k] = u
            saturated[k] = 0.0


@dataclass(frozen=True)
class Saturation(Part):
    """Component-wise ``u_min <= u <= u_max`` (symmetric ``±limit`` by default).

    Examples
    --------
    >>> Saturation.symmetric(1.2).u_max
    array(1.2)
    >>> Saturation(1.0, -1.0)
    Traceback (most recent call last):
    ...
    fomas.errors.InputError: `u_min` must be <= `u_max`, got u_min = 1.0, u_max = -1.0
    """

    u_min: Any = -np.inf
    u_max: Any = np.inf
    slot: ClassVar[str] = "saturation"
    kernels: ClassVar = {"saturation": saturation_stage}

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

    def check(self, ctx: Context) -> None:
        for name, v in (("saturation.u_min", self.u_min), ("saturation.u_max", self.u_max)):
            fits(name, v, (ctx.N, ctx.m), f"one value or one per input (m = {ctx.m})")

    def pack(self, ctx: Context) -> SaturationParams:
        f64 = lambda a: np.ascontiguousarray(np.broadcast_to(a, (ctx.N, ctx.m)), dtype=float)  # noqa: E731
        return SaturationParams(f64(self.u_min), f64(self.u_max), self.active)
