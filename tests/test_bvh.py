"""The BVH's own tests: its layout invariants, its options and what its info reports.

(Agreement with the oracle on every ray set, for the defaults and the option variants, is in
``test_oracle.py``.)"""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from spacetrees.bvh import _slot_boxes, _int_type
from conftest import random_rays, scene_by_name


def _rows(accel):
    L = accel.layout
    W = L.nodes.shape[1] // 8
    boxes = _slot_boxes(L.nodes).astype(np.float64)
    refs = L.nodes.view(_int_type(L.nodes.dtype))[:, 6 * W:].reshape(-1, W, 2).astype(np.int64)
    return boxes, refs


@pytest.mark.parametrize("opts", [{}, {"width": 2}, {"method": "median"}, {"max_leaf_size": 1, "dtype": "float64"}])
def test_every_triangle_in_one_leaf_inside_its_boxes(opts):
    scene = scene_by_name("stadium")
    accel = st.build(scene, "bvh", **opts)
    boxes, refs = _rows(accel)
    L = accel.layout
    seen = np.zeros(len(L.tris), np.int64)
    tri = L.tris.astype(np.float64).reshape(-1, 3, 3)
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    # walk the rows from the root: each slot's box holds everything below it
    stack = [(0, np.array([-np.inf] * 3), np.array([np.inf] * 3))]
    while stack:
        row, plo, phi = stack.pop()
        for s in range(refs.shape[1]):
            idx, cnt = refs[row, s]
            b = boxes[row, s]
            if not np.all(b[:3] <= b[3:]):
                continue  # an empty slot (inverted box)
            assert np.all(b[:3] >= plo) and np.all(b[3:] <= phi), "child box outside its parent's"
            if cnt > 0:
                seen[idx:idx + cnt] += 1
                assert np.all(lo[idx:idx + cnt] >= b[:3]) and np.all(hi[idx:idx + cnt] <= b[3:])
                assert cnt <= max(accel.options["max_leaf_size"], 1) or accel.options["method"] == "median" or \
                    accel.binary_depth >= accel.options["max_depth"]
            else:
                assert idx > row
                stack.append((idx, b[:3], b[3:]))
    assert np.all(seen == 1), "a triangle is in no leaf or in several"
    assert np.array_equal(np.sort(L.prim_ids), np.arange(scene.n_triangles))  # no degenerate ones here


def test_depth_bound_is_respected():
    scene = scene_by_name("soup")
    accel = st.build(scene, "bvh", max_depth=4, width=2)
    assert accel.binary_depth <= 4
    o, d = random_rays(scene, 300)
    np.testing.assert_array_equal(accel.intersect(o, d).prim, st.build(scene, "brute").intersect(o, d).prim)


def test_sah_is_cheaper_than_median_and_width_four_cheaper_to_traverse():
    scene = scene_by_name("stadium")
    sah = st.build(scene, "bvh")
    med = st.build(scene, "bvh", method="median")
    assert sah.info()["sah_cost"] < med.info()["sah_cost"]
    binary = st.build(scene, "bvh", width=2)
    assert sah.info()["nodes"] < binary.info()["nodes"]
    o, d = random_rays(scene, 2000, seed=3)
    (h4, _), (h2, _) = sah.intersect(o, d, stats=True), binary.intersect(o, d, stats=True)
    np.testing.assert_array_equal(h4.prim, h2.prim)
    np.testing.assert_array_equal(h4.t, h2.t)


def test_info_and_memory():
    scene = scene_by_name("sphere")
    accel = st.build(scene, "bvh")
    info = accel.info()
    for key in ("width", "depth", "binary_depth", "nodes", "leaves", "mean_leaf_size", "sah_cost", "sah_cost_wide"):
        assert key in info
    assert info["leaves"] >= scene.n_triangles / accel.options["max_leaf_size"]
    f64 = st.build(scene, "bvh", dtype="float64")
    for a, b in ((f64.layout.nodes, accel.layout.nodes), (f64.layout.tris, accel.layout.tris)):
        assert a.dtype.itemsize == 2 * b.dtype.itemsize and a.shape[1] == b.shape[1]
    assert accel.nbytes < 100 * scene.n_triangles  # ~80 bytes per triangle in float32


def test_float64_storage_is_exact_at_large_offsets():
    base = scene_by_name("sphere")
    scene = st.Scene(base.vertices + 1.0e7, base.faces)
    o = np.array([[1.0e7, 1.0e7, 1.0e7 + 5.0]])
    d = np.array([[0.0, 0.0, -1.0]])
    h = st.build(scene, "bvh", dtype="float64").intersect(o, d)
    g = st.build(scene, "brute", dtype="float64").intersect(o, d)
    assert h.prim[0] == g.prim[0] and h.t[0] == g.t[0]


def test_bad_options_name_the_option():
    scene = scene_by_name("cornell")
    for opts, word in [({"width": 3}, "width"), ({"method": "x"}, "method"), ({"max_depth": 0}, "max_depth"),
                       ({"bins": 1}, "bins"), ({"leaf": 2}, "leaf")]:
        with pytest.raises((ValueError, TypeError), match=word):
            st.build(scene, "bvh", **opts)


def test_corrupt_file_is_refused(tmp_path):
    accel = st.build(scene_by_name("cornell"), "bvh")
    path = tmp_path / "room.npz"
    accel.save(path)
    data = dict(np.load(path))
    W = accel.layout.nodes.shape[1] // 8
    nodes = data["layout_nodes"].copy()
    nodes.view(_int_type(nodes.dtype))[0, 6 * W] = 10**6  # a slot pointing past the arrays
    data["layout_nodes"] = nodes
    bad = tmp_path / "bad.npz"
    np.savez(bad, **data)
    with pytest.raises(ValueError, match="corrupt bvh"):
        st.load_structure(bad)
