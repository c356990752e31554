"""A proportional-integral law on the sliding surface: a fomas plug-in (see README.md).

``u = -Kp s - Ki z`` with ``z' = s`` (order 1), ``s = C e``; the integral stops while a
channel is saturated (conditional integration). The contract is :mod:`fomas.parts`:
the class says which kernels are its behaviour, packs its parameters, declares its
state; the kernels compute one follower's command and the rate of its state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from fomas._jit import kernel
from fomas.control.laws import Law, gain_matrix, surface_matrix
from fomas.parts import Context, StateSpec

__all__ = ["SurfacePI"]


class PIParams(NamedTuple):
    Kp: np.ndarray  # (m, m)
    Ki: np.ndarray  # (m, m)


@kernel
def pi_control(p, t, i, x, out):
    """``u = -Kp s - Ki z`` for one follower (``x[0]`` the surface, ``x[5]`` its states)."""
    s, z = x[0], x[5]
    for k in range(out.shape[0]):
        acc = 0.0
        for j in range(s.shape[0]):
            acc = acc + p.Kp[k, j] * s[j] + p.Ki[k, j] * z[j]
        out[k] = -acc


@kernel
def pi_rates(p, x, z, out):
    """``z' = s``, zero on a saturated channel (``x = (s, u_sat, saturated)``)."""
    s, saturated = x[0], x[2]
    for k in range(out.shape[0]):
        out[k] = 0.0 if saturated[k] != 0.0 else s[k]


@dataclass(frozen=True)
class SurfacePI(Law):
    """``u = -Kp s - Ki integral(s)``, ``s = C e``; each gain a number, ``m`` numbers or
    an ``(m, m)`` matrix."""

    Kp: Any = 1.0
    Ki: Any = 0.5
    C: Any = (1.0, 0.0)
    name: str = "pi"
    kernels: ClassVar = {"control": pi_control, "rates": pi_rates}

    def surface(self, n: int, m: int) -> np.ndarray:
        return surface_matrix(self.C, n, m)

    def check(self, ctx: Context) -> None:
        surface_matrix(self.C, ctx.n, ctx.m)
        gain_matrix("Kp", self.Kp, ctx.m)
        gain_matrix("Ki", self.Ki, ctx.m)

    def states(self, ctx: Context) -> tuple[StateSpec, ...]:
        return (StateSpec("est", ctx.m, 1.0),)  # the integral of s, order 1

    def pack(self, ctx: Context) -> PIParams:
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        m = ctx.m
        return PIParams(f64(gain_matrix("Kp", self.Kp, m)), f64(gain_matrix("Ki", self.Ki, m)))
