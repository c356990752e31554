"""Named parts: the built-in laws, triggers, references and agent models, and plug-ins.

A scenario file selects a part by name (``controller.law = "smc"``, ``trigger.kind =
"eq4"``, ``reference.kind = "estimator"``, ``agents.model = "vehicle"``); this registry
maps the name to the class (or, for models, the factory function) and derives the
table's keys from it: a dataclass's fields (``name`` aside) or a function's parameters,
typed by their annotations (``float`` a number, ``int`` an integer, ``bool`` true or
false, ``str`` a string, a tuple of ints a list of indices, anything else a number or a
nested list of numbers), with their defaults. A part may instead declare ``keys`` (name
-> type tag) and build itself from its table with a ``from_table(table, env)``
classmethod (``env``: ``n``, the number of states, and ``saturation``, that table).

Plug-ins: a package registers its own parts under the entry-point groups
``fomas.laws``, ``fomas.triggers``, ``fomas.references`` and ``fomas.models``
(``name = "package.module:Class"`` in its ``pyproject.toml``); the name then works in a
scenario file like a built-in one. A scenario file never names a module to import. See
``examples/plugin-law`` in the repository for a complete plug-in.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import warnings
from collections.abc import Callable
from functools import cache
from importlib.metadata import entry_points
from typing import Any

from fomas.errors import FomasWarning

__all__ = ["GROUPS", "REQUIRED", "build", "defaults", "get", "keys", "names"]

#: The default of a key that has none (the scenario must give it).
REQUIRED = object()

#: The entry-point group of each kind.
GROUPS = {
    "law": "fomas.laws",
    "trigger": "fomas.triggers",
    "reference": "fomas.references",
    "model": "fomas.models",
}
_BUILTIN = {
    "law": {
        "plain": "fomas.control.laws:PlainLaw",
        "smc": "fomas.control.sliding_mode:SlidingModeLaw",
        "saturated-linear": "fomas.control.laws:SaturatedLinearLaw",
        "protocol": "fomas.control.protocol:LinearProtocol",
        "mpc": "fomas.control.mpc:MPCLaw",
    },
    "trigger": {
        "eq4": "fomas.control.triggers:Eq4Trigger",
        "theorem3": "fomas.control.triggers:Theorem3Trigger",
        "periodic": "fomas.control.triggers:Periodic",
    },
    "reference": {
        "estimator": "fomas.control.estimator:ReferenceEstimator",
        "ideal": "fomas.control.estimator:IdealReference",
    },
    "model": {
        "linear": "fomas.agents.models:linear",
        "double-integrator": "fomas.agents.models:double_integrator",
        "vehicle": "fomas.agents.models:longitudinal_vehicle",
    },
}
#: Type tags (as :mod:`fomas.scenario.schema` checks them).
NUM, INT, STR, BOOL, MAT, LIST = "number", "integer", "string", "boolean", "matrix", "list"
_TAGS = {"float": NUM, "int": INT, "bool": BOOL, "str": STR}


def _load(spec: str) -> Any:
    mod, _, attr = spec.partition(":")
    return getattr(importlib.import_module(mod), attr)


@cache
def _entry_points():
    """The installed packages' entry points, read once: one scan of the installed
    packages for every kind, not one a kind."""
    return entry_points()


@cache
def _table(kind: str) -> dict[str, Callable[..., Any]]:
    """Every part of ``kind``: the built-ins, then the plug-ins (a broken one is skipped
    with a warning naming it; a plug-in cannot replace a built-in name)."""
    out = {name: _load(spec) for name, spec in _BUILTIN[kind].items()}
    for ep in _entry_points().select(group=GROUPS[kind]):
        if ep.name in out:
            warnings.warn(
                f"plug-in {ep.value!r} in {GROUPS[kind]} reuses the built-in name {ep.name!r}; "
                "ignored",
                FomasWarning,
                stacklevel=2,
            )
            continue
        try:
            out[ep.name] = ep.load()
        except Exception as exc:  # a user's package: say which, keep the rest working
            warnings.warn(
                f"plug-in {ep.name!r} ({ep.value}) of {GROUPS[kind]} could not be loaded: "
                f"{type(exc).__name__}: {exc}",
                FomasWarning,
                stacklevel=2,
            )
    return out


def names(kind: str) -> list[str]:
    """The names registered for a kind of part: the built-ins, then the plug-ins.

    A plug-in is a part registered under the kind's entry-point group (:data:`GROUPS`);
    one that cannot be loaded, or that reuses a built-in name, is left out with a
    :class:`~fomas.errors.FomasWarning` naming it. The table is read once per process.

    Parameters
    ----------
    kind : str
        ``"law"``, ``"trigger"``, ``"reference"`` or ``"model"``.

    Returns
    -------
    list of str
        The names a scenario file may select, the built-ins first.

    Raises
    ------
    KeyError
        When ``kind`` is none of the four.

    Examples
    --------
    >>> from fomas import registry
    >>> registry.names("law")[:5]
    ['plain', 'smc', 'saturated-linear', 'protocol', 'mpc']
    >>> registry.names("trigger")[:3]
    ['eq4', 'theorem3', 'periodic']
    """
    return list(_table(kind))


def get(kind: str, name: str) -> Callable[..., Any]:
    """The class (or, for a model, the factory function) registered as ``name``.

    Parameters
    ----------
    kind : str
        ``"law"``, ``"trigger"``, ``"reference"`` or ``"model"``.
    name : str
        A name of ``names(kind)`` (:func:`names`), as a scenario file selects it.

    Returns
    -------
    callable
        The part's class, or the model's factory function.

    Raises
    ------
    KeyError
        When ``kind`` is unknown or no part of that kind is registered as ``name``.

    Examples
    --------
    >>> from fomas import registry
    >>> registry.get("law", "smc").__name__
    'SlidingModeLaw'
    >>> registry.get("model", "vehicle").__name__
    'longitudinal_vehicle'
    """
    return _table(kind)[name]


def _tag(annotation: Any) -> str:
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
    if text.startswith(("tuple[int", "list[int")):
        return LIST
    return _TAGS.get(text, MAT)


def _params(obj: Any) -> dict[str, tuple[str, Any]]:
    """``name -> (tag, default)`` of a part's scenario keys."""
    declared = getattr(obj, "keys", None)
    if isinstance(declared, dict):
        return {k: (tag, None) for k, tag in declared.items()}
    if dataclasses.is_dataclass(obj):
        out = {}
        for f in dataclasses.fields(obj):
            if f.name == "name" or not f.init:
                continue
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                default = REQUIRED
            out[f.name] = (_tag(f.type), default)
        return out
    sig = inspect.signature(obj)
    return {
        p.name: (
            _tag(p.annotation),
            REQUIRED if p.default is inspect.Parameter.empty else p.default,
        )
        for p in sig.parameters.values()
    }


