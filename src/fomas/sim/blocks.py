"""The closed loop in compiled blocks: many steps of the loop and of PECE per call.

:class:`Blocks` drives :func:`fomas.sim.step.block` for a :class:`fomas.sim.loop.Run`:
everything the Python loop evaluates step by step that depends on time only (the
disturbance, the leaders' input, the spoofing offsets, the sensor noise, the plant
noise's sums, the hooks' values) is tabulated a chunk of steps at a time, and the block
writes the recorded steps into the recorder's arrays and keeps who fired. The kernels
and their order are those of the step-by-step loop, so the results are the same bits.
A run takes this path when it can (:meth:`Blocks.usable`): the PECE method without the
start correction, and every part's per-step hook able to tabulate what it
writes (the links' packet-loss draws do; see :meth:`fomas.parts.Part.hook`).
"""

from __future__ import annotations

import numpy as np

from fomas.fractional.history import SingleHistory
from fomas.fractional.methods.pece import _NO_ORDER, PECE

__all__ = ["Blocks"]

#: The most steps one call takes (its events' rows), the most steps tabulated at once,
#: and the most numbers the tables hold.
MAX_STEPS, MAX_CHUNK, MAX_TABLE = 1024, 8192, 1 << 21
#: From this many states, the plant noise's sums are computed in a thread (see
#: :meth:`Blocks.start`).
NOISE_THREAD_STATES = 1024


