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
    """A deterministic disturbance ``zeta(t)``: on the whole state or on the input channel.

    With ``channel="state"`` follower ``i``'s dynamics become
    ``D^q v_i = A_i v_i + B_i w_i + zeta_i(t)``; with ``channel="input"`` the
    disturbance is matched, ``... + B_i zeta_i(t)``.

    Parameters
    ----------
    signal : Signal
        ``zeta(t)`` (``t`` in s): one value, one per component (``n`` for the state,
        ``m`` for the input) or one per follower and component.
    channel : {"state", "input"}, default "state"
        Where ``zeta`` enters: the state derivative directly, or through ``B``.

    Raises
    ------
    InputError
        If ``signal`` is not a :class:`~fomas.agents.signals.Signal` or ``channel`` is
        neither ``"state"`` nor ``"input"``.

    Examples
    --------
    >>> from fomas.agents import Sinusoid
    >>> d = Disturbance(Sinusoid(amplitude=[0.0, 0.2], omega=2.0), channel="state")
    >>> d.at(np.pi / 4).round(6)
    array([[0. , 0.2]])
    """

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
        """``zeta(t)`` as a 2-d array (``(1, 1)``, ``(1, n)``, ``(N, n)``, ...).

        Parameters
        ----------
        t : float
            Time (s).

        Returns
        -------
        numpy.ndarray
            The signal's value: a number as ``(1, 1)``, a vector as one row, a matrix
            as it is (one row per follower).
        """
        a = np.asarray(self.signal(t), dtype=float)
        return a if a.ndim == 2 else (a.reshape(1, -1) if a.ndim == 1 else a.reshape(1, 1))

    def table(self, ts) -> np.ndarray:
        """``zeta`` at each of the times ``ts``: ``table(ts)[k]`` is ``at(ts[k])``, bit for bit.

        Parameters
        ----------
        ts : array_like of float, shape (K,)
            Times (s).

        Returns
        -------
        numpy.ndarray
            Shape ``(K, rows, columns)``, C-contiguous: each time's value as :meth:`at`
            gives it.

        Examples
        --------
        >>> from fomas.agents import Sinusoid
        >>> d = Disturbance(Sinusoid(amplitude=[0.0, 0.2], omega=2.0))
        >>> d.table([0.0, np.pi / 4]).round(6)
        array([[[0. , 0. ]],
        <BLANKLINE>
               [[0. , 0.2]]])
        """
        a = np.asarray(self.signal.table(ts), dtype=float)
        k = a.shape[0]
        shape = a.shape[1:] if a.ndim == 3 else ((1, a.shape[1]) if a.ndim == 2 else (1, 1))
        return np.ascontiguousarray(a.reshape(k, *shape))


