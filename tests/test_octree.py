"""Octree specifics: mid-plane robustness, ordered traversal, duplicates, flat scenes, depth bounds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

import spacetrees as st
from conftest import RTOL, assert_agree, axis_rays, random_rays, scene_by_name
from spacetrees.octree import MAX_DEPTH
from spacetrees.octree._traverse import STACK_SIZE


def _soup(tri):
    tri = np.asarray(tri, float).reshape(-1, 3, 3)
    return st.Scene(tri.reshape(-1, 3), np.arange(len(tri) * 3).reshape(-1, 3))


def _midplanes(accel, levels=3):
    """(axis, position) of the cells' mid-planes down to ``levels`` below the root."""
    cx, cy, cz, h = accel.layout.cube
    out = []
    for level in range(levels):
        step = 2 * h / 2**level
        for axis, c in enumerate((cx, cy, cz)):
            lo = c - h
            for k in range(2**level):
                out.append((axis, lo + (k + 0.5) * step))
    return out


def _plane_rays(scene, planes, n_per=12, seed=0):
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
        target = rng.uniform(lo, hi, (n_per, 3))
        target[:, axis] = p
        src = rng.uniform(lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo), (n_per, 3))
        o_all += [o, o, src]
        d_all += [d_in, d, target - src]
    return np.concatenate(o_all), np.concatenate(d_all)


@pytest.mark.parametrize("name", ["cornell", "stadium", "sphere", "uniform"])
def test_rays_in_and_on_mid_planes(name, dtype):
    scene = scene_by_name(name)
    accel = st.build(scene, "octree", dtype=dtype, max_leaf_size=2)
    oracle = st.build(scene, "brute", dtype=dtype)
    o, d = _plane_rays(scene, _midplanes(accel))
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="rays in/on mid-planes")
    o, d = axis_rays(scene, n_side=5)
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="axis-parallel rays")


def test_rays_through_cell_corners():
    # rays through the common corner of eight cells (the cube centre) and along cell edges
    scene = scene_by_name("uniform")
    accel = st.build(scene, "octree", max_leaf_size=1)
    oracle = st.build(scene, "brute", dtype="float32")
    cx, cy, cz, h = accel.layout.cube
    c = np.array([cx, cy, cz])
    rng = np.random.default_rng(1)
    d = rng.normal(size=(300, 3))
    o = c - 3 * h * d / np.linalg.norm(d, axis=1, keepdims=True)
    assert_agree(accel, oracle, o, c - o, what="rays through the cube centre")
    e = np.tile(c, (200, 1))
    e[:, 0] = rng.uniform(cx - h, cx + h, 200)
    assert_agree(accel, oracle, e, rng.normal(size=(200, 3)), what="rays from a cell edge")
    assert_agree(accel, oracle, e, np.tile([1.0, 0.0, -0.0], (200, 1)), what="rays along a cell edge")


def test_order_visits_few_cells_and_mailbox():
    scene = scene_by_name("stadium")
    accel = st.build(scene, "octree")
    o, d = st.Camera.default_for(scene, 48, 36).rays()
    _, s = accel.intersect(o, d, stats=True)
    _, s_all = accel.count(o, d, stats=True)
    # front-to-back order with early exit: closest hit visits far fewer cells than all hits
    assert s.nodes.sum() < s_all.nodes.sum()
    assert (s.tests <= s_all.tests + s.mailbox_skips).all()
    # triangles overlapping several leaves are skipped by the mailbox on some rays
    assert s_all.mailbox_skips.sum() > 0


def test_coincident_duplicate_and_flat():
    rng = np.random.default_rng(1)
    base = rng.uniform(0, 1, (30, 3, 3))
    flat = base.copy()
    flat[:, :, 2] = 0.5  # exactly in the root's z mid-plane
    tri = np.concatenate([base] * 5 + [flat] * 3)
    scene = _soup(tri)
    accel = st.build(scene, "octree", max_leaf_size=2)
    oracle = st.build(scene, "brute", dtype="float32")
    o, d = random_rays(scene, 600, seed=2)
    assert_agree(accel, oracle, o, d, what="rays through duplicates")
    o, d = _plane_rays(scene, [(2, 0.5)] + _midplanes(accel))
    assert_agree(accel, oracle, o, d, what="rays in the plane of flat triangles")


def test_flat_scene(dtype):
    v, f = st.demo._grid_mesh(20, 20)
    scene = st.Scene(np.c_[v, np.zeros(len(v))], f)
    accel = st.build(scene, "octree", dtype=dtype)
    assert accel.info()["nodes"] > 1
    oracle = st.build(scene, "brute", dtype=dtype)
    o, d = random_rays(scene, 500, seed=3)
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="rays at a flat scene")
    o, d = axis_rays(scene, n_side=6)
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="axis rays at a flat scene")


