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
    """Base of the references: slot ``"reference"``. ``distributed``: the followers
    estimate their targets from their neighbours' messages (they broadcast their
    estimates, the disagreement ``z`` is formed, the estimates are states); otherwise
    the engine hands every follower ``alpha v_L``."""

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
    """Distributed estimator of ``alpha v_L`` (see the module docstring); ``kappa`` (its
    gain, above the leaders' speed bound), ``boundary_layer``, ``drift`` (add the leader
    model; the estimates are then of order q, else of order 1).

    Examples
    --------
    >>> ReferenceEstimator(kappa=2.0).kappa
    2.0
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
        if self.drift and ctx.AL.shape[0] != 1:
            raise InputError("the estimator's drift needs one shared leader matrix `A_L`")

    def states(self, ctx: Context) -> tuple[StateSpec, ...]:
        """The estimates ``y_hat`` (n per follower), of order q with drift, else 1."""
        return (StateSpec("yhat", ctx.n, None if self.drift else 1.0),)

    def pack(self, ctx: Context) -> EstimatorParams:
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
    """Every follower is given ``alpha v_L`` exactly (no estimator states)."""

    kernels: ClassVar = {"rate": no_reference_rate, "rhs": no_reference_rhs}

    def pack(self, ctx: Context) -> NoParams:
        return NoParams()
