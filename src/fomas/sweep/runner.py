"""The sweep driver: cut the missing realizations into batches, run them, commit them.

Batches run on Dask distributed: an embedded :class:`distributed.LocalCluster` on
loopback by default (127.0.0.1, one single-threaded worker process per core, TLS with
temporary credentials made for the sweep so that no other process can use its
workers, no status page, Dask's own logs silenced), or an existing cluster at
``scheduler`` (``tcp://`` or ``tls://``; its workers must import the same fomas);
``workers=0`` runs them one after another in the calling process, without Dask.
Each finished batch is committed to the store as it lands (see
:mod:`fomas.sweep.store`). A worker process that dies mid-batch loses its task, and the
scheduler reruns it on another worker (up to ``distributed.scheduler.allowed-failures``
times, 3 by default); since a batch's result depends only on its seeds, the rerun gives
the same bits.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import time
import uuid
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from fomas.errors import ClusterError, FomasError, InputError, OutputError
from fomas.files import write_marker, write_netcdf
from fomas.sweep.batch import Batch, BatchResult, run_batch
from fomas.sweep.grid import Grid
from fomas.sweep.interrupts import Interrupts
from fomas.sweep.store import FORMAT, Store, store_marker_filter, write_text

__all__ = [
    "BATCH_BYTES",
    "DEFAULT_MAX_BATCH",
    "SweepResult",
    "default_workers",
    "realization_bytes",
    "sweep",
]

#: Largest batch the automatic batch size picks (realizations per task). Past about 20
#: realizations the engine's state no longer fits the caches: example2 (T = 20 s,
#: h = 1e-3) ran 3.3 realizations/s at batch 10 and 20, 3.1 at 40, 2.4 at 100 (one core).
DEFAULT_MAX_BATCH = 20
#: Memory the automatic batch size allows one batch (see :func:`realization_bytes`).
BATCH_BYTES = 2 * 2**30


def default_workers() -> int:
    """The number of cores this process may use.

    The default number of worker processes of the embedded Dask cluster.

    Returns
    -------
    int
        The size of the process's CPU affinity set (``os.sched_getaffinity``), or
        ``os.cpu_count()`` where that is not available; at least 1.

    Examples
    --------
    >>> import os
    >>> from fomas.sweep.runner import default_workers
    >>> 1 <= default_workers() <= os.cpu_count()
    True
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class SweepResult:
    """What :func:`sweep` did and gave.

    Parameters
    ----------
    store : pathlib.Path
        The store's directory, ``out``.
    metrics : xarray.Dataset
        Every realization's metrics (:func:`fomas.analysis.per_realization_metrics`),
        dims ``(grid keys..., realization)`` and ``(grid keys..., realization,
        follower)``, one dim per grid key labelled by
        :meth:`fomas.sweep.grid.Grid.coords`; ``done`` marks the realizations in the
        store. Its attributes hold the scenario's name and text, the ``--set`` and
        ``--grid`` items, ``runs`` and the seeding rule. Written as ``metrics.nc``.
    stats : xarray.Dataset
        :func:`fomas.sweep.stats.stats` of ``metrics`` (a leading ``stat`` dim instead
        of ``realization``). Written as ``stats.nc``.
    computed : int
        The realizations computed by this call (0 when the store was complete).
    batches : int
        The batches committed by this call.
    total : int
        Realizations of the sweep: grid points times ``runs``.
    wall_time : float
        Wall-clock time of the call, in seconds.
    warnings : list of str, optional
        The distinct messages of the warnings raised while checking the grid and
        running this call's batches, sorted.
    files : list of pathlib.Path, optional
        What was written besides the batches: ``metrics.nc``, ``stats.nc``,
        ``summary.csv``, ``summary.md`` and, with ``figures=True``, the figures of
        :func:`fomas.sweep.stats.figures`.
    batch_size : int or None, optional
        Realizations per batch in this call; None when nothing was computed.
    workers : int, optional
        Dask workers this call ran on; 0 in the calling process, or when nothing was
        computed.

    Examples
    --------
    >>> import tempfile
    >>> from fomas.sweep import sweep
    >>> with tempfile.TemporaryDirectory() as out:
    ...     res = sweep("platoon", 2, out, sets=["simulation.t_end=0.1"], workers=0,
    ...                 figures=False)
    ...     names = [p.name for p in res.files]
    >>> res.computed, res.total, res.batches, res.batch_size, res.workers
    (2, 2, 1, 2, 0)
    >>> names
    ['metrics.nc', 'stats.nc', 'summary.csv', 'summary.md']
    >>> dict(res.metrics["settling_time"].sizes), res.stats["stat"].values.tolist()[:3]
    ({'realization': 2, 'follower': 6}, ['n', 'mean', 'std'])
    """

    store: Path
    metrics: xr.Dataset
    stats: xr.Dataset
    computed: int
    batches: int
    total: int
    wall_time: float
    warnings: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    batch_size: int | None = None
    workers: int = 0


