"""Brownian increments for additive noise, reproducible however runs are batched.

The increments of a run are drawn from a :class:`numpy.random.Generator` in blocks of
steps. A numpy ``Generator`` fills an array in C order from one stream, so drawing a
block of ``m`` steps at once gives the same bits as ``m`` draws of one step: results
never depend on the block size. With one generator per realization (a leading batch
axis), realization ``r`` of a batch gets the same path as a single run of realization
``r`` alone with the same generator.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fomas.errors import InputError

__all__ = ["BrownianIncrements", "spawn_generators"]


def spawn_generators(seed: int | np.random.SeedSequence, n: int) -> list[np.random.Generator]:
    """``n`` independent generators from ``SeedSequence(seed).spawn(n)``.

    Realization ``r`` always gets child ``r``, so a result never depends on how the
    realizations were split across batches or processes.

    Parameters
    ----------
    seed : int or numpy.random.SeedSequence
        Root seed; a ``SeedSequence`` is spawned from directly.
    n : int
        Number of generators (realizations).

    Returns
    -------
    list of numpy.random.Generator
        ``n`` generators; entry ``r`` is built from child ``r`` of the seed sequence.

    Examples
    --------
    >>> a = spawn_generators(7, 3)[2].standard_normal()
    >>> b = spawn_generators(7, 5)[2].standard_normal()
    >>> a == b
    True
    """
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return [np.random.default_rng(child) for child in ss.spawn(n)]


class BrownianIncrements:
    """Standard normal draws ``ξ`` of shape ``shape`` per step, served block by block.

    The draws of one step are standard normal, ``ξ = ΔW_n / sqrt(h)`` for a step ``h`` in
    seconds (:class:`~fomas.fractional.stepper.Stepper` scales them by ``σ / sqrt(h)``, which gives
    ``σ ΔW_n / h``). Blocks of steps are drawn at once; the draws do not depend on the
    block size.

    Parameters
    ----------
    rng : numpy.random.Generator or sequence of numpy.random.Generator
        One ``Generator`` for the whole state, or a sequence of generators, one per
        index of the leading axis of ``shape`` (one per realization).
    shape : tuple of int
        Shape of the state, for example ``(n_realizations, n)``.
    block : int, optional
        Steps drawn at once (memory ``block * prod(shape) * 8`` bytes); capped so that
        a block holds at most about ``2**21`` numbers.

    Raises
    ------
    fomas.errors.InputError
        If ``rng`` is neither a ``Generator`` nor a non-empty sequence of them, or holds
        a number of generators other than ``shape[0]``.

    See Also
    --------
    spawn_generators : one generator per realization.

    Examples
    --------
    >>> import numpy as np
    >>> noise = BrownianIncrements(np.random.default_rng(0), (2, 3), block=4)
    >>> noise.next().shape, noise.take(5).shape
    ((6,), (5, 6))

    Realization ``r`` of a batch draws what a run of realization ``r`` alone draws:

    >>> batch = BrownianIncrements(spawn_generators(1, 2), (2, 3)).take(3)
    >>> alone = BrownianIncrements(spawn_generators(1, 2)[1], (3,)).take(3)
    >>> bool(np.array_equal(batch[:, 3:], alone))
    True
    """

    def __init__(
        self,
        rng: np.random.Generator | Sequence[np.random.Generator],
        shape: tuple[int, ...],
        block: int = 1024,
    ):
        self.shape = tuple(shape)
        if isinstance(rng, np.random.Generator):
            self.rngs = None
            self.rng = rng
        else:
            rngs = list(rng)
            if not rngs or not all(isinstance(r, np.random.Generator) for r in rngs):
                raise InputError(
                    "`rng` must be a numpy.random.Generator or a sequence of them, "
                    f"got {type(rng).__name__}"
                )
            if len(self.shape) == 0 or len(rngs) != self.shape[0]:
                raise InputError(
                    f"`rng` holds {len(rngs)} generators but the state's leading axis has "
                    f"{self.shape[0] if self.shape else 0} entries: give one per realization"
                )
            self.rngs = rngs
        size = int(np.prod(self.shape, dtype=np.int64))
        self.block = max(1, min(int(block), max(1, (1 << 21) // max(size, 1))))
        self._buf = np.empty((0, 0, size))
        self._pos = 0

    def _refill(self) -> None:
        m = self.block
        if self.rngs is None:
            self._buf = self.rng.standard_normal((m, *self.shape)).reshape(1, m, -1)
        else:
            # one contiguous (block, rest) slab per generator, filled in place: the same
            # draws as ``standard_normal((block, *rest))``, without a stacking copy
            rest = int(np.prod(self.shape[1:], dtype=np.int64))
            buf = np.empty((len(self.rngs), m, rest))  # fresh: earlier views stay valid
            for i, r in enumerate(self.rngs):
                r.standard_normal(out=buf[i])
            self._buf = buf
        self._pos = 0

    def next(self) -> np.ndarray:
        """The draws of the next step, flattened (valid until the next call).

        Returns
        -------
        numpy.ndarray
            Shape ``(prod(shape),)``: the state's draws in C order.
        """
        if self._pos >= self._buf.shape[1]:
            self._refill()
        out = self._buf[:, self._pos].reshape(-1)
        self._pos += 1
        return out

    def take(self, m: int) -> np.ndarray:
        """The draws of the next ``m`` steps, one row per step.

        The same numbers as ``m`` calls of :meth:`next`.

        Parameters
        ----------
        m : int
            Number of steps, >= 0 (none: an empty array, nothing drawn).

        Returns
        -------
        numpy.ndarray
            Shape ``(m, prod(shape))``; row ``k`` holds the draws of the ``k``-th step.

        Raises
        ------
        fomas.errors.InputError
            When ``m`` is not an integer >= 0.
        """
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 0:
            raise InputError(f"`m` must be an integer >= 0 (a number of steps), got {m!r}")
        m = int(m)
        if m == 0:
            return np.zeros((0, int(np.prod(self.shape, dtype=np.int64))))
        parts = []
        while m > 0:
            if self._pos >= self._buf.shape[1]:
                self._refill()
            k = min(m, self._buf.shape[1] - self._pos)
            blk = self._buf[:, self._pos : self._pos + k]  # (generators, k, rest)
            parts.append(blk.transpose(1, 0, 2).reshape(k, -1))
            self._pos += k
            m -= k
        return parts[0] if len(parts) == 1 else np.concatenate(parts)
