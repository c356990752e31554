r"""The closed loop: one engine for every scenario (SPEC §2-§5).

Each step ``t_n`` the engine, for all realizations and followers at once,

1. measures the followers (GPS spoofing on positions, Gaussian sensor noise),
2. forms each follower's reference (the distributed estimator's state, or ``alpha v_L``),
   its error ``e = v_meas - y_hat`` and surface ``s = C e``,
3. asks the trigger who fires: those followers resample their control and broadcast,
4. passes the broadcasts over the links (loss keeps the last value, false data, delay),
   which drive the estimator ``-kappa sign(...)`` (or the classical protocol),
5. delays the held control (input delay), saturates it, applies the faults:
   ``w = rho(t) sat(u(t - tau)) + f(t)``,
6. advances the plant ``D^q v = A v + B w + zeta(t) + sigma dW`` (order q), the leaders
   (order q), the estimator and the adaptive estimates (order 1) in one stepper, with
   everything sampled at ``t_n`` held over the step.

State of the stepper, per realization: follower states, leader states, estimator
states (if distributed), adaptive estimates (rho_hat, f_hat, d_hat, if adaptive).
Every random draw comes from the realization's own :class:`numpy.random.SeedSequence`
(parameters, Brownian increments, sensor noise, packet loss: four spawned streams),
so a realization's result does not depend on which batch it ran in.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numba as nb
import numpy as np
import scipy.sparse as sp

from fomas._checks import finite_array, fractional_order, positive_float
from fomas.agents import ActuatorFault, Dist, Leaders, LinearAgents, Saturation, Signal
from fomas.agents.sensors import GPSSpoofing, SensorNoise
from fomas.agents.signals import draw
from fomas.control.estimator import IdealReference, ReferenceEstimator
from fomas.control.laws import (
    LinearProtocol,
    PlainLaw,
    SaturatedLinearLaw,
    SlidingModeLaw,
    gain_matrix,
    surface_matrix,
)
from fomas.control.triggers import (
    Eq4Trigger,
    Periodic,
    Theorem3Trigger,
    Trigger,
    check_lemma5,
)
from fomas.errors import DivergenceError, InputError
from fomas.fractional import ConstantDelay, DelayBuffer, Stepper, VaryingDelay
from fomas.fractional.noise import BrownianIncrements
from fomas.network import LinkModel, Topology, check_weights

__all__ = ["Disturbance", "SimResult", "Swarm", "realization_seeds", "simulate"]

Controller = PlainLaw | SlidingModeLaw | SaturatedLinearLaw | LinearProtocol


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


@dataclass(frozen=True)
class Swarm:
    """Everything that defines a closed loop (the assembly point; see the module docstring).

    ``x0`` and ``x0_leaders`` are ``(N, n)`` / ``(M, n)`` arrays or :class:`~fomas.agents.Dist`
    drawn per realization; ``sigma`` the Brownian intensity on the follower states.
    """

    agents: LinearAgents
    leaders: Leaders
    topology: Topology
    controller: Controller
    q: float = 0.9
    reference: ReferenceEstimator | IdealReference = field(default_factory=IdealReference)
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
    alpha: Any = None  # explicit containment weights (else from the topology)
    divergence_limit: float = 1e6

    @property
    def N(self) -> int:
        return self.topology.n_followers

    @property
    def M(self) -> int:
        return self.topology.n_leaders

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
        c = self.controller
        if isinstance(c, PlainLaw | SlidingModeLaw):
            C = surface_matrix(c.C, ag.n, ag.m)
            gain_matrix("K", c.K, ag.m)
            if isinstance(c, SlidingModeLaw):
                if ag.B.ndim == 3:
                    raise InputError("the sliding-mode law needs one shared `B`")
                CB = C @ ag.B
                if abs(np.linalg.det(CB)) < 1e-12:
                    raise InputError(
                        f"the sliding-mode law needs C B invertible, got C B = {CB.tolist()} "
                        f"(C = {C.tolist()}); use the plain law u = -K s for such a surface "
                        "or a surface like C = [lambda, 1]"
                    )
            check_lemma5(self.trigger, C)
        elif isinstance(c, SaturatedLinearLaw | LinearProtocol):
            K = finite_array("K", c.K)
            if K.shape != (ag.m, ag.n):
                raise InputError(f"`K` must have shape (m, n) = ({ag.m}, {ag.n}), got {K.shape}")
        else:
            raise InputError(f"`controller` must be one of the laws, got {type(c).__name__}")
        if not isinstance(self.trigger, Trigger):
            raise InputError(f"`trigger` must be a Trigger, got {type(self.trigger).__name__}")
        sig = finite_array("sigma", self.sigma)
        if np.any(sig < 0):
            raise InputError(f"`sigma` must be >= 0, got {self.sigma!r}")
        if np.any(sig > 0) and float(self.q) <= 0.5:
            raise InputError(
                f"`sigma` > 0 needs q > 1/2 (the stochastic convolution has infinite variance "
                f"for q <= 1/2), got q = {float(self.q):g}"
            )
        for g in self.gps_spoofing:
            g.check(N)
        if self.links is not None:
            edges = {(s, d) for s, d, _ in self.topology.edges}
            for fd in self.links.false_data:
                bad = [lk for lk in fd.links if lk not in edges]
                if bad:
                    raise InputError(f"`false_data.links` {bad} are not edges of the topology")
        n, m = ag.n, ag.m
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
        _fits("sigma", sig, (N, n), "one value, one per state or one per follower and state")
        if self.sensor_noise is not None:
            _fits("sensor_noise.std", self.sensor_noise.std, (N, n), "one value or one per state")
        sat = self.saturation
        for name, v in (("saturation.u_min", sat.u_min), ("saturation.u_max", sat.u_max)):
            _fits(name, v, (N, m), f"one value or one per input (m = {m})")
        f = self.fault
        for name, v in (("fault.rho", f.rho), ("fault.bias", f.bias)):
            if not isinstance(v, Dist):
                _fits(name, v, (N, m), f"one value or one per input (m = {m})")
        if f.bias_signal is not None:
            _fits("fault.bias_signal", f.bias_signal(0.0), (N, m), "one value or one per input")
        if self.disturbance is not None:
            z = self.disturbance.signal(0.0)
            if self.disturbance.channel == "state":
                _fits("disturbance", z, (N, n), f"one value or one per state (n = {n})")
            else:
                _fits("disturbance", z, (N, m), f"one value or one per input (m = {m})")
        if self.leaders.reference is not None:
            r = self.leaders.reference(0.0)
            k = self.leaders.B.shape[-1]
            _fits("leaders.reference", r, (M, k), f"one value or one per column of B_L ({k})")
        n_pos = len(ag.position_index)
        for g in self.gps_spoofing:
            _fits("gps_spoofing.bias", g.bias, (n_pos,), f"one value or one per position ({n_pos})")
            _fits("gps_spoofing.drift", g.drift, (n_pos,), "one value or one per position")
        if self.links is not None:
            E = len(self.topology.edges)
            for name, v in (
                ("links.packet_loss", self.links.packet_loss),
                ("links.delay", self.links.delay),
            ):
                _fits(name, v, (E,), f"one value or one per edge ({E})")
            for fd in self.links.false_data:
                _fits("false_data.value", fd.value, (n,), f"one value or one per state (n = {n})")

    def check_horizon(self, t_end: float) -> None:
        """Warn (:class:`~fomas.errors.FomasWarning`) about what never acts in ``[0, t_end]``:
        an input delay at least ``t_end`` (no control input ever arrives: the followers
        run open loop) and link delays at least ``t_end`` (no message arrives)."""
        import warnings

        from fomas.errors import FomasWarning

        t_end = float(t_end)
        if self.delay is not None:
            if isinstance(self.delay, ConstantDelay):
                tau = np.broadcast_to(
                    np.asarray(self.delay.tau, dtype=float).reshape(-1), (self.N,)
                )
            else:  # t - tau(t) grows (tau' <= theta < 1): the last instant is the latest
                tau = np.broadcast_to(
                    np.asarray(self.delay(t_end), dtype=float).reshape(-1), (self.N,)
                )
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
            d = np.broadcast_to(
                np.asarray(self.links.delay, dtype=float), (len(self.topology.edges),)
            )
            if d.size and np.all(d >= t_end):
                warnings.warn(
                    f"every link delay ({float(d.min()):g} s and more) is not shorter than "
                    f"t_end = {t_end:g} s: no message arrives during the run",
                    FomasWarning,
                    stacklevel=3,
                )

    def footprint(
        self,
        n_steps: int,
        *,
        R: int = 1,
        save_every: int = 1,
        history: str = "auto",
        graph: bool = False,
    ):
        """The estimated peak memory of a run (:func:`fomas.sim.footprint.estimate`)."""
        from fomas.sim.footprint import estimate

        c, tr = self.controller, self.trigger
        periodic = isinstance(tr, Periodic)  # every step: the events are known exactly
        return estimate(
            N=self.N,
            M=self.M,
            n=self.agents.n,
            m=self.agents.m,
            n_steps=n_steps,
            R=R,
            save_every=save_every,
            adaptive=isinstance(c, SlidingModeLaw) and c.adaptive,
            distributed=isinstance(self.reference, ReferenceEstimator),
            history=history,
            noisy=bool(np.any(np.asarray(self.sigma) > 0)),
            events_per_step=self.N if periodic and tr.period == 0 else None,
            graph=graph,
        )


def _fits(name: str, value: Any, shape: tuple[int, ...], allowed: str) -> None:
    """Refuse ``value`` unless it broadcasts to ``shape``."""
    arr = np.asarray(value)
    try:
        np.broadcast_to(arr, shape)
    except ValueError:
        raise InputError(f"`{name}` of shape {arr.shape} does not fit: {allowed}") from None


def realization_seeds(seed: int, n: int, start: int = 0, key: tuple[int, ...] = ()):
    """``SeedSequence(seed, spawn_key=(*key, r))`` for realizations ``r = start .. start+n-1``."""
    return [np.random.SeedSequence(int(seed), spawn_key=(*key, r)) for r in range(start, start + n)]


def _streams(ss: np.random.SeedSequence, k: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, k)))


def _lin(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``M x`` over the last axis with a fixed summation order (same bits in any batch).

    ``M`` is ``(r, c)`` shared or ``(N, r, c)`` per agent; ``x`` is ``(R, N, c)``.
    """
    c = M.shape[-1]
    if M.ndim == 2:
        out = x[..., 0:1] * M[:, 0]
        for j in range(1, c):
            out = out + x[..., j : j + 1] * M[:, j]
        return out
    out = x[..., 0:1] * M[:, :, 0]
    for j in range(1, c):
        out = out + x[..., j : j + 1] * M[:, :, j]
    return out


