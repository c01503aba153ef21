"""Subdivision at any scale (issue 17): the teapot in a stadium with the teapot 1e-2, 1e-4 and 1e-6 of
the enclosure's radius. Every structure agrees with ``brute``, and the adaptive ones (octree, nested
grid, k-d tree) keep their per-ray work within a small factor of the BVH's at every scale."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from conftest import STRUCTURES, assert_agree, built, RTOL
from spacetrees import demo

SCALES = [1e-2, 1e-4, 1e-6]
ADAPTIVE = ["octree", "nested_grid", "kdtree"]
#: Triangle tests per ray allowed, as a multiple of the BVH's (issue 17's bar on the full scene: 10x).
WORK_FACTOR = 10.0
_SCENES = {}


def scene_at(scale):
    if scale not in _SCENES:
        _SCENES[scale] = st.demo_scene("stadium", triangles=6000, scale=scale)
    return _SCENES[scale]


def teapot_box(scene):
    keep = np.isin(scene.geom, [k for k, n in enumerate(scene.names) if n.startswith("teapot")])
    v = scene.vertices[np.unique(scene.faces[keep])]
    return v.min(axis=0), v.max(axis=0)


def camera_rays(scene, size=24):
    view = scene.default_view
    return st.Camera(view["eye"], view["target"], fov=view["fov"], width=size, height=size).rays()


def near_rays(scene, n, seed):
    """Rays from around the teapot (within a few of its sizes) in random directions: they cross the
    teapot, the field under it and the stadium far away."""
    rng = np.random.default_rng(seed)
    lo, hi = teapot_box(scene)
    c, r = 0.5 * (lo + hi), 0.5 * float((hi - lo).max())
    return c + rng.uniform(-3 * r, 3 * r, (n, 3)), rng.normal(size=(n, 3))


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("structure", STRUCTURES)
def test_agrees_with_brute_at_every_scale(structure, scale):
    scene = scene_at(scale)
    accel, oracle = built(scene, structure), built(scene, "brute")
    o, d = camera_rays(scene)
    h = assert_agree(accel, oracle, o, d, rtol=RTOL["float32"], what=f"camera rays at scale {scale}")
    lo, hi = teapot_box(scene)
    assert h.hit.mean() > 0.3 and np.isin(h.prim, np.flatnonzero(np.isin(
        scene.geom, [k for k, n in enumerate(scene.names) if n.startswith("teapot")]))).any()
    o, d = near_rays(scene, 400, seed=int(-np.log10(scale)))
    assert_agree(accel, oracle, o, d, rtol=RTOL["float32"], what=f"rays near the teapot at scale {scale}")


@pytest.mark.parametrize("scale", [1e-6])
@pytest.mark.parametrize("structure", ADAPTIVE)
def test_float64_agrees_at_the_smallest_scale(structure, scale):
    scene = scene_at(scale)
    accel, oracle = built(scene, structure, dtype="float64"), built(scene, "brute", dtype="float64")
    o, d = near_rays(scene, 400, seed=7)
    assert_agree(accel, oracle, o, d, rtol=RTOL["float64"], what=f"rays near the teapot at scale {scale}")


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("structure", ADAPTIVE)
def test_work_per_ray_stays_bounded(structure, scale):
    scene = scene_at(scale)
    o, d = camera_rays(scene)
    _, ref = built(scene, "bvh").intersect(o, d, stats=True)
    _, got = built(scene, structure).intersect(o, d, stats=True)
    bvh_tests = float(ref.tests.mean())
    tests = float(got.tests.mean())
    assert tests <= WORK_FACTOR * bvh_tests + 2.0, (
        f"{structure} at scale {scale}: {tests:.1f} triangle tests per camera ray, BVH {bvh_tests:.1f}")
    # depth costs nothing where nothing splits: cells per ray do not grow with the scale
    assert float(got.nodes.mean()) <= 4.0 * float(ref.nodes.mean()) + 16.0


def test_work_does_not_grow_as_the_teapot_shrinks():
    """Triangle tests per ray stay level from scale 1e-2 to 1e-6. Cells per ray stay level for the
    nested grid and the k-d tree; the octree's grow by a few per level (the field passes right under
    the teapot, so the cells around it split at every level: no narrow chain to jump), ~2.4x here."""
    for structure, allowed in (("nested_grid", 2.0), ("kdtree", 2.0), ("octree", 3.0)):
        tests, nodes = [], []
        for scale in SCALES:
            scene = scene_at(scale)
            _, s = built(scene, structure).intersect(*camera_rays(scene), stats=True)
            tests.append(float(s.tests.mean()))
            nodes.append(float(s.nodes.mean()))
        assert max(tests) <= 2.0 * min(tests) + 2.0, (structure, tests)
        assert max(nodes) <= allowed * min(nodes) + 4.0, (structure, nodes)


def test_octree_jumps_over_the_chain_and_readers_may_ignore_it():
    scene = scene_at(1e-6)
    tree = built(scene, "octree")
    info = tree.info()
    assert info["jumps"] >= 1 and info["depth"] > 16  # deeper than the old fixed cap, reached by jumps
    L = tree.layout
    assert L.jump.shape == (len(L.nodes),) and L.jumps.shape[1] == 5
    plain = st.build(scene, "octree")
    plain.layout = plain.layout._replace(jump=np.full_like(L.jump, -1), jumps=np.zeros((0, 5)))
    o, d = camera_rays(scene)
    a, sa = tree.intersect(o, d, stats=True)
    b, sb = plain.intersect(o, d, stats=True)
    np.testing.assert_array_equal(a.prim, b.prim)
    np.testing.assert_array_equal(a.t, b.t)
    assert sa.nodes.mean() < sb.nodes.mean()  # the jump saves the chain's cells


def test_octree_corrupt_jump_is_refused(tmp_path):
    tree = built(scene_at(1e-6), "octree")
    path = tmp_path / "o.npz"
    tree.save(path)
    again = st.load_structure(path)
    assert again.info()["jumps"] == tree.info()["jumps"]
    L = tree.layout
    bad = L.jumps.copy()
    bad[:, 0] = 0  # a jump back to the root would loop
    with np.load(path) as z:
        arrays = dict(z)
    key = [k for k in arrays if k.endswith("jumps")][0]
    arrays[key] = bad
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="corrupt"):
        st.load_structure(tmp_path / "bad.npz")


def test_nested_grid_child_boxes_fit_their_content():
    scene = scene_at(1e-6)
    g = built(scene, "nested_grid")
    L = g.layout
    assert g.depth >= 2
    lo, hi = teapot_box(scene)
    size = float((hi - lo).max())
    child = np.flatnonzero(L.cells <= -2)
    kids = -2 - L.cells[child].astype(np.int64)
    owner = np.searchsorted(L.grid_dims[:, 3], child, side="right") - 1
    n = L.grid_dims[owner, :3]
    local = child - L.grid_dims[owner, 3]
    idx = np.stack([local % n[:, 0], (local // n[:, 0]) % n[:, 1], local // (n[:, 0] * n[:, 1])], 1)
    cs = (L.grid_box[owner, 3:] - L.grid_box[owner, :3]) / n
    clo = L.grid_box[owner, :3] + idx * cs  # (the builder's arithmetic)
    chi = L.grid_box[owner, :3] + (idx + 1) * cs
    tol = 1e-9 * cs
    assert np.all(L.grid_box[kids, :3] >= clo - tol) and np.all(L.grid_box[kids, 3:] <= chi + tol)
    # some grid is no larger than a few teapots: the teapot got a grid of its own size
    ext = (L.grid_box[:, 3:] - L.grid_box[:, :3]).max(axis=1)
    assert ext.min() <= 4 * size


def test_duplicates_at_a_tiny_scale_terminate():
    """Many triangles through one point (no subdivision separates them) build quickly and shallow."""
    k = 200
    a = np.linspace(0, 2 * np.pi, k, endpoint=False)
    r = 1e-7
    v = np.concatenate([[[0.0, 0.0, 0.0]], np.c_[r * np.cos(a), r * np.sin(a), np.zeros(k)],
                        np.c_[r * np.cos(a + 0.01), r * np.sin(a + 0.01), np.full(k, r)],
                        [[100.0, 100.0, 100.0], [-100.0, 100.0, -100.0], [100.0, -100.0, 50.0]]])
    f = np.c_[np.zeros(k, int), 1 + np.arange(k), 1 + k + np.arange(k)]
    f = np.concatenate([f, [[2 * k + 1, 2 * k + 2, 2 * k + 3]]])
    scene = st.Scene(v, f)
    oracle = st.build(scene, "brute")
    o = np.array([[0.0, 0.0, 3e-7]] * 64) + np.random.default_rng(0).uniform(-1e-7, 1e-7, (64, 3))
    d = np.random.default_rng(1).normal(size=(64, 3))
    for name in ADAPTIVE:
        acc = st.build(scene, name)
        assert acc.depth <= 64
        assert_agree(acc, oracle, o, d, rtol=1e-5, what=f"{name} rays at a fan of slivers")


def test_stadium_scale_parameter():
    base = st.demo_scene("stadium", triangles=3000)
    same = st.demo_scene("stadium", triangles=3000, scale=demo.STADIUM_SCALE)
    np.testing.assert_array_equal(base.vertices, same.vertices)
    small = scene_at(1e-4)
    lo, hi = teapot_box(small)
    big_lo, big_hi = teapot_box(scene_at(1e-2))
    np.testing.assert_allclose((hi - lo) * 100, big_hi - big_lo, rtol=1e-9)
    assert small.default_view["eye"][0] == pytest.approx(scene_at(1e-2).default_view["eye"][0] / 100)
    for bad in (0.0, -1.0, 2.0, np.nan):
        with pytest.raises(ValueError, match="scale"):
            st.demo_scene("stadium", triangles=3000, scale=bad)
    with pytest.raises(TypeError, match="scale"):
        st.demo_scene("stadium", triangles=3000, scale="small")
