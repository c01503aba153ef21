"""spacetrees.compat.trimesh against trimesh's own exact (slow) ``ray_triangle`` intersector and its
proximity functions, on generated meshes (the installed trimesh bundles no test models) and the shared
real meshes."""

from __future__ import annotations

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")
from trimesh.ray import ray_triangle  # noqa: E402

from conftest import mesh_path  # noqa: E402
from spacetrees.compat.trimesh import RayMeshIntersector, closest_point, signed_distance  # noqa: E402


class _BoxTree:
    """The part of an ``rtree.Index`` over triangle boxes that ``ray_triangle`` uses (rtree is not
    installed here): ``bounds`` and ``intersection(box)``, answered by brute force."""

    def __init__(self, mesh):
        tri = mesh.triangles
        self.lo = tri.min(axis=1)
        self.hi = tri.max(axis=1)
        self.bounds = np.concatenate([self.lo.min(axis=0), self.hi.max(axis=0)])

    def intersection(self, box):
        box = np.asarray(box, float)
        ok = np.all(self.lo <= box[3:], axis=1) & np.all(self.hi >= box[:3], axis=1)
        return np.flatnonzero(ok).tolist()


def reference(mesh, O, D, multiple_hits=True):
    """trimesh's exact intersector (``ray_triangle.ray_triangle_id``), with the brute-force box tree."""
    return ray_triangle.ray_triangle_id(mesh.triangles, O, D, triangles_normal=mesh.face_normals,
                                        tree=_BoxTree(mesh), multiple_hits=multiple_hits)


def generated_meshes():
    return {
        "icosphere": trimesh.creation.icosphere(subdivisions=3),
        "box": trimesh.creation.box(extents=(1.0, 2.0, 3.0)),
        "capsule": trimesh.creation.capsule(height=1.0, radius=0.4),
        "annulus": trimesh.creation.annulus(r_min=0.3, r_max=0.8, height=0.5),
        "far_sphere": trimesh.creation.icosphere(subdivisions=2).apply_translation([1e6, -2e6, 3e5]),
    }