def test_all_triangles_in_one_point_and_empty():
    scene = _soup(np.zeros((50, 3, 3)) + 0.5)
    accel = st.build(scene, "octree")
    assert accel.info()["nodes"] == 0
    o, d = random_rays(st.demo_scene("cornell"), 20)
    assert not accel.intersect(o, d).hit.any() and accel.count(o, d).sum() == 0
    empty = st.build(st.Scene(np.zeros((0, 3)), np.zeros((0, 3), int)), "octree")
    assert empty.info()["depth"] == 0 and not empty.occluded(o, d).any()


def test_many_copies_of_one_triangle():
    n = 100_000
    tri = np.tile(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), (n, 1, 1))
    extra = np.array([[[2.0, 2, 1], [3, 2, 1], [2, 3, 1]]])
    scene = _soup(np.concatenate([tri, extra]))
    accel = st.build(scene, "octree")
    info = accel.info()
    assert info["depth"] <= MAX_DEPTH
    assert info["references"] < 16 * (n + 1)
    o = np.array([[0.2, 0.2, 1.0], [2.5, 2.2, 2.0], [5.0, 5.0, 5.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, -0.0, -1.0], [1.0, 0.0, 0.0]])
    h = accel.intersect(o, d)
    np.testing.assert_array_equal(h.prim, [0, n, -1])
    np.testing.assert_array_equal(accel.count(o, d), [n, 1, 0])
    a = accel.intersect_all(o[:1], d[:1])
    np.testing.assert_array_equal(a.prim, np.arange(n))


def test_depth_bound_and_stack_on_nested_scales():
    k = np.arange(40)
    s = 2.0 ** -k
    tri = np.stack([np.c_[s, 0 * s, 0 * s], np.c_[0 * s, s, 0 * s], np.c_[0 * s, 0 * s, s]], 1) + 0.25
    scene = _soup(tri)
    assert STACK_SIZE >= 3 * MAX_DEPTH + 1
    accel = st.build(scene, "octree", max_depth=MAX_DEPTH, max_leaf_size=1, dtype="float64")
    assert 30 <= accel.info()["depth"] <= MAX_DEPTH  # far past the old fixed cap (16), never exceeded
    oracle = st.build(scene, "brute", dtype="float64")
    o, d = random_rays(scene, 400, seed=5)
    rng = np.random.default_rng(6)
    o2 = 0.25 + rng.uniform(-1e-7, 1e-7, (200, 3))
    d2 = rng.normal(size=(200, 3))
    assert_agree(accel, oracle, np.r_[o, o2], np.r_[d, d2], rtol=RTOL["float64"], what="rays into nested cells")


@pytest.mark.parametrize("leaf,depth", [(1, 4), (4, 8), (16, 20)])
def test_options_change_the_tree(leaf, depth):
    scene = scene_by_name("stadium")
    accel = st.build(scene, "octree", max_leaf_size=leaf, max_depth=depth)
    info = accel.info()
    assert info["depth"] <= depth
    oracle = st.build(scene, "brute", dtype="float32")
    o, d = random_rays(scene, 300, seed=8)
    assert_agree(accel, oracle, o, d, what=f"rays (leaf {leaf}, depth {depth})")


@pytest.mark.parametrize("bad", [{"max_depth": -1}, {"max_depth": MAX_DEPTH + 1}, {"max_leaf_size": 0},
                                 {"max_leaf_size": 2.5}, {"method": "sah"}])
def test_invalid_options(bad):
    with pytest.raises((ValueError, TypeError)) as err:
        st.build(scene_by_name("cornell"), "octree", **bad)
    assert list(bad)[0] in str(err.value)


def test_corrupt_file_is_rejected(tmp_path):
    accel = st.build(scene_by_name("stadium"), "octree")
    path = tmp_path / "oct.npz"
    accel.save(path)
    data = dict(np.load(path))
    nodes = data["layout_nodes"].copy()
    nodes[0, 0] = 0  # the root as its own child
    data["layout_nodes"] = nodes
    bad = tmp_path / "bad.npz"
    np.savez(bad, **data)
    with pytest.raises(ValueError, match="corrupt octree"):
        st.load_structure(bad)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hs.integers(0, 2**31 - 1), hs.integers(2, 40))
def test_lattice_soups_against_brute(seed, n):
    rng = np.random.default_rng(seed)
    tri = rng.integers(0, 5, (n, 3, 3)).astype(float) / 4  # on the cells' mid-plane lattice
    scene = _soup(tri)
    accel = st.build(scene, "octree", max_leaf_size=1)
    oracle = st.build(scene, "brute", dtype="float32")
    o = rng.integers(-1, 6, (150, 3)).astype(float) / 4
    d = rng.integers(-2, 3, (150, 3)).astype(float)
    d[np.all(d == 0, axis=1)] = [0.0, 0.0, -1.0]
    assert_agree(accel, oracle, o, d, what="lattice rays")
