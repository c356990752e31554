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

    The last actuator stage (slot ``"fault"``, after the delay and :class:`Saturation`):
    input ``k`` of follower ``i`` reaches the plant as ``rho_ik * u_ik + f_ik``, where
    ``rho = 1`` before ``rho_onset`` and ``f = 0`` before ``bias_onset``; with a
    ``bias_signal`` the bias is ``f_ik * bias_signal(t)``. With ``Delta``, the plant's
    derivative also gains ``B_i Delta_i v_i`` from ``Delta_onset`` on. The default is
    no fault.

    Parameters
    ----------
    rho : float, array_like or Dist, default 1.0
        Effectiveness in [0, 1] after ``rho_onset`` (1 before): one number, one per
        follower ``(N, 1)`` or one per follower and input ``(N, m)``, or a
        :class:`~fomas.agents.signals.Dist` drawn per realization (by :meth:`draw`,
        then clipped to [0, 1]).
    rho_onset : float, default 0.0
        Time (s, >= 0) from which ``rho`` acts.
    bias : float, array_like or Dist, default 0.0
        Additive actuator bias ``f_i`` after ``bias_onset``, in the units of the input;
        shapes as for ``rho``.
    bias_onset : float, default 0.0
        Time (s, >= 0) from which the bias acts.
    bias_signal : Signal or None, default None
        Optional time profile multiplying the bias (e.g. a
        :class:`~fomas.agents.signals.Sinusoid`), evaluated at every step; its value is
        one number, one per input ``(m,)`` or one per follower and input ``(N, m)``.
    Delta : array_like or None, default None
        Gain of the state-dependent fault ``Delta v``: ``(m, n)`` shared by the
        followers, or ``(N, m, n)`` one per follower.
    Delta_onset : float, default 0.0
        Time (s, >= 0) from which ``Delta v`` acts.

    Raises
    ------
    InputError
        If a value is not finite, a fixed ``rho`` lies outside [0, 1] or an onset is
        negative.

    See Also
    --------
    Saturation : The stage before this one.

    Examples
    --------
    >>> ActuatorFault(rho=0.8, bias=0.1).rho
    0.8
    >>> from fomas.agents import Uniform
    >>> fault = ActuatorFault(rho=Uniform(0.5, 0.9), bias=[[0.1], [0.2]], bias_onset=2.0)
    >>> rho, bias = fault.draw(np.random.default_rng(0), N=2, m=1)
    >>> rho.shape, bool(((0.5 <= rho) & (rho <= 0.9)).all()), bias.ravel().tolist()
    ((2, 1), True, [0.1, 0.2])
    >>> ActuatorFault(rho=1.2)
    Traceback (most recent call last):
    ...
    fomas.errors.InputError: `rho` (actuator effectiveness) must be in [0, 1], got 1.2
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
                shown = r.item() if r.ndim == 0 else r.tolist()
                raise InputError(f"`rho` (actuator effectiveness) must be in [0, 1], got {shown!r}")
        if not isinstance(self.bias, Dist):
            finite_array("bias", self.bias)
        for name in ("rho_onset", "bias_onset", "Delta_onset"):
            v = float(finite_array(name, getattr(self, name)))
            if v < 0:
                raise InputError(f"`{name}` must be >= 0, got {v!r}")
        if self.Delta is not None:
            object.__setattr__(self, "Delta", finite_array("Delta", self.Delta))

    def draw(self, rng: np.random.Generator, N: int, m: int) -> tuple[np.ndarray, np.ndarray]:
        """``(rho, bias)`` of one realization, each of shape ``(N, m)``.

        A fixed value is broadcast (no random number is consumed); a
        :class:`~fomas.agents.signals.Dist` is sampled from ``rng``, ``rho`` first. A
        drawn ``rho`` reaching past [0, 1] is clipped to [0, 1].

        Parameters
        ----------
        rng : numpy.random.Generator
            The realization's generator (the engine passes its stream 0, after the
            initial states are drawn).
        N : int
            Number of followers.
        m : int
            Number of inputs per follower.

        Returns
        -------
        rho : numpy.ndarray
            ``(N, m)`` effectiveness, in [0, 1].
        bias : numpy.ndarray
            ``(N, m)`` bias.

        Raises
        ------
        InputError
            If a fixed ``rho`` or ``bias`` does not broadcast to ``(N, m)``.
        """
        rho = draw("rho", self.rho, rng, (N, m))
        if np.any(rho < 0) or np.any(rho > 1):
            rho = np.clip(rho, 0.0, 1.0)  # a distribution reaching past [0, 1] is clipped
        bias = draw("bias", self.bias, rng, (N, m))
        return rho, bias

    def check(self, ctx: Context) -> None:
        """Refuse values that do not fit the swarm's sizes.

        Parameters
        ----------
        ctx : Context
            The swarm's sizes (``N`` followers, ``n`` states, ``m`` inputs).

        Raises
        ------
        InputError
            If a fixed ``rho`` or ``bias``, or ``bias_signal(0)``, does not broadcast to
            ``(N, m)``, or ``Delta`` is neither ``(m, n)`` nor ``(N, m, n)``.
        """
        m = ctx.m
        for name, v in (("fault.rho", self.rho), ("fault.bias", self.bias)):
            if not isinstance(v, Dist):
                fits(name, v, (ctx.N, m), f"one value or one per input (m = {m})")
        if self.bias_signal is not None:
            fits(
                "fault.bias_signal", self.bias_signal(0.0), (ctx.N, m), "one value or one per input"
            )
        if self.Delta is not None and (
            self.Delta.shape[-2:] != (ctx.m, ctx.n)
            or self.Delta.ndim > 3
            or (self.Delta.ndim == 3 and self.Delta.shape[0] not in (1, ctx.N))
        ):
            raise InputError(
                f"`Delta` must have shape (m, n) = ({ctx.m}, {ctx.n}), or (N, m, n) = "
                f"({ctx.N}, {ctx.m}, {ctx.n}) one per follower, got {self.Delta.shape}"
            )

    def pack(self, ctx: Context) -> FaultParams:
        """The kernels' parameters, from the realizations' drawn faults in ``ctx``.

        Parameters
        ----------
        ctx : Context
            The run's context; its ``rho`` and ``bias`` ``(R, N, m)`` are the values
            :meth:`draw` gave for each realization.

        Returns
        -------
        FaultParams
            ``rho`` and ``bias`` as ``(R, N, m)`` float arrays, the three onsets (s),
            the bias profile at ``t = 0`` (``(1, 1)`` ones without a ``bias_signal``),
            ``Delta`` as ``(1 or N, m, n)`` (zeros without one) and an ``(m,)`` work
            array.
        """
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
        """The per-step refresh of the bias profile, with a ``bias_signal``.

        Parameters
        ----------
        ctx : Context
            The run's context (unused).
        p : FaultParams
            The parameters :meth:`pack` returned; the hook writes into ``p.profile``.

        Returns
        -------
        callable or None
            ``at(t, nstep)``, which stores ``bias_signal(t)`` (``t`` in s) in
            ``p.profile`` before each step; None without a ``bias_signal``.
        """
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

    The actuator stage of slot ``"saturation"``, between the input delay and
    :class:`ActuatorFault`: each input becomes ``min(max(u, u_min), u_max)``, and the
    law is told which channels were beyond a bound. The default (infinite bounds) is
    no saturation.

    Parameters
    ----------
    u_min : float or array_like, default -inf
        Lower bound, in the units of the input: one number, one per input ``(m,)`` or
        one per follower and input ``(N, m)``. Stored as a float array.
    u_max : float or array_like, default inf
        Upper bound, shapes as for ``u_min``; ``u_min < u_max`` everywhere.

    Raises
    ------
    InputError
        If a bound is NaN, or ``u_min >= u_max`` somewhere (equal bounds leave the
        input no room).

    See Also
    --------
    Saturation.symmetric : The bounds ``±limit``.

    Examples
    --------
    >>> Saturation.symmetric(1.2).u_max
    array(1.2)
    >>> Saturation(u_min=[-1.0, 0.0], u_max=2.0).active, Saturation().active
    (True, False)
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
        """The saturation ``-limit <= u <= limit``.

        Parameters
        ----------
        limit : float or array_like
            Finite bound ``> 0``: one number, one per input ``(m,)`` or one per follower
            and input ``(N, m)``.

        Returns
        -------
        Saturation
            With ``u_min = -limit`` and ``u_max = limit``.

        Raises
        ------
        InputError
            If ``limit`` is not finite or not ``> 0`` somewhere.

        Examples
        --------
        >>> sat = Saturation.symmetric([1.0, 2.0])
        >>> sat.u_min, sat.u_max
        (array([-1., -2.]), array([1., 2.]))
        """
        lim = finite_array("limit", limit)
        if np.any(lim <= 0):
            raise InputError(
                f"`limit` must be > 0 (a limit of 0 makes the input identically zero), "
                f"got {limit!r}"
            )
        return cls(-lim, lim)

    @property
    def active(self) -> bool:
        """Whether some bound is finite (otherwise the stage passes the input through)."""
        return bool(np.isfinite(self.u_min).any() or np.isfinite(self.u_max).any())

    def check(self, ctx: Context) -> None:
        """Refuse bounds that do not fit the swarm's sizes.

        Parameters
        ----------
        ctx : Context
            The swarm's sizes (``N`` followers, ``m`` inputs).

        Raises
        ------
        InputError
            If ``u_min`` or ``u_max`` does not broadcast to ``(N, m)``.
        """
        for name, v in (("saturation.u_min", self.u_min), ("saturation.u_max", self.u_max)):
            fits(name, v, (ctx.N, ctx.m), f"one value or one per input (m = {ctx.m})")

    def pack(self, ctx: Context) -> SaturationParams:
        """The kernel's parameters.

        Parameters
        ----------
        ctx : Context
            The swarm's sizes (``N`` followers, ``m`` inputs).

        Returns
        -------
        SaturationParams
            The bounds ``lo``, ``hi`` broadcast to ``(N, m)`` float arrays, and
            ``active``.
        """
        f64 = lambda a: np.ascontiguousarray(np.broadcast_to(a, (ctx.N, ctx.m)), dtype=float)  # noqa: E731
        return SaturationParams(f64(self.u_min), f64(self.u_max), self.active)
