r"""Distance of points to the convex hull of the leaders (SPEC §3).

:func:`hull_distance` returns the Euclidean distance of each point to the convex hull
of a set of vertices, zero inside, for any dimension ``d`` and for degenerate hulls
(coincident, collinear or coplanar vertices, ``M < d + 1``). Leading batch axes (time
samples, Monte Carlo runs) broadcast, so a whole trajectory is one call.

Two exact methods:

``"enumerate"`` (vectorized over points and batch)
    The nearest hull point lies in the relative interior of a simplex spanned by at
    most ``d + 1`` affinely independent vertices, where it is the orthogonal
    projection onto that simplex's affine hull. For every subset ``S`` of at most
    ``d + 1`` vertices the point is projected onto ``aff(S)``; negative barycentric
    coordinates are clipped to zero and renormalised, so every candidate is a point
    of the hull (never closer than the true distance) and the candidate of the
    optimal subset is the nearest point. The minimum over candidates is therefore the
    distance. A point with nonnegative barycentric coordinates in a nondegenerate
    ``(d+1)``-vertex simplex is inside, and gets exactly 0. Cost grows like
    ``C(M, d+1)``; used by ``"auto"`` while at most 300 subsets.
``"qhull"`` (one hull per batch entry)
    The vertices are reduced to their affine span (SVD, relative tolerance 1e-10):
    a point's squared distance is its squared offset from that span plus the squared
    distance, within the span, to the reduced hull. In the span the hull comes from
    :class:`scipy.spatial.ConvexHull`; points satisfying every facet inequality (to
    1e-12 of the hull's size) are inside, the others are measured against the
    facets and their faces as above.
"""

from __future__ import annotations

from functools import cache
from itertools import combinations
from math import comb
from typing import Any, Literal

import numpy as np

from fomas._checks import finite_array, one_of
from fomas.errors import InputError

__all__ = ["METHODS", "HullMethod", "hull_distance", "in_hull"]

HullMethod = Literal["auto", "enumerate", "qhull"]
METHODS: tuple[str, ...] = ("auto", "enumerate", "qhull")

_MAX_SUBSETS = 300  # "auto" enumerates up to this many vertex subsets
_CHUNK = 1 << 17  # points x subsets handled per vectorized block
_RANK_RTOL = 1e-10  # singular values below this (relative) count as a flat direction
_INSIDE_RTOL = 1e-12  # facet inequality slack, relative to the hull's size
_INSIDE_GRAM = 1e-10  # Hadamard ratio det(G)/prod(diag G) for a trusted inside test
_SOLVE_GRAM = 1e-30  # below this ratio a subset is degenerate: its first vertex is used


