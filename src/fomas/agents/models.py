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

    Parameters
    ----------
    A
        ``(n, n)`` or ``(N, n, n)`` per follower.
    B
        ``(n, m)`` or ``(N, n, m)``; a 1-d array is one input column.
    position_index
        Which states are positions (measured by GPS, used for the convex hull).
    name
        A label for reports.

    Examples
    --------
    >>> ag = LinearAgents([[0, 1], [-2, -0.5]], [0, 1])
    >>> ag.n, ag.m, ag.position_index
    (2, 1, (0,))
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
        return int(self.A.shape[-1])

    @property
    def m(self) -> int:
        return int(self.B.shape[-1])

    @classmethod
    def from_statespace(
        cls, sys: Any, position_index: Any = None, name: str | None = None
    ) -> LinearAgents:
        """Agents ``D^q v = A v + B w`` from a python-control ``StateSpace`` ``(A, B, C, D)``.

        ``A`` and ``B`` are taken as they are (the fractional order ``q`` is the
        scenario's; at ``q = 1`` this is the same system). ``position_index``: the
        position states; by default the states ``C`` reads, when every row of ``C`` is a
        unit vector and ``D = 0`` (a system whose outputs are its positions).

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
        """Agent ``agent``'s model as a python-control ``StateSpace``: ``A``, ``B``, the
        positions as outputs (``C`` the rows of the identity at ``position_index``),
        ``D = 0``. It is the integer-order twin (python-control knows no ``q``).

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
        for name, M in (("A", self.A), ("B", self.B)):
            if M.ndim == 3 and M.shape[0] != N:
                raise InputError(
                    f"`{name}` holds {M.shape[0]} per-agent matrices but there are {N} {what}"
                )


@dataclass(frozen=True)
class Leaders:
    """Leaders ``D^q v_L = A_L v_L + B_L r(t)`` (``r`` an optional known reference input).

    Examples
    --------
    >>> Leaders([[0, 1], [-1, -0.2]]).n
    2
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

    @property
    def n(self) -> int:
        return int(self.A.shape[-1])


def linear(A: Any, B: Any, position_index: tuple[int, ...] = (0,)) -> LinearAgents:
    """A linear model ``D^q v = A v + B u`` (``A`` (n, n), ``B`` (n, m), or one per agent);
    ``position_index``: the states that are positions (the hull is taken on them).

    Examples
    --------
    >>> linear([[0.0, 1.0], [-2.0, -0.5]], [0.0, 1.0]).n
    2
    """
    return LinearAgents(A, B, tuple(int(i) for i in position_index))


def double_integrator(dim: int = 3, damping: float = 0.0) -> LinearAgents:
    """Per-axis fractional double integrator: states ``(p_1..p_d, v_1..v_d)``, inputs ``a``.

    ``D^q p = v``, ``D^q v = -damping v + u``.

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

    Examples
    --------
    >>> longitudinal_vehicle().A.shape
    (3, 3)
    """
    if not tau_engine > 0:
        raise InputError(f"`tau_engine` must be > 0, got {tau_engine!r}")
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0 / tau_engine]])
    B = np.array([[0.0], [0.0], [1.0 / tau_engine]])
    return LinearAgents(A, B, position_index=(0,), name="longitudinal-vehicle")
