"""fomas: fault-tolerant containment control of fractional-order multi-agent swarms.

Subpackages
-----------
fractional
    Caputo solvers: steppers, fast memory, noise, delay, Mittag-Leffler references.
testing
    Exact references, manufactured solutions and an order recorder.
"""

from fomas import errors
from fomas.errors import ConfigError, DivergenceError, FomasError, InputError, SolverError


def _version() -> str:
    # importlib.metadata costs four fifths of `import fomas`: read on first use
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("fomas")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "0+unknown"


def __getattr__(name: str):
    # subpackages load on first use: `import fomas` (and the command's start) stays light
    if name == "fractional":
        import importlib

        return importlib.import_module("fomas.fractional")
    if name == "__version__":
        v = globals()["__version__"] = _version()
        return v
    raise AttributeError(f"module 'fomas' has no attribute {name!r}")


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
