"""fomas: fault-tolerant containment control of fractional-order multi-agent swarms.

Subpackages
-----------
fractional
    Caputo solvers: steppers, fast memory, noise, delay, Mittag-Leffler references.
testing
    Exact references, manufactured solutions and an order recorder.
"""

from importlib.metadata import PackageNotFoundError, version

from fomas import errors, fractional
from fomas.errors import ConfigError, DivergenceError, FomasError, InputError, SolverError

try:
    __version__ = version("fomas")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0+unknown"

__all__ = [
    "ConfigError",
    "DivergenceError",
    "FomasError",
    "InputError",
    "SolverError",
    "__version__",
    "errors",
    "fractional",
]
