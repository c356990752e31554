"""The closed-loop engine: :class:`Swarm` (the assembly point) and :func:`simulate`."""

from fomas.sim.engine import Disturbance, SimResult, Swarm, realization_seeds, simulate

__all__ = ["Disturbance", "SimResult", "Swarm", "realization_seeds", "simulate"]
