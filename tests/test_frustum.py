"""View-frustum culling (``accel.frustum``): a superset of the exact triangle/frustum answer, at most 2x
its size, on narrow views, views from inside and views that see all or nothing; the exact clip itself
checked against a linear-programming feasibility test."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as hs

import spacetrees as st

from conftest import mesh_path


TREES = ["bvh", "octree"]


def _soup(n=300, seed=3):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-1, 1, (n, 1, 3))
    v = (c + rng.normal(scale=0.08, size=(n, 3, 3))).reshape(-1, 3)
    geom = np.repeat(np.arange(n // 10, dtype=np.int32), 10)[:n]
    return st.Scene(v, np.arange(3 * n).reshape(n, 3), geom, [f"o{i}" for i in range(n // 10)])


@pytest.fixture(scope="session")
def soup():
    return _soup()


class _Built(dict):
    """``built[(structure, dtype)]``: the soup's structures, each built on first use (the float64 trees
    only in the slow run)."""

    def __init__(self, soup):
        super().__init__()
        self.soup = soup

    def __missing__(self, key):
        s, dt = key
        self[key] = st.build(self.soup, s, dtype=dt, **({} if s == "brute" else {"max_leaf_size": 4}))
        return self[key]


@pytest.fixture(scope="session")
def built(soup):
    return _Built(soup)


def _cameras():
    up = (0.0, 0.0, 1.0)
    return {
        "outside_all": st.Camera((0, -6, 0.5), (0, 0, 0), up, 45, 64, 48),
        "narrow": st.Camera((0.3, -3, 0.2), (0.2, 0, 0.1), up, 4, 64, 48),
        "inside": st.Camera((0.1, 0.0, 0.0), (1, 0.3, 0.2), up, 60, 64, 48),
        "inside_wide": st.Camera((0.0, 0.2, -0.1), (-1, 0.2, 0.5), up, 120, 48, 64),
        "away": st.Camera((0, -6, 0.5), (0, -7, 0.5), up, 30, 64, 48),
    }


def _lp_visible(planes, tri):
    """Independent oracle: is there a point of the triangle (barycentrics >= 0) in front of every plane?"""
    from scipy.optimize import linprog

    A = -(planes[:, :3] @ tri.T)  # (k, 3): -(n . v_q)
    b = planes[:, 3]
    res = linprog(np.zeros(3), A_ub=A, b_ub=b, A_eq=np.ones((1, 3)), b_eq=[1.0], bounds=[(0, None)] * 3,
                  method="highs")
    return res.status == 0


def test_exact_clip_matches_linear_programming():
    small = _soup(40, seed=5)
    brute = st.build(small, "brute")
    tris = small.triangles
    for name in ("narrow", "inside", "inside_wide"):
        cam = _cameras()[name]
        planes = cam.frustum_planes(far=4.0)
        expect = np.array([i for i in range(len(tris)) if _lp_visible(planes, tris[i])], np.int64)
        got = brute.frustum(cam, far=4.0)
        assert np.array_equal(got, expect), name


@pytest.mark.parametrize("dtype", ["float32", pytest.param("float64", marks=pytest.mark.slow)])  # a kernel each
@pytest.mark.parametrize("tree", TREES)  # not "structure": the module stays one xdist group (conftest), so
def test_superset_of_exact_and_at_most_twice(built, tree, dtype):  # one worker compiles the frustum kernels
    brute = built[("brute", "float64")]
    accel = built[(tree, dtype)]
    for name, cam in _cameras().items():
        exact = brute.frustum(cam)
        got, stats = accel.frustum(cam, stats=True)
        assert got.dtype == np.int64 and np.all(np.diff(got) > 0), name
        assert np.isin(exact, got).all(), f"{tree} misses triangles in view {name}"
        assert len(got) <= max(2 * len(exact), 0), (name, len(got), len(exact))
        assert stats.nodes >= 1
        assert np.array_equal(got, exact), name  # the soup has no triangle within rounding of a plane
        loose = accel.frustum(cam, exact=False)  # the vertex/plane test keeps more, never less
        assert np.isin(got, loose).all() and len(loose) <= 2 * len(exact) + 2, name
        assert np.array_equal(brute.frustum(cam, exact=False), np.union1d(loose, brute.frustum(cam, exact=False)))
    nothing = accel.frustum(_cameras()["away"])
    assert nothing.shape == (0,) and nothing.dtype == np.int64


@settings(max_examples=25, deadline=None)
@given(eye=hs.tuples(*[hs.floats(-2.5, 2.5)] * 3), look=hs.tuples(*[hs.floats(-1, 1)] * 3),
       fov=hs.floats(2, 150), near=hs.floats(0, 1.0))
def test_superset_on_random_views(built, eye, look, fov, near):
    look = np.asarray(look)
    if np.linalg.norm(np.cross(look, [0, 0, 1])) < 1e-3:
        return
    cam = st.Camera(eye, np.asarray(eye) + look, (0, 0, 1), fov, 32, 24)
    exact = built[("brute", "float64")].frustum(cam, near=near)
    for s in TREES:
        got = built[(s, "float32")].frustum(cam, near=near)
        assert np.isin(exact, got).all()
        assert len(got) <= 2 * len(exact) + 1  # a single corner-straddling triangle may be kept beside none


def test_geoms_and_counters(soup, built):
    accel = built[("bvh", "float32")]
    cam = _cameras()["inside"]
    tris, geoms, stats = accel.frustum(cam, geoms=True, stats=True)
    assert np.array_equal(geoms, np.unique(soup.geom[tris])) and geoms.dtype == np.int64
    assert stats.tests > 0 and stats.partial > 0 and stats.outside > 0
    # a view that holds the whole scene: the root box is inside, nothing else is tested
    everything, s2 = accel.frustum(_cameras()["outside_all"], stats=True)
    assert len(everything) == soup.n_triangles
    assert s2.inside == 1 and s2.partial == 0 and s2.tests == 0 and s2.taken > 0
    # far plane: nothing beyond it
    near_only = accel.frustum(cam, far=0.3)
    assert set(near_only) <= set(tris) and len(near_only) < len(tris)


def test_carrier_culls_most_objects():
    scene = st.demo_scene("carrier", objects=300, subdivisions=0)
    cam = st.Camera.default_for(scene, 64, 48)
    exact, objs = st.build(scene, "brute").frustum(cam, geoms=True)
    for s in TREES:
        tris, g, stats = st.build(scene, s).frustum(cam, geoms=True, stats=True)
        assert np.isin(exact, tris).all() and len(tris) <= 2 * len(exact)
        assert len(g) < 0.2 * len(scene.names)  # most objects are off screen
        assert stats.nodes + stats.tests < 0.5 * scene.n_triangles  # far less work than every triangle


def test_real_mesh_views():
    scene = st.load(mesh_path("bunny.obj"))
    brute, bvh = st.build(scene, "brute"), st.build(scene, "bvh")
    lo, hi = scene.bounds
    c = (lo + hi) / 2
    for cam in (st.Camera(c + [0, 0, 0.3], c, (0, 1, 0), 3, 64, 48), st.Camera(c, c + [1, 0.2, 0], (0, 1, 0), 70, 64, 48)):
        exact = brute.frustum(cam)
        got = bvh.frustum(cam)
        assert np.isin(exact, got).all() and len(got) <= 2 * len(exact)


def test_frustum_errors(built):
    accel = built[("bvh", "float32")]
    cam = _cameras()["narrow"]
    with pytest.raises(TypeError, match="camera"):
        accel.frustum("camera")
    with pytest.raises(ValueError, match="far"):
        accel.frustum(cam, near=2.0, far=1.0)
    with pytest.raises(ValueError, match="near"):
        accel.frustum(cam, near=-1.0)
    with pytest.raises(ValueError, match="frustum"):
        st.build(_soup(20), "grid").frustum(cam)
    empty = st.build(st.Scene(np.zeros((0, 3)), np.zeros((0, 3), np.int64)), "bvh")
    assert empty.frustum(cam).shape == (0,)
    assert st.structures("frustum") == ["brute", "bvh", "octree"]


def _leaves_below(nodes, i):
    """Reference positions and the cells that list something below interior cell ``i`` (a plain walk)."""
    refs, cells, todo = [], 0, [i]
    while todo:
        n = todo.pop()
        if nodes[n, 1] < 0:
            kids = range(nodes[n, 0], nodes[n, 0] + 8)
            todo.extend(kids)
            cells += sum(1 for c in kids if nodes[c, 1] != 0)
        else:
            refs.extend(range(nodes[n, 0], nodes[n, 0] + nodes[n, 1]))
    return np.sort(np.array(refs, np.int64)), cells


def test_octree_subtree_spans_are_the_subtrees(built):
    from spacetrees.octree._frustum import subtree_spans

    nodes = built[("octree", "float32")].layout.nodes
    spans = subtree_spans(nodes)
    inner = np.flatnonzero(nodes[:, 1] < 0)
    assert len(inner) > 10 and spans.shape == ((len(nodes) - 1) // 8, 3) and spans.dtype == np.int32
    for i in inner:
        refs, cells = _leaves_below(nodes, i)
        lo, hi, n = spans[(nodes[i, 0] - 1) // 8]
        assert n == cells and lo >= 0, i  # the build writes references depth-first: every span holds
        assert np.array_equal(np.arange(lo, hi), refs) or (len(refs) == 0 and lo == hi), i


def test_octree_frustum_same_without_depth_first_references(soup, built):
    """A layout whose leaves list their references in another order (ranges broken) answers the same,
    with the same counters; and the walk without spans at all, too."""
    from spacetrees._kernels.frustums import N_COUNTERS
    from spacetrees.octree import _frustum

    accel = built[("octree", "float32")]
    L = accel.layout
    cams = _cameras()
    expect = {k: accel.frustum(c, stats=True) for k, c in cams.items()}
    assert expect["inside_wide"][1].inside > 0 and expect["outside_all"][1].taken > 0
    # shuffle the leaves' reference blocks: most subtrees no longer hold one contiguous range
    leaves = np.flatnonzero(L.nodes[:, 1] > 0)
    nodes, ids, at = L.nodes.copy(), [], 0
    for i in np.random.default_rng(0).permutation(leaves):
        a, b = L.nodes[i]
        nodes[i, 0] = at
        ids.append(L.leaf_ids[a:a + b])
        at += b
    shuffled = L._replace(nodes=nodes, leaf_ids=np.concatenate(ids))
    import copy

    other = copy.copy(accel)
    other.layout = shuffled
    spans = _frustum.subtree_spans(nodes)
    assert (spans[:, 0] < 0).sum() > 0
    for k, c in cams.items():
        got, s = other.frustum(c, stats=True)
        assert np.array_equal(got, expect[k][0]) and s == expect[k][1], k
        mark = np.zeros(soup.n_triangles, bool)
        counters = np.zeros(N_COUNTERS, np.int64)
        tol = 2.0 * float(np.finfo(np.float32).eps) * max(accel._frustum_scale, float(np.abs(c.eye).max()))
        _frustum.cull(L.cube, L.nodes, L.leaf_ids, L.tris, L.prim_ids, spans[:0], c.frustum_planes(), tol, True,
                      mark, counters)
        assert np.array_equal(np.flatnonzero(mark), expect[k][0]) and tuple(counters) == tuple(expect[k][1]), k
