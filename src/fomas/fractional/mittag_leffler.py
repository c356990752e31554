"""Exact references: the Mittag-Leffler function and solutions of ``D^q y = A y``."""

from __future__ import annotations

from typing import Any

import numpy as np

from fomas._checks import finite_array, fractional_order
from fomas.errors import InputError

__all__ = ["linear_solution", "mittag_leffler"]


def mittag_leffler(z: Any, q: float, beta: float = 1.0) -> np.ndarray:
    """Two-parameter Mittag-Leffler function ``E_{q,beta}(z)`` (real or complex ``z``).

    Computed by :mod:`pymittagleffler` (Garrappa's algorithm). Real input gives a real
    result.

    Examples
    --------
    >>> float(mittag_leffler(1.0, 1.0))  # E_1(z) = exp(z)
    2.718281828459045
    """
    from pymittagleffler import mittag_leffler as _ml

    z = np.asarray(z)
    out = np.asarray(_ml(np.asarray(z, dtype=complex).ravel(), float(q), float(beta)))
    out = out.reshape(z.shape)
    if not np.iscomplexobj(z):
        out = out.real
    return out


def linear_solution(A: Any, y0: Any, t: Any, q: float) -> np.ndarray:
    """Exact solution ``y(t) = E_q(A t^q) y0`` of ``D^q y = A y``, ``y(0) = y0``.

    The matrix Mittag-Leffler function is evaluated through the eigen-decomposition of
    ``A`` (refused when ``A`` is too far from diagonalizable for that to be accurate).

    Returns an array of shape ``(len(t), n)``.

    Examples
    --------
    >>> import numpy as np
    >>> y = linear_solution([[0, 1], [-1, 0]], [1, 0], [np.pi / 2], 1.0)  # rotation
    >>> bool(np.allclose(y, [[0, -1]], atol=1e-12))
    True
    """
    A = finite_array("A", A)
    y0 = finite_array("y0", y0).ravel()
    t = finite_array("t", t).ravel()
    q = float(fractional_order("q", q))
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] != y0.size:
        raise InputError(f"`A` must be square with the size of `y0` ({y0.size}), got {A.shape}")
    if np.any(t < 0):
        raise InputError("`t` must be >= 0")
    lam, V = np.linalg.eig(A)
    cond = np.linalg.cond(V)
    if cond > 1e8:
        raise InputError(
            f"`A` is too close to defective for the eigen-decomposition (cond(V) = {cond:.2g})"
        )
    c = np.linalg.solve(V, y0.astype(complex))
    z = np.multiply.outer(t**q, lam)  # (T, n)
    E = mittag_leffler(z.astype(complex), q)
    y = (E * c) @ V.T
    return y.real if np.isrealobj(A) else y
