"""Exceptions raised by fomas.

Every error fomas raises on purpose derives from :class:`FomasError`, so callers
can catch the whole family at once. Errors about what the user gave also derive
from :class:`ValueError` (or :class:`TypeError`), so generic handlers still work.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "DivergenceError",
    "FomasError",
    "FomasWarning",
    "InputError",
    "SolverError",
]


class FomasError(Exception):
    """Base class of every error raised by fomas."""


class InputError(FomasError, ValueError):
    """An argument has a value outside what is allowed.

    The message names the argument in backticks, what was given and what is allowed.
    """


class ConfigError(InputError):
    """A scenario file or configuration key is invalid."""


class SolverError(FomasError, RuntimeError):
    """The numerical solution could not be continued (bad right-hand side, ...)."""


class DivergenceError(SolverError):
    """The solution left the finite numbers; the message says where and when."""


class FomasWarning(UserWarning):
    """A warning from fomas (an assumption of the paper's theory does not hold, ...)."""
