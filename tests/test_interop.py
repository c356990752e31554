"""Models and graphs from the objects of the user's own tools: python-control and networkx."""

import numpy as np
import pytest

from fomas.agents import LinearAgents, double_integrator
from fomas.agents.models import Leaders
from fomas.control import LinearProtocol
from fomas.errors import InputError
from fomas.network import Topology
from fomas.sim import Swarm, simulate

control = pytest.importorskip("control")
nx = pytest.importorskip("networkx")


def test_statespace_round_trip():
    sys = double_integrator(3, damping=0.2).to_statespace()
    assert isinstance(sys, control.StateSpace)
    back = LinearAgents.from_statespace(sys)
    ag = double_integrator(3, damping=0.2)
    assert np.array_equal(back.A, ag.A)
    assert np.array_equal(back.B, ag.B)
    assert back.position_index == ag.position_index
    # outputs that are not positions: the caller says which states are
    mixed = control.ss([[0, 1], [-2, -0.5]], [[0], [1]], [[1, 1]], [[0]])
    with pytest.raises(InputError, match="`position_index` is needed"):
        LinearAgents.from_statespace(mixed)
    assert LinearAgents.from_statespace(mixed, position_index=[0]).position_index == (0,)
    with pytest.raises(InputError, match="continuous-time"):
        LinearAgents.from_statespace(control.ss([[0.5]], [[1]], [[1]], [[0]], dt=0.1))
    with pytest.raises(InputError, match="StateSpace"):
        LinearAgents.from_statespace(control.tf([1], [1, 1]))


def test_a_statespace_and_a_digraph_build_a_scenario_that_runs():
    # followers 0..3 and leaders "L0".."L2"; the classical protocol drives the followers
    # to the containment weights' combination of the static leaders
    g = nx.DiGraph()
    g.add_nodes_from(range(4))  # the followers' order is the graph's node order
    g.add_nodes_from(["L0", "L1", "L2"], role="leader")
    g.add_edges_from([("L0", 0), ("L1", 1), ("L2", 3), (0, 1), (1, 2), (2, 3), (3, 0)])
    top = Topology.from_networkx(g)
    agents = LinearAgents.from_statespace(control.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]]))
    xl = np.array([[1.0], [3.0], [2.0]])
    sw = Swarm(
        agents=agents, leaders=Leaders([[0.0]]), topology=top,
        controller=LinearProtocol(K=[[40.0]]), q=0.9,
        x0=np.array([[-1.0], [0.5], [0.0], [2.0]]), x0_leaders=xl,
    )  # fmt: skip
    r = simulate(sw, 30.0, 2e-3, save_every=100)
    assert r.status == "ok"
    W = top.containment_weights()
    assert np.abs(r.x[-1, 0] - W @ xl).max() <= 1e-3
    # the same swarm built from fomas's own objects gives the same bits
    edges = [(4, 0), (5, 1), (6, 3), (0, 1), (1, 2), (2, 3), (3, 0)]
    same = Swarm(
        agents=LinearAgents([[0.0]], [1.0]), leaders=Leaders([[0.0]]),
        topology=Topology.from_edges(4, 3, edges),
        controller=LinearProtocol(K=[[40.0]]), q=0.9,
        x0=np.array([[-1.0], [0.5], [0.0], [2.0]]), x0_leaders=xl,
    )  # fmt: skip
    assert np.array_equal(simulate(same, 30.0, 2e-3, save_every=100).x, r.x)
