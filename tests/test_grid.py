"""Adversarial cases of the grids' 3-D DDA, their options, mailbox and nesting (the shared oracle
suite in test_oracle.py covers the common cases for ``grid`` and ``nested_grid``)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

import spacetrees as st
from conftest import RTOL, assert_agree, random_rays, scene_by_name

# the uniform grid, and a nested grid forced to nest on small scenes
VARIANTS = {
    "grid": ("grid", {"resolution": (5, 4, 3)}),
    "grid_default": ("grid", {}),
    "nested": ("nested_grid", {"resolution": (3, 3, 2), "threshold": 2, "sub_density": 1.0, "max_depth": 3}),
}


def _soup(n=60, seed=0, size=0.15):
    rng = np.random.default_rng(seed)
    c = rng.uniform(0, 1, (n, 1, 3))
    tri = c + rng.normal(scale=size, size=(n, 3, 3))
    return st.Scene(tri.reshape(-1, 3), np.arange(3 * n).reshape(-1, 3))


def _tri_scene(tris):
    tris = np.asarray(tris, float).reshape(-1, 3, 3)
    return st.Scene(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))


def _check(scene, o, d, tmin=0.0, tmax=np.inf, variants=VARIANTS, dtype="float64", what="rays"):
    oracle = st.build(scene, "brute", dtype=dtype)
    for key, (name, opts) in variants.items():
        accel = st.build(scene, name, dtype=dtype, **opts)
        assert_agree(accel, oracle, o, d, tmin, tmax, rtol=RTOL[dtype], what=f"{what} ({key})")


def _lattice_points(accel):
    """Cell corners, edge midpoints and face centres of the root grid (exact boundary values)."""
    info = accel.info()
    b = np.array(info["bounds"])
    n = np.array(info["resolution"])
    cs = (b[3:] - b[:3]) / n
    axes = [b[a] + np.arange(0, n[a] + 1) * cs[a] for a in range(3)]
    halves = [b[a] + (np.arange(n[a]) + 0.5) * cs[a] for a in range(3)]
    pts = []
    for choice in ((0, 0, 0), (0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 0, 0), (0, 1, 0)):
        grids = [axes[a] if c == 0 else halves[a] for a, c in enumerate(choice)]
        pts.append(np.stack(np.meshgrid(*grids, indexing="ij"), -1).reshape(-1, 3))
    return np.concatenate(pts)


def _signed_axis_dirs():
    dirs = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            for z in (0.0, -0.0):
                d = np.full(3, z)
                d[axis] = sign
                dirs.append(d)
    return np.array(dirs)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_origins_on_cell_faces_edges_and_corners(dtype):
    scene = _soup()
    grid = st.build(scene, "grid", dtype=dtype, resolution=(5, 4, 3))
    pts = _lattice_points(grid)  # on faces, edges and corners, inside the grid and on its boundary
    rng = np.random.default_rng(1)
    dirs = np.concatenate([_signed_axis_dirs(), rng.normal(size=(6, 3)), [[1, 1, 0], [1, -1, 1], [0, 1, -1.0]]])
    o = np.repeat(pts, len(dirs), axis=0)
    d = np.tile(dirs, (len(pts), 1))
    _check(scene, o, d, dtype=dtype, what="origins on cell boundaries")


def test_origins_outside_on_boundary_and_inside():
    scene = _soup(seed=2)
    grid = st.build(scene, "grid", resolution=(5, 4, 3))
    b = np.array(grid.info()["bounds"])
    lo, hi = b[:3], b[3:]
    rng = np.random.default_rng(3)
    inside = rng.uniform(lo, hi, (300, 3))
    outside = rng.uniform(lo - 2 * (hi - lo), hi + 2 * (hi - lo), (300, 3))
    on = rng.uniform(lo, hi, (300, 3))
    axis = rng.integers(0, 3, 300)
    on[np.arange(300), axis] = np.where(rng.random(300) < 0.5, lo[axis], hi[axis])
    o = np.concatenate([inside, outside, on])
    targets = rng.uniform(lo, hi, o.shape)
    d = targets - o
    d[::7] = rng.normal(size=d[::7].shape)  # some pointing anywhere, many away from the grid
    _check(scene, o, d, what="origins inside/outside/on the grid")


def test_grazing_rays_in_grid_and_cell_planes():
    scene = _soup(seed=4)
    grid = st.build(scene, "grid", resolution=(5, 4, 3))
    b = np.array(grid.info()["bounds"])
    n = np.array(grid.info()["resolution"])
    cs = (b[3:] - b[:3]) / n
    rng = np.random.default_rng(5)
    o, d = [], []
    for axis in range(3):
        for k in range(n[axis] + 1):  # every cell plane, the grid's own faces included
            plane = b[axis] + k * cs[axis]
            for _ in range(40):
                p = rng.uniform(b[:3] - 0.3 * (b[3:] - b[:3]), b[3:] + 0.3 * (b[3:] - b[:3]))
                p[axis] = plane
                v = rng.normal(size=3)
                v[axis] = 0.0 if rng.random() < 0.5 else -0.0  # lying in the plane
                o.append(p)
                d.append(v)
    o, d = np.array(o), np.array(d)
    _check(scene, o, d, what="rays lying in cell planes")
    # rays that just touch the grid box: along its edges
    corners = np.array([[x, y, z] for x in b[[0, 3]] for y in b[[1, 4]] for z in b[[2, 5]]])
    o = np.repeat(corners, 6, axis=0) - 0.5 * np.tile(_signed_axis_dirs()[::2], (8, 1))
    d = np.tile(_signed_axis_dirs()[::2], (8, 1))
    _check(scene, o, d, what="rays along the grid's edges")


def test_tmax_infinite_and_inside_the_grid():
    scene = _soup(seed=6)
    o, d = random_rays(scene, 800, seed=7)
    rng = np.random.default_rng(8)
    _check(scene, o, d, 0.0, np.inf, what="tmax = inf")
    tmax = rng.uniform(0.0, 1.0, len(o)) * np.linalg.norm(d, axis=1) ** -1
    _check(scene, o, d, 0.0, tmax, what="tmax inside the grid")
    tmin = tmax * rng.uniform(0, 1, len(o))
    _check(scene, o, d, tmin, tmax, what="tmin and tmax inside the grid")


def test_triangle_spanning_every_cell_and_mailbox():
    big = [[-1, -1, -1], [3, -1, 3], [-1, 3, 3]]  # crosses every cell of the grid diagonally
    small = _soup(seed=9).triangles.reshape(-1, 9)
    scene = _tri_scene(np.concatenate([np.array(big, float).reshape(1, 9), small[:30]]))
    o, d = random_rays(scene, 600, seed=10)
    _check(scene, o, d, what="rays with a triangle spanning every cell")
    grid = st.build(scene, "grid", resolution=(6, 6, 6))
    assert grid.info()["references"] >= 6 * 6  # the big triangle is listed in many cells
    # the mailbox never changes results, only avoids repeated tests: tests(0) = tests(mb) + skips(mb)
    off = st.build(scene, "grid", resolution=(6, 6, 6), mailbox=0)
    for query in ("intersect", "occluded", "count"):
        r1, s1 = getattr(grid, query)(o, d, stats=True)
        r0, s0 = getattr(off, query)(o, d, stats=True)
        if query == "intersect":
            np.testing.assert_array_equal(r1.prim, r0.prim)
        else:
            np.testing.assert_array_equal(r1, r0)
        np.testing.assert_array_equal(s1.nodes, s0.nodes)
        assert s0.mailbox_skips.sum() == 0
        if query != "occluded":  # (any-hit may stop at a different first hit)
            np.testing.assert_array_equal(s0.tests, s1.tests + s1.mailbox_skips)
    assert s1.mailbox_skips.sum() > 0


def test_all_triangles_in_one_cell():
    cluster = 0.55 + 0.01 * _soup(n=80, seed=11).triangles.reshape(-1, 9)
    far = np.array([[0, 0, 0, 1, 0, 0, 0, 1, 0], [0, 0, 1, 1, 0, 1, 1, 1, 1.0]])  # sets the bounds
    scene = _tri_scene(np.concatenate([cluster, far]))
    grid = st.build(scene, "grid", resolution=(8, 8, 8))
    assert grid.info()["max_triangles_per_cell"] >= 80
    nested = st.build(scene, "nested_grid", resolution=(8, 8, 8), threshold=8)
    assert nested.info()["depth"] >= 1 and nested.info()["max_triangles_per_cell"] < 80
    rng = np.random.default_rng(12)
    o = rng.uniform(-0.5, 1.5, (600, 3))
    d = 0.555 + 0.02 * rng.normal(size=(600, 3)) - o  # aimed at the cluster
    _check(scene, o, d, what="rays at a cluster in one cell")


def test_flat_scene():
    rng = np.random.default_rng(13)
    pts = rng.uniform(0, 1, (60, 3, 3))
    pts[:, :, 2] = 0.25  # zero extent along z
    scene = _tri_scene(pts)
    for name in ("grid", "nested_grid"):
        info = st.build(scene, name).info()
        assert all(c > 0 for c in info["cell_size"]) and info["resolution"][2] == 1
    o = rng.uniform(-0.2, 1.2, (500, 3))
    d = rng.normal(size=(500, 3))
    o[:100, 2] = 0.25  # in the plane of the scene
    d[:100, 2] = 0.0
    d[100:200] = [0.0, -0.0, -1.0]  # straight down onto it
    o[100:200, 2] = 1.0
    _check(scene, o, d, what="rays at a flat scene")


def test_empty_and_all_degenerate_scenes():
    degenerate = _tri_scene(np.repeat(np.random.default_rng(0).uniform(0, 1, (5, 1, 3)), 3, axis=1))
    empty = st.Scene(np.zeros((0, 3)), np.zeros((0, 3), int))
    o, d = random_rays(st.demo_scene("cornell"), 50)
    for scene in (empty, degenerate):
        for name in ("grid", "nested_grid"):
            accel = st.build(scene, name, resolution=(4, 4, 4))
            assert not accel.intersect(o, d).hit.any() and not accel.occluded(o, d).any()
            assert accel.count(o, d).sum() == 0 and accel.info()["cells"] == 0


def test_nested_grid_nests_and_agrees_on_stadium():
    scene = scene_by_name("stadium")
    nested = st.build(scene, "nested_grid")
    info = nested.info()
    assert info["depth"] >= 1 and info["grids"] > 1
    flat = st.build(scene, "nested_grid", max_depth=0)
    assert flat.info()["depth"] == 0 and flat.info()["grids"] == 1
    o, d = st.Camera.default_for(scene, 24, 24).rays()
    _, s_nested = nested.intersect(o, d, stats=True)
    _, s_flat = flat.intersect(o, d, stats=True)
    assert s_nested.tests.mean() < s_flat.tests.mean()  # the teapot's crowded cells were refined
    _check(scene, o, d, variants={"nested": ("nested_grid", {}), "deep": ("nested_grid", {"max_depth": 7, "threshold": 4})},
           dtype="float32", what="camera rays on the stadium")



def test_nested_root_is_sized_from_the_scattered_triangles():
    """The nested grid's root counts only triangles outside dense clusters: on the teapot in a stadium
    it is far coarser than the uniform grid (the teapot gets its own grids, capped at max_sub_cells);
    on an evenly spread scene nothing is a cluster."""
    from spacetrees._kernels.triangles import triangle_arrays
    from spacetrees.grid._build import spread_triangles

    stadium = st.demo_scene("stadium")  # the full-size one: ~200k triangles, 98% in the teapot
    tris, _ = triangle_arrays(stadium, np.float64)
    lo, hi = tris.reshape(-1, 3).min(axis=0), tris.reshape(-1, 3).max(axis=0)
    assert spread_triangles(tris, lo, hi) < 0.2 * len(tris)
    uniform = st.demo_scene("uniform", objects=512)
    utris, _ = triangle_arrays(uniform, np.float64)
    ulo, uhi = utris.reshape(-1, 3).min(axis=0), utris.reshape(-1, 3).max(axis=0)
    assert spread_triangles(utris, ulo, uhi) > 0.9 * len(utris)
    nested = st.build(stadium, "nested_grid", max_sub_cells=64)
    flat = st.build(stadium, "grid")
    assert np.prod(nested.info()["resolution"]) * 20 < np.prod(flat.info()["resolution"])
    dims = nested.layout.grid_dims[1:, :3]
    assert len(dims) and np.all(np.prod(dims.astype(np.int64), axis=1) <= 64)
    with pytest.raises(ValueError, match="max_sub_cells"):
        st.build(stadium, "nested_grid", max_sub_cells=0)

def test_cell_bounds_hold_their_triangles_and_rows_are_in_cell_order():
    scene = _soup(n=80, seed=21, size=0.2)
    for name, opts in (("grid", {"resolution": (5, 4, 3)}), ("nested_grid", {"resolution": (3, 3, 2), "threshold": 3})):
        accel = st.build(scene, name, dtype="float64", **opts)
        L = accel.layout
        np.testing.assert_array_equal(np.sort(L.prim_ids), np.arange(scene.n_triangles))  # a permutation
        first = L.items[np.sort(np.unique(L.items, return_index=True)[1])]
        np.testing.assert_array_equal(first, np.arange(len(first)))  # rows numbered by first reference
        np.testing.assert_array_equal(L.occupied, np.packbits(L.cells != -1, bitorder="little"))
        # every point of a listed triangle inside its cell lies in the cell's bounds
        w = np.array([(a, b) for a in np.linspace(0, 1, 9) for b in np.linspace(0, 1, 9) if a + b <= 1])
        bary = np.column_stack([1 - w.sum(1), w])  # (p, 3)
        for g in range(len(L.grid_box)):
            n = L.grid_dims[g, :3]
            lo, cs = L.grid_box[g, :3], (L.grid_box[g, 3:] - L.grid_box[g, :3]) / n
            for local in range(int(np.prod(n))):
                r = L.cells[L.grid_dims[g, 3] + local]
                if r < 0:
                    continue
                idx = np.array([local % n[0], (local // n[0]) % n[1], local // (n[0] * n[1])])
                clo, chi = lo + idx * cs, lo + (idx + 1) * cs
                box = L.list_box[r]
                assert np.all(box[:3] >= clo - 1e-5 * cs) and np.all(box[3:] <= chi + 1e-5 * cs)
                tri = L.tris[L.items[L.list_start[r]:L.list_start[r + 1]]].reshape(-1, 3, 3)
                pts = np.einsum("pk,tkc->tpc", bary, tri).reshape(-1, 3)
                inside = np.all((pts >= clo) & (pts <= chi), axis=1)
                assert np.all(pts[inside] >= box[:3]) and np.all(pts[inside] <= box[3:])


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_triangles_in_cell_planes_and_rays_at_their_vertices(dtype):
    """Axis-aligned squares lying in the grid's cell planes (flat cell bounds on a cell face), hit at
    their vertices and edges, and grazed by rays lying in their plane."""
    frame = np.array([[0, 0, 0, 1e-3, 0, 0, 0, 1e-3, 0], [1, 1, 1, 1, 1 - 1e-3, 1, 1 - 1e-3, 1, 1.0]])
    res = (4, 4, 4)
    b = np.array(st.build(_tri_scene(frame), "grid", resolution=res).info()["bounds"])
    cs = (b[3:] - b[:3]) / res
    rng = np.random.default_rng(22)
    squares = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for k in range(1, 4):
            i, j = rng.integers(1, 3, 2)  # inside the frame: the bounds stay those of the frame
            p = np.zeros(3)
            p[axis] = b[axis] + k * cs[axis]
            p[u] = b[u] + i * cs[u]
            p[v] = b[v] + j * cs[v]
            du = np.zeros(3)
            dv = np.zeros(3)
            du[u] = cs[u]
            dv[v] = cs[v]
            squares += [np.concatenate([p, p + du, p + du + dv]), np.concatenate([p, p + du + dv, p + dv])]
    tris = np.concatenate([frame, np.array(squares)])
    scene = _tri_scene(tris)
    verts = tris.reshape(-1, 3)
    targets = np.concatenate([verts, 0.5 * (verts + np.roll(verts, 1, axis=0))])  # vertices and edge midpoints
    o = rng.uniform(-0.2, 1.2, (len(targets), 3))
    d = targets - o
    o2 = targets + rng.normal(size=targets.shape)
    d2 = rng.normal(size=targets.shape)
    # rays lying in the squares' planes, through their vertices
    square_verts = verts[len(frame) * 3:]  # 6 triangles (18 vertices) per plane axis
    o3 = np.repeat(square_verts, 2, axis=0)
    d3 = rng.normal(size=o3.shape)
    d3[np.arange(len(d3)), np.repeat(np.arange(3), 36)] = 0.0
    o3 = o3 - 2.0 * d3
    variants = {"grid": ("grid", {"resolution": res}), "nested": ("nested_grid", {"resolution": res, "threshold": 1})}
    _check(scene, np.concatenate([o, o2, o3]), np.concatenate([d, d2, d3]), variants=variants, dtype=dtype,
           what="squares in cell planes")


def test_options_are_validated():
    scene = scene_by_name("cornell")
    with pytest.raises(ValueError, match="max_cells"):
        st.build(scene, "grid", resolution=(1000, 1000, 1000))
    with pytest.raises(ValueError, match="max_cells"):
        st.build(scene, "grid", density=1e9)
    # the nested grid's refinement stops at the budget (its root alone must fit)
    assert len(st.build(scene_by_name("stadium"), "nested_grid", max_cells=5000).layout.cells) <= 5000
    with pytest.raises(ValueError, match="max_cells"):
        st.build(scene_by_name("stadium"), "nested_grid", max_cells=5)
    with pytest.raises(ValueError, match="not both"):
        st.build(scene, "grid", resolution=(2, 2, 2), density=1.0)
    with pytest.raises(ValueError, match="mailbox"):
        st.build(scene, "grid", mailbox=12)
    with pytest.raises(ValueError, match="resolution"):
        st.build(scene, "grid", resolution=(0, 2, 2))
    with pytest.raises(ValueError, match="resolution"):
        st.build(scene, "grid", resolution=(2, 2))
    with pytest.raises(TypeError, match="resolution"):
        st.build(scene, "grid", resolution="big")
    with pytest.raises(ValueError, match="density"):
        st.build(scene, "grid", density=0.0)
    with pytest.raises(ValueError, match="max_depth"):
        st.build(scene, "nested_grid", max_depth=24)
    with pytest.raises(ValueError, match="unknown option"):
        st.build(scene, "grid", threshold=3)
    assert st.build(scene, "grid", resolution=3).info()["resolution"] == [3, 3, 3]


def test_corrupt_layout_is_rejected(tmp_path):
    scene = scene_by_name("cornell")
    accel = st.build(scene, "nested_grid", resolution=(2, 2, 2), threshold=2)
    path = tmp_path / "g.npz"
    accel.save(path)
    good = dict(np.load(path))
    bad_cases = {
        "layout_items": lambda a: a + 1000,
        "layout_cells": lambda a: np.where(a < 0, -1, a + 7).astype(np.int32),
        "layout_grid_dims": lambda a: a * 50,
        "layout_params": lambda a: np.array([3, 1], np.int64),
        "layout_occupied": lambda a: a ^ np.uint8(0xFF),
        "layout_list_start": lambda a: a[::-1].copy(),
        "layout_list_box": lambda a: a[:-1],
    }
    for key, corrupt in bad_cases.items():
        arrays = dict(good)
        arrays[key] = corrupt(arrays[key])
        bad = tmp_path / f"bad_{key}.npz"
        np.savez(bad, **arrays)
        with pytest.raises(ValueError, match="corrupt"):
            st.load_structure(bad)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=hs.integers(0, 10_000), nx=hs.integers(1, 7), ny=hs.integers(1, 7), nz=hs.integers(1, 7),
       size=hs.sampled_from([0.01, 0.1, 0.5]))
def test_random_grids_agree_with_brute(seed, nx, ny, nz, size):
    scene = _soup(n=25, seed=seed, size=size)
    o, d = random_rays(scene, 150, seed=seed)
    variants = {"grid": ("grid", {"resolution": (nx, ny, nz)}),
                "nested": ("nested_grid", {"resolution": (nx, ny, nz), "threshold": 3, "max_depth": 2})}
    _check(scene, o, d, variants=variants, what="random grids")
