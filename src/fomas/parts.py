"""The contracts of the closed loop's parts: laws, triggers, references, actuator stages.

A part is a frozen dataclass with a ``slot`` of the engine's step and compiled kernels
for that slot (module-level ``@fomas._jit.kernel`` functions, named in ``kernels``).
It

- ``check(ctx)``: refuses what does not fit the swarm (:class:`~fomas.errors.InputError`
  naming the field, the value and what is allowed);
- ``pack(ctx)``: its parameters (and work arrays) as one ``NamedTuple`` of numpy
  arrays, floats, ints and bools, which the kernels receive as ``p``;
- ``states(ctx)``: the internal states it integrates per follower (adaptive estimates,
  estimator states), each a :class:`StateSpec` with its size and fractional order;
- ``hook(ctx, p)`` (optional): a Python function ``hook(t, nstep)`` that refreshes ``p``
  in place before each step (a time profile, random draws, a time-varying lag), or
  None when nothing changes.

The engine (:mod:`fomas.sim`) composes the kernels of the chosen parts into one
compiled step (:mod:`fomas.sim.step`); nothing about a part is written in the engine.
A new law is one class with its kernels in one file, and one registry entry
(:mod:`fomas.registry`) or a ``fomas.laws`` entry point.

Kernel contracts (``p`` is the part's packed tuple; vectors are one follower's, 1-D
float64 arrays; shapes use ``n`` states, ``m`` inputs; times in seconds):

``law``
    ``control(p, t, i, x, out)``: the command ``u_i0`` into ``out`` (m,), for follower
    ``i`` at an event; ``x = (s, e, v, y_hat, z, est, r_L, s_delayed)``: surface (m,),
    error ``v - y_hat`` (n,), measured state (n,), reference (n,), disagreement with the
    neighbours' messages (n,), the law's own states (``n_states``,), the leaders' known
    input (k,), the surface ``tau`` ago (m,). Optional ``args(io, r, i, vm, yh, est,
    r_L)``: builds ``x`` instead (:func:`fomas.control.laws.law_args` is the default);
    the mpc law's appends the realization's index ``r``, to keep a memory per
    realization in its parameters.
    ``rates(p, x, est, out)``: the rates of its states (``n_states``,), every step;
    ``x = (s, u_sat, saturated)``: surface, saturated input, 1.0 where a channel was
    saturated.
``trigger``
    ``fire(p, t, nstep, s, v, v_last) -> bool``: does follower ``i`` fire (``v_last``:
    its state at its last event); ``gate(p, t, last_t) -> bool``: may it fire now
    (``last_t``: the time of its last event; a dwell time is a gate).
``reference``
    ``rate(p, z, out)``: the input of its states from the disagreement ``z`` (n,);
    ``rhs(p, y_i, rate_i, r_L, out)``: their derivative ``D^q`` (order of its states).
``delay``, ``saturation``, ``fault`` (the actuator, in this order)
    ``delay(p, r, i, nstep, u_in, out)``, ``saturation(p, i, u_in, out, saturated)``,
    ``fault(p, t, r, i, u_in, out)`` and ``fault_state(p, t, i, v, B_i, acc)`` (adds the
    state-dependent fault ``B_i Delta_i v`` to the plant's derivative ``acc``).
``links``
    ``links(p, r, nstep, t, sent, v_L, recv)``: what every edge delivers (E, n) from
    what the followers last broadcast (N, n) and the leaders' states (M, n).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

__all__ = ["Context", "Part", "StateSpec"]


@dataclass(frozen=True)
class StateSpec:
    """Internal states of a part: ``size`` per follower, integrated with order ``order``
    (``None``: the swarm's ``q``)."""

    name: str
    size: int
    order: float | None = 1.0


@dataclass(frozen=True)
class Context:
    """What a part may know of the swarm when it checks and packs itself.

    ``A`` (N or 1, n, n), ``B`` (N or 1, n, m): the followers' model; ``AL`` (M or 1, n,
    n), ``BL`` (n, k) or None: the leaders'; ``C`` (m, n): the surface (the law's, or the
    position states); ``rho``, ``bias`` (R, N, m): the drawn faults; ``edges`` (E, 3):
    the graph's ``(src, dst, weight)``; ``seeds``: the realizations' seed sequences;
    ``h`` (s), ``n_steps``, ``q``; ``law_surface``: whether ``C`` is the law's own.
    """

    N: int
    M: int
    n: int
    m: int
    R: int
    h: float
    n_steps: int
    q: float
    A: np.ndarray
    B: np.ndarray
    AL: np.ndarray
    BL: np.ndarray | None
    C: np.ndarray
    position_index: tuple[int, ...]
    rho: np.ndarray
    bias: np.ndarray
    edges: np.ndarray
    seeds: tuple[Any, ...] = ()
    solver: tuple = ("pece", "auto", "auto", 1e-12)  # the stepper: method, history, start, tol
    law_surface: bool = True  # C is the law's own (False: the position states)

    @classmethod
    def sizes(cls, N: int, M: int, n: int, m: int) -> Context:
        """A context of the sizes alone (to ask a part for its states before a run)."""
        z = np.zeros
        return cls(
            N,
            M,
            n,
            m,
            1,
            1.0,
            1,
            1.0,
            z((1, n, n)),
            z((1, n, m)),
            z((1, n, n)),
            None,
            z((m, n)),
            (),
            z((1, N, m)),
            z((1, N, m)),
            z((0, 3)),
        )

    @property
    def E(self) -> int:
        return int(self.edges.shape[0])

    @property
    def k(self) -> int:
        """Columns of the leaders' input matrix (0 without one)."""
        return 0 if self.BL is None else int(self.BL.shape[1])


class Part:
    """Base of the parts (see the module docstring); subclasses are frozen dataclasses."""

    #: The step slot the part fills: law, trigger, reference, delay, saturation, fault, links.
    slot: ClassVar[str] = ""
    #: Kernel of each of the slot's entries (see the module docstring).
    kernels: ClassVar[Mapping[str, Callable[..., Any]]] = {}

    def kernel_map(self) -> dict[str, Callable[..., Any]]:
        """The kernels this instance uses (``kernels``, unless a setting changes them)."""
        return dict(self.kernels)

    def check(self, ctx: Context) -> None:
        """Refuse what does not fit the swarm (an :class:`~fomas.errors.InputError`)."""

    def pack(self, ctx: Context) -> tuple:
        """The parameters the kernels receive, as a NamedTuple of arrays and scalars."""
        raise NotImplementedError

    def states(self, ctx: Context) -> tuple[StateSpec, ...]:
        """The internal states integrated per follower (none by default)."""
        return ()

    def hook(self, ctx: Context, p: tuple) -> Callable[[float, int], None] | None:
        """``hook(t, nstep)`` refreshing ``p`` in place before each step, or None."""
        return None
