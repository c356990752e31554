"""Reference for each follower: its containment target ``sum_j alpha_ij v_Lj`` (SPEC §4).

:class:`ReferenceEstimator` is the distributed finite-time estimator of the paper's
eqs. 13-14, with the sign fixed (the paper prints ``+kappa``, which diverges) and the
neighbours' *estimates* exchanged:

    y_hat_i' = -kappa sign( sum_j a_ij (y_hat_i - y_hat_j) + sum_k b_ik (y_hat_i - v_Lk) )

(integer order); with ``drift=True`` the leader model is added,
``D^q y_hat_i = A_L y_hat_i + B_L r(t) - kappa sign(...)`` (order q, exact for leaders
obeying eq. 2; ``B_L r`` is the leaders' known reference input, when they have one).
The sliding-mode law adds ``C B_L r(t)`` to its equivalent control likewise.
``boundary_layer > 0`` replaces ``sign(z)`` by ``clip(z / boundary_layer, -1, 1)``.
Its fixed point is ``alpha v_L``. :class:`IdealReference` hands every follower
``alpha v_L`` directly (the centralized idealisation).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from fomas._checks import finite_array
from fomas._jit import kernel, row_dot, sgn
from fomas.errors import InputError
from fomas.parts import Context, Part, StateSpec

__all__ = ["IdealReference", "Reference", "ReferenceEstimator"]


class Reference(Part):
    """Base of the references: the parts of slot ``"reference"``.

    A reference gives each follower its containment target. The class attribute
    ``distributed`` says how: True, the followers estimate their targets from their
    neighbours' messages (they broadcast their estimates, the disagreement ``z`` is
    formed, the estimates are states); False, the engine hands every follower
    ``alpha v_L``. The kernels are ``rate(p, z, out)`` and ``rhs(p, y_i, rate_i, r_L,
    out)`` (see :mod:`fomas.parts`).

    Examples
    --------
    >>> from fomas.control import IdealReference, Reference, ReferenceEstimator
    >>> issubclass(ReferenceEstimator, Reference), ReferenceEstimator.slot
    (True, 'reference')
    >>> ReferenceEstimator.distributed, IdealReference.distributed
    (True, False)
    """

    slot: ClassVar[str] = "reference"
    distributed: ClassVar[bool] = False


class EstimatorParams(NamedTuple):
    kappa: float
    width: float
    drift: bool
    AL: np.ndarray  # (n, n), with drift
    BL: np.ndarray  # (n, k), with the leaders' known input
    has_lin: bool


@kernel
def estimator_rate(p, z, out):
    """``-kappa sign(z)`` (a boundary layer when ``width > 0``)."""
    for k in range(out.shape[0]):
        out[k] = -p.kappa * sgn(z[k], p.width)


@kernel
def estimator_rhs(p, yi, rate, lin, out):
    """``D^q y_hat = rate (+ A_L y_hat + B_L r_L)``."""
    for k in range(out.shape[0]):
        v = rate[k]
        if p.drift:
            v = v + row_dot(yi, p.AL, k)
            if p.has_lin:
                v = v + row_dot(lin, p.BL, k)
        out[k] = v


@kernel
def no_reference_rate(p, z, out):
    """No estimator: nothing to compute."""


@kernel
def no_reference_rhs(p, yi, rate, lin, out):
    """No estimator states."""


@dataclass(frozen=True)
class ReferenceEstimator(Reference):
    """The distributed finite-time estimator of each follower's target ``alpha v_L``.

    Each follower integrates its estimate ``y_hat_i`` from the disagreement ``z_i =
    sum_j a_ij (y_hat_i - y_hat_j) + sum_k b_ik (y_hat_i - v_Lk)`` with its
    neighbours' estimates and the leaders' states: ``y_hat_i' = -kappa sign(z_i)``
    (order 1), or with ``drift`` ``D^q y_hat_i = A_L y_hat_i + B_L r(t) - kappa
    sign(z_i)`` (order q; see the module docstring). The estimates start from the
    followers' own initial states.

    Parameters
    ----------
    kappa : float, default 1.0
        The gain, ``> 0``, in state units per second, to be chosen above the bound on
        the leaders' speed.
    boundary_layer : float, default 0.0
        ``> 0`` replaces ``sign(z)`` by ``clip(z / boundary_layer, -1, 1)`` (against
        chattering); 0: the sign itself.
    drift : bool, default False
        Add the leaders' model (one shared ``A_L``); the estimates are then of the
        swarm's order ``q``, else of order 1.

    Raises
    ------
    fomas.errors.InputError
        When ``kappa <= 0`` or ``boundary_layer < 0`` (or either is not a finite
        number).

    Examples
    --------
    >>> from fomas.control import ReferenceEstimator
    >>> from fomas.parts import Context
    >>> est = ReferenceEstimator(kappa=2.0, boundary_layer=0.01)
    >>> est.kappa, est.boundary_layer
    (2.0, 0.01)
    >>> ctx = Context.sizes(N=3, M=2, n=2, m=1)
    >>> est.states(ctx)
    (StateSpec(name='yhat', size=2, order=1.0),)
    >>> p = est.pack(ctx)
    >>> p.kappa, p.width, p.drift, p.has_lin
    (2.0, 0.01, False, False)
    """

    kappa: float = 1.0
    boundary_layer: float = 0.0
    drift: bool = False
    kernels: ClassVar = {"rate": estimator_rate, "rhs": estimator_rhs}
    distributed: ClassVar[bool] = True

    def __post_init__(self):
        k = float(finite_array("kappa", self.kappa))
        if k <= 0:
            raise InputError(f"`kappa` must be > 0, got {self.kappa!r}")
        b = float(finite_array("boundary_layer", self.boundary_layer))
        if b < 0:
            raise InputError(f"`boundary_layer` must be >= 0, got {self.boundary_layer!r}")
        object.__setattr__(self, "kappa", k)
        object.__setattr__(self, "boundary_layer", b)
        object.__setattr__(self, "drift", bool(self.drift))

    def check(self, ctx: Context) -> None:
        """Refuse the drift unless the leaders share one model.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Raises
        ------
        fomas.errors.InputError
            With ``drift`` when the leaders have one ``A_L`` each.
        """
        if self.drift and ctx.AL.shape[0] != 1:
            raise InputError("the estimator's drift needs one shared leader matrix `A_L`")

    def states(self, ctx: Context) -> tuple[StateSpec, ...]:
        """The estimates ``y_hat``: ``n`` per follower, of order q with drift, else 1.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        tuple of fomas.parts.StateSpec
            One spec, ``"yhat"`` of size ``n`` (order None, the swarm's ``q``, with
            drift).
        """
        return (StateSpec("yhat", ctx.n, None if self.drift else 1.0),)

    def pack(self, ctx: Context) -> EstimatorParams:
        """The gain, the boundary layer and the leaders' model the kernels receive.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        EstimatorParams
            ``kappa``, ``width`` (the boundary layer), ``drift``, ``AL`` (the first
            leader's ``(n, n)`` matrix), ``BL`` (``(n, k)``, ``(n, 0)`` without the
            leaders' input) and ``has_lin`` (whether the leaders have an input).
        """
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        return EstimatorParams(
            kappa=float(self.kappa),
            width=float(self.boundary_layer),
            drift=bool(self.drift),
            AL=f64(ctx.AL[0]),
            BL=f64(ctx.BL) if ctx.BL is not None else np.zeros((ctx.n, 0)),
            has_lin=ctx.BL is not None,
        )


class NoParams(NamedTuple):
    none: bool = False


@dataclass(frozen=True)
class IdealReference(Reference):
    """Every follower is given its target ``alpha v_L`` exactly (centralized).

    The idealisation of a perfect estimator: no estimator states, no messages of
    estimates. It takes no parameters.

    Examples
    --------
    >>> from fomas.control import IdealReference
    >>> from fomas.parts import Context
    >>> ref = IdealReference()
    >>> ref.distributed, ref.states(Context.sizes(N=2, M=1, n=2, m=1))
    (False, ())
    """

    kernels: ClassVar = {"rate": no_reference_rate, "rhs": no_reference_rhs}

    def pack(self, ctx: Context) -> NoParams:
        """An empty parameter tuple (its kernels compute nothing).

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws (unused).

        Returns
        -------
        NoParams
            A placeholder tuple.
        """
        return NoParams()
