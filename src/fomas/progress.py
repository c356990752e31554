"""Progress bars drawn by rich, on stderr, only when stderr is a terminal.

:class:`Bar` is what the commands show while they work: the steps of a run (``fomas
run``, each row of ``fomas compare``) and the realizations of a sweep. It is quiet when
stderr is not a terminal (a log file, CI) or with ``--quiet``, so output that is read by
programs never holds a bar. Warnings printed while a bar is drawn go above it (rich
redirects the output of ``print`` for as long as the bar is live).
"""

from __future__ import annotations

import sys
import time
from typing import Any

__all__ = ["Bar", "stop_all"]

_LIVE: list[Bar] = []  # the bars being drawn (at most one at a time)


class Bar:
    """A progress bar of ``total`` ``unit`` (steps, realizations) labelled ``label``.

    Call it as ``bar(done, total)`` (the engine's progress callback, see
    :func:`fomas.sim.simulate`) or use :meth:`advance`; it stops when ``done`` reaches
    ``total`` or on :meth:`close`. The bar shows the label, the bar, ``done/total``,
    the unit, the rate (per second), the time elapsed and the time left, then the
    ``extra`` column. With ``enabled=False``, or when ``stream`` is not a terminal,
    nothing is drawn (the count is still kept in ``done``).

    Parameters
    ----------
    total : int
        The count at which the work is done (shown as at least 1).
    unit : str
        What is counted, shown after the count (``"steps"``, ``"realizations"``).
    label : str, optional
        Shown first, before the bar.
    done : int, optional
        The count already done (a resumed sweep); the rate counts only what is done
        from here on.
    enabled : bool, optional
        False draws nothing (``--quiet``).
    extra : str, optional
        A rich column template shown last, e.g. ``"{task.fields[batches]} batches"``;
        its fields are given as keywords here and to :meth:`advance`.
    stream : file-like, optional
        Where the bar is drawn; ``sys.stderr`` by default. Nothing is drawn unless
        ``stream.isatty()`` is true.
    **fields
        The starting values of the ``extra`` template's fields.

    Attributes
    ----------
    done : int
        The count done so far.
    progress : rich.progress.Progress or None
        The rich display while the bar is drawn, None when nothing is (or no longer)
        drawn.

    Examples
    --------
    Not a terminal, so nothing is drawn, but the count is kept:

    >>> import io
    >>> from fomas.progress import Bar
    >>> bar = Bar(100, "steps", "run", stream=io.StringIO())
    >>> bar(40, 100)
    >>> bar.done, bar.progress is None
    (40, True)

    A stream that says it is a terminal gets the bar, which stops at ``total``:

    >>> class Terminal(io.StringIO):
    ...     def isatty(self):
    ...         return True
    >>> term = Terminal()
    >>> bar = Bar(10, "steps", "run", stream=term)
    >>> bar.advance(4)
    >>> bar(10, 10)
    >>> "10/10" in term.getvalue(), bar.progress is None
    (True, True)
    """

    def __init__(
        self, total: int, unit: str, label: str = "", *, done: int = 0, enabled: bool = True,
        extra: str = "", stream: Any = None, **fields: Any,
    ) -> None:  # fmt: skip
        self.progress = None
        self.done = done
        stream = stream if stream is not None else sys.stderr
        if not enabled or not getattr(stream, "isatty", lambda: False)():
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        columns = [
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn(unit),
            TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(),
            TextColumn("elapsed,"),
            TimeRemainingColumn(),
            TextColumn("left"),
        ]
        if extra:
            columns.append(TextColumn(extra))
        self.progress = Progress(*columns, console=Console(file=stream), transient=False)
        self.t0, self.done0 = time.perf_counter(), done
        self.progress.start()
        self.task = self.progress.add_task(
            label, total=max(int(total), 1), completed=done, rate="", **fields
        )
        _LIVE.append(self)

    def __call__(self, done: int, total: int) -> None:
        self.advance(done - self.done)
        if done >= total:
            self.close()

    def advance(self, n: int, **fields: Any) -> None:
        """Count ``n`` more done and update the rate.

        Parameters
        ----------
        n : int
            How many more are done.
        **fields
            New values of the ``extra`` template's fields.
        """
        self.done += n
        if self.progress is None:
            return
        dt = time.perf_counter() - self.t0
        speed = (self.done - self.done0) / dt if dt > 0 else 0.0
        rate = f"{speed:,.0f}/s" if speed >= 10 else f"{speed:.2f}/s" if speed > 0 else ""
        self.progress.update(self.task, advance=n, rate=rate, **fields)

    def close(self) -> None:
        """Stop drawing (the bar's last state stays on the terminal)."""
        if self.progress is not None:
            self.progress.stop()
            self.progress = None
            if self in _LIVE:
                _LIVE.remove(self)


def stop_all() -> None:
    """Stop every bar being drawn (before an error message or on an interrupt).

    Each bar is closed (:meth:`Bar.close`), its last state left on the terminal, so
    that what is printed next is not drawn over.

    Examples
    --------
    >>> import io
    >>> from fomas.progress import Bar, stop_all
    >>> class Terminal(io.StringIO):
    ...     def isatty(self):
    ...         return True
    >>> bar = Bar(10, "realizations", "sweep", stream=Terminal())
    >>> stop_all()
    >>> bar.progress is None
    True
    """
    for bar in list(_LIVE):
        bar.close()
