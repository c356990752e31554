"""Which definitions are fomas's public API (what the API reference documents).

Public means: a module whose dotted path has no part starting with ``_``, a name in
its ``__all__`` that is defined in that module (a function or a class), and the public
methods and properties of such a class. ``tests/test_docstrings.py`` checks each one's
docstring; the documentation site renders one page per public module from this list.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

__all__ = ["public_modules", "public_objects"]


def public_modules() -> list[str]:
    """The dotted names of fomas's public modules, sorted.

    Returns
    -------
    list of str
        ``"fomas"`` and every public submodule.

    Examples
    --------
    >>> "fomas.fractional.stepper" in public_modules()
    True
    """
    import fomas

    names = ["fomas"]
    for info in pkgutil.walk_packages(fomas.__path__, "fomas."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


def public_objects(module: str) -> list[tuple[str, object, list[str]]]:
    """The public functions and classes defined in ``module``, with their public members.

    Parameters
    ----------
    module : str
        A dotted module name (one of :func:`public_modules`).

    Returns
    -------
    list of (str, object, list of str)
        ``(name, object, member names)`` in the order of the module's ``__all__``; the
        members (public methods, class and static methods, properties) only for a class.

    Examples
    --------
    >>> [name for name, _, _ in public_objects("fomas.seeds")]
    ['realization_seeds', 'stream']
    """
    mod = importlib.import_module(module)
    out = []
    for name in getattr(mod, "__all__", ()):
        obj = getattr(mod, name, None)
        if not (inspect.isfunction(obj) or inspect.isclass(obj)) or obj.__module__ != module:
            continue
        members = []
        if inspect.isclass(obj):
            for mname, member in vars(obj).items():
                if mname.startswith("_"):
                    continue
                if inspect.isfunction(member) or isinstance(
                    member, (classmethod, staticmethod, property)
                ):
                    members.append(mname)
        out.append((name, obj, members))
    return out
