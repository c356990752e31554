"""The closed-loop engine: :func:`simulate` runs a :class:`~fomas.swarm.Swarm`."""

from fomas.results import SimResult
from fomas.seeds import realization_seeds
from fomas.sim.engine import simulate
from fomas.swarm import Disturbance, Swarm

__all__ = ["Disturbance", "SimResult", "Swarm", "realization_seeds", "simulate"]
