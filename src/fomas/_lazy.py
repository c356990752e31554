"""A package's names imported at their first use (PEP 562; internal).

``fomas.analysis``, ``fomas.network`` and ``fomas.sweep`` list where each of their
names lives; :func:`exports` gives the package the ``__getattr__`` and ``__dir__`` that
import a name's module when the name is first asked for. So importing one submodule
imports only what it needs (the figure process imports the figures without xarray or
numba; ``fomas --help`` imports no sweep machinery).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def exports(
    package: str, where: dict[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package`` (its ``namespace``, its
    ``globals()``), for the names of ``where`` (``name -> module``)."""

    def lookup(name: str) -> Any:
        if name in where:
            value = getattr(importlib.import_module(where[name]), name)
            namespace[name] = value  # found in the namespace from now on
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def names() -> list[str]:
        return sorted({*namespace, *namespace.get("__all__", ())})

    return lookup, names
