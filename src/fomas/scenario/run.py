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
):
    """Simulate ``sc`` and return ``(dataset, SimResult)``.

    ``seeds``: one :class:`numpy.random.SeedSequence` per realization (a batch); by
    default realization ``realization`` (of sweep grid point ``grid_point``), drawn as
    ``SeedSequence(seed, spawn_key=(g, r))`` (``(r,)`` without a grid point). ``swarm``:
    the scenario's swarm when it is already built; ``attrs``: more dataset attributes.
    """
    from fomas.results import to_dataset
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
    ds = to_dataset(res, sw, extra, scenario=sc, realization=realization if labelled else None)
    return ds, res
