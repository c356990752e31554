"""Event triggers: when a follower samples its control and broadcasts (SPEC §5).

Between events the control is held (eq. 12). Every trigger takes an optional minimum
dwell time (time regularisation against Zeno behaviour): no event fires sooner than
``dwell`` after the previous one of the same follower. Every follower fires at t = 0.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from fomas._checks import finite_array
from fomas.errors import FomasWarning, InputError

__all__ = ["Eq4Trigger", "Periodic", "Theorem3Trigger", "Trigger", "lemma5_bound"]


def _nonneg(name, v):
    x = float(finite_array(name, v))
    if x < 0:
        raise InputError(f"`{name}` must be >= 0, got {v!r}")
    return x


class Trigger:
    """Decides, at each step, which followers fire; concrete triggers are final."""

    dwell: float = 0.0
    name: str = "trigger"

    def condition(self, s, v, v_last) -> np.ndarray:
        raise NotImplementedError


@dataclass(frozen=True)
class Periodic(Trigger):
    """Time-triggered: every step (``period = 0``) or every ``period`` seconds."""

    period: float = 0.0
    dwell: float = 0.0
    name: str = "periodic"

    def __post_init__(self):
        object.__setattr__(self, "period", _nonneg("period", self.period))
        object.__setattr__(self, "dwell", _nonneg("dwell", self.dwell))

    def condition(self, s, v, v_last):
        return np.ones(s.shape[:-1], dtype=bool)


@dataclass(frozen=True)
class Eq4Trigger(Trigger):
    """The paper's eq. 4 as written: fire when ``|s_i|^2 >= delta |v_i|^2``."""

    delta: float = 0.02
    dwell: float = 0.0
    name: str = "eq4"

    def __post_init__(self):
        object.__setattr__(self, "delta", _nonneg("delta", self.delta))
        object.__setattr__(self, "dwell", _nonneg("dwell", self.dwell))

    def condition(self, s, v, v_last):
        return np.sum(s * s, axis=-1) >= self.delta * np.sum(v * v, axis=-1)


@dataclass(frozen=True)
class Theorem3Trigger(Trigger):
    """Theorem 3: fire when ``|v_i(t_k) - v_i(t)|^2 >= mu |v_i(t)|^2 + delta``."""

    mu: float = 0.05
    delta: float = 1e-4
    dwell: float = 0.0
    name: str = "theorem3"

    def __post_init__(self):
        object.__setattr__(self, "mu", _nonneg("mu", self.mu))
        object.__setattr__(self, "delta", _nonneg("delta", self.delta))
        object.__setattr__(self, "dwell", _nonneg("dwell", self.dwell))

    def condition(self, s, v, v_last):
        d = v_last - v
        return np.sum(d * d, axis=-1) >= self.mu * np.sum(v * v, axis=-1) + self.delta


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
