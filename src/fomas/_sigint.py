"""Ctrl-C only where Python code can take it: never in a callback from compiled code.

Python runs a SIGINT handler between any two bytecodes, and the default one raises
``KeyboardInterrupt`` there. Two kinds of place cannot take that exception:

- a callback from compiled code: numba compiles through llvmlite, and LLVM calls back
  into Python (the object cache's hooks, through ctypes) in the middle of its own work.
  An exception there is dropped by ctypes, LLVM goes on with a half-filled buffer, and
  the process can die of a segmentation fault instead of exiting with its message;
- a finalizer or weak reference callback (``__del__``, the import system's module
  locks): the exception is "unraisable", printed as ``Exception ignored ...`` with a
  traceback, and dropped, so the command would go on.

So the command's handler (:func:`handler`, and the sweep's, through :func:`take`) first
looks at the interrupted frames: inside a callback from LLVM the signal is deferred,
and a helper thread delivers it again every few hundredths of a second until it lands
in Python code that can raise (numba's own Python code can: the exception unwinds its
compile like any other). An unraisable ``KeyboardInterrupt`` (:func:`unraisable`) is
deferred the same way.
"""

from __future__ import annotations

import _thread
import contextlib
import signal
import threading
import time
from collections.abc import Iterator
from types import FrameType

__all__ = ["FOREIGN", "defer", "handler", "installed", "take", "unraisable", "unsafe"]

#: Modules whose ``__call__`` calls compiled code that may call back into Python.
FOREIGN = ("llvmlite.binding.ffi",)
#: Seconds between two deliveries of a deferred SIGINT.
RETRY_S = 0.02

_lock = threading.Lock()
_pending = False  # a deferred SIGINT awaits a frame that can take it
_closing = False  # the command is done: a late redelivery is only acknowledged
_thread_: list[threading.Thread] = []  # the redelivering thread, while it runs
_handled = threading.Event()  # the handler ran after the latest redelivery


def unsafe(frame: FrameType | None) -> bool:
    """Whether ``frame`` runs in a callback from compiled code, or below one.

    llvmlite calls every LLVM function through one Python wrapper
    (``llvmlite.binding.ffi``'s ``__call__``); a Python frame whose caller is that
    wrapper is LLVM calling back into Python (numba's object cache hooks). Anywhere
    else in numba's compiler, an exception unwinds as usual.

    Parameters
    ----------
    frame : frame or None
        The frame a signal handler receives.

    Returns
    -------
    bool
        True where a ``KeyboardInterrupt`` raised now would be dropped by ctypes.

    Examples
    --------
    >>> import sys
    >>> from fomas._sigint import unsafe
    >>> unsafe(sys._getframe())
    False
    >>> unsafe(None)
    False
    """
    while frame is not None:
        caller = frame.f_back
        if (
            caller is not None
            and caller.f_code.co_name == "__call__"
            and caller.f_globals.get("__name__") in FOREIGN
        ):
            return True
        frame = caller
    return False


def defer() -> None:
    """Deliver SIGINT again, from a helper thread, until a handler takes it.

    Each delivery waits for the handler to have run before the next, so a deferred
    Ctrl-C is never delivered twice. Calling it while one is already pending does
    nothing more.
    """
    global _pending
    with _lock:
        if _pending or _closing:
            return
        _pending = True
        t = threading.Thread(target=_redeliver, name="fomas-sigint", daemon=True)
        _thread_[:] = [t]
    t.start()


def _redeliver() -> None:
    while True:
        time.sleep(RETRY_S)
        with _lock:  # no delivery once the command is done (see installed)
            if not _pending:
                return
            _handled.clear()
            _thread.interrupt_main()
        _handled.wait(1.0)  # bounded: a handler that does not call take() never sets it


def take(frame: FrameType | None) -> bool:
    """The first step of a SIGINT handler: may it act on the signal now?

    Parameters
    ----------
    frame : frame or None
        The frame the handler received.

    Returns
    -------
    bool
        True where the handler may go on (raise, record it); False where the signal
        was deferred (the handler must return at once: it will be called again).
    """
    global _pending
    _handled.set()
    if _closing:
        return False
    if unsafe(frame):
        defer()
        return False
    with _lock:
        _pending = False
    return True


def handler(signum: int, frame: FrameType | None) -> None:
    """The command's SIGINT handler: ``KeyboardInterrupt``, where it can be raised."""
    if take(frame):
        raise KeyboardInterrupt


#: Marks a SIGINT handler that calls :func:`take` (a deferred signal reaches it again).
handler.takes_deferred = True  # type: ignore[attr-defined]


def _cooperating() -> bool:
    try:
        h = signal.getsignal(signal.SIGINT)
    except ValueError:  # pragma: no cover - not the main interpreter
        return False
    return bool(getattr(h, "takes_deferred", False))


def unraisable(fallback):
    """An unraisable-exception hook that defers a ``KeyboardInterrupt``.

    A Ctrl-C that lands in a callback Python cannot raise from (a weak reference's, a
    finalizer's) is delivered again instead of being printed and dropped, where the
    SIGINT handler in place calls :func:`take` (:func:`handler`, the sweep's); every
    other unraisable exception goes to ``fallback`` (the hook in place before).

    Examples
    --------
    >>> import types
    >>> from fomas._sigint import unraisable
    >>> seen = []
    >>> hook = unraisable(seen.append)
    >>> hook(types.SimpleNamespace(exc_value=ValueError("x")))
    >>> [type(u.exc_value).__name__ for u in seen]
    ['ValueError']
    """

    def hook(info) -> None:
        if isinstance(info.exc_value, KeyboardInterrupt) and _cooperating():
            defer()
            return
        fallback(info)

    return hook


@contextlib.contextmanager
def installed() -> Iterator[None]:
    """:func:`handler` and :func:`unraisable` in place for the block.

    In the main thread only (elsewhere Python delivers no signal), and only over
    Python's own SIGINT handler: one that a caller chose (ignoring SIGINT, say) stays.
    The previous handler and hook are back afterwards.
    """
    import sys

    global _closing, _pending
    before = sys.unraisablehook
    sys.unraisablehook = unraisable(before)
    old = None
    main = threading.current_thread() is threading.main_thread()
    if main and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        old = signal.signal(signal.SIGINT, handler)
    _closing = False
    try:
        yield
    finally:
        # a Ctrl-C still deferred came after the work was done: it is dropped, and a
        # delivery already under way reaches this handler, not the one restored below
        with _lock:
            _closing = True
            _pending = False
        for t in list(_thread_):
            for _ in range(100):  # Python code between joins: the handler can run
                t.join(RETRY_S)
                if not t.is_alive():
                    break
        _thread_.clear()
        if old is not None:
            signal.signal(signal.SIGINT, old)
        sys.unraisablehook = before
        _closing = False
