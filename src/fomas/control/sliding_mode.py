r"""The fault-tolerant sliding-mode law of eq. 9, with its adaptive estimates (SPEC §4).

.. math:: u = \hat\rho^{-1} (CB)^{-1} \bigl(-K s - \eta\,\mathrm{sgn}(s)
          - C(A v - A_L \hat y) + C B_L r_L - CB \hat f - \hat d - H s(t - \tau)\bigr)

so that with exact estimates ``D^q s = -K s - eta sgn(s)`` (eq. 11's reaching law).
The adaptive laws follow from ``V = s^T s / 2 + sum of (estimation error)^2 / (2 gamma)``:
``rho_hat' = gamma_rho diag(u_a) (CB)^T s`` projected onto ``[rho_min, 1]``,
``f_hat' = gamma_f (CB)^T s`` and ``d_hat' = gamma_d s`` (``d`` is the matched
disturbance ``C zeta`` in surface coordinates, ``u_a`` the saturated delayed input).
The projection zeroes the rate of ``rho_hat`` at a bound it pushes against, and the
estimate in force is the state projected onto ``[rho_min, 1]``, so it never leaves the
interval even where a step carried the state past a bound. Saturation handling
(``anti_windup``): conditional integration, a channel's estimates stop adapting while
that channel is saturated (the paper's "inverse saturation" is only conceptual; bounded
control with anti-windup is its intent). The states per follower are ``rho_hat``,
``f_hat``, ``d_hat`` (``m`` each, order 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from fomas._checks import finite_array
from fomas._jit import kernel, mn, mx, row_dot, sgn
from fomas.control.laws import Law, gain_matrix, surface_matrix
from fomas.errors import InputError
from fomas.parts import Context, StateSpec

__all__ = ["SlidingModeLaw"]


def _nonneg(name: str, v: Any) -> float:
    x = float(finite_array(name, v))
    if x < 0:
        raise InputError(f"`{name}` must be >= 0, got {v!r}")
    return x


class SMCParams(NamedTuple):
    K: np.ndarray  # (m, m)
    eta: float
    width: float  # boundary layer of sgn
    CA: np.ndarray  # C A (m, n)
    CAL: np.ndarray  # C A_L (m, n); zeros without one shared A_L
    has_cal: bool
    CBL: np.ndarray  # C B_L (m, k)
    has_lin: bool
    CB: np.ndarray  # (m, m)
    CBinv: np.ndarray  # (m, m)
    adaptive: bool
    rho_min: float
    H: float
    g_rho: float
    g_f: float
    g_d: float
    anti_windup: bool
    nu: np.ndarray  # (m,) scratch


@kernel
def smc_control(p, t, i, x, out):
    """The equivalent control of the module docstring, for one follower."""
    s, _, vm, yh, _, est, lin, sdel = x
    m = out.shape[0]
    nu = p.nu
    for k in range(m):
        v = -row_dot(s, p.K, k) - p.eta * sgn(s[k], p.width) - row_dot(vm, p.CA, k)
        v = v + (row_dot(yh, p.CAL, k) if p.has_cal else 0.0)
        if p.has_lin:  # the leaders' known input moves the target too
            v = v + row_dot(lin, p.CBL, k)
        if p.H > 0:  # Theorem 1's -H s(t - tau) (s(t) without a delay)
            v = v - p.H * sdel[k]
        nu[k] = v
    if p.adaptive:  # - C B f_hat - d_hat
        f_hat = est[m : 2 * m]
        for k in range(m):
            nu[k] = nu[k] - row_dot(f_hat, p.CB, k) - est[2 * m + k]
    for k in range(m):
        u = row_dot(nu, p.CBinv, k)
        if p.adaptive:  # the estimate in force: projected onto [rho_min, 1]
            u = u / mn(mx(est[k], p.rho_min), 1.0)
        out[k] = u


@kernel
def smc_rates(p, x, est, out):
    """``rho_hat', f_hat', d_hat'`` (projection, conditional integration)."""
    s, us, saturated = x
    m = s.shape[0]
    for k in range(m):
        acc = s[0] * p.CB[0, k]
        for j in range(1, m):
            acc = acc + s[j] * p.CB[j, k]
        rr = p.g_rho * us[k] * acc
        rh = est[k]
        if ((rh <= p.rho_min) and (rr < 0)) or ((rh >= 1.0) and (rr > 0)):
            rr = 0.0
        r1 = p.g_f * acc
        r2 = p.g_d * s[k]
        if p.anti_windup and saturated[k] != 0.0:
            rr, r1, r2 = 0.0, 0.0, 0.0
        out[k] = rr
        out[m + k] = r1
        out[2 * m + k] = r2


