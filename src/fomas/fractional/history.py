"""History (memory) of the fractional steppers: direct sums and compressed ones.

A *history* turns the node values ``x_0..x_n`` of a scheme (right-hand sides for the
product-integration methods, ``y_j - y_0`` for Grünwald–Letnikov) into the
convolution sum that the next step needs. Two strategies share one implementation:

``"direct"``
    the exact sum over all nodes: ``O(n)`` work per step and ``O(N)`` memory. It is
    the reference that the fast strategy is tested against.
``"soe"``
    the last ``window`` nodes exactly, everything older through a sum-of-exponentials
    compression of the kernel (:mod:`fomas.fractional.soe`), with each mode advanced
    exactly over a step: ``O(window + P)`` work and memory per state, independent of
    the number of steps, and the same result as ``"direct"`` up to the kernel's
    relative tolerance.

States may have different orders ``q``; states of equal order form a *group* that
shares one row of every table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fomas._jit import Bound
from fomas.fractional import _kernels as kernels
from fomas.fractional._kernels import PeceState, SingleState
from fomas.fractional.soe import gl_soe, power_law_soe
from fomas.fractional.weights import (
    gl_weights,
    rect_weights,
    trap_first_weights,
    trap_weights,
)

__all__ = ["Groups", "PeceHistory", "PeceState", "SingleHistory", "SingleState"]


def phi01(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``φ0(z) = ∫_0^1 e^{-zu} du`` and ``φ1(z) = ∫_0^1 u e^{-zu} du`` without cancellation."""
    z = np.asarray(z, dtype=float)
    phi0 = np.where(z > 0, -np.expm1(-z) / np.where(z > 0, z, 1.0), 1.0)
    big = z >= 0.5
    zb = np.where(big, z, 1.0)
    phi1_big = (-np.expm1(-zb) - zb * np.exp(-zb)) / (zb * zb)
    # series: φ1(z) = Σ_k (-z)^k / (k! (k + 2)), |z| < 0.5: 24 terms reach 1e-30
    zs = np.where(big, 0.0, z)
    acc = np.zeros_like(zs)
    term = np.ones_like(zs)
    for k in range(24):
        acc += term / (k + 2)
        term = term * (-zs) / (k + 1)
    return phi0, np.where(big, phi1_big, acc)


def rect_row(q: float, h: float, K: int) -> np.ndarray:
    """The rectangle window weights of a :class:`SingleHistory`, reversed (its rounding)."""
    Lw = rect_weights(q, K) * h**q / math.gamma(q + 1.0)  # Lw[m]: node n - m
    return Lw[::-1].copy()


@dataclass(frozen=True)
class Groups:
    """States grouped by their order: ``q[group[i]]`` is the order of state ``i``.

    Parameters
    ----------
    q : numpy.ndarray, shape (G,)
        The distinct orders, each in (0, 1] (sorted when built by :meth:`from_orders`).
    group : numpy.ndarray of int64, shape (d,)
        Group of each of the ``d`` (flattened) states, in ``0 .. G-1``.

    Examples
    --------
    >>> import numpy as np
    >>> g = Groups.from_orders(np.array([0.5, 1.0, 0.5]))
    >>> g.q.tolist(), g.group.tolist(), g.n_groups
    ([0.5, 1.0], [0, 1, 0], 2)
    """

    q: np.ndarray  # (G,)
    group: np.ndarray  # (d,) int64

    @classmethod
    def from_orders(cls, q_flat: np.ndarray) -> Groups:
        """The groups of states whose orders are ``q_flat``.

        Parameters
        ----------
        q_flat : array_like of float, shape (d,)
            Order of each state (flattened).

        Returns
        -------
        Groups
            One group per distinct order, in increasing order of ``q``.
        """
        qs, inv = np.unique(np.asarray(q_flat, dtype=float), return_inverse=True)
        return cls(qs, inv.astype(np.int64).ravel())

    @property
    def n_groups(self) -> int:
        """Number of groups ``G`` (distinct orders)."""
        return int(self.q.size)


@dataclass
class _Layout:
    """Window and ring geometry shared by every history kind."""

    d: int
    n_steps: int
    strategy: str  # "direct" | "soe"
    window: int
    R: int = field(init=False)
    wrap: bool = field(init=False)

    def __post_init__(self):
        if self.strategy == "direct" or self.n_steps <= self.window:
            self.strategy = "direct"
            self.window = max(1, self.n_steps)
        self.R = self.window + 1
        # the ring wraps only when more nodes are pushed than it holds
        self.wrap = self.n_steps + 1 > self.R

    def ring(self) -> np.ndarray:
        return np.zeros((2 * self.R if self.wrap else self.R, self.d))

    @property
    def uses_modes(self) -> bool:
        return self.strategy == "soe"


