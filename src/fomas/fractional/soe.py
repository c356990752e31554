r"""Sum-of-exponentials (SOE) compression of the fractional memory kernels.

Both kernels that the steppers convolve with have a Laplace representation,
``k(τ) = ∫_0^∞ e^{-sτ} μ(s) ds``, and a quadrature of it in ``s`` gives
``k(τ) ≈ Σ_l w_l e^{-λ_l τ}`` uniformly on ``[τ_min, τ_max]``:

* the product-integration kernel ``τ^{q-1}/Γ(q)`` (``μ(s) = s^{-q} sin(πq)/π``),
  on ``τ in [n0 h, T]``;
* the Grünwald–Letnikov weights ``w_j = (-1)^j binom(q, j)`` as a function of the
  integer lag ``j`` (``μ(s) = -(e^s - 1)^q sin(πq)/π``), on ``j in [n0 + 1, N]``.

The quadrature is Gauss–Jacobi on ``[0, s_0]`` (weight ``s^a``, so the algebraic
behaviour at ``s = 0`` is integrated exactly) followed by composite Gauss–Legendre
panels in ``x = log s`` up to ``s_max = L / τ_min``, where ``e^{-L}`` is below the
tolerance (the construction of Jiang, Zhang, Zhang and Zhang, 2017, and of
Baffet–Hesthaven). The rule is refined until the relative error, measured on a dense
logarithmic grid of ``τ`` (every integer lag up to 2000 for the discrete kernel), is
below the requested tolerance; the measured error is kept in
:attr:`SOEKernel.max_rel_error`. Kernels are cached by their arguments (Monte Carlo
runs build each one once), in the process and on disk, beside fomas's compiled kernels
(:func:`fomas.compose.cache_dir`, keyed by this module's source and the numpy and scipy
versions: a run that finds its kernel there loads the very arrays the fit gave and
imports no scipy for it); their arrays are read-only. Each mode is then advanced
exactly over a step, so a history of any length costs ``O(P)`` work and memory per
state.
"""

from __future__ import annotations

import math
import os
import tempfile
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from fomas.errors import InputError
from fomas.fractional.weights import gl_weights, gl_weights_at

_GL_HEAD = 64  # lags below this are taken from the recurrence

__all__ = ["SOEKernel", "gl_soe", "power_law_soe"]


@dataclass(frozen=True)
class SOEKernel:
    """``k(τ) ≈ Σ_l weights[l] exp(-rates[l] τ)`` on ``[tau_min, tau_max]``.

    Built by :func:`power_law_soe` (``τ`` a time in seconds) and :func:`gl_soe` (``τ`` an
    integer lag, in steps); calling the kernel evaluates the sum. The arrays of a built
    kernel are read-only.

    Parameters
    ----------
    rates : numpy.ndarray, shape (P,)
        Decay rates ``λ_l >= 0`` of the ``P`` modes, in the inverse unit of ``τ`` (1/s
        for :func:`power_law_soe`, per step for :func:`gl_soe`).
    weights : numpy.ndarray, shape (P,)
        Weights ``w_l`` of the modes.
    tau_min, tau_max : float
        The interval of ``τ`` on which the approximation holds.
    tol : float
        Relative accuracy that was requested.
    max_rel_error : float
        Largest relative error measured on the fitting grid of ``[tau_min, tau_max]``.

    See Also
    --------
    power_law_soe, gl_soe

    Examples
    --------
    >>> import numpy as np
    >>> k = power_law_soe(0.5, 0.01, 10.0, tol=1e-8)  # τ^(-1/2)/Γ(1/2) on [0.01 s, 10 s]
    >>> k.n_modes > 0, k.max_rel_error <= k.tol
    (True, True)
    >>> tau = np.array([0.01, 1.0, 10.0])
    >>> bool(np.allclose(k(tau), tau**-0.5 / np.sqrt(np.pi), rtol=1e-8, atol=0.0))
    True
    """

    rates: np.ndarray
    weights: np.ndarray
    tau_min: float
    tau_max: float
    tol: float
    max_rel_error: float

    @property
    def n_modes(self) -> int:
        """Number of exponential modes."""
        return int(self.rates.size)

    def __call__(self, tau: np.ndarray | float) -> np.ndarray:
        """Evaluate the approximation at ``tau`` (any shape; the result has its shape)."""
        tau = np.asarray(tau, dtype=float)
        return np.exp(-np.multiply.outer(tau, self.rates)) @ self.weights


