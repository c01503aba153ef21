"""The shared oracle suite: every structure against ``brute`` on the same rays, in both precisions."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from conftest import (
    RTOL, built, aimed_rays, assert_agree, axis_rays, mesh_path, random_rays, scene_by_name,
)


def _pair(scene, structure, dtype, **opts):
    return built(scene, structure, dtype=dtype, **opts), built(scene, "brute", dtype=dtype)


def test_random_rays(procedural_scene, structure, dtype):
    accel, oracle = _pair(procedural_scene, structure, dtype)
    o, d = random_rays(procedural_scene, 1500, seed=1)
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="random rays")


def test_camera_rays(procedural_scene, structure, dtype):
    accel, oracle = _pair(procedural_scene, structure, dtype)
    o, d = st.Camera.default_for(procedural_scene, 40, 30).rays()
    h = assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="camera rays")
    assert h.hit.any()


def test_axis_parallel_signed_zero(procedural_scene, structure, dtype):
    accel, oracle = _pair(procedural_scene, structure, dtype)
    o, d = axis_rays(procedural_scene)
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="axis-parallel rays")


def test_interval_limits(procedural_scene, structure, dtype):
    accel, oracle = _pair(procedural_scene, structure, dtype)
    o, d = random_rays(procedural_scene, 800, seed=2)
    rng = np.random.default_rng(3)
    tmin = rng.uniform(0, 0.5, len(o))
    tmax = tmin + rng.uniform(0, 1.5, len(o))
    assert_agree(accel, oracle, o, d, tmin, tmax, rtol=RTOL[dtype], what="rays with per-ray tmin/tmax")


@pytest.mark.parametrize("kind", ["vertex", "edge"])
def test_no_false_miss_at_vertices_and_edges(structure, dtype, kind):
    scene = scene_by_name("sphere")  # closed: every ray from outside aimed at the surface hits it
    accel, oracle = _pair(scene, structure, dtype)
    o, d = aimed_rays(scene, 2000, seed=4, kind=kind)
    h = assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what=f"rays at {kind}s")
    assert h.hit.all(), f"{(~h.hit).sum()} false misses at {kind}s"
    assert np.all(h.t <= 1 + 1e-5)


def test_shared_edges_and_vertices_in_the_plane(structure, dtype):
    # a flat fan of triangles meeting at one vertex; rays straight down through the vertex and edges
    n = 12
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.vstack([[0, 0, 0], np.c_[np.cos(ang), np.sin(ang), np.zeros(n)]])
    f = np.c_[np.zeros(n, int), 1 + np.arange(n), 1 + (np.arange(n) + 1) % n]
    scene = st.Scene(v, f)
    accel, oracle = _pair(scene, structure, dtype)
    targets = np.vstack([[0, 0, 0], 0.5 * v[1:], v[1:] * 0.999])
    o = targets + [0, 0, 1.0]
    d = np.tile([0.0, -0.0, -1.0], (len(o), 1))
    h = assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="rays down shared edges")
    assert h.hit.all()


def test_duplicate_coplanar_and_degenerate(structure, dtype):
    rng = np.random.default_rng(5)
    base = rng.uniform(0, 1, (40, 3, 3))
    dup = np.concatenate([base, base, base[:10]])  # exact duplicates
    flat = base.copy()
    flat[:, :, 2] = 0.5  # coplanar
    degenerate = np.repeat(base[:, :1], 3, axis=1)  # three equal vertices
    line = np.stack([base[:, 0], base[:, 1], 0.5 * (base[:, 0] + base[:, 1])], 1)  # collinear
    tri = np.concatenate([dup, flat, degenerate, line])
    scene = st.Scene(tri.reshape(-1, 3), np.arange(len(tri) * 3).reshape(-1, 3))
    accel, oracle = _pair(scene, structure, dtype)
    o, d = random_rays(scene, 1500, seed=6)
    h = assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="rays through duplicates")
    n_good = len(dup) + len(flat)
    assert np.all(h.prim[h.hit] < n_good), "a degenerate triangle was hit"
    # exact duplicates: the smallest id wins
    # exact duplicates: the smallest id wins, so no copy is ever reported
    assert np.all((h.prim[h.hit] < 40) | (h.prim[h.hit] >= len(dup)))


def test_huge_offset(structure, dtype):
    base = scene_by_name("sphere")
    scene = st.Scene(base.vertices * 10 + 1.0e6, base.faces)
    accel, oracle = _pair(scene, structure, dtype)
    o, d = aimed_rays(scene, 500, seed=7)
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what="rays at a scene offset by 1e6")


def test_empty_scene(structure, dtype):
    scene = st.Scene(np.zeros((0, 3)), np.zeros((0, 3), int))
    accel = st.build(scene, structure, dtype=dtype)
    o, d = random_rays(st.demo_scene("cornell"), 50)
    h = accel.intersect(o, d)
    assert np.all(h.prim == -1) and np.all(np.isinf(h.t))
    assert not accel.occluded(o, d).any()
    assert np.all(accel.count(o, d) == 0)
    a = accel.intersect_all(o, d)
    assert a.ray.shape == (0,) and a.prim.dtype == np.int64 and a.t.dtype == np.float64


def test_invalid_rays_miss(structure):
    scene = scene_by_name("cornell")
    accel = st.build(scene, structure)
    o = np.array([[0, 0, 0], [np.nan, 0, 0], [0, 0, 0], [np.inf, 0, 0]], float)
    d = np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 1], [1, 0, 0]], float)
    h = accel.intersect(o, d)
    assert np.all(h.prim == -1)
    assert not accel.occluded(o, d).any()
    assert np.all(accel.count(o, d) == 0)
    assert len(accel.intersect_all(o, d).ray) == 0


@pytest.mark.parametrize("mesh", ["teapot.obj", "featuretype.stl", "cornell_box.obj", "bigben.ply"])
def test_real_meshes(mesh, structure):
    scene = st.load(mesh_path(mesh))
    accel, oracle = _pair(scene, structure, "float32")
    o, d = random_rays(scene, 600, seed=8)
    assert_agree(accel, oracle, o, d, rtol=RTOL["float32"], what=f"random rays on {mesh}")
    o, d = st.Camera.default_for(scene, 24, 24).rays()
    assert_agree(accel, oracle, o, d, rtol=RTOL["float32"], what=f"camera rays on {mesh}")


@pytest.mark.parametrize("mesh", ["armadillo.obj", "dragon.obj"])
@pytest.mark.parametrize("kind", ["vertex", "edge"])
def test_watertight_real_meshes_no_false_miss(mesh, kind, structure):
    loaded = st.load(mesh_path(mesh))
    # aim at the vertices as the float32 structure stores them
    scene = st.Scene(loaded.vertices.astype(np.float32), loaded.faces)
    accel = st.build(scene, structure)
    o, d = aimed_rays(scene, 3000, seed=9, kind=kind)
    h = accel.intersect(o, d)
    assert h.hit.all(), f"{(~h.hit).sum()} false misses at {kind}s of {mesh}"
    assert np.all(h.t <= 1 + 1e-5)
    assert accel.occluded(o, d, 0.0, 1.0 + 1e-6).all()


def test_save_load_roundtrip(tmp_path, structure, dtype):
    scene = scene_by_name("stadium")
    accel = st.build(scene, structure, dtype=dtype)
    path = tmp_path / f"{structure}.npz"
    accel.save(path)
    back = st.load_structure(path)
    assert type(back) is type(accel) and back.options == accel.options
    o, d = random_rays(scene, 300)
    a, b = accel.intersect(o, d), back.intersect(o, d)
    np.testing.assert_array_equal(a.prim, b.prim)
    np.testing.assert_array_equal(a.t, b.t)
    assert back.nbytes == accel.nbytes


def test_stats_and_info(structure):
    scene = scene_by_name("stadium")
    accel = st.build(scene, structure)
    o, d = random_rays(scene, 200)
    for query in ("intersect", "occluded", "count", "intersect_all"):
        res, stats = getattr(accel, query)(o, d, stats=True)
        assert stats.nodes.shape == (200,) and stats.tests.shape == (200,)
        assert (stats.tests >= 0).all() and stats.tests.sum() > 0
    info = accel.info()
    for key in ("structure", "triangles", "build_seconds", "nbytes", "depth"):
        assert key in info
    assert accel.nbytes > 0 and accel.build_seconds >= 0


def test_broadcasting_and_shapes(structure):
    scene = scene_by_name("cornell")
    accel = st.build(scene, structure)
    d = np.random.default_rng(0).normal(size=(4, 5, 3)).astype(np.float32)
    h = accel.intersect(np.zeros(3), d)
    assert h.t.shape == (4, 5) and h.normal.shape == (4, 5, 3)
    assert accel.occluded([0, 0, 0], d).shape == (4, 5)
    assert accel.count([0, 0, 0], d).shape == (4, 5)
    assert h.hit.all()  # inside a closed room
    np.testing.assert_allclose(np.linalg.norm(h.normal, axis=-1), 1.0)


#: Options that change a structure's code path (tree shape, leaf handling, mailbox, depth limits): each
#: is checked against the oracle like the defaults are.
VARIANTS = [
    ("bvh", {"width": 2}), ("bvh", {"method": "median"}), ("bvh", {"max_leaf_size": 1}),
    ("bvh", {"max_depth": 3}), ("bvh", {"width": 2, "method": "median", "dtype": "float64"}),
    ("bvh", {"volume": "sphere"}), ("bvh", {"volume": "obb", "width": 2}), ("bvh", {"hierarchy": "model"}),
    ("kdtree", {"method": "median"}), ("kdtree", {"max_depth": 2}), ("kdtree", {"method": "median", "max_leaf_size": 1}),
    ("grid", {"mailbox": 0}), ("grid", {"resolution": 1}), ("grid", {"resolution": (7, 1, 3), "mailbox": 0}),
    ("nested_grid", {"max_depth": 1}), ("nested_grid", {"threshold": 2, "mailbox": 0}),
    ("octree", {"max_leaf_size": 1}), ("octree", {"max_depth": 1}), ("octree", {"max_depth": 0}),
    ("bsp", {"heuristic": "random"}), ("bsp", {"merge_coplanar": False, "heuristic": "balanced"}),
]


def _variant_id(v):
    name, opts = v
    return name + "-" + "-".join(f"{k}={val}" for k, val in opts.items())


@pytest.mark.parametrize("scene_name", ["stadium", "sphere", "soup"])
@pytest.mark.parametrize("structure,options", VARIANTS, ids=[_variant_id(v) for v in VARIANTS])
def test_option_variants_agree_with_brute(scene_name, structure, options):
    scene = scene_by_name(scene_name)
    dtype = options.get("dtype", "float32")
    accel = st.build(scene, structure, **options)
    oracle = st.build(scene, "brute", dtype=dtype)
    o, d = random_rays(scene, 800, seed=11)
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what=f"random rays, {options}")
    o, d = axis_rays(scene, n_side=4)
    assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what=f"axis-parallel rays, {options}")
    if scene_name == "sphere":
        o, d = aimed_rays(scene, 600, seed=12, kind="edge")
        h = assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what=f"rays at edges, {options}")
        assert h.hit.all()
