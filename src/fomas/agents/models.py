"""Agent dynamics: linear fractional followers and leaders (paper eqs. 1-2).

Follower ``i``: ``D^q v_i = A_i v_i + B_i w_i + ...`` with ``w_i`` the input that
reaches the plant (after delay, saturation and faults, see :mod:`fomas.sim`). Leader
``j``: ``D^q v_Lj = A_L v_Lj (+ B_L r(t))``, with an optional known reference input
``r`` so that leaders can fly a mission. Matrices may be shared or given per agent
(a leading axis of length N, or M for leaders).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fomas._checks import finite_array
from fomas.agents.signals import Signal
from fomas.errors import InputError

__all__ = ["Leaders", "LinearAgents", "double_integrator", "linear", "longitudinal_vehicle"]


def _matrix(name: str, value: Any, rows: int | None = None, cols: int | None = None):
    arr = finite_array(name, value)
    if arr.ndim == 1 and cols == 1:
        arr = arr[:, None]
    if arr.ndim not in (2, 3):
        raise InputError(f"`{name}` must be a matrix (or one per agent), got shape {arr.shape}")
    r, c = arr.shape[-2:]
    if (rows is not None and r != rows) or (cols is not None and c != cols):
        want = f"({rows if rows is not None else '.'}, {cols if cols is not None else '.'})"
        raise InputError(f"`{name}` must have shape {want} (or one per agent), got {arr.shape}")
    return arr


def _control():
    """python-control, an optional dependency (``pip install 'fomas[control]'``)."""
    try:
        import control
    except ImportError:
        raise InputError(
            "python-control is not installed: `pip install 'fomas[control]'` (or `control`)"
        ) from None
    return control


@dataclass(frozen=True)
class LinearAgents:
    """Linear followers ``D^q v = A v + B w``; ``position_index`` lists the position states.

    ``w`` is the input that reaches the plant (after the delay, saturation and faults);
    the order ``q`` is the swarm's. ``A`` and ``B`` are stored as float arrays, ``B``
    always 2-d (or 3-d).

    Parameters
    ----------
    A : array_like
        ``(n, n)`` shared by the followers, or ``(N, n, n)`` one per follower.
    B : array_like
        ``(n, m)`` or ``(N, n, m)``; a 1-d ``(n,)`` array is one input column.
    position_index : tuple of int, default (0,)
        Which states are positions (measured by GPS, used for the convex hull):
        distinct indices in ``[0, n)``.
    name : str, default "linear"
        A label for reports.

    Raises
    ------
    InputError
        If a matrix is not finite, ``A`` is not square, ``B`` does not have ``n`` rows,
        or ``position_index`` is empty, repeats an index or leaves ``[0, n)``.

    See Also
    --------
    double_integrator, longitudinal_vehicle : Ready-made models.
    Leaders : The leaders' model.

    Examples
    --------
    >>> ag = LinearAgents([[0, 1], [-2, -0.5]], [0, 1])
    >>> ag.n, ag.m, ag.position_index
    (2, 1, (0,))
    >>> ag.B
    array([[0.],
           [1.]])
    """

    A: Any
    B: Any
    position_index: tuple[int, ...] = (0,)
    name: str = "linear"

    def __post_init__(self):
        A = _matrix("A", self.A)
        n = A.shape[-1]
        if A.shape[-2] != n:
            raise InputError(f"`A` must be square, got shape {A.shape}")
        B = finite_array("B", self.B)
        if B.ndim == 1:
            B = B[:, None]
        B = _matrix("B", B, rows=n)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        pos = tuple(int(i) for i in np.atleast_1d(self.position_index))
        if not pos or any(not 0 <= i < n for i in pos) or len(set(pos)) != len(pos):
            raise InputError(
                f"`position_index` must list distinct state indices in [0, {n}), got "
                f"{self.position_index!r}"
            )
        object.__setattr__(self, "position_index", pos)

    @property
    def n(self) -> int:
        """Number of states ``n`` per follower."""
        return int(self.A.shape[-1])

    @property
    def m(self) -> int:
        """Number of inputs ``m`` per follower."""
        return int(self.B.shape[-1])

    @classmethod
    def from_statespace(
        cls, sys: Any, position_index: Any = None, name: str | None = None
    ) -> LinearAgents:
        """Agents ``D^q v = A v + B w`` from a python-control ``StateSpace`` ``(A, B, C, D)``.

        ``A`` and ``B`` are taken as they are (the fractional order ``q`` is the
        scenario's; at ``q = 1`` this is the same system). Needs python-control
        (``pip install 'fomas[control]'``).

        Parameters
        ----------
        sys : control.StateSpace
            A continuous-time system (``dt`` 0 or None), shared by all followers.
        position_index : sequence of int or None, optional
            The position states. By default the states ``C`` reads, when every row of
            ``C`` is a unit vector and ``D = 0`` (a system whose outputs are its
            positions).
        name : str or None, optional
            A label for reports (default ``"statespace"``).

        Returns
        -------
        LinearAgents
            With the system's ``A`` and ``B``.

        Raises
        ------
        InputError
            If python-control is not installed, ``sys`` is not a continuous-time
            ``StateSpace``, or ``position_index`` is not given and the outputs are not
            positions.

        Examples
        --------
        >>> import control
        >>> ag = LinearAgents.from_statespace(control.ss([[0, 1], [-2, -0.5]], [[0], [1]],
        ...                                              [[1, 0]], [[0]]))
        >>> ag.n, ag.m, ag.position_index
        (2, 1, (0,))
        """
        ctl = _control()
        if not isinstance(sys, ctl.StateSpace):
            raise InputError(f"`sys` must be a python-control StateSpace, got {type(sys).__name__}")
        if sys.dt not in (0, None):
            raise InputError(
                f"`sys` must be a continuous-time system (dt = 0), got dt = {sys.dt!r}: "
                "fomas's agents are continuous-time Caputo systems"
            )
        A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
        if position_index is None:
            unit = C.size and np.all(np.isin(C, (0.0, 1.0))) and np.all(C.sum(axis=1) == 1.0)
            if not unit or np.any(D != 0):
                raise InputError(
                    "`position_index` is needed: the system's C does not read states one by "
                    f"one with D = 0 (C = {C.tolist()}), so its outputs are not positions"
                )
            position_index = tuple(int(k) for k in np.argmax(C, axis=1))
        return cls(A, B, tuple(np.atleast_1d(position_index)), name or "statespace")

    def to_statespace(self, agent: int = 0) -> Any:
        """Agent ``agent``'s model as a python-control ``StateSpace``.

        ``A``, ``B``, the positions as outputs (``C`` the rows of the identity at
        ``position_index``), ``D = 0``. It is the integer-order twin (python-control
        knows no ``q``). Needs python-control (``pip install 'fomas[control]'``).

        Parameters
        ----------
        agent : int, default 0
            The follower whose matrices are taken when ``A`` or ``B`` is given per
            follower (ignored for shared matrices).

        Returns
        -------
        control.StateSpace
            A continuous-time system with ``n`` states, ``m`` inputs and one output
            per position state.

        Raises
        ------
        InputError
            If python-control is not installed or ``agent`` is not a follower of the
            per-follower matrices.

        Examples
        --------
        >>> sys = double_integrator(2).to_statespace()
        >>> sys.nstates, sys.ninputs, sys.noutputs
        (4, 2, 2)
        """
        ctl = _control()
        pick = lambda M: M[agent] if M.ndim == 3 else M  # noqa: E731
        for M in (self.A, self.B):
            if M.ndim == 3 and not 0 <= agent < M.shape[0]:
                raise InputError(f"`agent` must be in [0, {M.shape[0] - 1}], got {agent}")
        C = np.eye(self.n)[list(self.position_index)]
        return ctl.ss(pick(self.A), pick(self.B), C, np.zeros((C.shape[0], self.m)))

    def check_count(self, N: int, what: str = "followers") -> None:
        """Refuse per-agent matrices whose count is not ``N``.

        Parameters
        ----------
        N : int
            Number of agents.
        what : str, default "followers"
            What the agents are, in the error message.

        Raises
        ------
        InputError
            If ``A`` or ``B`` is 3-d with a leading axis other than ``N``.

        Examples
        --------
        >>> LinearAgents([[[0.0]], [[1.0]]], [1.0]).check_count(3)
        Traceback (most recent call last):
        ...
        fomas.errors.InputError: `A` holds 2 per-agent matrices but there are 3 followers
        """
        for name, M in (("A", self.A), ("B", self.B)):
            if M.ndim == 3 and M.shape[0] != N:
                raise InputError(
                    f"`{name}` holds {M.shape[0]} per-agent matrices but there are {N} {what}"
                )


@dataclass(frozen=True)
class Leaders:
    """Leaders ``D^q v_L = A_L v_L + B_L r(t)`` (``r`` an optional known reference input).

    The leaders have the followers' ``n`` states (the convex hull is taken in the same
    space) and the swarm's order ``q``; with a ``reference`` they can fly a mission.

    Parameters
    ----------
    A : array_like
        ``A_L``: ``(n, n)`` shared by the leaders, or ``(M, n, n)`` one per leader.
    B : array_like or None, default None
        ``B_L``, ``(n, k)`` (a 1-d ``(n,)`` array is one column): how the reference
        enters. With a ``reference`` and no ``B``, the identity ``(n, n)``; without a
        ``reference``, the engine does not use it.
    reference : Signal or None, default None
        The leaders' known input ``r(t)`` (``t`` in s): one value or ``k`` values, the
        same for every leader.

    Raises
    ------
    InputError
        If a matrix is not finite, ``A`` is not square, ``B`` does not have ``n`` rows,
        or ``reference`` is not a :class:`~fomas.agents.signals.Signal`.

    Examples
    --------
    >>> Leaders([[0, 1], [-1, -0.2]]).n
    2
    >>> from fomas.agents import Constant
    >>> Leaders(np.zeros((2, 2)), reference=Constant([0.0, 1.0])).B
    array([[1., 0.],
           [0., 1.]])
    """

    A: Any
    B: Any = None
    reference: Signal | None = None

    def __post_init__(self):
        A = _matrix("A_L", self.A)
        n = A.shape[-1]
        if A.shape[-2] != n:
            raise InputError(f"`A_L` must be square, got shape {A.shape}")
        object.__setattr__(self, "A", A)
        if self.reference is not None:
            if not isinstance(self.reference, Signal):
                raise InputError(
                    f"`reference` must be a Signal, got {type(self.reference).__name__}"
                )
            B = np.eye(n) if self.B is None else finite_array("B_L", self.B)
            if B.ndim == 1:
                B = B[:, None]
            object.__setattr__(self, "B", _matrix("B_L", B, rows=n))
        elif self.B is not None:
            B = finite_array("B_L", self.B)
            object.__setattr__(self, "B", _matrix("B_L", B[:, None] if B.ndim == 1 else B, n))
        if self.B is not None and np.ndim(self.B) != 2:
            # the engine applies one B_L r(t) to every leader: a stack of them would be
            # reshaped across the leaders, silently
            raise InputError(
                f"`B_L` must be one (n, k) matrix shared by the leaders, got shape "
                f"{np.shape(self.B)}; one input matrix per leader is not supported"
            )

    @property
    def n(self) -> int:
        """Number of states ``n`` per leader."""
        return int(self.A.shape[-1])


def linear(A: Any, B: Any, position_index: tuple[int, ...] = (0,)) -> LinearAgents:
    """A linear model ``D^q v = A v + B u``.

    Parameters
    ----------
    A : array_like
        ``(n, n)``, or ``(N, n, n)`` one per follower.
    B : array_like
        ``(n, m)``, or ``(N, n, m)`` one per follower; a 1-d ``(n,)`` array is one
        input column.
    position_index : sequence of int, default (0,)
        The states that are positions (the hull is taken on them).

    Returns
    -------
    LinearAgents
        Named ``"linear"``.

    Raises
    ------
    InputError
        As :class:`LinearAgents`.

    Examples
    --------
    >>> linear([[0.0, 1.0], [-2.0, -0.5]], [0.0, 1.0]).n
    2
    """
    return LinearAgents(A, B, tuple(int(i) for i in position_index))


def double_integrator(dim: int = 3, damping: float = 0.0) -> LinearAgents:
    """Per-axis fractional double integrator: states ``(p_1..p_d, v_1..v_d)``, inputs ``a``.

    ``D^q p = v``, ``D^q v = -damping v + u``, one input (an acceleration) per axis.

    Parameters
    ----------
    dim : {1, 2, 3}, default 3
        Number of axes ``d``.
    damping : float, default 0.0
        Velocity damping coefficient (1/s at ``q = 1``).

    Returns
    -------
    LinearAgents
        ``n = 2 d`` states, ``m = d`` inputs, positions ``(0, ..., d - 1)``, named
        ``"double-integrator-<d>d"``.

    Raises
    ------
    InputError
        If ``dim`` is not 1, 2 or 3.

    Examples
    --------
    >>> ag = double_integrator(3)
    >>> ag.n, ag.m, ag.position_index
    (6, 3, (0, 1, 2))
    """
    if dim not in (1, 2, 3):
        raise InputError(f"`dim` must be 1, 2 or 3, got {dim!r}")
    A = np.zeros((2 * dim, 2 * dim))
    A[:dim, dim:] = np.eye(dim)
    A[dim:, dim:] = -float(damping) * np.eye(dim)
    B = np.zeros((2 * dim, dim))
    B[dim:] = np.eye(dim)
    return LinearAgents(A, B, position_index=tuple(range(dim)), name=f"double-integrator-{dim}d")


def longitudinal_vehicle(tau_engine: float = 0.5) -> LinearAgents:
    """Platoon vehicle: position, speed, acceleration; ``tau_a' = -a + u`` (engine lag).

    States ``(p, v, a)``: ``D^q p = v``, ``D^q v = a``, ``D^q a = (u - a) / tau_engine``;
    one input ``u``, the commanded acceleration.

    Parameters
    ----------
    tau_engine : float, default 0.5
        Engine time constant (s), ``> 0``.

    Returns
    -------
    LinearAgents
        ``n = 3`` states, ``m = 1`` input, position state 0, named
        ``"longitudinal-vehicle"``.

    Raises
    ------
    InputError
        If ``tau_engine`` is not ``> 0``.

    Examples
    --------
    >>> veh = longitudinal_vehicle(0.25)
    >>> veh.A
    array([[ 0.,  1.,  0.],
           [ 0.,  0.,  1.],
           [ 0.,  0., -4.]])
    >>> veh.B.ravel().tolist(), veh.position_index
    ([0.0, 0.0, 4.0], (0,))
    """
    if not tau_engine > 0:
        raise InputError(f"`tau_engine` must be > 0, got {tau_engine!r}")
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0 / tau_engine]])
    B = np.array([[0.0], [0.0], [1.0 / tau_engine]])
    return LinearAgents(A, B, position_index=(0,), name="longitudinal-vehicle")
