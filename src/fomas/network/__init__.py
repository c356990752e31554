"""Communication graphs, the Laplacian partition, containment weights and the leaders' hull.

:class:`Topology` holds a directed graph over followers and leaders (built from edges,
matrices or seeded generators), its Laplacian blocks ``L1``, ``L2`` and the containment
weights ``alpha = -L1^{-1} L2``; :func:`check_weights` checks weights given explicitly;
:func:`hull_distance` and :func:`in_hull` measure points against the leaders' convex
hull (SPEC §3).
"""

from fomas.network.hull import HullMethod, hull_distance, in_hull

# the graphs and links (numba, scipy.sparse) are imported at their first use (PEP 562):
# the hull alone (the figures') needs numpy only
_WHERE = {
    "FalseData": "links",
    "LinkModel": "links",
    "WEIGHT_TOL": "topology",
    "Topology": "topology",
    "check_weights": "topology",
}


def __getattr__(name: str):
    import importlib

    if name in _WHERE:
        value = getattr(importlib.import_module(f"fomas.network.{_WHERE[name]}"), name)
        globals()[name] = value  # found here from now on
        return value
    raise AttributeError(f"module 'fomas.network' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


__all__ = [
    "WEIGHT_TOL",
    "FalseData",
    "HullMethod",
    "LinkModel",
    "Topology",
    "check_weights",
    "hull_distance",
    "in_hull",
]