def _check_int(name: str, value: Any, low: int, allow_none: bool = False) -> int | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise InputError(f"`{name}` must be an integer >= {low}, got {value!r}")
    return int(value)


def _store_format(out: Path) -> str:
    """The format of the store at ``out`` (NetCDF-3 for a new store or an old manifest)."""
    try:
        have = json.loads((out / "sweep.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return "netcdf3"
    fmt = have.get("results_format", "netcdf3") if isinstance(have, dict) else "netcdf3"
    return fmt if isinstance(fmt, str) else "netcdf3"


def _manifest(
    sc: Any, sets: list[str], grid: Grid, runs: int, save_series: bool, band, tol, fmt: str
):
    from fomas import __version__

    return {
        "format": FORMAT,
        "scenario_name": sc.name,
        "scenario_sha256": hashlib.sha256(sc.text.encode()).hexdigest(),
        # a Scenario object's own overrides count as --set too
        "sets": [*getattr(sc, "overrides", []), *sets],
        "grid_keys": list(grid.keys),
        "grid_values": [list(v) for v in grid.values],
        "grid_size": grid.size,
        "runs": runs,
        "save_series": bool(save_series),
        "band": float(band),
        "hull_tol": float(tol),
        "results_format": fmt,
        "seeds": "realization r of grid point g: SeedSequence(simulation.seed, spawn_key=(g, r))",
        "grid_order": "grid point g indexes the product of grid_values, the last key fastest",
        "fomas_version": __version__,
        "scenario_text": sc.text,
    }


@contextlib.contextmanager
def _quiet_dask(level: int = logging.CRITICAL) -> Iterator[None]:
    """Dask's loggers (and asyncio's, which Dask's event loop logs to) at ``level`` for
    the duration, restored after: what goes wrong in the cluster reaches the user as
    fomas's own message (a failed batch, a lost scheduler), not as Dask's log lines."""
    loggers = dask_loggers()
    old = [lg.level for lg in loggers]
    try:
        for lg in loggers:
            lg.setLevel(level)
        yield
    finally:
        for lg, lv in zip(loggers, old, strict=True):
            lg.setLevel(lv)


def dask_loggers() -> list[logging.Logger]:
    """Every logger of Dask, distributed, tornado and asyncio (Dask's configuration gives
    some children levels of their own, so setting the parents is not enough)."""
    import distributed  # noqa: F401 - it configures its loggers when imported

    roots = ("distributed", "dask", "tornado", "asyncio")
    names = {n for n in logging.root.manager.loggerDict if n.split(".")[0] in roots}
    return [logging.getLogger(n) for n in sorted({*roots, *names})]


def security(ca_file: str | None = None, cert: str | None = None, key: str | None = None) -> Any:
    """A :class:`distributed.security.Security` for a TLS scheduler (``tls://``), from
    the CA certificate and this client's certificate and key files (PEM); None when
    none is given (Dask's configuration then applies, ``distributed.comm.tls``)."""
    if not (ca_file or cert or key):
        return None
    for flag, path in (("--tls-ca-file", ca_file), ("--tls-cert", cert), ("--tls-key", key)):
        if path is None:
            raise InputError(
                f"{flag} is missing: a TLS connection needs all of --tls-ca-file, "
                "--tls-cert and --tls-key"
            )
        if not Path(path).is_file():
            raise InputError(f"{flag} {path}: no such file")
    from distributed.security import Security

    return Security(
        tls_ca_file=ca_file, tls_client_cert=cert, tls_client_key=key, require_encryption=True
    )


@contextlib.contextmanager
def _client(workers: int | None, scheduler: str | None, sec: Any = None) -> Iterator[Any]:
    """A Dask client: of the scheduler at ``scheduler``, or of an embedded local cluster.

    The embedded cluster speaks TLS with temporary credentials made for this sweep
    (``Security.temporary()``), on loopback: no other process can submit work to its
    workers. The client is not made Dask's default, so nothing else in the process
    (xarray's file locks among them) goes through the scheduler.
    """
    import dask
    from distributed import Client, LocalCluster
    from distributed.security import Security

    from fomas.sweep._worker import IgnoreInterrupts

    # keep Dask's one-thread limits for BLAS/OpenMP in the workers, but not its
    # MALLOC_TRIM_THRESHOLD_: it turns glibc's adaptive mmap threshold off, and the
    # engine's per-step temporaries then cost page faults (10-20 % slower batches here)
    no_trim = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}
    with _quiet_dask(), dask.config.set(no_trim if scheduler is None else {}):
        if scheduler is not None:
            try:
                _probe(scheduler, sec)
                client = Client(scheduler, timeout="20s", security=sec, set_as_default=False)
            except (OSError, TimeoutError, ValueError, TypeError, AssertionError) as exc:
                hint = (
                    " (a tls:// scheduler needs --tls-ca-file, --tls-cert and --tls-key, or "
                    "Dask's distributed.comm.tls configuration)"
                    if scheduler.startswith("tls://")
                    else ""
                )
                raise InputError(
                    f"--scheduler {scheduler!r}: cannot connect: {type(exc).__name__}: {exc}{hint}"
                ) from None
            try:
                yield client
            finally:
                with contextlib.suppress(Exception):
                    client.close(timeout=5)
            return
        env = os.environ.copy()  # the nanny sets OMP_NUM_THREADS & co. here, for its workers
        sec = Security.temporary()
        try:
            try:
                cluster = LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    protocol="tls://",
                    security=sec,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,
                    plugins={IgnoreInterrupts()},
                )
            except Exception as exc:  # e.g. a worker process that failed to start
                raise ClusterError(
                    f"could not start the local Dask cluster ({type(exc).__name__}: {exc}); "
                    "try --workers 0 to run in this process"
                ) from None
            try:
                client = Client(cluster, security=sec, set_as_default=False)
                try:
                    yield client
                finally:
                    with contextlib.suppress(Exception):
                        client.close(timeout=5)
            finally:
                with contextlib.suppress(Exception):
                    cluster.close(timeout=5)
        finally:
            os.environ.clear()
            os.environ.update(env)


