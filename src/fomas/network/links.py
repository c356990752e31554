"""What happens on the links: packet loss, false-data injection and per-link delay (SPEC §2).

A link carries the value its source last broadcast (followers broadcast at their
events, leaders every step). A lost packet leaves the receiver with the last value it
got; a false-data attack adds ``value`` to what chosen links deliver from ``onset``;
a link delay of ``k`` steps delivers what was sent ``k`` steps earlier.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fomas._checks import finite_array
from fomas.errors import InputError

__all__ = ["FalseData", "LinkModel"]


@dataclass(frozen=True)
class FalseData:
    """Add ``value`` (one number or one per state) to what ``links`` deliver from ``onset``.

    ``links`` are ``(src, dst)`` node pairs of the topology (followers ``0..N-1``,
    leaders ``N..N+M-1``).
    """

    links: tuple[tuple[int, int], ...] = ()
    value: Any = 0.0
    onset: float = 0.0

    def __post_init__(self):
        links = tuple((int(a), int(b)) for a, b in self.links)
        object.__setattr__(self, "links", links)
        object.__setattr__(self, "value", finite_array("value", self.value))
        if float(self.onset) < 0:
            raise InputError(f"`false_data.onset` must be >= 0, got {self.onset!r}")


@dataclass(frozen=True)
class LinkModel:
    """Packet loss probability, false-data attacks and delay (in seconds) of the links.

    Examples
    --------
    >>> LinkModel(packet_loss=0.1, delay=0.02).active
    True
    """

    packet_loss: Any = 0.0
    false_data: tuple[FalseData, ...] = field(default_factory=tuple)
    delay: Any = 0.0

    def __post_init__(self):
        p = finite_array("packet_loss", self.packet_loss)
        if np.any(p < 0) or np.any(p >= 1):
            raise InputError(
                f"`packet_loss` must be a probability in [0, 1), got {self.packet_loss!r}"
            )
        d = finite_array("delay", self.delay)
        if np.any(d < 0):
            raise InputError(f"`links.delay` must be >= 0 seconds, got {self.delay!r}")
        object.__setattr__(self, "packet_loss", p)
        object.__setattr__(self, "delay", d)
        object.__setattr__(self, "false_data", tuple(self.false_data))

    @property
    def active(self) -> bool:
        return bool(np.any(self.packet_loss > 0) or self.false_data or np.any(self.delay > 0))
