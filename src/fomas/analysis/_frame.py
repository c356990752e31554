"""A run's dataset as plain numpy arrays (internal): what the figures read, without xarray.

The figure process (:mod:`fomas._figure_process`) draws from a :class:`Frame`, so it
imports matplotlib and nothing of xarray, pandas or numba: the command hands it the
frame of the realization it draws, and the process is ready for it sooner.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Frame"]


class Frame:
    """A dataset's variables (coordinates included) as ``(dims, array)``, its coordinate
    names and its attributes: :func:`fomas.analysis.figures` draws the same figures
    from it as from the dataset (the same arrays).

    Parameters
    ----------
    variables : dict
        ``name -> (dims, array)`` for every variable and coordinate (one dim may be
        given as its name).
    coords : iterable of str
        The names among ``variables`` that are coordinates.
    attrs : dict
        The dataset's attributes.
    """

    __slots__ = ("attrs", "coords", "variables")

    def __init__(self, variables: dict, coords, attrs: dict) -> None:
        self.variables = {
            str(k): (
                (str(dims),) if isinstance(dims, str) else tuple(str(d) for d in dims),
                np.asarray(v),
            )
            for k, (dims, v) in variables.items()
        }
        self.coords = frozenset(str(c) for c in coords)
        self.attrs = dict(attrs)

    @classmethod
    def of(cls, ds: Any) -> Frame:
        """The frame of an :class:`xarray.Dataset` (of one realization)."""
        return cls(
            {name: (var.dims, var.values) for name, var in ds.variables.items()},
            ds.coords,
            ds.attrs,
        )

    def __contains__(self, name: str) -> bool:
        return name in self.variables

    def dims(self, name: str) -> tuple[str, ...]:
        """The dims of variable ``name``."""
        return self.variables[name][0]

    def values(self, name: str, dims: tuple[str, ...] | None = None) -> np.ndarray:
        """The array of variable ``name``, its axes in the order of ``dims`` (as
        ``ds[name].transpose(*dims).values``; as stored when None)."""
        have, arr = self.variables[name]
        if dims is None or tuple(dims) == have:
            return arr
        return arr.transpose([have.index(d) for d in dims])

    @property
    def nbytes(self) -> int:
        """The bytes of its arrays."""
        return sum(arr.nbytes for _, arr in self.variables.values())
