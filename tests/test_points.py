"""Point queries: closest point and distance on every structure that answers them against the brute-force
float64 oracle, and inside/outside (contains, signed distance) against the brute-force generalized winding
number on the watertight real meshes, near the surface, at vertices and edges and on axis-aligned lines
through vertices."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import spacetrees as st
from conftest import built, mesh_path, scene_by_name

POINT_STRUCTURES = st.structures("closest_point")
_MESHES = {}


def real_mesh(name):
    if name not in _MESHES:
        _MESHES[name] = st.load(mesh_path(name))
    return _MESHES[name]


def query_points(scene, n_random=200, n_surface=60, seed=0, on_surface=True):
    """Random points in and around the bounds, points 1e-6 off the surface, and (``on_surface``) vertices
    and edge midpoints."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    ext = hi - lo
    pts = [rng.uniform(lo - 0.2 * ext, hi + 0.2 * ext, (n_random, 3))]
    f = rng.integers(0, scene.n_triangles, n_surface)
    tri = scene.vertices[scene.faces[f]]
    a, b = rng.random((2, n_surface, 1))
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    on = tri[:, 0] + a * (tri[:, 1] - tri[:, 0]) + b * (tri[:, 2] - tri[:, 0])
    n = scene.normals()[f]
    scale = float(np.abs(ext).max())
    pts += [on + 1e-6 * scale * n, on - 1e-6 * scale * n]
    if on_surface:
        pts += [tri[:, 0], 0.5 * (tri[:, 0] + tri[:, 1])]
    return np.concatenate(pts)


