"""Sensor adversity: GPS spoofing and Gaussian measurement noise (SPEC §2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fomas._checks import finite_array
from fomas.errors import InputError

__all__ = ["GPSSpoofing", "Measurement", "SensorNoise"]


@dataclass(frozen=True)
class GPSSpoofing:
    """An additive bias ``bias + drift * (t - onset)`` on the measured positions of ``agents``.

    From ``onset`` on, the spoofed followers measure their position states (the
    agents' ``position_index``) offset by :meth:`offset`; nothing changes before. The
    true states are untouched.

    Parameters
    ----------
    agents : tuple of int, default ()
        The spoofed followers (indices ``0..N-1``).
    bias : float or array_like, default 0.0
        Offset at ``onset``, in the units of the positions: one number or one per
        position state.
    drift : float or array_like, default 0.0
        Growth rate of the offset (position units per second), one number or one per
        position state.
    onset : float, default 0.0
        Start of the attack (s, >= 0).

    Raises
    ------
    InputError
        If ``bias`` or ``drift`` is not finite, or ``onset`` is negative.

    Examples
    --------
    >>> sp = GPSSpoofing(agents=(0, 2), bias=0.5, drift=0.1, onset=2.0)
    >>> round(float(sp.offset(3.0)), 12)
    0.6
    >>> float(sp.offset(1.0))
    0.0
    """

    agents: tuple[int, ...] = ()
    bias: Any = 0.0
    drift: Any = 0.0
    onset: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "agents", tuple(int(a) for a in self.agents))
        object.__setattr__(self, "bias", finite_array("bias", self.bias))
        object.__setattr__(self, "drift", finite_array("drift", self.drift))
        if not (np.isfinite(float(self.onset)) and float(self.onset) >= 0):
            raise InputError(f"`onset` must be a finite time >= 0 (s), got {self.onset!r}")

    def offset(self, t: float) -> np.ndarray:
        """The offset added to the spoofed positions at ``t``.

        Parameters
        ----------
        t : float
            Time (s).

        Returns
        -------
        numpy.ndarray
            ``bias + drift * (t - onset)`` from ``onset`` on, zeros before; of the
            broadcast shape of ``bias`` and ``drift``.
        """
        return self.offsets([t])[0]

    def offsets(self, ts) -> np.ndarray:
        """:meth:`offset` at each of the times ``ts``, stacked.

        Parameters
        ----------
        ts : array_like of float, shape (K,)
            Times (s).

        Returns
        -------
        numpy.ndarray
            Shape ``(K, *shape)``, ``shape`` the broadcast shape of ``bias`` and
            ``drift``.

        Examples
        --------
        >>> GPSSpoofing(agents=(0,), bias=0.5, drift=0.1, onset=2.0).offsets([1.0, 3.0]).round(12)
        array([0. , 0.6])
        """
        shape = np.broadcast(self.bias, self.drift).shape
        t = np.asarray(ts, dtype=float).reshape(-1, *([1] * len(shape)))
        on = np.broadcast_to(self.bias + self.drift * (t - self.onset), (t.shape[0], *shape))
        return np.where(t < self.onset, 0.0, on)

    def check(self, N: int) -> None:
        """Refuse spoofed agents that are not followers.

        Parameters
        ----------
        N : int
            Number of followers.

        Raises
        ------
        InputError
            If an index of ``agents`` is not in ``[0, N)``.
        """
        bad = [a for a in self.agents if not 0 <= a < N]
        if bad:
            raise InputError(f"`gps_spoofing.agents` {bad} are not followers (0..{N - 1})")


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian measurement noise of standard deviation ``std`` (one, or one per state).

    Added to every follower's measured state at every step (see :class:`Measurement`);
    the true states are untouched.

    Parameters
    ----------
    std : float or array_like, default 0.0
        Standard deviation (>= 0) in the units of the states: one number, one per state
        ``(n,)`` or one per follower and state ``(N, n)``. Stored as a float array;
        zero everywhere is no noise.

    Raises
    ------
    InputError
        If ``std`` is not finite or negative somewhere.

    Examples
    --------
    >>> SensorNoise(0.01).std
    array(0.01)
    """

    std: Any = 0.0

    def __post_init__(self):
        s = finite_array("std", self.std)
        if np.any(s < 0):
            raise InputError(f"`sensor_noise.std` must be >= 0, got {self.std!r}")
        object.__setattr__(self, "std", s)


class Measurement:
    """What the followers measure of their states in a run.

    GPS spoofing on the positions, then Gaussian sensor noise drawn from each
    realization's stream 2. ``measurement(t, v)``, with ``t`` (s) and ``v``
    ``(R, N, n)`` the true states, returns the measured states ``(R, N, n)``: ``v``
    itself when nothing corrupts the measurement, else a new array. Each call with
    noise consumes one fresh draw per realization, follower and state.

    Parameters
    ----------
    swarm : Swarm
        The swarm: its ``gps_spoofing``, ``sensor_noise``, followers' ``N``, ``n`` and
        ``position_index``.
    seeds : list of numpy.random.SeedSequence
        One per realization (``R = len(seeds)``).

    Examples
    --------
    >>> from fomas.agents import Leaders, LinearAgents
    >>> from fomas.control import LinearProtocol
    >>> from fomas.network import Topology
    >>> from fomas.swarm import Swarm
    >>> sw = Swarm(
    ...     agents=LinearAgents([[0.0]], [1.0]), leaders=Leaders([[0.0]]),
    ...     topology=Topology.chain(2, 1), controller=LinearProtocol(K=[[1.0]]),
    ...     gps_spoofing=(GPSSpoofing(agents=(1,), bias=0.5, onset=1.0),),
    ... )
    >>> measure = Measurement(sw, np.random.SeedSequence(0).spawn(1))
    >>> v = np.zeros((1, 2, 1))  # (R, N, n)
    >>> measure(0.5, v).ravel().tolist(), measure(1.5, v).ravel().tolist()
    ([0.0, 0.0], [0.0, 0.5])
    """

    def __init__(self, swarm: Any, seeds: list) -> None:
        from fomas.fractional.noise import BrownianIncrements
        from fomas.seeds import stream

        self.spoofing = swarm.gps_spoofing
        self.pos = np.asarray(swarm.agents.position_index)
        self.shape = (len(seeds), swarm.N, swarm.agents.n)
        sn = swarm.sensor_noise
        self.std = None
        if sn is not None and np.any(sn.std > 0):
            self.std = np.broadcast_to(sn.std, self.shape[1:])
            self.noise = BrownianIncrements([stream(ss, 2) for ss in seeds], self.shape)

    def __call__(self, t: float, v: np.ndarray) -> np.ndarray:
        if not self.spoofing and self.std is None:
            return v
        vm = v.copy()
        for g in self.spoofing:
            off = g.offset(t)
            for a in g.agents:
                vm[:, a, self.pos] += off
        if self.std is not None:
            vm = vm + self.std * self.noise.next().reshape(self.shape)
        return vm

    def table(self, ts) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """What ``len(ts)`` calls ``self(t, v)`` at the times ``ts`` would add to ``v``.

        The spoofing offsets are listed entry by entry in the order the calls add them
        (spoofer by spoofer, agent by agent, position by position), the sensor noise
        as the product the calls add last; the noise draws are consumed as those calls
        would consume them. So ``v`` plus the entries, in that order, then plus the
        noise, is what the calls return, bit for bit.

        Parameters
        ----------
        ts : array_like of float, shape (K,)
            The times (s) of the next ``K`` measurements.

        Returns
        -------
        index : numpy.ndarray of int64, shape (E, 2)
            The ``(follower, state)`` of each spoofed entry.
        offsets : numpy.ndarray, shape (K, E)
            The offset of each entry at each time.
        noise : numpy.ndarray, shape (K, R * N * n), or None
            The sensor noise added at each time (C order of ``(R, N, n)``); None
            without sensor noise.

        Examples
        --------
        >>> from fomas.agents import Leaders, LinearAgents
        >>> from fomas.control import LinearProtocol
        >>> from fomas.network import Topology
        >>> from fomas.swarm import Swarm
        >>> sw = Swarm(
        ...     agents=LinearAgents([[0.0]], [1.0]), leaders=Leaders([[0.0]]),
        ...     topology=Topology.chain(2, 1), controller=LinearProtocol(K=[[1.0]]),
        ...     gps_spoofing=(GPSSpoofing(agents=(1,), bias=0.5, onset=1.0),),
        ... )
        >>> index, offsets, noise = Measurement(sw, np.random.SeedSequence(0).spawn(1)).table(
        ...     [0.5, 1.5])
        >>> index.tolist(), offsets.tolist(), noise
        ([[1, 0]], [[0.0], [0.5]], None)
        """
        t = np.asarray(ts, dtype=float).ravel()
        k, p = t.size, self.pos.size
        index, cols = [], []
        for g in self.spoofing:
            off = np.broadcast_to(g.offsets(t).reshape(k, -1), (k, p))
            for a in g.agents:
                index += [(a, int(j)) for j in self.pos]
                cols.append(off)
        offsets = np.concatenate(cols, axis=1) if cols else np.zeros((k, 0))
        noise = None
        if self.std is not None:
            draws = self.noise.take(k).reshape(k, *self.shape)
            noise = (self.std * draws).reshape(k, -1)
        return np.asarray(index, dtype=np.int64).reshape(-1, 2), offsets, noise
