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
    """Internal states of a part, declared by :meth:`Part.states`.

    The engine lays the states of the reference and of the law after the followers' and
    leaders' states, ``size`` per follower, and integrates them with the fractional
    order ``order``.

    Parameters
    ----------
    name : str
        The states' name in the engine's layout (the built-in parts use ``"yhat"``, the
        reference estimates, and ``"est"``, the law's own states).
    size : int
        Number of states per follower.
    order : float or None, default 1.0
        Their fractional order in (0, 1]; ``None``: the swarm's order ``q``.

    Examples
    --------
    >>> from fomas.parts import StateSpec
    >>> spec = StateSpec("est", 3)
    >>> spec.size, spec.order
    (3, 1.0)
    >>> StateSpec("yhat", 2, None).order is None
    True
    """

    name: str
    size: int
    order: float | None = 1.0


@dataclass(frozen=True)
class Context:
    """What a part may know of the swarm when it checks and packs itself.

    The engine builds one context per run (:meth:`fomas.swarm.Swarm.context`) and hands
    it to every part's :meth:`Part.check`, :meth:`Part.pack`, :meth:`Part.states` and
    :meth:`Part.hook`. A leading axis of size 1 in ``A``, ``B`` or ``AL`` means one
    matrix shared by every agent.

    Parameters
    ----------
    N : int
        Number of followers.
    M : int
        Number of leaders.
    n : int
        Number of states per agent.
    m : int
        Number of inputs per follower.
    R : int
        Number of realizations run together.
    h : float
        The step, in seconds.
    n_steps : int
        Number of steps of the run.
    q : float
        The swarm's fractional order, in (0, 1].
    A : numpy.ndarray
        The followers' state matrices, shape ``(N, n, n)`` or ``(1, n, n)``.
    B : numpy.ndarray
        The followers' input matrices, shape ``(N, n, m)`` or ``(1, n, m)``.
    AL : numpy.ndarray
        The leaders' state matrices, shape ``(M, n, n)`` or ``(1, n, n)``.
    BL : numpy.ndarray or None
        The leaders' input matrix ``(n, k)`` for their known reference input, or None
        when the leaders have none.
    C : numpy.ndarray
        The surface ``s = C e``, shape ``(m, n)``: the law's own (``law_surface``
        True), else the matrix selecting the position states.
    position_index : tuple of int
        Indices of the position states among the ``n`` states.
    rho : numpy.ndarray
        The drawn actuator effectiveness, shape ``(R, N, m)``.
    bias : numpy.ndarray
        The drawn actuator bias, shape ``(R, N, m)``.
    edges : numpy.ndarray
        The graph's edges ``(src, dst, weight)``, shape ``(E, 3)`` (floats; followers are
        nodes ``0 .. N - 1``, leaders ``N .. N + M - 1``).
    seeds : tuple, default ()
        The realizations' seed sequences (:class:`numpy.random.SeedSequence`), one per
        realization.
    solver : tuple, default ("pece", "auto", "auto", 1e-12)
        The stepper's settings ``(method, history, start, tol)``.
    law_surface : bool, default True
        Whether ``C`` is the law's own surface (False: the position states).

    Examples
    --------
    >>> from fomas.parts import Context
    >>> ctx = Context.sizes(N=3, M=2, n=2, m=1)
    >>> ctx.N, ctx.M, ctx.n, ctx.m, ctx.R
    (3, 2, 2, 1, 1)
    >>> ctx.A.shape, ctx.B.shape, ctx.rho.shape
    ((1, 2, 2), (1, 2, 1), (1, 3, 1))
    >>> ctx.E, ctx.k
    (0, 0)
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
        """A context of the sizes alone (to ask a part for its states before a run).

        Every matrix is zero (one shared model), with one realization, ``h = 1`` s,
        one step, ``q = 1``, no edges and no leaders' input matrix: enough for
        :meth:`Part.states`; a part's :meth:`Part.check` may refuse its zero model.

        Parameters
        ----------
        N : int
            Number of followers.
        M : int
            Number of leaders.
        n : int
            Number of states per agent.
        m : int
            Number of inputs per follower.

        Returns
        -------
        Context
            The context of those sizes.

        Examples
        --------
        >>> from fomas.control import ReferenceEstimator
        >>> from fomas.parts import Context
        >>> ReferenceEstimator().states(Context.sizes(N=4, M=2, n=2, m=1))
        (StateSpec(name='yhat', size=2, order=1.0),)
        """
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
        """Number of edges of the graph (rows of ``edges``)."""
        return int(self.edges.shape[0])

    @property
    def k(self) -> int:
        """Columns of the leaders' input matrix (0 without one)."""
        return 0 if self.BL is None else int(self.BL.shape[1])


