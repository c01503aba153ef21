"""Validation at the public boundary: every bad input is a ValueError/TypeError naming the argument."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st


def test_scene_validation():
    v = np.zeros((3, 3))
    with pytest.raises(ValueError, match="vertices"):
        st.Scene(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(ValueError, match="vertices"):
        st.Scene([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(ValueError, match="vertices"):
        st.Scene([[0, 0, np.inf], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(TypeError, match="vertices"):
        st.Scene([["a", "b", "c"]], [[0, 0, 0]])
    with pytest.raises(ValueError, match="faces"):
        st.Scene(v, [[0, 1, 3]])
    with pytest.raises(ValueError, match="faces"):
        st.Scene(v, [[0, 1, -1]])
    with pytest.raises(ValueError, match="faces"):
        st.Scene(v, [[0, 1]])
    with pytest.raises(TypeError, match="faces"):
        st.Scene(v, [[0.5, 1, 2]])
    with pytest.raises(ValueError, match="geom"):
        st.Scene(v, [[0, 1, 2]], geom=[0, 1])
    s = st.Scene(v.astype(np.float16), np.array([[0, 1, 2]], np.uint8))
    assert s.vertices.dtype == np.float64 and s.faces.dtype == np.int64


def test_build_validation():
    s = st.demo_scene("cornell")
    with pytest.raises(ValueError, match="valid structures"):
        st.build(s, "quadtree")
    with pytest.raises(ValueError, match="max_leaf_size"):
        st.build(s, "bvh", max_leaf_size=0)
    with pytest.raises(ValueError, match=r"unknown option.*'leafsize'.*valid options"):
        st.build(s, "bvh", leafsize=4)
    with pytest.raises(ValueError, match="dtype"):
        st.build(s, "bvh", dtype="float16")
    with pytest.raises(ValueError, match="method"):
        st.build(s, "bvh", method="lbvh2")
    with pytest.raises(TypeError, match="scene"):
        st.build(42, "bvh")
    assert "bvh" in st.structures() and "brute" in st.structures()


def test_ray_validation():
    a = st.build(st.demo_scene("cornell"), "bvh")
    with pytest.raises(ValueError, match="origins"):
        a.intersect(np.zeros((4, 2)), np.ones((4, 3)))
    with pytest.raises(ValueError, match="directions"):
        a.intersect(np.zeros((4, 3)), np.ones((4, 4)))
    with pytest.raises(ValueError, match="broadcast"):
        a.intersect(np.zeros((4, 3)), np.ones((5, 3)))
    with pytest.raises(TypeError, match="origins"):
        a.intersect(np.array([["a", "b", "c"]]), np.ones((1, 3)))
    with pytest.raises(ValueError, match="tmax"):
        a.intersect(np.zeros((4, 3)), np.ones((4, 3)), 0.0, np.ones(5))
    with pytest.raises(ValueError, match="threads"):
        a.intersect(np.zeros((4, 3)), np.ones((4, 3)), threads=0)
    # empty batches give typed empty results
    h = a.intersect(np.zeros((0, 3)), np.zeros((0, 3)))
    assert h.t.shape == (0,) and h.prim.dtype == np.int64
    assert a.occluded(np.zeros((0, 3)), np.zeros((0, 3))).dtype == bool
    # float32 rays, a single ray, tmin > tmax
    h = a.intersect(np.zeros(3, np.float32), np.array([1, 0.1, 0.2], np.float32))
    assert h.t.shape == () and h.prim >= 0
    assert a.intersect(np.zeros(3), [1.0, 0, 0], 2.0, 1.0).prim == -1



def test_prepare_rays_broadcasting_and_dtypes():
    """The fused ray set-up: every broadcast form and input dtype gives the float64 rows one would
    get by broadcasting by hand; invalid rays get an empty interval; a bad interval shape is refused."""
    from spacetrees._kernels.rays import prepare_rays

    rng = np.random.default_rng(3)
    o = rng.normal(size=(4, 1, 3))
    d = rng.normal(size=(1, 5, 3)).astype(np.float32)
    tmax = rng.uniform(1, 2, size=(4, 5))
    O, D, TMIN, TMAX, shape = prepare_rays(o, d, 0.5, tmax)
    assert shape == (4, 5) and O.dtype == D.dtype == TMIN.dtype == np.float64
    assert np.array_equal(O, np.broadcast_to(o, (4, 5, 3)).reshape(-1, 3))
    assert np.array_equal(D, np.broadcast_to(d, (4, 5, 3)).reshape(-1, 3).astype(np.float64))
    assert np.all(TMIN == 0.5) and np.array_equal(TMAX, tmax.reshape(-1))
    # integer and float16 input, one origin for many rays, per-ray tmin broadcast along an axis
    O, D, TMIN, TMAX, shape = prepare_rays(np.array([1, 2, 3]), np.ones((2, 3), np.float16), np.array([0, 1]), 9)
    assert shape == (2,) and np.array_equal(O, [[1, 2, 3], [1, 2, 3]]) and np.array_equal(TMIN, [0, 1])
    # invalid rays: NaN origin, inf direction, zero direction, NaN interval
    o = np.array([[np.nan, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]])
    d = np.array([[1, 0, 0], [np.inf, 0, 0], [0, -0.0, 0], [1, 0, 0], [0, 0, 1]])
    O, D, TMIN, TMAX, _ = prepare_rays(o, d, np.array([0, 0, 0, np.nan, 0]), 5.0)
    assert np.all(TMIN[:4] == np.inf) and np.all(TMAX[:4] == -np.inf) and np.all(np.isfinite(O))
    assert TMIN[4] == 0 and TMAX[4] == 5 and np.array_equal(D[4], [0, 0, 1])
    with pytest.raises(ValueError, match="tmin"):
        prepare_rays(np.zeros((3, 3)), np.ones((3, 3)), np.zeros((3, 1)), 1.0)
    # valid float64 rows are read in place (never written); one invalid ray makes sanitised copies
    o = rng.normal(size=(6, 3))
    d = rng.normal(size=(6, 3))
    O, D, TMIN, _, _ = prepare_rays(o, d, 0.0, 1.0)
    assert np.shares_memory(O, o) and np.shares_memory(D, d) and np.all(TMIN == 0)
    d[2] = 0.0
    O, D, TMIN, TMAX, _ = prepare_rays(o, d, 0.0, 1.0)
    assert not np.shares_memory(O, o) and not np.shares_memory(D, d) and TMIN[2] == np.inf and TMAX[2] == -np.inf and np.all(np.isfinite(D))
    assert np.array_equal(O[3:], o[3:]) and np.all(d[2] == 0.0)  # the caller's arrays are untouched
    # the kernels only ever see writeable arrays (Numba would compile every kernel again for read-only
    # ones): broadcast views and read-only inputs are copied
    ro = rng.normal(size=(6, 3))
    ro.setflags(write=False)
    for args in ((ro, d, 0.0, 1.0), (o, d, 0.0, np.broadcast_to(1.0, (6,))), (np.broadcast_to(o[0], (6, 3)), d, 0, 1)):
        assert all(x.flags.writeable and x.flags.c_contiguous for x in prepare_rays(*args)[:4])

def test_prepare_rays_large_batches_match_the_small_path():
    """Batches above ``_SERIAL_RAYS`` are copied by the parallel ``_copy_rays`` (float32 rays, one
    origin, mixed dtypes, invalid rays, float32 per-ray intervals): the same rows, intervals and
    sanitised invalid rays as the serial path gives ray by ray."""
    from spacetrees._kernels import rays as R

    rng = np.random.default_rng(11)
    n = R._SERIAL_RAYS * 3 + 7
    o = rng.normal(size=(n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    d[5] = 0.0
    o[9, 1] = np.nan
    d[13, 2] = -np.inf
    tmax = rng.uniform(0.5, 2.0, n).astype(np.float32)
    tmax[17] = np.nan
    cases = [(o, d, 0.0, tmax), (o[0], d, 0.25, np.inf), (o, d.astype(np.float64), tmax, 5.0),
             (o.astype(np.float64), d, 0.0, 1.0)]
    for case in cases:
        O, D, TMIN, TMAX, shape = R.prepare_rays(*case)
        assert shape == (n,) and O.dtype == D.dtype == TMIN.dtype == TMAX.dtype == np.float64
        for a, b in zip((O, D, TMIN, TMAX), R.prepare_rays(*case[:2], *case[2:])):  # deterministic
            assert np.array_equal(a, b)
        parts = [R.prepare_rays(*(np.asarray(x)[k:k + 500] if np.ndim(x) and len(np.asarray(x)) == n else x
                                  for x in case)) for k in range(0, n, 500)]
        for got, want in zip((O, D, TMIN, TMAX), zip(*[p[:4] for p in parts])):
            assert np.array_equal(got, np.concatenate(want))  # as the small (serial) path gives it
    O, D, TMIN, TMAX, _ = R.prepare_rays(o, d, 0.0, tmax)
    bad = np.array([5, 9, 13, 17])
    assert np.all(TMIN[bad] == np.inf) and np.all(TMAX[bad] == -np.inf)
    assert np.all(O[bad] == 0.0) and np.all(D[bad] == (1.0, 0.0, 0.0))
    good = np.setdiff1d(np.arange(n), bad)
    assert np.array_equal(O[good], o[good].astype(np.float64)) and np.array_equal(TMAX[good], tmax[good].astype(np.float64))


def test_large_batches_package_hits_in_parallel():
    """Above ``PARALLEL_HITS`` rays the hits are packaged by the parallel kernel: the same geometry
    ids, normals and zeroed misses as ray by ray."""
    from spacetrees._kernels.hits import PARALLEL_HITS

    scene = st.demo_scene("cornell")
    accel = st.build(scene, "bvh")
    rng = np.random.default_rng(2)
    n = PARALLEL_HITS + 1001
    d = rng.normal(size=(n, 3))
    o = np.tile([0.3, 0.1, 0.5], (n, 1))
    o[::7] = 50.0  # misses
    big = accel.intersect(o, d, threads=2)
    assert (big.prim < 0).any() and (big.prim >= 0).any()
    small = [accel.intersect(o[k:k + 1000], d[k:k + 1000]) for k in range(0, n, 1000)]
    for f in big._fields:
        assert np.array_equal(getattr(big, f), np.concatenate([getattr(h, f) for h in small])), f


def test_load_files_and_errors(tmp_path):
    import trimesh

    with pytest.raises(FileNotFoundError):
        st.load(tmp_path / "missing.obj")
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(ValueError):
        st.load(bad)
    box = trimesh.creation.box()
    for ext in ("obj", "ply", "stl", "off", "glb"):
        path = tmp_path / f"box.{ext}"
        box.export(path)
        scene = st.load(path)
        assert scene.n_triangles == 12, ext
    # several objects keep a geometry id per triangle
    multi = trimesh.Scene()
    multi.add_geometry(trimesh.creation.box(), node_name="a", geom_name="a")
    other = trimesh.creation.icosphere(1)
    other.apply_translation((3, 0, 0))
    multi.add_geometry(other, node_name="b", geom_name="b")
    path = tmp_path / "multi.glb"
    multi.export(path)
    scene = st.load(path)
    assert scene.n_triangles == 12 + 80 and set(np.unique(scene.geom)) == {0, 1}
    hits = st.build(scene, "bvh").intersect([3, 0, 5.0], [0, 0, -1.0])
    assert scene.names[hits.geom] in ("b",) and hits.geom == scene.geom[hits.prim]


def test_structure_files(tmp_path):
    a = st.build(st.demo_scene("cornell"), "bvh")
    path = tmp_path / "a.npz"
    a.save(path)
    b = st.load_structure(path)
    assert b.info()["nodes"] == a.info()["nodes"]
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"PK\x03\x04garbage")
    with pytest.raises(ValueError, match="not a readable"):
        st.load_structure(corrupt)
    import json

    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(bytes(arrays["meta"]).decode())
    meta["version"] = 999
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    np.savez(tmp_path / "future.npz", **arrays)
    with pytest.raises(ValueError, match="version"):
        st.load_structure(tmp_path / "future.npz")
    meta["version"] = 1
    del meta["layout_version"]  # a file from before the bvh's plane-major rows (layout version 1)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    np.savez(tmp_path / "old_layout.npz", **arrays)
    with pytest.raises(ValueError, match="layout version 1"):
        st.load_structure(tmp_path / "old_layout.npz")
    meta["layout_version"] = 2
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    arrays["layout_prim_ids"] = arrays["layout_prim_ids"] + 10_000  # indices out of range
    np.savez(tmp_path / "broken.npz", **arrays)
    with pytest.raises(ValueError, match="corrupt"):
        st.load_structure(tmp_path / "broken.npz")


def test_camera_validation():
    with pytest.raises(ValueError, match="fov"):
        st.Camera((0, 0, 0), (1, 0, 0), fov=0)
    with pytest.raises(ValueError, match="up"):
        st.Camera((0, 0, 0), (0, 0, 1), up=(0, 0, 1))
    with pytest.raises(ValueError, match="eye"):
        st.Camera((0, 0), (0, 0, 1))
    o, d = st.Camera((0, 0, 0), (1, 0, 0), width=4, height=3).rays()
    assert o.shape == (12, 3) and np.allclose(np.linalg.norm(d, axis=1), 1)
    # scanline order: row 0 is the top of the image
    assert d[0, 2] > d[-1, 2] and d[0, 1] > d[3, 1]



def test_default_camera_follows_the_files_up_axis(tmp_path):
    """OBJ/PLY scans are y-up, STL parts z-up: the default camera looks down on both from above."""
    import trimesh

    box = trimesh.creation.box((1.0, 2.0, 3.0))
    for ext, up in ((".obj", 1), (".stl", 2)):
        box.export(tmp_path / f"box{ext}")
        scene = st.load(tmp_path / f"box{ext}")
        cam = st.Camera.default_for(scene)
        centre = scene.bounds.mean(axis=0)
        assert np.allclose(scene.up, np.eye(3)[up])
        assert cam.eye[up] - centre[up] > 0.3 * np.linalg.norm(cam.eye - centre)  # above, looking down
    with pytest.raises(ValueError, match="up"):
        st.Camera.default_for(scene, up=(0, 0, 0))

def test_demo_scenes():
    assert {"stadium", "uniform", "sphere", "soup"} <= set(st.demo_scenes())
    with pytest.raises(ValueError, match="valid names"):
        st.demo_scene("moon")
    s = st.demo_scene("sphere", triangles=5000)
    assert 1000 < s.n_triangles < 25000
    stadium = st.demo_scene("stadium", triangles=20000)
    assert 10000 < stadium.n_triangles < 40000
