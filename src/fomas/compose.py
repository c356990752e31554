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

__all__ = ["SLOTS", "cache_dir", "compose"]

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
    """Where composed stages are written (created; a temporary one when none is writable)."""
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


def _module(template: str, bindings: Mapping[str, Callable[..., Any]]) -> ModuleType:
    """The function ``template`` of :mod:`fomas.sim.step` with its names bound."""
    memo = (template, tuple((name, id(fn)) for name, fn in sorted(bindings.items())))
    if memo not in _memo:
        _memo[memo] = _compose_module(template, bindings)
    return _memo[memo]


def _compose_module(template: str, bindings: Mapping[str, Callable[..., Any]]) -> ModuleType:
    import numba

    from fomas import __version__
    from fomas._jit import NJIT
    from fomas.sim import step

    body = inspect.getsource(getattr(getattr(step, template), "py_func", getattr(step, template)))
    lines = ["from fomas._jit import kernel", "from fomas.sim.step import *  # noqa: F403"]
    digest = hashlib.sha256(f"{__version__} {numba.__version__} {NJIT}\n{body}".encode())
    for name in sorted(bindings):
        mod, attr = _where(bindings[name])
        lines.append(f"from {mod} import {attr} as {name}")
        text = mod if mod.startswith("fomas_") else inspect.getsource(importlib.import_module(mod))
        digest.update(f"{mod}.{attr}\n{text}".encode())
    key = f"fomas_{template}_{digest.hexdigest()[:16]}"
    if key in _loaded:
        return _loaded[key]
    path = cache_dir() / f"{key}.py"
    if not path.exists():
        from fomas.files import atomic_write

        text = '"""Generated by fomas.compose: do not edit."""\n' + "\n".join(lines)
        atomic_write(path, lambda p: p.write_text(f"{text}\n\n\n{body}", encoding="utf-8"))
    spec = importlib.util.spec_from_file_location(key, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module
    spec.loader.exec_module(module)
    _loaded[key] = module
    return module


def compose(bindings: Mapping[str, Callable[..., Any]]) -> tuple[Callable, Callable]:
    """The compiled ``(step, rhs)`` with ``bindings`` (template name -> kernel)."""
    stages = {
        st: getattr(_module(st, {nm: bindings[nm] for nm in names}), st)
        for st, names in STAGES.items()
    }
    return tuple(
        getattr(_module(d, {st: stages[st] for st in names}), d) for d, names in _DRIVERS.items()
    )
