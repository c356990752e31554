"""The one set of numba options, and the scalar kernels every part shares.

Every compiled kernel of fomas is ``@kernel`` (numba ``njit`` with these options,
cached on disk). The scalar helpers reproduce numpy's results bit for bit
(``np.maximum``/``np.minimum`` with their NaN rule, ``np.sign`` and ``np.clip`` for the
boundary layer, ``np.sum`` of fewer than 8 squares in order), so a kernel computes
exactly what the vectorized formula in its docstring does. Under ``NUMBA_DISABLE_JIT=1``
they are plain Python, the same source.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba as nb
import numpy as np

__all__ = [
    "NJIT",
    "NJIT_ALLOC",
    "OVERLOAD",
    "Bound",
    "driver",
    "inner",
    "kernel",
    "linker",
    "mn",
    "mx",
    "row_dot",
    "sgn",
    "sumsq",
    "sumsq_diff",
]

#: Options of every compiled function: cached on disk, no GIL, numpy's float semantics.
NJIT = {
    "cache": True,
    "nogil": True,
    "error_model": "numpy",
    "boundscheck": False,
    # no reference counting: the kernels allocate nothing, and the views they pass
    # would otherwise cost atomic increments and decrements at every call
    "_nrt": False,
    # every kernel inlined where it is called: a composed step is one function
    "inline": "always",
    # no C-callable wrapper: fomas never takes a kernel's address as a first-class
    # function, and the wrapper of a function of many arrays is a third of its compile
    "no_cfunc_wrapper": True,
}


#: Options of the implementations of fomas's overloads (helpers dispatched on their
#: arguments' types, :func:`numba.extending.overload`): NJIT's arithmetic, no
#: reference counting.
OVERLOAD = {"nogil": True, "error_model": "numpy", "boundscheck": False, "_nrt": False}


#: Options of the compiled functions that allocate (the fractional histories' kernels).
NJIT_ALLOC = {
    "cache": True,
    "nogil": True,
    "error_model": "numpy",
    "boundscheck": False,
    "no_cfunc_wrapper": True,
}


def _load_cached_without_registries() -> bool:
    """Let numba load a function from its disk cache without importing its compiler's
    lowering registries first (True where installed).

    Before every cache load, numba refreshes its target context, which imports and
    installs every registry of lowering implementations (``numba.np.linalg``, the typed
    containers, ``numba.cpython.unicode``, ...): about 0.3 s, once per process, on a
    path where nothing is compiled. Rebuilding a cached function needs none of them,
    only the runtime's symbols (``NRT_*``, registered by :meth:`rtsys.initialize`); and
    a compile refreshes the contexts itself (``numba.core.compiler.CompilerBase``), so
    a function that is compiled later in the process finds every registry installed.
    Where numba lacks these internals (another version), it loads as it always did.
    """
    try:
        from numba.core import caching
        from numba.core.runtime import rtsys

        cache = caching.Cache
        guard, load = cache._guard_against_spurious_io_errors, cache._load_overload
    except (ImportError, AttributeError):  # pragma: no cover - another numba
        return False
    if getattr(cache.load_overload, "_fomas", False):
        return True

    def load_overload(self, sig, target_context):
        rtsys.initialize(target_context)
        with guard(self):
            return load(self, sig, target_context)
        return None  # the guard swallowed a spurious I/O error: compiled instead

    load_overload._fomas = True  # type: ignore[attr-defined]
    cache.load_overload = load_overload
    return True


_load_cached_without_registries()

#: The :func:`linker` functions: their libraries' names (numba names a function's
#: library by its qualified name), each with the mangled-name prefixes of the linkers
#: of that name (their modules' paths in them).
_LINKERS: dict[str, set[str]] = {}
#: The :func:`inner` functions, as :data:`_LINKERS`: their libraries get no machine code.
_INNER: dict[str, set[str]] = {}
#: The inner functions' environments (numba's, by their symbols' names): set in each
#: library that links them in, once it is in the JIT engine.
_ENVS: dict[str, Any] = {}


def _register(table: dict[str, set[str]], fn) -> None:
    """Enter the compiled function ``fn`` in ``table`` (its qualified name, then the
    prefix of its mangled names: ``_ZN`` and its module's path and name)."""
    try:
        from numba.core.itanium_mangler import mangle_identifier
    except ImportError:  # pragma: no cover - another numba: compiled as any other
        return
    py = getattr(fn, "py_func", fn)  # the function itself under NUMBA_DISABLE_JIT
    ident = mangle_identifier(f"{py.__module__}.{py.__qualname__}")  # N...E
    table.setdefault(py.__qualname__, set()).add("_Z" + ident[:-1])


def _is_in(library, table: dict[str, set[str]]) -> bool:
    """Whether a code library is that of a function in ``table`` (:data:`_LINKERS`,
    :data:`_INNER`): its name, then its own function's mangled name (a function of the
    same name in another module is not). Its own function is the first its module
    defines: the callees linked in come after it, and a caller of the same name that
    links a function of the table is not that function."""
    prefixes = table.get(library.name)
    if not prefixes:
        return False
    own = next((fn.name for fn in library._final_module.functions if not fn.is_declaration), "")
    return any(own.startswith(prefix) for prefix in prefixes)


def _glue_without_final_passes() -> bool:
    """Let a :func:`linker`'s library skip the module passes of its final module (True
    where installed).

    Once numba has linked a function's callees into its final module, it runs LLVM's
    whole module pipeline over all of it again, the callees' code included, which was
    optimized when they were compiled. For the compiled block (a loop that calls the
    composed step, the rhs and PECE's kernels once a step each) that second pass is
    2.5 s of a cold compile and changes nothing measurable: the block's own function is
    still optimized (numba's function passes, before linking), the callees keep their
    optimized code, and without fast-math flags no pass changes a floating-point
    result. Where numba lacks this internal (another version), every module is
    optimized as before.
    """
    try:
        from numba.core.codegen import CPUCodeLibrary

        passes = CPUCodeLibrary._optimize_final_module
    except (ImportError, AttributeError):  # pragma: no cover - another numba
        return False
    if getattr(passes, "_fomas", False):
        return True

    def _optimize_final_module(self):
        if _is_in(self, _LINKERS):
            return None
        return passes(self)

    _optimize_final_module._fomas = True  # type: ignore[attr-defined]
    CPUCodeLibrary._optimize_final_module = _optimize_final_module
    return True


_glue_without_final_passes()


def _inner_without_machine_code() -> bool:
    """Let the libraries of :func:`inner` functions stop at LLVM's IR (True where
    installed).

    Python never calls an inner function; its callers link its (optimized) IR into
    their own module, and their machine code holds it. Numba still emits machine code
    for every library it compiles, so the MPC law's solver was emitted once in its own
    library, then again in each caller's up to the compiled block. Here an inner
    function's library is finalized without being added to the JIT engine (no machine
    code, no symbols), is cached as its IR (numba's "bitcode" kind, loaded for a caller
    that links it) rather than as object code, and its environment (numba's, which
    ``print`` needs) is set in each library that links it in, once that library is in
    the engine (the symbol is not in the engine before). Where numba lacks these
    internals (another version), every library gets its machine code as before.
    """
    try:
        from numba.core.codegen import CPUCodeLibrary, JITCPUCodegen

        final = CPUCodeLibrary._finalize_final_module
        serialize = CPUCodeLibrary.serialize_using_object_code
        set_env = JITCPUCodegen.set_env
        CPUCodeLibrary._finalize_dynamic_globals  # noqa: B018 - used below
        CPUCodeLibrary._verify_declare_only_symbols  # noqa: B018
    except (ImportError, AttributeError):  # pragma: no cover - another numba
        return False
    if getattr(final, "_fomas", False):
        return True

    def _finalize_final_module(self):
        if _is_in(self, _INNER):
            self._finalize_dynamic_globals()
            self._verify_declare_only_symbols()
            self._finalized = True
            return
        final(self)
        engine = self._codegen._engine
        for env_name, env in _ENVS.items():  # an inner callee's, linked in here
            if engine.get_global_value_address(env_name):
                set_env(self._codegen, env_name, env)

    def serialize_using_object_code(self):
        if _is_in(self, _INNER):
            return self.serialize_using_bitcode()
        return serialize(self)

    def _set_env(self, env_name, env):
        # the address, not numba's table of symbols: an inner function's library loaded
        # from an older cache entry (its object code) enters its symbols in the table
        # without adding its code to the engine
        if self._engine.get_global_value_address(env_name):
            set_env(self, env_name, env)
        else:
            _ENVS[env_name] = env  # an inner function's: set where a caller links it

    _finalize_final_module._fomas = True  # type: ignore[attr-defined]
    CPUCodeLibrary._finalize_final_module = _finalize_final_module
    CPUCodeLibrary.serialize_using_object_code = serialize_using_object_code
    JITCPUCodegen.set_env = _set_env
    return True


_inner_without_machine_code()


def kernel(fn):
    """``numba.njit`` with :data:`NJIT` (a decorator)."""
    return nb.njit(**NJIT)(fn)


def driver(fn):
    """``numba.njit`` with :data:`NJIT` but never inlined (a decorator).

    For the composed step's drivers: each compiles (and is cached) once as its own
    function, and a caller that runs them many times (the compiled block) calls them
    rather than compiling their whole bodies again inside its own.
    """
    return nb.njit(**{**NJIT, "inline": "never"})(fn)


def inner(fn):
    """:func:`driver` for compiled callers only (a decorator): without numba's
    C-Python wrapper (the block calls the composed step and rhs; Python never does), a
    fifth of a driver's compile; and without machine code of its own (see
    :func:`_inner_without_machine_code`): its callers link its code into theirs."""
    fn = nb.njit(**{**NJIT, "inline": "never", "no_cpython_wrapper": True})(fn)
    _register(_INNER, fn)
    return fn


def linker(fn):
    """Mark the compiled function ``fn`` as glue whichever way it is compiled, and
    return it (a decorator, above numba's): its final module, where the compiled
    functions it calls are linked in, is not optimized again (see
    :func:`_glue_without_final_passes`). For a caller whose heavy parts are compiled
    functions of their own (the MPC law's update, PECE's step around the history's
    push): their code was optimized when they were compiled, its own function is
    optimized before linking, and each level of callers would otherwise run LLVM's
    module passes over all of it again. The compiled block is one too
    (:func:`fomas.compose.compose_block`)."""
    _register(_LINKERS, fn)
    return fn


@kernel
def mx(a, b):
    """``np.maximum(a, b)`` of two floats (NaN wins)."""
    if np.isnan(a) or np.isnan(b):
        return a + b
    return a if a > b else b


@kernel
def mn(a, b):
    """``np.minimum(a, b)`` of two floats (NaN wins)."""
    if np.isnan(a) or np.isnan(b):
        return a + b
    return a if a < b else b


@kernel
def sgn(z, width):
    """``sign(z)``, or ``clip(z / width, -1, 1)`` when ``width > 0`` (a boundary layer)."""
    if width > 0:
        x = z / width
        if x < -1.0:
            return -1.0
        if x > 1.0:
            return 1.0
        return x
    if z > 0:
        return 1.0
    if z < 0:
        return -1.0
    if z == 0:
        return 0.0
    return z  # NaN


@kernel
def row_dot(x, M, k):
    """``(M x)[k]``, summed in order (as ``x[0] M[k, 0] + x[1] M[k, 1] + ...``)."""
    acc = x[0] * M[k, 0]
    for j in range(1, x.shape[0]):
        acc = acc + x[j] * M[k, j]
    return acc


@kernel
def sumsq(x):
    """``np.sum(x ** 2)`` of a short vector, in order (as numpy below 8 terms)."""
    acc = x[0] * x[0]
    for j in range(1, x.shape[0]):
        acc += x[j] * x[j]
    return acc


@kernel
def sumsq_diff(a, b):
    """``np.sum((a - b) ** 2)`` of two short vectors, in order."""
    d = a[0] - b[0]
    acc = d * d
    for j in range(1, a.shape[0]):
        d = a[j] - b[j]
        acc += d * d
    return acc


class Bound:
    """``fn(*args)`` through the compiled entry point of the first call's specialization.

    A dispatcher types every argument at every call; a caller whose argument types never
    change (the engine's step, a history's push) skips that after the first call. The
    caller guarantees the types: C-contiguous arrays of the first call's dtypes and ranks.
    """

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn = fn
        self.call = self._first

    def _first(self, *args: Any) -> Any:
        return self.resolve(*args)(*args)

    def resolve(self, *args: Any) -> Callable[..., Any]:
        """The callable for arguments of the types of ``args`` (compiled, or loaded from
        the cache, if need be), without calling it: for a loop that keeps it in a local
        name (``self.call`` rebinds itself only at the first call)."""
        sigs = getattr(self.fn, "signatures", None)
        if sigs is None:  # under NUMBA_DISABLE_JIT: the Python function itself
            self.call = self.fn
            return self.fn
        sig = tuple(self.fn.typeof_pyval(a) for a in args)
        if sig not in self.fn.overloads:
            self._compile(sig, args)
        self.call = self.fn.overloads[sig].entry_point
        return self.call

    def _compile(self, sig: tuple, args: tuple) -> None:
        self.fn.compile(sig)