def hull_distance(points: Any, vertices: Any, *, method: HullMethod = "auto") -> np.ndarray:
    """Euclidean distance of each point to the convex hull of ``vertices`` (0 inside).

    Parameters
    ----------
    points : array_like
        ``(..., P, d)``: ``P`` points in ``d`` dimensions (e.g. the followers'
        positions, ``P = N``).
    vertices : array_like
        ``(..., M, d)``: the ``M >= 1`` vertices spanning the hull (the leaders'
        positions); any number, any configuration (coincident, collinear, ...).
        Leading axes of ``points`` and ``vertices`` broadcast against each other.
    method : {"auto", "enumerate", "qhull"}, default "auto"
        ``"enumerate"``, ``"qhull"`` (see :mod:`fomas.network.hull`) or ``"auto"``:
        enumerate while the number of vertex subsets is small (about ``M <= 9`` in
        3-D, ``M <= 12`` in 2-D), else qhull.

    Returns
    -------
    numpy.ndarray
        Distances of shape ``(..., P)``, in the units of the positions; exactly 0 for
        points inside a full-dimensional hull, accurate to about 1e-15 times the
        hull's size.

    Raises
    ------
    InputError
        If a coordinate is not finite, the shapes are not ``(..., P, d)`` and
        ``(..., M, d)`` with ``d >= 1``, ``M >= 1`` and broadcasting leading axes, or
        ``method`` is unknown.

    See Also
    --------
    in_hull : The same distance against a tolerance.

    Examples
    --------
    >>> square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
    >>> hull_distance([[0.5, 0.5], [2.0, 0.5], [4.0, 5.0]], square)
    array([0., 1., 5.])
    >>> hull_distance([[0.0, 1.0, 0.0]], [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])  # a segment
    array([1.])
    """
    method = one_of("method", method, METHODS)
    pts = finite_array("points", points)
    verts = finite_array("vertices", vertices)
    if pts.ndim < 2 or pts.shape[-1] < 1:
        raise InputError(f"`points` must have shape (..., P, d) with d >= 1, got shape {pts.shape}")
    if verts.ndim < 2 or verts.shape[-2] < 1:
        raise InputError(
            f"`vertices` must have shape (..., M, d) with M >= 1, got shape {verts.shape}"
        )
    d = pts.shape[-1]
    if verts.shape[-1] != d:
        raise InputError(
            f"`vertices` must be in the dimension d = {d} of `points`, got shape {verts.shape}"
        )
    try:
        batch = np.broadcast_shapes(pts.shape[:-2], verts.shape[:-2])
    except ValueError:
        raise InputError(
            f"the leading (batch) axes of `points` {pts.shape} and `vertices` "
            f"{verts.shape} do not broadcast"
        ) from None
    n_p, m = pts.shape[-2], verts.shape[-2]
    out_shape = (*batch, n_p)
    if 0 in out_shape:
        return np.zeros(out_shape)
    if verts.ndim == 2:  # one hull for every point
        P = np.broadcast_to(pts, (*batch, n_p, d)).reshape(1, -1, d)
        V = verts[None]
    else:
        P = np.broadcast_to(pts, (*batch, n_p, d)).reshape(-1, n_p, d)
        V = np.broadcast_to(verts, (*batch, m, d)).reshape(-1, m, d)
    if method == "auto":
        method = "enumerate" if _n_subsets(m, d) <= _MAX_SUBSETS else "qhull"
    if method == "enumerate":
        dist2 = _faces_dist2(P, V, _all_subsets(m, d + 1), full=d + 1)
    else:
        dist2 = np.stack([_qhull_dist2(P[b], V[b]) for b in range(V.shape[0])])
    return np.sqrt(dist2).reshape(out_shape)


def in_hull(
    points: Any, vertices: Any, *, tol: float = 1e-9, method: HullMethod = "auto"
) -> np.ndarray:
    """Whether each point lies in the convex hull of ``vertices``: distance <= ``tol``.

    Parameters
    ----------
    points : array_like
        ``(..., P, d)``: ``P`` points in ``d`` dimensions, as in :func:`hull_distance`.
    vertices : array_like
        ``(..., M, d)``: the ``M >= 1`` vertices spanning the hull; leading axes
        broadcast with those of ``points``.
    tol : float, default 1e-9
        Absolute tolerance on the distance (units of the positions), finite and
        ``>= 0``.
    method : {"auto", "enumerate", "qhull"}, default "auto"
        As in :func:`hull_distance`.

    Returns
    -------
    numpy.ndarray
        Booleans of shape ``(..., P)``: ``hull_distance(points, vertices) <= tol``.

    Raises
    ------
    InputError
        If ``tol`` is not a finite number ``>= 0``, or as :func:`hull_distance`.

    Examples
    --------
    >>> in_hull([[0.2, 0.2], [0.8, 0.8]], [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    array([ True, False])
    >>> in_hull([[0.8, 0.8]], [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], tol=0.5)
    array([ True])
    """
    try:
        tol = float(tol)
    except (TypeError, ValueError):
        tol = float("nan")
    if not (np.isfinite(tol) and tol >= 0):
        raise InputError(f"`tol` must be a finite number >= 0, got {tol!r}")
    return hull_distance(points, vertices, method=method) <= tol