def _nodes(a: float, smooth, s0: float, s_max: float, n_jac: int, n_leg: int, width: float):
    """Quadrature nodes/weights for ∫_0^{s_max} e^{-sτ} s^a smooth(s) ds."""
    from scipy import special  # (only where a kernel is fitted: not when it is stored)

    x, w = special.roots_jacobi(n_jac, 0.0, a)
    s_j = 0.5 * s0 * (1.0 + x)
    w_j = (0.5 * s0) ** (1.0 + a) * w * smooth(s_j)
    lo, hi = math.log(s0), math.log(s_max)
    n_pan = max(1, math.ceil((hi - lo) / width))
    edges = np.linspace(lo, hi, n_pan + 1)
    gx, gw = np.polynomial.legendre.leggauss(n_leg)
    mid = 0.5 * (edges[1:] + edges[:-1])[:, None]
    half = 0.5 * (edges[1:] - edges[:-1])[:, None]
    xs = (mid + half * gx).ravel()
    ws = (half * gw).ravel()
    s_l = np.exp(xs)
    w_l = ws * s_l ** (1.0 + a) * smooth(s_l)  # ds = s dx
    return np.concatenate([s_j, s_l]), np.concatenate([w_j, w_l])


@lru_cache(maxsize=1)
def _stamp() -> str:
    """What a stored kernel depends on beyond its arguments: this module's and the
    weights' source, and the numpy and scipy versions (the fit's quadrature rules)."""
    import hashlib
    from importlib import metadata

    h = hashlib.sha256()
    for mod in (Path(__file__), Path(__file__).with_name("weights.py")):
        h.update(mod.read_bytes())
    for dist in ("numpy", "scipy"):
        try:
            h.update(metadata.version(dist).encode())
        except metadata.PackageNotFoundError:  # pragma: no cover - a broken install
            h.update(b"?")
    return h.hexdigest()[:16]


def _stored(kind: str, args: tuple[float, ...], build) -> SOEKernel:
    """``build()``, kept on disk (the module docstring): loaded where it was stored, else
    built and stored (atomically; where the directory cannot be written, only built)."""
    try:
        from fomas.compose import cache_dir

        name = "-".join([kind, *(float(a).hex() for a in args), _stamp()])
        path = cache_dir() / "soe" / f"{name}.npz"
    except OSError:
        return build()
    try:
        # the file opened here: numpy leaves it open when the archive is damaged
        with open(path, "rb") as fh, np.load(fh) as z:
            rates, weights, meta = z["rates"], z["weights"], z["meta"]
        if rates.dtype == weights.dtype == meta.dtype == np.float64 and meta.shape == (4,):
            rates.setflags(write=False)
            weights.setflags(write=False)
            lo, hi, tol, err = (float(v) for v in meta)
            return SOEKernel(rates, weights, lo, hi, tol, err)
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
        pass  # not there (or not readable, a damaged archive included): built
    ker = build()
    meta = np.array([ker.tau_min, ker.tau_max, ker.tol, ker.max_rel_error])
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, rates=ker.rates, weights=ker.weights, meta=meta)
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
    except OSError:
        pass  # a read-only cache: built again next time
    return ker


def _fit(a, smooth, scale, exact, grid, tau_min, tau_max, tol, *, discrete):
    """Refine the quadrature until the max relative error on ``grid`` is <= tol."""
    ref = exact(grid)
    L = -math.log(tol) + 6.0
    s0 = 1.0 / tau_max
    s_max = L / tau_min
    best = None
    for n_jac, n_leg, width in (
        (8, 6, 2.0),
        (10, 8, 2.0),
        (12, 8, 1.5),
        (14, 10, 1.5),
        (16, 10, 1.0),
        (20, 12, 1.0),
        (24, 14, 0.75),
        (30, 16, 0.5),
    ):
        if s_max <= s0:
            s_max = 4.0 * s0
        s, w = _nodes(a, smooth, s0, s_max, n_jac, n_leg, width)
        w = scale * w
        # drop modes that cannot matter on [tau_min, tau_max]
        keep = np.abs(w) * np.exp(-s * tau_min) > 1e-3 * tol * np.abs(ref).min()
        s, w = s[keep], w[keep]
        approx = np.exp(-np.multiply.outer(grid, s)) @ w
        err = float(np.max(np.abs(approx - ref) / np.abs(ref)))
        best = (s, w, err)
        if err <= tol:
            break
    s, w, err = best
    if err > tol:
        raise InputError(
            f"`tol` = {tol:g} is below what the sum-of-exponentials kernel reaches on "
            f"[{tau_min:g}, {tau_max:g}] (best {err:.2g}); use `tol` >= 1e-14"
            + (" or history='direct'" if not discrete else "")
        )
    s.setflags(write=False)
    w.setflags(write=False)
    return SOEKernel(s, w, float(tau_min), float(tau_max), float(tol), err)


def _log_grid(lo: float, hi: float, n: int = 2000) -> np.ndarray:
    return np.unique(np.concatenate([np.geomspace(lo, hi, n), [lo, hi]]))


