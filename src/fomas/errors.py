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

    Catch it to handle every deliberate fomas error at once; the subclasses say what
    went wrong (:class:`InputError`, :class:`ConfigError`, :class:`OutputError`,
    :class:`ClusterError`, :class:`SolverError`).

    Attributes
    ----------
    exit_status : int
        The status the ``fomas`` command exits with on this error: 2 (bad input,
        refused before any work; see the README's "What fomas guarantees"). Subclasses
        override it.

    Examples
    --------
    >>> from fomas.errors import FomasError
    >>> from fomas.fractional import Stepper
    >>> try:
    ...     Stepper("pece", q=0.8, h=-1.0, n_steps=10)
    ... except FomasError as exc:
    ...     print(type(exc).__name__, exc.exit_status)
    InputError 2
    """

    exit_status = 2


class InputError(FomasError, ValueError):
    """An argument has a value outside what is allowed.

    The message names the argument in backticks, what was given and what is allowed.
    It is also a :class:`ValueError`.

    Examples
    --------
    >>> from fomas.errors import InputError
    >>> from fomas.fractional import Stepper
    >>> try:
    ...     Stepper("pece", q=0.8, h=-1.0, n_steps=10)
    ... except InputError as exc:
    ...     print(exc)
    `h` must be a finite number > 0, got -1.0
    >>> issubclass(InputError, ValueError)
    True
    """


class ConfigError(InputError):
    """A scenario file or configuration key is invalid.

    Raised for scenario files (:func:`fomas.scenario.load`), ``--set`` overrides and
    command-line options such as ``--format`` and ``--out``.

    Examples
    --------
    >>> from fomas.errors import ConfigError
    >>> from fomas.files import check_format
    >>> try:
    ...     check_format("csv")
    ... except ConfigError as exc:
    ...     print(exc)
    --format must be one of netcdf3, netcdf4, got 'csv'
    """


class OutputError(FomasError, OSError):
    """Output could not be written after the work was done; the message says what is kept.

    It is also an :class:`OSError`. The ``fomas`` command exits with status 4 (its
    ``exit_status``).

    Examples
    --------
    >>> from fomas.errors import FomasError, OutputError
    >>> OutputError.exit_status, issubclass(OutputError, OSError)
    (4, True)

    :meth:`fomas.files.OutputDir.write_all` raises it when a file cannot be written.
    """

    exit_status = 4


class ClusterError(FomasError, RuntimeError):
    """The Dask cluster of a sweep was lost mid-sweep (committed batches are kept).

    It is also a :class:`RuntimeError`. The ``fomas`` command exits with status 5 (its
    ``exit_status``).

    Examples
    --------
    >>> from fomas.errors import ClusterError
    >>> ClusterError.exit_status, issubclass(ClusterError, RuntimeError)
    (5, True)
    """

    exit_status = 5


class SolverError(FomasError, RuntimeError):
    """The numerical solution could not be continued (bad right-hand side, ...).

    It is also a :class:`RuntimeError`.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.errors import SolverError
    >>> from fomas.fractional import solve
    >>> try:
    ...     solve(lambda t, y: "not a number", np.ones(1), 0.1, 0.05, 0.9)
    ... except SolverError as exc:
    ...     print(type(exc).__name__)
    SolverError
    """


class DivergenceError(SolverError):
    """The solution left the finite numbers; the message says where and when.

    Parameters
    ----------
    message : str
        What diverged, where and when.
    solution : fomas.fractional.Solution or None, optional
        The solution up to the last finite step (None where no step was kept).

    Attributes
    ----------
    solution : fomas.fractional.Solution or None
        The :class:`~fomas.fractional.Solution` up to the last finite step (None where
        no step was kept).

    Examples
    --------
    A right-hand side that turns NaN after t = 0.5 s:

    >>> import numpy as np
    >>> from fomas.errors import DivergenceError
    >>> from fomas.fractional import solve
    >>> f = lambda t, y: np.full_like(y, np.nan if t > 0.5 else 1.0)
    >>> try:
    ...     solve(f, np.ones(1), 1.0, 0.25, 0.9)
    ... except DivergenceError as exc:
    ...     print(exc)
    ...     print(exc.solution.t)
    `f` returned a non-finite value (nan) at step 3 (t = 0.75), state index (0,)
    [0.   0.25 0.5 ]
    """

    def __init__(self, message: str, solution=None):
        super().__init__(message)
        self.solution = solution


class FomasWarning(UserWarning):
    """A warning from fomas (an assumption of the paper's theory does not hold, ...).

    Filter it with the :mod:`warnings` module, e.g.
    ``warnings.simplefilter("ignore", FomasWarning)``.

    Examples
    --------
    Example 2's surface ``C = [1, 0]`` breaks Lemma 5's bound on the trigger's
    ``delta``, so building its swarm warns:

    >>> import warnings
    >>> from fomas.errors import FomasWarning
    >>> from fomas.scenario import load
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always", FomasWarning)
    ...     sw = load("example2").swarm()
    >>> [w.category.__name__ for w in caught]
    ['FomasWarning']
    >>> "Lemma 5" in str(caught[0].message)
    True
    """