# ---------------------------------------------------------------------- internals


def _n_subsets(m: int, d: int) -> int:
    return sum(comb(m, s) for s in range(1, min(d + 1, m) + 1))


@cache
def _all_subsets(m: int, max_size: int) -> tuple[np.ndarray, ...]:
    return tuple(
        np.array(list(combinations(range(m), s)), dtype=np.intp).reshape(-1, s)
        for s in range(1, min(max_size, m) + 1)
    )


def _facet_faces(simplices: np.ndarray, r: int) -> tuple[np.ndarray, ...]:
    """The distinct faces (1 to ``r`` vertices) of the hull's simplicial facets."""
    faces = []
    for s in range(1, r + 1):
        pick = np.array(list(combinations(range(r), s)), dtype=np.intp)
        f = np.sort(simplices[:, pick].reshape(-1, s), axis=1)
        faces.append(np.unique(f, axis=0))
    return tuple(faces)


def _inv_gram(E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses of the Gram matrices ``E E^T`` of ``(..., k, d)`` edge sets.

    Returns ``(inverse, trusted)``: degenerate sets get a zero inverse (their
    candidate is their first vertex, still a hull point); ``trusted`` marks those well
    enough conditioned for the inside test.
    """
    G = E @ np.swapaxes(E, -1, -2)
    k = G.shape[-1]
    scale = np.prod(np.diagonal(G, axis1=-2, axis2=-1), axis=-1)
    if k == 1:
        det = G[..., 0, 0]
        adj = np.ones_like(G)
    elif k == 2:
        a, b, c = G[..., 0, 0], G[..., 0, 1], G[..., 1, 1]
        det = a * c - b * b
        adj = np.stack([np.stack([c, -b], -1), np.stack([-b, a], -1)], -2)
    elif k == 3:
        a, b, c = G[..., 0, 0], G[..., 0, 1], G[..., 0, 2]
        e, f, i = G[..., 1, 1], G[..., 1, 2], G[..., 2, 2]
        A, B_, C = e * i - f * f, c * f - b * i, b * f - c * e
        det = a * A + b * B_ + c * C
        adj = np.stack(
            [
                np.stack([A, B_, C], -1),
                np.stack([B_, a * i - c * c, b * c - a * f], -1),
                np.stack([C, b * c - a * f, a * e - b * b], -1),
            ],
            -2,
        )
    else:
        det = np.linalg.det(G)
        adj = None
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(scale > 0, det / np.where(scale > 0, scale, 1.0), 0.0)
    usable = ratio > _SOLVE_GRAM
    trusted = ratio > _INSIDE_GRAM
    safe_det = np.where(usable, det, 1.0)
    if adj is None:
        eye = np.broadcast_to(np.eye(k), G.shape)
        inv = np.linalg.inv(np.where(usable[..., None, None], G, eye))
    else:
        inv = adj / safe_det[..., None, None]
    inv = np.where(usable[..., None, None], inv, 0.0)
    return inv, trusted


def _faces_dist2(
    P: np.ndarray, V: np.ndarray, faces: tuple[np.ndarray, ...], full: int | None
) -> np.ndarray:
    """Squared distance ``(B, P)`` from points ``(B, P, d)`` to the union of simplices.

    ``faces`` holds vertex-index arrays ``(C_s, s)``, the same for every batch entry.
    With ``full`` set, a point with nonnegative barycentric coordinates in a trusted
    ``full``-vertex simplex is inside and gets exactly 0.
    """
    n_b, n_p, _ = P.shape
    n_sub = sum(f.shape[0] for f in faces)
    cp = max(1, min(n_p, _CHUNK // max(n_sub, 1)))
    cb = max(1, _CHUNK // (cp * max(n_sub, 1)))
    out = np.empty((n_b, n_p))
    for b0 in range(0, n_b, cb):
        Vb = V[b0 : b0 + cb]
        prepared = []
        for S in faces:
            VS = Vb[:, S, :]  # (b, C, s, d)
            v0 = VS[:, :, 0, :]
            if S.shape[1] == 1:
                prepared.append((v0, None, None, None))
                continue
            E = VS[:, :, 1:, :] - v0[:, :, None, :]  # (b, C, k, d)
            inv, trusted = _inv_gram(E)
            prepared.append((v0, E, inv, trusted if S.shape[1] == full else None))
        for p0 in range(0, n_p, cp):
            out[b0 : b0 + cb, p0 : p0 + cp] = _block_dist2(P[b0 : b0 + cb, p0 : p0 + cp], prepared)
    return out


def _block_dist2(P: np.ndarray, prepared: list[tuple[Any, ...]]) -> np.ndarray:
    # Component-wise arithmetic on (b, p, C) arrays: d and k are tiny, and this is
    # several times faster than einsum over short axes.
    d = P.shape[-1]
    best = np.full(P.shape[:2], np.inf)
    for v0, E, inv, trusted in prepared:
        r = [P[:, :, None, j] - v0[:, None, :, j] for j in range(d)]  # p - v0, (b, p, C)
        if E is None:
            d2 = sum(x * x for x in r)
        else:
            k = E.shape[2]
            Ej = [[E[:, None, :, i, j] for j in range(d)] for i in range(k)]
            Er = [sum(Ej[i][j] * r[j] for j in range(d)) for i in range(k)]
            lam = [sum(inv[:, None, :, i, m] * Er[m] for m in range(k)) for i in range(k)]
            w0 = 1.0 - sum(lam)
            if trusted is not None:
                inside = trusted[:, None, :] & (w0 >= 0)
                for x in lam:
                    inside &= x >= 0
            lam = [np.maximum(x, 0.0) for x in lam]
            total = np.maximum(w0, 0.0) + sum(lam)  # >= 1: some weight is positive
            lam = [x / total for x in lam]
            d2 = np.zeros(r[0].shape)
            for j in range(d):
                diff = r[j] - sum(lam[i] * Ej[i][j] for i in range(k))  # p - (a hull point)
                d2 += diff * diff
            if trusted is not None:
                d2[inside] = 0.0
        best = np.minimum(best, d2.min(axis=-1))
    return best


def _qhull_dist2(P: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Squared distances ``(P,)`` to the hull of one vertex set ``(M, d)``."""
    d = V.shape[1]
    c = V.mean(axis=0)
    X = V - c
    Y = P - c
    _, sv, Vt = np.linalg.svd(X, full_matrices=False)
    size = float(sv[0])
    r = int(np.count_nonzero(sv > _RANK_RTOL * size)) if size > 0 else 0
    if r == 0:  # all vertices coincide
        return np.einsum("pd,pd->p", Y, Y)
    if r < d:
        Q = Vt[:r]
        Xr, Yr = X @ Q.T, Y @ Q.T
        perp = Y - Yr @ Q
        perp2 = np.einsum("pd,pd->p", perp, perp)
    else:
        Xr, Yr, perp2 = X, Y, np.zeros(P.shape[0])
    if r == 1:
        x = Yr[:, 0]
        gap = np.maximum(np.maximum(Xr.min() - x, x - Xr.max()), 0.0)
        return perp2 + gap * gap
    from scipy.spatial import ConvexHull, QhullError  # here: its import costs 0.2 s

    try:
        hull = ConvexHull(Xr)
    except QhullError:  # pragma: no cover - qhull refusing a rank-checked set is rare
        return _faces_dist2(P[None], V[None], _all_subsets(V.shape[0], d + 1), d + 1)[0]
    eq = hull.equations
    inside = np.all(Yr @ eq[:, :-1].T + eq[:, -1] <= _INSIDE_RTOL * size, axis=1)
    in2 = np.zeros(P.shape[0])
    out = ~inside
    if np.any(out):
        faces = _facet_faces(hull.simplices, r)
        in2[out] = _faces_dist2(Yr[out][None], Xr[None], faces, full=None)[0]
    return perp2 + in2
