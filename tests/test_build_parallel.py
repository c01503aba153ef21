"""Parallel builds (BVH and k-d tree) forced on small scenes: valid trees that agree with brute force and
are the trees the serial builds make, whatever the number of threads."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from spacetrees._config import set_threads
from spacetrees.bvh import _build as bvh_build
from spacetrees.kdtree import _build as kd_build
from conftest import aimed_rays, assert_agree, axis_rays, random_rays, scene_by_name


def _bvh_tree(scene, threads, **opts):
    from spacetrees._kernels.triangles import triangle_boxes, valid_triangles

    tris, _ = valid_triangles(scene, np.dtype(opts.get("dtype", "float32")))
    lo, hi = triangle_boxes(tris)
    return bvh_build.build_tree(lo, hi, 8, 64, 16, True, 1.0, 1.0, threads=threads)


def _check_binary(bounds, meta, order, lo, hi):
    """Every primitive in exactly one leaf reached from the root, every box exact around what is below."""
    seen = np.zeros(len(lo), np.int64)

    def box_of(k):
        if meta[k, 1] > 0:
            p = order[meta[k, 0]:meta[k, 0] + meta[k, 1]]
            seen[p] += 1
            return lo[p].min(axis=0), hi[p].max(axis=0)
        a = box_of(meta[k, 0])
        b = box_of(meta[k, 0] + 1)
        return np.minimum(a[0], b[0]), np.maximum(a[1], b[1])

    b_lo, b_hi = box_of(0)
    assert np.array_equal(bounds[0, :3], b_lo) and np.array_equal(bounds[0, 3:], b_hi)
    assert np.all(seen == 1)
    stack = [0]
    while stack:  # every node's box is exactly the box of its primitives
        k = stack.pop()
        if meta[k, 1] > 0:
            p = order[meta[k, 0]:meta[k, 0] + meta[k, 1]]
            assert np.array_equal(bounds[k, :3], lo[p].min(axis=0)) and np.array_equal(bounds[k, 3:], hi[p].max(axis=0))
        else:
            c = meta[k, 0]
            assert np.array_equal(bounds[k, :3], np.minimum(bounds[c, :3], bounds[c + 1, :3]))
            assert np.array_equal(bounds[k, 3:], np.maximum(bounds[c, 3:], bounds[c + 1, 3:]))
            stack += [c, c + 1]


@pytest.fixture
def parallel_small(monkeypatch):
    """Parallel builds from 64 primitives on, every top node binned by all threads."""
    monkeypatch.setattr(bvh_build, "PARALLEL_MIN", 64)
    monkeypatch.setattr(bvh_build, "PARALLEL_BIN_MIN", 64)
    monkeypatch.setattr(kd_build, "PARALLEL_MIN", 64)
    previous = set_threads(2)
    yield
    set_threads(previous)


def _rays(scene):
    o, d = random_rays(scene, 300)
    parts = [(o, d), aimed_rays(scene, 100, kind="vertex"), aimed_rays(scene, 100, kind="edge"), axis_rays(scene, 4)]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def test_bvh_parallel_build_agrees_with_brute_and_serial(parallel_small):
    scene = scene_by_name("stadium")
    accel = st.build(scene, "bvh")
    o, d = _rays(scene)
    assert_agree(accel, st.build(scene, "brute", dtype="float32"), o, d, what="parallel-built bvh")
    from spacetrees._kernels.triangles import triangle_boxes, valid_triangles

    lo, hi = triangle_boxes(valid_triangles(scene, np.float32)[0])
    trees = [_bvh_tree(scene, t) for t in (1, 2, 3)]
    for bounds, meta, order, _ in trees:
        _check_binary(bounds, meta, order, lo, hi)
    # the same tree whatever the threads (same numbering too), and the serial build's tree
    used = trees[0][1][:, 1] >= 0  # (unused node slots of the subtrees' blocks hold nothing)
    for other in trees[1:]:
        np.testing.assert_array_equal(trees[0][1], other[1])
        np.testing.assert_array_equal(trees[0][2], other[2])
        np.testing.assert_array_equal(trees[0][0][used], other[0][used])
    bvh_build.PARALLEL_MIN = 1 << 30
    serial = _bvh_tree(scene, 2)
    np.testing.assert_array_equal(serial[2], trees[0][2])  # same leaf order
    assert bvh_build.sah_cost(serial[0], serial[1], 1.0, 1.0) == bvh_build.sah_cost(trees[0][0], trees[0][1], 1.0, 1.0)


def test_kdtree_parallel_build_agrees_with_brute_and_serial(parallel_small):
    scene = scene_by_name("stadium")
    accel = st.build(scene, "kdtree")
    o, d = _rays(scene)
    assert_agree(accel, st.build(scene, "brute", dtype="float32"), o, d, what="parallel-built kdtree")
    kd_build.PARALLEL_MIN = 1 << 30
    serial = st.build(scene, "kdtree")
    assert len(serial.layout.nodes) == len(accel.layout.nodes)
    assert serial.depth == accel.depth
    np.testing.assert_array_equal(np.sort(serial.layout.prim_ids), np.sort(accel.layout.prim_ids))
    h1, s1 = serial.intersect(o, d, stats=True)
    h2, s2 = accel.intersect(o, d, stats=True)
    np.testing.assert_array_equal(h1.prim, h2.prim)
    np.testing.assert_array_equal(s1.nodes, s2.nodes)  # the same planes visited


def test_empty_and_tiny_scenes_build_in_parallel_mode(parallel_small):
    for n in (0, 1, 2):
        lo = np.random.default_rng(n).random((n, 3))
        bounds, meta, order, depth = bvh_build.build_tree(lo, lo + 0.1, 8, 64, 16, True, 1.0, 1.0)
        assert len(order) == n
        if n:
            _check_binary(bounds, meta, order, lo, lo + 0.1)
