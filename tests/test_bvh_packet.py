"""Packet traversal (:mod:`spacetrees.bvh._traverse_packet`, under ``kernel="simd"``): closest hits
``(t, prim, u, v)`` exactly the scalar walk's and any-hit flags exactly brute's, on camera rays (a pinhole
camera over a procedural scene and the bunny), random rays, vertex- and edge-aimed rays, axis-parallel
+-0 rays, packets where some rays miss the root, per-ray ``tmin``/``tmax``, the empty scene and spheres;
each with packets forced on every ray set (``packet_policy="always"``) and with the per-packet choice
(``"auto"``). Default run: float32 trees (one specialisation); float64 with ``-m slow``."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from spacetrees.camera import Camera

from conftest import aimed_rays, axis_rays, built, mesh_path, random_rays, scene_by_name

POLICIES = ["always", "always_scalar_tri", "auto"]
DTYPES = ["float32", pytest.param("float64", marks=pytest.mark.slow)]


def _camera(scene, size=48):
    O, D = Camera.default_for(scene, size, size).rays()
    return O.reshape(-1, 3), D.reshape(-1, 3)


def _check(scene, o, d, dtype, tmin=0.0, tmax=np.inf, oracle=True, what="rays"):
    """Every policy: closest hits equal to the scalar walk's (all four outputs), any-hit flags equal to
    brute's (or the scalar walk's when ``oracle`` is False). Returns the simd structure."""
    a = built(scene, "bvh", kernel="simd", dtype=dtype)
    s = built(scene, "bvh", dtype=dtype)
    ref = s.intersect(o, d, tmin, tmax)
    occ_ref = (built(scene, "brute", dtype=dtype) if oracle else s).occluded(o, d, tmin, tmax)
    if oracle:
        g = built(scene, "brute", dtype=dtype).intersect(o, d, tmin, tmax)
        np.testing.assert_array_equal(ref.hit, g.hit, err_msg=f"scalar walk vs brute on {what}")
    try:
        for policy in POLICIES:
            a.packet_policy = policy
            h = a.intersect(o, d, tmin, tmax)
            for field in ("t", "prim", "u", "v"):
                np.testing.assert_array_equal(getattr(h, field), getattr(ref, field),
                                              err_msg=f"{field} differs ({policy}, {what})")
            assert sum(a.last_paths.values()) == len(o)
            np.testing.assert_array_equal(a.occluded(o, d, tmin, tmax), occ_ref, err_msg=f"occluded ({policy}, {what})")
    finally:
        a.packet_policy = "auto"
    return a


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("name", ["stadium", "sphere", "uniform"])
def test_camera_rays(name, dtype):
    scene = scene_by_name(name)
    o, d = _camera(scene)
    a = _check(scene, o, d, dtype, what="camera rays")
    a.intersect(o, d)
    assert a.last_paths["packet"] > len(o) // 4  # camera rays are coherent: many take the packet path
    o2, d2 = random_rays(scene, 256, seed=1)
    a.intersect(o2, d2)
    assert a.last_paths["packet"] < len(o2) // 4  # random rays are not


@pytest.mark.slow
def test_camera_rays_on_the_bunny():
    scene = st.load(mesh_path("bunny.obj"))
    o, d = _camera(scene, 64)
    _check(scene, o, d, "float32", what="bunny camera rays")


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("name", ["stadium", "soup", "cornell"])
def test_random_and_axis_rays(name, dtype):
    scene = scene_by_name(name)
    o, d = random_rays(scene, 400, seed=3)
    _check(scene, o, d, dtype, what="random rays")
    o, d = axis_rays(scene, 5)  # axis-parallel, +-0.0 components: packets of mixed zero signs
    _check(scene, o, d, dtype, what="axis rays")


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("kind", ["vertex", "edge"])
def test_aimed_rays_never_miss(kind, dtype):
    """Rays aimed at vertices and edges of a closed mesh, in coherent packets (sorted by direction)."""
    scene = scene_by_name("sphere")
    o, d = aimed_rays(scene, 256, seed=9, kind=kind)
    order = np.lexsort(np.sign(d).T)  # same-octant neighbours
    o, d = o[order], d[order]
    a = _check(scene, o, d, dtype, what=f"{kind}-aimed rays")
    for policy in POLICIES:
        a.packet_policy = policy
        h = a.intersect(o, d)
        assert h.hit.all() and np.all(h.t <= 1.0 + 1e-5), f"false miss on {kind}-aimed rays ({policy})"
        assert a.occluded(o, d, 0.0, 1.0 + 1e-5).all()
    a.packet_policy = "auto"


def test_some_lanes_miss_the_root_and_per_ray_intervals():
    """Packets mixing rays that miss the root box, invalid rays (empty interval), rays with their own
    ``tmin``/``tmax`` cutting the hits, and a partial last packet."""
    scene = scene_by_name("stadium")
    o, d = _camera(scene, 40)
    rng = np.random.default_rng(4)
    away = rng.random(len(o)) < 0.3
    d = d.copy()
    d[away] = -d[away]  # from outside the box, pointing away
    lo, hi = scene.bounds
    diag = float(np.linalg.norm(hi - lo))
    tmin = rng.uniform(0, 0.5 * diag, len(o))
    tmax = tmin + rng.uniform(0, diag, len(o))
    tmax[::7] = -1.0  # empty intervals
    tmax[::11] = np.inf
    n = len(o) - 3  # not a multiple of the packet size
    _check(scene, o[:n], d[:n], "float32", tmin[:n], tmax[:n], what="camera rays with misses and intervals")


def test_empty_scene_and_no_rays():
    scene = st.Scene(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    a = st.build(scene, "bvh", kernel="simd")
    o, d = _camera(scene_by_name("cornell"), 8)
    h = a.intersect(o, d)
    assert not h.hit.any() and np.all(h.prim == -1)
    assert not a.occluded(o, d).any()
    assert a.last_paths["packet"] == 0
    b = built(scene_by_name("cornell"), "bvh", kernel="simd")
    assert b.intersect(np.zeros((0, 3)), np.ones((0, 3))).t.shape == (0,)


def test_spheres():
    rng = np.random.default_rng(2)
    v = rng.uniform(-1, 1, (90, 3))
    faces = np.arange(90).reshape(30, 3)
    c = rng.uniform(-1, 1, (12, 3))
    r = rng.uniform(0.05, 0.4, 12)
    scene = st.Scene(v, faces, spheres=(c, r, np.ones(12, np.int32)))
    o, d = _camera(scene, 40)
    _check(scene, o, d, "float32", what="camera rays on spheres")
    o, d = random_rays(scene, 200, seed=8)
    _check(scene, o, d, "float32", what="random rays on spheres")


def test_stats_and_scalar_fallback_in_packets():
    """Work counters are kept per ray; a packet with a ray the float32 walk does not take (huge origin)
    gives that ray to the scalar walk and the others still agree."""
    scene = scene_by_name("cornell")
    a = built(scene, "bvh", kernel="simd")
    s = built(scene, "bvh")
    o, d = _camera(scene, 16)
    o = o.copy()
    o[5] = o[5] + np.array([0.0, 0.0, 1e20])
    d = d.copy()
    d[5] = (0.0, 0.0, -1.0)
    a.packet_policy = "always"
    try:
        h, stats = a.intersect(o, d, stats=True)
        assert a.last_paths["scalar"] == 1
    finally:
        a.packet_policy = "auto"
    g = s.intersect(o, d)
    np.testing.assert_array_equal(h.prim, g.prim)
    np.testing.assert_array_equal(h.t, g.t)
    assert stats.nodes.sum() > 0 and stats.tests.sum() > 0