def _probe(address: str, sec: Any, timeout: float = 10.0) -> None:
    """Open (and close) one connection to the scheduler at ``address``, TLS handshake
    included: a scheduler that cannot be reached is refused without a half-made
    :class:`distributed.Client` (whose clean-up can stall Dask's event loop)."""
    import asyncio

    from distributed.comm import connect
    from distributed.security import Security

    kwargs = (sec or Security()).get_connection_args("client")

    async def once() -> None:
        comm = await connect(address, timeout=timeout, **kwargs)
        await comm.close()

    asyncio.run(once())


def _n_workers(client: Any) -> int:
    return max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))


def realization_bytes(sc: Any) -> int:
    """A rough upper estimate of the memory one realization of ``sc`` takes in a batch.

    Its recorded series, history and (worst-case) events, as
    :meth:`fomas.scenario.Scenario.footprint` estimates them. The automatic batch size
    of :func:`sweep` keeps a batch within :data:`BATCH_BYTES` with it.

    Parameters
    ----------
    sc : fomas.scenario.Scenario
        The scenario of a grid point.

    Returns
    -------
    int
        The estimate, in bytes.

    Examples
    --------
    >>> from fomas.scenario import load
    >>> from fomas.sweep.runner import realization_bytes
    >>> sc = load("platoon")
    >>> fp = sc.footprint(R=1)
    >>> realization_bytes(sc) == fp.series + fp.history + fp.events
    True
    >>> realization_bytes(sc.with_overrides(["simulation.t_end=60"])) > realization_bytes(sc)
    True
    """
    fp = sc.footprint(R=1)
    return fp.series + fp.history + fp.events


