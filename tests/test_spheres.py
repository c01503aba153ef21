"""Analytic spheres beside triangles: every structure against ``brute`` on mixed scenes, brute against
the closed-form ray/sphere distance, the hard cases (origins inside, tangent rays, huge offsets, tiny and
huge spheres, coincident and duplicate spheres, zero radius), hit packaging, save/load and bad input."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st

from conftest import DTYPES, STRUCTURES

N_TRI = 40


def _mixed_scene():
    """Random triangles and spheres that overlap them, plus the hard cases: a tiny sphere, a huge one
    holding part of the scene, two coincident spheres, a duplicate, a zero-radius one."""
    rng = np.random.default_rng(7)
    v = rng.uniform(-1, 1, (3 * N_TRI, 3))
    v = v.reshape(N_TRI, 3, 3)
    v = v.mean(axis=1, keepdims=True) + 0.35 * (v - v.mean(axis=1, keepdims=True))
    faces = np.arange(3 * N_TRI).reshape(N_TRI, 3)
    c = rng.uniform(-1, 1, (16, 3))
    r = rng.uniform(0.05, 0.35, 16)
    extra_c = np.array([[0.2, 0.1, 0.3], [0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [-0.4, 0.6, -0.2], [0.0, 0.0, 0.0],
                        [3.0, -2.0, 1.0]])
    extra_r = np.array([1e-4, 0.3, 0.3, 0.0, 0.2, 2.5])  # tiny; coincident pair; zero radius; ...; huge
    c = np.concatenate([c, extra_c, c[:1]])  # ... and a duplicate of sphere 0
    r = np.concatenate([r, extra_r, r[:1]])
    geom = np.arange(len(r), dtype=np.int32) % 3 + 1
    return st.Scene(v.reshape(-1, 3), faces, spheres=(c, r, geom))


SCENE = _mixed_scene()
ZERO = N_TRI + 19  # prim id of the zero-radius sphere


def _rays():
    """Random rays, rays aimed at sphere centres (through them), rays from inside spheres."""
    rng = np.random.default_rng(3)
    lo, hi = SCENE.bounds
    o1 = rng.uniform(lo - 0.3, hi + 0.3, (1500, 3))
    d1 = rng.normal(size=(1500, 3))
    c, r = SCENE.spheres[:, :3], SCENE.spheres[:, 3]
    k = rng.integers(0, len(r), 600)
    o2 = rng.uniform(lo - 1, hi + 1, (600, 3))
    d2 = c[k] + 0.5 * r[k, None] * rng.normal(size=(600, 3)) - o2
    o3 = c[k[:300]] + 0.3 * r[k[:300], None] * rng.uniform(-1, 1, (300, 3))  # inside sphere k
    d3 = rng.normal(size=(300, 3))
    return np.concatenate([o1, o2, o3]), np.concatenate([d1, d2, d3])


O, D = _rays()


@pytest.fixture(scope="session")
def oracle():
    return {dt: st.build(SCENE, "brute", dtype=dt) for dt in DTYPES}


def _tangent_rays(scene, n, seed=5, rel=0.0):
    """Rays whose line passes at distance ``r * (1 + rel)`` from a sphere's centre (tangent for 0)."""
    rng = np.random.default_rng(seed)
    k = rng.integers(0, scene.n_spheres, n)
    c, r = scene.spheres[k, :3], scene.spheres[k, 3]
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    w = np.cross(d, rng.normal(size=(n, 3)))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    o = c + (r * (1 + rel))[:, None] * w - 3.0 * d
    return o, d, k


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("name", STRUCTURES)
def test_structures_agree_with_brute(name, dtype, oracle):
    ref = oracle[dtype]
    accel = st.build(SCENE, name, dtype=dtype)
    o = np.concatenate([O, _tangent_rays(SCENE, 200)[0]])
    d = np.concatenate([D, _tangent_rays(SCENE, 200)[1]])
    want, got = ref.intersect(o, d), accel.intersect(o, d)
    assert np.array_equal(got.prim, want.prim)
    assert np.array_equal(got.t, want.t)
    assert np.array_equal(got.u, want.u) and np.array_equal(got.v, want.v)
    assert np.array_equal(got.normal, want.normal) and np.array_equal(got.geom, want.geom)
    assert (got.prim >= N_TRI).sum() > 300 and (got.prim[got.hit] < N_TRI).sum() > 50  # both kinds are hit
    assert not np.any(got.prim == ZERO)
    assert np.array_equal(accel.occluded(o, d, tmax=2.0), ref.occluded(o, d, tmax=2.0))
    assert np.array_equal(accel.count(o, d), ref.count(o, d))
    a, b = accel.intersect_all(o, d), ref.intersect_all(o, d)
    assert np.array_equal(a.ray, b.ray) and np.array_equal(a.prim, b.prim) and np.array_equal(a.t, b.t)
    assert np.array_equal(accel.crossings(o, d), ref.crossings(o, d))
    _, stats = accel.intersect(o[:50], d[:50], stats=True)
    assert stats.tests.sum() > 0
    # the shadow-cache test on the prims each ray hit (spheres included), and on -1
    blocks = accel.blocks(o, d, want.prim, tmax=np.where(want.hit, want.t, 1.0))
    assert np.array_equal(blocks, want.hit)