@dataclass
class SimResult:
    """What a run records (every ``save_every`` steps, and the last one), realization first.

    Arrays: ``t`` (T,), ``x`` (T, R, N, n), ``x_leaders`` (T, R, M, n), ``ref`` (T, R, N, n) the
    true target ``alpha v_L``, ``yhat`` (T, R, N, n) the reference each follower used,
    ``s`` (T, R, N, m), ``u_raw`` (T, R, N, m) the control sample in force, ``u_sat``
    (T, R, N, m) the saturated delayed input, ``est`` (T, R, N, 3, m) rho_hat, f_hat,
    d_hat (adaptive laws only). Events: ``event_step``, ``event_realization``,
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


class _Loop:
    """Per-run arrays and the step function (internal)."""

    def __init__(self, sw: Swarm, h: float, n_steps: int, seeds, method, history):
        sw.validate()
        self.sw, self.h, self.n_steps = sw, h, n_steps
        ag, N, M = sw.agents, sw.N, sw.M
        n, m = ag.n, ag.m
        R = len(seeds)
        self.R, self.N, self.M, self.n, self.m = R, N, M, n, m
        top = sw.topology
        self.alpha = (
            check_weights(sw.alpha, n_followers=N, n_leaders=M)
            if sw.alpha is not None
            else top.containment_weights()
        )
        # -- per-realization draws (stream 0) -----------------------------------------
        rngs = [_streams(ss, 0) for ss in seeds]
        x0 = np.stack([draw("x0", sw.x0, g, (N, n)) for g in rngs])
        x0_leaders = np.stack([draw("x0_leaders", sw.x0_leaders, g, (M, n)) for g in rngs])
        faults = [sw.fault.draw(g, N, m) for g in rngs]
        self.rho = np.stack([f[0] for f in faults])
        self.bias = np.stack([f[1] for f in faults])
        # -- controller ---------------------------------------------------------------
        c = sw.controller
        self.ctrl = c
        self.A, self.B = ag.A, ag.B
        self.AL = sw.leaders.A
        self.C = surface_matrix(c.C, n, m) if isinstance(c, PlainLaw | SlidingModeLaw) else None
        if self.C is None:
            self.C = np.zeros((m, n))
            self.C[:, list(ag.position_index)[:m]] = np.eye(m)[:, : min(m, len(ag.position_index))]
        self.K = gain_matrix("K", c.K, m) if isinstance(c, PlainLaw | SlidingModeLaw) else None
        if isinstance(c, SaturatedLinearLaw | LinearProtocol):
            self.Kx = finite_array("K", c.K)
        self.smc = isinstance(c, SlidingModeLaw)
        self.adaptive = self.smc and c.adaptive
        if self.smc:
            self.CB = self.C @ self.B
            self.CBinv = np.linalg.inv(self.CB)
            self.CA = self.C @ self.A
            self.CAL = self.C @ self.AL if self.AL.ndim == 2 else None
        # -- reference -------------------------------------------------------------------
        self.distributed = isinstance(sw.reference, ReferenceEstimator)
        self.protocol = isinstance(c, LinearProtocol)
        self.use_links = self.distributed or self.protocol
        # -- layout of the stepper's state ---------------------------------------------
        q = float(sw.q)
        parts = [("v", N * n, q), ("vL", M * n, q)]
        if self.distributed:
            parts.append(("yhat", N * n, q if sw.reference.drift else 1.0))
        if self.adaptive:
            parts.append(("est", N * 3 * m, 1.0))
        self.sl, off, qs = {}, 0, []
        for name, size, qq in parts:
            self.sl[name] = slice(off, off + size)
            qs.append(np.full(size, qq))
            off += size
        self.D = off
        y0 = np.zeros((R, self.D))
        y0[:, self.sl["v"]] = x0.reshape(R, -1)
        y0[:, self.sl["vL"]] = x0_leaders.reshape(R, -1)
        if self.distributed:
            y0[:, self.sl["yhat"]] = x0.reshape(R, -1)  # start from the own state
        if self.adaptive:
            est0 = np.zeros((R, N, 3, m))
            est0[:, :, 0] = c.rho_hat0
            y0[:, self.sl["est"]] = est0.reshape(R, -1)
        sigma = np.zeros(self.D)
        sig = np.broadcast_to(finite_array("sigma", sw.sigma), (N, n))
        sigma[self.sl["v"]] = sig.reshape(-1)
        self.noisy = bool(np.any(sigma > 0))
        self.stepper = Stepper(
            method,
            q=np.concatenate(qs),
            h=h,
            n_steps=n_steps,
            history=history,
            sigma=sigma,
            check=False,
        )
        self.stepper.init(y0, rng=[_streams(ss, 1) for ss in seeds] if self.noisy else None)
        # -- sensors (stream 2), links (stream 3) ---------------------------------------
        self.sensor_std = None
        if sw.sensor_noise is not None and np.any(sw.sensor_noise.std > 0):
            self.sensor_std = np.broadcast_to(sw.sensor_noise.std, (N, n))
            self.sensor_draw = BrownianIncrements([_streams(ss, 2) for ss in seeds], (R, N, n))
        self.pos = np.asarray(ag.position_index)
        self._setup_links(seeds)
        # -- delay, saturation, trigger ---------------------------------------------------
        self.delay = sw.delay
        self.lag = None
        if self.delay is not None:
            self.delay.check(n_steps * h, h)
            tau = np.asarray(self.delay(0.0), dtype=float)
            if tau.size not in (1, N):
                raise InputError(
                    f"`delay` must be one value or one per follower ({N}), got {tau.shape}"
                )
            if isinstance(self.delay, ConstantDelay):
                # the newest sample with stamp <= t - tau is lag steps old: a fixed-lag ring
                tau = np.broadcast_to(tau.reshape(-1), (N,))
                self.lag = np.ceil(tau / h - 1e-9).astype(np.int64)
                # a sample older than the run is never read: the ring needs at most n_steps + 1
                self.lag_ring = np.zeros((int(min(self.lag.max(), n_steps)) + 1, R, N, m))
                self.lag_uniform = bool((self.lag == self.lag[0]).all())
            else:
                self.ubuf = DelayBuffer.for_delay((R, N, m), self.delay.tau_max, h)
            if self.smc and c.H > 0:
                self.sbuf = DelayBuffer.for_delay((R, N, m), self.delay.tau_max, h)
        self.sat = sw.saturation
        if isinstance(c, SaturatedLinearLaw):
            self.law_sat = Saturation(np.asarray(c.u_min, float), np.asarray(c.u_max, float))
        self.trigger = sw.trigger
        self.dwell = float(getattr(self.trigger, "dwell", 0.0))
        self.period_steps = (
            max(1, round(self.trigger.period / h))
            if isinstance(self.trigger, Periodic) and self.trigger.period > 0
            else 1
        )
        self.every_step = isinstance(self.trigger, Periodic) and self.period_steps == 1
        self.last_event = np.full((R, N), -np.inf)
        self.v_last = np.zeros((R, N, n))
        self.u_held = np.zeros((R, N, m))
        self.broadcast = np.zeros((R, N, n))
        # fault state-dependent term
        self.Delta = None
        if sw.fault.Delta is not None:
            D = np.asarray(sw.fault.Delta, dtype=float)
            if D.shape[-2:] != (m, n):
                raise InputError(f"`Delta` must have shape (m, n) = ({m}, {n}), got {D.shape}")
            self.Delta = D
        self.dist = sw.disturbance
        self.lref = sw.leaders.reference
        self.BL = sw.leaders.B
        # C B_L: the leaders' known input in the sliding-mode equivalent control
        self.CBL = self.C @ self.BL if self.lref is not None else None

    # -- links -----------------------------------------------------------------------
    def _setup_links(self, seeds):
        sw, N, M, R = self.sw, self.N, self.M, self.R
        top = sw.topology
        edges = top.edges
        self.E = len(edges)
        self.src = np.array([e[0] for e in edges], dtype=np.int64)
        self.dst = np.array([e[1] for e in edges], dtype=np.int64)
        w = np.array([e[2] for e in edges], dtype=float)
        self.S = sp.csr_matrix((w, (self.dst, np.arange(self.E))), shape=(N, self.E))
        self.deg = np.asarray(self.S.sum(axis=1)).reshape(N, 1)
        lk = sw.links
        self.link_active = lk is not None and lk.active
        if not self.link_active:
            return
        p = np.broadcast_to(lk.packet_loss, (self.E,))
        self.loss_thr = None
        if np.any(p > 0):
            from scipy.special import ndtri

            with np.errstate(divide="ignore"):
                self.loss_thr = ndtri(p)  # P(xi < thr) = p
            self.loss_draw = BrownianIncrements([_streams(ss, 3) for ss in seeds], (R, self.E))
        d = np.broadcast_to(lk.delay, (self.E,))
        # as for the input delay: the newest message sent at or before t - d
        self.link_lag = np.minimum(np.ceil(d / self.h - 1e-9), self.n_steps).astype(np.int64)
        self.H_ring = int(self.link_lag.max()) + 1
        self.ring = np.zeros((self.H_ring, R, N + M, self.n))
        self.recv = None
        self.fdi = []
        index = {(s, dd): k for k, (s, dd) in enumerate(zip(self.src, self.dst, strict=True))}
        for fd in lk.false_data:
            mask = np.zeros((self.E, 1))
            for a, b in fd.links:
                mask[index[(a, b)]] = 1.0
            self.fdi.append((fd.onset, mask * np.broadcast_to(fd.value, (self.n,))))

    def _received(self, nstep: int, t: float, node_vals: np.ndarray) -> np.ndarray:
        """(R, E, n): what every link delivers this step."""
        if not self.link_active:
            return node_vals[:, self.src]
        k = nstep % self.H_ring
        self.ring[k] = node_vals
        rows = (nstep - self.link_lag) % self.H_ring
        sent = self.ring[rows, :, self.src]  # (E, R, n)
        sent = np.where((nstep - self.link_lag >= 0)[:, None, None], sent, 0.0)
        recv = np.swapaxes(sent, 0, 1).copy()
        for onset, val in self.fdi:
            if t >= onset:
                recv = recv + val
        if self.loss_thr is not None and self.recv is not None:
            lost = self.loss_draw.next().reshape(self.R, self.E) < self.loss_thr
            recv = np.where(lost[..., None], self.recv, recv)
        self.recv = recv
        return recv

    def _aggregate(self, own: np.ndarray, recv: np.ndarray) -> np.ndarray:
        """``sum_e w_e (own_dst - recv_e)`` per follower: (R, N, n)."""
        R, n = self.R, self.n
        X = recv.reshape(self.E, n) if R == 1 else recv.swapaxes(0, 1).reshape(self.E, R * n)
        Sx = (self.S @ X).reshape(self.N, R, n)
        return self.deg * own - Sx.swapaxes(0, 1)


_COMPILED = True  # the compiled step for the common configuration (tests turn it off)


class _Fast:
    """Arrays of the compiled step (:func:`_fast_control`, :func:`_fast_rhs`), or why not.

    Taken when the configuration is the common one: shared ``A``, ``B``, ``A_L``; the
    plain or sliding-mode law (no delay term); eq. 4, Theorem 3 or periodic triggers;
    constant (or no) input delay; no link model; no state-dependent fault, leader input
    or input-channel disturbance; at most 7 states and inputs per agent. Everything else
    runs the numpy path.
    """

    def __init__(self, L: _Loop):
        sw, c = L.sw, L.ctrl
        R, N, n, m = L.R, L.N, L.n, L.m
        self.ok = False
        if not _COMPILED:
            return
        if not isinstance(c, PlainLaw | SlidingModeLaw) or L.protocol:
            return
        if L.smc and c.H > 0:
            return
        if np.ndim(L.A) != 2 or np.ndim(L.B) != 2 or np.ndim(L.AL) != 2:
            return
        if n > 7 or m > 7:  # numpy sums 8 terms and more pairwise (the triggers' norms)
            return
        if L.Delta is not None or L.lref is not None or L.link_active:
            return
        if L.delay is not None and L.lag is None:
            return
        trig = L.trigger
        if isinstance(trig, Periodic):
            self.trig, self.tp = 0, (0.0, 0.0)
        elif isinstance(trig, Eq4Trigger):
            self.trig, self.tp = 1, (float(trig.delta), 0.0)
        elif isinstance(trig, Theorem3Trigger):
            self.trig, self.tp = 2, (float(trig.mu), float(trig.delta))
        else:
            return
        dist = L.dist
        self.zeta = None
        if dist is not None:
            if dist.channel != "state":
                return
            sig = np.asarray(dist.signal(0.0), dtype=float)
            if sig.ndim > 2 or np.broadcast_shapes(sig.shape, (N, n)) != (N, n):
                return
        sat = L.sat
        self.sat_on = bool(sat.active)
        try:
            self.lo = np.ascontiguousarray(np.broadcast_to(sat.u_min, (N, m)), dtype=float)
            self.hi = np.ascontiguousarray(np.broadcast_to(sat.u_max, (N, m)), dtype=float)
        except ValueError:
            return
        f = sw.fault
        try:
            np.broadcast_to(L.rho, (R, N, m))
            np.broadcast_to(L.bias, (R, N, m))
        except ValueError:
            return
        self.ok = True
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        self.A, self.B, self.AL, self.C = f64(L.A), f64(L.B), f64(L.AL), f64(L.C)
        self.K = f64(L.K)
        z2 = np.zeros((1, 1))
        self.CA = f64(L.CA) if L.smc else z2
        self.CAL = f64(L.CAL) if L.smc and L.CAL is not None else z2
        self.CB = f64(L.CB) if L.smc else z2
        self.CBinv = f64(L.CBinv) if L.smc else z2
        self.eta = float(c.eta) if L.smc else 0.0
        self.sbl = float(c.boundary_layer) if L.smc else 0.0
        self.rho_min = float(c.rho_min) if L.smc else 1.0
        self.g = (float(c.gamma_rho), float(c.gamma_f), float(c.gamma_d)) if L.smc else (0.0,) * 3
        self.anti_windup = bool(L.smc and c.anti_windup)
        S = L.S
        self.indptr = S.indptr.astype(np.int64)
        self.eidx = S.indices.astype(np.int64)
        self.data = S.data.astype(float)
        self.deg = f64(L.deg)
        self.kappa = float(sw.reference.kappa) if L.distributed else 0.0
        self.bl = float(sw.reference.boundary_layer) if L.distributed else 0.0
        self.drift = bool(L.distributed and sw.reference.drift)
        self.fire = np.zeros((R, N), dtype=bool)
        self.s = np.zeros((R, N, m))
        self.u_sat = np.zeros((R, N, m))
        self.Bw = np.zeros((R, N, n))
        self.rate = np.zeros((R, N, n))
        self.adapt = np.zeros((R, N * 3 * m)) if L.adaptive else np.zeros((R, 1))
        self.est_off = L.sl["est"].start if L.adaptive else -1
        self.yh_off = L.sl["yhat"].start if L.distributed else -1
        self.vL_off = L.sl["vL"].start
        if L.lag is not None:
            self.lag = L.lag.astype(np.int64)
            self.lag_uniform = bool(L.lag_uniform)
        else:
            self.lag = np.zeros(N, dtype=np.int64)
            self.lag_uniform = True
            L.lag_ring = np.zeros((1, R, N, m))
        self.ones = np.ones((R, N, m))
        self.zeros = np.zeros((R, N, m))
        self.rho = np.ascontiguousarray(np.broadcast_to(L.rho, (R, N, m)), dtype=float)
        self.bias = np.ascontiguousarray(np.broadcast_to(L.bias, (R, N, m)), dtype=float)
        self.fault = f
        self.z0 = np.zeros((N, n))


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
    """Run the closed loop on ``[0, t_end]`` with step ``h``.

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
        from fomas.sim.footprint import check

        fp = swarm.footprint(n_steps, R=len(seeds), save_every=save_every, history=history)
        check(fp, shrink="save_every, t_end, fewer realizations or fewer followers")
    t_wall = _time.perf_counter()
    L = _Loop(swarm, h, n_steps, seeds, method, history)
    return _run(L, save_every, progress, t_wall)


