r"""Starting (correction) weights for solutions that behave like ``t^q`` at ``t = 0``.

Near ``t = 0`` the solution of a Caputo system is ``y(t) = y_0 + Σ c_{jk} t^{j + kq}``,
so ``F(t, y(t))`` carries the non-smooth powers ``t^q, t^{2q}, ...``. The rectangle and
trapezoid product rules are exact only for constants (and linear functions), so these
powers cost them their order at the start: the error at ``t = h`` is ``O(h^{2q})``,
which caps the max-norm order near ``2q`` (1 at ``q = 1/2``).

Lubich's remedy, on the uniform grid: add ``Σ_{j=1}^{s} W_{n+1,j} F_j`` to step
``n + 1``, with the weights chosen so that the corrected rule is exact for
``F(t) = t^{γ_k}``, ``γ_k = k q < 1`` (at most :data:`MAX_EXPONENTS` of them):
``Σ_j W_{n+1,j} t_j^{γ_k} = I^q[t^{γ_k}](t_{n+1}) - Q_{n+1}[t^{γ_k}]``. The quadrature
error on the right is computed on the fly by pushing the monomials through the very
same history (direct or sum-of-exponentials) as extra "probe" states, so it costs
``s`` states per order and no memory that grows with the run. During the first ``s``
steps the newest node enters the corrector's correction and the corrector is
iterated (the start is then implicit).

What it assumes: ``F(t, y(t))`` has the expansion above near ``t = 0`` (true for
smooth ``F`` and a smooth forcing). Right-hand sides that are not smooth there (an
input that jumps in the first steps) gain nothing from it; it uses only the first
``s`` nodes, so it cannot affect what happens later than their influence.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from fomas._jit import NJIT_ALLOC as _JIT
from fomas._jit import Bound
from fomas.fractional._kernels import PeceState, push_pece
from fomas.fractional.history import Groups, PeceHistory, _contiguous, _pad, rect_row

__all__ = [
    "MAX_EXPONENTS",
    "CorrState",
    "StartCorrection",
    "corr_add",
    "corr_begin",
    "start_exponents",
]

MAX_EXPONENTS = 4
START_ITERATIONS = 2  # extra corrector iterations during the first s steps


class CorrState(NamedTuple):
    """The start correction as its kernels take it (``G`` orders, ``S`` nodes, ``p`` probes).

    Built by :class:`StartCorrection` (its ``state``), or as a typed placeholder by
    :meth:`StartCorrection.placeholder`. The kernels write ``p_rect``, ``p_trap``, ``x``,
    ``WR``, ``WT`` and ``fstore`` in place; the other fields are fixed.

    Parameters
    ----------
    s : numpy.ndarray of int64, shape (G,)
        Number of exactness conditions (correction nodes) per order; 0 where the order
        needs no correction (``q = 1``).
    probe : numpy.ndarray of int64, shape (G, S)
        Probe of each condition, -1 where the quadrature error is zero exactly
        (``t^0`` and ``t^1``).
    gamma : numpy.ndarray, shape (p,)
        The probes' powers ``γ``.
    pexp : numpy.ndarray, shape (p,)
        ``γ + q``, the power of ``I^q[t^γ]``.
    c_int : numpy.ndarray, shape (p,)
        ``Γ(γ+1)/Γ(γ+q+1)``, so that ``I^q[t^γ](t) = c_int t^{γ+q}``.
    newest : numpy.ndarray, shape (p,)
        The newest node's weight in the probes' corrector (zeros for ``"rect"``).
    Minv : numpy.ndarray, shape (G, S, S, S)
        ``Minv[g, m-1, :m, :m]`` inverts ``M[k, j] = t_j^{γ_k}`` for the first ``m``
        conditions and nodes ``j = 0..m-1``.
    p_rect, p_trap : numpy.ndarray, shape (p,)
        The probes' rectangle and trapezoid sums of the step.
    WR, WT : numpy.ndarray, shape (G, S)
        The correction weights of the step: predictor (rectangle) and corrector
        (trapezoid).
    x : numpy.ndarray, shape (p,)
        The probes' node values ``(n h)^γ``.
    group : numpy.ndarray of int64, shape (d,)
        Group (order) of each of the stepper's ``d`` states.
    fstore : numpy.ndarray, shape (S, d)
        The first ``S`` right-hand sides ``F_0 .. F_{S-1}``.
    P : PeceState
        The probes' history (a :class:`fomas.fractional.history.PeceHistory`'s state).
    h : float
        Step size in seconds.

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.fractional.history import Groups
    >>> groups = Groups.from_orders(np.array([0.5, 1.0]))
    >>> C = StartCorrection("trap", groups, 0.1, 10, "direct", 32, 1e-12).state
    >>> C.s.tolist(), C.gamma.tolist(), C.WT.shape, C.fstore.shape
    ([3, 0], [0.5], (2, 3), (3, 2))
    """

    s: np.ndarray
    probe: np.ndarray
    gamma: np.ndarray
    pexp: np.ndarray
    c_int: np.ndarray
    newest: np.ndarray
    Minv: np.ndarray
    p_rect: np.ndarray
    p_trap: np.ndarray
    WR: np.ndarray
    WT: np.ndarray
    x: np.ndarray
    group: np.ndarray
    fstore: np.ndarray
    P: PeceState
    h: float


def start_exponents(q: float) -> np.ndarray:
    """The corrected powers ``γ = k q < 1`` (non-integer), at most ``MAX_EXPONENTS``.

    Parameters
    ----------
    q : float
        Fractional order, in (0, 1].

    Returns
    -------
    numpy.ndarray
        The powers ``k q`` for ``k = 1 .. MAX_EXPONENTS`` that are below 1 and not
        integers, increasing; empty at ``q = 1``.

    Examples
    --------
    >>> start_exponents(0.3)
    array([0.3, 0.6, 0.9])
    >>> start_exponents(0.5), start_exponents(1.0)
    (array([0.5]), array([], dtype=float64))
    """
    if q >= 1.0:
        return np.zeros(0)
    k = np.arange(1, MAX_EXPONENTS + 1)
    g = k * q
    g = g[(g < 1.0 - 1e-12) & (np.abs(g - np.round(g)) > 1e-12)]
    return g


class StartCorrection:
    """Probe histories and Vandermonde inverses for one stepper (``kind``: its method).

    Per order ``q`` the exactness conditions are, in this order: ``t^0`` (the rule must
    stay exact for constants), the powers ``γ_k = k q < 1``, and for the trapezoid
    ``t^1``. With ``m`` nodes available (nodes ``0 .. m-1``) the first ``m`` conditions
    are imposed, so the fractional powers are corrected from the first step on.

    Parameters
    ----------
    kind : {"rect", "trap", "pece"}
        The method's start kind (``Method.start_kind``): ``"rect"`` for the rectangle
        rule; ``"trap"`` (or ``"pece"``) for the trapezoid corrector, which adds the
        condition ``t^1`` and a corrector correction.
    groups : fomas.fractional.history.Groups
        The orders of the stepper's ``d`` states.
    h : float
        Step size in seconds, > 0.
    n_steps : int
        Number of steps of the run (sizes the probes' history).
    strategy : {"direct", "soe"}
        Strategy of the probes' history: that of the stepper's history.
    window : int
        Window of the probes' history.
    tol : float
        Relative accuracy of the probes' ``"soe"`` kernel.

    Attributes
    ----------
    active : bool
        Whether any order needs a correction (false when every ``q`` is 1); when false
        the other arrays below are not built.
    s : numpy.ndarray of int64, shape (G,)
        Number of conditions per order.
    S : int
        Largest of ``s``: the correction involves the nodes ``0 .. S-1``.
    state : CorrState
        The arrays as the kernels take them.
    WR, WT : numpy.ndarray, shape (G, S)
        The predictor and corrector weights of the current step (set by
        :meth:`begin`).

    Examples
    --------
    >>> import numpy as np
    >>> from fomas.fractional.history import Groups
    >>> groups = Groups.from_orders(np.array([0.5]))
    >>> corr = StartCorrection("trap", groups, 0.1, 10, "direct", 32, 1e-12)
    >>> corr.active, corr.s.tolist()  # conditions t^0, t^(1/2), t^1
    (True, [3])
    >>> corr.begin(0, np.ones(1))  # step 0: weights of step 1
    >>> np.round(corr.WT, 6)  # two nodes known to the corrector: t^0 and t^(1/2) imposed
    array([[-0.042366,  0.042366,  0.      ]])
    >>> StartCorrection("trap", Groups.from_orders(np.array([1.0])), 0.1, 10,
    ...                 "direct", 32, 1e-12).active
    False
    """

    def __init__(
        self,
        kind: str,
        groups: Groups,
        h: float,
        n_steps: int,
        strategy: str,
        window: int,
        tol: float,
    ):
        self.kind = kind
        G = groups.n_groups
        conds = []
        for q in groups.q:
            frac = start_exponents(float(q))
            if frac.size == 0:
                conds.append(np.zeros(0))
                continue
            c = [0.0, *frac.tolist()] + ([1.0] if kind in ("pece", "trap") else [])
            conds.append(np.asarray(c))
        self.s = np.array([c.size for c in conds], dtype=np.int64)
        S = int(self.s.max(initial=0))
        self.S = S
        self.active = S > 0
        if not self.active:
            return
        self.expo = np.zeros((G, S))
        self.probe = np.full((G, S), -1, dtype=np.int64)  # probe index, -1: r = 0 exactly
        pq, pgam = [], []
        for g, c in enumerate(conds):
            self.expo[g, : c.size] = c
            for k, gam in enumerate(c):
                if 0.0 < gam < 1.0:
                    self.probe[g, k] = len(pq)
                    pq.append(groups.q[g])
                    pgam.append(gam)
        self.probe_gamma = np.asarray(pgam)
        self.probe_q = np.asarray(pq)
        # I^q[t^γ](t) = Γ(γ+1)/Γ(γ+q+1) t^{γ+q}
        self.cI = np.array(
            [math.gamma(g + 1) / math.gamma(g + q + 1) for g, q in zip(pgam, pq, strict=True)]
        )
        self.probe_exp = self.probe_gamma + self.probe_q
        pgroups = Groups.from_orders(self.probe_q)
        self.hist = PeceHistory(pgroups, h, n_steps, strategy=strategy, window=window, tol=tol)
        if kind == "rect":  # its rectangle sums as a rectangle history rounds them
            K = self.hist.layout.window
            self.hist.Lr = _pad([rect_row(float(q), h, K) for q in pgroups.q], K)
            self.hist.state = self.hist._make_state()
        self.newest = self.hist.newest if kind in ("pece", "trap") else np.zeros(len(pq))
        # Minv[g, m-1, :m, :m] inverts M[k, j] = t_j^{γ_k} (nodes j = 0..m-1, 0^0 = 1)
        self.Minv = np.zeros((G, S, S, S))
        for g, c in enumerate(conds):
            for m in range(1, c.size + 1):
                tj = h * np.arange(m)
                with np.errstate(divide="ignore"):
                    M = np.where(c[:m, None] == 0.0, 1.0, tj[None, :] ** c[:m, None])
                self.Minv[g, m - 1, :m, :m] = np.linalg.inv(M)
        self.h = h
        self.fstore = np.zeros((S, groups.group.size))  # row j: the right-hand side of node j
        self.WR = np.zeros((G, S))
        self.WT = np.zeros((G, S))
        self.pR = np.zeros(len(pq))
        self.pT = np.zeros(len(pq))
        self.x = np.zeros(len(pq))
        self.group = groups.group
        self._begin = Bound(corr_begin)
        self.state = CorrState(
            self.s,
            self.probe,
            self.probe_gamma,
            self.probe_exp,
            self.cI,
            self.newest,
            self.Minv,
            self.pR,
            self.pT,
            self.WR,
            self.WT,
            self.x,
            self.group,
            self.fstore,
            self.hist.state,
            self.h,
        )  # the arrays are never replaced: built once

    def begin(self, n: int, f: np.ndarray) -> None:
        """Step ``n``'s start: keep ``F_n``, push the probes, set ``WR``, ``WT`` of step ``n+1``.

        Parameters
        ----------
        n : int
            Index of the step that starts (from ``t_n`` to ``t_{n+1}``).
        f : numpy.ndarray, shape (d,)
            The right-hand side ``F_n = F(t_n, y_n)``, flattened; kept while ``n < S``.
        """
        self._begin.call(n, _contiguous(f), self.state)
        self.hist.count = n + 1

    @staticmethod
    def placeholder(d: int) -> CorrState:
        """A typed state that is never read (no start correction).

        Parameters
        ----------
        d : int
            Number of states (``fstore`` gets shape ``(0, d)``).

        Returns
        -------
        CorrState
            Arrays of the dtypes and ranks that the kernels expect, with ``S = 0``
            nodes.
        """
        z0, z1, z2 = np.zeros(1), np.zeros(1, dtype=np.int64), np.zeros((1, 1))
        P = PeceState(z2, 1, False, 1, z2, z2, z2, z1, z2, z2, z2, z2, z2, z2, z2, z2, z1)
        i2 = np.zeros((1, 1), dtype=np.int64)
        return CorrState(
            z1, i2, z0, z0, z0, z0, np.zeros((1, 1, 1, 1)), z0, z0, z2, z2, z0, z1,
            np.zeros((0, d)), P, 1.0,
        )  # fmt: skip


@nb.njit(**_JIT)
def probe_nodes(n, h, gamma, x):
    """The probes' node ``n``: ``x_k = (n h)^{γ_k}`` (one implementation for every path)."""
    for k in range(x.size):
        x[k] = (n * h) ** gamma[k]


@nb.njit(**_JIT)
def corr_begin(n, f, C):
    """Step ``n``'s start (see :meth:`StartCorrection.begin`): one kernel for every path."""
    if n < C.fstore.shape[0]:
        for i in range(f.size):
            C.fstore[n, i] = f[i]
    probe_nodes(n, C.h, C.gamma, C.x)
    push_pece(C.x, n, C.P, C.p_rect, C.p_trap)
    corr_weights(n, C)


@nb.njit(**_JIT)
def corr_weights(n, C):
    """Weights of step n+1 from the probes' rectangle sums ``pR`` and trapezoid ``pT``."""
    s, probe, pgam, pexp, cI, newest, Minv = (
        C.s,
        C.probe,
        C.gamma,
        C.pexp,
        C.c_int,
        C.newest,
        C.Minv,
    )
    pR, pT, WR, WT = C.p_rect, C.p_trap, C.WR, C.WT
    t1 = (n + 1) * C.h
    G = s.size
    S = Minv.shape[1]
    rR = np.zeros(S)
    rT = np.zeros(S)
    for g in range(G):
        sg = s[g]
        if sg == 0:
            continue
        for k in range(sg):
            p = probe[g, k]
            if p < 0:
                rR[k] = 0.0
                rT[k] = 0.0
            else:
                ex = cI[p] * t1 ** pexp[p]
                rR[k] = ex - pR[p]
                rT[k] = ex - (pT[p] + newest[p] * t1 ** pgam[p])
        mR = min(n + 1, sg)  # nodes 0..n are known to the predictor
        mT = min(n + 2, sg)  # the corrector also has the newest node n + 1
        for j in range(sg):
            WR[g, j] = 0.0
            WT[g, j] = 0.0
        for j in range(mR):
            acc = 0.0
            for k in range(mR):
                acc += Minv[g, mR - 1, j, k] * rR[k]
            WR[g, j] = acc
        for j in range(mT):
            acc = 0.0
            for k in range(mT):
                acc += Minv[g, mT - 1, j, k] * rT[k]
            WT[g, j] = acc


@nb.njit(**_JIT)
def corr_add(n, W, C, fnew, out):
    """``out[i] += Σ_j W[g_i, j] F_j[i]`` over nodes ``j``; node ``n + 1`` is ``fnew``.

    ``W`` is ``C.WR`` (the predictor's weights) or ``C.WT`` (the corrector's).
    """
    s, group, fstore = C.s, C.group, C.fstore
    d = out.size
    for i in range(d):
        g = group[i]
        acc = 0.0
        for j in range(s[g]):
            w = W[g, j]
            if w != 0.0:
                acc += w * (fnew[i] if j == n + 1 else fstore[j, i])
        out[i] += acc
