"""A function computed in a forked process while the command goes on (internal).

``fomas compare`` needs the bound (:func:`fomas.bound.reach`) only once its rows have
run, and the bound needs nothing from them: :meth:`Forked.start` forks a process that
computes it on the other core while the rows run in this one, and :meth:`Forked.result`
takes the value back through a pipe (pickled), with the warnings it raised (shown by
this process, where they would have been shown) and the exception it raised, if any
(raised here). Anything else that goes wrong there (the process dies, the value does not
pickle) makes :meth:`Forked.result` compute the value in this process instead, so the
command sees what it would have seen without the fork. :meth:`Forked.stop` ends the
process and reaps it; it ignores Ctrl-C (the command stops it) and dies with the command.

It forks only where that is safe and can help: on Linux, with two cores or more, no
other thread running, not in a daemon process (a sweep's worker); ``FOMAS_FORK=0`` never
does.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import sys
import warnings
from collections.abc import Callable
from typing import Any

__all__ = [
    "HELPER_TIMEOUT_S", "Forked", "Warmer", "can_fork", "end_helper", "fork_helper", "fork_map",
]  # fmt: skip

#: The longest a command waits for one helper's work before it does the work itself.
HELPER_TIMEOUT_S = 900.0


def can_fork() -> bool:
    """Whether a helper process may be forked here (see the module docstring)."""
    import multiprocessing as mp
    import threading

    if os.environ.get("FOMAS_FORK") == "0" or not sys.platform.startswith("linux"):
        return False
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    if cores < 2 or threading.active_count() > 1:
        return False
    return not mp.current_process().daemon


def fork_helper() -> int | None:
    """``os.fork()`` for a helper process: 0 in the helper, its pid in the command, None
    where the fork failed (no process or memory to spare: the command goes on alone).

    Ctrl-C is blocked across the fork, so that it never lands in the helper before the
    helper ignores it (it would unwind there as if it were the command); the helper
    ignores it, ends with the command (``PR_SET_PDEATHSIG``) and forks no helper of its
    own (``FOMAS_FORK=0`` in its environment).
    """
    parent = os.getpid()
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        pid = os.fork()
    except OSError:
        pid = None
    if pid == 0:  # pragma: no cover - the helper's side
        try:
            from fomas._figure_process import _die_with

            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
            os.environ["FOMAS_FORK"] = "0"
            _die_with(parent, signal.SIGKILL)
        except BaseException:
            os._exit(1)
        return 0
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # a pending Ctrl-C lands here
    return pid


def end_helper(pid: int | None) -> None:
    """Kill the helper ``pid`` (if it still runs) and reap it; None does nothing."""
    if pid is None:
        return
    with contextlib.suppress(ProcessLookupError, ChildProcessError):
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)


class Forked:
    """``fn()`` computed in a forked process (module docstring).

    Use :meth:`start` (None where no process is forked: call ``fn`` yourself), then
    :meth:`result` once, or :meth:`stop`; as a context manager it stops on exit.
    """

    def __init__(self, fn: Callable[[], Any], pid: int, fd: int) -> None:
        self.fn = fn
        self.pid: int | None = pid
        self._fd: int | None = fd

    @classmethod
    def start(cls, fn: Callable[[], Any]) -> Forked | None:
        """Fork the process that computes ``fn()``, or None (:func:`can_fork` false)."""
        if not can_fork():
            return None
        try:
            r, w = os.pipe()
        except OSError:
            return None
        pid = fork_helper()
        if pid == 0:  # pragma: no cover - the child's side (its effects are tested)
            code = 1
            try:
                os.close(r)
                code = _serve(fn, w)
            finally:
                os._exit(code)
        os.close(w)
        if pid is None:
            os.close(r)
            return None
        return cls(fn, pid, r)

    def result(self) -> Any:
        """``fn()``: the process's value, its warnings shown here and its exception raised
        here; computed in this process when the process did not give one."""
        try:
            data = self._read()
        finally:
            self.stop()
        try:
            kind, value, caught = pickle.loads(data) if data else (None, None, [])
        except Exception:  # a truncated or foreign stream: the process failed
            kind = None
        if kind is None:
            return self.fn()
        for message, category, filename, lineno in caught:
            warnings.warn_explicit(message, category, filename, lineno)
        if kind == "error":
            raise value
        return value

    def _read(self) -> bytes:
        import select
        import time

        chunks = []
        deadline = time.monotonic() + HELPER_TIMEOUT_S
        while self._fd is not None:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._fd], [], [], left)[0]:
                return b""  # a helper that hangs: the command computes the value itself
            chunk = os.read(self._fd, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
        return b"".join(chunks)

    def stop(self) -> None:
        """End the process (if it still runs) and reap it; close the pipe."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        pid, self.pid = self.pid, None
        end_helper(pid)

    def __enter__(self) -> Forked:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def fork_map(fn: Callable[[Any], Any], items) -> list:
    """``[fn(x) for x in items]``, the odd-numbered items computed in a forked process
    (:class:`Forked`) while this one computes the others: for independent jobs of about
    the same cost (the bound's linear programs, one per follower). The values are in the
    items' order and are those of the serial list (each job is computed whole in one
    process or the other); serial where no process is forked or there are fewer than
    two items, and the forked half computed here if its process gives no value."""
    items = list(items)
    job = Forked.start(lambda: [fn(x) for x in items[1::2]]) if len(items) > 1 else None
    if job is None:
        return [fn(x) for x in items]
    with job:
        even = [fn(x) for x in items[0::2]]
        odd = job.result()
    out: list = [None] * len(items)
    out[0::2], out[1::2] = even, odd
    return out


