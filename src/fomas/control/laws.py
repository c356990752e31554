r"""Control laws (SPEC §4): what a follower commands from its measured error.

Every law sees, per follower, the measured state ``v``, the reference estimate
``y_hat``, the error ``e = v - y_hat`` and the surface ``s = C e``, and returns the
command ``u_i0`` (before delay, saturation and faults, the actuator stages that wrap
it). Each law is a :class:`fomas.parts.Part` of slot ``"law"``: its kernels compute
one follower's command (see :mod:`fomas.parts` for the contract).

* :class:`PlainLaw`: ``u = -K s`` (the paper's examples).
* :class:`~fomas.control.sliding_mode.SlidingModeLaw`: the fault-tolerant law of eq. 9
  with its adaptive estimates.
* :class:`SaturatedLinearLaw`: Theorem 2's ``u = sat(-K e)`` (the bound is part of the law).
* :class:`~fomas.control.protocol.LinearProtocol`: the classical containment protocol
  on received neighbour states.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from fomas._checks import finite_array
from fomas._jit import kernel, mn, mx, row_dot
from fomas.errors import InputError
from fomas.parts import Context, Part

__all__ = ["PlainLaw", "SaturatedLinearLaw", "gain_matrix", "surface_matrix"]


def surface_matrix(C: Any, n: int, m: int) -> np.ndarray:
    """A sliding surface ``C`` (of ``s = C e``) as an ``(m, n)`` matrix, checked.

    Parameters
    ----------
    C : array_like
        The surface: an ``(m, n)`` matrix, or ``n`` numbers (one row, when ``m = 1``).
    n : int
        Number of states per agent.
    m : int
        Number of inputs per follower.

    Returns
    -------
    numpy.ndarray
        ``C`` as a float array of shape ``(m, n)``.

    Raises
    ------
    fomas.errors.InputError
        When ``C`` is not an array of finite numbers, or not of shape ``(m, n)``.

    Examples
    --------
    >>> from fomas.control.laws import surface_matrix
    >>> surface_matrix([1.0, 0.5], n=2, m=1)
    array([[1. , 0.5]])
    >>> surface_matrix([1.0, 0.5, 0.0], n=2, m=1)
    Traceback (most recent call last):
    ...
    fomas.errors.InputError: `C` must have shape (m, n) = (1, 2), got (1, 3)
    """
    C = finite_array("C", C)
    if C.ndim == 1:
        C = C[None, :]
    if C.shape != (m, n):
        raise InputError(f"`C` must have shape (m, n) = ({m}, {n}), got {C.shape}")
    return C


def gain_matrix(name: str, K: Any, m: int) -> np.ndarray:
    """A gain on the surface as an ``(m, m)`` matrix, checked.

    Parameters
    ----------
    name : str
        The gain's name, used in the error message.
    K : array_like
        A number (times the identity), ``m`` numbers (the diagonal) or an ``(m, m)``
        matrix.
    m : int
        Number of inputs per follower.

    Returns
    -------
    numpy.ndarray
        The gain, a float array of shape ``(m, m)``.

    Raises
    ------
    fomas.errors.InputError
        When ``K`` is not an array of finite numbers, or of none of the three forms.

    Examples
    --------
    >>> from fomas.control.laws import gain_matrix
    >>> gain_matrix("K", 2.0, 2)
    array([[2., 0.],
           [0., 2.]])
    >>> gain_matrix("K", [1.0, 3.0], 2)
    array([[1., 0.],
           [0., 3.]])
    """
    K = finite_array(name, K)
    if K.ndim == 0:
        return K * np.eye(m)
    if K.ndim == 1 and K.size == m:
        return np.diag(K)
    if K.shape != (m, m):
        raise InputError(f"`{name}` must be a number, {m} numbers or an ({m}, {m}) matrix")
    return K


def state_gain(K: Any, n: int, m: int) -> np.ndarray:
    """A gain on the state (or the disagreement) as an ``(m, n)`` matrix, checked."""
    K = finite_array("K", K)
    if K.shape != (m, n):
        raise InputError(f"`K` must have shape (m, n) = ({m}, {n}), got {K.shape}")
    return K


@kernel
def law_args(io, r, i, vm, yh, est, lin):
    """The law's ``x`` for follower ``i`` of realization ``r`` (after ``io.e`` is set):
    ``(s, e, v, y_hat, z, est, r_L, s_delayed)`` (see :mod:`fomas.parts`). A law whose
    kernels include ``"args"`` builds its own (the mpc law appends ``r``)."""
    return (io.s[r, i], io.e, vm[r, i], yh[r, i], io.z[r, i], est, lin, io.sdel[r, i])


@kernel
def no_rates(p, x, est, out):
    """A law without states of its own: nothing to integrate."""


class Law(Part):
    """Base of the laws: slot ``"law"``; :meth:`surface` is the ``C`` of ``s = C e``
    (None: the position states); ``needs_z``: the law uses the disagreement with the
    neighbours' messages; ``needs_delayed_s``: the surface ``tau`` ago."""

    slot: ClassVar[str] = "law"
    needs_z: ClassVar[bool] = False

    @property
    def needs_delayed_s(self) -> bool:
        """Whether the law reads the surface ``tau`` ago (False by default)."""
        return False

    def surface(self, n: int, m: int) -> np.ndarray | None:
        """The law's surface ``C`` of ``s = C e``, or None (the position states).

        Parameters
        ----------
        n : int
            Number of states per agent.
        m : int
            Number of inputs per follower.

        Returns
        -------
        numpy.ndarray or None
            The ``(m, n)`` surface; None (the default) lets the engine use the matrix
            selecting the position states.
        """
        return None

    def initial(self, ctx: Context) -> np.ndarray:
        """The law's own states at t = 0, per follower (zeros by default).

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        numpy.ndarray
            Shape ``(n_states,)``, ``n_states`` the total size of :meth:`states`; the
            same for every follower and realization.
        """
        return np.zeros(sum(s.size for s in self.states(ctx)))

    def estimates(self, states: np.ndarray) -> np.ndarray | None:
        """The recorded states as the results' ``rho_hat``, ``f_hat``, ``d_hat``.

        Parameters
        ----------
        states : numpy.ndarray
            The law's recorded states, shape ``(T, R, N, n_states)`` (``T`` saved
            times).

        Returns
        -------
        numpy.ndarray or None
            Shape ``(T, R, N, 3, m)``, or None (the default: a law without estimates).
        """
        return None