def _pad(rows: list[np.ndarray], width: int) -> np.ndarray:
    out = np.zeros((len(rows), max(width, 1)))
    for g, r in enumerate(rows):
        out[g, : r.size] = r
    return out


def _contiguous(x: np.ndarray) -> np.ndarray:
    # the pushes go through a typed entry point: C-contiguous float64, as it was typed
    if x.dtype != np.float64 or not x.flags.c_contiguous:
        return np.ascontiguousarray(x, dtype=np.float64)
    return x


class _Base:
    """What both history kinds share: the column order, the kernel state, the sizes.

    ``state`` is the :class:`~fomas.fractional._kernels.SingleState` or
    :class:`~fomas.fractional._kernels.PeceState` that the compiled kernels take; it is
    rebuilt whenever its arrays are replaced (reset, a new column order).
    """

    layout: _Layout
    count: int
    groups: Groups
    order: np.ndarray | None = None  # internal column j holds state order[j]

    def _make_state(self):
        raise NotImplementedError

    def _arrays(self) -> list[np.ndarray]:
        raise NotImplementedError

    def _state_names(self) -> tuple[str, ...]:
        raise NotImplementedError

    @property
    def igroup(self) -> np.ndarray:
        """Group of each internal column."""
        g = self.groups.group
        return g if self.order is None else self._igroup

    def set_order(self, order: np.ndarray | None) -> None:
        """Keep the states internally in ``order`` (before any push).

        States of one order contiguous across a batch make long runs for the kernels'
        state loops; each state's arithmetic is unchanged, so are the bits.
        """
        if self.count:
            raise ValueError("set_order before the first push")  # pragma: no cover
        if order is None:
            self.order = None
        else:
            self.order = np.ascontiguousarray(order, dtype=np.int64)
            self._igroup = np.ascontiguousarray(self.groups.group[self.order])
        self.state = self._make_state()

    def natural(self) -> None:
        """Put the internal columns back in state order (for the whole-run loops)."""
        if self.order is None:
            return
        inv = np.argsort(self.order)
        for name in self._state_names():
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[:, inv]))
        self.order = None
        self.state = self._make_state()

    @property
    def nbytes(self) -> int:
        """Bytes held by the history state (ring and modes), not counting tables."""
        return int(sum(a.nbytes for a in self._arrays()))

    @property
    def strategy(self) -> str:
        """The strategy in use, ``"direct"`` or ``"soe"``."""
        return self.layout.strategy

    @property
    def window(self) -> int:
        """Number of most recent nodes summed exactly (all of them for ``"direct"``)."""
        return self.layout.window


