"""The PI law removes the constant offset a bias leaves under the proportional law."""

import warnings

import numpy as np
from fomas_pi_law import SurfacePI

from fomas.agents import ActuatorFault, Leaders, LinearAgents
from fomas.control import Periodic, PlainLaw
from fomas.network import Topology
from fomas.sim import Swarm, simulate


def _swarm(law):
    return Swarm(
        agents=LinearAgents([[0.0, 1.0], [-2.0, -1.0]], [0.0, 1.0]),
        leaders=Leaders([[0.0, 0.0], [0.0, -1.0]]),
        topology=Topology.from_edges(3, 2, [(3, 0), (4, 1), (3, 2), (0, 1), (1, 2)]),
        controller=law,
        q=0.9,
        trigger=Periodic(),
        fault=ActuatorFault(rho=1.0, bias=0.5),
        x0=0.0,
        x0_leaders=[[1.0, 0.0], [2.0, 0.0]],
    )


def test_integral_action_removes_the_bias_offset():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = simulate(_swarm(PlainLaw(K=4.0, C=[1.0, 1.0])), 30.0, 1e-2)
        pi = simulate(_swarm(SurfacePI(Kp=4.0, Ki=2.0, C=[1.0, 1.0])), 30.0, 1e-2)
    err_p = np.abs(p.e[-1]).max()
    err_pi = np.abs(pi.e[-1]).max()
    assert err_p > 0.05  # the proportional law keeps an offset of bias / K
    assert err_pi < 0.2 * err_p