class Warmer:
    """Jobs done ahead in a forked process, from the last one back, while this process
    does them in order (``fomas compare``'s rows: their kernels compiled into the cache).

    :meth:`before` is called before this process does job ``k``: it claims the job, or,
    when the forked process is doing it, waits until that is done (then the job loads
    what it compiled). The forked process stops at the first job this process has
    claimed, so each job is compiled once, by one of the two. It never does job 0, ignores
    Ctrl-C, prints nothing, and ends with this process; its jobs' values are thrown away.
    :meth:`stop` ends and reaps it.
    """

    FREE, MINE, THEIRS, DONE = 0, 1, 2, 3

    def __init__(self, pid: int, states: Any, lock: Any) -> None:
        self.pid: int | None = pid
        self._states, self._lock = states, lock

    @classmethod
    def start(cls, jobs: list[Callable[[], Any]]) -> Warmer | None:
        """Fork the process for ``jobs`` (it does ``jobs[-1]``, ``jobs[-2]``, ... down to
        ``jobs[1]``), or None where that cannot help or is not safe (:func:`can_fork`)."""
        import mmap
        import multiprocessing as mp

        if len(jobs) < 2 or not can_fork():
            return None
        try:
            states = mmap.mmap(-1, len(jobs))  # shared with the forked process, all FREE
            lock = mp.get_context("fork").Lock()
        except OSError:  # no shared memory here (/dev/shm): the command compiles alone
            return None
        pid = fork_helper()
        if pid is None:
            return None
        if pid == 0:  # pragma: no cover - the child's side (its effects are tested)
            code = 1
            try:
                quiet = os.open(os.devnull, os.O_WRONLY)
                os.dup2(quiet, 1)
                os.dup2(quiet, 2)
                warnings.simplefilter("ignore")
                for k in range(len(jobs) - 1, 0, -1):
                    with lock:
                        if states[k] != cls.FREE:
                            break
                        states[k] = cls.THEIRS
                    try:
                        jobs[k]()
                    except Exception:  # the command's own run of the row reports it
                        pass
                    finally:
                        with lock:
                            states[k] = cls.DONE
                code = 0
            finally:
                os._exit(code)
        return cls(pid, states, lock)

    def before(self, k: int) -> None:
        """Claim job ``k``, or wait while the forked process does it."""
        import time

        if not self._alive():
            return  # it ended (or was killed, perhaps holding the lock): nothing to wait for
        if self._lock.acquire(timeout=5):
            try:
                if self._states[k] == self.FREE:
                    self._states[k] = self.MINE
                    return
            finally:
                self._lock.release()
        deadline = time.monotonic() + HELPER_TIMEOUT_S
        while self._states[k] == self.THEIRS and self._alive():
            if time.monotonic() > deadline:
                self.stop()  # a helper that hangs: the command compiles the row itself
                return
            time.sleep(0.02)

    def _alive(self) -> bool:
        if self.pid is None:
            return False
        try:
            done, _ = os.waitpid(self.pid, os.WNOHANG)
        except ChildProcessError:
            done = self.pid
        if done:
            self.pid = None
        return not done

    def stop(self) -> None:
        """End the forked process (if it still runs) and reap it."""
        pid, self.pid = self.pid, None
        end_helper(pid)


def _serve(fn: Callable[[], Any], w: int) -> int:  # pragma: no cover - in the child
    """Compute ``fn()`` and write ``(kind, value, warnings)`` pickled to ``w``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            kind, value = "value", fn()
        except Exception as exc:
            kind, value = "error", exc
    seen = [(str(c.message), c.category, c.filename, c.lineno) for c in caught]
    try:
        payload = pickle.dumps((kind, value, seen), pickle.HIGHEST_PROTOCOL)
    except Exception:
        return 1  # the command computes it itself
    view = memoryview(payload)
    while view:
        view = view[os.write(w, view) :]
    os.close(w)
    return 0
