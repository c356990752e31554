"""Ctrl-C during a sweep: stop soon, keep every committed batch, never hang.

A ``KeyboardInterrupt`` raised inside Dask's client (while it waits on its event loop
thread, or holds a lock through the scheduler) can leave that client waiting forever.
So while a sweep holds Dask, SIGINT does not raise: :class:`Interrupts` records it, and
the driver's loop, which polls its futures, stops at its next turn (within a fraction of
a second), cancels what is left and closes the cluster. A commit in progress always
completes first (a batch file is renamed into place whole, or not at all). Outside
those zones SIGINT raises ``KeyboardInterrupt`` as usual.

Two safety nets: if the orderly stop has not ended the process ``grace`` seconds after
the first SIGINT, and at a second SIGINT, the process prints what was kept and exits
with status 130 at once (``os._exit``; worker processes end with their parent). Either
way the committed batches are intact, and the next run of the same command resumes.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

from fomas import _sigint

__all__ = ["Interrupted", "Interrupts"]

#: Seconds after the first SIGINT at which the process exits, whatever it is doing.
GRACE_S = 8.0


class Interrupted(KeyboardInterrupt):
    """A sweep stopped by SIGINT; ``str()`` says what was kept and how to resume.

    A subclass of :class:`KeyboardInterrupt`, so code that handles Ctrl-C handles it
    too. :class:`Interrupts` raises it with the line its ``note`` returns.

    Examples
    --------
    >>> from fomas.sweep.interrupts import Interrupted
    >>> try:
    ...     raise Interrupted("committed batches are kept in out (4 of 8 realizations)")
    ... except KeyboardInterrupt as exc:
    ...     print(type(exc).__name__, "-", exc)
    Interrupted - committed batches are kept in out (4 of 8 realizations)
    """


class Interrupts:
    """SIGINT handling for the duration of a sweep (a context manager).

    Entering installs the handler (only in the main thread; elsewhere nothing is
    installed), leaving restores the previous one and cancels the grace timer. Outside
    any :meth:`zone`, SIGINT raises :class:`Interrupted` at once. Use :meth:`zone`
    around code where SIGINT must not raise: ``"dask"`` (the loop then checks
    ``requested``, or calls :meth:`check`) and ``"commit"`` (deferred until the
    commit is done). The first SIGINT also starts a timer: ``grace`` seconds later,
    unless the context has been left by then, the process writes ``note()`` to stderr
    and exits with status 130 (``os._exit``), whatever it is doing; a second SIGINT
    does so at once.

    Parameters
    ----------
    note : callable
        Called without arguments, returns the line to print (what was kept, how to
        resume); it is the message of every :class:`Interrupted` raised.
    grace : float, optional
        Seconds from the first SIGINT to the forced exit (default ``GRACE_S``,
        8 s).

    Attributes
    ----------
    requested : bool
        Whether SIGINT came while the handler was installed.

    Examples
    --------
    A SIGINT in a zone is recorded, and raised as :class:`Interrupted` when the zone
    is left:

    >>> import os
    >>> import signal
    >>> from fomas.sweep.interrupts import Interrupted, Interrupts
    >>> with Interrupts(lambda: "2 of 4 realizations kept") as intr:
    ...     try:
    ...         with intr.zone("commit"):
    ...             os.kill(os.getpid(), signal.SIGINT)
    ...             print("commit done, requested:", intr.requested)
    ...     except Interrupted as exc:
    ...         print("stopped:", exc)
    commit done, requested: True
    stopped: 2 of 4 realizations kept
    """

    def __init__(self, note: Callable[[], str], grace: float = GRACE_S) -> None:
        self.note = note
        self.grace = float(grace)
        self.requested = False
        self._zones: list[str] = []
        self._old: Any = None
        self._timer: threading.Timer | None = None
        self._installed = False

    # -- installing ----------------------------------------------------------------------
    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._old)
            self._installed = False
        if self._timer is not None:
            self._timer.cancel()

    # -- zones -------------------------------------------------------------------------------
    @contextlib.contextmanager
    def zone(self, name: str) -> Iterator[None]:
        """A context in which SIGINT does not raise: it is recorded in ``requested``.

        Leaving the outermost zone with a request pending raises :class:`Interrupted`,
        and so does an error raised in a zone after SIGINT (a cluster whose workers the
        Ctrl-C reached as they started). Zones nest.

        Parameters
        ----------
        name : str
            A label for the zone; the sweep uses ``"dask"`` and ``"commit"``. Every
            zone behaves the same whatever its name.

        Raises
        ------
        Interrupted
            On leaving the outermost zone after SIGINT, or in place of an
            :class:`Exception` raised inside after SIGINT.

        Examples
        --------
        Without SIGINT, a zone changes nothing:

        >>> from fomas.sweep.interrupts import Interrupts
        >>> with Interrupts(lambda: "nothing was written") as intr:
        ...     with intr.zone("dask"):
        ...         with intr.zone("commit"):
        ...             intr.check()
        >>> intr.requested
        False
        """
        self._zones.append(name)
        try:
            yield
        except Exception:
            if self.requested:
                raise Interrupted(self.note()) from None
            raise
        finally:
            self._zones.pop()
        if self.requested and not self._zones:
            raise Interrupted(self.note())

    def check(self) -> None:
        """Raise :class:`Interrupted` if SIGINT came (call at a safe point of a loop).

        Raises
        ------
        Interrupted
            When ``requested`` is set, with the line ``note()`` returns.
        """
        if self.requested:
            raise Interrupted(self.note())

    # -- the handler -------------------------------------------------------------------------
    def _handler(self, signum: int, frame: Any) -> None:
        if not _sigint.take(frame):  # in a callback from LLVM: delivered again soon
            return
        if _sigint.counted():  # the same Ctrl-C, raised where it was dropped: again
            if not self._zones:
                raise Interrupted(self.note())
            return
        if self.requested:  # a second Ctrl-C: leave now
            self._exit_now()
        self.requested = True
        self._timer = threading.Timer(self.grace, self._exit_now)
        self._timer.daemon = True
        self._timer.start()
        if not self._zones:
            raise Interrupted(self.note())

    _handler.takes_deferred = True  # type: ignore[attr-defined]  # see fomas._sigint

    def _exit_now(self) -> None:
        with contextlib.suppress(Exception):
            sys.stderr.write(f"\nfomas: interrupted; {self.note()}\n")
            sys.stderr.flush()
        os._exit(130)
