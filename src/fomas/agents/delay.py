"""The input delay as an actuator stage: ``u(t - tau_i(t))``, zero before it arrives.

:class:`InputDelay` wraps a :class:`~fomas.fractional.ConstantDelay` or
:class:`~fomas.fractional.VaryingDelay`. Each step the command in force is pushed into a
ring of the last samples and the one ``lag_i`` steps old is read (zero while none is
old enough). A constant delay has the fixed lag ``ceil(tau / h)``; a time-varying one
takes, every step, the newest sample with time stamp ``<= t - tau_i(t)`` (1e-9 s
tolerance), as :class:`~fomas.fractional.DelayBuffer` does. The same lags delay any
other signal a part asks for (the surface of Theorem 1's ``-H s(t - tau)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from fomas._jit import kernel
from fomas.errors import InputError
from fomas.fractional import ConstantDelay, VaryingDelay
from fomas.parts import Context, Part

__all__ = ["InputDelay"]

_TOL = 1e-9  # s: time stamps this close to t - tau count as old enough


class DelayParams(NamedTuple):
    ring: np.ndarray  # (R, N, H, width): the last H samples
    lag: np.ndarray  # (N,) steps back; > nstep: nothing old enough yet
    uniform: bool  # one lag for every follower (a constant delay)
    h: float  # s, the step (time stamps are nstep * h)


@kernel
def delay_stage(p, r, i, nstep, u_in, out):
    """Push ``u_in`` as step ``nstep``'s sample, read the one ``lag[i]`` steps old."""
    H = p.ring.shape[2]
    ring = p.ring[r, i]
    for k in range(out.shape[0]):
        ring[nstep % H, k] = u_in[k]
    kk = nstep - p.lag[i]
    for k in range(out.shape[0]):
        if kk >= 0:
            out[k] = ring[kk % H, k]
        elif p.uniform:
            out[k] = ring[0, k] * 0.0
        else:
            out[k] = 0.0


@dataclass(frozen=True)
class InputDelay(Part):
    """The delay ``delay`` (constant or varying) on every follower's input.

    The first actuator stage (slot ``"delay"``): follower ``i``'s plant receives
    ``u_i(t - tau_i(t))``, and zero while no command is old enough (see
    :mod:`fomas.agents.delay` for how the lags are taken on the step grid).
    ``InputDelay(ConstantDelay(0.0))`` is no delay; :meth:`fomas.swarm.Swarm.parts`
    wraps the swarm's ``delay`` (or that one) in this stage.

    Parameters
    ----------
    delay : ConstantDelay or VaryingDelay
        The delay ``tau`` (s): one value for every follower or one per follower
        ``(N,)``.

    Examples
    --------
    >>> from dataclasses import replace
    >>> from fomas.fractional import ConstantDelay
    >>> ctx = replace(Context.sizes(N=2, M=1, n=2, m=1), h=0.1, n_steps=10)
    >>> p = InputDelay(ConstantDelay([0.25, 0.1])).pack(ctx)
    >>> p.lag, p.ring.shape  # ceil(tau / h) steps; a ring of (R, N, max lag + 1, m)
    (array([3, 1]), (1, 2, 4, 1))
    """

    delay: ConstantDelay | VaryingDelay
    slot: ClassVar[str] = "delay"
    kernels: ClassVar = {"delay": delay_stage}

    def _tau(self, t: float, N: int) -> np.ndarray:
        tau = np.asarray(self.delay(t), dtype=float).reshape(-1)
        return np.broadcast_to(tau, (N,))

    def check(self, ctx: Context) -> None:
        """Refuse a delay that does not fit the run.

        A :class:`~fomas.fractional.VaryingDelay` is checked on the run's grid
        (``tau`` within ``[0, tau_max]`` and ``tau' <= theta``).

        Parameters
        ----------
        ctx : Context
            The run's context: ``N`` followers, the step ``h`` (s) and ``n_steps``.

        Raises
        ------
        InputError
            If the delay fails its own check over ``[0, n_steps * h]``, or ``tau(0)``
            is neither one value nor one per follower.
        """
        self.delay.check(ctx.n_steps * ctx.h, ctx.h)
        tau = np.asarray(self.delay(0.0), dtype=float)
        if tau.size not in (1, ctx.N):
            raise InputError(
                f"`delay` must be one value or one per follower ({ctx.N}), got {tau.shape}"
            )

    def pack(self, ctx: Context, width: int | None = None, lag: np.ndarray | None = None):
        """The ring of the last samples and the lags, for the kernel.

        Parameters
        ----------
        ctx : Context
            The run's context: ``R`` realizations, ``N`` followers, ``m`` inputs, the
            step ``h`` (s) and ``n_steps``.
        width : int or None, optional
            Channels per sample in the ring (default ``m``). The engine packs a second
            ring of the same width for the delayed surface ``s(t - tau)``.
        lag : numpy.ndarray or None, optional
            ``(N,)`` int64 lags (steps) to use instead of new ones, so that two rings
            share one array of lags (updated in place by the hooks).

        Returns
        -------
        DelayParams
            ``ring``: zeros ``(R, N, H, width)``; ``lag``: ``(N,)`` int64 steps back,
            ``ceil(tau / h)`` for a constant delay (zeros for a varying one, set by
            :meth:`hook`); ``uniform``: one lag for every follower; ``h`` (s). ``H`` is
            ``min(max lag, n_steps) + 1`` for a constant delay and
            ``min(ceil(tau_max / h) + 2, n_steps + 1)`` for a varying one.
        """
        N, h = ctx.N, ctx.h
        if isinstance(self.delay, ConstantDelay):
            lags = np.ceil(self._tau(0.0, N) / h - 1e-9).astype(np.int64)
            # a sample older than the run is never read: the ring needs at most n_steps + 1
            H = int(min(lags.max(), ctx.n_steps)) + 1
            uniform = bool((lags == lags[0]).all())
        else:
            lags = np.zeros(N, dtype=np.int64)
            H = int(min(math.ceil(self.delay.tau_max / h - 1e-9) + 2, ctx.n_steps + 1))
            uniform = False
        w = ctx.m if width is None else int(width)
        return DelayParams(
            np.zeros((ctx.R, N, H, w)), lags if lag is None else lag, uniform, float(h)
        )

    def hook(self, ctx: Context, p: DelayParams):
        """The per-step lags of a varying delay (a constant one's are fixed).

        Parameters
        ----------
        ctx : Context
            The run's context (unused).
        p : DelayParams
            The parameters :meth:`pack` returned; the hook writes into ``p.lag``.

        Returns
        -------
        callable or None
            For a :class:`~fomas.fractional.VaryingDelay`, ``at(t, nstep)``, which sets
            ``p.lag[i]`` so that the sample read is the newest one stamped at or before
            ``t - tau_i(t)`` (1e-9 s tolerance), or to ``nstep + 1`` (nothing old
            enough: the stage gives zero); None for a constant delay.
        """
        if isinstance(self.delay, ConstantDelay):
            return None

        def at(t: float, nstep: int) -> None:
            # the newest time stamp c h <= t - tau (stamps are nstep * h, as t is)
            h = p.h
            thr = t - self._tau(t, p.lag.size) + _TOL
            c = np.minimum(np.floor(thr / h), nstep)
            c = np.where((c + 1 <= nstep) & ((c + 1) * h <= thr), c + 1, c)
            c = np.where((c >= 0) & (c * h > thr), c - 1, c)
            p.lag[:] = np.where(c >= 0, nstep - c, nstep + 1).astype(np.int64)

        return at
