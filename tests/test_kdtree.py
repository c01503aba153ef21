"""k-d tree specifics: split-plane robustness, planar/duplicate triangles, depth bounds, options, files."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

import spacetrees as st
from conftest import RTOL, assert_agree, axis_rays, random_rays, scene_by_name
from spacetrees.kdtree import MAX_DEPTH, default_depth, unpack_nodes
from spacetrees.kdtree._traverse import STACK_SIZE

METHODS = ["sah", "median"]


def _soup(tri):
    tri = np.asarray(tri, float).reshape(-1, 3, 3)
    return st.Scene(tri.reshape(-1, 3), np.arange(len(tri) * 3).reshape(-1, 3))


def _planes(accel, limit=40):
    """(axis, position) of the first interior nodes' splitting planes."""
    split, meta = unpack_nodes(accel.layout.nodes)
    inner = np.flatnonzero(meta[:, 0] >= 0)[:limit]
    return [(int(meta[k, 0]), float(split[k])) for k in inner]


def _plane_rays(scene, planes, n_per=24, seed=0):
    """Rays lying in split planes (direction component exactly +-0.0 on the axis), rays whose origin is
    on a split plane, and rays through points of the plane."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    o_all, d_all = [], []
    for axis, p in planes:
        o = rng.uniform(lo, hi, (n_per, 3))
        o[:, axis] = p
        d = rng.normal(size=(n_per, 3))
        d_in = d.copy()
        d_in[: n_per // 2, axis] = 0.0
        d_in[n_per // 2:, axis] = -0.0
        o_all += [o, o]
        d_all += [d_in, d]  # in the plane / leaving from the plane
        target = rng.uniform(lo, hi, (n_per, 3))
        target[:, axis] = p
        src = rng.uniform(lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo), (n_per, 3))
        o_all.append(src)
        d_all.append(target - src)  # crossing the plane exactly at a chosen point
    return np.concatenate(o_all), np.concatenate(d_all)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", ["cornell", "stadium", "sphere"])
def test_rays_in_and_on_split_planes(name, method, dtype):
    scene = scene_by_name(name)
    accel = st.build(scene, "kdtree", method=method, dtype=dtype)
    oracle = st.build(scene, "brute", dtype=dtype)
    o, d = _plane_rays(scene, _planes(accel))
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="rays in/on split planes")
    o, d = axis_rays(scene, n_side=5)
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="axis-parallel rays")


@pytest.mark.parametrize("name", ["cornell", "sphere"])
def test_tiny_and_subnormal_direction_components(name, dtype):
    # the step computes p/d - o/d from per-ray constants: a component whose reciprocal overflows
    # (subnormal) or is huge must take the exact path, far origins must stay within the widening
    scene = scene_by_name(name)
    accel = st.build(scene, "kdtree", dtype=dtype)
    oracle = st.build(scene, "brute", dtype=dtype)
    rng = np.random.default_rng(3)
    lo, hi = scene.bounds
    n = 600
    o = rng.uniform(lo, hi, (n, 3))
    d = rng.normal(size=(n, 3))
    rows = np.arange(n)
    for tiny in (5e-324, 1e-310, 1e-300, 1e-20):
        dt = d.copy()
        dt[rows, rng.integers(0, 3, n)] = tiny * rng.choice([-1.0, 1.0], n)
        assert_agree(accel, oracle, o, dt, rtol=RTOL[dtype], what=f"rays with a {tiny:g} component")
    far = o + (hi - lo) * 40.0 * rng.normal(size=(n, 3))
    assert_agree(accel, oracle, far, o - far, rtol=RTOL[dtype], what="rays from far away")


def test_axis_aligned_box_faces_on_planes(dtype):
    # a unit cube's faces lie exactly in the split planes the SAH picks (planar events)
    import trimesh

    box = trimesh.creation.box(extents=(1, 1, 1))
    lattice = [np.asarray(box.vertices) + [i, j, 0] for i in range(3) for j in range(3)]
    faces = [np.asarray(box.faces) + 8 * k for k in range(9)]
    scene = st.Scene(np.concatenate(lattice), np.concatenate(faces))
    accel = st.build(scene, "kdtree", dtype=dtype)
    oracle = st.build(scene, "brute", dtype=dtype)
    o, d = _plane_rays(scene, _planes(accel) + [(0, 0.5), (1, 1.5), (2, -0.5), (2, 0.5)])
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="rays along cube faces")
    o, d = axis_rays(scene, n_side=7)  # lattice points include face planes and edges
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="axis rays along faces")


@pytest.mark.parametrize("method", METHODS)
def test_coincident_duplicate_and_flat(method):
    rng = np.random.default_rng(1)
    base = rng.uniform(0, 1, (30, 3, 3))
    flat = base.copy()
    flat[:, :, 2] = 0.25  # all in one plane z = 0.25 (planar events, one split position)
    wall = base.copy()
    wall[:, :, 0] = 0.5  # a wall in x = 0.5
    tri = np.concatenate([base] * 5 + [flat] * 3 + [wall] * 2)
    scene = _soup(tri)
    accel = st.build(scene, "kdtree", method=method)
    oracle = st.build(scene, "brute", dtype="float32")
    o, d = random_rays(scene, 600, seed=2)
    assert_agree(accel, oracle, o, d, what="rays through duplicates")
    o, d = _plane_rays(scene, [(2, 0.25), (0, 0.5)] + _planes(accel))
    assert_agree(accel, oracle, o, d, what="rays in the planes of flat triangles")


@pytest.mark.parametrize("method", METHODS)
def test_flat_scene(method, dtype):
    # every triangle in the plane z = 0: the root box is flat, the tree must still split in x and y
    v, f = st.demo._grid_mesh(20, 20)
    scene = st.Scene(np.c_[v, np.zeros(len(v))], f)
    accel = st.build(scene, "kdtree", method=method, dtype=dtype)
    assert accel.info()["nodes"] > 1
    oracle = st.build(scene, "brute", dtype=dtype)
    o, d = random_rays(scene, 500, seed=3)
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="rays at a flat scene")
    o, d = axis_rays(scene, n_side=6)
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="axis rays at a flat scene")
    h = accel.intersect([[0.3, 0.3, 1.0]], [[0.0, -0.0, -1.0]])
    assert h.hit.all()


def test_all_triangles_in_one_point_and_empty():
    scene = _soup(np.zeros((50, 3, 3)) + 0.5)
    for method in METHODS:
        accel = st.build(scene, "kdtree", method=method)
        assert accel.info()["nodes"] == 0
        o, d = random_rays(st.demo_scene("cornell"), 20)
        assert not accel.intersect(o, d).hit.any()
        assert accel.count(o, d).sum() == 0
    empty = st.build(st.Scene(np.zeros((0, 3)), np.zeros((0, 3), int)), "kdtree")
    assert empty.info()["depth"] == 0 and not empty.occluded(o, d).any()


@pytest.mark.parametrize("method", METHODS)
def test_many_copies_of_one_triangle(method):
    n = 100_000
    tri = np.tile(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), (n, 1, 1))
    extra = np.array([[[2.0, 2, 1], [3, 2, 1], [2, 3, 1]]])
    scene = _soup(np.concatenate([tri, extra]))
    accel = st.build(scene, "kdtree", method=method)
    info = accel.info()
    assert info["depth"] <= default_depth(n + 1)
    assert info["references"] < 4 * (n + 1)
    o = np.array([[0.2, 0.2, 1.0], [2.5, 2.2, 2.0], [5.0, 5.0, 5.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, -0.0, -1.0], [1.0, 0.0, 0.0]])
    h = accel.intersect(o, d)
    np.testing.assert_array_equal(h.prim, [0, n, -1])
    np.testing.assert_array_equal(accel.count(o, d), [n, 1, 0])
    a = accel.intersect_all(o[:1], d[:1])
    np.testing.assert_array_equal(a.prim, np.arange(n))


@pytest.mark.parametrize("method", METHODS)
def test_depth_bound_and_stack_on_nested_scales(method):
    # triangles shrinking geometrically towards a point force the deepest possible tree
    k = np.arange(60)
    s = 2.0 ** -k
    tri = np.stack([np.c_[s, 0 * s, 0 * s], np.c_[0 * s, s, 0 * s], np.c_[0 * s, 0 * s, s]], 1) + 1.0
    scene = _soup(tri)
    assert STACK_SIZE > MAX_DEPTH
    accel = st.build(scene, "kdtree", method=method, max_depth=MAX_DEPTH, max_leaf_size=1,
                     traversal_cost=0.0)
    assert accel.info()["depth"] <= MAX_DEPTH
    oracle = st.build(scene, "brute", dtype="float32")
    o, d = random_rays(scene, 400, seed=5)
    o2 = np.ones((200, 3)) + np.random.default_rng(6).uniform(-1e-9, 1e-9, (200, 3))
    d2 = np.random.default_rng(7).normal(size=(200, 3))
    assert_agree(accel, oracle, np.r_[o, o2], np.r_[d, d2], what="rays into nested triangles")


def test_default_depth_bound():
    assert default_depth(1) == 8
    assert default_depth(1_310_720) == int(8 + 1.3 * np.log2(1_310_720))
    assert default_depth(2**60) == MAX_DEPTH


def test_median_and_sah_differ_and_info():
    scene = scene_by_name("stadium")
    sah = st.build(scene, "kdtree")
    med = st.build(scene, "kdtree", method="median")
    for a in (sah, med):
        info = a.info()
        for key in ("depth", "nodes", "leaves", "references", "mean_leaf_size", "max_depth"):
            assert key in info
        assert info["depth"] <= MAX_DEPTH  # (max_depth bounds the splits that separate triangles)
    assert sah.info()["nodes"] != med.info()["nodes"]
    o, d = st.Camera.default_for(scene, 32, 24).rays()
    _, s1 = sah.intersect(o, d, stats=True)
    assert s1.nodes.sum() > 0 and s1.tests.sum() > 0


@pytest.mark.parametrize("bad", [
    {"method": "middle"}, {"max_depth": -1}, {"max_depth": MAX_DEPTH + 1}, {"empty_bonus": 1.5},
    {"intersection_cost": 0.0}, {"max_leaf_size": 0}, {"leaf": 3},
])
def test_invalid_options(bad):
    with pytest.raises((ValueError, TypeError)) as err:
        st.build(scene_by_name("cornell"), "kdtree", **bad)
    assert list(bad)[0] in str(err.value)


def test_corrupt_file_is_rejected(tmp_path):
    accel = st.build(scene_by_name("cornell"), "kdtree")
    path = tmp_path / "kd.npz"
    accel.save(path)
    data = dict(np.load(path))
    nodes = data["layout_nodes"].copy()
    nodes[0, 1] = 4 * 0 + 1  # the root pointing at itself
    data["layout_nodes"] = nodes
    bad = tmp_path / "bad.npz"
    np.savez(bad, **data)
    with pytest.raises(ValueError, match="corrupt kdtree"):
        st.load_structure(bad)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hs.integers(0, 2**31 - 1), hs.integers(2, 40))
def test_lattice_soups_against_brute(seed, n):
    # vertices on a coarse lattice: many shared planes, coincident edges and split planes on vertices
    rng = np.random.default_rng(seed)
    tri = rng.integers(0, 4, (n, 3, 3)).astype(float) / 2
    scene = _soup(tri)
    accel = st.build(scene, "kdtree")
    oracle = st.build(scene, "brute", dtype="float32")
    o = rng.integers(-1, 6, (150, 3)).astype(float) / 2
    d = rng.integers(-2, 3, (150, 3)).astype(float)
    d[np.all(d == 0, axis=1)] = [0.0, 0.0, -1.0]
    assert_agree(accel, oracle, o, d, what="lattice rays")