def near_vertex_points(scene, n=40, seed=1):
    """Neighbourhoods of vertices and edges (offsets of 1e-6 of the size) and axis-aligned lines through
    vertices."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    scale = float(np.abs(hi - lo).max())
    f = rng.integers(0, scene.n_triangles, n)
    tri = scene.vertices[scene.faces[f]]
    pts = [tri[:, 0] + 1e-6 * scale * rng.normal(size=(n, 3)),
           0.5 * (tri[:, 1] + tri[:, 2]) + 1e-6 * scale * rng.normal(size=(n, 3))]
    for axis in range(3):
        s = np.linspace(-0.05, 0.05, 7) * scale
        s = s[s != 0]
        line = np.repeat(tri[:12, 0][:, None, :], len(s), axis=1)
        line[..., axis] += s[None, :]
        pts.append(line.reshape(-1, 3))
    return np.concatenate(pts)


def test_capabilities():
    assert POINT_STRUCTURES == ["brute", "bvh", "grid", "octree", "kdtree"]
    assert st.structures("contains") == ["brute", "bvh"]
    accel = built(scene_by_name("cornell"), "nested_grid")
    assert not accel.supports("closest_point")
    with pytest.raises(TypeError, match="nested_grid.*closest_point.*bvh"):
        accel.closest_point([0.0, 0.0, 0.0])
    with pytest.raises(TypeError, match="contains"):
        built(scene_by_name("cornell"), "kdtree").contains([[0.0, 0.0, 0.0]])


def _check_against_brute(accel, oracle, P):
    got = accel.closest_point(P)
    ref = oracle.closest_point(P)
    rel = np.abs(got.distance - ref.distance) / np.maximum(ref.distance, 1e-300)
    assert rel.max() <= 1e-9, f"{accel.NAME}: distance off by {rel.max():.2e} relative"
    np.testing.assert_array_equal(got.prim, ref.prim)  # the tie rule: the smallest id among equally near
    np.testing.assert_allclose(got.points, ref.points, rtol=0, atol=1e-12 * (1 + np.abs(P).max()))
    np.testing.assert_allclose(np.linalg.norm(got.points - P, axis=1), got.distance, rtol=1e-9, atol=1e-15)
    assert got.u.min() >= 0 and got.v.min() >= 0 and (got.u + got.v).max() <= 1 + 1e-12


@pytest.mark.parametrize("structure", POINT_STRUCTURES[1:])
@pytest.mark.parametrize("scene_name", ["stadium", "soup", "armadillo"])
def test_closest_point_matches_brute(structure, scene_name):
    scene = real_mesh("armadillo.obj") if scene_name == "armadillo" else scene_by_name(scene_name)
    P = query_points(scene, n_random=150 if scene_name == "armadillo" else 200, n_surface=40)
    _check_against_brute(built(scene, structure, dtype="float64"), built(scene, "brute"), P)


def test_closest_point_float32_structure_matches_float32_oracle():
    scene = scene_by_name("stadium")
    P = query_points(scene, 200, 40, seed=3)
    _check_against_brute(built(scene, "bvh"), built(scene, "brute", dtype="float32"), P)


def test_closest_point_exact_cases():
    # one triangle: every Voronoi region (three vertices, three edges, the face, both sides)
    scene = st.Scene(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    accel = st.build(scene, "bvh", dtype="float64")
    P = np.array([[-1.0, -1, 0], [2, -0.5, 1], [-0.5, 2, -1], [0.5, -1, 0], [-1, 0.5, 0], [1, 1, 0],
                  [0.25, 0.25, 2], [0.25, 0.25, -3]])
    want = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, 0, 0], [0, 0.5, 0], [0.5, 0.5, 0],
                     [0.25, 0.25, 0], [0.25, 0.25, 0]])
    near = accel.closest_point(P)
    np.testing.assert_allclose(near.points, want, atol=1e-15)
    np.testing.assert_allclose(near.distance, np.linalg.norm(P - want, axis=1), rtol=1e-15)
    np.testing.assert_array_equal(near.prim, 0)
    np.testing.assert_allclose(accel.distance(P), near.distance)


def test_max_distance_shapes_and_empty():
    scene = scene_by_name("stadium")
    P = query_points(scene, 100, 20, seed=5)
    for name in POINT_STRUCTURES:
        accel = built(scene, name, dtype="float64")
        ref = accel.closest_point(P)
        r = float(np.median(ref.distance))
        near = accel.closest_point(P, max_distance=r)
        inside = ref.distance <= r
        np.testing.assert_array_equal(near.prim[inside], ref.prim[inside])
        assert np.all(near.prim[~inside] == -1) and np.all(np.isinf(near.distance[~inside]))
        assert np.isnan(near.points[~inside]).all() and np.all(near.u[~inside] == 0)
        shaped = accel.closest_point(P[:10].reshape(2, 5, 3))
        assert shaped.points.shape == (2, 5, 3) and shaped.distance.shape == (2, 5)
        np.testing.assert_array_equal(shaped.prim.reshape(-1), ref.prim[:10])
        empty = accel.closest_point(np.zeros((0, 3)))
        assert empty.points.shape == (0, 3) and empty.prim.dtype == np.int64 and empty.distance.dtype == np.float64
    # more points than the Morton threshold: the same answers in the caller's order
    many = np.random.default_rng(9).uniform(*scene.bounds, (5000, 3))
    a = built(scene, "bvh", dtype="float64").closest_point(many)
    b = built(scene, "kdtree", dtype="float64").closest_point(many)
    np.testing.assert_array_equal(a.prim, b.prim)
    np.testing.assert_array_equal(a.distance, b.distance)


def test_bad_input():
    accel = built(scene_by_name("stadium"), "bvh", dtype="float64")
    with pytest.raises(ValueError, match="points"):
        accel.closest_point([[0.0, np.nan, 0.0]])
    with pytest.raises(ValueError, match="points"):
        accel.distance(np.zeros((4, 2)))
    with pytest.raises(TypeError, match="points"):
        accel.distance([["a", "b", "c"]])
    with pytest.raises(ValueError, match="max_distance"):
        accel.closest_point([[0.0, 0.0, 0.0]], max_distance=-1.0)
    with pytest.raises(ValueError, match="max_distance"):
        accel.closest_point([[0.0, 0.0, 0.0]], max_distance=np.nan)


def test_empty_scene():
    scene = st.Scene(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    for name in POINT_STRUCTURES:
        near = st.build(scene, name).closest_point([[1.0, 2.0, 3.0]])
        assert near.prim.tolist() == [-1] and np.isinf(near.distance).all()


@pytest.mark.parametrize("mesh", ["armadillo.obj", "dragon.obj"])
def test_contains_agrees_with_brute_winding_number(mesh):
    scene = real_mesh(mesh)
    P = np.concatenate([query_points(scene, 150, 40, seed=7, on_surface=False), near_vertex_points(scene)])
    exact = built(scene, "brute").winding_number(P)
    inside = exact > 0.5
    assert 0 < inside.sum() < len(P)
    assert np.all(np.minimum(np.abs(exact), np.abs(exact - 1)) < 1e-6)  # watertight: 0 or 1
    for dtype in ("float64", "float32"):
        accel = built(scene, "bvh", dtype=dtype)
        np.testing.assert_array_equal(accel.contains(P), inside)
        sd = accel.signed_distance(P)
        np.testing.assert_array_equal(sd < 0, inside)
        np.testing.assert_allclose(np.abs(sd), accel.distance(P))
    approx = built(scene, "bvh", dtype="float64").winding_number(P)
    assert np.abs(approx - exact).max() < 0.3


def test_contains_warns_on_open_mesh_and_exact_option():
    sheet = st.Scene(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]), np.array([[0, 1, 2], [1, 3, 2]]))
    accel = st.build(sheet, "bvh", dtype="float64")
    with pytest.warns(UserWarning, match="not closed"):
        accel.contains([[0.5, 0.5, -0.1]])
    with pytest.warns(UserWarning, match="not closed"):
        assert accel.signed_distance([[0.5, 0.5, 0.1]])[0] == pytest.approx(0.1)
    sphere = st.demo_scene("sphere", triangles=1280)
    a = st.build(sphere, "bvh", dtype="float64")
    P = np.random.default_rng(2).uniform(-1.5, 1.5, (300, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = a.contains(P)
    np.testing.assert_allclose(a.winding_number(P, exact=True), st.build(sphere, "brute").winding_number(P),
                               atol=1e-9)
    np.testing.assert_array_equal(got, st.build(sphere, "brute").winding_number(P) > 0.5)


def test_crossings_count_a_shared_edge_or_vertex_once():
    # four triangles around the centre of a square, two more sharing the diagonal of another square
    v = np.array([[0.0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0], [1, 1, 0]])
    fan = st.Scene(v, np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]]))
    for name in ("brute", "bvh", "kdtree"):
        accel = st.build(fan, name, dtype="float64")
        O = np.array([[1.0, 1.0, 1.0], [1.75, 1.5, 1.0], [1.0, 0.0, -1.0], [0.3, 1.7, 2.0]])
        D = np.array([[0.0, 0.0, -1.0], [-0.25, 0.0, -1.0], [0.0, 1.0, 1.0], [0.7, -0.7, -2.0]])
        assert accel.count(O, D).tolist()[:2] == [4, 2]  # count: every triangle met, edges inclusive
        assert accel.crossings(O, D).tolist() == [1, 1, 1, 1]  # centre vertex, shared edge, ...


@pytest.mark.parametrize("mesh", ["armadillo.obj"])
def test_crossing_parity_through_vertices_agrees_with_winding_number(mesh):
    """Rays from points on axis-aligned lines through vertices, along the line through the vertex: the
    parity of the crossings is the winding number's inside/outside."""
    scene = real_mesh(mesh)
    rng = np.random.default_rng(11)
    vid = rng.choice(len(scene.vertices), 60, replace=False)
    scale = float(np.abs(scene.bounds[1] - scene.bounds[0]).max())
    O, D = [], []
    for axis in range(3):
        for s in (-0.05, -0.01, 0.01, 0.05):
            o = scene.vertices[vid].copy()
            o[:, axis] += s * scale
            d = np.zeros_like(o)
            d[:, axis] = -np.sign(s)
            O.append(o)
            D.append(d)
    O, D = np.concatenate(O), np.concatenate(D)
    inside = built(scene, "brute").winding_number(O) > 0.5
    for name in ("bvh", "kdtree"):
        odd = built(scene, name, dtype="float64").crossings(O, D) % 2 == 1
        np.testing.assert_array_equal(odd, inside)


def test_info_distance_field_png(tmp_path, capsys):
    trimesh = pytest.importorskip("trimesh")
    from PIL import Image

    from spacetrees.cli import main

    path = tmp_path / "ball.obj"
    trimesh.creation.icosphere(subdivisions=2).export(path)
    out = tmp_path / "slice.png"
    assert main(["info", str(path), "--distance-field", "-o", str(out), "--size", "64x48", "--axis", "y"]) == 0
    assert "signed distance -" in capsys.readouterr().out  # negative inside the ball
    assert Image.open(out).size[0] > 64
    assert main(["info", str(path), "--structure", "kdtree", "--distance-field", "-o", str(out)]) == 2
