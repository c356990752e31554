"""The seed scheme: every random draw of a run comes from its scenario's seed.

Realization ``r`` (of grid point ``g`` in a sweep) has the seed sequence
``SeedSequence(seed, spawn_key=(g, r))`` (``(r,)`` outside a sweep), so its draws never
depend on the batch it runs in or the worker that runs it. Each realization has four
streams, :func:`stream` ``k``: 0 parameters (initial states, faults), 1 Brownian
increments, 2 sensor noise, 3 packet loss.

Examples
--------
>>> a = stream(realization_seeds(7, 2)[1], 0).random()
>>> b = stream(realization_seeds(7, 1, start=1)[0], 0).random()
>>> a == b
True
"""

from __future__ import annotations

import numpy as np

__all__ = ["realization_seeds", "stream"]


def realization_seeds(seed: int, n: int, start: int = 0, key: tuple[int, ...] = ()):
    """``SeedSequence(seed, spawn_key=(*key, r))`` for realizations ``r = start .. start+n-1``."""
    return [np.random.SeedSequence(int(seed), spawn_key=(*key, r)) for r in range(start, start + n)]


def stream(ss: np.random.SeedSequence, k: int) -> np.random.Generator:
    """Stream ``k`` of the realization whose seed sequence is ``ss``."""
    return np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, k)))
