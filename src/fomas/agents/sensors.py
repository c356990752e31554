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

    ``bias`` and ``drift`` are one number or one per position axis.

    Examples
    --------
    >>> sp = GPSSpoofing(agents=(0, 2), bias=0.5, drift=0.1, onset=2.0)
    >>> round(float(sp.offset(3.0)), 12)
    0.6
    """

    agents: tuple[int, ...] = ()
    bias: Any = 0.0
    drift: Any = 0.0
    onset: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "agents", tuple(int(a) for a in self.agents))
        object.__setattr__(self, "bias", finite_array("bias", self.bias))
        object.__setattr__(self, "drift", finite_array("drift", self.drift))
        if float(self.onset) < 0:
            raise InputError(f"`onset` must be >= 0, got {self.onset!r}")

    def offset(self, t: float) -> np.ndarray:
        if t < self.onset:
            return np.zeros(np.broadcast(self.bias, self.drift).shape)
        return self.bias + self.drift * (t - self.onset)

    def check(self, N: int) -> None:
        bad = [a for a in self.agents if not 0 <= a < N]
        if bad:
            raise InputError(f"`gps_spoofing.agents` {bad} are not followers (0..{N - 1})")


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian measurement noise of standard deviation ``std`` (one, or one per state).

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
    """What the followers measure of their states in a run: GPS spoofing on the
    positions, then Gaussian sensor noise drawn from each realization's stream 2.

    ``measurement(t, v)`` with ``v`` (R, N, n) the true states; ``v`` itself when
    nothing corrupts the measurement.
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
