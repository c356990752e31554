r"""Directed communication graphs over followers and leaders (SPEC §3).

Nodes are numbered followers first, ``0 .. N-1``, then leaders ``N .. N+M-1``. The
labels ``"F3"`` and ``"L1"`` name follower 3 (node 3) and leader 1 (node ``N+1``);
they count from 0 like the node numbers. An edge ``src -> dst`` of weight ``w > 0``
means that ``dst`` *receives* information from ``src``: ``a_dst,src = w``. Leaders
have no in-neighbours.

With the follower adjacency ``A`` (N x N, ``a_ij`` the weight of ``j -> i``) and the
pinning matrix ``B`` (N x M, ``b_ik`` the weight of ``leader k -> follower i``), the
Laplacian of the whole graph is

.. math:: L = \begin{bmatrix} L_1 & L_2 \\ 0 & 0 \end{bmatrix},\quad
          L_1 = \operatorname{diag}(A\mathbf 1 + B\mathbf 1) - A,\quad L_2 = -B.

When every follower has a directed path from at least one leader, ``L1`` is a
nonsingular M-matrix and the containment weights ``alpha = -L1^{-1} L2`` are
nonnegative with rows summing to 1: follower ``i`` is driven to the point
``sum_k alpha_ik v_Lk`` of the leaders' convex hull. Otherwise some follower is
reached by no leader, ``L1`` is singular, and :meth:`Topology.check` and
:meth:`Topology.containment_weights` refuse the graph, naming those followers.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import KW_ONLY, InitVar, dataclass
from functools import cached_property
from typing import Any, final

import numpy as np

from fomas._checks import finite_array
from fomas.errors import InputError

__all__ = ["WEIGHT_TOL", "Topology", "check_weights"]

WEIGHT_TOL = 1e-9
"""Tolerance on the row sums (and on negative round-off) of containment weights."""

_LABEL = re.compile(r"([FL])(\d+)\Z", re.IGNORECASE)
_MAX_LISTED = 6  # rows or entries named in one error message


# ----------------------------------------------------------------------------- checks


def _count(name: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InputError(f"`{name}` must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise InputError(f"`{name}` must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _generator(rng: Any) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise InputError(
            "`rng` must be a numpy.random.Generator (for example "
            f"numpy.random.default_rng(seed)), got {rng!r}"
        )
    return rng


def _probability(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"`{name}` must be a probability in [0, 1], got {value!r}") from None
    if not 0.0 <= x <= 1.0:  # also refuses nan
        raise InputError(f"`{name}` must be a probability in [0, 1], got {value!r}")
    return x


def _positive(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = float("nan")
    if not (np.isfinite(x) and x > 0.0):
        raise InputError(f"`{name}` must be a finite edge weight > 0, got {value!r}")
    return x


def _weight_range(value: Any) -> tuple[float, float]:
    """``weight`` as ``(low, high)``: one number (constant) or a range drawn uniformly."""
    if isinstance(value, tuple | list):
        if len(value) != 2:
            raise InputError(f"`weight` must be a number > 0 or a range (low, high), got {value!r}")
        lo, hi = _positive("weight", value[0]), _positive("weight", value[1])
        if lo > hi:
            raise InputError(f"`weight` range (low, high) needs low <= high, got {value!r}")
        return lo, hi
    w = _positive("weight", value)
    return w, w


def _draw(rng: np.random.Generator, span: tuple[float, float], size: Any = None) -> Any:
    lo, hi = span
    if lo == hi:  # constant weights consume no random numbers
        return lo if size is None else np.full(size, lo)
    return rng.uniform(lo, hi, size)


def _matrices(A: Any, B: Any, name_a: str, name_b: str) -> tuple[np.ndarray, np.ndarray]:
    """Validated read-only copies of the follower adjacency and the pinning matrix."""
    A = np.array(finite_array(name_a, A), dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] < 1:
        raise InputError(
            f"`{name_a}` must be a square (N, N) matrix with N >= 1 followers, got shape {A.shape}"
        )
    n = A.shape[0]
    B = np.array(finite_array(name_b, B), dtype=float)
    if B.ndim != 2 or B.shape[0] != n or B.shape[1] < 1:
        raise InputError(
            f"`{name_b}` must have shape (N, M) = ({n}, M) with M >= 1 leaders, got shape {B.shape}"
        )
    for name, arr in ((name_a, A), (name_b, B)):
        neg = np.argwhere(arr < 0)
        if neg.size:
            i, j = (int(x) for x in neg[0])
            raise InputError(
                f"`{name}` must be >= 0 (edge weights), got {name}[{i}, {j}] = {float(arr[i, j])!r}"
            )
    loops = np.flatnonzero(np.diag(A))
    if loops.size:
        i = int(loops[0])
        raise InputError(
            f"`{name_a}` must have a zero diagonal (no self loops), "
            f"got {name_a}[{i}, {i}] = {float(A[i, i])!r}"
        )
    A.flags.writeable = False
    B.flags.writeable = False
    return A, B


def _node(name: str, value: Any, n: int, m: int) -> int:
    """A node index from an index or a label ``"F3"`` / ``"L1"``."""
    if isinstance(value, str):
        match = _LABEL.match(value.strip())
        if match is None:
            raise InputError(
                f"`{name}` has node {value!r}; a node is an index 0..{n + m - 1} or a label "
                f"'F0'..'F{n - 1}' (followers), 'L0'..'L{m - 1}' (leaders)"
            )
        kind, idx = match.group(1).upper(), int(match.group(2))
        limit, what = (n, "followers") if kind == "F" else (m, "leaders")
        if idx >= limit:
            raise InputError(
                f"`{name}` has node {value!r}, but there are {limit} {what} "
                f"({kind}0..{kind}{limit - 1})"
            )
        return idx if kind == "F" else n + idx
    if isinstance(value, float | np.floating) and float(value).is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InputError(
            f"`{name}` has node {value!r}; a node is an integer index or a label like 'F0', 'L0'"
        )
    if not 0 <= value < n + m:
        raise InputError(
            f"`{name}` has node {value} out of range; nodes are 0..{n + m - 1} "
            f"(followers 0..{n - 1}, leaders {n}..{n + m - 1})"
        )
    return int(value)


def _label(node: int, n: int) -> str:
    return f"F{node}" if node < n else f"L{node - n}"


def _listed(items: list[str], total: int, what: str) -> str:
    more = f", ... ({total} {what} in all)" if total > len(items) else ""
    return ", ".join(items) + more


# --------------------------------------------------------------------- graph helpers


def _unreached(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Followers with no directed path from any leader (sorted indices)."""
    # a breadth-first search from the followers a leader feeds, along A (A[i, j]: j -> i)
    reached = np.asarray(B != 0).any(axis=1)
    front = reached.copy()
    while front.any():
        front = np.asarray(A[:, front] != 0).any(axis=1) & ~reached
        reached |= front
    return np.flatnonzero(~reached)


