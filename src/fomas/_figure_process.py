"""Figures drawn by a process forked when a command starts, while the run computes.

``fomas run`` needs matplotlib only for its figures, at the end; importing it (and the
figures' other modules) takes about a third of a second. :class:`FigureProcess` forks
a process first, before the command's own imports: it imports what drawing needs on
another core while the command simulates, then waits. :meth:`FigureProcess.submit`
hands it the arrays of the run's dataset (a ``Frame``, :mod:`fomas.analysis._frame`, so
that the process imports matplotlib and none of xarray, pandas or numba; the command
goes on writing its other files);
:meth:`FigureProcess.result` waits for the PNG files, drawn by the process and one
worker it forks (the same bytes as :func:`fomas.analysis.make_figures` in this
process). Anything that goes wrong there (the process dies, a figure fails) is done
again in this process, so the command sees the errors and files it would have seen
without it. :meth:`FigureProcess.close` stops the process and its worker and waits for
both, so nothing writes into an output being removed.

This module imports nothing but the standard library: the command that starts the
process has imported nothing heavy yet.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

__all__ = ["EARLY", "MAX_DATASET_BYTES", "FigureProcess", "figure_workers"]

#: The largest dataset handed to the figure process (pickled, in memory, through a pipe);
#: larger ones are drawn in the command's own process.
MAX_DATASET_BYTES = 128 * 2**20

#: The figures drawn from the swarm alone (:func:`fomas.results.graph_dataset`), before
#: the run: ``fomas run`` hands them over first (:meth:`FigureProcess.submit_early`).
EARLY = ("graph",)

#: The largest early job: one that fits in an empty pipe, so that handing it over never
#: waits on the process (still importing then); a larger one is drawn with the rest.
EARLY_MAX_BYTES = 16 * 1024

#: The longest :meth:`FigureProcess.submit` waits for the process to take the dataset
#: (it is then still importing; the figures are then drawn in the command's process).
HANDOVER_S = 30.0


def figure_workers(n_jobs: int) -> int:
    """How many processes draw the figures: one per core up to the figures' number.

    Drawing and PNG compression hold the GIL, so the figures are drawn in forked
    processes (they share the run's arrays, copy on write). Only where forking is safe:
    the ``fork`` start method exists, this process runs no other thread and is not a
    daemon (a Dask worker). ``FOMAS_FIGURE_WORKERS`` sets the number (1: in this
    process). The files are the same bytes either way.

    Parameters
    ----------
    n_jobs : int
        The number of figures to draw.

    Returns
    -------
    int
        The number of processes (1: draw in this process).

    Raises
    ------
    fomas.errors.InputError
        When ``FOMAS_FIGURE_WORKERS`` is not an integer.
    """
    import multiprocessing as mp
    import threading

    env = os.environ.get("FOMAS_FIGURE_WORKERS")
    if env is not None:
        try:
            want = int(env)
        except ValueError:
            from fomas.errors import InputError

            raise InputError(f"FOMAS_FIGURE_WORKERS must be an integer, got {env!r}") from None
    else:
        want = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    if want <= 1 or n_jobs <= 1:
        return 1
    if "fork" not in mp.get_all_start_methods() or threading.active_count() > 1:
        return 1
    if mp.current_process().daemon:
        return 1
    return min(want, n_jobs)


class FigureProcess:
    """A process forked to draw a run's figures (module docstring).

    Use :meth:`start` (None where forking is not safe or one process is asked for), then
    :meth:`submit` and :meth:`result`, and :meth:`close` in every case (a context
    manager closes it).
    """

    def __init__(self, pid: int, result_fd: int) -> None:
        self.pid: int | None = pid
        self._result_fd: int | None = result_fd
        self._job: tuple[Any, Path, dict] | None = None
        self._done: list[Path] | None = None
        self._job_w: int | None = None

    @classmethod
    def start(
        cls, setup: Callable[[], tuple[Callable[[], Any], Callable[[], Any]]] | None = None
    ) -> FigureProcess | None:
        """Fork the figure process, which imports what drawing needs and waits.

        Parameters
        ----------
        setup : callable, optional
            Called first in the new process; returns two factories of context managers:
            the one the process imports in (e.g. xarray told that Dask is absent) and
            the one it draws in (e.g. the command's way of printing warnings).

        Returns
        -------
        FigureProcess or None
            None where the figures are drawn in this process (:func:`figure_workers`
            gives 1: one core, ``FOMAS_FIGURE_WORKERS=1``, no ``fork``, other threads).
        """
        if figure_workers(2) <= 1:
            return None
        job_r, job_w = os.pipe()
        res_r, res_w = os.pipe()
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child's side (its effects are tested)
            code = 1
            try:
                _die_with(parent, signal.SIGTERM)
                os.close(job_w)
                os.close(res_r)
                code = _serve(job_r, res_w, setup)
            finally:
                os._exit(code)
        os.close(job_r)
        os.close(res_w)
        proc = cls(pid, res_r)
        proc._job_w = job_w
        return proc

    # -- the command's side ---------------------------------------------------------------
    def submit(
        self,
        ds: Any,
        out_dir: str | os.PathLike[str],
        *,
        realization: int = 0,
        band: float = 0.02,
        dpi: float = 150,
        figures: Iterable[str] | None = None,
    ) -> None:
        """Hand the process the job of :func:`fomas.analysis.make_figures` (the same
        arguments).

        The dataset is pickled through a pipe (nothing is written to disk); this waits
        only while the process reads it, at most :data:`HANDOVER_S` seconds. A dataset
        over :data:`MAX_DATASET_BYTES`, or one the process does not take, is kept for
        :meth:`result` to draw in this process.
        """
        out = Path(out_dir)
        kw = {"realization": realization, "band": band, "dpi": dpi, "figures": figures}
        self._job = (ds, out, kw)
        if self._job_w is None:
            return
        try:
            frame = _frame(ds, realization)
            if frame.nbytes > MAX_DATASET_BYTES:
                raise OSError("too large a dataset to hand over")
            self._send(("main", frame, out, {**kw, "realization": 0}))
        except (OSError, pickle.PicklingError, TypeError, AttributeError, ValueError, KeyError):
            self.close()  # the figures are drawn here, by result(), with its errors
        else:
            os.close(self._job_w)
            self._job_w = None

    def submit_early(
        self, ds: Any, out_dir: str | os.PathLike[str], figures: Iterable[str], *, dpi: float = 150
    ) -> None:
        """Hand the process figures whose data is known before the run (the swarm's graph,
        :func:`fomas.results.graph_dataset`): it draws them while the command simulates,
        and leaves them out of :meth:`submit`'s job (the same files either way).

        Only before :meth:`submit`; anything that goes wrong stops the process, and
        :meth:`result` then draws every figure in this process.
        """
        if self._job_w is None or self._job is not None:
            return
        kw = {"figures": list(figures), "dpi": dpi}
        try:
            payload = pickle.dumps(
                ("early", _frame(ds, 0), Path(out_dir), kw), pickle.HIGHEST_PROTOCOL
            )
        except (pickle.PicklingError, TypeError, AttributeError, ValueError, KeyError):
            return  # drawn with the rest
        if len(payload) + 8 > EARLY_MAX_BYTES:
            return  # (a large swarm's graph) drawn with the rest: no wait here
        message = len(payload).to_bytes(8, "little") + payload
        try:
            os.set_blocking(self._job_w, False)
            if os.write(self._job_w, message) != len(message):  # an empty pipe takes it whole
                raise OSError("the early job was cut")
        except OSError:
            self.close()  # the stream is broken: everything is drawn here, by result()

    def _send(self, message: tuple) -> None:
        """``message`` pickled, after its length (8 bytes), through the job pipe; waits
        only while the process reads it, at most :data:`HANDOVER_S` seconds."""
        import select

        payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        os.set_blocking(self._job_w, False)
        deadline = time.monotonic() + HANDOVER_S
        for view in (memoryview(len(payload).to_bytes(8, "little")), memoryview(payload)):
            while view:
                left = deadline - time.monotonic()
                if left <= 0 or not select.select([], [self._job_w], [], left)[1]:
                    raise OSError("the figure process did not take the job")
                with contextlib.suppress(BlockingIOError):
                    view = view[os.write(self._job_w, view) :]

    def result(self, out_dir: str | os.PathLike[str] | None = None) -> list[Path]:
        """The paths of the figures, as :func:`fomas.analysis.make_figures` returns them.

        Waits for the process; where it failed in any way (or never got the job), the
        figures are drawn here, so its errors are raised here as they would be without
        it.

        Parameters
        ----------
        out_dir : str or os.PathLike, optional
            The folder given to :meth:`submit` (checked when given).

        Returns
        -------
        list of pathlib.Path
            The PNG files written, in :data:`fomas.analysis.FIGURES` order.
        """
        if self._done is not None:
            return self._done
        if self._job is None:
            raise RuntimeError("FigureProcess.result before submit")
        ds, out, kw = self._job
        if out_dir is not None and Path(out_dir) != out:
            raise ValueError(f"the figures were submitted for {out}, not {out_dir}")
        paths = None
        if self._result_fd is not None:
            try:
                payload = _read_all(self._result_fd)
                status, value = _loads(payload)
                if status == "ok":
                    paths = value
            finally:
                self.close()
        if paths is None:
            from fomas.analysis.figures import make_figures

            paths = make_figures(ds, out, **kw)
        self._done = paths
        return paths

    def close(self) -> None:
        """Stop the process (and its worker) unless it is done, and wait for it."""
        for name in ("_job_w", "_result_fd"):
            fd = getattr(self, name, None)
            if fd is not None:
                setattr(self, name, None)
                with contextlib.suppress(OSError):
                    os.close(fd)
        if self.pid is None:
            return
        pid, self.pid = self.pid, None
        # a second Ctrl-C must not cut the wait short: the output is removed after it
        mask = _main_thread() and signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)  # its handler stops its worker first
            with contextlib.suppress(ChildProcessError):
                os.waitpid(pid, 0)
        finally:
            if mask is not False:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)

    def __enter__(self) -> FigureProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _frame(ds: Any, realization: int):
    """The ``Frame`` of ``ds``'s realization (an
    :class:`~fomas.errors.InputError`, a ``ValueError``, where it has none such: the
    figures are then drawn in the command's process, which raises it)."""
    from fomas.analysis._frame import Frame

    if isinstance(ds, Frame):  # one realization's already
        return ds
    from fomas.analysis.data import select_realization

    return Frame.of(select_realization(ds, realization))


# -- the figure process's side ----------------------------------------------------------

#: The worker the figure process forked (0: none), stopped by its SIGTERM handler.
_WORKER = [0]


def _on_term(signum, frame) -> None:  # pragma: no cover - runs in the figure process
    pid = _WORKER[0]
    if pid:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(OSError):
            os.waitpid(pid, 0)
    os._exit(1)


def _die_with(parent: int, sig: int) -> None:  # pragma: no cover - in the forked processes
    """End this process (by ``sig``) when its ``parent`` ends, so that an orphan never
    writes into an output its killed command left (Linux's ``PR_SET_PDEATHSIG``; a
    parent already gone ends it at once)."""
    import ctypes

    # not Linux (no prctl): the pipes' ends still stop the process once it reads them
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, int(sig), 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:
        os._exit(1)


def _main_thread() -> bool:
    """Whether this is the main thread (where the command's signals are handled)."""
    import threading

    return threading.current_thread() is threading.main_thread()


def _loads(payload: bytes) -> tuple[str, Any]:
    """A process's report, or ``("failed", None)`` when it died before or while sending."""
    try:
        status, value = pickle.loads(payload)
    except Exception:  # nothing (EOF) or a truncated pickle
        return "failed", None
    return status, value


def _read_all(fd: int) -> bytes:
    chunks = []
    while True:
        b = os.read(fd, 1 << 20)
        if not b:
            return b"".join(chunks)
        chunks.append(b)


def _serve(job_fd: int, res_fd: int, setup) -> int:  # pragma: no cover - the child
    """The figure process: import, wait for the job, draw it with one worker, report."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the command handles Ctrl-C, stops us
    signal.signal(signal.SIGTERM, _on_term)
    nothing = contextlib.nullcontext
    context, drawing = setup() if setup is not None else (nothing, nothing)
    with context():
        from fomas.analysis import figures as fig_mod

        fig_mod._warm_up()
    early: dict[str, bytes] = {}  # the figures drawn before the run's dataset came
    early_at: tuple = ()  # ... for this folder and resolution
    status, value = "failed", None
    try:
        while True:
            job = _read_message(job_fd)
            if job is None:
                return 0  # the command ended without figures
            kind, ds, out, kw = pickle.loads(job)
            del job
            if kind == "main":
                break
            early = _draw_early(fig_mod, ds, out, kw, context, drawing)
            early_at = (out, kw.get("dpi"))
        os.close(job_fd)
        with context(), drawing():
            wanted = kw.get("figures")
            names = list(fig_mod.FIGURES) if wanted is None else (
                [wanted] if isinstance(wanted, str) else list(wanted)
            )  # fmt: skip
            same = early_at == (out, kw.get("dpi"))
            kept = {n: b for n, b in early.items() if n in names and same}
            rest = [n for n in names if n not in kept]
            data, jobs = fig_mod._plan(ds, out, **{**kw, "figures": rest})
            drawn = _draw_split(fig_mod, data, jobs) if jobs else []
        done = {p.stem: p for p in drawn}
        # written last, as the others are: after the command's own files (the results
        # come first when the disk fills up)
        for name, png in kept.items():
            done[name] = fig_mod._write_png(png, out / f"{name}.png")
        value = [done[n] for n in fig_mod.FIGURES if n in done]
        status = "ok"
    except Exception:
        value = None
    os.write(res_fd, pickle.dumps((status, value)))
    os.close(res_fd)
    return 0


def _draw_early(fig_mod, ds, out, kw, context, drawing) -> dict[str, bytes]:  # pragma: no cover
    """The early figures, drawn here into memory (none where anything fails: the run's
    job then draws them too); they are written with the run's figures."""
    try:
        with context(), drawing():
            data, jobs = fig_mod._plan(ds, out, **kw, make=False)  # nothing on disk yet
            return {job[0]: b for job in jobs if (b := fig_mod._render(data, job)) is not None}
    except Exception:
        return {}


def _read_message(fd: int) -> bytes | None:
    """One framed message of the job pipe (None at its end; EOFError when cut short)."""
    head = _read_exactly(fd, 8)
    if head is None:
        return None
    body = _read_exactly(fd, int.from_bytes(head, "little"))
    if body is None:
        raise EOFError("the job pipe ended inside a message")
    return body


def _read_exactly(fd: int, n: int) -> bytes | None:
    """``n`` bytes of ``fd``, or None if it ends first (at once or midway)."""
    chunks, got = [], 0
    while got < n:
        b = os.read(fd, min(n - got, 1 << 20))
        if not b:
            return None
        chunks.append(b)
        got += len(b)
    return b"".join(chunks)


def _draw_split(fig_mod, data, jobs: list) -> list[Path]:  # pragma: no cover - the child
    """The jobs drawn by this process and one worker it forks.

    The two take the next job from a pipe of job numbers (the costliest first) until it
    is empty, so neither waits on the other's share.
    """
    order = sorted(range(len(jobs)), key=lambda k: fig_mod._COST.get(jobs[k][0], 1.0), reverse=True)
    queue_r, queue_w = os.pipe()
    os.write(queue_w, bytes(order))  # fewer than 256 jobs, each one byte
    os.close(queue_w)
    res_r, res_w = os.pipe()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
    try:
        me = os.getpid()
        pid = os.fork()
        if pid == 0:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
            _die_with(me, signal.SIGKILL)
            payload = ("failed", None)
            try:
                os.close(res_r)
                payload = ("ok", _take(fig_mod, data, jobs, queue_r))
            except BaseException:
                pass
            finally:
                with contextlib.suppress(BaseException):
                    os.write(res_w, pickle.dumps(payload))
                os._exit(0)
        _WORKER[0] = pid
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
    os.close(res_w)
    try:
        mine = _take(fig_mod, data, jobs, queue_r)
    finally:
        raw = _read_all(res_r)
        os.close(res_r)
        os.close(queue_r)
        os.waitpid(_WORKER[0], 0)
        _WORKER[0] = 0
    status, theirs = _loads(raw)
    if status != "ok":  # the worker died or failed: everything here (the same files)
        return [p for p in (fig_mod._draw_one(data, job) for job in jobs) if p is not None]
    out: dict[int, Path | None] = dict(mine + theirs)
    return [p for k in range(len(jobs)) if (p := out.get(k)) is not None]


def _take(fig_mod, data, jobs: list, queue_fd: int) -> list[tuple[int, Path | None]]:
    """Draw the jobs whose numbers this process reads from the queue, until it is empty."""
    done = []
    while True:
        b = os.read(queue_fd, 1)  # one byte: a pipe read that small is atomic
        if not b:
            return done
        done.append((b[0], fig_mod._draw_one(data, jobs[b[0]])))