class PlainParams(NamedTuple):
    K: np.ndarray  # (m, m)


@kernel
def plain_control(p, t, i, x, out):
    """``u = -K s``."""
    for k in range(out.shape[0]):
        out[k] = -row_dot(x[0], p.K, k)


@dataclass(frozen=True)
class PlainLaw(Law):
    """The plain surface feedback ``u = -K s``, ``s = C e`` (the paper's examples).

    It has no states of its own. The command is computed at each follower's events
    and held between them.

    Parameters
    ----------
    K : float or array_like, default 1.0
        The gain: a number (times the identity), ``m`` numbers (a diagonal) or an
        ``(m, m)`` matrix.
    C : array_like, default (1.0, 0.0)
        The surface, ``(m, n)`` (``n`` numbers when ``m = 1``).
    name : str, default "plain"
        The law's name in results and tables.

    See Also
    --------
    fomas.control.sliding_mode.SlidingModeLaw : The fault-tolerant law on the same surface.

    Examples
    --------
    >>> from fomas.control import PlainLaw
    >>> from fomas.parts import Context
    >>> law = PlainLaw(K=2.5, C=[1, 0])
    >>> law.name
    'plain'
    >>> law.surface(n=2, m=1)
    array([[1., 0.]])
    >>> law.pack(Context.sizes(N=2, M=1, n=2, m=1)).K
    array([[2.5]])
    """

    K: Any = 1.0
    C: Any = (1.0, 0.0)
    name: str = "plain"
    kernels: ClassVar = {"control": plain_control, "rates": no_rates}

    def surface(self, n: int, m: int) -> np.ndarray:
        """The surface ``C`` as an ``(m, n)`` matrix.

        Parameters
        ----------
        n : int
            Number of states per agent.
        m : int
            Number of inputs per follower.

        Returns
        -------
        numpy.ndarray
            ``C``, shape ``(m, n)``.

        Raises
        ------
        fomas.errors.InputError
            When ``C`` does not have that shape.
        """
        return surface_matrix(self.C, n, m)

    def check(self, ctx: Context) -> None:
        """Refuse a surface or a gain that does not fit the swarm's sizes.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Raises
        ------
        fomas.errors.InputError
            When ``C`` is not ``(m, n)`` or ``K`` is none of its three forms.
        """
        surface_matrix(self.C, ctx.n, ctx.m)
        gain_matrix("K", self.K, ctx.m)

    def pack(self, ctx: Context) -> PlainParams:
        """The gain the kernel receives.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        PlainParams
            ``K``, the ``(m, m)`` gain as a contiguous float array.
        """
        return PlainParams(np.ascontiguousarray(gain_matrix("K", self.K, ctx.m), dtype=float))


class SaturatedLinearParams(NamedTuple):
    K: np.ndarray  # (m, n)
    lo: np.ndarray  # (N, m)
    hi: np.ndarray  # (N, m)


