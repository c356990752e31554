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

    Call it as ``bar(done, total)`` (the engine's progress callback) or use
    :meth:`advance`; it stops when ``done`` reaches ``total`` or on :meth:`close`.
    ``extra``: a rich column template (e.g. ``"{task.fields[batches]} batches"``) shown
    last, its fields given as keywords here and to :meth:`advance`; ``done``: the count
    already done (a resumed sweep). With ``enabled=False``, or when stderr is not a
    terminal, nothing is drawn.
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
        """``n`` more done; ``fields`` the ``extra`` columns' values."""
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
    """Stop every bar being drawn (before an error message or on an interrupt)."""
    for bar in list(_LIVE):
        bar.close()
