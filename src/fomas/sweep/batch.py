"""One batch of a sweep: realizations ``r0 .. r1-1`` of one grid point, run in one process.

This is what a Dask worker (or the calling process, with ``workers=0``) runs. The
batch is one call of :func:`fomas.sim.simulate` with the realizations on the engine's
leading axis, seeded ``SeedSequence(seed, spawn_key=(g, r))``, then measured with
:func:`fomas.analysis.per_realization_metrics` on the same dataset ``fomas run`` builds,
so every realization's metrics are bit-identical to
``fomas run NAME --grid-point g --realization r``.

The engine stops a whole batch when one of its realizations diverges; such a batch is
split in halves and rerun until each diverging realization runs alone, so the others
are measured on their full horizon, as they would be alone.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numba as nb
import numpy as np
import xarray as xr

from fomas._jit import NJIT_ALLOC

__all__ = ["Batch", "BatchResult", "run_batch"]


@dataclass(frozen=True)
class Batch:
    """What to run: grid point ``g``'s scenario and the realizations ``[r0, r1)``.

    A batch is one task of a sweep, what the driver hands to a Dask worker (or runs
    itself): :func:`run_batch` runs its realizations in one engine call and measures
    each one.

    Parameters
    ----------
    g : int
        The grid point (see :mod:`fomas.sweep.grid`); it is the first element of every
        realization's seed key, ``SeedSequence(simulation.seed, spawn_key=(g, r))``.
    r0 : int
        The first realization of the batch.
    r1 : int
        One past the last realization of the batch (``r1`` is exclusive).
    scenario : fomas.scenario.Scenario
        The scenario of grid point ``g``, with the sweep's ``--set`` and grid overrides
        applied (as :meth:`fomas.sweep.grid.Grid.check` gives it).
    save_series : bool, optional
        Also keep every realization's time series (``series`` of the
        :class:`BatchResult`).
    band : float, optional
        Absolute error band of the settling times, passed to
        :func:`fomas.analysis.per_realization_metrics`.
    hull_tol : float, optional
        Hull distance up to which a follower counts as contained, passed to
        :func:`fomas.analysis.per_realization_metrics`.

    See Also
    --------
    run_batch : Run and measure the batch.

    Examples
    --------
    >>> from fomas.scenario import load
    >>> from fomas.sweep.batch import Batch
    >>> b = Batch(g=3, r0=8, r1=12, scenario=load("platoon"))
    >>> b.n, b.name
    (4, 'g000003-r00000008-00000012')
    """

    g: int
    r0: int
    r1: int
    scenario: Any  # fomas.scenario.Scenario of the grid point (overrides applied)
    save_series: bool = False
    band: float = 0.02
    hull_tol: float = 1e-6

    @property
    def n(self) -> int:
        """Number of realizations in the batch, ``r1 - r0``."""
        return self.r1 - self.r0

    @property
    def name(self) -> str:
        """The batch's file stem in the store: ``g{g}-r{r0}-{r1}`` (``r1`` exclusive)."""
        return f"g{self.g:06d}-r{self.r0:08d}-{self.r1:08d}"


@dataclass
class BatchResult:
    """The batch's per-realization metrics (and time series if asked), as datasets.

    What :func:`run_batch` gives back; the store commits it as it is
    (:meth:`fomas.sweep.store.Store.commit`).

    Parameters
    ----------
    batch : Batch
        The batch that was run.
    metrics : xarray.Dataset
        :func:`fomas.analysis.per_realization_metrics` of every realization, with dims
        ``(realization,)`` and ``(realization, follower)`` and the coordinate
        ``realization`` labelled ``r0 .. r1-1``; its attributes ``grid_point``, ``r0``
        and ``r1`` say where it belongs.
    series : list of xarray.Dataset, optional
        With ``batch.save_series``: the time series of the realizations, one dataset
        per engine call (more than one when the batch was split), each with a
        ``realization`` dim labelled as in the sweep, ``event_realization`` shifted
        to those labels, and the attribute ``grid_point``. Empty otherwise.
    warnings : list of str, optional
        The distinct messages of the warnings the runs raised, sorted.
    wall_time : float, optional
        Wall-clock time of :func:`run_batch`, in seconds.
    splits : int, optional
        How many engine calls were rerun in halves because one of their realizations
        diverged.

    Examples
    --------
    >>> from fomas.scenario import load
    >>> from fomas.sweep.batch import Batch, run_batch
    >>> sc = load("platoon").with_overrides(["simulation.t_end=0.1"])
    >>> res = run_batch(Batch(0, 0, 2, sc, save_series=True))
    >>> res.batch.name, res.splits, res.warnings
    ('g000000-r00000000-00000002', 0, [])
    >>> len(res.series), dict(res.series[0].sizes)["realization"]
    (1, 2)
    >>> res.wall_time > 0
    True
    """

    batch: Batch
    metrics: xr.Dataset
    series: list[xr.Dataset] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    wall_time: float = 0.0
    splits: int = 0  # reruns caused by a diverging realization


def _simulate(sc: Any, g: int, r0: int, n: int, caught: list[str], series: bool = True):
    """Run realizations ``r0 .. r0 + n - 1`` of grid point ``g``: ``(status, dataset)``;
    without ``series`` the dataset lacks the hull-distance series (the metrics compute
    it at the final time, with the same bits)."""
    from fomas.scenario.run import run
    from fomas.seeds import realization_seeds

    sim = sc.data["simulation"]
    seeds = realization_seeds(int(sim["seed"]), n, start=r0, key=(g,))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        ds, res = run(sc, seeds, hull_series=series)
    caught.extend(str(w.message) for w in rec)
    return res.status, ds