def keys(kind: str, name: str) -> dict[str, str]:
    """The scenario keys of part ``name`` and their type tags.

    The keys are the part's declared ``keys`` when it has them (a dict, name -> tag),
    else a dataclass's init fields (``name`` aside) or a factory's parameters, tagged
    by their annotations: ``"number"`` (``float``), ``"integer"`` (``int``),
    ``"boolean"`` (``bool``), ``"string"`` (``str``), ``"list"`` (a tuple or list of
    ints: indices) and ``"matrix"`` (anything else: a number or a nested list of
    numbers).

    Parameters
    ----------
    kind : str
        ``"law"``, ``"trigger"``, ``"reference"`` or ``"model"``.
    name : str
        The part's registered name.

    Returns
    -------
    dict of str to str
        The type tag of each key, in the order of the fields or parameters.

    Raises
    ------
    KeyError
        When ``kind`` or ``name`` is not registered.

    Examples
    --------
    >>> from fomas import registry
    >>> registry.keys("trigger", "eq4")
    {'delta': 'number', 'dwell': 'number'}
    >>> registry.keys("model", "double-integrator")
    {'dim': 'integer', 'damping': 'number'}
    """
    return {k: tag for k, (tag, _) in _params(get(kind, name)).items()}


def defaults(kind: str, name: str) -> dict[str, Any]:
    """The default of each key of part ``name`` (:data:`REQUIRED` where it has none).

    A part that declares its ``keys`` (and builds itself with ``from_table``) gives
    None for each of them: its ``from_table`` supplies the defaults.

    Parameters
    ----------
    kind : str
        ``"law"``, ``"trigger"``, ``"reference"`` or ``"model"``.
    name : str
        The part's registered name.

    Returns
    -------
    dict of str to object
        The default of each key of :func:`keys`, :data:`REQUIRED` for a key the
        scenario must give.

    Raises
    ------
    KeyError
        When ``kind`` or ``name`` is not registered.

    Examples
    --------
    >>> from fomas import registry
    >>> registry.defaults("trigger", "eq4")
    {'delta': 0.02, 'dwell': 0.0}
    >>> registry.defaults("model", "linear")["A"] is registry.REQUIRED
    True
    >>> registry.defaults("law", "protocol")
    {'K': None}
    """
    return {k: d for k, (_, d) in _params(get(kind, name)).items()}


def build(kind: str, name: str, table: dict[str, Any], env: dict[str, Any]) -> Any:
    """Part ``name`` built from its scenario table.

    A part with a ``from_table`` classmethod builds itself with
    ``from_table(table, env)``; any other is called with the table's keys as keyword
    arguments (``env`` is then unused).

    Parameters
    ----------
    kind : str
        ``"law"``, ``"trigger"``, ``"reference"`` or ``"model"``.
    name : str
        The part's registered name.
    table : dict
        The part's scenario table, the selector key (``law``, ``kind``, ``model``)
        dropped: key -> value.
    env : dict
        What the scenario knows besides, for a part's own ``from_table``: ``"n"``, the
        number of states, and ``"saturation"``, the scenario's saturation table (the
        mpc law also reads ``"delay"``, its delay table).

    Returns
    -------
    object
        The part (for a model, what its factory returns).

    Raises
    ------
    KeyError
        When ``kind`` or ``name`` is not registered.
    TypeError
        When the table holds a key the part does not take.
    fomas.errors.InputError
        When the part refuses a value of the table.

    Examples
    --------
    >>> from fomas import registry
    >>> law = registry.build("law", "smc", {"K": 3.0, "C": [1.0, 1.0]}, {"n": 2})
    >>> type(law).__name__, law.K, law.eta
    ('SlidingModeLaw', 3.0, 0.1)

    The saturated linear law takes its bounds from the saturation table:

    >>> env = {"n": 2, "saturation": {"limit": 0.5}}
    >>> law = registry.build("law", "saturated-linear", {}, env)
    >>> law.K, float(law.u_min), float(law.u_max)
    ([[1.0, 1.0]], -0.5, 0.5)
    """
    obj = get(kind, name)
    own = getattr(obj, "from_table", None)
    if own is not None:
        return own(table, env)
    return obj(**table)
