import numpy as np
import pytest
from scipy.spatial import ConvexHull

from fomas.errors import InputError
from fomas.network import Topology, check_weights, hull_distance, in_hull

# --------------------------------------------------------------------- topology


def _hand_graph(**kw):
    # L0 -> F0;  F0 -> F1, L1 -> F1;  F0 -> F2 (w 1), F1 -> F2 (w 2)
    return Topology.from_edges(3, 2, [(3, 0), (0, 1), (4, 1), (0, 2), (1, 2, 2.0)], **kw)


def test_containment_weights_of_a_hand_built_graph():
    top = _hand_graph()
    # x0 = L0;  x1 = (x0 + L1) / 2;  x2 = (x0 + 2 x1) / 3
    expected = np.array([[1.0, 0.0], [0.5, 0.5], [2 / 3, 1 / 3]])
    np.testing.assert_allclose(top.containment_weights(), expected, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(
        top.adjacency, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 2.0, 0.0]]
    )
    np.testing.assert_array_equal(top.pinning, [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    np.testing.assert_array_equal(top.L1, [[1.0, 0, 0], [-1, 2, 0], [-1, -2, 3]])
    np.testing.assert_array_equal(top.L2, -top.pinning)
    L = top.laplacian()
    assert L.shape == (5, 5)
    np.testing.assert_array_equal(L[:3, :3], top.L1)
    np.testing.assert_array_equal(L[:3, 3:], top.L2)
    np.testing.assert_array_equal(L[3:], 0.0)
    np.testing.assert_array_equal(L.sum(axis=1), 0.0)
    assert top.in_neighbors(2) == [0, 1]
    assert top.in_neighbors("F1") == [0, 4]
    assert top.in_neighbors("L0") == []
    assert top.n_followers == 3
    assert top.n_leaders == 2
    assert top.n_edges == 5


def test_edges_labels_and_matrices_round_trip():
    top = _hand_graph()
    assert top.edges == ((0, 1, 1.0), (0, 2, 1.0), (1, 2, 2.0), (3, 0, 1.0), (4, 1, 1.0))
    assert Topology.from_edges(3, 2, top.edges) == top
    assert Topology.from_adjacency(top.adjacency, top.pinning) == top
    labelled = Topology.from_edges(
        3, 2, [("L0", "F0"), ("F0", "F1"), ("l1", "f1"), ("F0", "F2"), ("F1", "F2", 2)]
    )
    assert labelled == top
    assert hash(labelled) == hash(top)
    assert top != Topology.chain(3, 2)
    with pytest.raises(ValueError, match="read-only"):
        top.adjacency[0, 1] = 1.0
    with pytest.raises(AttributeError):
        top.pinning = np.ones((3, 2))


def test_networkx_round_trip_and_plain_graphs():
    """Graphs come in from networkx and go out to it: the round trip is exact; a plain
    graph names its leaders; an undirected edge counts both ways except into a leader."""
    nx = pytest.importorskip("networkx")
    for top in (_hand_graph(), Topology.ring(5, 2, weight=0.5), Topology.chain(4, 1)):
        assert Topology.from_networkx(top.to_networkx()) == top
    g = nx.Graph()
    g.add_edge("a", "b", weight=2.0)
    g.add_edge("lead", "a")
    top = Topology.from_networkx(g, leaders=["lead"])
    assert (top.n_followers, top.n_leaders) == (2, 1)
    assert top.adjacency.tolist() == [[0.0, 2.0], [2.0, 0.0]]
    assert top.pinning.tolist() == [[1.0], [0.0]]
    d = nx.DiGraph([("a", "lead")])
    with pytest.raises(InputError, match="goes into leader"):
        Topology.from_networkx(d, leaders=["lead"])
    with pytest.raises(InputError, match="lacks"):
        Topology.from_networkx(d, leaders=["x"])


def test_to_networkx():
    nx = pytest.importorskip("networkx")
    g = _hand_graph().to_networkx()
    assert isinstance(g, nx.DiGraph)
    assert g.number_of_nodes() == 5
    assert g.nodes[4] == {"role": "leader", "label": "L1"}
    assert g.edges[1, 2]["weight"] == 2.0
    assert set(g.predecessors(2)) == {0, 1}


def _generated(kind, n, m, seed):
    rng = np.random.default_rng(seed)
    if kind == "random-sparse":
        return Topology.random(n, m, 0.0, rng)
    if kind == "random":
        return Topology.random(n, m, min(1.0, 3.0 / n), rng, p_leader=0.1, weight=(0.5, 2.0))
    if kind == "ring":
        return Topology.ring(n, m, weight=0.5 + seed)
    if kind == "chain":
        return Topology.chain(n, m, weight=1.0 + seed)
    k = 1 + seed % 3
    return Topology.k_nearest(rng.normal(size=(n, 3)), rng.normal(size=(m, 3)), min(k, n + m - 1))


KINDS = ["random-sparse", "random", "ring", "chain", "k_nearest"]
SIZES = [(1, 1), (2, 3), (7, 2), (40, 5), (200, 6)]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(("n", "m"), SIZES)
def test_generated_graphs_give_convex_containment_weights(kind, n, m):
    for seed in range(3):
        top = _generated(kind, n, m, seed)
        assert (top.n_followers, top.n_leaders) == (n, m)
        assert top.unreached_followers() == []
        top.check()
        alpha = top.containment_weights()
        assert alpha.shape == (n, m)
        assert np.all(alpha >= 0)
        np.testing.assert_allclose(alpha.sum(axis=1), 1.0, rtol=0, atol=1e-12)
        check_weights(alpha, n_followers=n, n_leaders=m)
        np.testing.assert_allclose(top.L1 @ alpha, -top.L2, atol=1e-10)
        assert np.all(np.diag(top.adjacency) == 0)
        if kind != "k_nearest":  # every leader feeds at least one follower
            assert np.all(top.pinning.any(axis=0))
            assert np.all(alpha.max(axis=0) > 0)


def test_ring_and_chain_semantics():
    ring = Topology.ring(6, 3)
    assert [e[:2] for e in ring.edges if e[0] < 6] == [(i, (i + 1) % 6) for i in range(6)]
    assert [e[:2] for e in ring.edges if e[0] >= 6] == [(6, 0), (7, 2), (8, 4)]
    many = Topology.ring(2, 5)  # more leaders than followers: they share followers
    assert np.all(many.pinning.sum(axis=1) >= 2)
    chain = Topology.chain(4, 3)
    assert [e[:2] for e in chain.edges] == [(0, 1), (1, 2), (2, 3), (4, 0), (5, 0), (6, 0)]
    np.testing.assert_allclose(chain.containment_weights(), 1 / 3)
    assert Topology.chain(1, 2).edges == ((1, 0, 1.0), (2, 0, 1.0))


def test_same_seed_gives_the_same_graph():
    for kind in ("random", "random-sparse", "k_nearest"):
        a, b = _generated(kind, 60, 4, 11), _generated(kind, 60, 4, 11)
        assert a == b
        assert a.edges == b.edges
    assert _generated("random", 60, 4, 11) != _generated("random", 60, 4, 12)


def test_repair_adds_one_edge_per_source_component():
    # reached: F0.  unreached: {F1, F2} (a cycle), F3 -> F4, F5 alone, F1 -> F6
    edges = [(7, 0), (1, 2), (2, 1), (3, 4), (1, 6)]
    top = Topology.from_edges(7, 1, edges, require_reach=False)
    assert top.unreached_followers() == [1, 2, 3, 4, 5, 6]
    fixed = top.repair(np.random.default_rng(5), weight=(1.0, 3.0))
    assert fixed.unreached_followers() == []
    assert fixed.n_edges == top.n_edges + 3  # sources {F1, F2}, {F3}, {F5}
    new = set(fixed.edges) - set(top.edges)
    assert sorted(dst for _, dst, _ in new) in ([1, 3, 5], [2, 3, 5])
    assert all(src in (0, 7) and 1.0 <= w <= 3.0 for src, _, w in new)
    assert fixed == top.repair(np.random.default_rng(5), weight=(1.0, 3.0))
    assert fixed.repair(np.random.default_rng(0)) is fixed


def test_k_nearest_listens_to_nearest_and_repairs_with_the_shortest_edge():
    # cluster A near the leaders, cluster B far away: with k = 2 nobody in B hears A
    a = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    b = np.array([[10.0, 0.0], [11.0, 0.0], [10.0, 1.0]])
    leaders = np.array([[-1.0, 0.0], [-1.0, 1.0]])
    top = Topology.k_nearest(np.concatenate([a, b]), leaders, k=2)
    assert top.unreached_followers() == []
    assert np.all(np.count_nonzero(np.hstack([top.adjacency, top.pinning]), axis=1) >= 2)
    assert top.n_edges == 6 * 2 + 1
    # the repair edge into cluster B: nearest pair is follower 1 (1, 0) -> follower 3 (10, 0)
    assert (1, 3, 1.0) in top.edges
    # follower 0 (origin) hears its two nearest: follower 1 and follower 2 (distance 1, ties
    # with leader 6 at distance 1 go to the lower node index)
    assert top.in_neighbors(0) == [1, 2]


def test_unreached_followers_are_refused_and_named():
    edges = [(5, 0), (0, 1), (3, 2), (2, 3), (1, 4)]
    with pytest.raises(InputError, match=r"followers \[2, 3\] are reached by no leader"):
        Topology.from_edges(5, 1, edges)
    top = Topology.from_edges(5, 1, edges, require_reach=False)
    assert top.unreached_followers() == [2, 3]
    with pytest.raises(InputError, match=r"followers \[2, 3\] are reached by no leader"):
        top.check()
    with pytest.raises(InputError, match="directed path from at least one leader"):
        top.containment_weights()
    with pytest.raises(InputError, match=r"follower \[1\] is reached by no leader"):
        Topology.from_adjacency(np.zeros((2, 2)), [[1.0], [0.0]])


BAD_TOPOLOGIES = [
    (lambda: Topology.from_edges(0, 1, []), "`n_followers` must be an integer >= 1, got 0"),
    (lambda: Topology.from_edges(2, 0, []), "`n_leaders` must be an integer >= 1, got 0"),
    (lambda: Topology.from_edges(2.5, 1, []), "`n_followers` must be an integer"),
    (lambda: Topology.from_edges(2, 1, 5), "`edges` must be a sequence"),
    (lambda: Topology.from_edges(2, 1, [(2, 0), (1,)]), r"`edges\[1\]` must be \(src, dst\)"),
    (
        lambda: Topology.from_edges(2, 1, [(2, 0), (0, 2)]),
        r"`edges\[1\]` = \(0, 2\) goes into leader 2 \(L0\); leaders have no in-neighbours",
    ),
    (lambda: Topology.from_edges(2, 1, [(1, 1)]), r"`edges\[0\]` = \(1, 1\) is a self loop"),
    (
        lambda: Topology.from_edges(2, 1, [(2, 0), (0, 7)]),
        r"`edges\[1\]` has node 7 out of range; nodes are 0..2",
    ),
    (lambda: Topology.from_edges(2, 1, [(-1, 0)]), r"`edges\[0\]` has node -1 out of range"),
    (lambda: Topology.from_edges(2, 1, [("L3", "F0")]), r"there are 1 leaders \(L0..L0\)"),
    (lambda: Topology.from_edges(2, 1, [("X1", "F0")]), r"`edges\[0\]` has node 'X1'"),
    (
        lambda: Topology.from_edges(2, 1, [(2, 0, -1.0)]),
        r"`edges\[0\]` has weight -1.0; edge weights must be finite and > 0",
    ),
    (lambda: Topology.from_edges(2, 1, [(2, 0, np.nan)]), r"`edges\[0\]` has weight nan"),
    (lambda: Topology.from_edges(2, 1, [(2, 0, 0)]), r"`edges\[0\]` has weight 0"),
    (
        lambda: Topology.from_edges(2, 1, [(2, 0), (0, 1), (2, 0, 3)]),
        r"`edges\[2\]` repeats the edge 2 -> 0 of `edges\[0\]`",
    ),
    (lambda: Topology.from_adjacency(np.zeros((2, 3)), np.ones((2, 1))), "`A_ff` must be a square"),
    (lambda: Topology.from_adjacency(np.zeros((0, 0)), np.ones((0, 1))), "`A_ff` must be a square"),
    (lambda: Topology.from_adjacency(np.zeros((2, 2)), np.ones((3, 1))), r"`B_fl` must have shape"),
    (lambda: Topology.from_adjacency(np.zeros((2, 2)), np.ones((2, 0))), "M >= 1 leaders"),
    (
        lambda: Topology.from_adjacency([[0, -1], [1, 0]], np.ones((2, 1))),
        r"`A_ff` must be >= 0 \(edge weights\), got A_ff\[0, 1\] = -1.0",
    ),
    (
        lambda: Topology.from_adjacency(np.zeros((2, 2)), [[1.0], [-2.0]]),
        r"`B_fl` must be >= 0 .* B_fl\[1, 0\] = -2.0",
    ),
    (
        lambda: Topology.from_adjacency([[0.5, 0], [1, 0]], np.ones((2, 1))),
        r"`A_ff` must have a zero diagonal \(no self loops\), got A_ff\[0, 0\] = 0.5",
    ),
    (
        lambda: Topology.from_adjacency([[0, np.inf], [1, 0]], np.ones((2, 1))),
        "`A_ff` must be finite",
    ),
    (lambda: Topology(np.zeros((2, 2)), np.ones((2, 1)), require_reach=1), "`require_reach`"),
    (lambda: Topology.random(5, 2, 1.5, np.random.default_rng(0)), r"`p` must be a probability"),
    (
        lambda: Topology.random(5, 2, 0.1, np.random.default_rng(0), p_leader=-0.1),
        "`p_leader` must be a probability",
    ),
    (lambda: Topology.random(5, 2, 0.1, 42), r"`rng` must be a numpy.random.Generator .*got 42"),
    (
        lambda: Topology.random(5, 2, 0.1, np.random.default_rng(0), weight=(2.0, 1.0)),
        r"`weight` range \(low, high\) needs low <= high",
    ),
    (lambda: Topology.ring(3, 1, weight=0.0), "`weight` must be a finite edge weight > 0, got 0.0"),
    (lambda: Topology.chain(3, 1, weight=np.nan), "`weight` must be a finite edge weight"),
    (lambda: Topology.k_nearest(np.zeros((3, 2)), np.zeros((1, 2)), 0), "`k` must be an integer"),
    (lambda: Topology.k_nearest(np.zeros((3, 2)), np.zeros((1, 2)), 4), "`k` must be at most"),
    (
        lambda: Topology.k_nearest(np.zeros((3, 2)), np.zeros((1, 3)), 1),
        "`positions_l` must have the dimension d = 2",
    ),
    (lambda: Topology.k_nearest(np.zeros((0, 2)), np.zeros((1, 2)), 1), "`positions_f` must have"),
    (lambda: Topology.chain(3, 1).in_neighbors(9), "`node` has node 9 out of range"),
]


@pytest.mark.parametrize(("make", "match"), BAD_TOPOLOGIES)
def test_bad_topology_input_names_the_field(make, match):
    with pytest.raises(InputError, match=match):
        make()


def test_check_weights():
    alpha = check_weights([[0.25, 0.75], [1.0, 0.0]], n_followers=2, n_leaders=2)
    assert alpha.dtype == float
    with pytest.raises(InputError, match=r"`alpha` must be nonnegative; negative entries in rows"):
        check_weights([[1.2, -0.2], [0.5, 0.5]])
    with pytest.raises(InputError, match=r"alpha\[0, 1\] = -0.2"):
        check_weights([[1.2, -0.2], [0.5, 0.5]])
    with pytest.raises(InputError, match=r"rows must sum to 1 \(within 1e-09\); row 1 sums to 0.9"):
        check_weights([[0.5, 0.5], [0.4, 0.5], [0.0, 1.0]])
    with pytest.raises(InputError, match=r"row 0 sums to 1\.2, row 2 sums to 0"):
        check_weights([[0.6, 0.6], [0.5, 0.5], [0.0, 0.0]])
    check_weights([[0.5, 0.5 + 5e-10]])  # within tolerance
    with pytest.raises(InputError, match=r"`alpha` must be an \(N, M\) matrix"):
        check_weights([0.5, 0.5])
    with pytest.raises(InputError, match=r"`alpha` must have shape \(3, 2\)"):
        check_weights([[0.5, 0.5]], n_followers=3, n_leaders=2)
    with pytest.raises(InputError, match="`alpha` must be finite"):
        check_weights([[np.nan, 1.0]])
    with pytest.raises(InputError, match=r"`scenario\.alpha` must be nonnegative"):
        check_weights([[-1.0, 2.0]], name="scenario.alpha")


# ------------------------------------------------------------------------- hull


def _seg_dist(p, a, b):
    """Distances of points (P, d) to the segment [a, b]."""
    ab = b - a
    L2 = ab @ ab
    t = np.zeros(len(p)) if L2 == 0 else np.clip((p - a) @ ab / L2, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _tri_dist(p, a, b, c):
    """Distances of points (P, 3) to the triangle abc (plane, else nearest edge)."""
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n)
    h = (p - a) @ n
    q = p - h[:, None] * n
    inside = np.ones(len(p), dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.cross(v - u, q - u) @ n >= 0
    edges = np.min([_seg_dist(p, a, b), _seg_dist(p, b, c), _seg_dist(p, c, a)], axis=0)
    return np.where(inside, np.abs(h), edges)


def _reference(p, v):
    """Brute-force distance to a full-dimensional hull in 2-D or 3-D, via ConvexHull."""
    hull = ConvexHull(v)
    inside = np.all(p @ hull.equations[:, :-1].T + hull.equations[:, -1] <= 0, axis=1)
    if v.shape[1] == 2:
        per = [_seg_dist(p, v[i], v[j]) for i, j in hull.simplices]
    else:
        per = [_tri_dist(p, v[i], v[j], v[k]) for i, j, k in hull.simplices]
    return np.where(inside, 0.0, np.min(per, axis=0))


@pytest.mark.parametrize("method", ["auto", "enumerate", "qhull"])
@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("m", [4, 7, 12])
def test_hull_distance_matches_brute_force(method, d, m):
    rng = np.random.default_rng(100 * d + m)
    v = rng.normal(size=(m, d))
    p = rng.normal(size=(300, d)) * 1.5
    got = hull_distance(p, v, method=method)
    np.testing.assert_allclose(got, _reference(p, v), rtol=0, atol=1e-9)
    assert np.any(got == 0)
    assert np.any(got > 0)


@pytest.mark.parametrize("method", ["enumerate", "qhull"])
@pytest.mark.parametrize("d", [1, 2, 3])
def test_inside_points_give_exactly_zero(method, d):
    rng = np.random.default_rng(d)
    v = rng.normal(size=(d + 3, d))
    w = rng.dirichlet(np.ones(d + 3), size=200)
    p = w @ v
    assert np.all(hull_distance(p, v, method=method) == 0.0)
    assert np.all(hull_distance(v, v, method=method) <= 1e-15)  # the vertices themselves
    assert np.all(in_hull(p, v, method=method))


@pytest.mark.parametrize("method", ["enumerate", "qhull"])
def test_degenerate_hulls(method):
    rng = np.random.default_rng(7)
    p1 = rng.normal(size=(100, 1)) * 3
    # d = 1: an interval
    v1 = np.array([[-1.0], [2.0], [0.5]])
    expect = np.maximum(np.maximum(-1.0 - p1[:, 0], p1[:, 0] - 2.0), 0.0)
    np.testing.assert_allclose(hull_distance(p1, v1, method=method), expect, atol=1e-12)
    for d in (2, 3):
        p = rng.normal(size=(200, d)) * 2
        # one vertex, also repeated
        x = rng.normal(size=d)
        for v in (x[None], np.repeat(x[None], 4, axis=0)):
            np.testing.assert_allclose(
                hull_distance(p, v, method=method), np.linalg.norm(p - x, axis=1), atol=1e-12
            )
        # collinear vertices: the segment between the extreme ones
        a, u = rng.normal(size=d), rng.normal(size=d)
        t = np.array([0.3, -1.0, 2.0, 0.0, 1.5])
        v = a + t[:, None] * u
        np.testing.assert_allclose(
            hull_distance(p, v, method=method), _seg_dist(p, a - u, a + 2 * u), atol=1e-9
        )
    # coplanar vertices in 3-D (and M = d = 3, a triangle)
    p = rng.normal(size=(300, 3)) * 2
    for m in (3, 6):
        xy = rng.normal(size=(m, 2))
        v = np.column_stack([xy, np.zeros(m)])
        # a triangle; else the offset from the plane and the distance within it
        expect = _tri_dist(p, *v) if m == 3 else np.hypot(p[:, 2], _reference(p[:, :2], xy))
        np.testing.assert_allclose(hull_distance(p, v, method=method), expect, atol=1e-9)
        # a tilted copy: rotation and shift do not change distances
        rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        shift = rng.normal(size=3)
        np.testing.assert_allclose(
            hull_distance(p @ rot.T + shift, v @ rot.T + shift, method=method),
            expect,
            atol=1e-9,
        )


def test_hull_distance_batches_broadcast():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(5, 6, 3))
    p = rng.normal(size=(5, 8, 3))
    got = hull_distance(p, v)
    assert got.shape == (5, 8)
    for t in range(5):
        np.testing.assert_allclose(got[t], _reference(p[t], v[t]), atol=1e-9)
    np.testing.assert_allclose(hull_distance(p, v, method="qhull"), got, atol=1e-12)
    shared = hull_distance(p, v[0])  # one hull for every sample
    np.testing.assert_allclose(shared, _reference(p.reshape(-1, 3), v[0]).reshape(5, 8), atol=1e-9)
    fixed_points = hull_distance(p[0], v)  # (P, d) against (T, M, d)
    assert fixed_points.shape == (5, 8)
    np.testing.assert_allclose(fixed_points[2], hull_distance(p[0], v[2]), atol=0)
    assert hull_distance(np.zeros((0, 2)), np.eye(2)).shape == (0,)
    many = rng.normal(size=(40, 3))  # auto switches to qhull for many vertices
    q = rng.normal(size=(50, 3)) * 3
    np.testing.assert_allclose(hull_distance(q, many), _reference(q, many), atol=1e-9)


@pytest.mark.parametrize(
    ("args", "kw", "match"),
    [
        (([1.0, 2.0], np.eye(2)), {}, r"`points` must have shape \(..., P, d\)"),
        ((np.zeros((3, 2)), np.zeros((0, 2))), {}, r"`vertices` must have shape \(..., M, d\)"),
        ((np.zeros((3, 2)), np.zeros((3, 3))), {}, "`vertices` must be in the dimension d = 2"),
        ((np.zeros((2, 3, 2)), np.zeros((4, 3, 2))), {}, "do not broadcast"),
        ((np.full((3, 2), np.nan), np.eye(2)), {}, "`points` must be finite"),
        ((np.zeros((3, 2)), np.eye(2)), {"method": "nnls"}, "`method` must be one of"),
    ],
)
def test_bad_hull_input(args, kw, match):
    with pytest.raises(InputError, match=match):
        hull_distance(*args, **kw)


def test_in_hull_tolerance():
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    p = np.array([[0.5, -1e-10], [0.5, -1e-6], [0.2, 0.2]])
    assert in_hull(p, tri).tolist() == [True, False, True]
    assert in_hull(p, tri, tol=1e-5).tolist() == [True, True, True]
    with pytest.raises(InputError, match="`tol` must be a finite number >= 0"):
        in_hull(p, tri, tol=-1.0)


def test_enumerated_subsets_cover_every_vertex_count():
    # small M in 3-D: every subset size up to min(M, d + 1)
    rng = np.random.default_rng(0)
    p = rng.normal(size=(50, 3))
    for m in range(1, 6):
        v = rng.normal(size=(m, 3))
        a = hull_distance(p, v, method="enumerate")
        b = hull_distance(p, v, method="qhull")
        np.testing.assert_allclose(a, b, atol=1e-12)


@pytest.mark.parametrize("onset", [float("nan"), float("inf"), -1.0])
def test_attack_onsets_must_be_finite_times(onset):
    from fomas.agents import GPSSpoofing
    from fomas.network import FalseData

    with pytest.raises(InputError, match="finite time >= 0"):
        GPSSpoofing(agents=[0], bias=0.5, onset=onset)
    with pytest.raises(InputError, match="finite time >= 0"):
        FalseData(links=[(0, 1)], value=0.5, onset=onset)


def test_gl_weights_of_no_steps_is_empty():
    from fomas.fractional.weights import gl_weights

    assert gl_weights(0.5, 0).shape == (0,)


def test_one_input_matrix_per_leader_is_refused():
    from fomas.agents import Constant, Leaders

    with pytest.raises(InputError, match="one input matrix per leader is not supported"):
        Leaders(np.zeros((2, 2)), B=np.ones((3, 2, 1)), reference=Constant(1.0))
    assert Leaders(np.zeros((2, 2)), B=[0.0, 1.0], reference=Constant(1.0)).B.shape == (2, 1)


def test_the_graph_search_and_strong_components_are_scipys():
    """The reach of the leaders and the strong components of what they miss (computed
    without scipy.sparse, which ``fomas run`` then never imports) against scipy's
    csgraph on random graphs."""
    from scipy.sparse import csgraph, csr_matrix

    from fomas.network.topology import _strong_components, _unreached

    def groups(labels):
        out: dict[int, list[int]] = {}
        for i, lab in enumerate(labels):
            out.setdefault(int(lab), []).append(i)
        return sorted(map(tuple, out.values()))

    rng = np.random.default_rng(3)
    for _ in range(400):
        n, m = int(rng.integers(1, 30)), int(rng.integers(1, 4))
        A = (rng.random((n, n)) < rng.uniform(0, 0.25)) * rng.normal(size=(n, n))
        np.fill_diagonal(A, 0.0)
        B = (rng.random((n, m)) < rng.uniform(0, 0.2)) * rng.uniform(0.1, 2.0, size=(n, m))
        g = np.zeros((n + 1, n + 1))
        g[:n, :n] = A.T  # g[src, dst]
        g[n, :n] = B.any(axis=1)
        order = csgraph.breadth_first_order(csr_matrix(g), n, return_predecessors=False)
        reached = np.zeros(n + 1, dtype=bool)
        reached[order] = True
        np.testing.assert_array_equal(_unreached(A, B), np.flatnonzero(~reached[:n]))
        dst, src = np.nonzero(A)  # A[i, j]: j -> i
        k, labels = csgraph.connected_components(csr_matrix(A.T), connection="strong")
        k2, labels2 = _strong_components(n, src, dst)
        assert k2 == k
        assert groups(labels2) == groups(labels)
