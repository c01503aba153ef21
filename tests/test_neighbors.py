"""spacetrees.neighbors against scipy.spatial.cKDTree: every method and option on random and degenerate
inputs (duplicates, all points equal, one point, empty trees, lattices), the errors, and the grid.

Kernels compile once per dtype: float64 everywhere, float32 for the build, k-NN and ball queries only;
trees are built once per module."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

scipy_spatial = pytest.importorskip("scipy.spatial")
from spacetrees.neighbors import KDTree, PointGrid, cKDTree  # noqa: E402
from spacetrees.neighbors import _build  # noqa: E402

cKD = scipy_spatial.cKDTree
PS = [1, 2, 3.5, np.inf]


def minkowski(a, b, p, box=None):
    diff = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))
    if box is not None:
        diff = np.minimum(diff, box - diff)
    if np.isinf(p):
        return diff.max(axis=-1)
    return (diff**p).sum(axis=-1) ** (1.0 / p)


def assert_knn(ours, ref, data, x, p, box=None):
    """Distances equal to 1e-12 relative; indices equal except between points at the same distance."""
    (d, i), (rd, ri) = ours, ref
    d, i, rd, ri = map(np.asarray, (d, i, rd, ri))
    assert d.shape == rd.shape and i.shape == ri.shape and i.dtype == ri.dtype and d.dtype == rd.dtype
    np.testing.assert_allclose(d, rd, rtol=1e-12, atol=0)
    diff = i != ri
    if diff.any():
        xq = np.broadcast_to(np.asarray(x, np.float64)[..., None, :] if d.ndim > x.ndim - 1 else x,
                             i.shape + (data.shape[1],))[diff]
        found = i[diff]
        assert (found < len(data)).all()
        np.testing.assert_allclose(minkowski(xq, data[found], p, box), d[diff], rtol=1e-12)


def assert_lists(ours, ref):
    assert len(ours) == len(ref)
    for a, b in zip(ours, ref):
        assert list(a) == sorted(b)


@pytest.fixture(scope="module")
def clouds():
    rng = np.random.default_rng(7)
    out = {}
    for m in (1, 2, 3, 5):
        data = rng.normal(size=(600, m))
        out[m] = (data, KDTree(data, leafsize=4), cKD(data, leafsize=4), rng.normal(size=(300, m)) * 1.2)
    return out


@pytest.mark.parametrize("m", [1, 2, 3, 5])
@pytest.mark.parametrize("p", PS)
def test_query_matches_scipy(clouds, m, p):
    data, tree, ref, x = clouds[m]
    for k in (1, 6, [1, 3, 7], [2]):
        assert_knn(tree.query(x, k=k, p=p), ref.query(x, k=k, p=p), data, x, p)
    # a single point gives scalars for k = 1, arrays otherwise
    d, i = tree.query(x[0], p=p)
    assert isinstance(d, float) and isinstance(i, np.intp)
    assert_knn(tree.query(x[0], k=3, p=p), ref.query(x[0], k=3, p=p), data, x[0], p)


def test_query_shapes_bounds_and_misses(clouds):
    data, tree, ref, x = clouds[3]
    xx = x[:24].reshape(2, 3, 4, 3)
    for k in (1, 5, [1, 4]):
        assert_knn(tree.query(xx, k=k), ref.query(xx, k=k), data, xx, 2)
    for dub in (0.0, 0.3, 1.0):
        ours, want = tree.query(x, k=4, distance_upper_bound=dub), ref.query(x, k=4, distance_upper_bound=dub)
        assert_knn(ours, want, data, x, 2)
        assert np.array_equal(ours[1] == len(data), want[1] == len(data))
    # more neighbours than points
    small = KDTree(data[:3])
    d, i = small.query(x[:5], k=5)
    assert np.isinf(d[:, 3:]).all() and (i[:, 3:] == 3).all()
    assert tree.query(np.zeros((0, 3)), k=2)[0].shape == (0, 2)


def test_query_eps_is_within_bound(clouds):
    data, tree, ref, x = clouds[3]
    exact = ref.query(x, k=5)[0]
    for p in (2, np.inf):
        approx = tree.query(x, k=5, eps=0.5, p=p)[0]
        exact = ref.query(x, k=5, p=p)[0]
        assert (approx <= exact * 1.5 * (1 + 1e-12)).all() and (approx >= exact * (1 - 1e-12)).all()


def test_float32_data_is_kept_and_matches_float64():
    rng = np.random.default_rng(3)
    data = rng.random((500, 3)).astype(np.float32)
    x = rng.random((200, 3))
    tree = KDTree(data, leafsize=8)
    assert tree.data.dtype == np.float32 and tree.layout.points.dtype == np.float32
    ref = cKD(data.astype(np.float64))
    assert_knn(tree.query(x, k=[1, 4]), ref.query(x, k=[1, 4]), data, x, 2)
    assert_lists(tree.query_ball_point(x, 0.15), ref.query_ball_point(x, 0.15))


def test_build_modes_agree_and_parallel_build(monkeypatch):
    rng = np.random.default_rng(5)
    data = rng.normal(size=(3000, 3))
    x = rng.normal(size=(5000, 3))  # over SORT_MIN_QUERIES: Morton-ordered
    want = cKD(data).query(x, k=5)
    for balanced in (True, False):
        for compact in (True, False):
            tree = KDTree(data, leafsize=3, balanced_tree=balanced, compact_nodes=compact)
            assert_knn(tree.query(x, k=5), want, data, x, 2)
    monkeypatch.setattr(_build, "PARALLEL_BUILD", 100)
    for balanced in (True, False):
        tree = KDTree(data, leafsize=3, balanced_tree=balanced)
        L = tree.layout
        assert tree.size == len(L.child) and np.array_equal(np.sort(L.indices), np.arange(len(data)))
        inner = L.child >= 0
        assert (L.start[L.child[inner]] == L.start[inner]).all() and (L.end[L.child[inner] + 1] == L.end[inner]).all()
        assert_knn(tree.query(x, k=5, workers=2), want, data, x, 2)


@pytest.mark.parametrize("p", PS)
def test_periodic_box(p):
    rng = np.random.default_rng(11)
    data = rng.random((500, 3))
    data[:, 2] *= 3.0
    box = np.array([1.0, 1.0, 0.0])  # the last axis is not periodic
    tree, ref = KDTree(data, leafsize=4, boxsize=box), cKD(data, leafsize=4, boxsize=box)
    x = rng.random((200, 3)) * [3.0, 3.0, 3.0] - [1.0, 1.0, 0.0]
    assert_knn(tree.query(x, k=4, p=p), ref.query(x, k=4, p=p), data, np.mod(x, [1, 1, np.inf]), p,
               box=np.array([1.0, 1.0, np.inf]))
    assert_lists(tree.query_ball_point(x, 0.2, p=p), ref.query_ball_point(x, 0.2, p=p))
    assert tree.count_neighbors(tree, [0.1, 0.3], p=p).tolist() == ref.count_neighbors(ref, [0.1, 0.3], p=p).tolist()


@pytest.mark.parametrize("p", [1, 2, np.inf])
def test_query_ball_point(clouds, p):
    data, tree, ref, x = clouds[2]
    assert_lists(tree.query_ball_point(x, 0.3, p=p), ref.query_ball_point(x, 0.3, p=p))
    r = np.linspace(0.0, 0.5, len(x))
    assert_lists(tree.query_ball_point(x, r, p=p), ref.query_ball_point(x, r, p=p))
    assert np.array_equal(tree.query_ball_point(x, r, p=p, return_length=True),
                          ref.query_ball_point(x, r, p=p, return_length=True))
    assert tree.query_ball_point(x[0], 0.4, p=p) == sorted(ref.query_ball_point(x[0], 0.4, p=p))
    assert tree.query_ball_point(x[0], 0.4, p=p, return_length=True) == ref.query_ball_point(
        x[0], 0.4, p=p, return_length=True)
    res = tree.query_ball_point(x.reshape(3, 100, 2), 0.2, p=p)
    assert res.shape == (3, 100) and res.dtype == object
    # eps: between the exact results of r / (1 + eps) and r * (1 + eps)
    approx = tree.query_ball_point(x, 0.3, p=p, eps=0.5)
    inner = ref.query_ball_point(x, 0.3 / 1.5, p=p)
    outer = ref.query_ball_point(x, 0.3 * 1.5, p=p)
    for a, lo, hi in zip(approx, inner, outer):
        assert set(lo) <= set(a) <= set(hi)


def test_two_tree_methods(clouds):
    data, tree, ref, x = clouds[3]
    other, oref = KDTree(x, leafsize=5), cKD(x, leafsize=5)
    for p in (1, 2, np.inf):
        assert_lists(tree.query_ball_tree(other, 0.6, p=p), ref.query_ball_tree(oref, 0.6, p=p))
        assert tree.query_pairs(0.4, p=p) == ref.query_pairs(0.4, p=p)
        pairs = tree.query_pairs(0.4, p=p, output_type="ndarray")
        assert pairs.dtype == np.intp and pairs.shape[1] == 2
        assert set(map(tuple, pairs.tolist())) == ref.query_pairs(0.4, p=p)
    r = np.array([0.0, 0.2, 0.5, 0.5, 1.0])
    assert np.array_equal(tree.count_neighbors(other, r), ref.count_neighbors(oref, r))
    assert np.array_equal(tree.count_neighbors(other, r[::-1]), ref.count_neighbors(oref, r[::-1]))
    assert np.array_equal(tree.count_neighbors(other, r, cumulative=False),
                          ref.count_neighbors(oref, r, cumulative=False))
    assert tree.count_neighbors(other, 0.5) == ref.count_neighbors(oref, 0.5)
    assert type(tree.count_neighbors(other, 0.5)) is int
    rng = np.random.default_rng(1)
    w1, w2 = rng.random(len(data)), rng.random(len(x))
    for w in ((w1, w2), (w1, None), (None, w2)):
        np.testing.assert_allclose(tree.count_neighbors(other, r, weights=w), ref.count_neighbors(oref, r, weights=w),
                                   rtol=1e-12)
    np.testing.assert_allclose(tree.count_neighbors(tree, r, weights=w1), ref.count_neighbors(ref, r, weights=w1),
                               rtol=1e-12)
    for p in (1, 2, 3.5, np.inf):
        want = ref.sparse_distance_matrix(oref, 0.7, p=p, output_type="dict")
        got = tree.sparse_distance_matrix(other, 0.7, p=p, output_type="dict")
        assert got.keys() == want.keys()
        np.testing.assert_allclose([got[key] for key in want], list(want.values()), rtol=1e-12)
    want = ref.sparse_distance_matrix(oref, 0.7, output_type="coo_matrix").toarray()
    for kind in ("dok_matrix", "coo_matrix"):
        np.testing.assert_allclose(tree.sparse_distance_matrix(other, 0.7, output_type=kind).toarray(), want,
                                   rtol=1e-12)
    arr = tree.sparse_distance_matrix(other, 0.7, output_type="ndarray")
    assert arr.dtype == ref.sparse_distance_matrix(oref, 0.7, output_type="ndarray").dtype


DEGENERATE = {
    "duplicates": np.repeat(np.random.default_rng(2).random((40, 3)), 5, axis=0),
    "all_equal": np.full((100, 3), 0.25),
    "one_point": np.array([[0.5, 0.5, 0.5]]),
    "empty": np.zeros((0, 3)),
    "lattice": np.stack(np.meshgrid(*[np.arange(6.0)] * 3, indexing="ij"), -1).reshape(-1, 3),
}


def assert_sparse(got, want):
    assert got.keys() == want.keys()
    np.testing.assert_allclose([got[key] for key in want], list(want.values()), rtol=1e-12)


@pytest.mark.parametrize("case", sorted(DEGENERATE))
def test_degenerate_inputs(case):
    """Every method and option against scipy's on duplicates, equal points, one point, no point and a
    lattice (whose distances fall exactly on the radii), for both split rules and both node boxes."""
    data = DEGENERATE[case]
    x = np.concatenate([np.random.default_rng(4).random((50, 3)) * 6,
                        np.stack(np.meshgrid(*[np.arange(0.0, 6.0, 0.5)] * 3, indexing="ij"), -1).reshape(-1, 3)])
    w = np.random.default_rng(6).random(len(data))
    xt, xref = KDTree(x[:60], leafsize=3), cKD(x[:60], leafsize=3)
    for balanced, compact in ((True, True), (False, True), (True, False)):
        tree = KDTree(data, leafsize=2, balanced_tree=balanced, compact_nodes=compact)
        ref = cKD(data, leafsize=2)
        assert tree.n == ref.n and tree.size >= 1
        for p in (1, 2, 3.5, np.inf):
            assert_knn(tree.query(x, k=[1, 3, 9], p=p), ref.query(x, k=[1, 3, 9], p=p), data, x, p)
            for r in (0.0, 0.5, 1.0, 1.5):  # lattice distances fall exactly on these radii
                assert_lists(tree.query_ball_point(x, r, p=p), ref.query_ball_point(x, r, p=p))
            assert_sparse(tree.sparse_distance_matrix(xt, 1.0, p=p, output_type="dict"),
                          ref.sparse_distance_matrix(xref, 1.0, p=p, output_type="dict"))
        assert_knn(tree.query(x, k=4, distance_upper_bound=1.0), ref.query(x, k=4, distance_upper_bound=1.0),
                   data, x, 2)
        assert np.array_equal(tree.query_ball_point(x, 1.0, return_length=True),
                              ref.query_ball_point(x, 1.0, return_length=True))
        assert_lists(tree.query_ball_tree(xt, 1.0), ref.query_ball_tree(xref, 1.0))
        assert_lists(xt.query_ball_tree(tree, 1.0), xref.query_ball_tree(ref, 1.0))
        assert tree.query_pairs(1.0) == ref.query_pairs(1.0)
        pairs, want = tree.query_pairs(1.0, output_type="ndarray"), ref.query_pairs(1.0, output_type="ndarray")
        assert pairs.dtype == want.dtype and pairs.shape == want.shape  # scipy's rows are in its tree order
        assert np.array_equal(pairs, want[np.lexsort((want[:, 1], want[:, 0]))].reshape(-1, 2))
        r = [0.0, 1.0, 2.0]
        assert np.array_equal(tree.count_neighbors(tree, r), ref.count_neighbors(ref, r))
        assert np.array_equal(tree.count_neighbors(xt, r, cumulative=False),
                              ref.count_neighbors(xref, r, cumulative=False))
        if len(data):
            np.testing.assert_allclose(tree.count_neighbors(tree, r, weights=w),
                                       ref.count_neighbors(ref, r, weights=w), rtol=1e-12)
        else:  # scipy 1.x reads past its buffer on an empty weighted tree (IndexError)
            assert tree.count_neighbors(tree, r, weights=w).tolist() == [0.0, 0.0, 0.0]
        assert_sparse(tree.sparse_distance_matrix(tree, 1.0, output_type="dict"),
                      ref.sparse_distance_matrix(ref, 1.0, output_type="dict"))
    # periodic box: every case lies in [0, 6)
    tree, ref = KDTree(data, leafsize=2, boxsize=6.0), cKD(data, leafsize=2, boxsize=6.0)
    assert_knn(tree.query(x, k=[1, 3, 9]), ref.query(x, k=[1, 3, 9]), data, np.mod(x, 6.0), 2, box=6.0)
    assert_lists(tree.query_ball_point(x, 1.0), ref.query_ball_point(x, 1.0))
    assert tree.query_pairs(1.0) == ref.query_pairs(1.0)
    # float32 points: the distances of the same points widened to float64
    data32 = data.astype(np.float32)
    assert_knn(KDTree(data32, leafsize=2).query(x, k=[1, 3]), cKD(data32.astype(np.float64)).query(x, k=[1, 3]),
               data32, x, 2)
    if case == "all_equal":
        assert KDTree(data, leafsize=1).size == 1


def _select_cases():
    rng = np.random.default_rng(8)
    for n in (1, 2, 3, 17, 600, 3000):
        yield rng.random((n, 2))
        yield rng.integers(0, 3, (n, 2)).astype(np.float64)  # a few values, many ties
        yield np.full((n, 2), 0.5)
        yield np.sort(rng.random((n, 2)), axis=0)
        yield np.sort(rng.random((n, 2)), axis=0)[::-1].copy()
        yield np.abs(np.arange(n) - n // 2)[:, None].astype(np.float64).repeat(2, axis=1)  # organ pipe


def test_selection_against_a_sort():
    """The median selection puts the k-th smallest coordinate at row k (rows before not larger, after
    not smaller) and moves each row with its index, on ties, sorted, reversed and organ-pipe data."""
    rng = np.random.default_rng(9)
    samp = np.empty(_build.SAMPLE)
    for data in _select_cases():
        n = len(data)
        for _ in range(3):
            s = int(rng.integers(0, n))
            e = int(rng.integers(s + 1, n + 1))
            k = int(rng.integers(s, e))
            pts, perm = data.copy(), np.arange(n, dtype=np.int64)
            _build._select(pts, perm, 1, s, e, k, samp)
            assert np.array_equal(data[perm], pts)
            assert np.array_equal(perm[:s], np.arange(s)) and np.array_equal(perm[e:], np.arange(e, n))
            v = pts[k, 1]
            assert v == np.sort(data[s:e, 1])[k - s]
            assert (pts[s:k, 1] <= v).all() and (pts[k:e, 1] >= v).all()


@pytest.mark.parametrize("balanced", [True, False])
def test_parallel_build_on_degenerate_inputs(monkeypatch, balanced):
    """The parallel build (forced on small inputs) on ties at every size of node: duplicates, a 2-D
    lattice (50 values per axis), equal points, sorted points; same k-NN as scipy."""
    monkeypatch.setattr(_build, "PARALLEL_BUILD", 100)
    rng = np.random.default_rng(10)
    lattice = np.stack(np.meshgrid(np.arange(50.0), np.arange(50.0), indexing="ij"), -1).reshape(-1, 2)
    cases = [np.repeat(rng.random((500, 2)), 4, axis=0), lattice, np.full((2000, 2), 3.0),
             np.sort(rng.random((2500, 2)), axis=0)]
    x = rng.random((300, 2)) * 50
    for data in cases:
        tree = KDTree(data, leafsize=4, balanced_tree=balanced)
        assert np.array_equal(np.sort(tree.indices), np.arange(len(data)))
        assert np.array_equal(tree.layout.points, data[tree.indices])
        assert_knn(tree.query(x, k=[1, 5], workers=2), cKD(data).query(x, k=[1, 5]), data, x, 2)
        assert_lists(tree.query_ball_point(x[:50], 2.0), cKD(data).query_ball_point(x[:50], 2.0))


def test_attributes_pickle_workers(clouds):
    data, tree, ref, x = clouds[3]
    assert cKDTree is KDTree
    assert (tree.n, tree.m, tree.leafsize) == (600, 3, 4) and tree.data is data
    np.testing.assert_array_equal(tree.maxes, ref.maxes)
    np.testing.assert_array_equal(tree.mins, ref.mins)
    assert tree.indices.dtype == np.intp and sorted(tree.indices.tolist()) == list(range(600))
    again = pickle.loads(pickle.dumps(tree))
    assert np.array_equal(again.query(x, k=3)[1], tree.query(x, k=3)[1])
    assert np.array_equal(tree.query(x, k=3, workers=-1)[1], tree.query(x, k=3, workers=1)[1])
    copy = KDTree(data.copy(), copy_data=True)
    assert np.array_equal(copy.query(x)[1], tree.query(x)[1])


@pytest.mark.parametrize("call, match", [
    (lambda: KDTree([[0.0, np.nan]]), "data must be finite"),
    (lambda: KDTree([[0.0, np.inf]]), "data must be finite"),
    (lambda: KDTree(np.zeros(3)), "data must be of shape"),
    (lambda: KDTree(np.zeros((2, 2, 2))), "data must be of shape"),
    (lambda: KDTree(np.zeros((4, 2)), leafsize=0), "leafsize"),
    (lambda: KDTree([[0.5, 2.0]], boxsize=1.0), "boxsize"),
    (lambda: KDTree([[-0.5, 0.5]], boxsize=1.0), "boxsize"),
    (lambda: KDTree([[0.5, 0.5]], boxsize=[1.0, 1.0, 1.0]), "boxsize"),
    (lambda: KDTree(np.zeros((4, 2))).query([0.0, 0.0, 0.0]), "x must consist of vectors of length 2"),
    (lambda: KDTree(np.zeros((4, 2))).query([np.nan, 0.0]), "'x' must be finite"),
    (lambda: KDTree(np.zeros((4, 2))).query([0.0, 0.0], k=0), "k must be >= 1"),
    (lambda: KDTree(np.zeros((4, 2))).query([0.0, 0.0], k=[1, 0]), "k must be >= 1"),
    (lambda: KDTree(np.zeros((4, 2))).query([0.0, 0.0], p=0.5), r"p must be >= 1"),
    (lambda: KDTree(np.zeros((4, 2))).query([0.0, 0.0], eps=-1), "eps"),
    (lambda: KDTree(np.zeros((4, 2))).query([0.0, 0.0], distance_upper_bound=-1), "distance_upper_bound"),
    (lambda: KDTree(np.zeros((4, 2))).query([0.0, 0.0], workers=0), "workers"),
    (lambda: KDTree(np.zeros((4, 2))).query_ball_point([0.0, 0.0], -1.0), "r must be >= 0"),
    (lambda: KDTree(np.zeros((4, 2))).query_ball_point([0.0, 0.0], 1.0, p=0.9), "p must be >= 1"),
    (lambda: KDTree(np.zeros((4, 2))).query_pairs(-1.0), "r must be >= 0"),
    (lambda: KDTree(np.zeros((4, 2))).query_pairs(1.0, output_type="list"), "output_type"),
    (lambda: KDTree(np.zeros((4, 2))).count_neighbors(KDTree(np.zeros((4, 2))), [0.2, 0.1], cumulative=False),
     "r must be non-decreasing"),
    (lambda: KDTree(np.zeros((4, 2))).count_neighbors(KDTree(np.zeros((4, 2))), 0.1, weights=np.ones(4)),
     "weights"),
    (lambda: KDTree(np.zeros((4, 2))).sparse_distance_matrix(KDTree(np.zeros((4, 3))), 1.0), "dimensionality"),
    (lambda: KDTree(np.zeros((4, 2))).sparse_distance_matrix(KDTree(np.zeros((4, 2))), 1.0, output_type="x"),
     "output_type"),
    (lambda: PointGrid([[0.0, np.nan]]), "data must be finite"),
    (lambda: PointGrid(np.zeros((4, 2)), cell=0.0), "cell"),
    (lambda: PointGrid(np.zeros((4, 2))).query([0.0, 0.0], k=0), "k must be >= 1"),
    (lambda: PointGrid(np.zeros((4, 2))).query_ball_point([0.0, 0.0], -1.0), "r must be >= 0"),
])
def test_bad_input_raises_value_error_naming_the_argument(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_complex_data_is_a_type_error():
    with pytest.raises(TypeError, match="complex data"):
        KDTree(np.zeros((3, 2), complex))


@pytest.mark.parametrize("kind", ["uniform", "clustered"])
def test_point_grid_matches_scipy(kind):
    rng = np.random.default_rng(9)
    if kind == "uniform":
        data = rng.random((2000, 2))
    else:
        data = np.concatenate([rng.normal(c, 0.01, (200, 2)) for c in rng.random((10, 2))])
    x = rng.random((400, 2)) * 1.4 - 0.2
    grid, ref = PointGrid(data), cKD(data)
    for p in (1, 2, np.inf):
        for k in (1, 5, [2, 4]):
            assert_knn(grid.query(x, k=k, p=p), ref.query(x, k=k, p=p), data, x, p)
        assert_knn(grid.query(x, k=3, p=p, distance_upper_bound=0.05),
                   ref.query(x, k=3, p=p, distance_upper_bound=0.05), data, x, p)
        assert_lists(grid.query_ball_point(x, 0.05, p=p), ref.query_ball_point(x, 0.05, p=p))
    assert np.array_equal(grid.query_ball_point(x, 0.1, return_length=True), ref.query_ball_point(x, 0.1, return_length=True))
    lattice = DEGENERATE["lattice"]
    g = PointGrid(lattice, cell=1.0)
    assert_lists(g.query_ball_point(lattice, 1.0), cKD(lattice).query_ball_point(lattice, 1.0))
    empty = PointGrid(np.zeros((0, 2)))
    assert empty.query([0.0, 0.0]) == (np.inf, 0)


def test_examples_run_as_doctests():
    import doctest

    from spacetrees.neighbors import _grid, _kdtree

    for module in (_kdtree, _grid):
        result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
        assert result.failed == 0 and result.attempted > 0


def test_postoffice_command_writes_the_map(tmp_path, capsys):
    import argparse

    from PIL import Image

    from spacetrees.neighbors import _cli

    parser = argparse.ArgumentParser()
    _cli.add_commands(parser.add_subparsers(dest="command"))
    out = tmp_path / "map.png"
    args = parser.parse_args(["postoffice", "--points", "50", "--distribution", "clustered", "--size", "64x48",
                              "-o", str(out)])
    assert args.func(args) == 0
    assert Image.open(out).size == (64, 48)
    assert "queries/s" in capsys.readouterr().out
    offices = np.array([[0.25, 0.5], [0.75, 0.5]])
    nearest, stats = _cli.post_office_map(offices, (8, 2))
    assert nearest.tolist() == [[0] * 4 + [1] * 4] * 2 and stats["queries_per_s"] > 0


def test_bench_neighbors_skips_open3d_that_does_not_import(monkeypatch):
    import sys

    from spacetrees.bench.neighbors import _libraries

    monkeypatch.setitem(sys.modules, "open3d", None)  # "import open3d" raises ImportError
    libs, skipped = _libraries(1)
    assert "open3d.KDTreeFlann" not in libs and "open3d" in skipped["open3d.KDTreeFlann"]
    assert "spacetrees.KDTree" in libs


def test_bench_neighbors_rows_agree_with_scipy():
    from spacetrees.bench.neighbors import format_report, run_neighbors

    res = run_neighbors(points=2000, queries=1000, dims=(3,), distributions=("clustered",), ks=(1, 4), threads=1,
                        repeats=1, progress=lambda s: None)
    libs = {r["library"] for r in res["rows"]}
    assert {"spacetrees.KDTree", "spacetrees.PointGrid", "scipy.cKDTree"} <= libs
    assert all(r["agrees"] is not False for r in res["rows"])
    assert all(r["agrees"] for r in res["rows"] if r["library"].startswith("spacetrees"))
    assert "KDTree / scipy.cKDTree" in format_report(res)
