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

import numpy as np

from fomas._checks import finite_array
from fomas.errors import InputError

__all__ = ["IdealReference", "ReferenceEstimator", "smooth_sign"]


def smooth_sign(z: np.ndarray, width: float) -> np.ndarray:
    """``sign(z)``, or ``clip(z / width, -1, 1)`` when ``width > 0`` (a boundary layer)."""
    if width > 0:
        return np.clip(z / width, -1.0, 1.0)
    return np.sign(z)


@dataclass(frozen=True)
class ReferenceEstimator:
    """Distributed estimator of ``alpha v_L`` (see the module docstring).

    Examples
    --------
    >>> ReferenceEstimator(kappa=2.0).kappa
    2.0
    """

    kappa: float = 1.0
    boundary_layer: float = 0.0
    drift: bool = False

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

    def rate(self, z: np.ndarray) -> np.ndarray:
        """The estimator's input ``-kappa sign(z)`` for the disagreement ``z``."""
        return -self.kappa * smooth_sign(z, self.boundary_layer)


@dataclass(frozen=True)
class IdealReference:
    """Every follower is given ``alpha v_L`` exactly (no estimator states)."""