@lru_cache(maxsize=256)
def power_law_soe(q: float, tau_min: float, tau_max: float, tol: float = 1e-12) -> SOEKernel:
    """SOE approximation of ``τ^{q-1}/Γ(q)`` on ``[tau_min, tau_max]``.

    The kernel of the product-integration schemes, with ``τ`` the time lag in seconds.
    At ``q = 1`` the kernel is the constant 1: one mode of rate 0, exact. Results are
    cached by the arguments.

    Parameters
    ----------
    q : float
        Fractional order, in (0, 1].
    tau_min : float
        Smallest lag in seconds, > 0 (the steppers use ``window * h``).
    tau_max : float
        Largest lag in seconds, > ``tau_min`` (the steppers use ``n_steps * h``).
    tol : float, optional
        Relative accuracy required on the whole interval.

    Returns
    -------
    SOEKernel
        Rates in 1/s and weights of the modes, with the measured error.

    Raises
    ------
    fomas.errors.InputError
        If ``q`` is outside (0, 1], ``0 < tau_min < tau_max`` does not hold, or ``tol``
        is below what the quadrature reaches.

    Examples
    --------
    >>> k = power_law_soe(0.5, 1e-3, 10.0)
    >>> bool(abs(k(0.25) - 0.25**-0.5 / np.sqrt(np.pi)) < 1e-11 * 2 / np.sqrt(np.pi))
    True
    """
    if not 0.0 < q <= 1.0:
        raise InputError(f"`q` must be in (0, 1], got {q!r}")
    if not 0.0 < tau_min < tau_max:
        raise InputError(f"need 0 < `tau_min` < `tau_max`, got {tau_min!r}, {tau_max!r}")
    if q == 1.0:  # the kernel is the constant 1: one mode, exact
        return SOEKernel(np.zeros(1), np.ones(1), tau_min, tau_max, tol, 0.0)
    scale = math.sin(math.pi * q) / math.pi
    exact = lambda t: t ** (q - 1.0) / math.gamma(q)  # noqa: E731
    return _stored(
        "power",
        (q, tau_min, tau_max, tol),
        lambda: _fit(
            -q,
            np.ones_like,
            scale,
            exact,
            _log_grid(tau_min, tau_max),
            tau_min,
            tau_max,
            tol,
            discrete=False,
        ),
    )


def _gl_smooth(q: float):
    def smooth(s: np.ndarray) -> np.ndarray:
        # ((e^s - 1)/s)^q, with the s -> 0 limit 1
        return np.exp(q * np.log(np.expm1(s) / s))

    return smooth


@lru_cache(maxsize=256)
def gl_soe(q: float, j_min: int, j_max: int, tol: float = 1e-12) -> SOEKernel:
    """SOE approximation of the Grünwald–Letnikov weights ``w_j``, ``j_min <= j <= j_max``.

    ``w_j = (-1)^j binom(q, j)`` as a function of the integer lag ``j`` (in steps), fitted
    at every lag from ``j_min`` to ``j_min + 2000`` and on a logarithmic grid beyond.
    Results are cached by the arguments.

    Parameters
    ----------
    q : float
        Fractional order, in (0, 1) (at ``q = 1`` the weights vanish beyond lag 1).
    j_min : int
        Smallest lag, >= 1 (the steppers use ``window + 1``).
    j_max : int
        Largest lag, > ``j_min`` (the steppers use ``n_steps + 1``).
    tol : float, optional
        Relative accuracy required at every lag.

    Returns
    -------
    SOEKernel
        Rates (per step) and weights of the modes, with the measured error.

    Raises
    ------
    fomas.errors.InputError
        If ``q`` is outside (0, 1), ``1 <= j_min < j_max`` does not hold, or ``tol`` is
        below what the quadrature reaches.

    Examples
    --------
    >>> k = gl_soe(0.7, 33, 10**5)
    >>> w = gl_weights(0.7, 1001)
    >>> bool(abs(k(1000.0) / w[1000] - 1) < 1e-12)
    True
    """
    if not 0.0 < q < 1.0:
        raise InputError(f"`q` must be in (0, 1) for a Grünwald–Letnikov history, got {q!r}")
    j_min, j_max = int(j_min), int(j_max)
    if not 1 <= j_min < j_max:
        raise InputError(f"need 1 <= `j_min` < `j_max`, got {j_min}, {j_max}")
    return _stored("gl", (q, j_min, j_max, tol), lambda: _gl_fit(q, j_min, j_max, tol))


def _gl_fit(q: float, j_min: int, j_max: int, tol: float) -> SOEKernel:
    dense = np.arange(j_min, min(j_max, j_min + 2000) + 1, dtype=float)
    grid = np.unique(np.concatenate([dense, np.round(_log_grid(j_min, j_max))]))
    head = gl_weights(q, _GL_HEAD)

    def exact(j):
        j = np.asarray(j, dtype=float)
        out = np.empty_like(j)
        small = j < _GL_HEAD
        out[small] = head[j[small].astype(np.int64)]
        out[~small] = gl_weights_at(q, j[~small])
        return out

    scale = -math.sin(math.pi * q) / math.pi
    return _fit(
        q, _gl_smooth(q), scale, exact, grid, float(j_min), float(j_max), tol, discrete=True
    )