class Part:
    """Base of the parts of the closed loop (see the module docstring).

    Subclasses are frozen dataclasses whose fields are their settings. A subclass sets
    the class attributes ``slot`` (the step slot it fills: ``"law"``, ``"trigger"``,
    ``"reference"``, ``"delay"``, ``"saturation"``, ``"fault"`` or ``"links"``) and
    ``kernels`` (the compiled kernel of each of the slot's entries, module-level
    ``@fomas._jit.kernel`` functions), and implements :meth:`pack`; :meth:`check`,
    :meth:`states` and :meth:`hook` have defaults that do nothing.

    Examples
    --------
    >>> from fomas.control import PlainLaw
    >>> from fomas.parts import Context, Part
    >>> law = PlainLaw(K=2.0)
    >>> isinstance(law, Part), law.slot
    (True, 'law')
    >>> sorted(law.kernel_map())
    ['control', 'rates']
    >>> ctx = Context.sizes(N=2, M=1, n=2, m=1)
    >>> law.states(ctx), law.hook(ctx, law.pack(ctx))
    ((), None)
    """

    #: The step slot the part fills: law, trigger, reference, delay, saturation, fault, links.
    slot: ClassVar[str] = ""
    #: Kernel of each of the slot's entries (see the module docstring).
    kernels: ClassVar[Mapping[str, Callable[..., Any]]] = {}

    def kernel_map(self) -> dict[str, Callable[..., Any]]:
        """The kernels this instance uses (``kernels``, unless a setting changes them).

        Returns
        -------
        dict of str to callable
            The compiled kernel of each of the slot's entries (for a law ``"control"``,
            ``"rates"`` and optionally ``"args"``; see the module docstring).
        """
        return dict(self.kernels)

    def check(self, ctx: Context) -> None:
        """Refuse what does not fit the swarm (the default accepts everything).

        Parameters
        ----------
        ctx : Context
            The swarm's sizes, models and draws.

        Raises
        ------
        fomas.errors.InputError
            In a subclass, naming the field, the value and what is allowed.
        """

    def pack(self, ctx: Context) -> tuple:
        """The parameters the kernels receive, as a NamedTuple of arrays and scalars.

        Parameters
        ----------
        ctx : Context
            The swarm's sizes, models and draws.

        Returns
        -------
        tuple
            A ``NamedTuple`` of numpy arrays, floats, ints and bools (the kernels'
            ``p``); the work arrays the kernels write into are part of it.

        Raises
        ------
        NotImplementedError
            In the base class: every part packs its own parameters.
        """
        raise NotImplementedError

    def states(self, ctx: Context) -> tuple[StateSpec, ...]:
        """The internal states integrated per follower (none by default).

        Parameters
        ----------
        ctx : Context
            The swarm's sizes, models and draws.

        Returns
        -------
        tuple of StateSpec
            The part's own states, each with its size per follower and its order.
        """
        return ()

    def hook(self, ctx: Context, p: tuple) -> Callable[[float, int], None] | None:
        """``hook(t, nstep)`` refreshing ``p`` in place before each step, or None.

        Parameters
        ----------
        ctx : Context
            The swarm's sizes, models and draws.
        p : tuple
            The part's packed parameters (what :meth:`pack` returned), which the hook
            may update in place.

        Returns
        -------
        callable or None
            A function ``hook(t, nstep)`` (``t`` the time in seconds, ``nstep`` the
            step's index) the engine calls before each step, or None (the default)
            when nothing changes during a run. A hook may also carry ``target`` (the
            float64 array of ``p`` it writes) and ``table(c0, c1)`` (what it would
            write at steps ``c0 .. c1 - 1``, one row each, the same numbers in the
            same order): then the engine runs the loop in compiled blocks
            (:mod:`fomas.sim.blocks`), which a hook without them keeps step by step.
        """
        return None