def oblique_rays(mesh, n, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    c = 0.5 * (lo + hi)
    r = np.linalg.norm(hi - lo)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    target = rng.uniform(lo, hi, (n, 3))
    return target - 1.5 * r * d + 0 * c, d


def axis_rays(mesh, n, seed=0):
    """Axis-aligned rays from outside the bounds (cheap for the reference: thin ray boxes)."""
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    O = rng.uniform(lo, hi, (n, 3))
    axis = rng.integers(0, 3, n)
    sign = rng.choice([-1.0, 1.0], n)
    D = np.zeros((n, 3))
    D[np.arange(n), axis] = sign
    O[np.arange(n), axis] = np.where(sign > 0, lo[axis] - 1.0, hi[axis] + 1.0)
    return O, D


def _pairs(tri, ray):
    return set(zip(np.asarray(ray).tolist(), np.asarray(tri).tolist()))


def check_same_hits(mesh, O, D):
    ours = RayMeshIntersector(mesh)
    tri, ray = ours.intersects_id(O, D, multiple_hits=True, max_hits=1000)
    assert tri.dtype == np.int64 and ray.dtype == np.int64
    rtri, rray, rloc = reference(mesh, O, D)
    assert _pairs(tri, ray) == _pairs(rtri, rray)
    # first hits: the same triangle, or one meeting the ray at the same point (an edge shared by two)
    first = ours.intersects_first(O, D)
    ftri, fray, floc = reference(mesh, O, D, multiple_hits=False)
    want = np.full(len(O), -1)
    want[fray] = ftri
    assert np.array_equal(first >= 0, want >= 0)
    loc, lray, ltri = ours.intersects_location(O, D, multiple_hits=False)
    np.testing.assert_array_equal(lray, fray)
    scale = 1 + np.abs(mesh.bounds).max()
    np.testing.assert_allclose(loc, floc, rtol=0, atol=1e-9 * scale)
    np.testing.assert_array_equal(ours.intersects_any(O, D), want >= 0)
    # every hit point, each once per ray (trimesh merges a ray's hits at the same point)
    loc, lray, ltri = ours.intersects_location(O, D)
    assert len(lray) <= len(ray)
    for i in np.unique(rray)[:50]:
        a = np.sort(loc[lray == i], axis=0)
        b = np.unique(np.round(rloc[rray == i] / scale, 9), axis=0) * scale
        assert len(a) == len(b)
        np.testing.assert_allclose(a, np.sort(b, axis=0), rtol=0, atol=1e-8 * scale)


@pytest.mark.parametrize("name", list(generated_meshes()))
def test_same_hits_as_ray_triangle_on_generated_meshes(name):
    mesh = generated_meshes()[name]
    O, D = oblique_rays(mesh, 60)
    O2, D2 = axis_rays(mesh, 60)
    check_same_hits(mesh, np.concatenate([O, O2]), np.concatenate([D, D2]))


@pytest.mark.parametrize("name", ["armadillo.obj", "bunny.obj"])
def test_same_hits_as_ray_triangle_on_real_meshes(name):
    mesh = trimesh.load(mesh_path(name), force="mesh")
    O, D = axis_rays(mesh, 80, seed=4)
    check_same_hits(mesh, O, D)


def test_mesh_ray_drop_in_and_cache():
    mesh = trimesh.creation.icosphere(subdivisions=3)
    mesh.ray = RayMeshIntersector(mesh)
    P = np.random.default_rng(1).uniform(-1.2, 1.2, (400, 3))
    inside = mesh.contains(P)
    r = np.linalg.norm(P, axis=1)
    sure = np.abs(r - 1) > 0.02  # the icosphere is within 0.02 of the unit sphere
    np.testing.assert_array_equal(inside[sure], (r < 1)[sure])
    first = mesh.ray.accel
    assert mesh.ray.accel is first  # built once, cached on the mesh
    mesh.vertices = mesh.vertices * 2.0
    assert mesh.ray.accel is not first  # the mesh changed: rebuilt
    assert mesh.contains([[1.5, 0.0, 0.0]])[0]


def test_closest_point_and_signed_distance():
    mesh = trimesh.creation.icosphere(subdivisions=2)
    P = np.random.default_rng(2).uniform(-1.5, 1.5, (60, 3))
    closest, distance, tid = closest_point(mesh, P)
    # brute force with trimesh's own point/triangle distance
    tri = mesh.triangles
    every = trimesh.triangles.closest_point(np.repeat(tri[None], len(P), 0).reshape(-1, 3, 3),
                                            np.repeat(P, len(tri), 0)).reshape(len(P), len(tri), 3)
    d = np.linalg.norm(every - P[:, None], axis=2)
    np.testing.assert_allclose(distance, d.min(axis=1), rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(closest - P, axis=1), distance, rtol=1e-9)
    assert tid.dtype == np.int64 and closest.shape == (60, 3)
    sd = signed_distance(mesh, P)
    r = np.linalg.norm(P, axis=1)
    sure = np.abs(r - 1) > 0.05
    np.testing.assert_array_equal((sd > 0)[sure], (r < 1)[sure])  # trimesh's convention: positive inside
    np.testing.assert_allclose(np.abs(sd), distance)


def test_edge_cases_and_bad_input():
    mesh = trimesh.creation.box()
    ray = RayMeshIntersector(mesh)
    tri, idx = ray.intersects_id(np.zeros((0, 3)), np.zeros((0, 3)))
    assert tri.shape == idx.shape == (0,) and tri.dtype == idx.dtype == np.int64
    loc, idx, tri = ray.intersects_location(np.zeros((0, 3)), np.zeros((0, 3)))
    assert loc.shape == (0, 3)
    assert ray.intersects_first(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0,)
    # through the box along x: enter and leave; max_hits limits the hits per ray
    tri, idx = ray.intersects_id([[-5.0, 0.1, 0.2]], [[1.0, 0.0, 0.0]])
    assert len(tri) == 2
    tri, idx = ray.intersects_id([[-5.0, 0.1, 0.2]], [[1.0, 0.0, 0.0]], max_hits=1)
    assert len(tri) == 1 and tri[0] == ray.intersects_first([[-5.0, 0.1, 0.2]], [[1.0, 0.0, 0.0]])[0]
    with pytest.raises(ValueError, match="ray_origins"):
        ray.intersects_id([[0.0, np.nan, 0.0]], [[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="ray_directions"):
        ray.intersects_first([[0.0, 0.0, 0.0]], [[1.0, 0.0]])
    with pytest.raises(ValueError, match="same shape"):
        ray.intersects_any(np.zeros((2, 3)), np.ones((3, 3)))
    with pytest.raises(ValueError, match="points"):
        closest_point(mesh, [[0.0, 0.0]])