def _run(L: _Loop, save_every: int, progress, t_wall: float) -> SimResult:
    sw, R, N, M, n, m, h = L.sw, L.R, L.N, L.M, L.n, L.m, L.h
    n_steps = L.n_steps
    idx = np.arange(0, n_steps + 1, save_every)
    if idx[-1] != n_steps:
        idx = np.append(idx, n_steps)
    T = idx.size
    rec = {
        "x": np.empty((T, R, N, n)),
        "x_leaders": np.empty((T, R, M, n)),
        "yhat": np.empty((T, R, N, n)),
        "s": np.empty((T, R, N, m)),
        "u_raw": np.empty((T, R, N, m)),
        "u_sat": np.empty((T, R, N, m)),
    }
    rec_est = np.empty((T, R, N, 3, m)) if L.adaptive else None
    ev_steps, ev_r, ev_f = [], [], []
    fired_steps, fired_bits = [], []  # events of the compiled step, packed
    st = L.stepper
    sl = L.sl
    alpha = L.alpha
    A, B, AL = L.A, L.B, L.AL
    C = L.C
    ctrl = L.ctrl
    sat = L.sat
    status, message = "ok", ""
    k_rec = 0
    dist = L.dist
    dist_in = dist is not None and dist.channel == "input"
    dist_state = dist is not None and dist.channel == "state"
    ests = sw.reference if L.distributed else None
    fault = sw.fault
    held = {}

    def rhs(t, y):
        out = np.empty_like(y)
        v = y[:, sl["v"]].reshape(R, N, n)
        dv = _lin(A, v) + held["Bw"]
        if dist_state:
            dv = dv + dist.signal(t)
        elif dist_in:
            dv = dv + _lin(B, np.broadcast_to(dist.signal(t), (R, N, m)))
        if L.Delta is not None and t >= fault.Delta_onset:
            dv = dv + _lin(B, _lin(L.Delta, v))
        out[:, sl["v"]] = dv.reshape(R, -1)
        vL = y[:, sl["vL"]].reshape(R, M, n)
        dvL = _lin(AL, vL)
        if L.lref is not None:
            dvL = dvL + _lin(L.BL, np.broadcast_to(L.lref(t), (R, M, L.BL.shape[-1])))
        out[:, sl["vL"]] = dvL.reshape(R, -1)
        if L.distributed:
            r = held["est_rate"]
            if ests.drift:
                r = r + _lin(AL, y[:, sl["yhat"]].reshape(R, N, n))
                if L.lref is not None:  # the leaders' known input, so that D^q y_hat tracks
                    r = r + _lin(L.BL, np.broadcast_to(L.lref(t), (R, N, L.BL.shape[-1])))
            out[:, sl["yhat"]] = r.reshape(R, -1)
        if L.adaptive:
            out[:, sl["est"]] = held["adapt"]
        return out

    fast = _Fast(L)
    if fast.ok:
        yh_off, est_off, drift = fast.yh_off, fast.est_off, fast.drift
        zeta_t = [None, None]  # the last disturbance sample (a pure function of t)

        def rhs(t, y):  # the compiled right-hand side
            out = np.empty_like(y)
            if not dist_state:
                z = fast.z0
            elif t == zeta_t[0]:  # the corrector's t_{n+1} is the next step's t_n
                z = zeta_t[1]
            else:
                z = _as2d(dist.signal(t))
                zeta_t[0], zeta_t[1] = t, z
            _fast_rhs(
                y,
                out,
                n,
                N,
                M,
                fast.A,
                fast.Bw,
                z,
                dist_state,
                fast.AL,
                yh_off,
                fast.rate,
                drift,
                est_off,
                fast.adapt,
            )
            return out

        H_lag = L.lag_ring.shape[0]
        consts = (
            0,
            fast.vL_off,
            n,
            M,
            fast.C,
            fast.trig,
            fast.tp[0],
            fast.tp[1],
            L.dwell,
            L.last_event,
            L.v_last,
            fast.fire,
            fast.s,
            L.distributed,
            L.broadcast,
            fast.indptr,
            fast.eidx,
            fast.data,
            L.src,
            fast.deg,
            fast.kappa,
            fast.bl,
            fast.rate,
            L.smc,
            fast.K,
            fast.eta,
            fast.sbl,
            fast.CA,
            fast.CAL,
            L.smc and L.CAL is not None,
            fast.CB,
            fast.CBinv,
            L.adaptive,
            est_off,
            fast.rho_min,
            L.u_held,
            L.lag_ring,
            fast.lag,
            fast.lag_uniform,
            L.lag is not None,
            fast.u_sat,
            fast.sat_on,
            fast.lo,
            fast.hi,
            fast.B,
            fast.Bw,
            fast.g[0],
            fast.g[1],
            fast.g[2],
            fast.anti_windup,
            fast.adapt,
        )

    next_progress = _time.perf_counter() + 0.5
    for nstep in range(n_steps + 1):
        t = nstep * h
        y = st.y
        v = y[:, sl["v"]].reshape(R, N, n)
        vL = y[:, sl["vL"]].reshape(R, M, n)
        if _any_beyond(y, sw.divergence_limit):  # also catches NaN
            bad = np.argwhere(~np.isfinite(v) | (np.abs(v) > sw.divergence_limit))
            r_, i_, j_ = (int(b) for b in bad[0]) if bad.size else (0, 0, 0)
            if nstep == 0:
                raise InputError(
                    f"the initial state is already beyond `divergence_limit` = "
                    f"{sw.divergence_limit:g}: follower {i_} (realization {r_}), state {j_} = "
                    f"{v[r_, i_, j_]:.3g}"
                )
            status = "diverged"
            message = (
                f"follower {i_} (realization {r_}) diverged at t = {t:.4g} s: state {j_} = "
                f"{v[r_, i_, j_]:.3g} (limit {sw.divergence_limit:g})"
            )
            break
        if fast.ok:
            if sw.gps_spoofing or L.sensor_std is not None:
                vm = v.copy()
                for g in sw.gps_spoofing:
                    off = g.offset(t)
                    for a in g.agents:
                        vm[:, a, L.pos] += off
                if L.sensor_std is not None:
                    vm = vm + L.sensor_std * L.sensor_draw.next().reshape(R, N, n)
            else:
                vm = v
            if L.distributed:
                yh = y[:, sl["yhat"]].reshape(R, N, n)
            else:
                yh = np.einsum("ij,rjk->rik", alpha, vL)
            all_fire = nstep == 0 or L.every_step
            if isinstance(L.trigger, Periodic):
                all_fire = all_fire or nstep % L.period_steps == 0
            rho_t = fast.rho if t >= fault.rho_onset else fast.ones
            if t < fault.bias_onset:
                bias_t = fast.zeros
            elif fault.bias_signal is None:
                bias_t = fast.bias
            else:
                bias_t = np.ascontiguousarray(
                    np.broadcast_to(L.bias * fault.bias_signal(t), (R, N, m)), dtype=float
                )
            nfire = _fast_control(
                y, vm, yh, t, all_fire, nstep, nstep % H_lag, rho_t, bias_t, *consts
            )
            if nfire:  # who fired, as packed flags: the event lists are made at the end
                fired_steps.append(nstep)
                fired_bits.append(np.packbits(fast.fire))
            s, u_sat = fast.s, fast.u_sat
        else:
            # 1. measurement
            vm = v
            if sw.gps_spoofing:
                vm = vm.copy()
                for g in sw.gps_spoofing:
                    off = g.offset(t)
                    for a in g.agents:
                        vm[:, a, L.pos] += off
            if L.sensor_std is not None:
                vm = vm + L.sensor_std * L.sensor_draw.next().reshape(R, N, n)
            # 2. reference, error, surface
            ref_true = np.einsum("ij,rjk->rik", alpha, vL)
            yh = y[:, sl["yhat"]].reshape(R, N, n) if L.distributed else ref_true
            e_hat = vm - yh
            s = _lin(C, e_hat)
            # 3. trigger
            if nstep == 0 or L.every_step:
                fire = np.ones((R, N), dtype=bool)
            elif isinstance(L.trigger, Periodic):
                fire = np.full((R, N), nstep % L.period_steps == 0)
            else:
                fire = L.trigger.condition(s, vm, L.v_last)
                if L.dwell > 0:
                    fire &= (t - L.last_event) >= L.dwell - 1e-12
            if fire.any():
                rr, ff = np.nonzero(fire)
                ev_steps.append(np.full(rr.size, nstep, dtype=np.int64))
                ev_r.append(rr)
                ev_f.append(ff)
                L.last_event[fire] = t
                L.v_last[fire] = vm[fire]
            # 4. communication and the estimator
            if L.use_links:
                L.broadcast[fire] = (yh if L.distributed else vm)[fire]
                node_vals = np.concatenate([L.broadcast, vL], axis=1)
                recv = L._received(nstep, t, node_vals)
                own = yh if L.distributed else vm
                z = L._aggregate(own, recv)
                if L.distributed:
                    held["est_rate"] = ests.rate(z)
            # 5. control (sampled at events, held otherwise)
            if isinstance(ctrl, PlainLaw):
                u_new = -_lin(L.K, s)
            elif isinstance(ctrl, SaturatedLinearLaw):
                u_new = L.law_sat(-_lin(L.Kx, e_hat))
            elif isinstance(ctrl, LinearProtocol):
                u_new = -_lin(L.Kx, z)
            else:
                est = y[:, sl["est"]].reshape(R, N, 3, m) if L.adaptive else None
                nu = -_lin(L.K, s) - ctrl.eta * ctrl.sgn(s) - _lin(L.CA, vm)
                nu = nu + (_lin(L.CAL, yh) if L.CAL is not None else 0.0)
                if L.lref is not None:  # the leaders' known input moves the target too
                    nu = nu + _lin(L.CBL, np.broadcast_to(L.lref(t), (R, N, L.BL.shape[-1])))
                if ctrl.H > 0 and L.delay is not None:
                    L.sbuf.push(t, s)
                    nu = nu - ctrl.H * L.sbuf.get(t, _tau(L, t))
                elif ctrl.H > 0:  # no delay: Theorem 1's term is -H s(t)
                    nu = nu - ctrl.H * s
                if est is not None:
                    nu = nu - _lin(L.CB, est[:, :, 1]) - est[:, :, 2]
                u_new = _lin(L.CBinv, nu)
                if est is not None:
                    u_new = u_new / _project_rho(est[:, :, 0], ctrl.rho_min)
            L.u_held = np.where(fire[..., None], u_new, L.u_held)
            # 6. delay, saturation, faults
            if L.lag is not None:
                H = L.lag_ring.shape[0]
                L.lag_ring[nstep % H] = L.u_held
                if L.lag_uniform:
                    k = nstep - int(L.lag[0])
                    u_del = L.lag_ring[k % H] if k >= 0 else L.lag_ring[0] * 0.0
                else:
                    k = nstep - L.lag
                    u_del = L.lag_ring[k % H, :, np.arange(N)].swapaxes(0, 1)
                    u_del = np.where((k >= 0)[None, :, None], u_del, 0.0)
            elif L.delay is not None:
                L.ubuf.push(t, L.u_held)
                u_del = L.ubuf.get(t, _tau(L, t))
            else:
                u_del = L.u_held
            u_sat = sat(u_del) if sat.active else u_del
            rho = L.rho if t >= fault.rho_onset else 1.0
            bias = L.bias if t >= fault.bias_onset else 0.0
            if fault.bias_signal is not None and t >= fault.bias_onset:
                bias = bias * fault.bias_signal(t)
            w = rho * u_sat + bias
            held["Bw"] = _lin(B, w)
            if L.adaptive:
                CBs = _lin(L.CB.T, s)
                rates = np.empty((R, N, 3, m))
                est = y[:, sl["est"]].reshape(R, N, 3, m)
                rr_ = ctrl.gamma_rho * u_sat * CBs
                rh = est[:, :, 0]
                rr_ = np.where(
                    ((rh <= ctrl.rho_min) & (rr_ < 0)) | ((rh >= 1.0) & (rr_ > 0)), 0.0, rr_
                )
                rates[:, :, 0] = rr_
                rates[:, :, 1] = ctrl.gamma_f * CBs
                rates[:, :, 2] = ctrl.gamma_d * s
                if ctrl.anti_windup and sat.active:
                    frozen = (u_del > sat.u_max) | (u_del < sat.u_min)
                    rates = np.where(frozen[:, :, None, :], 0.0, rates)
                held["adapt"] = rates.reshape(R, -1)
        # record
        if k_rec < T and idx[k_rec] == nstep:
            rec["x"][k_rec] = v
            rec["x_leaders"][k_rec] = vL
            rec["yhat"][k_rec] = yh
            rec["s"][k_rec] = s
            rec["u_raw"][k_rec] = L.u_held
            rec["u_sat"][k_rec] = u_sat
            if rec_est is not None:
                rec_est[k_rec] = y[:, sl["est"]].reshape(R, N, 3, m)
                rec_est[k_rec, :, :, 0] = _project_rho(rec_est[k_rec, :, :, 0], ctrl.rho_min)
            k_rec += 1
        if nstep == n_steps:
            break
        try:
            st.step(rhs)
        except DivergenceError as exc:  # pragma: no cover - check=False upstream
            status, message = "diverged", str(exc)
            break
        if progress is not None and _time.perf_counter() >= next_progress:
            progress(nstep + 1, n_steps)
            next_progress = _time.perf_counter() + 0.5
    if progress is not None:
        progress(n_steps if status == "ok" else nstep, n_steps)
    T_done = k_rec
    if fired_steps:
        ev_steps, ev_r, ev_f = _unpack_events(fired_steps, fired_bits, R, N)
    cat = (lambda a: np.concatenate(a)) if ev_steps else (lambda a: np.zeros(0, dtype=np.int64))
    x = rec["x"][:T_done]
    xL = rec["x_leaders"][:T_done]
    return SimResult(
        t=idx[:T_done] * h,
        x=x,
        x_leaders=xL,
        ref=np.einsum("ij,trjk->trik", alpha, xL),
        yhat=rec["yhat"][:T_done],
        s=rec["s"][:T_done],
        u_raw=rec["u_raw"][:T_done],
        u_sat=rec["u_sat"][:T_done],
        est=None if rec_est is None else rec_est[:T_done],
        event_step=cat(ev_steps),
        event_realization=cat(ev_r),
        event_follower=cat(ev_f),
        alpha=alpha,
        rho=L.rho,
        bias=L.bias,
        h=h,
        n_steps=n_steps,
        status=status,
        message=message,
        wall_time=_time.perf_counter() - t_wall,
        info={"state_size": L.D, "n_realizations": R},
    )