def _pieces(b: Batch, r0: int, n: int, caught: list[str], splits: list[int]):
    """(r0, n, dataset) pieces covering ``[r0, r0 + n)``, each free of another's divergence."""
    status, ds = _simulate(b.scenario, b.g, r0, n, caught, series=b.save_series)
    if status == "ok" or n == 1:
        return [(r0, n, ds)]
    splits[0] += 1
    half = n // 2
    return [*_pieces(b, r0, half, caught, splits), *_pieces(b, r0 + half, n - half, caught, splits)]


def _relabel(ds: xr.Dataset, r0: int, n: int, g: int) -> xr.Dataset:
    """The series of realizations ``r0 ..`` with their sweep labels and the grid point."""
    if "realization" not in ds.dims:
        ds = ds.expand_dims("realization")
        ds["event_realization"] = ("event", np.zeros(ds.sizes.get("event", 0), dtype=np.int64))
    ds = ds.assign_coords(realization=np.arange(r0, r0 + n))
    ds["event_realization"] = ds["event_realization"] + r0
    ds.attrs["grid_point"] = int(g)
    return ds


def _metrics(ds: xr.Dataset, r0: int, n: int, band: float, hull_tol: float) -> xr.Dataset:
    """:func:`~fomas.analysis.per_realization_metrics` of each realization on its own.

    Each realization is cut out with its own events exactly as
    :func:`~fomas.analysis.select_realization` does (same bits), after one sort of the
    events by realization, instead of a scan of every event per realization.
    """
    from fomas.analysis import per_realization_metrics

    if "realization" not in ds.dims:
        m = per_realization_metrics(ds, band, hull_tol=hull_tol)
        return m.assign_coords(realization=np.arange(r0, r0 + 1))
    ev = np.asarray(ds["event_realization"].values)
    labels = np.asarray(ds["realization"].values)
    if not np.array_equal(labels, np.arange(n)) or (ev.size and not 0 <= ev.min() <= ev.max() < n):
        raise ValueError("a batch's realizations must be labelled 0 .. n-1, as the engine does")
    # the stable order by realization in one counting pass; realization i is cuts[i:i+2]
    order, cuts = _counting_order(ev.astype(np.int64, copy=False), n)
    ds = ds.isel(event=order)  # the events by realization, once: each one's is a slice
    parts = []
    for i in range(n):
        sub = ds.isel(realization=i, event=slice(cuts[i], cuts[i + 1]))
        parts.append(per_realization_metrics(sub, band, hull_tol=hull_tol))
    m = xr.concat(parts, "realization", data_vars="all", coords="minimal", compat="override")
    return m.assign_coords(realization=np.arange(r0, r0 + n))


@nb.njit(**NJIT_ALLOC)
def _counting_order(keys, n):
    """``(np.argsort(keys, kind="stable"), starts)`` for keys in ``0 .. n-1``, in two
    passes; ``starts`` ``(n + 1,)`` where each key's run begins in the order."""
    starts = np.zeros(n + 1, dtype=np.int64)
    for k in keys:
        starts[k + 1] += 1
    for k in range(n):
        starts[k + 1] += starts[k]
    at = starts[:-1].copy()
    order = np.empty(keys.size, dtype=np.int64)
    for j in range(keys.size):
        k = keys[j]
        order[at[k]] = j
        at[k] += 1
    return order, starts


def run_batch(b: Batch) -> BatchResult:
    """Run and measure one batch (see the module docstring).

    The realizations ``b.r0 .. b.r1-1`` run in one call of the engine, realization
    ``r`` seeded ``SeedSequence(simulation.seed, spawn_key=(b.g, r))``. When that call
    stops because a realization diverged, it is rerun in halves until each diverging
    realization runs alone, so the metrics of every realization are those it has when
    run alone. Warnings raised by the simulations are recorded in the result, not
    shown.

    Parameters
    ----------
    b : Batch
        What to run.

    Returns
    -------
    BatchResult
        The metrics of every realization of the batch (and their series, with
        ``b.save_series``).

    Examples
    --------
    Realization 1 gives the same bits in a batch of three as alone:

    >>> import numpy as np
    >>> from fomas.scenario import load
    >>> from fomas.sweep.batch import Batch, run_batch
    >>> sc = load("platoon").with_overrides(["simulation.t_end=0.1"])
    >>> three = run_batch(Batch(0, 0, 3, sc))
    >>> alone = run_batch(Batch(0, 1, 2, sc))
    >>> dict(three.metrics.sizes), three.metrics["realization"].values.tolist()
    ({'realization': 3, 'follower': 6}, [0, 1, 2])
    >>> all(
    ...     np.array_equal(three.metrics[v].sel(realization=1), alone.metrics[v].sel(realization=1),
    ...                    equal_nan=True)
    ...     for v in three.metrics.data_vars
    ... )
    True
    >>> three.metrics["diverged"].values.tolist()
    [False, False, False]
    """
    t0 = time.perf_counter()
    caught: list[str] = []
    splits = [0]
    parts = []
    series = []
    for r0, n, ds in _pieces(b, b.r0, b.n, caught, splits):
        parts.append(_metrics(ds, r0, n, b.band, b.hull_tol))
        if b.save_series:
            series.append(_relabel(ds, r0, n, b.g))
    metrics = parts[0] if len(parts) == 1 else xr.concat(parts, "realization")
    metrics.attrs.update({"grid_point": int(b.g), "r0": int(b.r0), "r1": int(b.r1)})
    return BatchResult(
        batch=b,
        metrics=metrics,
        series=series,
        warnings=sorted(set(caught)),
        wall_time=time.perf_counter() - t0,
        splits=splits[0],
    )
