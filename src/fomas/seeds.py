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
    """The seed sequences of ``n`` consecutive realizations.

    Realization ``r`` gets ``SeedSequence(seed, spawn_key=(*key, r))``, for
    ``r = start, ..., start + n - 1``; it depends on ``seed``, ``key`` and ``r`` only,
    never on the batch it is drawn in.

    Parameters
    ----------
    seed : int
        The scenario's seed (``simulation.seed``), an integer >= 0.
    n : int
        How many realizations.
    start : int, optional
        The first realization's index.
    key : tuple of int, optional
        Put before ``r`` in the spawn key: ``(g,)`` for grid point ``g`` of a sweep,
        ``()`` outside a sweep.

    Returns
    -------
    list of numpy.random.SeedSequence
        ``n`` seed sequences, realization ``start`` first; pass them to
        :func:`fomas.sim.simulate` (``seeds``) and to :func:`stream`.

    Examples
    --------
    >>> from fomas.seeds import realization_seeds
    >>> [ss.spawn_key for ss in realization_seeds(7, 3)]
    [(0,), (1,), (2,)]
    >>> [ss.spawn_key for ss in realization_seeds(7, 2, start=5, key=(1,))]
    [(1, 5), (1, 6)]
    """
    return [np.random.SeedSequence(int(seed), spawn_key=(*key, r)) for r in range(start, start + n)]


def stream(ss: np.random.SeedSequence, k: int) -> np.random.Generator:
    """Stream ``k`` of the realization whose seed sequence is ``ss``.

    The generator is seeded with ``SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key,
    k))``, so each stream is independent of the others and the same every time.

    Parameters
    ----------
    ss : numpy.random.SeedSequence
        The realization's seed sequence (from :func:`realization_seeds`).
    k : int
        The stream: 0 parameters (initial states, faults), 1 Brownian increments,
        2 sensor noise, 3 packet loss.

    Returns
    -------
    numpy.random.Generator
        A fresh generator; two calls with the same ``ss`` and ``k`` draw the same
        numbers.

    Examples
    --------
    >>> from fomas.seeds import realization_seeds, stream
    >>> ss = realization_seeds(7, 1)[0]
    >>> stream(ss, 1).integers(0, 100, 3)
    array([62, 87, 47])
    >>> bool(stream(ss, 1).random() == stream(ss, 1).random())
    True
    >>> bool(stream(ss, 1).random() == stream(ss, 2).random())
    False
    """
    return np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, k)))