def _own(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous, writable float array (the compiled call's types never vary)."""
    if a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=np.float64, order="C")


#: Called once each, in order, right after a block's PECE kernels are compiled or loaded
#: (``fomas compare`` forks its helpers there on a cold cache: they inherit the compiled
#: kernels instead of compiling them again beside this process).
AFTER_PECE: list = []


def _compile_pece(st, bk) -> None:
    """Compile PECE's predictor and corrector for the block's types first: the block
    calls them, and a callee compiled inside the block's own compilation would be
    compiled without numba's runtime (the block runs without it)."""
    from numba import typeof

    from fomas.fractional.methods.pece import correct_step, predict_step

    if not hasattr(predict_step, "compile"):  # NUMBA_DISABLE_JIT: plain Python
        return
    hist = st.hist
    order = hist.order if hist.order is not None else _NO_ORDER
    vec, flag = typeof(bk.F), typeof(True)
    predict_step.compile(
        (typeof(0), vec, typeof(hist.state), typeof(order), flag, vec, flag, vec, vec, vec, vec,
         flag)
    )  # fmt: skip
    correct_step.compile((vec, vec, vec, vec, vec, flag, vec, flag))


def _cached(dispatcher) -> bool:
    """Whether numba's disk cache holds a compiled version of ``dispatcher`` (or this
    process has one); True where that cannot be told (nothing is compiled ahead then)."""
    if getattr(dispatcher, "overloads", None):
        return True
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # an internal of numba's that moved: assume cached
        return True


def _drivers(block) -> tuple:
    """The composed step and rhs the compiled ``block`` calls (None, None under numba off)."""
    names = getattr(getattr(block, "py_func", None), "__globals__", {})
    step, rhs = names.get("step"), names.get("rhs")
    if not (hasattr(step, "compile") and hasattr(rhs, "compile")):
        return None, None  # NUMBA_DISABLE_JIT: nothing compiles
    return step, rhs


class Ahead:
    """The composed step compiled into the disk cache by a forked process.

    On a cold cache the block's compilation would compile the composed step and rhs
    inside its own, one after the other, after PECE's kernels; a process forked when the
    block is set up compiles the plant noise's block push and the step (the larger) for
    the types they are called with, on the other core, while this one compiles PECE's
    kernels and then the rhs (:meth:`Blocks._compile_drivers`); this process then loads
    the noise push and the step from the cache (the step in :meth:`wait`, before the
    block's first call). A new combination of parts, whose PECE and noise kernels are
    cached already, so waits for the step alone. The compiled code is the same either
    way: only who compiles it differs. Nothing is forked where it could not help or
    might not be safe: the block already cached, numba off, ``FOMAS_COMPILE_AHEAD=0``, or
    where :func:`fomas._forked.can_fork` says no (one core, a system other than Linux,
    other threads running, a daemon process such as a sweep's worker, ``FOMAS_FORK=0``).
    The process ignores Ctrl-C (the command stops it: :meth:`stop`) and ends with this
    one (``PR_SET_PDEATHSIG``); it writes nothing but numba's cache.
    """

    def __init__(self, pid: int) -> None:
        self.pid: int | None = pid
        #: The process's exit code once :meth:`wait` has seen it end (0: both compiled).
        self.returncode: int | None = None

    @classmethod
    def start(cls, blocks: Blocks) -> Ahead | None:
        """Fork the process for ``blocks`` (not yet run), or None (see the class)."""
        import os

        from fomas._forked import can_fork, fork_helper

        block = blocks.block.fn
        step, _ = _drivers(block)
        if step is None:
            return None  # NUMBA_DISABLE_JIT: nothing compiles
        if os.environ.get("FOMAS_COMPILE_AHEAD") == "0" or _cached(block):
            return None
        if not can_fork():  # Linux, two cores, no other thread, no daemon, no FOMAS_FORK=0
            return None
        pid = fork_helper()
        if pid == 0:  # pragma: no cover - the child's side (its effect is tested)
            code = 1
            try:
                import contextlib
                import warnings

                warnings.simplefilter("ignore")
                # first: the command needs it at its first block (an error there is the
                # command's to meet and report, not this process's)
                with contextlib.suppress(Exception):
                    blocks._compile_noise()
                blocks._compile_drivers(step, None)
                code = 0
            finally:
                os._exit(code)
        return None if pid is None else cls(pid)

    def wait(self) -> None:
        """Wait for the process to end (whatever it managed: a driver it did not compile
        is compiled by the block's own compilation)."""
        import os
        import time

        from fomas._forked import HELPER_TIMEOUT_S

        if self.pid is None:
            return
        deadline = time.monotonic() + HELPER_TIMEOUT_S
        try:
            while True:
                done, status = os.waitpid(self.pid, os.WNOHANG)
                if done:
                    self.returncode = os.waitstatus_to_exitcode(status)
                    break
                if time.monotonic() > deadline:  # it hangs: the block compiles them itself
                    self.stop()
                    return
                time.sleep(0.01)
        except ChildProcessError:
            pass
        except BaseException:
            self.stop()
            raise
        self.pid = None

    def stop(self) -> None:
        """End the process now and reap it (a Ctrl-C, an error before the first block)."""
        from fomas._forked import end_helper

        pid, self.pid = self.pid, None
        end_helper(pid)


def _record_io(run, rec):
    """The recorder's arrays as the compiled block writes them."""
    from fomas.sim.engine import RecordIO

    r = rec.rec
    est = rec.est if rec.est is not None else np.zeros((1, 1, 1, 1))
    return RecordIO(
        x=r["x"], yhat=r["yhat"], xL=r["x_leaders"], s=r["s"], u_raw=r["u_raw"],
        u_sat=r["u_sat"], est=est, has_est=rec.est is not None,
        est_off=run.sl["est"].start if run.n_est else 0,
        idx=np.ascontiguousarray(rec.idx, dtype=np.int64), k=np.zeros(1, dtype=np.int64),
    )  # fmt: skip


class Blocks:
    """The compiled blocks of one run (internal; see the module docstring).

    Parameters
    ----------
    run : fomas.sim.loop.Run
        The run, before its loop.
    block : fomas._jit.Bound
        The composed :func:`fomas.sim.step.block`.
    rec : fomas.results.Recorder
        The run's recorder (the block writes into its arrays).

    Examples
    --------
    >>> from fomas.scenario import load
    >>> from fomas.seeds import realization_seeds
    >>> from fomas.sim.loop import Run
    >>> run = Run(load("platoon").swarm(), 0.002, 20, realization_seeds(7, 1),
    ...           ("pece", "auto", "auto", 1e-12))
    >>> Blocks.usable(run), run.loop(10, None, 0.0).status
    (True, 'ok')
    """

    def __init__(self, run, block, rec) -> None:
        from fomas.sim.engine import BlockIO

        self.run, self.block = run, block
        st = run.stepper
        R, N, n, d = run.R, run.N, run.n, st.yflat.size
        self.cap = int(max(1, min(MAX_STEPS, MAX_TABLE // max(1, R * N))))  # rows of `fire`
        F, FP, yp = np.empty(d), np.empty(d), np.empty(d)
        # the hooks' targets, written from their tables before each step
        targets = [hk.target for hk in run.hooks]
        if any(t.dtype != np.float64 or not t.flags.c_contiguous for t in targets):
            raise TypeError("a hook's target must be a C-contiguous float64 array")
        hk = tuple(t.reshape(-1) for t in targets) or (np.zeros(0),)
        hk_off = np.cumsum([0, *(t.size for t in targets)]).astype(np.int64)
        shape = st.shape
        self.bk = BlockIO(
            vm=np.empty((R, N, n)), yh=np.empty((R, N, n)), F=F, F2=F.reshape(shape), FP=FP,
            FP2=FP.reshape(shape), yp=yp, yp2=yp.reshape(shape), Rs=np.empty(d), Ts=np.empty(d),
            y0=st.y0, fire=np.zeros((self.cap, R, N), dtype=bool),
            nfire=np.zeros(self.cap, dtype=np.int64), sp_idx=np.zeros((0, 2), dtype=np.int64),
            has_sn=run.measure.std is not None,
            has_noise=bool(st.has_noise), distributed=run.distributed,
            alpha=np.ascontiguousarray(run.alpha, dtype=float),
            yh_off=run.sl["yhat"].start if "yhat" in run.sl else 0,
            leaders_off=run.sl["vL"].start, limit=float(run.sw.divergence_limit),
            t0=float(st.t0), h=float(st.h), check=bool(st.check), hk=hk, hk_off=hk_off,
        )  # fmt: skip
        self._no_noise = np.zeros((1, d))
        self._no_sn = np.zeros((1, 1))
        # the time tables: a chunk of steps at a time
        row = R * N * n + 2 * n + 8 + (run.ro.BL.shape[1] if run.lref is not None else 0)
        row += sum(hk.target.size for hk in run.hooks)
        self.chunk = int(max(2, min(MAX_CHUNK, MAX_TABLE // max(1, row))))
        self.c0 = self.c1 = 0
        self.tabs = ()
        self.rc = _record_io(run, rec)
        self.pool = None
        self.ahead = Ahead.start(self)
        try:
            _compile_pece(st, self.bk)
            while AFTER_PECE:  # (their forks inherit PECE's compiled kernels)
                AFTER_PECE.pop(0)()
            if self.ahead is not None:  # the forked process compiles the step meanwhile
                self._compile_drivers(None, _drivers(block.fn)[1])
                # and, while it still does, the events' decoding the run's end needs
                from fomas.results import unpack_events

                unpack_events([run.n_steps], [np.packbits(np.zeros(R * N, bool))], R, N)
        except BaseException:
            self.stop()
            raise

    def start(self) -> None:
        """Compute the plant noise's sums in a thread beside the blocks, where that can
        help: with plant noise on at least :data:`NOISE_THREAD_STATES` states, on a
        machine with a free core, in a process that is not one of a sweep's workers
        (they take a core each); ``FOMAS_NOISE_THREAD=0`` never does. Same bits either
        way."""
        import multiprocessing as mp
        import os

        st = self.run.stepper
        if not st.has_noise or st.yflat.size < NOISE_THREAD_STATES:
            return  # a small block of sums costs less than handing it to a thread
        if os.environ.get("FOMAS_NOISE_THREAD") == "0":
            return
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
        if cores < 2 or mp.current_process().daemon:
            return
        from concurrent.futures import ThreadPoolExecutor

        self.pool = ThreadPoolExecutor(1, thread_name_prefix="fomas-noise")

    def stop(self) -> None:
        """Wait for the noise thread's work and end it, and end the compiling process if
        it still runs (call once the loop ends, however it ends)."""
        if self.ahead is not None:
            self.ahead.stop()
            self.ahead = None
        if self.pool is not None:
            self.run.stepper.drop_prefetch()
            self.pool.shutdown(wait=True)
            self.pool = None

    @staticmethod
    def usable(run) -> bool:
        """Whether ``run`` can run in blocks.

        Parameters
        ----------
        run : fomas.sim.loop.Run
            The run, before its loop.

        Returns
        -------
        bool
            True for PECE without the start correction, its history's pushes compiled,
            and every per-step hook able to tabulate what it writes.
        """
        st = run.stepper
        noise_ok = not st.has_noise or isinstance(st.noise_hist, SingleHistory)
        return (
            isinstance(st.method, PECE)
            and bool(st._kernel_checks)
            and not st.check
            and noise_ok
            and all(hasattr(hk, "table") and hasattr(hk, "target") for hk in run.hooks)
            and st.t0 == 0.0
        )

    def _compile_noise(self) -> None:
        """Compile the plant noise's block push (in :class:`Ahead`'s process) by computing
        the run's first block of noise sums there: the same arrays, so the same types
        as this process's first block asks for. What the forked process draws and
        pushes is its own copy's (this process's draws and history are untouched)."""
        st = self.run.stepper
        if st.has_noise and isinstance(st.noise_hist, SingleHistory):
            st.noise_block()

    def _compile_drivers(self, step, rhs) -> None:
        """Compile the composed ``step`` and ``rhs`` (either may be None: not this one) for
        the types :func:`fomas.sim.step.block` calls them with (the step in
        :class:`Ahead`'s process, the rhs in this one). The rows of the time tables are
        typed from tables of two times: the disturbance's (a function of time only), and
        the leaders' input's shape; no hook's or measurement's table is made there."""
        run, bk = self.run, self.bk
        ts = bk.t0 + np.arange(2) * bk.h
        L = np.zeros((2, run.ro.BL.shape[1]))
        y2 = run.stepper.yflat.reshape(run.stepper.shape)
        h = float(bk.h)
        if step is not None:
            ty = step.typeof_pyval
            args = (y2, bk.vm, bk.yh, L[0], 0 * h, 0, True, run.io, run.pk)
            step.compile(tuple(ty(a) for a in args))
        if rhs is not None:
            Z = _own(np.zeros((2, 1, 1)) if run.dist is None else run.dist.table(ts))
            ty = rhs.typeof_pyval
            args = (y2, bk.F2, bk.t0 + 0 * h, Z[0], L[0], run.ro, run.pk.fault, run.pk.reference)
            rhs.compile(tuple(ty(a) for a in args))

    def _chunk(self, c0: int) -> None:
        """Tabulate steps ``c0 .. c1 - 1`` (times ``t_{c0} .. t_{c1}``)."""
        run, st = self.run, self.run.stepper
        c1 = min(run.n_steps + 1, c0 + self.chunk)
        K = c1 - c0
        ts = st.t0 + np.arange(c0, c1 + 1) * st.h
        Z = np.zeros((K + 1, 1, 1)) if run.dist is None else run.dist.table(ts)
        k = run.ro.BL.shape[1]
        if run.lref is None:
            L = np.zeros((K + 1, 0))
        else:
            lt = np.asarray(run.lref.table(ts), dtype=float).reshape(K + 1, -1)
            L = np.broadcast_to(lt, (K + 1, k))
        # each step's measurement once, in order: its draws are those of the step's call
        idx, SP, SN = run.measure.table(ts[:K])
        if not np.array_equal(idx, self.bk.sp_idx):
            self.bk = self.bk._replace(sp_idx=np.ascontiguousarray(idx, dtype=np.int64))
        self.c0, self.c1 = c0, c1
        hooks = [hk.table(c0, c1) for hk in run.hooks]
        HK = np.concatenate(hooks, axis=1) if hooks else np.zeros((K, 0))
        self.tabs = (_own(Z), _own(L), _own(SP), self._no_sn if SN is None else _own(SN), _own(HK))

    def run_to(self, nstep: int, rec) -> tuple[int, int]:
        """Run from step ``nstep`` as far as the tables and the buffers reach.

        Parameters
        ----------
        nstep : int
            The first step; the stepper is at it.
        rec : fomas.results.Recorder
            Where the recorded steps and the events go.

        Returns
        -------
        tuple of int
            ``(n, code)`` as :func:`fomas.sim.step.block` returns them.
        """
        from fomas.sim.engine import BlockTables

        run, st = self.run, self.run.stepper
        if nstep >= self.c1:
            self._chunk(nstep)
        n1 = min(self.c1, nstep + self.cap)
        NZ, nz0 = self._no_noise, 0
        if st.has_noise:
            NZ, nz0 = st.noise_block()
            n1 = min(n1, nstep + NZ.shape[0] - nz0)
            if self.pool is not None:
                st.prefetch_noise(self.pool)  # the next block's sums, while these steps run
        hist = st.hist
        use = hist.order is not None
        Z, L, SP, SN, HK = self.tabs
        tb = BlockTables(
            Z=Z, L=L, SP=SP, SN=SN, HK=HK, k0=nstep - self.c0, NZ=NZ, nz0=nz0, H=hist.state,
            order=hist.order if use else _NO_ORDER, use_order=use, newest=hist.newest,
        )  # fmt: skip
        bk = self.bk
        K = n1 - nstep
        bk.nfire[:K] = 0
        self.rc.k[0] = rec.k
        y = st.yflat
        if self.ahead is not None:  # the drivers, compiled beside this process's kernels
            self.ahead.wait()
            self.ahead = None
        n_at, code, done = self.block.call(
            y, y.reshape(st.shape), nstep, n1, run.n_steps, bk, tb, self.rc, run.io, run.pk,
            run.ro,
        )  # fmt: skip
        rec.k = int(self.rc.k[0])
        st.n = nstep + done
        st.n_rhs += 2 * done
        if st.has_noise:
            st._nz_pos += done
        ks = np.flatnonzero(bk.nfire[:K])
        if ks.size:
            rec.fired_block(nstep + ks, bk.fire[ks])
        return n_at, code
