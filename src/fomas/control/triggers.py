"""Event triggers: when a follower samples its control and broadcasts (SPEC §5).

Between events the control is held (eq. 12). Every follower fires at t = 0. Each
trigger is a :class:`fomas.parts.Part` of slot ``"trigger"`` with two kernels:
``fire`` (the condition) and ``gate`` (may it fire now). Every event trigger takes an
optional minimum dwell time (time regularisation against Zeno behaviour), a gate: no
event fires sooner than ``dwell`` after the previous one of the same follower. The
periodic trigger fires on its schedule (a dwell does not apply to it).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from fomas._checks import finite_array
from fomas._jit import kernel, sumsq, sumsq_diff
from fomas.errors import FomasWarning, InputError
from fomas.parts import Context, Part

__all__ = ["Eq4Trigger", "Periodic", "Theorem3Trigger", "Trigger", "check_lemma5", "lemma5_bound"]


def _nonneg(name, v):
    x = float(finite_array(name, v))
    if x < 0:
        raise InputError(f"`{name}` must be >= 0, got {v!r}")
    return x


class GateParams(NamedTuple):
    dwell: float  # s


@kernel
def gate_dwell(p, t, last_t):
    """A dwell time: no event sooner than ``dwell`` after the previous one (``dwell = 0``:
    always open, since ``last_t <= t``)."""
    return (t - last_t) >= p.dwell - 1e-12


class Trigger(Part):
    """Base of the triggers: slot ``"trigger"``, kernels ``fire`` and ``gate``."""

    slot: ClassVar[str] = "trigger"
    dwell: float = 0.0
    name: str = "trigger"

    def kernel_map(self) -> dict:
        return {"fire": self.kernels["fire"], "gate": gate_dwell}

    def gate_params(self) -> GateParams:
        """The dwell gate's parameters (the dwell wraps every event trigger)."""
        return GateParams(float(self.dwell))


class PeriodicParams(NamedTuple):
    every: int  # steps between events (1: every step)


@kernel
def periodic_fire(p, t, nstep, s, v, v_last):
    """Every ``every`` steps."""
    return nstep % p.every == 0


@dataclass(frozen=True)
class Periodic(Trigger):
    """Time-triggered: every step (``period = 0``) or every ``period`` seconds."""

    period: float = 0.0
    dwell: float = 0.0
    name: str = "periodic"
    kernels: ClassVar = {"fire": periodic_fire}

    def __post_init__(self):
        object.__setattr__(self, "period", _nonneg("period", self.period))
        object.__setattr__(self, "dwell", _nonneg("dwell", self.dwell))

    def gate_params(self) -> GateParams:
        return GateParams(0.0)  # on schedule: a dwell does not apply

    def every(self, h: float) -> int:
        """Steps between events at step ``h`` (s)."""
        return max(1, round(self.period / h)) if self.period > 0 else 1

    def pack(self, ctx: Context) -> PeriodicParams:
        return PeriodicParams(self.every(ctx.h))


class Eq4Params(NamedTuple):
    delta: float


@kernel
def eq4_fire(p, t, nstep, s, v, v_last):
    """``|s|^2 >= delta |v|^2``."""
    return sumsq(s) >= p.delta * sumsq(v)


@dataclass(frozen=True)
class Eq4Trigger(Trigger):
    """The paper's eq. 4 as written: fire when ``|s_i|^2 >= delta |v_i|^2``."""

    delta: float = 0.02
    dwell: float = 0.0
    name: str = "eq4"
    kernels: ClassVar = {"fire": eq4_fire}

    def __post_init__(self):
        object.__setattr__(self, "delta", _nonneg("delta", self.delta))
        object.__setattr__(self, "dwell", _nonneg("dwell", self.dwell))

    def check(self, ctx: Context) -> None:
        if ctx.law_surface:  # Lemma 5 is about the law's own surface
            check_lemma5(self, ctx.C)

    def pack(self, ctx: Context) -> Eq4Params:
        return Eq4Params(float(self.delta))


class Theorem3Params(NamedTuple):
    mu: float
    delta: float


@kernel
def theorem3_fire(p, t, nstep, s, v, v_last):
    """``|v_last - v|^2 >= mu |v|^2 + delta``."""
    return sumsq_diff(v_last, v) >= p.mu * sumsq(v) + p.delta


@dataclass(frozen=True)
class Theorem3Trigger(Trigger):
    """Theorem 3: fire when ``|v_i(t_k) - v_i(t)|^2 >= mu |v_i(t)|^2 + delta``."""

    mu: float = 0.05
    delta: float = 1e-4
    dwell: float = 0.0
    name: str = "theorem3"
    kernels: ClassVar = {"fire": theorem3_fire}

    def __post_init__(self):
        object.__setattr__(self, "mu", _nonneg("mu", self.mu))
        object.__setattr__(self, "delta", _nonneg("delta", self.delta))
        object.__setattr__(self, "dwell", _nonneg("dwell", self.dwell))

    def pack(self, ctx: Context) -> Theorem3Params:
        return Theorem3Params(float(self.mu), float(self.delta))


def lemma5_bound(C: np.ndarray) -> float:
    """Lemma 5's bound ``lambda_min(C^T C) / lambda_max(C^T C)`` on the trigger's ``delta``."""
    ev = np.linalg.eigvalsh(C.T @ C)
    return float(ev[0] / ev[-1]) if ev[-1] > 0 else 0.0


def check_lemma5(trigger: Trigger, C: np.ndarray) -> None:
    """Warn when an eq. 4 trigger's ``delta`` breaks Lemma 5's bound."""
    if isinstance(trigger, Eq4Trigger):
        b = lemma5_bound(C)
        if not trigger.delta < b:
            warnings.warn(
                f"trigger delta = {trigger.delta:g} violates Lemma 5's bound delta < "
                f"lambda_min(C^T C) / lambda_max(C^T C) = {b:g} (C = {C.tolist()}); the "
                "paper's guarantee does not apply",
                FomasWarning,
                stacklevel=3,
            )
