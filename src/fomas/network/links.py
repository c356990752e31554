"""What happens on the links: packet loss, false-data injection and per-link delay (SPEC §2).

A link carries the value its source last broadcast (followers broadcast at their
events, leaders every step). A lost packet leaves the receiver with the last value it
got; a false-data attack adds ``value`` to what chosen links deliver from ``onset``;
a link delay of ``k`` steps delivers what was sent ``k`` steps earlier.

:class:`LinkModel` is a :class:`fomas.parts.Part` of slot ``"links"``: its kernel
computes what every edge delivers at a step, for one realization. Packet losses are
drawn from each realization's own stream.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np

from fomas._checks import finite_array, fits
from fomas._jit import kernel
from fomas.errors import InputError
from fomas.parts import Context, Part

__all__ = ["FalseData", "LinkModel"]


@dataclass(frozen=True)
class FalseData:
    """Add ``value`` (one number or one per state) to what ``links`` deliver from ``onset``.

    One false-data injection attack, given to :class:`LinkModel` (``false_data``).
    Several attacks on the same link add up.

    Parameters
    ----------
    links : sequence of (int, int), default ()
        The attacked edges, as ``(src, dst)`` node pairs of the topology (followers
        ``0..N-1``, leaders ``N..N+M-1``); :meth:`LinkModel.check` refuses pairs that
        are not edges.
    value : float or array_like, default 0.0
        What is added to the delivered state, in the units of the states: one number
        or one per state ``(n,)``.
    onset : float, default 0.0
        Start of the attack (s, >= 0).

    Raises
    ------
    InputError
        If ``value`` is not finite or ``onset`` is negative.

    Examples
    --------
    >>> fd = FalseData(links=[(2, 0)], value=[0.5, 0.0], onset=1.0)
    >>> fd.links, fd.value
    (((2, 0),), array([0.5, 0. ]))
    """

    links: tuple[tuple[int, int], ...] = ()
    value: Any = 0.0
    onset: float = 0.0

    def __post_init__(self):
        links = tuple((int(a), int(b)) for a, b in self.links)
        object.__setattr__(self, "links", links)
        object.__setattr__(self, "value", finite_array("value", self.value))
        if not (np.isfinite(float(self.onset)) and float(self.onset) >= 0):
            raise InputError(
                f"`false_data.onset` must be a finite time >= 0 (s), got {self.onset!r}"
            )


class LinkParams(NamedTuple):
    src: np.ndarray  # (E,) source node of each edge (followers 0..N-1, then leaders)
    lag: np.ndarray  # (E,) steps of link delay
    ring: np.ndarray  # (H, R, N + M, n): what every node sent, the last H steps
    onset: np.ndarray  # (F,) s, of each false-data attack
    value: np.ndarray  # (F, E, n): what each attack adds to each edge
    has_loss: bool
    thr: np.ndarray  # (E,): a packet is lost where the step's draw is below
    draws: np.ndarray  # (R, E): this step's standard normal draws
    prev: np.ndarray  # (R, E, n): what each edge delivered last step


@kernel
def links_stage(p, r, nstep, t, sent, vl, recv):
    """What every edge delivers: the delayed message, plus false data, or (lost) the last."""
    H = p.ring.shape[0]
    N = sent.shape[0]
    slot = nstep % H
    for j in range(N):
        for k in range(sent.shape[1]):
            p.ring[slot, r, j, k] = sent[j, k]
    for j in range(vl.shape[0]):
        for k in range(vl.shape[1]):
            p.ring[slot, r, N + j, k] = vl[j, k]
    for e in range(p.src.shape[0]):
        kk = nstep - p.lag[e]
        lost = p.has_loss and nstep > 0 and p.draws[r, e] < p.thr[e]
        for k in range(recv.shape[1]):
            v = p.ring[kk % H, r, p.src[e], k] if kk >= 0 else 0.0
            for f in range(p.onset.shape[0]):
                if t >= p.onset[f]:
                    v = v + p.value[f, e, k]
            if lost:
                v = p.prev[r, e, k]
            recv[e, k] = v
            p.prev[r, e, k] = v


@dataclass(frozen=True)
class LinkModel(Part):
    """Packet loss probability, false-data attacks and delay (in seconds) of the links.

    At every step each edge delivers what its source was broadcasting ``lag`` steps
    earlier (a follower's last broadcast, a leader's state; zero before the run
    reaches that far back), plus every false-data attack in force;
    a lost packet instead leaves the receiver with what the edge delivered the step
    before (no loss at step 0). Per-edge values follow the order of
    :attr:`fomas.network.topology.Topology.edges`. The default model is ideal links.

    Parameters
    ----------
    packet_loss : float or array_like, default 0.0
        Probability in [0, 1) that an edge's packet is lost at a step: one number or
        one per edge ``(E,)``.
    false_data : tuple of FalseData, default ()
        False-data injection attacks.
    delay : float or array_like, default 0.0
        Link delay (s, >= 0), one number or one per edge ``(E,)``; a run rounds it up
        to whole steps, ``ceil(delay / h)``, at most ``n_steps``.

    Raises
    ------
    InputError
        If ``packet_loss`` is not in [0, 1), ``delay`` is negative, or a value is not
        finite.

    Examples
    --------
    >>> LinkModel(packet_loss=0.1, delay=0.02).active
    True
    >>> LinkModel().active, LinkModel(false_data=(FalseData([(2, 0)], 0.5),)).active
    (False, True)
    """

    packet_loss: Any = 0.0
    false_data: tuple[FalseData, ...] = field(default_factory=tuple)
    delay: Any = 0.0
    slot: ClassVar[str] = "links"
    kernels: ClassVar = {"links": links_stage}

    def __post_init__(self):
        p = finite_array("packet_loss", self.packet_loss)
        if np.any(p < 0) or np.any(p >= 1):
            raise InputError(
                f"`packet_loss` must be a probability in [0, 1), got {self.packet_loss!r}"
            )
        d = finite_array("delay", self.delay)
        if np.any(d < 0):
            raise InputError(f"`links.delay` must be >= 0 seconds, got {self.delay!r}")
        object.__setattr__(self, "packet_loss", p)
        object.__setattr__(self, "delay", d)
        object.__setattr__(self, "false_data", tuple(self.false_data))

    @property
    def active(self) -> bool:
        """Whether the links change anything (a loss, an attack or a delay).

        :meth:`fomas.swarm.Swarm.parts` leaves an inactive model out.
        """
        return bool(np.any(self.packet_loss > 0) or self.false_data or np.any(self.delay > 0))

    def check(self, ctx: Context) -> None:
        """Refuse values that do not fit the graph and the states.

        Parameters
        ----------
        ctx : Context
            The swarm's context: its ``edges`` (``E`` of them) and ``n`` states.

        Raises
        ------
        InputError
            If ``packet_loss`` or ``delay`` does not broadcast to ``(E,)``, a
            false-data ``value`` does not broadcast to ``(n,)``, or a false-data link
            is not an edge of the topology.
        """
        E, n = ctx.E, ctx.n
        for name, v in (("links.packet_loss", self.packet_loss), ("links.delay", self.delay)):
            fits(name, v, (E,), f"one value or one per edge ({E})")
        for fd in self.false_data:
            fits("false_data.value", fd.value, (n,), f"one value or one per state (n = {n})")
        edges = {(int(a), int(b)) for a, b, _ in ctx.edges}
        for fd in self.false_data:
            bad = [lk for lk in fd.links if lk not in edges]
            if bad:
                raise InputError(f"`false_data.links` {bad} are not edges of the topology")

    def pack(self, ctx: Context) -> LinkParams:
        """The kernel's parameters and work arrays.

        Parameters
        ----------
        ctx : Context
            The run's context: ``R`` realizations, ``N`` followers, ``M`` leaders,
            ``n`` states, its ``edges``, the step ``h`` (s) and ``n_steps``.

        Returns
        -------
        LinkParams
            Each edge's source node and lag (steps), a ring of what every node sent
            over the last ``max lag + 1`` steps ``(H, R, N + M, n)``, the attacks'
            onsets ``(F,)`` and per-edge values ``(F, E, n)``, the loss thresholds
            ``(E,)`` (a packet is lost when its standard normal draw falls below
            ``ndtri(packet_loss)``) and the work arrays of the draws ``(R, E)`` and of
            the last delivered values ``(R, E, n)``.
        """
        E, n, R = ctx.E, ctx.n, ctx.R
        src = ctx.edges[:, 0].astype(np.int64)
        d = np.broadcast_to(self.delay, (E,))
        # as for the input delay: the newest message sent at or before t - d
        lag = np.minimum(np.ceil(d / ctx.h - 1e-9), ctx.n_steps).astype(np.int64)
        index = {(int(a), int(b)): k for k, (a, b, _) in enumerate(ctx.edges)}
        value = np.zeros((len(self.false_data), E, n))
        for f, fd in enumerate(self.false_data):
            mask = np.zeros((E, 1))
            for a, b in fd.links:
                mask[index[(a, b)]] = 1.0
            value[f] = mask * np.broadcast_to(fd.value, (n,))
        p = np.broadcast_to(self.packet_loss, (E,))
        if np.all((p == 0.0) | (p == 1.0)):  # ndtri's values there, without scipy.special
            thr = np.where(p == 0.0, -np.inf, np.inf)
        else:
            with np.errstate(divide="ignore"):
                from scipy.special import ndtri

                thr = ndtri(p)  # P(xi < thr) = p for a standard normal xi
        return LinkParams(
            src=src,
            lag=lag,
            ring=np.zeros((int(lag.max(initial=0)) + 1, R, ctx.N + ctx.M, n)),
            onset=np.array([float(fd.onset) for fd in self.false_data]),
            value=value,
            has_loss=bool(np.any(p > 0)),
            thr=np.ascontiguousarray(thr, dtype=float),
            draws=np.zeros((R, E)),
            prev=np.zeros((R, E, n)),
        )

    def hook(self, ctx: Context, p: LinkParams):
        """The per-step packet-loss draws, with packet loss.

        Parameters
        ----------
        ctx : Context
            The run's context: ``R`` realizations, ``E`` edges and the realizations'
            ``seeds``.
        p : LinkParams
            The parameters :meth:`pack` returned; the hook writes into ``p.draws``.

        Returns
        -------
        callable or None
            ``at(t, nstep)``, which draws one standard normal number per realization
            and edge at every step after the first, from each realization's stream 3;
            None without packet loss.
        """
        if not p.has_loss:
            return None
        from fomas.fractional.noise import BrownianIncrements
        from fomas.seeds import stream

        draw = BrownianIncrements([stream(ss, 3) for ss in ctx.seeds], (ctx.R, ctx.E))

        def at(t: float, nstep: int) -> None:
            if nstep > 0:
                p.draws[...] = draw.next().reshape(ctx.R, ctx.E)

        def table(c0: int, c1: int) -> np.ndarray:
            # what ``at`` writes at steps c0 .. c1 - 1, the same draws in the same order
            rows = np.empty((c1 - c0, p.draws.size))
            first = 1 if c0 == 0 else 0
            rows[:first] = p.draws.reshape(1, -1)
            if c1 - c0 > first:
                rows[first:] = draw.take(c1 - c0 - first)
            return rows

        at.target, at.table = p.draws, table
        return at