def _strong_components(n: int, src: np.ndarray, dst: np.ndarray) -> tuple[int, np.ndarray]:
    """The strongly connected components of the graph of ``n`` nodes and edges
    ``src[k] -> dst[k]``: their number and each node's label (Tarjan's algorithm, without
    recursion)."""
    succ: list[list[int]] = [[] for _ in range(n)]
    for a, b in zip(src.tolist(), dst.tolist(), strict=True):
        succ[a].append(b)
    index = [-1] * n  # the order of discovery
    low = [0] * n
    labels = np.full(n, -1, dtype=np.int64)
    stack: list[int] = []
    on_stack = [False] * n
    count = comp = 0
    for root in range(n):
        if index[root] >= 0:
            continue
        work = [(root, 0)]  # (node, the next successor to visit)
        while work:
            v, k = work.pop()
            if k == 0:
                index[v] = low[v] = count
                count += 1
                stack.append(v)
                on_stack[v] = True
            for j in range(k, len(succ[v])):
                w = succ[v][j]
                if index[w] < 0:
                    work.append((v, j + 1))
                    work.append((w, 0))
                    break
                if on_stack[w]:
                    low[v] = min(low[v], index[w])
            else:
                if low[v] == index[v]:  # v is the root of a component: pop it
                    while True:
                        w = stack.pop()
                        on_stack[w] = False
                        labels[w] = comp
                        if w == v:
                            break
                    comp += 1
                if work:  # back in the caller: its low sees v's
                    u = work[-1][0]
                    low[u] = min(low[u], low[v])
    return comp, labels


def _source_components(A: np.ndarray, unreached: np.ndarray) -> list[np.ndarray]:
    """Strong components of the unreached followers that no other unreached one feeds.

    Every unreached follower is downstream of one of them, so one edge into each (from
    a leader or a reached follower) is the fewest edges that reach every follower.
    """
    sub = A[np.ix_(unreached, unreached)]  # sub[a, b] = weight of unreached[b] -> [a]
    dst, src = np.nonzero(sub)
    n_comp, labels = _strong_components(len(unreached), src, dst)
    fed = np.zeros(n_comp, dtype=bool)
    fed[labels[dst[labels[dst] != labels[src]]]] = True
    comps = [unreached[labels == c] for c in range(n_comp) if not fed[c]]
    comps.sort(key=lambda members: int(members[0]))
    return comps