@pytest.mark.parametrize("name", ["brute"] + STRUCTURES)
def test_sphere_only_scene(name, tmp_path):
    scene = st.demo_scene("spheres", count=12)
    assert scene.n_triangles == 0 and scene.n_spheres == 16
    cam = st.Camera.default_for(scene, 24, 16)
    o, d = cam.rays()
    hits = st.build(scene, name, dtype="float32").intersect(o, d)
    ref = st.build(scene, "brute", dtype="float32").intersect(o, d)
    assert np.array_equal(hits.prim, ref.prim) and np.array_equal(hits.t, ref.t)
    assert hits.hit.mean() > 0.5 and set(np.unique(hits.geom[hits.hit])) >= {0, 1}
    accel = st.build(scene, name, dtype="float32")
    path = tmp_path / f"{name}.npz"
    accel.save(path)
    again = st.load_structure(path)
    assert again.scene.n_spheres == 16 and np.array_equal(again.scene.sphere_geom, scene.sphere_geom)
    assert np.array_equal(again.intersect(o, d).prim, hits.prim)


def _closed_form(o, d, c, r):
    """Smallest root t >= 0 of |o + t d - c| = r in float64 (inf for none)."""
    f = o - c
    a = np.einsum("ij,ij->i", d, d)
    b = np.einsum("ij,ij->i", f, d)
    cc = np.einsum("ij,ij->i", f, f) - r * r
    disc = b * b - a * cc
    s = np.sqrt(np.maximum(disc, 0))
    t0, t1 = (-b - s) / a, (-b + s) / a
    return np.where(disc < 0, np.inf, np.where(t0 >= 0, t0, np.where(t1 >= 0, t1, np.inf)))


def test_brute_against_closed_form(oracle):
    rng = np.random.default_rng(11)
    c = rng.uniform(-5, 5, (1, 3))
    r = np.array([1.7])
    scene = st.Scene(spheres=(c, r))
    o = rng.uniform(-8, 8, (3000, 3))
    d = c + rng.normal(size=(3000, 3)) * 1.5 - o  # many hits, some misses, some origins inside
    hits = st.build(scene, "brute").intersect(o, d)
    want = _closed_form(o, d, c, r)
    assert np.array_equal(np.isfinite(want), hits.hit)
    assert np.allclose(hits.t[hits.hit], want[hits.hit], rtol=1e-12, atol=1e-12)
    p = o + d * hits.t[:, None]
    nrm = (p - c) / r
    assert np.allclose(hits.normal[hits.hit], nrm[hits.hit], atol=1e-9)
    inside = np.linalg.norm(o - c, axis=1) < r[0]
    assert inside.sum() >= 10 and hits.hit[inside].all()  # an origin inside hits the far side
    assert np.all(np.einsum("ij,ij->i", hits.normal[inside], d[inside]) > 0)
    # u, v are the normal's spherical coordinates
    u, v = hits.u[hits.hit], hits.v[hits.hit]
    assert np.all((u >= 0) & (u < 1) & (v >= 0) & (v <= 1))
    n = hits.normal[hits.hit]
    assert np.allclose(np.cos(np.pi * v), n[:, 2], atol=1e-12)
    assert np.allclose(np.arctan2(n[:, 1], n[:, 0]) % (2 * np.pi), 2 * np.pi * u, atol=1e-9)