def _auto_batch(n_missing: int, runs: int, workers: int, points: Sequence[Any]) -> int:
    """At most :data:`DEFAULT_MAX_BATCH` realizations and :data:`BATCH_BYTES` of memory;
    two tasks per worker at least on a cluster (``workers > 0``), else the largest."""
    per = max(realization_bytes(sc) for sc in points)
    cap = max(1, min(DEFAULT_MAX_BATCH, runs, BATCH_BYTES // per))
    if workers == 0:
        return cap
    return max(1, min(cap, math.ceil(n_missing / (2 * workers))))


def _lost(client: Any) -> bool:
    return getattr(client, "status", "running") not in ("running", "connecting", "newly-created")


def _dask_results(
    client: Any, tasks: list[Batch], stop: Callable[[], None], where: str
) -> Iterator[BatchResult]:
    """Submit ``tasks``, yield their results as they finish.

    The futures are polled (every 0.1 s) rather than waited on, and ``stop()`` is called
    between polls: an interrupt never lands inside Dask's client. A lost scheduler (or
    cluster) raises :class:`~fomas.errors.ClusterError`.
    """
    from distributed import as_completed

    token = uuid.uuid4().hex[:12]
    futs = [client.submit(run_batch, b, key=f"fomas-sweep-{token}-{b.name}") for b in tasks]
    errors: list[BaseException] = []
    ac = as_completed(futs, loop=client.loop)
    left = len(futs)
    try:
        while left:
            stop()
            ready = ac.next_batch(block=False) if ac.has_ready() else []
            if not ready:
                if _lost(client):
                    raise ClusterError(f"the Dask scheduler {where} was lost mid-sweep")
                time.sleep(0.1)
                continue
            for fut in ready:
                left -= 1
                try:
                    res = fut.result()
                except Exception as exc:  # a failed task: commit the others, raise at the end
                    name = type(exc).__name__
                    if name == "KilledWorker":
                        exc = FomasError(
                            f"batch {fut.key} was running on every worker that died ({exc}); "
                            "out of memory? Try a smaller --batch"
                        )
                    elif name in ("CancelledError", "FutureCancelledError") or _lost(client):
                        raise ClusterError(
                            f"the Dask scheduler {where} was lost mid-sweep ({name})"
                        ) from None
                    errors.append(exc)
                    continue
                finally:
                    fut.release()
                yield res
                stop()
    finally:
        with contextlib.suppress(Exception):
            client.cancel([f for f in futs if not f.done()], force=True)
    if errors:
        raise errors[0]


@dataclass
class _State:
    """Where a sweep stands: its store, what is done, and what this call computed."""

    out: Any
    total: int
    caught: set[str]
    store: Store | None = None
    done: int = 0
    computed: int = 0
    batches: int = 0
    batch_size: int | None = None
    workers: int = 0

    def note(self) -> str:
        """What is kept and how to resume (the line an interrupt prints)."""
        if self.store is None:
            return f"nothing was written to {self.out}"
        return (
            f"committed batches are kept in {self.out} ({self.done} of {self.total} "
            "realizations): run the same command again to compute only what is missing"
        )


def _compute(st: _State, intr: Interrupts, where: tuple, spec: tuple, progress, on_commit) -> None:
    """Run the missing realizations on Dask (or here, ``workers = 0``), committing each
    batch as it lands. ``where``: ``(workers, scheduler, security)``; ``spec``:
    ``(manifest, force, batch, runs, points, save_series, band, hull_tol)``."""
    workers, scheduler, security = where
    manifest, force, batch, runs, points, save_series, band, hull_tol = spec
    local = scheduler is None and workers == 0
    name = f"at {scheduler}" if scheduler else "of the local cluster"
    # while Dask is in play, SIGINT is recorded and the loop stops at its next turn (see
    # fomas.sweep.interrupts); in this process it raises at once
    with intr.zone("dask") if not local else contextlib.nullcontext():
        ctx = (
            contextlib.nullcontext(None)
            if local
            else _client(workers or default_workers(), scheduler, security)
        )
        with ctx as client:
            intr.check()
            if st.store is None:
                st.store = Store.open_or_create(st.out, manifest, force=force)
            st.workers = 0 if client is None else _n_workers(client)
            n_missing = st.total - st.done
            st.batch_size = batch or _auto_batch(n_missing, runs, st.workers, points)
            tasks = [
                Batch(g, r0, r1, points[g], save_series, band, hull_tol)
                for g, r0, r1 in st.store.missing(st.batch_size)
            ]
            results = (
                _serial_results(tasks)
                if client is None
                else _dask_results(client, tasks, intr.check, name)
            )
            _commit_all(st, intr, results, progress, on_commit)


def _commit_all(st: _State, intr: Interrupts, results, progress, on_commit) -> None:
    bar = None
    if progress:
        from fomas.progress import Bar

        bar = Bar(
            st.total, "realizations", "sweep", done=st.done,
            extra="{task.fields[batches]} batches", batches=0,
        )  # fmt: skip
    try:
        for res in results:
            with intr.zone("commit"):
                _commit(st.store, res, st.done, st.total)
            st.caught.update(res.warnings)
            st.computed += res.batch.n
            st.batches += 1
            st.done += res.batch.n
            if bar is not None:
                bar.advance(res.batch.n, batches=st.batches)
            if on_commit is not None:
                on_commit(res.batch, st.done, st.total)
    finally:
        if bar is not None:
            bar.close()


def _serial_results(tasks: list[Batch]) -> Iterator[BatchResult]:
    """The batches in this process (SIGINT raises there, as outside any zone)."""
    for b in tasks:
        yield run_batch(b)


def _commit(store: Store, res: BatchResult, done: int, total: int) -> None:
    try:
        store.commit(res)
    except OSError as exc:
        raise OutputError(
            f"could not commit batch {res.batch.name} to {store.root / 'batches'} ({exc}); "
            f"the batches committed so far are kept ({done} of {total} realizations): free "
            "space and run the same command again to resume"
        ) from None


def _finish(store, sc, sets, g_spec, runs, manifest, figures):
    """Consolidate the store and write metrics.nc, stats.nc, the summary and figures."""
    from fomas.sweep.stats import figures as _figures
    from fomas.sweep.stats import stats as _stats
    from fomas.sweep.stats import to_csv, to_markdown

    metrics = store.consolidate(g_spec.coords())
    metrics.attrs.update(
        {
            "scenario_name": sc.name,
            "scenario": sc.text,
            "sets": " ".join(sets),
            "grid": " ".join(
                f"{k}={','.join(v)}" for k, v in zip(g_spec.keys, g_spec.values, strict=True)
            ),
            "runs": runs,
            "seeds": manifest["seeds"],
        }
    )
    if not bool(metrics["done"].all()):  # pragma: no cover - every batch was committed
        raise FomasError(f"{store.root}: some realizations are missing after the sweep")
    st = _stats(metrics)
    root = store.root
    files = [root / "metrics.nc", root / "stats.nc", root / "summary.csv", root / "summary.md"]
    try:
        write_netcdf(metrics, files[0], store.results_format)
        write_netcdf(st, files[1], store.results_format)
        write_text(files[2], to_csv(st))
        write_text(files[3], to_markdown(st))
        if figures:
            files += _figures(metrics, st, root / "figures")
        write_marker(root, "sweep", keep=store_marker_filter(root, files))
    except OSError as exc:
        raise OutputError(
            f"could not write the sweep's results in {root} ({exc}); every batch is committed "
            "in its batches/: free space and run the same command again (nothing is "
            "recomputed)"
        ) from None
    return metrics, st, files


def sweep(
    scenario: Any,
    runs: int,
    out: str | os.PathLike[str],
    *,
    grid: Sequence[str] = (),
    sets: Sequence[str] = (),
    workers: int | None = None,
    scheduler: str | None = None,
    batch: int | None = None,
    save_series: bool = False,
    force: bool = False,
    figures: bool = True,
    progress: bool = False,
    band: float = 0.02,
    hull_tol: float = 1e-6,
    on_commit: Callable[[Batch, int, int], None] | None = None,
    security: Any = None,
    results_format: str | None = None,
) -> SweepResult:
    """Run ``runs`` realizations at every grid point into the store ``out``; resume it.

    Realization ``r`` of grid point ``g`` is seeded
    ``SeedSequence(simulation.seed, spawn_key=(g, r))``, so its metrics are the same
    bits whatever the batch size and the number of workers, and the same as
    ``fomas run NAME --set ... --grid-point g --realization r``. Only the
    realizations missing from the store are computed; the statistics, tables and
    figures are then written from the whole store.

    Parameters
    ----------
    scenario : str or fomas.scenario.Scenario
        A shipped scenario's name, a TOML file, or a :class:`~fomas.scenario.Scenario`
        (whose own overrides count as ``sets``).
    runs : int
        Realizations per grid point (>= 1): ``r = 0 .. runs-1``.
    out : str or os.PathLike
        The store's directory (created; resumed when it holds this sweep).
    grid : sequence of str, optional
        ``table.key=v1,v2,...`` items; grid point ``g`` indexes their product in the
        order given, the last key fastest (see :mod:`fomas.sweep.grid`). Empty: one
        grid point, the scenario.
    sets : sequence of str, optional
        ``table.key=value`` overrides applied to every grid point (before the grid's).
    workers : int or None, optional
        Worker processes of the embedded local cluster (default: the number of cores,
        :func:`default_workers`); 0 runs the batches in this process, without Dask.
    scheduler : str or None, optional
        Address of an existing Dask scheduler to use instead (``tcp://host:port``, or
        ``tls://host:port`` with ``security``); its workers must import the same
        fomas. Not together with ``workers``.
    batch : int or None, optional
        Realizations per batch (one engine call, >= 1); default: enough batches for
        two per worker, at most :data:`DEFAULT_MAX_BATCH` and about
        :data:`BATCH_BYTES` of memory (:func:`realization_bytes`). Results do not
        depend on it.
    save_series : bool, optional
        Also store every realization's full time series (``series/`` in the store).
    force : bool, optional
        Replace the store at ``out`` (only a store fomas wrote, holding nothing else).
    figures : bool, optional
        Write the figures (``out/figures``, :func:`fomas.sweep.stats.figures`).
    results_format : {"netcdf3", "netcdf4"}, optional
        The store's files (batches, series, ``metrics.nc``, ``stats.nc``): NetCDF-3
        (scipy's engine, readable by every tool) or NetCDF-4/HDF5 through h5netcdf,
        gzip-compressed, with 64-bit integer attributes kept as integers (needs
        ``fomas[netcdf4]``). Part of the store's identity: by default a store is
        resumed in its own format, and a new one is NetCDF-3; another format than the
        store's is refused.
    progress : bool, optional
        Show a progress bar on stderr.
    band : float, optional
        Absolute error band of the settling times, as in
        :func:`fomas.analysis.summary`.
    hull_tol : float, optional
        Hull distance up to which a follower counts as contained, as in
        :func:`fomas.analysis.summary`.
    on_commit : callable or None, optional
        Called as ``on_commit(batch, done, total)`` after each batch is committed,
        with the :class:`~fomas.sweep.batch.Batch` and the realizations in the store
        so far and in all.
    security : distributed.security.Security or None, optional
        TLS credentials for ``scheduler`` (see ``fomas.sweep.runner.security``); the
        embedded cluster makes its own temporary credentials.

    Returns
    -------
    SweepResult
        The metrics and statistics of every realization in the store, what this call
        computed, and the files written.

    Raises
    ------
    fomas.errors.InputError
        When ``runs``, ``batch`` or ``workers`` is not an integer in range, both
        ``workers`` and ``scheduler`` are given, ``scheduler`` cannot be reached, or
        ``out`` cannot take the store.
    fomas.errors.ConfigError
        When the scenario, ``sets`` or ``grid`` are refused, or ``out`` holds the
        store of a different sweep.
    fomas.errors.ClusterError
        When the local cluster does not start or the scheduler is lost mid-sweep.
    fomas.errors.OutputError
        When a batch or a result cannot be written (the committed batches are kept).
    fomas.sweep.interrupts.Interrupted
        On SIGINT (see Notes).

    See Also
    --------
    fomas.sweep.stats.stats : The statistics over realizations.
    fomas.sweep.batch.run_batch : What each batch runs.

    Notes
    -----
    SIGINT stops the sweep within a few seconds (see :mod:`fomas.sweep.interrupts`)
    with :class:`~fomas.sweep.interrupts.Interrupted`, every committed batch intact;
    calling ``sweep`` again resumes.

    Examples
    --------
    Two orders, one realization each, in this process (``workers=0``); a second call
    finds the store complete and computes nothing:

    >>> import tempfile
    >>> from fomas.sweep import sweep
    >>> kw = dict(grid=["simulation.q=0.9,0.95"], sets=["simulation.t_end=0.1"],
    ...           workers=0, figures=False)
    >>> with tempfile.TemporaryDirectory() as out:
    ...     res = sweep("platoon", 1, out, **kw)
    ...     again = sweep("platoon", 1, out, **kw)
    >>> dict(res.metrics["swarm_max_error"].sizes)
    {'simulation.q': 2, 'realization': 1}
    >>> res.metrics["simulation.q"].values.tolist()
    [0.9, 0.95]
    >>> (res.computed, res.batches), (again.computed, again.batches)
    ((2, 2), (0, 0))
    >>> sweep("platoon", 2, "unused", workers=2, scheduler="tcp://127.0.0.1:8786")
    Traceback (most recent call last):
    ...
    fomas.errors.InputError: give `workers` (a local cluster) or `scheduler`, not both
    """
    from fomas.scenario import Scenario, load

    t0 = time.perf_counter()
    runs = _check_int("runs", runs, 1)
    batch = _check_int("batch", batch, 1, allow_none=True)
    workers = _check_int("workers", workers, 0, allow_none=True)
    if scheduler is not None and workers is not None:
        raise InputError("give `workers` (a local cluster) or `scheduler`, not both")
    sets = list(sets)
    from fomas.files import check_format

    if results_format is None:
        results_format = _store_format(Path(out))
    results_format = check_format(results_format)
    sc = scenario if isinstance(scenario, Scenario) else load(str(scenario))
    g_spec = Grid.parse(list(grid))
    caught: set[str] = set()
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        points = g_spec.check(sc, sets)
    caught.update(str(w.message) for w in rec)
    manifest = _manifest(sc, sets, g_spec, runs, save_series, band, hull_tol, results_format)
    st = _State(out=out, total=g_spec.size * runs, caught=caught)
    with Interrupts(st.note) as intr:
        # an existing store of this sweep is opened first (and checked); a new one is
        # created only once the cluster is reached, so a refused --scheduler leaves nothing
        if not force and (Path(out) / "sweep.json").exists():
            st.store = Store.open_or_create(out, manifest)
        try:
            if st.store is None:
                Store.check_target(out, force)  # before the cluster starts
            ranges = st.store.missing() if st.store else [(g, 0, runs) for g in range(g_spec.size)]
            n_missing = sum(r1 - r0 for _, r0, r1 in ranges)
            st.done = st.total - n_missing
            if n_missing:
                where = (workers, scheduler, security)
                spec = (manifest, force, batch, runs, points, save_series, band, hull_tol)
                _compute(st, intr, where, spec, progress, on_commit)
            metrics, stats, files = _finish(st.store, sc, sets, g_spec, runs, manifest, figures)
        except ClusterError as exc:
            raise ClusterError(f"{exc}; {st.note()}") from None
        finally:
            if st.store is not None:
                st.store.close()
    return SweepResult(
        store=Path(out),
        metrics=metrics,
        stats=stats,
        computed=st.computed,
        batches=st.batches,
        total=st.total,
        wall_time=time.perf_counter() - t0,
        warnings=sorted(st.caught),
        files=files,
        batch_size=st.batch_size,
        workers=st.workers,
    )
