"""Monte Carlo and parameter sweeps: batched, bit-reproducible, resumable, on Dask.

``fomas sweep NAME --runs R --grid table.key=v1,v2 ... --out DIR`` (or :func:`sweep`)
runs ``R`` seeded realizations at every point of a parameter grid and stores every
metric of ``summary.json`` per realization in one labelled dataset, with the
statistics over realizations as a table and figures.

- Grid point ``g`` indexes the product of the ``--grid`` values in the order given,
  the last key fastest (:mod:`fomas.sweep.grid`); realization ``r`` of grid point ``g``
  draws from ``SeedSequence(simulation.seed, spawn_key=(g, r))``, so its metrics are
  bit-identical to ``fomas run NAME --set KEY=VALUE ... --grid-point g --realization r``,
  in any batch and on any number of workers.
- Realizations run in batches on the engine's realization axis
  (:mod:`fomas.sweep.batch`), the batches on Dask distributed
  (:mod:`fomas.sweep.runner`), each committed to the store as it lands
  (:mod:`fomas.sweep.store`): a re-run computes only what is missing.
- Statistics, tables and figures: :mod:`fomas.sweep.stats`.

Examples
--------
>>> import tempfile
>>> from fomas.sweep import sweep
>>> with tempfile.TemporaryDirectory() as out:
...     res = sweep("example1", 2, out, grid=["simulation.q=0.9,1"], workers=0,
...                 sets=["simulation.t_end=0.05"], figures=False)
...     again = sweep("example1", 2, out, grid=["simulation.q=0.9,1"], workers=0,
...                   sets=["simulation.t_end=0.05"], figures=False)
>>> dict(res.metrics.sizes)
{'simulation.q': 2, 'realization': 2, 'follower': 12}
>>> res.computed, again.computed
(4, 0)
"""

from fomas._lazy import exports

__all__ = ["Grid", "Store", "SweepResult", "default_workers", "sweep"]

# loaded on first use, so that `fomas --help` and the command's parser stay light
_WHERE = {
    "Grid": "fomas.sweep.grid",
    "Store": "fomas.sweep.store",
    "SweepResult": "fomas.sweep.runner",
    "default_workers": "fomas.sweep.runner",
    "sweep": "fomas.sweep.runner",
}
__getattr__, __dir__ = exports(__name__, _WHERE, globals())