def test_closed_interval_and_roots():
    scene = st.Scene(spheres=([[0.0, 0.0, 0.0]], [1.0]))
    accel = st.build(scene, "brute")
    o, d = [[-3.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]]
    assert accel.intersect(o, d).t[0] == 2.0
    assert accel.intersect(o, d, tmin=2.0, tmax=2.0).t[0] == 2.0  # closed at both ends
    assert accel.intersect(o, d, tmin=2.0 + 1e-9).t[0] == 4.0  # past the near side: the far one
    assert not accel.intersect(o, d, tmin=4.0 + 1e-9).hit[0]
    # one prim met; crossed twice: even (crossings counts a sphere once when one root lies in the interval)
    assert accel.count(o, d)[0] == 1 and accel.crossings(o, d)[0] == 0
    assert accel.crossings([[0.0, 0.0, 0.0]], d)[0] == 1  # from the centre: one crossing
    # a tangent ray (exactly representable): hits at its one point
    h = accel.intersect([[-3.0, 1.0, 0.0]], d)
    assert h.hit[0] and h.t[0] == 3.0 and np.allclose(h.normal[0], (0, 1, 0))
    assert accel.crossings([[-3.0, 1.0, 0.0]], d)[0] == 0  # a double root: no crossing


def test_huge_offsets():
    """A far origin (1e7 radii away) and a sphere far from the origin of the coordinates."""
    scene = st.Scene(spheres=([[0.0, 0.0, 0.0], [1e6, 2e6, -3e6]], [1.0, 1e-3]))
    accel = st.build(scene, "brute")
    h = accel.intersect([[1e7, 0.0, 0.0]], [[-1.0, 0.0, 0.0]])
    assert h.t[0] == 1e7 - 1.0
    # grazing at 1 - 1e-6 radii from 1e7 away still hits, at 1 + 1e-6 misses
    hit = accel.intersect([[1e7, 1 - 1e-6, 0.0], [1e7, 1 + 1e-6, 0.0]], [-1.0, 0.0, 0.0]).hit
    assert hit.tolist() == [True, False]
    c = np.array([1e6, 2e6, -3e6])
    o = c + np.array([[0.01, 0.0, 0.0], [0.0, -0.01, 0.0]])
    h2 = accel.intersect(o, c - o)
    assert h2.prim.tolist() == [1, 1] and np.allclose(h2.t, 0.9, rtol=1e-7)


@pytest.mark.parametrize("name", STRUCTURES)
def test_huge_and_far_spheres_structures(name):
    scene = st.Scene(spheres=([[0.0, 0.0, 0.0], [1e6, 2e6, -3e6], [5.0, 0.0, 0.0]], [1.0, 1e-3, 1e-6]))
    o = np.array([[1e7, 0.0, 0.0], [1e6 + 0.01, 2e6, -3e6], [6.0, 0.0, 0.0], [5.0, 2e-6, -1.0]])
    d = np.array([[-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -2e-6, 1.0]])
    ref = st.build(scene, "brute", dtype="float32").intersect(o, d)
    got = st.build(scene, name).intersect(o, d)
    assert ref.hit.all() and np.array_equal(got.prim, ref.prim) and np.array_equal(got.t, ref.t)


def test_tangent_rays_hit_or_miss_by_distance(oracle):
    ref = oracle["float64"]
    # clearly inside the silhouette (1e-6 radii) always hits; clearly outside never
    o, d, k = _tangent_rays(SCENE, 300, rel=-1e-6)
    h = ref.intersect(o, d)
    ok = SCENE.spheres[k, 3] > 0
    assert np.all(h.hit[ok])
    o, d, k = _tangent_rays(SCENE, 300, rel=1e-6)
    every = ref.intersect_all(o, d)
    assert not np.any(every.prim == N_TRI + k[every.ray])