@kernel
def saturated_linear_control(p, t, i, x, out):
    """``u = min(max(-K e, u_min), u_max)``."""
    for k in range(out.shape[0]):
        out[k] = mn(mx(-row_dot(x[1], p.K, k), p.lo[i, k]), p.hi[i, k])


@dataclass(frozen=True)
class SaturatedLinearLaw(Law):
    """Theorem 2's saturated state feedback ``u = sat(-K e)``.

    Each input is ``min(max(-K e, u_min), u_max)``, the saturation being part of the
    law. It has no states of its own. In a scenario file it takes only ``K``; its
    bounds are the ``[saturation]`` table's (``limit``, or ``u_min`` and ``u_max``).

    Parameters
    ----------
    K : array_like, default ((1.0, 1.0),)
        The gain on the error ``e = v - y_hat``, shape ``(m, n)``.
    u_min : float or array_like, default -1.0
        Lower bound of each input: one number, one per input ``(m,)`` or one per
        follower and input ``(N, m)``.
    u_max : float or array_like, default 1.0
        Upper bound, shapes as for ``u_min``; ``u_min < u_max`` everywhere.
    name : str, default "saturated-linear"
        The law's name in results and tables.

    Examples
    --------
    >>> from fomas.control import SaturatedLinearLaw
    >>> from fomas.parts import Context
    >>> law = SaturatedLinearLaw(K=[[2.0, 1.0]], u_min=-0.5, u_max=0.5)
    >>> p = law.pack(Context.sizes(N=2, M=1, n=2, m=1))
    >>> p.K
    array([[2., 1.]])
    >>> p.lo.ravel(), p.hi.ravel()
    (array([-0.5, -0.5]), array([0.5, 0.5]))
    """

    K: Any = ((1.0, 1.0),)
    u_min: Any = -1.0
    u_max: Any = 1.0
    name: str = "saturated-linear"
    kernels: ClassVar = {"control": saturated_linear_control, "rates": no_rates}
    #: Scenario keys: ``K`` (default all ones); the bounds are the [saturation] table's.
    keys: ClassVar = {"K": "matrix"}

    @classmethod
    def from_table(cls, table: dict, env: dict) -> SaturatedLinearLaw:
        """The law of a scenario's ``[controller]`` table and its ``[saturation]`` table.

        Parameters
        ----------
        table : dict
            The controller table (``law`` dropped): ``K``, default ones of shape
            ``(1, n)``.
        env : dict
            ``"n"``, the number of states, and ``"saturation"``, the scenario's
            saturation table: ``limit`` gives the bounds ``-limit, limit``, else
            ``u_min``, ``u_max``, else the bounds are ``-1, 1``.

        Returns
        -------
        SaturatedLinearLaw
            The law.

        Examples
        --------
        >>> from fomas.control import SaturatedLinearLaw
        >>> law = SaturatedLinearLaw.from_table({}, {"n": 2, "saturation": {"limit": 1.2}})
        >>> law.K, float(law.u_min), float(law.u_max)
        ([[1.0, 1.0]], -1.2, 1.2)
        """
        sat = env.get("saturation", {})
        lim = sat.get("limit")
        return cls(
            K=table.get("K", [[1.0] * env["n"]]),
            u_min=sat.get("u_min", -np.asarray(lim) if lim is not None else -1.0),
            u_max=sat.get("u_max", np.asarray(lim) if lim is not None else 1.0),
        )

    def check(self, ctx: Context) -> None:
        """Refuse a gain of the wrong shape or bounds that leave no room.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Raises
        ------
        fomas.errors.InputError
            When ``K`` is not ``(m, n)``, or the bounds are not as
            :class:`~fomas.agents.actuators.Saturation` takes them.
        """
        from fomas.agents.actuators import Saturation

        state_gain(self.K, ctx.n, ctx.m)
        Saturation(np.asarray(self.u_min, float), np.asarray(self.u_max, float))

    def pack(self, ctx: Context) -> SaturatedLinearParams:
        """The gain and the bounds the kernel receives.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        SaturatedLinearParams
            ``K`` ``(m, n)``, and the bounds ``lo``, ``hi``, each broadcast to
            ``(N, m)``.
        """
        f64 = lambda a: np.ascontiguousarray(np.broadcast_to(a, (ctx.N, ctx.m)), dtype=float)  # noqa: E731
        return SaturatedLinearParams(
            np.ascontiguousarray(state_gain(self.K, ctx.n, ctx.m), dtype=float),
            f64(np.asarray(self.u_min, float)),
            f64(np.asarray(self.u_max, float)),
        )
