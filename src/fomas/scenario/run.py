"""Run a scenario: the one path from a :class:`~fomas.scenario.Scenario` to its dataset.

``fomas run``, ``fomas compare`` (each row) and the sweeps' batches all go through
:func:`run`, so a run's dataset is the same whichever command made it.
"""

from __future__ import annotations

from typing import Any

__all__ = ["run"]


def run(
    sc: Any,
    seeds: list | None = None,
    *,
    swarm: Any = None,
    realization: int = 0,
    grid_point: int | None = None,
    progress: Any = None,
    attrs: dict[str, Any] | None = None,
    hull_series: bool = True,
):
    """Simulate ``sc`` and return ``(dataset, SimResult)``.

    The run takes the scenario's ``[simulation]`` settings (``t_end``, ``h``, ``seed``,
    ``method``, ``history``, ``start``, ``history_tol``, ``save_every``) and passes them
    to :func:`fomas.sim.simulate`; the dataset is :func:`fomas.results.to_dataset`'s,
    with the scenario's metadata.

    Parameters
    ----------
    sc : fomas.scenario.Scenario
        The scenario.
    seeds : list of numpy.random.SeedSequence, optional
        One per realization (a batch, run together). By default the single
        realization ``realization`` (of sweep grid point ``grid_point``), drawn as
        ``SeedSequence(seed, spawn_key=(g, r))`` (``(r,)`` without a grid point).
    swarm : fomas.swarm.Swarm, optional
        The scenario's swarm when it is already built (else :meth:`Scenario.swarm
        <fomas.scenario.Scenario.swarm>` builds it).
    realization : int, optional
        The realization's index ``r``; only used (and written as the ``realization``
        attribute) when ``seeds`` is None.
    grid_point : int, optional
        The sweep grid point ``g``; only used (and written as the ``grid_point``
        attribute) when ``seeds`` is None.
    progress : callable, optional
        Called as ``progress(done_steps, n_steps)`` now and then (e.g. a
        :class:`fomas.progress.Bar`).
    attrs : dict, optional
        More dataset attributes.
    hull_series : bool, optional
        Whether the dataset holds ``hull_distance`` at every saved time (False: left
        out, for a caller that needs only the metrics, which then compute it at the
        one time they need, with the same bits).

    Returns
    -------
    dataset : xarray.Dataset
        The results dataset (see :func:`fomas.results.to_dataset`).
    result : fomas.results.SimResult
        The engine's arrays.

    Examples
    --------
    >>> from fomas.scenario import load
    >>> from fomas.scenario.run import run
    >>> sc = load("platoon").with_overrides(["simulation.t_end=0.04"])
    >>> ds, res = run(sc)
    >>> ds["x"].dims, res.x.shape, res.status
    (('time', 'follower', 'state'), (3, 1, 6, 3), 'ok')
    >>> ds.attrs["realization"], ds.attrs["seed"], ds.attrs["overrides"]
    (0, 7, '["simulation.t_end=0.04"]')

    Realization 2 of grid point 1, then a batch of two realizations:

    >>> ds, _ = run(sc, realization=2, grid_point=1)
    >>> ds.attrs["realization"], ds.attrs["grid_point"]
    (2, 1)
    >>> from fomas.seeds import realization_seeds
    >>> ds, _ = run(sc, realization_seeds(7, 2))
    >>> ds["x"].dims
    ('realization', 'time', 'follower', 'state')
    """
    from fomas.results import to_dataset

    res, sw, extra, label = simulated(
        sc, seeds, swarm=swarm, realization=realization, grid_point=grid_point,
        progress=progress, attrs=attrs,
    )  # fmt: skip
    ds = to_dataset(res, sw, extra, scenario=sc, realization=label, hull_series=hull_series)
    return ds, res


def simulated(
    sc: Any,
    seeds: list | None = None,
    *,
    swarm: Any = None,
    realization: int = 0,
    grid_point: int | None = None,
    progress: Any = None,
    attrs: dict[str, Any] | None = None,
):
    """:func:`run`'s simulation, before its dataset: ``(result, swarm, attrs,
    realization)``, the last three what :func:`fomas.results.to_dataset` takes (the
    realization None for a batch). ``fomas run`` builds its frame from it
    (:func:`fomas.results._frame_of`): its figures, summary and NetCDF-3 file need no
    dataset.

    Parameters
    ----------
    sc, seeds, swarm, realization, grid_point, progress, attrs
        As for :func:`run`.

    Returns
    -------
    result : fomas.results.SimResult
        The engine's arrays.
    swarm : fomas.swarm.Swarm
        The swarm that ran.
    attrs : dict
        The dataset's extra attributes (``attrs``, and ``grid_point`` where given).
    realization : int or None
        The realization's label for the dataset (None for ``seeds``, a batch).

    Examples
    --------
    >>> from fomas.scenario import load
    >>> from fomas.scenario.run import simulated
    >>> res, sw, attrs, r = simulated(load("platoon").with_overrides(["simulation.t_end=0.04"]))
    >>> res.x.shape, attrs, r
    ((3, 1, 6, 3), {}, 0)
    """
    from fomas.seeds import realization_seeds
    from fomas.sim import simulate

    sim = sc.data["simulation"]
    extra = dict(attrs or {})
    labelled = seeds is None  # one realization, by its number
    if seeds is None:
        key = () if grid_point is None else (grid_point,)
        seeds = realization_seeds(int(sim["seed"]), 1, start=realization, key=key)
        if grid_point is not None:
            extra["grid_point"] = int(grid_point)
    sw = swarm if swarm is not None else sc.swarm()
    res = simulate(
        sw,
        float(sim["t_end"]),
        float(sim["h"]),
        seeds=seeds,
        method=sim["method"],
        history=sim["history"],
        start=sim["start"],
        history_tol=float(sim["history_tol"]),
        save_every=int(sim["save_every"]),
        progress=progress,
    )
    return res, sw, extra, (realization if labelled else None)
