r"""The closed loop: the parts composed into one compiled step, a Python time loop around it.

A :class:`Swarm` names the parts (SPEC §2-§5): the agents and leaders, the graph, a law,
a trigger, a reference, the actuator stages (delay, saturation, fault), links, sensors
and disturbances. :func:`simulate` checks them (each part checks itself against the
swarm), lays out the state (followers, leaders, then every part's own states, with
their orders), packs the parts' parameters, binds their kernels into the compiled step
(:mod:`fomas.sim.step`, :mod:`fomas.sim.compose`) and steps: per step, in Python, the
measurement (GPS spoofing, sensor noise), the reference handed to ideal followers, the
time signals and the parts' per-step hooks; then the compiled step for all
realizations; then the fractional stepper (:class:`fomas.fractional.Stepper`) over the
whole state, with everything sampled at ``t_n`` held over the step.

Every random draw comes from the realization's own :class:`numpy.random.SeedSequence`
(:mod:`fomas.seeds`: parameters, Brownian increments, sensor noise, packet loss), so a
realization's result does not depend on which batch it ran in.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numba as nb
import numpy as np

from fomas._checks import finite_array, fits, fractional_order, positive_float
from fomas._jit import NJIT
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
from fomas.seeds import realization_seeds

__all__ = ["Disturbance", "SimResult", "Swarm", "realization_seeds", "simulate"]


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

    def context(self, R=1, h=1.0, n_steps=1, rho=None, bias=None, seeds=()) -> Context:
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


@dataclass
class SimResult:
    """What a run records (every ``save_every`` steps, and the last one), realization first.

    Arrays: ``t`` (T,) s, ``x`` (T, R, N, n), ``x_leaders`` (T, R, M, n), ``ref`` (T, R, N,
    n) the true target ``alpha v_L``, ``yhat`` (T, R, N, n) the reference each follower
    used, ``s`` (T, R, N, m), ``u_raw`` (T, R, N, m) the control sample in force,
    ``u_sat`` (T, R, N, m) the saturated delayed input, ``est`` (T, R, N, 3, m) rho_hat,
    f_hat, d_hat (adaptive laws only). Events: ``event_step``, ``event_realization``,
    ``event_follower`` (exact, not subsampled). ``rho``, ``bias`` (R, N, m) drawn faults.
    """

    t: np.ndarray
    x: np.ndarray
    x_leaders: np.ndarray
    ref: np.ndarray
    yhat: np.ndarray
    s: np.ndarray
    u_raw: np.ndarray
    u_sat: np.ndarray
    est: np.ndarray | None
    event_step: np.ndarray
    event_realization: np.ndarray
    event_follower: np.ndarray
    alpha: np.ndarray
    rho: np.ndarray
    bias: np.ndarray
    h: float
    n_steps: int
    status: str = "ok"
    message: str = ""
    wall_time: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def e(self) -> np.ndarray:
        """Containment error ``v - alpha v_L`` (true states)."""
        return self.x - self.ref

    @property
    def event_time(self) -> np.ndarray:
        return self.event_step * self.h

    def events_per_follower(self) -> np.ndarray:
        """``(R, N)`` event counts."""
        R, N = self.x.shape[1], self.x.shape[2]
        out = np.zeros((R, N), dtype=np.int64)
        np.add.at(out, (self.event_realization, self.event_follower), 1)
        return out


def simulate(
    swarm: Swarm,
    t_end: float,
    h: float,
    *,
    seed: int = 0,
    n_realizations: int = 1,
    seeds: list | None = None,
    method: str = "pece",
    history: str = "auto",
    save_every: int = 1,
    progress: Any = None,
    check_memory: bool = True,
) -> SimResult:
    """Run the closed loop on ``[0, t_end]`` (s) with step ``h`` (s).

    Parameters
    ----------
    seed, n_realizations
        Realization ``r`` draws from ``SeedSequence(seed, spawn_key=(r,))``; or pass
        ``seeds`` (one :class:`numpy.random.SeedSequence` per realization).
    method, history
        Of the fractional stepper (:class:`fomas.fractional.Stepper`).
    save_every
        Record every ``save_every``-th step (and the last); events are always exact.
    progress
        Called as ``progress(done_steps, n_steps)`` now and then.
    check_memory
        Refuse (:class:`~fomas.errors.InputError`, before anything is allocated) a run
        whose estimated peak memory (:meth:`Swarm.footprint`) exceeds what is available.

    Returns
    -------
    SimResult
        With ``status = "diverged"`` (and the data up to then) when a state left
        ``divergence_limit`` or the finite numbers.
    """
    t_end = positive_float("t_end", t_end)
    h = positive_float("h", h)
    if isinstance(save_every, bool) or not isinstance(save_every, int) or save_every < 1:
        raise InputError(f"`save_every` must be an integer >= 1, got {save_every!r}")
    n_steps = max(1, math.ceil(t_end / h - 1e-9))
    h = t_end / n_steps
    if seeds is None:
        if (
            isinstance(n_realizations, bool)
            or not isinstance(n_realizations, int)
            or n_realizations < 1
        ):
            raise InputError(f"`n_realizations` must be an integer >= 1, got {n_realizations!r}")
        seeds = realization_seeds(seed, n_realizations)
    seeds = list(seeds)
    swarm.validate()
    swarm.check_horizon(t_end)
    if check_memory:
        from fomas.footprint import check

        fp = swarm.footprint(n_steps, R=len(seeds), save_every=save_every, history=history)
        check(fp, shrink="save_every, t_end, fewer realizations or fewer followers")
    from fomas.sim.loop import Run

    t_wall = _time.perf_counter()
    run = Run(swarm, h, n_steps, seeds, method, history)
    return run.loop(save_every, progress, t_wall)


class StepIO(NamedTuple):
    """The engine's arrays that the compiled step reads and writes (see :mod:`fomas.sim.step`)."""

    C: np.ndarray  # (m, n) surface
    B: np.ndarray  # (N or 1, n, m)
    s: np.ndarray  # (R, N, m)
    e: np.ndarray  # (n,) scratch
    fire: np.ndarray  # (R, N) bool
    last_event: np.ndarray  # (R, N) s
    v_last: np.ndarray  # (R, N, n)
    broadcast: np.ndarray  # (R, N, n) what each follower last sent
    bcast_estimate: bool  # followers send their estimates (else their states)
    need_z: bool
    links_on: bool
    recv: np.ndarray  # (E, n) what the edges delivered
    indptr: np.ndarray  # CSR of the in-edges: rows followers, entries edges
    eidx: np.ndarray
    data: np.ndarray
    src: np.ndarray  # (E,)
    deg: np.ndarray  # (N,)
    z: np.ndarray  # (R, N, n)
    rate: np.ndarray  # (R, N, n) the estimator's input
    u_held: np.ndarray  # (R, N, m)
    u_del: np.ndarray  # (m,) scratch
    u_sat: np.ndarray  # (R, N, m)
    saturated: np.ndarray  # (m,) scratch
    w: np.ndarray  # (m,) scratch
    Bw: np.ndarray  # (R, N, n)
    adapt: np.ndarray  # (R, N * n_est) the law's state rates
    sdel: np.ndarray  # (R, N, m) the delayed surface
    need_sdel: bool
    M: int
    leaders_off: int
    yh_off: int
    est_off: int
    n_est: int


class RhsIO(NamedTuple):
    """The engine's arrays that the compiled right-hand side reads."""

    A: np.ndarray  # (N or 1, n, n)
    B: np.ndarray
    AL: np.ndarray  # (M or 1, n, n)
    BL: np.ndarray  # (n, k)
    has_lin: bool
    M: int
    Bw: np.ndarray
    rate: np.ndarray
    adapt: np.ndarray
    zeta_state: bool
    zeta_input: bool
    acc: np.ndarray  # (n,) scratch
    v_off: int
    leaders_off: int
    yh_off: int
    est_off: int
    n_est: int


@nb.njit(**NJIT)
def _any_beyond(y, limit):
    for k in range(y.size):  # noqa: SIM110 - a compiled early exit, no generator
        if not abs(y.flat[k]) <= limit:
            return True
    return False
