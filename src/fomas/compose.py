"""Compose the parts' kernels into one compiled step, cached on disk per combination.

The stages of :mod:`fomas.sim.step` are templates: their free names (``law_control``,
``trig_fire``, ...) are bound here to the kernels of the chosen parts by writing a
module that imports them under those names, followed by the stage's source. Each stage
depends only on the kernels it calls (the trigger stage on the trigger's, the actuator
stage on the law's and the stages', ...), and :func:`~fomas.sim.step.step` and
:func:`~fomas.sim.step.rhs` on the composed stages, so a new law compiles only its own
stage and the two small drivers. The modules live in the kernel cache
(``FOMAS_CACHE_DIR``, else ``$XDG_CACHE_HOME/fomas``, else ``~/.cache/fomas``), named by a
hash of the template, of the bound kernels' module sources and of the versions of
fomas and numba; numba caches its compiled code beside them. A new combination
compiles once; every later process loads it from disk. A compiled function is given
only the parameters of the parts whose kernels its module binds, so that no cache
entry depends on a part it does not name (a plug-in's types in a shared entry would
break every process without the plug-in).

The engine calls the composed functions through :class:`fomas._jit.Bound` (the argument
types of a run never change).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import os
import sys
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["SLOTS", "cache_dir", "compose", "compose_block"]

#: The templates' names, by slot and kernel (see :mod:`fomas.parts`).
SLOTS = {
    ("law", "control"): "law_control",
    ("law", "rates"): "law_rates",
    ("law", "args"): "law_args",
    ("trigger", "fire"): "trig_fire",
    ("trigger", "gate"): "trig_gate",
    ("reference", "rate"): "ref_rate",
    ("reference", "rhs"): "ref_rhs",
    ("delay", "delay"): "delay",
    ("saturation", "saturation"): "saturation",
    ("fault", "fault"): "fault",
    ("fault", "fault_state"): "fault_state",
    ("links", "links"): "links",
}
#: Each stage and the names it binds.
STAGES = {
    "trigger_stage": ("trig_fire", "trig_gate"),
    "communicate_stage": ("links", "ref_rate"),
    "actuate_stage": ("law_control", "law_rates", "law_args", "delay", "saturation", "fault"),
    "rhs_stage": ("fault_state", "ref_rhs"),
}
_DRIVERS = {"step": ("trigger_stage", "communicate_stage", "actuate_stage"), "rhs": ("rhs_stage",)}
_loaded: dict[str, ModuleType] = {}
_memo: dict[tuple, ModuleType] = {}  # this process: (template, bound kernels) -> module


def cache_dir() -> Path:
    """Where composed stages are written, created if need be.

    The directory is ``FOMAS_CACHE_DIR`` when that variable is set, else
    ``$XDG_CACHE_HOME/fomas``, else ``~/.cache/fomas``; when it cannot be created or
    written, ``fomas-cache-<uid>`` in the system's temporary directory.

    Returns
    -------
    pathlib.Path
        The first of those directories that exists (after creating it) and is writable.

    Raises
    ------
    OSError
        When no candidate directory is writable.

    Examples
    --------
    >>> import os, tempfile
    >>> from unittest import mock
    >>> from fomas.compose import cache_dir
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     where = os.path.join(tmp, "kernels")
    ...     with mock.patch.dict(os.environ, {"FOMAS_CACHE_DIR": where}):
    ...         d = cache_dir()
    ...     print(d.name, d.is_dir())
    kernels True
    """
    env = os.environ.get("FOMAS_CACHE_DIR")
    base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    for d in ([base] if env else [base / "fomas"]) + [
        Path(tempfile.gettempdir()) / f"fomas-cache-{os.getuid()}"
    ]:
        try:
            d.mkdir(parents=True, exist_ok=True)
            if os.access(d, os.W_OK):
                return d
        except OSError:
            continue
    raise OSError("no writable directory for fomas's compiled kernels (set FOMAS_CACHE_DIR)")


def _where(fn: Callable[..., Any]) -> tuple[str, str]:
    py = getattr(fn, "py_func", fn)
    mod, name = py.__module__, py.__name__
    if getattr(importlib.import_module(mod), name, None) is not fn:
        raise TypeError(f"kernel {mod}.{name} must be a module-level function")
    return mod, name


def _module(
    template: str, bindings: Mapping[str, Callable[..., Any]], inner: bool = False
) -> ModuleType:
    """The function ``template`` of :mod:`fomas.sim.step` with its names bound (``inner``:
    a driver compiled to be called only from compiled code, :func:`fomas._jit.inner`)."""
    memo = (template, inner, tuple((name, id(fn)) for name, fn in sorted(bindings.items())))
    if memo not in _memo:
        _memo[memo] = _compose_module(template, bindings, inner)
    return _memo[memo]


def _compose_module(
    template: str, bindings: Mapping[str, Callable[..., Any]], inner: bool = False
) -> ModuleType:
    import numba

    from fomas import __version__
    from fomas._jit import NJIT
    from fomas.sim import step

    body = inspect.getsource(getattr(getattr(step, template), "py_func", getattr(step, template)))
    if inner:
        if not body.startswith("@driver\n"):
            raise ValueError(f"{template} is not a driver")
        # a linker too: its stages are inlined and optimized in its own function, and
        # the drivers it calls (the MPC law's update) are not optimized again in it
        body = "@linker\n@inner" + body[len("@driver") :]
    lines = [
        "from fomas._jit import driver, inner, kernel, linker",
        "from fomas.sim.step import *  # noqa: F403",
    ]
    digest = hashlib.sha256(f"{__version__} {numba.__version__} {NJIT}\n{body}".encode())
    digest.update(inspect.getsource(step).encode())  # the helpers the star import brings in
    for name in sorted(bindings):
        mod, attr = _where(bindings[name])
        lines.append(f"from {mod} import {attr} as {name}")
        text = mod if mod.startswith("fomas_") else inspect.getsource(importlib.import_module(mod))
        digest.update(f"{mod}.{attr}\n{text}".encode())
    key = f"fomas_{template}{'_inner' if inner else ''}_{digest.hexdigest()[:16]}"
    if key in _loaded:
        return _loaded[key]
    path = cache_dir() / f"{key}.py"
    if not path.exists():
        from fomas.files import atomic_write

        text = '"""Generated by fomas.compose: do not edit."""\n' + "\n".join(lines)
        # exclusive: a process that made it first keeps its file (and the mtime numba's
        # cache entries for it are stamped with)
        atomic_write(
            path, lambda p: p.write_text(f"{text}\n\n\n{body}", encoding="utf-8"), exclusive=True
        )
    spec = importlib.util.spec_from_file_location(key, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module
    spec.loader.exec_module(module)
    _loaded[key] = module
    return module


def compose(
    bindings: Mapping[str, Callable[..., Any]], *, inner: bool = False
) -> tuple[Callable, Callable]:
    """The compiled ``(step, rhs)`` of the step's templates with their names bound.

    Each stage of :data:`STAGES` is written as a module binding only the kernels it
    calls, then the drivers ``step`` and ``rhs`` bind the composed stages; the modules
    are cached on disk (:func:`cache_dir`) and, within the process, per combination of
    kernels, so a second call with the same kernels returns the same functions. The
    functions compile (numba) at their first call, or load from numba's cache.

    Parameters
    ----------
    bindings : mapping of str to callable
        The kernel of every template name (the values of :data:`SLOTS`): each a
        module-level ``@fomas._jit.kernel`` function; extra names are ignored.
    inner : bool, optional
        Drivers for compiled callers only (the block's): without the wrapper that lets
        Python call them, which is a fifth of their compile.

    Returns
    -------
    tuple of callable
        ``(step, rhs)``, the numba dispatchers of :func:`fomas.sim.step.step` and
        :func:`fomas.sim.step.rhs` with these kernels.

    Raises
    ------
    KeyError
        When a name a stage binds is missing from ``bindings``.
    TypeError
        When a kernel is not a module-level function of its module.

    Examples
    --------
    The kernels a swarm's parts use, bound as the engine binds them:

    >>> from fomas.agents import Leaders, LinearAgents
    >>> from fomas.compose import SLOTS, compose
    >>> from fomas.control import PlainLaw
    >>> from fomas.control.laws import law_args
    >>> from fomas.network import LinkModel, Topology
    >>> from fomas.sim import Swarm
    >>> sw = Swarm(
    ...     agents=LinearAgents([[0.0, 1.0], [-2.0, -0.5]], [0.0, 1.0]),
    ...     leaders=Leaders([[0.0, 1.0], [-1.0, -0.2]]),
    ...     topology=Topology.from_edges(2, 1, [(2, 0), (0, 1)]),
    ...     controller=PlainLaw(K=2.0),
    ... )
    >>> bindings = {SLOTS["links", "links"]: LinkModel.kernels["links"], "law_args": law_args}
    >>> for slot, part in sw.parts().items():
    ...     if part is not None:
    ...         bindings.update({SLOTS[slot, k]: fn for k, fn in part.kernel_map().items()})
    >>> sorted(bindings) == sorted(SLOTS.values())
    True
    >>> step, rhs = compose(bindings)
    >>> step.py_func.__name__, rhs.py_func.__name__
    ('step', 'rhs')
    >>> compose(bindings)[0] is step
    True
    """
    stages = {
        st: getattr(_module(st, {nm: bindings[nm] for nm in names}), st)
        for st, names in STAGES.items()
    }
    return tuple(
        getattr(_module(d, {st: stages[st] for st in names}, inner), d)
        for d, names in _DRIVERS.items()
    )


def compose_block(bindings: Mapping[str, Callable[..., Any]]) -> Callable:
    """The compiled :func:`~fomas.sim.step.block` of the step's templates with their names bound.

    The block driver runs many steps of the closed loop and of the PECE stepper in one
    call; it binds the composed :func:`~fomas.sim.step.step` and
    :func:`~fomas.sim.step.rhs` of :func:`compose` and PECE's predictor and corrector,
    and is cached on disk like them.

    Parameters
    ----------
    bindings : mapping of str to callable
        As for :func:`compose`.

    Returns
    -------
    callable
        The numba dispatcher of :func:`fomas.sim.step.block` with these kernels.

    Examples
    --------
    >>> from fomas.compose import compose_block
    >>> from fomas.sim import step
    >>> names = {name: getattr(step, name) for name in set().union(*STAGES.values())}
    >>> compose_block(names).py_func.__name__
    'block'
    """
    from fomas._jit import linker
    from fomas.fractional.methods.pece import correct_step, predict_step

    step, rhs = compose(bindings, inner=True)
    names = {"step": step, "rhs": rhs, "predict_step": predict_step, "correct_step": correct_step}
    # a linker (fomas._jit.linker): a loop around compiled callees, whose final module
    # is not optimized again once they are linked in
    return linker(_module("block", names).block)
