"""The swarm: every part of a closed loop, and the checks of how they fit (SPEC §2-§5).

A :class:`Swarm` names the agents and leaders, the graph, a law, a trigger, a
reference, the actuator stages (delay, saturation, fault), links, sensors and
disturbances; :meth:`Swarm.validate` checks each part against the others (each part
checks itself, :mod:`fomas.parts`) before anything runs. :func:`fomas.sim.simulate`
runs it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fomas._checks import finite_array, fits, fractional_order
from fomas.agents import ActuatorFault, Leaders, LinearAgents, Saturation, Signal
from fomas.agents.delay import InputDelay
from fomas.agents.sensors import GPSSpoofing, SensorNoise
from fomas.agents.signals import draw
from fomas.control.estimator import IdealReference, Reference
from fomas.control.laws import Law
from fomas.control.triggers import Periodic, Trigger
from fomas.errors import FomasWarning, InputError
from fomas.fractional import ConstantDelay, VaryingDelay
from fomas.network import LinkModel, Topology, check_weights
from fomas.parts import Context

__all__ = ["Disturbance", "Swarm"]


@dataclass(frozen=True)
class Disturbance:
    """A deterministic disturbance ``zeta(t)``: on the whole state or on the input channel."""

    signal: Signal
    channel: str = "state"  # "state": zeta enters D^q v; "input": B zeta (matched)

    def __post_init__(self):
        if not isinstance(self.signal, Signal):
            raise InputError(f"`disturbance.signal` must be a Signal, got {self.signal!r}")
        if self.channel not in ("state", "input"):
            raise InputError(
                f"`disturbance.channel` must be 'state' or 'input', got {self.channel!r}"
            )

    def at(self, t: float) -> np.ndarray:
        """``zeta(t)`` as a 2-d array (``(1, 1)``, ``(1, n)``, ``(N, n)``, ...)."""
        a = np.asarray(self.signal(t), dtype=float)
        return a if a.ndim == 2 else (a.reshape(1, -1) if a.ndim == 1 else a.reshape(1, 1))


@dataclass(frozen=True)
class Swarm:
    """Everything that defines a closed loop (the assembly point; see the module docstring).

    ``x0`` and ``x0_leaders`` are ``(N, n)`` / ``(M, n)`` arrays or :class:`~fomas.agents.Dist`
    drawn per realization; ``sigma`` the Brownian intensity on the follower states
    (per ``sqrt(s)``); ``delay`` the input delay (s); ``alpha`` explicit containment
    weights ``(N, M)`` (else the graph's); ``divergence_limit`` the largest admitted
    absolute state.
    """

    agents: LinearAgents
    leaders: Leaders
    topology: Topology
    controller: Law
    q: float = 0.9
    reference: Reference = field(default_factory=IdealReference)
    trigger: Trigger = field(default_factory=Periodic)
    fault: ActuatorFault = field(default_factory=ActuatorFault)
    saturation: Saturation = field(default_factory=Saturation)
    delay: ConstantDelay | VaryingDelay | None = None
    disturbance: Disturbance | None = None
    sigma: Any = 0.0
    sensor_noise: SensorNoise | None = None
    gps_spoofing: tuple[GPSSpoofing, ...] = ()
    links: LinkModel | None = None
    x0: Any = 0.0
    x0_leaders: Any = 0.0
    alpha: Any = None
    divergence_limit: float = 1e6

    @property
    def N(self) -> int:
        return self.topology.n_followers

    @property
    def M(self) -> int:
        return self.topology.n_leaders

    def context(self, R=1, h=1.0, n_steps=1, rho=None, bias=None, seeds=(), solver=None) -> Context:
        """The :class:`~fomas.parts.Context` the parts check and pack themselves against."""
        ag, N, M, n, m = self.agents, self.N, self.M, self.agents.n, self.agents.m
        law = self.controller
        C = law.surface(n, m) if isinstance(law, Law) else None
        own = C is not None
        if C is None:  # the position states
            C = np.zeros((m, n))
            pos = list(ag.position_index)[:m]
            C[:, pos] = np.eye(m)[:, : len(pos)]
        f64 = lambda a, *s: np.ascontiguousarray(np.asarray(a, float).reshape(*s))  # noqa: E731
        BL = self.leaders.B if self.leaders.reference is not None else None
        zero = np.zeros((R, N, m))
        return Context(
            N=N, M=M, n=n, m=m, R=R, h=float(h), n_steps=int(n_steps), q=float(self.q),
            A=f64(ag.A, -1, n, n), B=f64(ag.B, -1, n, m), AL=f64(self.leaders.A, -1, n, n),
            BL=None if BL is None else f64(BL, n, -1), C=f64(C, m, n),
            position_index=tuple(ag.position_index),
            rho=zero + 1.0 if rho is None else rho, bias=zero if bias is None else bias,
            edges=np.array(self.topology.edges, dtype=float).reshape(-1, 3),
            seeds=tuple(seeds), law_surface=own,
            solver=tuple(solver) if solver is not None else ("pece", "auto", "auto", 1e-12),
        )  # fmt: skip

    def parts(self) -> dict:
        """The parts by slot (the input delay, links and sensors wrapped as stages)."""
        delay = InputDelay(self.delay if self.delay is not None else ConstantDelay(0.0))
        links = self.links if self.links is not None and self.links.active else None
        return {
            "law": self.controller, "trigger": self.trigger, "reference": self.reference,
            "delay": delay, "saturation": self.saturation, "fault": self.fault, "links": links,
        }  # fmt: skip

    def validate(self) -> None:
        """Check every part and their fit, before any stepping."""
        ag, N, M = self.agents, self.N, self.M
        if not isinstance(ag, LinearAgents):
            raise InputError(f"`agents` must be LinearAgents, got {type(ag).__name__}")
        ag.check_count(N)
        if self.leaders.n != ag.n:
            raise InputError(
                f"leaders have {self.leaders.n} states but followers have {ag.n}: "
                "the convex hull needs the same state space"
            )
        if self.leaders.A.ndim == 3 and self.leaders.A.shape[0] != M:
            raise InputError(f"`A_L` holds {self.leaders.A.shape[0]} matrices for {M} leaders")
        fractional_order("q", self.q)
        self.topology.check()
        if self.alpha is not None:
            check_weights(self.alpha, n_followers=N, n_leaders=M)
        for slot, (part, kind) in {
            "controller": (self.controller, Law), "trigger": (self.trigger, Trigger),
            "reference": (self.reference, Reference),
        }.items():  # fmt: skip
            if not isinstance(part, kind):
                raise InputError(f"`{slot}` must be a {kind.__name__}, got {type(part).__name__}")
        ctx = self.context()
        for p in self.parts().values():
            if p is not None and not isinstance(p, InputDelay):  # the delay needs h
                p.check(ctx)
        self._check_inputs(ctx)

    def _check_inputs(self, ctx: Context) -> None:
        N, M, n = self.N, self.M, ctx.n
        sig = finite_array("sigma", self.sigma)
        if np.any(sig < 0):
            raise InputError(f"`sigma` must be >= 0, got {self.sigma!r}")
        if np.any(sig > 0) and float(self.q) <= 0.5:
            raise InputError(
                f"`sigma` > 0 needs q > 1/2 (the stochastic convolution has infinite variance "
                f"for q <= 1/2), got q = {float(self.q):g}"
            )
        fits("sigma", sig, (N, n), "one value, one per state or one per follower and state")
        for name, v, rows in (("x0", self.x0, N), ("x0_leaders", self.x0_leaders, M)):
            # a distribution's parameters must fit too: draw once from a throwaway stream
            try:
                x = draw(name, v, np.random.default_rng(0), (rows, n))
            except ValueError:
                x = np.zeros(0)
            if x.shape != (rows, n):
                raise InputError(
                    f"`{name}` must give ({rows}, {n}) values (one, one per state, or one per "
                    f"agent and state), got {v!r}"
                )
        lim = self.divergence_limit
        if isinstance(lim, bool) or not (isinstance(lim, int | float) and lim > 0):
            raise InputError(f"`divergence_limit` must be a number > 0, got {lim!r}")
        if self.sensor_noise is not None:
            fits("sensor_noise.std", self.sensor_noise.std, (N, n), "one value or one per state")
        if self.disturbance is not None:
            w = n if self.disturbance.channel == "state" else ctx.m
            fits("disturbance", self.disturbance.signal(0.0), (N, w), f"one value or one per {w}")
        if self.leaders.reference is not None:
            k = ctx.k
            fits("leaders.reference", self.leaders.reference(0.0), (k,), f"one value or {k}")
        n_pos = len(self.agents.position_index)
        for g in self.gps_spoofing:
            g.check(N)
            fits("gps_spoofing.bias", g.bias, (n_pos,), f"one value or one per position ({n_pos})")
            fits("gps_spoofing.drift", g.drift, (n_pos,), "one value or one per position")

    def check_horizon(self, t_end: float) -> None:
        """Warn (:class:`~fomas.errors.FomasWarning`) about what never acts in ``[0, t_end]``:
        an input delay at least ``t_end`` (no control input ever arrives: the followers
        run open loop) and link delays at least ``t_end`` (no message arrives)."""
        import warnings

        t_end = float(t_end)
        if self.delay is not None:
            # t - tau(t) grows (tau' <= theta < 1): the last instant is the latest
            tau = np.broadcast_to(np.asarray(self.delay(t_end), dtype=float).reshape(-1), (self.N,))
            never = np.flatnonzero(tau >= t_end)
            if never.size:
                who = "every follower" if never.size == self.N else f"followers {never.tolist()}"
                warnings.warn(
                    f"the input delay ({float(tau[never[0]]):g} s) is not shorter than "
                    f"t_end = {t_end:g} s: no control input arrives during the run, so "
                    f"{who} runs open loop",
                    FomasWarning,
                    stacklevel=3,
                )
        if self.links is not None:
            d = np.broadcast_to(np.asarray(self.links.delay, float), (len(self.topology.edges),))
            if d.size and np.all(d >= t_end):
                warnings.warn(
                    f"every link delay ({float(d.min()):g} s and more) is not shorter than "
                    f"t_end = {t_end:g} s: no message arrives during the run",
                    FomasWarning,
                    stacklevel=3,
                )

    def footprint(self, n_steps: int, *, R=1, save_every=1, history="auto", graph=False):
        """The estimated peak memory of a run (:func:`fomas.footprint.estimate`)."""
        from fomas.footprint import estimate

        ctx = self.context()
        size = lambda p: sum(s.size for s in p.states(ctx))  # noqa: E731
        tr = self.trigger
        return estimate(
            N=self.N, M=self.M, n=ctx.n, m=ctx.m, n_steps=n_steps, R=R, save_every=save_every,
            ref_states=size(self.reference), law_states=size(self.controller),
            history=history, graph=graph,
            noisy=bool(np.any(np.asarray(self.sigma) > 0)),
            events_per_step=self.N if isinstance(tr, Periodic) and tr.period == 0 else None,
        )  # fmt: skip
