"""Communication graphs, the Laplacian partition, containment weights and the leaders' hull.

:class:`Topology` holds a directed graph over followers and leaders (built from edges,
matrices or seeded generators), its Laplacian blocks ``L1``, ``L2`` and the containment
weights ``alpha = -L1^{-1} L2``; :func:`check_weights` checks weights given explicitly;
:func:`hull_distance` and :func:`in_hull` measure points against the leaders' convex
hull (SPEC §3).
"""

from fomas.network.hull import HullMethod, hull_distance, in_hull
from fomas.network.links import FalseData, LinkModel
from fomas.network.topology import WEIGHT_TOL, Topology, check_weights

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
