"""What the sweep installs in its Dask workers (imported only where Dask runs)."""

from __future__ import annotations

import signal
import threading
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["IgnoreInterrupts"]


class IgnoreInterrupts(WorkerPlugin):
    """The worker process ignores SIGINT from its start on.

    A terminal's Ctrl-C reaches every process of its group; the sweep's own process
    stops the workers in order (see :mod:`fomas.sweep.interrupts`), so they must not
    die mid-task with a traceback of their own.
    """

    name = "fomas-ignore-sigint"
    idempotent = True

    def setup(self, worker: Any) -> None:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
