"""Exceptions raised by fomas.

Every error fomas raises on purpose derives from :class:`FomasError`, so callers
can catch the whole family at once. Errors about what the user gave also derive
from :class:`ValueError` (or :class:`TypeError`), so generic handlers still work.
"""

from __future__ import annotations

__all__ = [
    "ClusterError",
    "ConfigError",
    "DivergenceError",
    "FomasError",
    "FomasWarning",
    "InputError",
    "OutputError",
    "SolverError",
]


class FomasError(Exception):
    """Base class of every error raised by fomas.

    ``exit_status`` is the status the ``fomas`` command exits with on this error
    (2: bad input, refused before any work; see the README's "What fomas guarantees").
    """

    exit_status = 2


class InputError(FomasError, ValueError):
    """An argument has a value outside what is allowed.

    The message names the argument in backticks, what was given and what is allowed.
    """


class ConfigError(InputError):
    """A scenario file or configuration key is invalid."""


class OutputError(FomasError, OSError):
    """Output could not be written after the work was done; the message says what is kept.

    The ``fomas`` command exits with status 4.
    """

    exit_status = 4


class ClusterError(FomasError, RuntimeError):
    """The Dask cluster of a sweep was lost mid-sweep (committed batches are kept).

    The ``fomas`` command exits with status 5.
    """

    exit_status = 5


class SolverError(FomasError, RuntimeError):
    """The numerical solution could not be continued (bad right-hand side, ...)."""


class DivergenceError(SolverError):
    """The solution left the finite numbers; the message says where and when.

    ``solution``: the :class:`~fomas.fractional.Solution` up to the last finite step
    (None where no step was kept).
    """

    def __init__(self, message: str, solution=None):
        super().__init__(message)
        self.solution = solution


class FomasWarning(UserWarning):
    """A warning from fomas (an assumption of the paper's theory does not hold, ...)."""