def _repair(
    A: np.ndarray, B: np.ndarray, pick: Callable[[np.ndarray, np.ndarray], tuple[int, int, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """Add one edge into each source component of the unreached followers.

    ``pick(sources, members)`` returns ``(src, dst, weight)`` with ``src`` a node index
    among ``sources`` (leaders and reached followers) and ``dst`` among ``members``.
    """
    A, B = A.copy(), B.copy()
    n, m = B.shape
    unreached = _unreached(A, B)
    if unreached.size == 0:
        return A, B
    reached = np.setdiff1d(np.arange(n), unreached)
    sources = np.concatenate([reached, n + np.arange(m)])
    for members in _source_components(A, unreached):
        src, dst, w = pick(sources, members)
        if src >= n:
            B[dst, src - n] = w
        else:
            A[dst, src] = w
    return A, B


# -------------------------------------------------------------------------- topology


@final
@dataclass(frozen=True, eq=False, repr=False)
class Topology:
    """A directed graph over ``N`` followers and ``M`` leaders, with positive weights.

    Parameters
    ----------
    adjacency : array_like
        ``(N, N)`` follower adjacency: ``adjacency[i, j] > 0`` is the weight of the edge
        ``j -> i`` (follower ``i`` listens to follower ``j``); zero diagonal.
    pinning : array_like
        ``(N, M)`` leader matrix: ``pinning[i, k] > 0`` is the weight of the edge
        ``leader k -> follower i``.
    require_reach : bool, default True
        If true (the default), refuse a graph in which some follower has no directed
        path from any leader (see :meth:`check`). Pass ``False`` to build such a graph
        for inspection or :meth:`repair`.

    Raises
    ------
    InputError
        If a matrix is not finite, has the wrong shape (``N, M >= 1``) or a negative
        entry, ``adjacency`` has a nonzero diagonal, or (with ``require_reach``) some
        follower is reached by no leader.

    Notes
    -----
    Build it with :meth:`from_edges`, :meth:`from_adjacency` or a generator
    (:meth:`random`, :meth:`ring`, :meth:`chain`, :meth:`k_nearest`). Node numbering,
    edge direction and the Laplacian partition are described in
    :mod:`fomas.network.topology`. The matrices are read-only; two topologies are equal
    when their weights are.

    Examples
    --------
    >>> top = Topology.from_edges(2, 1, [("L0", "F0"), ("F0", "F1")])
    >>> top
    Topology(n_followers=2, n_leaders=1, n_edges=2)
    >>> top.containment_weights()
    array([[1.],
           [1.]])
    >>> top.laplacian()
    array([[ 1.,  0., -1.],
           [-1.,  1.,  0.],
           [ 0.,  0.,  0.]])
    """

    adjacency: np.ndarray
    pinning: np.ndarray
    _: KW_ONLY
    require_reach: InitVar[bool] = True

    def __post_init__(self, require_reach: bool) -> None:
        A, B = _matrices(self.adjacency, self.pinning, "adjacency", "pinning")
        object.__setattr__(self, "adjacency", A)
        object.__setattr__(self, "pinning", B)
        if not isinstance(require_reach, bool | np.bool_):
            raise InputError(f"`require_reach` must be True or False, got {require_reach!r}")
        if require_reach:
            self.check()

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_adjacency(cls, A_ff: Any, B_fl: Any, *, require_reach: bool = True) -> Topology:
        """A topology from its follower adjacency ``A_ff`` (N, N) and leader matrix ``B_fl`` (N, M).

        ``A_ff[i, j]`` is the weight of ``follower j -> follower i`` and ``B_fl[i, k]`` of
        ``leader k -> follower i``; zero means no edge.

        Parameters
        ----------
        A_ff : array_like
            ``(N, N)`` follower adjacency, nonnegative, zero diagonal.
        B_fl : array_like
            ``(N, M)`` pinning (leader) matrix, nonnegative.
        require_reach : bool, default True
            Refuse a graph in which some follower has no directed path from any leader
            (see :meth:`check`); ``False`` builds it anyway (for inspection or
            :meth:`repair`).

        Returns
        -------
        Topology
            The graph (on copies of the matrices).

        Raises
        ------
        InputError
            As :class:`Topology`, naming ``A_ff`` and ``B_fl``.

        Examples
        --------
        >>> Topology.from_adjacency([[0, 0], [2, 0]], [[1], [0]]).edges
        ((0, 1, 2.0), (2, 0, 1.0))
        """
        A, B = _matrices(A_ff, B_fl, "A_ff", "B_fl")
        return cls(A, B, require_reach=require_reach)

    @classmethod
    def from_edges(
        cls,
        n_followers: int,
        n_leaders: int,
        edges: Iterable[Any],
        *,
        require_reach: bool = True,
    ) -> Topology:
        """A topology from ``(src, dst)`` or ``(src, dst, weight)`` edges.

        ``src -> dst`` means ``dst`` listens to ``src``. Nodes are indices (followers
        ``0..N-1``, leaders ``N..N+M-1``) or labels ``"F<i>"``, ``"L<k>"`` counted from 0.
        The weight defaults to 1. Self loops, repeated edges and edges into a leader
        are refused.

        Parameters
        ----------
        n_followers : int
            Number of followers ``N >= 1``.
        n_leaders : int
            Number of leaders ``M >= 1``.
        edges : iterable
            ``(src, dst)`` or ``(src, dst, weight)`` items, with a finite
            ``weight > 0``.
        require_reach : bool, default True
            Refuse a graph in which some follower has no directed path from any leader
            (see :meth:`check`); ``False`` builds it anyway (for inspection or
            :meth:`repair`).

        Returns
        -------
        Topology
            The graph.

        Raises
        ------
        InputError
            If a count is not an integer ``>= 1``, an edge is malformed, names an
            unknown node, is a self loop, goes into a leader, repeats an earlier edge
            or has a weight that is not finite and ``> 0``, or (with
            ``require_reach``) some follower is reached by no leader.

        Examples
        --------
        >>> top = Topology.from_edges(3, 2, [(3, 0), (4, 1, 0.5), ("F0", "F2"), ("F1", "F2")])
        >>> top.pinning
        array([[1. , 0. ],
               [0. , 0.5],
               [0. , 0. ]])
        >>> top.in_neighbors(2)
        [0, 1]
        """
        n = _count("n_followers", n_followers)
        m = _count("n_leaders", n_leaders)
        if isinstance(edges, str | bytes) or not isinstance(edges, Iterable):
            raise InputError(
                f"`edges` must be a sequence of (src, dst) or (src, dst, weight), got {edges!r}"
            )
        A = np.zeros((n, n))
        B = np.zeros((n, m))
        seen: dict[tuple[int, int], int] = {}
        for e, edge in enumerate(edges):
            name = f"edges[{e}]"
            try:
                size = len(edge)
            except TypeError:
                size = -1
            if isinstance(edge, str | bytes) or size not in (2, 3):
                raise InputError(f"`{name}` must be (src, dst) or (src, dst, weight), got {edge!r}")
            src = _node(name, edge[0], n, m)
            dst = _node(name, edge[1], n, m)
            shown = f"({edge[0]!r}, {edge[1]!r})"
            if src == dst:
                raise InputError(
                    f"`{name}` = {shown} is a self loop on node {src}; "
                    "an agent does not listen to itself"
                )
            if dst >= n:
                raise InputError(
                    f"`{name}` = {shown} goes into leader {dst} ({_label(dst, n)}); "
                    "leaders have no in-neighbours"
                )
            w = 1.0 if size == 2 else None
            if w is None:
                try:
                    w = float(edge[2])
                except (TypeError, ValueError):
                    w = float("nan")
                if not (np.isfinite(w) and w > 0):
                    raise InputError(
                        f"`{name}` has weight {edge[2]!r}; edge weights must be finite and > 0"
                    )
            if (src, dst) in seen:
                raise InputError(
                    f"`{name}` repeats the edge {src} -> {dst} of `edges[{seen[src, dst]}]`; "
                    "give each edge once"
                )
            seen[src, dst] = e
            if src >= n:
                B[dst, src - n] = w
            else:
                A[dst, src] = w
        return cls(A, B, require_reach=require_reach)

    @classmethod
    def chain(cls, n_followers: int, n_leaders: int, *, weight: float = 1.0) -> Topology:
        """Followers in a directed chain ``0 -> 1 -> ... -> N-1``, every leader feeding follower 0.

        All edges have weight ``weight``. Every follower then has the same containment
        weights, ``1/M`` for each leader: the chain carries the leaders' centroid.

        Parameters
        ----------
        n_followers : int
            Number of followers ``N >= 1``.
        n_leaders : int
            Number of leaders ``M >= 1``.
        weight : float, default 1.0
            Weight of every edge, finite and ``> 0``.

        Returns
        -------
        Topology
            The graph.

        Raises
        ------
        InputError
            If a count is not an integer ``>= 1`` or ``weight`` is not finite and
            ``> 0``.

        Examples
        --------
        >>> Topology.chain(3, 2).edges
        ((0, 1, 1.0), (1, 2, 1.0), (3, 0, 1.0), (4, 0, 1.0))
        """
        n = _count("n_followers", n_followers)
        m = _count("n_leaders", n_leaders)
        w = _positive("weight", weight)
        A = np.zeros((n, n))
        idx = np.arange(n - 1)
        A[idx + 1, idx] = w
        B = np.zeros((n, m))
        B[0, :] = w
        return cls(A, B)

    @classmethod
    def ring(cls, n_followers: int, n_leaders: int, *, weight: float = 1.0) -> Topology:
        """Followers in a directed ring ``0 -> 1 -> ... -> N-1 -> 0``, leaders spread around it.

        Leader ``k`` feeds follower ``floor(k N / M)``, so the leaders are spaced evenly
        along the ring starting at follower 0 (several leaders share a follower when
        ``M > N``). All edges have weight ``weight``. With one follower there is no
        ring edge; with two, the ring is ``0 -> 1 -> 0``.

        Parameters
        ----------
        n_followers : int
            Number of followers ``N >= 1``.
        n_leaders : int
            Number of leaders ``M >= 1``.
        weight : float, default 1.0
            Weight of every edge, finite and ``> 0``.

        Returns
        -------
        Topology
            The graph.

        Raises
        ------
        InputError
            If a count is not an integer ``>= 1`` or ``weight`` is not finite and
            ``> 0``.

        Examples
        --------
        >>> top = Topology.ring(4, 2)
        >>> top.edges
        ((0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0), (3, 0, 1.0), (4, 0, 1.0), (5, 2, 1.0))
        >>> top.containment_weights()[1].round(4)
        array([0.6667, 0.3333])
        """
        n = _count("n_followers", n_followers)
        m = _count("n_leaders", n_leaders)
        w = _positive("weight", weight)
        A = np.zeros((n, n))
        if n >= 2:
            idx = np.arange(n)
            A[(idx + 1) % n, idx] = w
        B = np.zeros((n, m))
        B[(np.arange(m) * n) // m, np.arange(m)] = w
        return cls(A, B)

    @classmethod
    def random(
        cls,
        n_followers: int,
        n_leaders: int,
        p: float,
        rng: np.random.Generator,
        *,
        p_leader: float | None = None,
        weight: float | tuple[float, float] = 1.0,
    ) -> Topology:
        """A seeded random graph in which every follower is reached by a leader.

        1. Each ordered follower pair ``j -> i`` (``i != j``) is an edge with probability
           ``p`` (Erdős–Rényi), and each ``leader k -> follower i`` with probability
           ``p_leader`` (default ``p``).
        2. A leader that feeds no follower gets an edge to one follower drawn uniformly.
        3. Repair (:meth:`repair`): one edge, from a leader or an already reached follower drawn
           uniformly into a member drawn uniformly, is added into each strongly connected
           group of unreached followers that no other unreached follower feeds; this is
           the fewest edges that give every follower a path from a leader.

        ``weight`` is one number (every edge) or a range ``(low, high)`` drawn uniformly.
        The graph depends only on the arguments and the generator's state.

        Parameters
        ----------
        n_followers : int
            Number of followers ``N >= 1``.
        n_leaders : int
            Number of leaders ``M >= 1``.
        p : float
            Probability in [0, 1] of each follower-follower edge.
        rng : numpy.random.Generator
            The source of randomness (advanced by the call).
        p_leader : float or None, optional
            Probability in [0, 1] of each leader-follower edge (default ``p``).
        weight : float or tuple of float, default 1.0
            Weight of every edge (finite, ``> 0``), or a range ``(low, high)``,
            ``0 < low <= high``, each edge's weight drawn uniformly in it.

        Returns
        -------
        Topology
            A graph in which every follower is reached by a leader.

        Raises
        ------
        InputError
            If a count is not an integer ``>= 1``, a probability is not in [0, 1],
            ``rng`` is not a ``numpy.random.Generator`` or ``weight`` is not a
            positive number or range.

        Examples
        --------
        >>> rng = np.random.default_rng(3)
        >>> top = Topology.random(20, 3, 0.1, rng)
        >>> top.unreached_followers()
        []
        >>> top == Topology.random(20, 3, 0.1, np.random.default_rng(3))
        True
        """
        n = _count("n_followers", n_followers)
        m = _count("n_leaders", n_leaders)
        p = _probability("p", p)
        p_leader = p if p_leader is None else _probability("p_leader", p_leader)
        rng = _generator(rng)
        span = _weight_range(weight)
        follow = rng.random((n, n)) < p
        np.fill_diagonal(follow, False)
        pin = rng.random((n, m)) < p_leader
        for k in np.flatnonzero(~pin.any(axis=0)):
            pin[rng.integers(n), k] = True
        A = np.where(follow, _draw(rng, span, (n, n)), 0.0)
        B = np.where(pin, _draw(rng, span, (n, m)), 0.0)

        def pick(sources: np.ndarray, members: np.ndarray) -> tuple[int, int, float]:
            dst = int(rng.choice(members))
            src = int(rng.choice(sources))
            return src, dst, float(_draw(rng, span))

        A, B = _repair(A, B, pick)
        return cls(A, B)

    @classmethod
    def k_nearest(
        cls, positions_f: Any, positions_l: Any, k: int, *, weight: float = 1.0
    ) -> Topology:
        """Each follower listens to its ``k`` nearest other agents (followers or leaders).

        Distances are Euclidean between the given positions, ``(N, d)`` for the
        followers and ``(M, d)`` for the leaders (1-D arrays are read as ``d = 1``);
        equal distances go to the lower node index. Followers that no leader reaches
        are then repaired deterministically: into each strongly connected group of
        them that no other unreached follower feeds, the single shortest edge from a
        leader or a reached follower is added (the fewest edges that reach every
        follower). A leader far from every follower may feed none. All edges have
        weight ``weight``.

        Parameters
        ----------
        positions_f : array_like
            ``(N, d)`` positions of the followers (``(N,)`` is read as ``d = 1``).
        positions_l : array_like
            ``(M, d)`` positions of the leaders, in the same ``d`` dimensions.
        k : int
            Number of nearest agents each follower listens to, ``1 <= k <= N + M - 1``.
        weight : float, default 1.0
            Weight of every edge, finite and ``> 0``.

        Returns
        -------
        Topology
            A graph in which every follower is reached by a leader.

        Raises
        ------
        InputError
            If positions are not finite or of mismatched dimensions, ``k`` is out of
            range or ``weight`` is not finite and ``> 0``.

        Examples
        --------
        >>> top = Topology.k_nearest([[0.0], [1.0], [5.0]], [[-1.0]], k=1)
        >>> top.edges  # F0 and F1 listen to each other; the repair adds L0 -> F0
        ((0, 1, 1.0), (1, 0, 1.0), (1, 2, 1.0), (3, 0, 1.0))
        """
        pf = _positions("positions_f", positions_f)
        pl = _positions("positions_l", positions_l)
        if pf.shape[1] != pl.shape[1]:
            raise InputError(
                f"`positions_l` must have the dimension d = {pf.shape[1]} of `positions_f`, "
                f"got shape {pl.shape}"
            )
        n, m = pf.shape[0], pl.shape[0]
        k = _count("k", k)
        if k > n + m - 1:
            raise InputError(
                f"`k` must be at most the number of other agents, N + M - 1 = {n + m - 1}, got {k}"
            )
        w = _positive("weight", weight)
        X = np.concatenate([pf, pl])
        dist = np.sqrt(((X[:n, None, :] - X[None, :, :]) ** 2).sum(axis=-1))  # (N, N+M)
        dist[np.arange(n), np.arange(n)] = np.inf
        nearest = np.argsort(dist, axis=1, kind="stable")[:, :k]
        full = np.zeros((n, n + m))
        full[np.arange(n)[:, None], nearest] = w

        def pick(sources: np.ndarray, members: np.ndarray) -> tuple[int, int, float]:
            sub = dist[np.ix_(members, sources)]
            a, b = np.unravel_index(np.argmin(sub), sub.shape)
            return int(sources[b]), int(members[a]), w

        A, B = _repair(full[:, :n], full[:, n:], pick)
        return cls(A, B)

    def repair(
        self, rng: np.random.Generator, *, weight: float | tuple[float, float] = 1.0
    ) -> Topology:
        """A copy with the fewest added edges so that every follower is reached by a leader.

        Into each strongly connected group of unreached followers that no other
        unreached follower feeds, one edge is added from a leader or already reached follower
        drawn uniformly, into a member drawn uniformly. ``weight`` is one number or a
        range ``(low, high)`` drawn uniformly. Returns ``self`` if nothing is missing.

        Parameters
        ----------
        rng : numpy.random.Generator
            The source of randomness for the added edges (not advanced when nothing is
            missing).
        weight : float or tuple of float, default 1.0
            Weight of every added edge (finite, ``> 0``), or a range ``(low, high)``
            to draw it uniformly from.

        Returns
        -------
        Topology
            A graph in which every follower is reached by a leader: ``self``, or a new
            one with the added edges.

        Raises
        ------
        InputError
            If ``rng`` is not a ``numpy.random.Generator`` or ``weight`` is not a
            positive number or range.

        Examples
        --------
        >>> top = Topology.from_edges(3, 1, [(3, 0), (1, 2), (2, 1)], require_reach=False)
        >>> top.unreached_followers()
        [1, 2]
        >>> fixed = top.repair(np.random.default_rng(0))
        >>> fixed.unreached_followers(), fixed.n_edges - top.n_edges
        ([], 1)
        """
        rng = _generator(rng)
        span = _weight_range(weight)
        if not self.unreached_followers():
            return self

        def pick(sources: np.ndarray, members: np.ndarray) -> tuple[int, int, float]:
            dst = int(rng.choice(members))
            src = int(rng.choice(sources))
            return src, dst, float(_draw(rng, span))

        A, B = _repair(self.adjacency, self.pinning, pick)
        return Topology(A, B)

    # -------------------------------------------------------------------- structure

    @property
    def n_followers(self) -> int:
        """Number of followers ``N``."""
        return self.adjacency.shape[0]

    @property
    def n_leaders(self) -> int:
        """Number of leaders ``M``."""
        return self.pinning.shape[1]

    @property
    def n_edges(self) -> int:
        """Number of edges (follower-follower and leader-follower)."""
        return int(np.count_nonzero(self.adjacency) + np.count_nonzero(self.pinning))

    @cached_property
    def edges(self) -> tuple[tuple[int, int, float], ...]:
        """All edges as ``(src, dst, weight)`` node triples, sorted by ``src`` then ``dst``.

        ``Topology.from_edges(N, M, top.edges)`` rebuilds ``top``.
        """
        full = np.concatenate([self.adjacency, self.pinning], axis=1)  # full[dst, src]
        dst, src = np.nonzero(full)
        order = np.lexsort((dst, src))
        return tuple((int(src[e]), int(dst[e]), float(full[dst[e], src[e]])) for e in order)

    def in_neighbors(self, node: int | str) -> list[int]:
        """Nodes that ``node`` listens to (followers first, then leaders), as node indices.

        A leader has none.

        Parameters
        ----------
        node : int or str
            A node index (followers ``0..N-1``, leaders ``N..N+M-1``) or a label
            ``"F<i>"`` / ``"L<k>"``.

        Returns
        -------
        list of int
            The in-neighbours' node indices, sorted (followers, then leaders).

        Raises
        ------
        InputError
            If ``node`` is not a node of the graph.

        Examples
        --------
        >>> Topology.chain(3, 2).in_neighbors("F0")
        [3, 4]
        """
        n, m = self.n_followers, self.n_leaders
        i = _node("node", node, n, m)
        if i >= n:
            return []
        return [int(j) for j in np.flatnonzero(self.adjacency[i])] + [
            n + int(k) for k in np.flatnonzero(self.pinning[i])
        ]

    @cached_property
    def L1(self) -> np.ndarray:
        """Follower block ``diag(A 1 + B 1) - A`` of the Laplacian, ``(N, N)``."""
        A, B = self.adjacency, self.pinning
        out = np.diag(A.sum(axis=1) + B.sum(axis=1)) - A
        out.flags.writeable = False
        return out

    @cached_property
    def L2(self) -> np.ndarray:
        """Follower-leader block ``-B`` of the Laplacian, ``(N, M)``."""
        out = 0.0 - self.pinning  # no negative zeros
        out.flags.writeable = False
        return out

    def laplacian(self) -> np.ndarray:
        """The full ``(N+M, N+M)`` Laplacian ``[[L1, L2], [0, 0]]`` (rows sum to 0).

        Returns
        -------
        numpy.ndarray
            ``(N + M, N + M)``, followers first; the leaders' rows are zero (they have
            no in-neighbours). A new array at every call.

        Examples
        --------
        >>> Topology.chain(2, 1, weight=0.5).laplacian()
        array([[ 0.5,  0. , -0.5],
               [-0.5,  0.5,  0. ],
               [ 0. ,  0. ,  0. ]])
        """
        n, m = self.n_followers, self.n_leaders
        return np.block([[self.L1, self.L2], [np.zeros((m, n)), np.zeros((m, m))]])

    def unreached_followers(self) -> list[int]:
        """Followers with no directed path from any leader, sorted (empty when all are reached).

        Returns
        -------
        list of int
            The unreached followers' indices.

        Examples
        --------
        >>> Topology.from_edges(3, 1, [(3, 0), (2, 1)], require_reach=False).unreached_followers()
        [1, 2]
        """
        return [int(i) for i in _unreached(self.adjacency, self.pinning)]

    def check(self) -> None:
        """Raise :class:`~fomas.errors.InputError` naming the followers no leader reaches.

        Raises
        ------
        InputError
            If some follower has no directed path from any leader.
        """
        bad = self.unreached_followers()
        if bad:
            noun = "follower" if len(bad) == 1 else "followers"
            verb = "is" if len(bad) == 1 else "are"
            raise InputError(
                f"{noun} {bad} {verb} reached by no leader: every follower needs a directed "
                "path from at least one leader (add an edge into "
                f"{'it' if len(bad) == 1 else 'them'} from a leader or a reached follower, "
                "or use Topology.repair)"
            )

    def containment_weights(self) -> np.ndarray:
        """The containment weights ``alpha = -L1^{-1} L2``, ``(N, M)``, rows convex.

        Follower ``i`` is driven to ``sum_k alpha_ik v_Lk``, a point of the leaders'
        convex hull.

        Returns
        -------
        numpy.ndarray
            ``(N, M)`` weights, nonnegative, every row summing to 1 (a writable copy).

        Raises
        ------
        InputError
            If some follower is reached by no leader (then ``L1`` is singular), naming
            those followers, or if ``L1`` is too ill-conditioned for the weights to be
            accurate (nonnegative with unit row sums within ``WEIGHT_TOL``).

        Examples
        --------
        >>> Topology.chain(2, 2).containment_weights()
        array([[0.5, 0.5],
               [0.5, 0.5]])
        """
        self.check()
        return self._alpha.copy()

    @cached_property
    def _alpha(self) -> np.ndarray:
        L1 = self.L1
        alpha = np.linalg.solve(L1, -self.L2)
        rows = alpha.sum(axis=1)
        if alpha.min() < -WEIGHT_TOL or np.max(np.abs(rows - 1.0)) > WEIGHT_TOL:
            raise InputError(
                "the containment weights cannot be computed accurately: `L1` has condition "
                f"number {np.linalg.cond(L1):.3g} (edge weights spanning too many orders of "
                "magnitude); rescale the weights or give `alpha` explicitly"
            )
        alpha = np.clip(alpha, 0.0, None)  # round-off only, checked above
        alpha /= alpha.sum(axis=1, keepdims=True)
        alpha.flags.writeable = False
        return alpha

    # ------------------------------------------------------------------------ misc

    def to_networkx(self) -> Any:
        """The graph as a ``networkx.DiGraph`` (needs networkx, which fomas does not require).

        Nodes are ``0..N+M-1`` with attributes ``role`` (``"follower"`` or ``"leader"``)
        and ``label`` (``"F0"``, ..., ``"L0"``, ...); edges carry ``weight``.
        :meth:`from_networkx` reads it back.

        Returns
        -------
        networkx.DiGraph
            ``N + M`` nodes and the graph's edges ``src -> dst``.

        Raises
        ------
        ImportError
            If networkx is not installed.

        Examples
        --------
        >>> g = Topology.chain(2, 1).to_networkx()
        >>> sorted(g.edges(data="weight")), g.nodes[2]["label"]
        ([(0, 1, 1.0), (2, 0, 1.0)], 'L0')
        """
        try:
            import networkx as nx
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("Topology.to_networkx needs networkx: pip install networkx") from None
        n = self.n_followers
        g = nx.DiGraph()
        for node in range(n + self.n_leaders):
            g.add_node(node, role="follower" if node < n else "leader", label=_label(node, n))
        g.add_weighted_edges_from(self.edges)
        return g

    @classmethod
    def from_networkx(
        cls, graph: Any, *, leaders: Iterable[Any] | None = None, require_reach: bool = True
    ) -> Topology:
        """A topology from a ``networkx`` graph (the inverse of :meth:`to_networkx`).

        Leaders are the nodes whose ``role`` attribute is ``"leader"``, or the nodes named
        in ``leaders``; every other node is a follower. Followers, then leaders, are
        numbered in the graph's node order. An edge ``u -> v`` means ``v`` listens to
        ``u``, with its ``weight`` attribute (default 1). An undirected graph's edge
        counts both ways, except into a leader (leaders listen to no one); a directed
        edge into a leader is refused, as in :meth:`from_edges`.

        Parameters
        ----------
        graph : networkx.Graph or networkx.DiGraph
            The graph.
        leaders : iterable or None, optional
            The graph's nodes that are leaders; by default those whose ``role``
            attribute is ``"leader"``.
        require_reach : bool, default True
            Refuse a graph in which some follower has no directed path from any leader
            (see :meth:`check`); ``False`` builds it anyway (for inspection or
            :meth:`repair`).

        Returns
        -------
        Topology
            The graph, renumbered: followers, then leaders, in the graph's node order.

        Raises
        ------
        InputError
            If ``graph`` is not a networkx graph, ``leaders`` names nodes the graph
            lacks, or the edges are refused as in :meth:`from_edges`.

        Examples
        --------
        >>> top = Topology.chain(3, 2, weight=0.5)
        >>> Topology.from_networkx(top.to_networkx()) == top
        True
        """
        if not hasattr(graph, "nodes") or not hasattr(graph, "edges"):
            raise InputError(f"`graph` must be a networkx graph, got {type(graph).__name__}")
        nodes = list(graph.nodes)
        if leaders is None:
            lead = [v for v in nodes if graph.nodes[v].get("role") == "leader"]
        else:
            lead = list(leaders)
            missing = [v for v in lead if v not in graph]
            if missing:
                raise InputError(f"`leaders` names nodes the graph lacks: {missing!r}")
        is_lead = set(lead)
        order = [v for v in nodes if v not in is_lead] + [v for v in nodes if v in is_lead]
        index = {v: i for i, v in enumerate(order)}
        directed = bool(graph.is_directed())
        edges = []
        for u, v, w in graph.edges(data="weight", default=1.0):
            pairs = [(u, v)] if directed else [(u, v), (v, u)]
            edges += [
                (index[a], index[b], float(w)) for a, b in pairs if directed or b not in is_lead
            ]
        n = len(order) - len(lead)
        return cls.from_edges(n, len(lead), edges, require_reach=require_reach)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Topology):
            return NotImplemented
        return (
            self.adjacency.shape == other.adjacency.shape
            and self.pinning.shape == other.pinning.shape
            and bool(np.array_equal(self.adjacency, other.adjacency))
            and bool(np.array_equal(self.pinning, other.pinning))
        )

    def __hash__(self) -> int:
        return hash((self.pinning.shape, self.adjacency.tobytes(), self.pinning.tobytes()))

    def __repr__(self) -> str:
        return (
            f"Topology(n_followers={self.n_followers}, n_leaders={self.n_leaders}, "
            f"n_edges={self.n_edges})"
        )


def _positions(name: str, value: Any) -> np.ndarray:
    arr = finite_array(name, value)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise InputError(
            f"`{name}` must have shape (n, d) with n >= 1 agents, got shape {arr.shape}"
        )
    return arr


# ---------------------------------------------------------------- explicit weights


def check_weights(
    alpha: Any,
    *,
    n_followers: int | None = None,
    n_leaders: int | None = None,
    name: str = "alpha",
) -> np.ndarray:
    """Check explicitly given containment weights and return them as a float array.

    Parameters
    ----------
    alpha : array_like
        Finite ``(N, M)`` matrix, one row per follower and one column per leader,
        nonnegative, with every row summing to 1 within ``WEIGHT_TOL = 1e-9``.
    n_followers : int or None, optional
        Number of followers ``N``, the rows ``alpha`` must have (not checked when
        None).
    n_leaders : int or None, optional
        Number of leaders ``M``, the columns ``alpha`` must have (not checked when
        None).
    name : str, default "alpha"
        The field named in error messages.

    Returns
    -------
    numpy.ndarray
        ``(N, M)`` float copy of ``alpha``.

    Raises
    ------
    InputError
        If ``alpha`` is not a finite 2-d matrix of the expected shape, has a negative
        entry or a row not summing to 1.

    Examples
    --------
    >>> check_weights([[0.5, 0.5], [1.0, 0.0]])
    array([[0.5, 0.5],
           [1. , 0. ]])
    >>> check_weights([[0.5, 0.6]])
    Traceback (most recent call last):
    ...
    fomas.errors.InputError: `alpha` rows must sum to 1 (within 1e-09); row 0 sums to 1.1
    """
    arr = np.array(finite_array(name, alpha), dtype=float)
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise InputError(
            f"`{name}` must be an (N, M) matrix, one row per follower and one column per "
            f"leader, got shape {arr.shape}"
        )
    for what, size, axis in (("n_followers", n_followers, 0), ("n_leaders", n_leaders, 1)):
        if size is not None and arr.shape[axis] != _count(what, size):
            raise InputError(
                f"`{name}` must have shape ({n_followers or 'N'}, {n_leaders or 'M'}) "
                f"(followers, leaders), got shape {arr.shape}"
            )
    neg = np.argwhere(arr < 0)
    if neg.size:
        rows = np.unique(neg[:, 0])
        shown = [f"{name}[{i}, {j}] = {arr[i, j]:.6g}" for i, j in neg[:_MAX_LISTED]]
        raise InputError(
            f"`{name}` must be nonnegative; negative entries in rows {rows.tolist()}: "
            + _listed(shown, len(neg), "entries")
        )
    sums = arr.sum(axis=1)
    bad = np.flatnonzero(np.abs(sums - 1.0) > WEIGHT_TOL)
    if bad.size:
        shown = [f"row {i} sums to {sums[i]:.12g}" for i in bad[:_MAX_LISTED]]
        raise InputError(
            f"`{name}` rows must sum to 1 (within {WEIGHT_TOL:g}); "
            + _listed(shown, bad.size, "rows")
        )
    return arr
