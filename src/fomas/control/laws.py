r"""Control laws (SPEC §4): what a follower commands from its measured error.

Every law sees, per follower, the measured state ``v``, the reference estimate
``y_hat``, the error ``e = v - y_hat`` and the surface ``s = C e``, and returns the
command ``u_i0`` (before delay, saturation and faults, which wrap it in the engine).

* :class:`PlainLaw`: ``u = -K s`` (the paper's examples).
* :class:`SlidingModeLaw`: the fault-tolerant law of eq. 9, made consistent:

  .. math:: u = \hat\rho^{-1} (CB)^{-1} \bigl(-K s - \eta\,\mathrm{sgn}(s)
            - C(A v - A_L \hat y) - CB \hat f - \hat d - H s(t - \tau)\bigr)

  so that with exact estimates ``D^q s = -K s - eta sgn(s)`` (eq. 11's reaching law).
  The adaptive laws follow from ``V = s^T s / 2 + sum of (estimation error)^2 / (2 gamma)``:
  ``rho_hat' = gamma_rho diag(u_a) (CB)^T s`` projected onto ``[rho_min, 1]``,
  ``f_hat' = gamma_f (CB)^T s`` and ``d_hat' = gamma_d s`` (``d`` is the matched
  disturbance ``C zeta`` in surface coordinates, ``u_a`` the saturated delayed input).
  Saturation handling (``anti_windup``): conditional integration — a channel's
  estimates stop adapting while that channel is saturated (the paper's "inverse
  saturation" is only conceptual; bounded control with anti-windup is its intent).
* :class:`SaturatedLinearLaw`: Theorem 2's ``u = sat(-K e)`` (the bound is part of the law).
* :class:`LinearProtocol`: the classical containment protocol
  ``u = -K (sum_j a_ij (v_i - v_j) + sum_k b_ik (v_i - v_Lk))`` on received states.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fomas._checks import finite_array
from fomas.control.estimator import smooth_sign
from fomas.errors import InputError

__all__ = ["LinearProtocol", "PlainLaw", "SaturatedLinearLaw", "SlidingModeLaw", "surface_matrix"]


def surface_matrix(C: Any, n: int, m: int) -> np.ndarray:
    """``C`` as an ``(m, n)`` matrix, checked."""
    C = finite_array("C", C)
    if C.ndim == 1:
        C = C[None, :]
    if C.shape != (m, n):
        raise InputError(f"`C` must have shape (m, n) = ({m}, {n}), got {C.shape}")
    return C


def gain_matrix(name: str, K: Any, m: int) -> np.ndarray:
    K = finite_array(name, K)
    if K.ndim == 0:
        return K * np.eye(m)
    if K.ndim == 1 and K.size == m:
        return np.diag(K)
    if K.shape != (m, m):
        raise InputError(f"`{name}` must be a number, {m} numbers or an ({m}, {m}) matrix")
    return K


def _nonneg(name: str, v: Any) -> float:
    x = float(finite_array(name, v))
    if x < 0:
        raise InputError(f"`{name}` must be >= 0, got {v!r}")
    return x


@dataclass(frozen=True)
class PlainLaw:
    """``u = -K s``, ``s = C e``.

    Examples
    --------
    >>> PlainLaw(K=2.5, C=[1, 0]).name
    'plain'
    """

    K: Any = 1.0
    C: Any = (1.0, 0.0)
    name: str = "plain"


@dataclass(frozen=True)
class SlidingModeLaw:
    """Fault-tolerant sliding-mode law with adaptive estimates (module docstring).

    ``adaptive``: estimate rho, the bias and the matched disturbance (off: rho_hat = 1,
    f_hat = d_hat = 0, "no fault tolerance"). ``rho_hat0``: the initial effectiveness
    estimate (1: no fault assumed). ``H``: Theorem 1's delay term ``-H s(t - tau)``.
    ``boundary_layer``: width replacing ``sgn`` against chattering.

    At a constant equilibrium only the combination ``rho_hat u + f_hat (+ d_hat)`` is
    determined by ``s = 0``: rho, the bias and the disturbance are learned separately
    only under persistent excitation (or when rho is known: ``gamma_rho = 0`` with
    ``rho_hat0 = rho``, then a constant bias is learned exactly).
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

    def sgn(self, s: np.ndarray) -> np.ndarray:
        return smooth_sign(s, self.boundary_layer)


@dataclass(frozen=True)
class SaturatedLinearLaw:
    """Theorem 2: ``u = sat(-K e)`` with ``K`` of shape ``(m, n)``, limits ``u_min, u_max``."""

    K: Any = ((1.0, 1.0),)
    u_min: Any = -1.0
    u_max: Any = 1.0
    name: str = "saturated-linear"


@dataclass(frozen=True)
class LinearProtocol:
    """Classical containment protocol on received neighbour states; ``K`` is ``(m, n)``."""

    K: Any = ((1.0, 1.0),)
    name: str = "linear-protocol"