@dataclass(frozen=True)
class Swarm:
    """Everything that defines a closed loop (the assembly point; see the module docstring).

    The ``N`` followers and ``M`` leaders come from ``topology``; ``n`` states and
    ``m`` inputs from ``agents``. Building a swarm checks nothing across parts:
    :meth:`validate` (called by :func:`fomas.sim.simulate`) does.

    Parameters
    ----------
    agents : LinearAgents
        The followers' model.
    leaders : Leaders
        The leaders' model, with the followers' ``n`` states.
    topology : Topology
        The communication graph over the followers and leaders.
    controller : Law
        The control law.
    q : float, default 0.9
        Fractional order of the agents, in (0, 1].
    reference : Reference, default IdealReference()
        Each follower's containment target: handed over as ``alpha v_L`` (the
        default), or estimated from the neighbours' messages.
    trigger : Trigger, default Periodic()
        When the followers update their command and broadcast (the default: every
        step).
    fault : ActuatorFault, default ActuatorFault()
        Actuator faults (the default: none).
    saturation : Saturation, default Saturation()
        Input bounds (the default: none).
    delay : ConstantDelay, VaryingDelay or None, default None
        Input delay ``tau`` (s), one value or one per follower; None is no delay.
    disturbance : Disturbance or None, default None
        A deterministic disturbance.
    sigma : float or array_like, default 0.0
        Brownian intensity on the follower states (per ``sqrt(s)``), ``>= 0``: one
        value, one per state ``(n,)`` or one per follower and state ``(N, n)``;
        ``sigma > 0`` needs ``q > 1/2``.
    sensor_noise : SensorNoise or None, default None
        Gaussian measurement noise.
    gps_spoofing : tuple of GPSSpoofing, default ()
        Spoofing attacks on the measured positions.
    links : LinkModel or None, default None
        Packet loss, false data and link delays; None (or an inactive model) is ideal
        links.
    x0 : float, array_like or Dist, default 0.0
        Initial follower states, broadcast to ``(N, n)`` (one value, one per state or
        one per follower and state), or a :class:`~fomas.agents.signals.Dist` drawn
        per realization.
    x0_leaders : float, array_like or Dist, default 0.0
        Initial leader states, ``(M, n)``, as ``x0``.
    alpha : array_like or None, default None
        Explicit containment weights ``(N, M)`` (rows nonnegative, summing to 1),
        used instead of the graph's ``-L1^{-1} L2``.
    divergence_limit : float, default 1e6
        The largest admitted absolute state: a run stops as diverged beyond it.

    See Also
    --------
    fomas.sim.simulate : Runs a swarm.

    Examples
    --------
    >>> from fomas.agents import Leaders, LinearAgents
    >>> from fomas.control import LinearProtocol
    >>> from fomas.network import Topology
    >>> sw = Swarm(
    ...     agents=LinearAgents([[0.0]], [1.0]), leaders=Leaders([[0.0]]),
    ...     topology=Topology.chain(2, 1), controller=LinearProtocol(K=[[2.0]]),
    ...     q=0.8, x0=[[-1.0], [0.5]], x0_leaders=1.0,
    ... )
    >>> sw.validate()
    >>> sw.N, sw.M, sw.agents.n, sw.agents.m
    (2, 1, 1, 1)
    >>> sorted(slot for slot, part in sw.parts().items() if part is not None)
    ['delay', 'fault', 'law', 'reference', 'saturation', 'trigger']
    >>> from dataclasses import replace
    >>> replace(sw, leaders=Leaders(np.zeros((2, 2)))).validate()  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    fomas.errors.InputError: leaders have 2 states but followers have 1: ...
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
        """Number of followers ``N`` (the topology's)."""
        return self.topology.n_followers

    @property
    def M(self) -> int:
        """Number of leaders ``M`` (the topology's)."""
        return self.topology.n_leaders

    def context(self, R=1, h=1.0, n_steps=1, rho=None, bias=None, seeds=(), solver=None) -> Context:
        """The :class:`~fomas.parts.Context` the parts check and pack themselves against.

        The defaults give the context :meth:`validate` checks with; a run passes its
        own sizes, drawn faults and seeds. The surface ``C`` is the law's (when it
        has one), else the rows of the identity at the position states.

        Parameters
        ----------
        R : int, default 1
            Number of realizations.
        h : float, default 1.0
            Step (s).
        n_steps : int, default 1
            Number of steps.
        rho : numpy.ndarray or None, optional
            ``(R, N, m)`` drawn actuator effectiveness (default ones).
        bias : numpy.ndarray or None, optional
            ``(R, N, m)`` drawn actuator bias (default zeros).
        seeds : sequence of numpy.random.SeedSequence, default ()
            One per realization.
        solver : tuple or None, optional
            The stepper's ``(method, history, start, history_tol)``; default
            ``("pece", "auto", "auto", 1e-12)``.

        Returns
        -------
        Context
            The sizes, the agents' and leaders' matrices, the surface, the graph's
            edges ``(E, 3)`` and the arguments.
        """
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
        """The parts by slot (the input delay and the links wrapped as stages).

        Returns
        -------
        dict
            ``"law"``, ``"trigger"``, ``"reference"``, ``"delay"`` (an
            :class:`~fomas.agents.delay.InputDelay`, of ``ConstantDelay(0.0)`` without
            a ``delay``), ``"saturation"``, ``"fault"`` and ``"links"`` (None without
            an active link model) mapped to the parts.
        """
        delay = InputDelay(self.delay if self.delay is not None else ConstantDelay(0.0))
        links = self.links if self.links is not None and self.links.active else None
        return {
            "law": self.controller, "trigger": self.trigger, "reference": self.reference,
            "delay": delay, "saturation": self.saturation, "fault": self.fault, "links": links,
        }  # fmt: skip

    def validate(self) -> None:
        """Check every part and their fit, before any stepping.

        The agents' and leaders' models against the graph's sizes, ``q``, the graph's
        reach, explicit ``alpha``, each part's own check (the input delay's needs the
        step and is left to the run) and the shapes of ``sigma``, the initial states,
        the noise, the disturbance, the leaders' reference and the spoofing.

        Raises
        ------
        InputError
            Naming the field, its value and what is allowed, at the first misfit.
        """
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
        """Warn about what never acts in ``[0, t_end]``.

        Parameters
        ----------
        t_end : float
            End of the run (s).

        Warns
        -----
        FomasWarning
            If the input delay at ``t_end`` is at least ``t_end`` for some follower (no
            control input ever arrives: those followers run open loop), or every link
            delay is at least ``t_end`` (no message arrives).
        """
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
        """The estimated peak memory of a run (:func:`fomas.footprint.estimate`).

        Parameters
        ----------
        n_steps : int
            Number of steps of the run.
        R : int, default 1
            Number of realizations.
        save_every : int, default 1
            Record every ``save_every``-th step.
        history : {"auto", "direct", "soe"}, default "auto"
            The stepper's memory strategy (``"auto"``: direct up to 512 steps).
        graph : bool, default False
            Count the dense graph matrices (False: the swarm's are already built).

        Returns
        -------
        Footprint
            Estimated peak bytes, by part; the events are exact for a trigger firing
            every step, else their worst case.

        Examples
        --------
        >>> from fomas.agents import Leaders, LinearAgents
        >>> from fomas.control import LinearProtocol
        >>> from fomas.network import Topology
        >>> sw = Swarm(LinearAgents([[0.0]], [1.0]), Leaders([[0.0]]), Topology.chain(2, 1),
        ...            LinearProtocol(K=[[1.0]]))
        >>> fp = sw.footprint(100)
        >>> fp.history, fp.events_exact  # 8 bytes x 3 states x 101 nodes
        (2424, True)
        """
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