def test_zero_and_tiny_radius():
    c = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]
    scene = st.Scene(spheres=(c, [0.0, 1e-50]))
    o, d = [[0.0, 0.0, -1.0], [2.0, 0.0, -1.0]], [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    assert not st.build(scene, "brute", dtype="float32").intersect(o, d).hit.any()  # 1e-50 rounds to 0
    h = st.build(scene, "brute", dtype="float64").intersect(o, d)
    assert h.hit.tolist() == [False, True]
    assert st.build(scene, "bvh", dtype="float64").intersect(o, d).hit.tolist() == [False, True]


def test_mixed_hits_report_sphere_ids_and_geom(oracle):
    scene = st.Scene([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], geom=[0], names=["tri", "ball"],
                     spheres=([[0.2, 0.2, 2.0]], [0.5], [1]))
    accel = st.build(scene, "bvh")
    h = accel.intersect([[0.2, 0.2, 5.0], [0.2, 0.2, -5.0]], [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    assert h.prim.tolist() == [1, 0] and h.geom.tolist() == [1, 0]
    assert np.allclose(h.t, [2.5, 5.0]) and np.allclose(h.normal[0], (0, 0, 1))
    assert scene.n_prims == 2 and scene.prim_geom.tolist() == [0, 1]
    assert np.allclose(scene.bounds, [[-0.3, -0.3, 0.0], [1.0, 1.0, 2.5]])
    with pytest.raises(ValueError, match="prims"):
        accel.blocks([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [2])
    with pytest.raises(ValueError, match="spheres"):
        accel.closest_point([[0.0, 0.0, 0.0]])


@pytest.mark.parametrize("bad, match", [
    (([[0.0, 0.0, 0.0]], [-1.0]), ">= 0"),
    (([[0.0, 0.0, 0.0]], [np.nan]), "finite"),
    (([[np.inf, 0.0, 0.0]], [1.0]), "finite"),
    (([[0.0, 0.0]], [1.0]), r"\(k, 3\)"),
    (([[0.0, 0.0, 0.0]], [1.0, 2.0]), r"\(1,\)"),
    (([[0.0, 0.0, 0.0]], [1.0], [0.5]), "geom"),
    (([[0.0, 0.0, 0.0]],), "tuple"),
])
def test_bad_spheres(bad, match):
    with pytest.raises(ValueError, match=match) as err:
        st.Scene(spheres=bad)
    assert "spheres" in str(err.value)


def test_bad_sphere_dtype():
    with pytest.raises(TypeError, match="spheres"):
        st.Scene(spheres=([["a", "b", "c"]], [1.0]))


def test_render_sphere_scene():
    scene = st.demo_scene("spheres", count=8)
    cam = st.Camera.default_for(scene, 32, 24)
    image, _ = st.render(st.build(scene, "bvh"), cam)
    assert image.shape[:2] == (24, 32) and np.isfinite(image).all()
    assert len(np.unique(image.reshape(-1, image.shape[-1]), axis=0)) > 20  # shaded spheres, not a flat colour


def test_whitted_analytic_spheres():
    from spacetrees import whitted

    scene, materials, lights = whitted.whitted_scene(teapot_subdivisions=1, sphere_subdivisions=0,
                                                     analytic_spheres=True)
    assert scene.n_spheres == 2 and scene.sphere_geom.tolist() == [2, 3]
    cam = st.Camera.default_for(scene, 32, 24)
    for cache in ("object", "triangle", "off"):
        image, stats = whitted.render(st.build(scene, "bvh"), cam, materials, lights, depth=3, shadow_cache=cache)
        assert np.isfinite(image).all() and stats["refracted_rays"] > 0
    sp = st.demo_scene("spheres", count=4)
    image, _ = whitted.render(st.build(sp, "kdtree"), st.Camera.default_for(sp, 24, 16), depth=2)
    assert np.isfinite(image).all()


def test_frustum_keeps_visible_spheres():
    cam = st.Camera((0.0, -4.0, 0.0), (0.0, 0.0, 0.0), fov=30, width=64, height=48)
    o, d = cam.rays()
    seen = st.build(SCENE, "brute").intersect(o, d)
    visible = set(np.unique(seen.prim[seen.hit]).tolist())
    exact = set(st.build(SCENE, "brute").frustum(cam).tolist())
    assert visible <= exact and any(p >= N_TRI for p in visible)
    assert ZERO not in exact  # never hit: left out like a degenerate triangle
    for name in st.structures("frustum"):
        got = set(st.build(SCENE, name).frustum(cam).tolist())
        assert exact <= got, name