@dataclass(frozen=True)
class SlidingModeLaw(Law):
    """The fault-tolerant sliding-mode law of eq. 9, with adaptive estimates.

    The command is the equivalent control of the module docstring on the surface
    ``s = C e``, so that with exact estimates ``D^q s = -K s - eta sgn(s)``. When
    ``adaptive``, each follower integrates the estimates ``rho_hat`` (the actuators'
    effectiveness), ``f_hat`` (their bias) and ``d_hat`` (the matched disturbance),
    ``m`` each, of order 1.

    At a constant equilibrium only the combination ``rho_hat u + f_hat (+ d_hat)`` is
    determined by ``s = 0``: rho, the bias and the disturbance are learned separately
    only under persistent excitation (or when rho is known: ``gamma_rho = 0`` with
    ``rho_hat0 = rho``, then a constant bias is learned exactly).

    Parameters
    ----------
    K : float or array_like, default 2.0
        The reaching gain: a number (times the identity), ``m`` numbers (a diagonal)
        or an ``(m, m)`` matrix.
    eta : float, default 0.1
        The switching gain, ``>= 0``.
    C : array_like, default (1.0, 1.0)
        The surface, ``(m, n)`` (``n`` numbers when ``m = 1``); ``C B`` must be
        invertible.
    adaptive : bool, default True
        Estimate rho, the bias and the matched disturbance; False: ``rho_hat = 1``,
        ``f_hat = d_hat = 0`` ("no fault tolerance") and no states.
    gamma_rho : float, default 1.0
        Adaptation gain of ``rho_hat``, ``>= 0``.
    gamma_f : float, default 2.0
        Adaptation gain of ``f_hat``, ``>= 0``.
    gamma_d : float, default 2.0
        Adaptation gain of ``d_hat``, ``>= 0``.
    rho_min : float, default 0.1
        Lower end of the projection interval ``[rho_min, 1]`` of ``rho_hat``, in
        (0, 1].
    rho_hat0 : float, default 1.0
        The initial effectiveness estimate, in ``[rho_min, 1]`` (1: no fault assumed).
    anti_windup : bool, default True
        Conditional integration: a channel's estimates stop adapting while that
        channel is saturated.
    H : float, default 0.0
        Gain of Theorem 1's delay term ``-H s(t - tau)``, ``>= 0`` (0: none).
    boundary_layer : float, default 0.05
        Width of the boundary layer replacing ``sgn(s)`` by ``clip(s / width, -1,
        1)`` against chattering, ``>= 0`` (0: the sign itself).
    name : str, default "smc"
        The law's name in results and tables.

    Raises
    ------
    fomas.errors.InputError
        When a gain or the boundary layer is negative, ``rho_min`` is not in (0, 1],
        or ``rho_hat0`` is not in ``[rho_min, 1]``.

    See Also
    --------
    fomas.control.laws.PlainLaw : ``u = -K s`` on the same surface.

    Examples
    --------
    >>> from fomas.agents import Leaders, LinearAgents
    >>> from fomas.control import SlidingModeLaw
    >>> from fomas.network import Topology
    >>> from fomas.swarm import Swarm
    >>> law = SlidingModeLaw(K=2.0, eta=0.1, C=[1.0, 1.0], rho_hat0=0.9)
    >>> sw = Swarm(
    ...     agents=LinearAgents([[0.0, 1.0], [-2.0, -0.5]], [0.0, 1.0]),
    ...     leaders=Leaders([[0.0, 1.0], [-1.0, -0.2]]),
    ...     topology=Topology.from_edges(2, 1, [(2, 0), (0, 1)]),
    ...     controller=law,
    ... )
    >>> ctx = sw.context()
    >>> law.check(ctx)
    >>> law.states(ctx), law.initial(ctx)
    ((StateSpec(name='est', size=3, order=1.0),), array([0.9, 0. , 0. ]))
    >>> p = law.pack(ctx)
    >>> p.CB, p.CA
    (array([[1.]]), array([[-2. ,  0.5]]))

    A surface with ``C B = 0`` is refused:

    >>> SlidingModeLaw(C=[1.0, 0.0]).check(ctx)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    fomas.errors.InputError: the sliding-mode law needs C B invertible, got C B = [[0.0]] ...
    """

    K: Any = 2.0
    eta: float = 0.1
    C: Any = (1.0, 1.0)
    adaptive: bool = True
    gamma_rho: float = 1.0
    gamma_f: float = 2.0
    gamma_d: float = 2.0
    rho_min: float = 0.1
    rho_hat0: float = 1.0
    anti_windup: bool = True
    H: float = 0.0
    boundary_layer: float = 0.05
    name: str = "smc"
    # adaptive or not: without ``adaptive`` the law has no states and the engine never
    # calls its rates, so one compiled step serves both (the paper's baselines run both)
    kernels: ClassVar = {"control": smc_control, "rates": smc_rates}

    def __post_init__(self):
        for nm in ("eta", "gamma_rho", "gamma_f", "gamma_d", "H", "boundary_layer"):
            object.__setattr__(self, nm, _nonneg(nm, getattr(self, nm)))
        r = float(finite_array("rho_min", self.rho_min))
        if not 0 < r <= 1:
            raise InputError(f"`rho_min` must be in (0, 1], got {self.rho_min!r}")
        object.__setattr__(self, "rho_min", r)
        r0 = float(finite_array("rho_hat0", self.rho_hat0))
        if not r <= r0 <= 1:
            raise InputError(
                f"`rho_hat0` must be in [rho_min, 1] = [{r:g}, 1], got {self.rho_hat0!r}"
            )
        object.__setattr__(self, "rho_hat0", r0)

    @property
    def needs_delayed_s(self) -> bool:
        """Whether the law reads the surface ``tau`` ago (``H > 0``)."""
        return self.H > 0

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
        """Refuse a surface, a gain or a model the law cannot work with.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Raises
        ------
        fomas.errors.InputError
            When ``C`` is not ``(m, n)``, ``K`` is none of its three forms, the
            followers do not share one ``B``, or ``C B`` is singular
            (``|det(C B)| < 1e-12``).
        """
        C = surface_matrix(self.C, ctx.n, ctx.m)
        gain_matrix("K", self.K, ctx.m)
        if ctx.B.shape[0] != 1:
            raise InputError("the sliding-mode law needs one shared `B`")
        CB = C @ ctx.B[0]
        if abs(np.linalg.det(CB)) < 1e-12:
            raise InputError(
                f"the sliding-mode law needs C B invertible, got C B = {CB.tolist()} "
                f"(C = {C.tolist()}); use the plain law u = -K s for such a surface "
                "or a surface like C = [lambda, 1]"
            )

    def states(self, ctx: Context) -> tuple[StateSpec, ...]:
        """``rho_hat, f_hat, d_hat`` per follower (``3 m``, order 1), when adaptive.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        tuple of fomas.parts.StateSpec
            One spec ``"est"`` of size ``3 m`` when ``adaptive``, else none.
        """
        return (StateSpec("est", 3 * ctx.m, 1.0),) if self.adaptive else ()

    def initial(self, ctx: Context) -> np.ndarray:
        """The states at t = 0 per follower: ``rho_hat0``, then zeros.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        numpy.ndarray
            Shape ``(3 m,)``: ``rho_hat0`` on the ``m`` first entries, zeros for
            ``f_hat`` and ``d_hat``.
        """
        x = np.zeros(3 * ctx.m)
        x[: ctx.m] = self.rho_hat0
        return x

    def estimates(self, states: np.ndarray) -> np.ndarray:
        """The recorded states as ``rho_hat, f_hat, d_hat``, ``rho_hat`` the estimate in force.

        Parameters
        ----------
        states : numpy.ndarray
            The law's recorded states, shape ``(T, R, N, 3 m)`` (``T`` saved times).

        Returns
        -------
        numpy.ndarray
            A copy of shape ``(T, R, N, 3, m)``: ``rho_hat`` projected onto
            ``[rho_min, 1]``, then ``f_hat`` and ``d_hat`` as they are.

        Examples
        --------
        >>> import numpy as np
        >>> from fomas.control import SlidingModeLaw
        >>> states = np.array([[[[0.05, 0.2, -0.1], [1.3, 0.0, 0.0]]]])  # T = R = 1, N = 2
        >>> est = SlidingModeLaw(rho_min=0.1).estimates(states)
        >>> est.shape
        (1, 1, 2, 3, 1)
        >>> est[0, 0, :, 0, 0]  # rho_hat, in [rho_min, 1]
        array([0.1, 1. ])
        """
        est = states.reshape(*states.shape[:-1], 3, -1).copy()
        est[..., 0, :] = np.minimum(np.maximum(est[..., 0, :], self.rho_min), 1.0)
        return est

    def pack(self, ctx: Context) -> SMCParams:
        """The gains and the model's products the kernels receive.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        SMCParams
            The gains, ``C A``, ``C A_L`` (zeros unless the leaders share one
            ``A_L``), ``C B_L`` (``(m, 0)`` without the leaders' input), ``C B`` and
            its inverse ``(m, m)``, the adaptation settings and a work array.
        """
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        C = surface_matrix(self.C, ctx.n, ctx.m)
        B = ctx.B[0]
        CB = C @ B
        shared_al = ctx.AL.shape[0] == 1
        return SMCParams(
            K=f64(gain_matrix("K", self.K, ctx.m)),
            eta=float(self.eta),
            width=float(self.boundary_layer),
            CA=f64(C @ ctx.A[0]),
            CAL=f64(C @ ctx.AL[0]) if shared_al else np.zeros((ctx.m, ctx.n)),
            has_cal=shared_al,
            CBL=f64(C @ ctx.BL) if ctx.BL is not None else np.zeros((ctx.m, 0)),
            has_lin=ctx.BL is not None,
            CB=f64(CB),
            CBinv=f64(np.linalg.inv(CB)),
            adaptive=bool(self.adaptive),
            rho_min=float(self.rho_min),
            H=float(self.H),
            g_rho=float(self.gamma_rho),
            g_f=float(self.gamma_f),
            g_d=float(self.gamma_d),
            anti_windup=bool(self.anti_windup),
            nu=np.zeros(ctx.m),
        )
