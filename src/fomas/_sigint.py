"""Ctrl-C only where Python code can take it: never in a callback from compiled code.

Python runs a SIGINT handler between any two bytecodes, and the default one raises
``KeyboardInterrupt`` there. Two kinds of place cannot take that exception:

- a callback from compiled code: numba compiles through llvmlite, and LLVM calls back
  into Python (the object cache's hooks, through ctypes) in the middle of its own work.
  An exception there is dropped by ctypes, LLVM goes on with a half-filled buffer, and
  the process can die of a segmentation fault instead of exiting with its message.
  Likewise numba's hooks around llvmlite's lock: an exception there leaves it held;
- a finalizer or weak reference callback (``__del__``, the import system's module
  locks): the exception is "unraisable", printed as ``Exception ignored ...`` with a
  traceback, and dropped, so the command would go on.

So the command's handler (:func:`handler`, and the sweep's, through :func:`take`) first
looks at the interrupted frames: inside llvmlite's binding code, or below it, the
signal is deferred, and a helper thread delivers it again every few hundredths of a
second until it lands in Python code that can raise (numba's own Python code can: the
exception unwinds its compile like any other). An unraisable ``KeyboardInterrupt``
(:func:`unraisable`) is deferred the same way, marked as one the handler has already
acted on (:func:`counted`: the sweep's handler then does not take it for a second
Ctrl-C).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

__all__ = [
    "FOREIGN", "counted", "defer", "handler", "installed", "take", "unraisable", "unsafe",
]  # fmt: skip

#: Modules whose frames, and every frame below them, a Ctrl-C must not cut through:
#: llvmlite's binding, and the import system (a C extension's initialization turns an
#: exception raised in the Python code it runs into ``ImportError: initialization
#: failed``, seen with scipy's, so a Ctrl-C waits for the import to end).
FOREIGN = (
    "llvmlite.binding.ffi", "_frozen_importlib", "_frozen_importlib_external",
    "importlib._bootstrap", "importlib._bootstrap_external",
)  # fmt: skip
#: Seconds between a deferral and its delivery, and between two deliveries.
RETRY_S = 0.02

_lock = threading.Lock()  # guards the state below
_pending = False  # a deferred SIGINT awaits a frame that can take it
_counted = False  # ... and the handler has already acted on it (see unraisable)
_last_counted = False  # what take() found for the delivery it let through
_closing = False  # the command is done: a late delivery is only acknowledged
_worker: threading.Thread | None = None  # the delivering thread, while it runs
_handled = threading.Event()  # the handler ran after the latest delivery
_stop = threading.Event()  # wakes the delivering thread at the command's end


def unsafe(frame: FrameType | None) -> bool:
    """Whether ``frame``, or a frame below it, runs llvmlite's own binding code (or an
    import: see :data:`FOREIGN`).

    llvmlite calls every LLVM function through its ``ffi`` module (a wrapper's
    ``__call__``, inside a lock whose ``__enter__`` and ``__exit__`` call numba's hooks),
    and LLVM calls back into Python from there (numba's object cache hooks). An
    exception raised anywhere below that module's frames is dropped by ctypes or leaves
    its lock held. Anywhere else in numba's compiler, an exception unwinds as usual.

    Parameters
    ----------
    frame : frame or None
        The frame a signal handler receives.

    Returns
    -------
    bool
        True where a ``KeyboardInterrupt`` raised now could be dropped or leave
        llvmlite's lock held.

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
        if frame.f_globals.get("__name__") in FOREIGN:
            return True
        frame = frame.f_back
    return False


def defer(counted: bool = False) -> None:
    """Deliver SIGINT again, from a helper thread, until a handler takes it.

    Each delivery waits for the handler to have run before the next, so one deferred
    Ctrl-C is delivered once; deferring while one is pending adds nothing. Deliveries
    stop when the SIGINT handler in place no longer calls :func:`take`, and at the end
    of :func:`installed`.

    Parameters
    ----------
    counted : bool, optional
        The handler has already acted on this Ctrl-C (it raised, and the exception was
        dropped): :func:`counted` tells the handler so when it comes again.
    """
    global _pending, _counted, _worker
    # the thread is made and started outside the lock: a signal handler that runs in
    # that Python code takes the lock itself (only plain stores run under it here)
    t = threading.Thread(target=_deliver, name="fomas-sigint", daemon=True)
    with _lock:
        if _closing:
            return
        _counted = _counted or (counted and not _pending)
        _pending = True
        if _worker is not None:
            return
        _worker = t
    t.start()


def _deliver() -> None:
    global _pending, _worker
    while True:
        _stop.wait(RETRY_S)
        with _lock:  # no delivery once the command is done (see installed)
            if not _pending or _closing or not _cooperating():
                _pending = False
                _worker = None
                return
            _handled.clear()
            # a real signal, to the main thread: it also ends a wait it is blocked in
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
        while not _handled.wait(0.1):  # the handler runs at the main thread's next bytecode
            if _closing or not _cooperating():
                break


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
    global _pending, _counted, _last_counted
    _handled.set()
    if _closing:
        return False
    if unsafe(frame):
        defer()
        return False
    with _lock:
        _last_counted = _counted
        _pending = _counted = False
    return True


def counted() -> bool:
    """Whether the delivery :func:`take` let through last was one the handler had
    already acted on (a Ctrl-C first raised in a finalizer, then deferred)."""
    return _last_counted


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
            defer(counted=True)
            return
        fallback(info)

    return hook


@contextlib.contextmanager
def installed() -> Iterator[None]:
    """:func:`handler` and :func:`unraisable` in place for the block.

    In the main thread only (elsewhere Python delivers no signal, and nothing is
    changed), and only over Python's own SIGINT handler: one that a caller chose
    (ignoring SIGINT, say) stays. The previous handler and hook are back afterwards.
    """
    import sys

    global _closing, _pending, _counted
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = sys.unraisablehook
    sys.unraisablehook = unraisable(before)
    old = None
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        old = signal.signal(signal.SIGINT, handler)
    _closing = False
    _stop.clear()
    try:
        yield
    finally:
        # a Ctrl-C still deferred came after the work was done: it is dropped, and a
        # delivery already under way reaches this handler, not the one restored below
        with _lock:
            _closing = True
            _pending = _counted = False
            worker = _worker
        _stop.set()
        if worker is not None:
            for _ in range(100):  # Python code between joins: the handler can run
                worker.join(RETRY_S)
                if not worker.is_alive():
                    break
        if old is not None:
            signal.signal(signal.SIGINT, old)
        sys.unraisablehook = before
        _closing = False