def _project_rho(z: np.ndarray, rho_min: float) -> np.ndarray:
    """The effectiveness estimate in force: its state ``z`` projected onto ``[rho_min, 1]``.

    The adaptive rate is zeroed at the bounds (SPEC §4), but a discrete step can still
    carry the state past one; the estimate the law divides by and the one recorded is
    the projection, so it never leaves the interval.
    """
    return np.minimum(np.maximum(z, rho_min), 1.0)


def _unpack_events(steps: list, bits: list, R: int, N: int, chunk: int = 1024):
    """Event lists (step, realization, follower) from packed per-step flags, in the order
    the numpy path logs them: by step, then realization, then follower."""
    out_s, out_r, out_f = [], [], []
    for k in range(0, len(steps), chunk):
        flags = np.unpackbits(np.stack(bits[k : k + chunk]), axis=1, count=R * N)
        j, rf = np.nonzero(flags.reshape(-1, R * N))
        out_s.append(np.asarray(steps[k : k + chunk], dtype=np.int64)[j])
        out_r.append(rf // N)
        out_f.append(rf % N)
    return out_s, out_r, out_f


def _as2d(a) -> np.ndarray:
    """A value broadcastable to ``(N, n)`` as a 2-d float array (``(1, 1)``, ``(1, n)``, ...)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 2:
        return a
    return a.reshape(1, -1) if a.ndim == 1 else a.reshape(1, 1)


def _tau(L: _Loop, t: float) -> np.ndarray:
    tau = np.asarray(L.delay(t), dtype=float)
    if tau.ndim == 0 or tau.size == 1:
        return tau.reshape(())
    return np.broadcast_to(tau.reshape(1, L.N, 1), (L.R, L.N, L.m))


# -- compiled step of the common configuration ------------------------------------------
# Every loop below runs realization by realization and performs, per entry, exactly the
# arithmetic of the numpy path above (same operations, same order: ``_lin``'s fixed
# order, CSR rows in storage order, numpy's ``sum`` of fewer than 8 terms), so the two
# paths give the same bits and a realization's result never depends on its batch.
_NJIT = {"cache": True, "nogil": True, "error_model": "numpy", "boundscheck": False}


@nb.njit(**_NJIT)
def _sgn(z, width):
    if width > 0:
        x = z / width
        if x < -1.0:
            return -1.0
        if x > 1.0:
            return 1.0
        return x
    if z > 0:
        return 1.0
    if z < 0:
        return -1.0
    if z == 0:
        return 0.0
    return z  # NaN


@nb.njit(**_NJIT)
def _mx(a, b):  # np.maximum
    if np.isnan(a) or np.isnan(b):
        return a + b
    return a if a > b else b


@nb.njit(**_NJIT)
def _mn(a, b):  # np.minimum
    if np.isnan(a) or np.isnan(b):
        return a + b
    return a if a < b else b


@nb.njit(**_NJIT)
def _sumsq(x, r, i):
    """``np.sum(x[r, i] ** 2)`` as numpy reduces fewer than 8 terms: in order."""
    c = x.shape[2]
    acc = x[r, i, 0] * x[r, i, 0]
    for j in range(1, c):
        acc += x[r, i, j] * x[r, i, j]
    return acc


@nb.njit(**_NJIT)
def _any_beyond(y, limit):
    bad = False
    for k in range(y.size):
        if not abs(y.flat[k]) <= limit:
            bad = True
            break
    return bad


@nb.njit(**_NJIT)
def _fast_control(
    y,
    vm,
    yh,
    t,
    all_fire,
    nstep,
    slot,
    rho,
    bias,
    v_off,
    vL_off,
    n,
    M,
    C,
    trig,
    tp0,
    tp1,
    dwell,
    last_event,
    v_last,
    fire,
    s,
    distributed,
    broadcast,
    indptr,
    eidx,
    data,
    src,
    deg,
    kappa,
    bl,
    rate,
    smc,
    K,
    eta,
    sbl,
    CA,
    CAL,
    has_cal,
    CB,
    CBinv,
    adaptive,
    est_off,
    rho_min,
    u_held,
    lag_ring,
    lag,
    lag_uniform,
    has_delay,
    u_sat,
    sat_on,
    lo,
    hi,
    B,
    Bw,
    g_rho,
    g_f,
    g_d,
    anti_windup,
    adapt,
):
    """One step of the closed loop, from the measurement to ``B w`` and the rates.

    Returns the number of followers that fired.
    """
    R, N, m = s.shape
    nfire = 0
    tmp = np.empty(m)
    nu = np.empty(m)
    e = np.empty(n)
    H = lag_ring.shape[0]
    for r in range(R):
        # 2.-3. surface and trigger
        for i in range(N):
            for k in range(n):
                e[k] = vm[r, i, k] - yh[r, i, k]
            for k in range(m):
                acc = e[0] * C[k, 0]
                for j in range(1, n):
                    acc = acc + e[j] * C[k, j]
                s[r, i, k] = acc
            if all_fire:
                f = True
            elif trig == 0:  # periodic, between its instants
                f = False
            elif trig == 1:  # eq. 4
                f = _sumsq(s, r, i) >= tp0 * _sumsq(vm, r, i)
            else:  # Theorem 3
                d0 = v_last[r, i, 0] - vm[r, i, 0]
                acc = d0 * d0
                for j in range(1, n):
                    dj = v_last[r, i, j] - vm[r, i, j]
                    acc += dj * dj
                f = acc >= tp0 * _sumsq(vm, r, i) + tp1
            if f and dwell > 0 and not all_fire:
                f = (t - last_event[r, i]) >= dwell - 1e-12
            fire[r, i] = f
            if f:
                nfire += 1
                last_event[r, i] = t
                for k in range(n):
                    v_last[r, i, k] = vm[r, i, k]
                    broadcast[r, i, k] = yh[r, i, k]
        # 4. the estimator: z_i = deg_i yhat_i - sum_e w_e x_src(e) (CSR order)
        if distributed:
            for i in range(N):
                for k in range(n):
                    acc = 0.0
                    for jj in range(indptr[i], indptr[i + 1]):
                        sj = src[eidx[jj]]
                        x = broadcast[r, sj, k] if sj < N else y[r, vL_off + (sj - N) * n + k]
                        acc += data[jj] * x
                    z = deg[i, 0] * yh[r, i, k] - acc
                    rate[r, i, k] = -kappa * _sgn(z, bl)
        # 5.-6. control, delay, saturation, faults; adaptive rates
        for i in range(N):
            if fire[r, i]:
                if smc:
                    for k in range(m):
                        acc = s[r, i, 0] * K[k, 0]
                        for j in range(1, m):
                            acc = acc + s[r, i, j] * K[k, j]
                        a2 = vm[r, i, 0] * CA[k, 0]
                        for j in range(1, n):
                            a2 = a2 + vm[r, i, j] * CA[k, j]
                        v = -acc - eta * _sgn(s[r, i, k], sbl) - a2
                        if has_cal:
                            a3 = yh[r, i, 0] * CAL[k, 0]
                            for j in range(1, n):
                                a3 = a3 + yh[r, i, j] * CAL[k, j]
                            v = v + a3
                        else:
                            v = v + 0.0
                        nu[k] = v
                    if adaptive:
                        b0 = est_off + i * 3 * m
                        for k in range(m):
                            acc = y[r, b0 + m] * CB[k, 0]
                            for j in range(1, m):
                                acc = acc + y[r, b0 + m + j] * CB[k, j]
                            tmp[k] = acc
                        for k in range(m):
                            nu[k] = nu[k] - tmp[k] - y[r, b0 + 2 * m + k]
                    for k in range(m):
                        acc = nu[0] * CBinv[k, 0]
                        for j in range(1, m):
                            acc = acc + nu[j] * CBinv[k, j]
                        if adaptive:
                            # the estimate in force: projected onto [rho_min, 1]
                            acc = acc / _mn(_mx(y[r, est_off + i * 3 * m + k], rho_min), 1.0)
                        u_held[r, i, k] = acc
                else:
                    for k in range(m):
                        acc = s[r, i, 0] * K[k, 0]
                        for j in range(1, m):
                            acc = acc + s[r, i, j] * K[k, j]
                        tmp[k] = -acc
                    for k in range(m):
                        u_held[r, i, k] = tmp[k]
            for k in range(m):
                if has_delay:
                    lag_ring[slot, r, i, k] = u_held[r, i, k]
        for i in range(N):
            for k in range(m):
                if has_delay:
                    kk = nstep - lag[i]
                    if kk >= 0:
                        ud = lag_ring[kk % H, r, i, k]
                    elif lag_uniform:
                        ud = lag_ring[0, r, i, k] * 0.0
                    else:
                        ud = 0.0
                else:
                    ud = u_held[r, i, k]
                us = _mn(_mx(ud, lo[i, k]), hi[i, k]) if sat_on else ud
                u_sat[r, i, k] = us
                tmp[k] = rho[r, i, k] * us + bias[r, i, k]
                if adaptive:
                    b0 = est_off + i * 3 * m
                    acc = s[r, i, 0] * CB[0, k]
                    for j in range(1, m):
                        acc = acc + s[r, i, j] * CB[j, k]
                    rr = g_rho * us * acc
                    rh = y[r, b0 + k]
                    if ((rh <= rho_min) and (rr < 0)) or ((rh >= 1.0) and (rr > 0)):
                        rr = 0.0
                    r1 = g_f * acc
                    r2 = g_d * s[r, i, k]
                    if anti_windup and sat_on and ((ud > hi[i, k]) or (ud < lo[i, k])):
                        rr, r1, r2 = 0.0, 0.0, 0.0
                    adapt[r, i * 3 * m + k] = rr
                    adapt[r, i * 3 * m + m + k] = r1
                    adapt[r, i * 3 * m + 2 * m + k] = r2
            for k in range(n):
                acc = tmp[0] * B[k, 0]
                for j in range(1, m):
                    acc = acc + tmp[j] * B[k, j]
                Bw[r, i, k] = acc
    return nfire


@nb.njit(**_NJIT)
def _fast_rhs(y, out, n, N, M, A, Bw, zeta, has_zeta, AL, yh_off, rate, drift, est_off, adapt):
    """The right-hand side of the common configuration (the numpy ``rhs`` of ``_run``)."""
    R = y.shape[0]
    vL_off = N * n
    for r in range(R):
        for i in range(N):
            b = i * n
            for k in range(n):
                acc = y[r, b] * A[k, 0]
                for j in range(1, n):
                    acc = acc + y[r, b + j] * A[k, j]
                acc = acc + Bw[r, i, k]
                if has_zeta:  # zeta broadcast to (N, n)
                    acc = acc + zeta[i if zeta.shape[0] > 1 else 0, k if zeta.shape[1] > 1 else 0]
                out[r, b + k] = acc
        for i in range(M):
            b = vL_off + i * n
            for k in range(n):
                acc = y[r, b] * AL[k, 0]
                for j in range(1, n):
                    acc = acc + y[r, b + j] * AL[k, j]
                out[r, b + k] = acc
        if yh_off >= 0:
            for i in range(N):
                b = yh_off + i * n
                for k in range(n):
                    v = rate[r, i, k]
                    if drift:
                        acc = y[r, b] * AL[k, 0]
                        for j in range(1, n):
                            acc = acc + y[r, b + j] * AL[k, j]
                        v = v + acc
                    out[r, b + k] = v
        if est_off >= 0:
            for j in range(adapt.shape[1]):
                out[r, est_off + j] = adapt[r, j]