class SingleHistory(_Base):
    """History with one weight per node: rectangle (``"rect"``) or Grünwald–Letnikov (``"gl"``).

    ``push(x)`` appends node ``n`` and returns the sum for step ``n + 1``:

    * ``"rect"``: ``h^q/Γ(q+1) Σ_{j<=n} b_{n-j} x_j`` (kernel ``(t-s)^{q-1}/Γ(q)``),
    * ``"gl"``: ``Σ_{j=1}^{n+1} w_j x_{n+1-j}``.

    ``silent[g]`` marks groups whose node values are always zero (the noise-free states
    of a noise history): their sums are +0.0, computed without modes.

    Parameters
    ----------
    kind : {"rect", "gl"}
        The sum: product rectangle or Grünwald–Letnikov.
    groups : Groups
        The orders of the ``d`` states.
    h : float
        Step size in seconds, > 0.
    n_steps : int
        Number of steps of the run (sizes the ring and the kernel's interval).
    strategy : {"soe", "direct"}, optional
        ``"soe"``: the last ``window`` nodes exactly and older ones through
        sum-of-exponentials modes; ``"direct"``: every node exactly. ``"soe"`` becomes
        ``"direct"`` when ``n_steps <= window``.
    window : int, optional
        Number of most recent nodes summed exactly by ``"soe"``.
    tol : float, optional
        Relative accuracy of the ``"soe"`` kernel approximation.
    silent : numpy.ndarray of bool, shape (G,), optional
        Groups whose node values are always zero.

    Attributes
    ----------
    count : int
        Number of nodes pushed so far.
    n_modes : numpy.ndarray of int64, shape (G,)
        Number of exponential modes per group (zeros for ``"direct"``).
    soe_error : float
        Largest measured relative error of the kernels' approximations (0 for
        ``"direct"``).
    state : SingleState
        The arrays as the compiled kernels take them.

    See Also
    --------
    PeceHistory
    fomas.fractional.reference.NumpySingleHistory : the readable reference.

    Examples
    --------
    >>> import numpy as np
    >>> g = Groups.from_orders(np.array([0.5, 1.0]))
    >>> hist = SingleHistory("rect", g, 0.1, 10, strategy="direct")
    >>> for _ in range(3):
    ...     S = hist.push(np.ones(2))
    >>> np.round(S, 6)  # q = 1: h * (1 + 1 + 1)
    array([0.618039, 0.3     ])
    """

    def __init__(
        self,
        kind: str,
        groups: Groups,
        h: float,
        n_steps: int,
        *,
        strategy: str = "soe",
        window: int = 32,
        tol: float = 1e-12,
        silent: np.ndarray | None = None,
    ):
        self.kind = kind
        self.groups = groups
        d = groups.group.size
        self.layout = lay = _Layout(d, int(n_steps), strategy, int(window))
        Kw = lay.window
        rows_L, dec, c0, om, nm = [], [], [], [], []
        self.soe_error = 0.0
        for gi, q in enumerate(groups.q):
            q = float(q)
            if silent is not None and silent[gi]:
                # a group whose nodes are all zero (noise-free states): zero weights and
                # no modes give its sums, +0.0, without the work
                rows_L.append(np.zeros(Kw))
                for lst in (dec, c0, om):
                    lst.append(np.zeros(0))
                nm.append(0)
                continue
            if kind == "rect":
                rows_L.append(rect_row(q, h, Kw))
            elif kind == "gl":
                w = gl_weights(q, Kw + 1)
                rows_L.append(w[1:][::-1].copy())  # node n - m gets w_{m+1}
            else:  # pragma: no cover - internal misuse
                raise ValueError(kind)
            lam = np.zeros(0)
            wk = np.zeros(0)
            if lay.uses_modes:
                if kind == "rect":
                    ker = power_law_soe(q, Kw * h, n_steps * h, tol)
                    lam, wk = ker.rates, ker.weights
                    z = lam * h
                    p0, _ = phi01(z)
                    dec.append(np.exp(-z))
                    c0.append(h * p0)
                    om.append(wk * np.exp(-lam * Kw * h))
                elif q < 1.0:
                    ker = gl_soe(q, Kw + 1, n_steps + 1, tol)
                    lam, wk = ker.rates, ker.weights
                    dec.append(np.exp(-lam))
                    c0.append(np.ones_like(lam))
                    om.append(wk * np.exp(-lam * (Kw + 1)))
                else:  # q = 1: GL weights vanish beyond lag 1
                    dec.append(lam)
                    c0.append(lam)
                    om.append(lam)
                if lam.size:
                    self.soe_error = max(self.soe_error, ker.max_rel_error)
            nm.append(lam.size)
        P = max(nm) if nm else 0
        self.n_modes = np.asarray(nm, dtype=np.int64)
        self.Lr = _pad(rows_L, Kw)
        self.dec = _pad(dec, P) if lay.uses_modes else np.zeros((groups.n_groups, 1))
        self.c0 = _pad(c0, P) if lay.uses_modes else np.zeros((groups.n_groups, 1))
        self.om = _pad(om, P) if lay.uses_modes else np.zeros((groups.n_groups, 1))
        self.reset()

    def reset(self) -> None:
        """Forget every node: zero ring and modes, ``count = 0``."""
        lay = self.layout
        self.ring = lay.ring()
        self.modes = np.zeros((max(int(self.n_modes.max(initial=0)), 1), lay.d))
        self.count = 0
        self.state = self._make_state()
        self._push = Bound(kernels.push_single)
        self._push_p = Bound(kernels.push_single_p)

    def _arrays(self):
        return [self.ring, self.modes]

    def _state_names(self):
        return ("ring", "modes")

    def push(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Append node ``n = count`` and return the sum for step ``n + 1``.

        Parameters
        ----------
        x : numpy.ndarray, shape (d,)
            The node values ``x_n``, one per state.
        out : numpy.ndarray, shape (d,), optional
            Where to write the sum; a new array by default.

        Returns
        -------
        numpy.ndarray
            Shape ``(d,)``: the sum (see the class), ``out`` when given.
        """
        lay = self.layout
        if out is None:
            out = np.empty(lay.d)
        x = _contiguous(x)
        if self.order is None:
            self._push.call(x, self.count, self.state, out)
        else:
            self._push_p.call(self.order, x, self.count, self.state, out)
        self.count += 1
        return out

    def push_block(self, X: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``push`` of each row of ``X`` (nodes known ahead), in one compiled call.

        The same results, bit for bit, as one :meth:`push` per row.

        Parameters
        ----------
        X : numpy.ndarray, shape (m, d)
            The next ``m`` nodes, one per row.
        out : numpy.ndarray, shape (m, d), optional
            Where to write the sums; a new array by default.

        Returns
        -------
        numpy.ndarray
            Shape ``(m, d)``: row ``k`` is the sum that the ``k``-th push would return.
        """
        X = np.ascontiguousarray(X, dtype=float)
        if out is None:
            out = np.empty_like(X)
        order = self.order if self.order is not None else np.zeros(1, dtype=np.int64)
        kernels.push_single_block(X, self.count, self.state, out, order, self.order is not None)
        self.count += X.shape[0]
        return out

    def _make_state(self) -> SingleState:
        lay = self.layout
        return SingleState(
            self.ring,
            lay.R,
            lay.wrap,
            lay.window,
            self.Lr,
            self.igroup,
            self.modes,
            self.dec,
            self.c0,
            self.om,
            self.n_modes,
        )

    @staticmethod
    def placeholder() -> SingleState:
        """A typed state that is never read (an absent noise history).

        Returns
        -------
        SingleState
            Arrays of size one, of the dtypes and ranks that the kernels expect.
        """
        z2, z1 = np.zeros((1, 1)), np.zeros(1, dtype=np.int64)
        return SingleState(z2, 1, False, 1, z2, z1, z2, z2, z2, z2, z1)


class PeceHistory(_Base):
    """Shared history of the rectangle predictor and the trapezoid corrector.

    ``push(f)`` returns ``(rect, trap)``: the predictor sum
    ``h^q/Γ(q+1) Σ_{j<=n} b_{n-j} f_j`` and the corrector sum of
    ``h^q/Γ(q+2) Σ_{j<=n} a_{j,n+1} f_j`` without the newest node; the caller adds
    ``newest`` times ``f(t_{n+1}, ·)``.

    Parameters
    ----------
    groups : Groups
        The orders of the ``d`` states.
    h : float
        Step size in seconds, > 0.
    n_steps : int
        Number of steps of the run (sizes the ring and the kernel's interval).
    strategy : {"soe", "direct"}, optional
        ``"soe"``: the last ``window`` nodes exactly and older ones through
        sum-of-exponentials modes; ``"direct"``: every node exactly. ``"soe"`` becomes
        ``"direct"`` when ``n_steps <= window``.
    window : int, optional
        Number of most recent nodes summed exactly by ``"soe"``.
    tol : float, optional
        Relative accuracy of the ``"soe"`` kernel approximation.

    Attributes
    ----------
    newest : numpy.ndarray, shape (d,)
        Weight ``h^q/Γ(q+2)`` of the newest node, per state.
    count : int
        Number of nodes pushed so far.
    n_modes : numpy.ndarray of int64, shape (G,)
        Number of exponential modes per group (zeros for ``"direct"``).
    soe_error : float
        Largest measured relative error of the kernel approximation (0 for
        ``"direct"``).
    state : PeceState
        The arrays as the compiled kernels take them.

    See Also
    --------
    SingleHistory
    fomas.fractional.reference.NumpyPeceHistory : the readable reference.

    Examples
    --------
    The compressed sums agree with the direct ones to about the kernel's tolerance:

    >>> import numpy as np
    >>> g = Groups.from_orders(np.array([0.5]))
    >>> fast = PeceHistory(g, 0.01, 200, strategy="soe", window=16)
    >>> exact = PeceHistory(g, 0.01, 200, strategy="direct")
    >>> fast.strategy, exact.strategy, bool(fast.n_modes[0] > 0)
    ('soe', 'direct', True)
    >>> for n in range(100):
    ...     f = np.array([np.cos(0.01 * n)])
    ...     r1, t1 = fast.push(f)
    ...     r2, t2 = exact.push(f)
    >>> bool(np.allclose(r1, r2, rtol=1e-11) and np.allclose(t1, t2, rtol=1e-11))
    True
    """

    def __init__(
        self,
        groups: Groups,
        h: float,
        n_steps: int,
        *,
        strategy: str = "soe",
        window: int = 32,
        tol: float = 1e-12,
    ):
        self.groups = groups
        d = groups.group.size
        self.layout = lay = _Layout(d, int(n_steps), strategy, int(window))
        Kw = lay.window
        Lr, Cr, A0, dec, rc0, rom, tc0, tc1, tom, nm = ([] for _ in range(10))
        newest = []
        self.soe_error = 0.0
        for q in groups.q:
            q = float(q)
            sr = h**q / math.gamma(q + 1.0)
            st = h**q / math.gamma(q + 2.0)
            Lr.append((rect_weights(q, Kw) * sr)[::-1].copy())
            c = trap_weights(q, Kw + 1) * st  # c[m], m = 1..K
            row = np.zeros(Kw)
            row[1:] = c[Kw - np.arange(1, Kw)]  # Cr[idx] = c_{K - idx}
            Cr.append(row)
            A0.append(trap_first_weights(q, Kw) * st)
            newest.append(st)
            if lay.uses_modes:
                ker = power_law_soe(q, Kw * h, n_steps * h, tol)
                self.soe_error = max(self.soe_error, ker.max_rel_error)
                lam, wk = ker.rates, ker.weights
                z = lam * h
                p0, p1 = phi01(z)
                dec.append(np.exp(-z))
                rc0.append(h * p0)
                tc0.append(h * p1)
                tc1.append(h * (p0 - p1))
                w_out = wk * np.exp(-lam * Kw * h)
                rom.append(w_out)
                tom.append(w_out)
                nm.append(lam.size)
            else:
                nm.append(0)
        P = max(nm)
        G = groups.n_groups
        z1 = np.zeros((G, 1))
        self.n_modes = np.asarray(nm, dtype=np.int64)
        self.Lr, self.Cr, self.A0 = _pad(Lr, Kw), _pad(Cr, Kw), _pad(A0, Kw)
        self.dec = _pad(dec, P) if P else z1
        self.rc0, self.rom = (_pad(rc0, P), _pad(rom, P)) if P else (z1, z1)
        self.tc0, self.tc1, self.tom = (
            (_pad(tc0, P), _pad(tc1, P), _pad(tom, P)) if P else (z1, z1, z1)
        )
        self.newest = np.asarray(newest)[groups.group]
        self.reset()

    def reset(self) -> None:
        """Forget every node: zero ring and modes, ``count = 0``."""
        lay = self.layout
        P = max(int(self.n_modes.max(initial=0)), 1)
        self.ring = lay.ring()
        self.modes_r = np.zeros((P, lay.d))
        self.modes_t = np.zeros((P, lay.d))
        self.count = 0
        self.state = self._make_state()
        self._push = Bound(kernels.push_pece)
        self._push_p = Bound(kernels.push_pece_p)

    def _arrays(self):
        return [self.ring, self.modes_r, self.modes_t]

    def _state_names(self):
        return ("ring", "modes_r", "modes_t")

    def push(
        self, f: np.ndarray, out_r: np.ndarray | None = None, out_t: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Append node ``n = count`` and return the predictor and corrector sums.

        Parameters
        ----------
        f : numpy.ndarray, shape (d,)
            The right-hand side ``F(t_n, y_n)``, one value per state.
        out_r, out_t : numpy.ndarray, shape (d,), optional
            Where to write the two sums; new arrays by default.

        Returns
        -------
        rect : numpy.ndarray
            Shape ``(d,)``: the rectangle (predictor) sum ``h^q/Γ(q+1) Σ_{j<=n} b_{n-j}
            f_j``.
        trap : numpy.ndarray
            Shape ``(d,)``: the trapezoid (corrector) sum over nodes ``0..n``, without
            the newest node ``n + 1``.
        """
        lay = self.layout
        if out_r is None:
            out_r = np.empty(lay.d)
        if out_t is None:
            out_t = np.empty(lay.d)
        f = _contiguous(f)
        if self.order is None:
            self._push.call(f, self.count, self.state, out_r, out_t)
        else:
            self._push_p.call(self.order, f, self.count, self.state, out_r, out_t)
        self.count += 1
        return out_r, out_t

    def _make_state(self) -> PeceState:
        lay = self.layout
        return PeceState(
            self.ring,
            lay.R,
            lay.wrap,
            lay.window,
            self.Lr,
            self.Cr,
            self.A0,
            self.igroup,
            self.modes_r,
            self.dec,
            self.rc0,
            self.rom,
            self.modes_t,
            self.tc0,
            self.tc1,
            self.tom,
            self.n_modes,
        )
