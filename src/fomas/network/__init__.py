"""Communication graphs, the Laplacian partition, containment weights and the leaders' hull.

:class:`Topology` holds a directed graph over followers and leaders (built from edges,
matrices or seeded generators), its Laplacian blocks ``L1``, ``L2`` and the containment
weights ``alpha = -L1^{-1} L2``; :func:`check_weights` checks weights given explicitly;
:func:`hull_distance` and :func:`in_hull` measure points against the leaders' convex
hull (SPEC §3).
"""

from fomas._lazy import exports
from fomas.network.hull import HullMethod, hull_distance, in_hull

# the graphs and links (numba) are imported at their first use (PEP 562): the hull alone
# (the figures') needs numpy only
_WHERE = {
    "FalseData": "fomas.network.links",
    "LinkModel": "fomas.network.links",
    "WEIGHT_TOL": "fomas.network.topology",
    "Topology": "fomas.network.topology",
    "check_weights": "fomas.network.topology",
}
__getattr__, __dir__ = exports(__name__, _WHERE, globals())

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
