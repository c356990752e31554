r"""Control laws (SPEC §4): what a follower commands from its measured error.

Every law sees, per follower, the measured state ``v``, the reference estimate
``y_hat``, the error ``e = v - y_hat`` and the surface ``s = C e``, and returns the
command ``u_i0`` (before delay, saturation and faults, the actuator stages that wrap
it). Each law is a :class:`fomas.parts.Part` of slot ``"law"``: its kernels compute
one follower's command (see :mod:`fomas.parts` for the contract).

* :class:`PlainLaw`: ``u = -K s`` (the paper's examples).
* :class:`~fomas.control.sliding_mode.SlidingModeLaw`: the fault-tolerant law of eq. 9
  with its adaptive estimates.
* :class:`SaturatedLinearLaw`: Theorem 2's ``u = sat(-K e)`` (the bound is part of the law).
* :class:`~fomas.control.protocol.LinearProtocol`: the classical containment protocol
  on received neighbour states.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from fomas._checks import finite_array
from fomas._jit import kernel, mn, mx, row_dot
from fomas.errors import InputError
from fomas.parts import Context, Part

__all__ = ["PlainLaw", "SaturatedLinearLaw", "gain_matrix", "surface_matrix"]


def surface_matrix(C: Any, n: int, m: int) -> np.ndarray:
    """``C`` as an ``(m, n)`` matrix, checked."""
    C = finite_array("C", C)
    if C.ndim == 1:
        C = C[None, :]
    if C.shape != (m, n):
        raise InputError(f"`C` must have shape (m, n) = ({m}, {n}), got {C.shape}")
    return C


def gain_matrix(name: str, K: Any, m: int) -> np.ndarray:
    """A gain as an ``(m, m)`` matrix: a number (times the identity), ``m`` numbers (a
    diagonal) or the matrix itself, checked."""
    K = finite_array(name, K)
    if K.ndim == 0:
        return K * np.eye(m)
    if K.ndim == 1 and K.size == m:
        return np.diag(K)
    if K.shape != (m, m):
        raise InputError(f"`{name}` must be a number, {m} numbers or an ({m}, {m}) matrix")
    return K


def state_gain(K: Any, n: int, m: int) -> np.ndarray:
    """A gain on the state (or the disagreement) as an ``(m, n)`` matrix, checked."""
    K = finite_array("K", K)
    if K.shape != (m, n):
        raise InputError(f"`K` must have shape (m, n) = ({m}, {n}), got {K.shape}")
    return K


@kernel
def law_args(io, r, i, vm, yh, est, lin):
    """The law's ``x`` for follower ``i`` of realization ``r`` (after ``io.e`` is set):
    ``(s, e, v, y_hat, z, est, r_L, s_delayed)`` (see :mod:`fomas.parts`). A law whose
    kernels include ``"args"`` builds its own (the mpc law appends ``r``)."""
    return (io.s[r, i], io.e, vm[r, i], yh[r, i], io.z[r, i], est, lin, io.sdel[r, i])


@kernel
def no_rates(p, x, est, out):
    """A law without states of its own: nothing to integrate."""


class Law(Part):
    """Base of the laws: slot ``"law"``; :meth:`surface` is the ``C`` of ``s = C e``
    (None: the position states); ``needs_z``: the law uses the disagreement with the
    neighbours' messages; ``needs_delayed_s``: the surface ``tau`` ago."""

    slot: ClassVar[str] = "law"
    needs_z: ClassVar[bool] = False

    @property
    def needs_delayed_s(self) -> bool:
        return False

    def surface(self, n: int, m: int) -> np.ndarray | None:
        return None

    def initial(self, ctx: Context) -> np.ndarray:
        """The law's own states at t = 0, per follower (zeros by default)."""
        return np.zeros(sum(s.size for s in self.states(ctx)))

    def estimates(self, states: np.ndarray) -> np.ndarray | None:
        """The recorded states ``(T, R, N, n_states)`` as the results' ``rho_hat``,
        ``f_hat``, ``d_hat`` ``(T, R, N, 3, m)``, or None (a law without estimates)."""
        return None


class PlainParams(NamedTuple):
    K: np.ndarray  # (m, m)


@kernel
def plain_control(p, t, i, x, out):
    """``u = -K s``."""
    for k in range(out.shape[0]):
        out[k] = -row_dot(x[0], p.K, k)


@dataclass(frozen=True)
class PlainLaw(Law):
    """``u = -K s``, ``s = C e``; ``K`` a number, ``m`` numbers or ``(m, m)``; ``C`` ``(m, n)``.

    Examples
    --------
    >>> PlainLaw(K=2.5, C=[1, 0]).name
    'plain'
    """

    K: Any = 1.0
    C: Any = (1.0, 0.0)
    name: str = "plain"
    kernels: ClassVar = {"control": plain_control, "rates": no_rates}

    def surface(self, n: int, m: int) -> np.ndarray:
        return surface_matrix(self.C, n, m)

    def check(self, ctx: Context) -> None:
        surface_matrix(self.C, ctx.n, ctx.m)
        gain_matrix("K", self.K, ctx.m)

    def pack(self, ctx: Context) -> PlainParams:
        return PlainParams(np.ascontiguousarray(gain_matrix("K", self.K, ctx.m), dtype=float))


class SaturatedLinearParams(NamedTuple):
    K: np.ndarray  # (m, n)
    lo: np.ndarray  # (N, m)
    hi: np.ndarray  # (N, m)


@kernel
def saturated_linear_control(p, t, i, x, out):
    """``u = min(max(-K e, u_min), u_max)``."""
    for k in range(out.shape[0]):
        out[k] = mn(mx(-row_dot(x[1], p.K, k), p.lo[i, k]), p.hi[i, k])


@dataclass(frozen=True)
class SaturatedLinearLaw(Law):
    """Theorem 2: ``u = sat(-K e)`` with ``K`` of shape ``(m, n)``, limits ``u_min, u_max``."""

    K: Any = ((1.0, 1.0),)
    u_min: Any = -1.0
    u_max: Any = 1.0
    name: str = "saturated-linear"
    kernels: ClassVar = {"control": saturated_linear_control, "rates": no_rates}
    #: Scenario keys: ``K`` (default all ones); the bounds are the [saturation] table's.
    keys: ClassVar = {"K": "matrix"}

    @classmethod
    def from_table(cls, table: dict, env: dict) -> SaturatedLinearLaw:
        sat = env.get("saturation", {})
        lim = sat.get("limit")
        return cls(
            K=table.get("K", [[1.0] * env["n"]]),
            u_min=sat.get("u_min", -np.asarray(lim) if lim is not None else -1.0),
            u_max=sat.get("u_max", np.asarray(lim) if lim is not None else 1.0),
        )

    def check(self, ctx: Context) -> None:
        from fomas.agents.actuators import Saturation

        state_gain(self.K, ctx.n, ctx.m)
        Saturation(np.asarray(self.u_min, float), np.asarray(self.u_max, float))

    def pack(self, ctx: Context) -> SaturatedLinearParams:
        f64 = lambda a: np.ascontiguousarray(np.broadcast_to(a, (ctx.N, ctx.m)), dtype=float)  # noqa: E731
        return SaturatedLinearParams(
            np.ascontiguousarray(state_gain(self.K, ctx.n, ctx.m), dtype=float),
            f64(np.asarray(self.u_min, float)),
            f64(np.asarray(self.u_max, float)),
        )
