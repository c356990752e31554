"""Exact references: the Mittag-Leffler function and solutions of ``D^q y = A y``."""

from __future__ import annotations

from typing import Any

import numpy as np

from fomas._checks import finite_array, fractional_order
from fomas.errors import InputError

__all__ = ["linear_solution", "mittag_leffler"]


_SERIES_RADIUS = 1e-2  # |z| below which 12 terms of the series are exact to rounding


def _series(z: np.ndarray, q: float, beta: float) -> np.ndarray:
    """``Σ_{k<12} z^k / Γ(q k + beta)`` (``|z| < 1e-2``: the rest is below 1e-24)."""
    from scipy.special import rgamma

    out = np.zeros(z.shape, dtype=complex)
    zk = np.ones(z.shape, dtype=complex)
    for k in range(12):
        out += zk * rgamma(q * k + beta)
        zk = zk * z
    return out


def mittag_leffler(z: Any, q: float, beta: float = 1.0) -> np.ndarray:
    """Two-parameter Mittag-Leffler function ``E_{q,beta}(z)`` (real or complex ``z``).

    ``E_{q,beta}(z) = Σ_{k>=0} z^k / Γ(q k + beta)``, computed by the ``pymittagleffler``
    package (Garrappa's algorithm), element by element. Real input gives a real result
    (the real part of the complex evaluation). The solution of the scalar problem
    ``D^q y = λ y``, ``y(0) = y0``, is ``y(t) = E_q(λ t^q) y0``.

    Parameters
    ----------
    z : array_like of float or complex
        Argument(s), any shape.
    q : float
        First parameter, the fractional order (in (0, 1] for the Caputo systems of this
        package; not checked here).
    beta : float, optional
        Second parameter; ``beta = 1`` (the default) gives the one-parameter function
        ``E_q``.

    Returns
    -------
    numpy.ndarray
        ``E_{q,beta}(z)``, of the shape of ``z``; real when ``z`` is real, complex
        otherwise.

    See Also
    --------
    linear_solution : the matrix version, for ``D^q y = A y``.

    Examples
    --------
    >>> float(mittag_leffler(1.0, 1.0))  # E_1(z) = exp(z)
    2.718281828459045
    >>> import numpy as np
    >>> np.round(mittag_leffler(np.array([-1.0, -2.0]), 0.5), 8)  # E_1/2(-x) = erfcx(x)
    array([0.42758358, 0.25539568])
    >>> float(mittag_leffler(0.0, 1.0, beta=2.0))  # E_{1,2}(z) = (e^z - 1) / z -> 1
    1.0
    """
    from pymittagleffler import mittag_leffler as _ml

    z = np.asarray(z)
    zc = np.asarray(z, dtype=complex).ravel()
    out = np.array(_ml(zc, float(q), float(beta)), dtype=complex)
    # near z = 0 the library's closed form for q = 1 is (e^z - 1 - ...) / z^k: it loses
    # digits and gives NaN at 0 (E_{1,2}(0) = 1). There the series is exact to rounding.
    small = np.abs(zc) < _SERIES_RADIUS
    fix = small if q == 1.0 and beta != 1.0 else small & ~np.isfinite(out)
    if fix.any():
        out[fix] = _series(zc[fix], float(q), float(beta))
    out = out.reshape(z.shape)
    if not np.iscomplexobj(z):
        out = out.real
    return out


def linear_solution(A: Any, y0: Any, t: Any, q: float) -> np.ndarray:
    """Exact solution ``y(t) = E_q(A t^q) y0`` of ``D^q y = A y``, ``y(0) = y0``.

    The matrix Mittag-Leffler function is evaluated through the eigen-decomposition of
    ``A`` (refused when ``A`` is too far from diagonalizable for that to be accurate:
    condition number of the eigenvector matrix above ``1e8``).

    Parameters
    ----------
    A : array_like of float, shape (n, n)
        System matrix (rates in 1/s^q).
    y0 : array_like of float, shape (n,)
        Initial state ``y(0)``; flattened.
    t : array_like of float, shape (T,)
        Times in seconds, each >= 0; flattened.
    q : float
        Fractional order, in (0, 1].

    Returns
    -------
    numpy.ndarray
        Shape ``(T, n)``: row ``k`` is ``y(t[k])``.

    Raises
    ------
    fomas.errors.InputError
        If an input is not finite, ``q`` is outside (0, 1], ``A`` is not square of the
        size of ``y0``, a time is negative, or ``A`` is too close to defective.

    See Also
    --------
    mittag_leffler

    Examples
    --------
    >>> import numpy as np
    >>> y = linear_solution([[0, 1], [-1, 0]], [1, 0], [np.pi / 2], 1.0)  # rotation
    >>> bool(np.allclose(y, [[0, -1]], atol=1e-12))
    True
    >>> y = linear_solution([[-1.0]], [1.0], [0.0, 1.0], 0.5)  # E_1/2(-t^(1/2))
    >>> y.shape, np.round(y[:, 0], 8)
    ((2, 1), array([1.        , 0.42758358]))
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
