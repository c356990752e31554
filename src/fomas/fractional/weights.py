r"""Convolution weights of the product-integration and Grünwald–Letnikov schemes.

All weights are evaluated *stably*. The closed forms that textbooks print (and that
pycaputo and fde12 use), such as the second difference

.. math:: c_k = (k+1)^{q+1} - 2 k^{q+1} + (k-1)^{q+1},

cancel almost every digit for large ``k``: the three terms are of size ``k^{q+1}``
and the result of size ``k^{q-1}``, so about ``2 log10(k)`` digits are lost. Here the
large-``k`` weights are summed from their binomial series in ``x = 1/k`` (whose terms
have one sign pattern and decay like ``x^m``), and the rectangle weights use
``expm1``/``log1p``. The result matches a 50-digit evaluation to about 1e-15 relative
for ``k`` up to 1e7 (see ``tests/test_weights.py``).

Conventions (uniform step ``h``, order ``q`` in (0, 1]):

* rectangle (fractional Euler), :func:`rect_weights`:
  ``b_k = (k+1)^q - k^q``, and ``y_{n+1} = y_0 + h^q/Γ(q+1) Σ_{j=0}^{n} b_{n-j} f_j``;
* product trapezoid (the Adams–Moulton corrector of Diethelm, Ford and Freed),
  :func:`trap_weights` (interior ``c_k``) and :func:`trap_first_weights`
  (``A_n = n^{q+1} - (n-q)(n+1)^q``, the weight of the first node of a window of
  ``n+1`` intervals); the scale is ``h^q/Γ(q+2)`` and the newest node has weight 1;
* Grünwald–Letnikov, :func:`gl_weights`: ``w_j = (-1)^j binom(q, j)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["gl_weights", "gl_weights_at", "rect_weights", "trap_first_weights", "trap_weights"]

_SERIES_FROM = 2  # use the binomial series for k >= this (x = 1/k <= 1/2)
_SERIES_TERMS = 64  # x^64 <= 2^-64 ~ 5e-20: converged below double precision
_GL_STIRLING_FROM = 32  # Grünwald–Letnikov weights from a Stirling-series ratio beyond this
# Bernoulli numbers B_2k / (2k (2k-1)), k = 1..8, for the Stirling series of log Γ
_STIRLING = (
    1 / 12,
    -1 / 360,
    1 / 1260,
    -1 / 1680,
    1 / 1188,
    -691 / 360360,
    1 / 156,
    -3617 / 122400,
)


def _binom_coeffs(p: float, m: int) -> np.ndarray:
    """binom(p, j) for j = 0..m-1 by the product recurrence (no cancellation)."""
    out = np.empty(m)
    out[0] = 1.0
    for j in range(1, m):
        out[j] = out[j - 1] * (p - (j - 1)) / j
    return out


def _horner(coeffs: np.ndarray, x: np.ndarray) -> np.ndarray:
    acc = np.zeros_like(x)
    for c in coeffs[::-1]:
        acc = acc * x + c
    return acc


def rect_weights(q: float, n: int) -> np.ndarray:
    """Rectangle weights ``b_k = (k+1)^q - k^q`` for ``k = 0..n-1``.

    The weights of the product rectangle rule (fractional forward Euler), without its
    scale ``h^q/Γ(q+1)``; ``b_0 = 1``. For ``k >= 1`` they are evaluated as
    ``k^q expm1(q log1p(1/k))``, which loses no digits to cancellation.

    Parameters
    ----------
    q : float
        Fractional order, in (0, 1].
    n : int
        Number of weights.

    Returns
    -------
    numpy.ndarray
        Shape ``(n,)``; entry ``k`` is ``b_k``.

    See Also
    --------
    trap_weights, gl_weights

    Examples
    --------
    >>> rect_weights(1.0, 3)
    array([1., 1., 1.])
    >>> bool(np.allclose(rect_weights(0.5, 3), [1, np.sqrt(2) - 1, np.sqrt(3) - np.sqrt(2)]))
    True
    """
    k = np.arange(n, dtype=float)
    out = np.ones(n)
    kk = k[1:]
    # (k+1)^q - k^q = k^q * expm1(q log1p(1/k)): no cancellation
    out[1:] = kk**q * np.expm1(q * np.log1p(1.0 / kk))
    return out


def trap_weights(q: float, n: int) -> np.ndarray:
    """Interior trapezoid weights ``c_k = (k+1)^{q+1} - 2k^{q+1} + (k-1)^{q+1}``.

    Returned for ``k = 0..n-1``; ``c_0`` is not a weight of the scheme and is set to 1
    (the weight of the newest node), so ``c[k]`` is the weight of the node ``k`` steps
    behind the newest one, except for the first node of the window
    (:func:`trap_first_weights`). The scheme's scale ``h^q/Γ(q+2)`` is not included. For
    ``k >= 2`` the weights are summed from their binomial series in ``1/k``, so no
    digits are lost to the cancellation of the closed form.

    Parameters
    ----------
    q : float
        Fractional order, in (0, 1].
    n : int
        Number of weights.

    Returns
    -------
    numpy.ndarray
        Shape ``(n,)``; entry ``k`` is ``c_k`` (``c_0 = 1``).

    See Also
    --------
    trap_first_weights, rect_weights

    Examples
    --------
    >>> trap_weights(1.0, 4)  # q = 1: the classical trapezoid rule, weights 2 (scale 1/2)
    array([1., 2., 2., 2.])
    """
    p = q + 1.0
    out = np.ones(n)
    if n <= 1:
        return out
    k = np.arange(1, n, dtype=float)
    small = k < _SERIES_FROM
    ks = k[small]
    out[1:][small] = (ks + 1) ** p - 2 * ks**p + (ks - 1) ** p
    kl = k[~small]
    if kl.size:
        # (1+x)^p + (1-x)^p - 2 = 2 Σ_{m>=1} binom(p, 2m) x^{2m},  x = 1/k
        b = _binom_coeffs(p, 2 * _SERIES_TERMS)
        even = 2.0 * b[2::2]  # coefficients of x^2, x^4, ...
        x2 = (1.0 / kl) ** 2
        out[1:][~small] = kl**p * x2 * _horner(even, x2)
    return out


def trap_first_weights(q: float, n: int) -> np.ndarray:
    """First-node trapezoid weights ``A_k = k^{q+1} - (k-q)(k+1)^q`` for ``k = 0..n-1``.

    ``A_k`` is the weight of the first node of a window of ``k+1`` intervals
    (``A_0 = q``). The scheme's scale ``h^q/Γ(q+2)`` is not included; for ``k >= 2`` the
    weights are summed from their binomial series in ``1/k`` (no cancellation).

    Parameters
    ----------
    q : float
        Fractional order, in (0, 1].
    n : int
        Number of weights.

    Returns
    -------
    numpy.ndarray
        Shape ``(n,)``; entry ``k`` is ``A_k``.

    See Also
    --------
    trap_weights

    Examples
    --------
    >>> trap_first_weights(1.0, 3)  # q = 1: half of the hat function, 1 (scale 1/2)
    array([1., 1., 1.])
    """
    p = q + 1.0
    k = np.arange(n, dtype=float)
    out = np.empty(n)
    small = k < _SERIES_FROM
    ks = k[small]
    out[small] = ks**p - (ks - q) * (ks + 1) ** q
    kl = k[~small]
    if kl.size:
        # 1 - (1 - q x)(1 + x)^q = Σ_{m>=2} (q binom(q, m-1) - binom(q, m)) x^m
        b = _binom_coeffs(q, _SERIES_TERMS + 1)
        d = q * b[:-1] - b[1:]  # d[m-1] is the coefficient of x^m, m >= 1 (d[0] = 0)
        x = 1.0 / kl
        out[~small] = kl**p * x * x * _horner(d[1:], x)
    return out


def gl_weights(q: float, n: int) -> np.ndarray:
    """Grünwald–Letnikov weights ``w_j = (-1)^j binom(q, j)``, ``j = 0..n-1``.

    The first 32 weights come from the product recurrence
    ``w_j = w_{j-1} (1 - (q+1)/j)``, the later ones from :func:`gl_weights_at`.

    Parameters
    ----------
    q : float
        Fractional order, in (0, 1].
    n : int
        Number of weights, >= 1.

    Returns
    -------
    numpy.ndarray
        Shape ``(n,)``; entry ``j`` is ``w_j`` (``w_0 = 1``).

    See Also
    --------
    gl_weights_at

    Examples
    --------
    >>> gl_weights(1.0, 4) + 0.0  # q = 1: the backward difference
    array([ 1., -1.,  0.,  0.])
    >>> gl_weights(0.5, 4)
    array([ 1.    , -0.5   , -0.125 , -0.0625])
    """
    out = np.empty(n)
    if n == 0:
        return out
    out[0] = 1.0
    m = min(n, _GL_STIRLING_FROM)
    if m > 1:
        j = np.arange(1, m, dtype=float)
        out[1:m] = np.cumprod(1.0 - (q + 1.0) / j)
    if n > m:
        out[m:] = gl_weights_at(q, np.arange(m, n, dtype=float))
    return out


def gl_weights_at(q: float, j: np.ndarray) -> np.ndarray:
    """Grünwald–Letnikov weights ``w_j`` at the given lags ``j >= 32`` (float array).

    ``w_j = Γ(j - q) / (Γ(-q) Γ(j + 1))``; the log of the ratio of the two Gamma
    functions comes from Stirling's series, written so that no large terms cancel (a
    running product would accumulate about ``sqrt(j)`` rounding errors instead). At
    ``q = 1`` every such weight is zero.

    Parameters
    ----------
    q : float
        Fractional order, in (0, 1].
    j : array_like of float
        Lags, each >= 32; any shape.

    Returns
    -------
    numpy.ndarray
        ``w_j`` for every lag, of the shape of ``j``.

    Raises
    ------
    ValueError
        If a lag is below 32 (use :func:`gl_weights` there).

    See Also
    --------
    gl_weights

    Examples
    --------
    >>> lags = np.array([32.0, 100.0])
    >>> bool(np.allclose(gl_weights_at(0.5, lags), gl_weights(0.5, 101)[[32, 100]], rtol=1e-14))
    True
    >>> np.round(gl_weights_at(0.5, lags), 8)
    array([-0.00157693, -0.00028316])
    """
    z = np.asarray(j, dtype=float)
    if np.any(z < _GL_STIRLING_FROM):
        raise ValueError(f"lags must be >= {_GL_STIRLING_FROM}")
    if q == 1.0:
        return np.zeros_like(z)
    a, b = -q, 1.0
    log_ratio = (
        (a - b) * np.log(z)
        + (z + a - 0.5) * np.log1p(a / z)
        - (z + b - 0.5) * np.log1p(b / z)
        - (a - b)
    )
    for k, c in enumerate(_STIRLING, start=1):
        log_ratio += c * ((z + a) ** (1 - 2 * k) - (z + b) ** (1 - 2 * k))
    from scipy import special  # (a stored kernel needs none of this: fomas.fractional.soe)

    return np.exp(log_ratio) / special.gamma(-q)
