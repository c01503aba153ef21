"""Bounding-volume types of the BVH (sphere, OBB): containment, the fit measure, ray queries against brute."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from conftest import aimed_rays, mesh_path, random_rays

VOLUMES = ["aabb", "sphere", "obb"]


@pytest.fixture(scope="module")
def blob():
    """A bumpy closed sphere (1,280 triangles) and a few loose, thin triangles (sliver OBBs)."""
    import trimesh

    m = trimesh.creation.icosphere(3)
    rng = np.random.default_rng(3)
    v = m.vertices * (1 + 0.1 * rng.uniform(-1, 1, (len(m.vertices), 1)))
    extra = rng.uniform(-1.5, 1.5, (30, 3))
    tv = np.concatenate([extra, extra + rng.normal(scale=0.3, size=(30, 3)), extra + 1e-3 * rng.normal(size=(30, 3))])
    tf = np.arange(90).reshape(3, 30).T + len(v)
    return st.Scene(np.concatenate([v, tv]), np.concatenate([m.faces, tf]))


@pytest.fixture(scope="module")
def trees(blob):
    return {vol: st.build(blob, "bvh", volume=vol, max_leaf_size=4) for vol in VOLUMES}


@pytest.mark.parametrize("volume", VOLUMES)
def test_volumes_hold_their_triangles(trees, volume):
    acc = trees[volume]
    V, tris = acc.volumes, acc.layout.tris.astype(np.float64)
    used = np.flatnonzero(V.vrefs[:, 1] >= 0)
    assert V.vrefs[-1, 1] == 0 and tuple(V.ranges[-1]) == (0, len(tris))
    for v in used:
        a, b = V.ranges[v]
        assert b > a
        pts = tris[a:b].reshape(-1, 3)
        c, r = V.spheres[v, :3], V.spheres[v, 3]
        assert np.all(np.linalg.norm(pts - c, axis=1) <= r)
        axes, h = V.obbs[v, 3:12].reshape(3, 3), V.obbs[v, 12:]
        np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(axes) > 0
        local = (pts - V.obbs[v, :3]) @ axes.T
        assert np.all(np.abs(local) <= h)
    if volume != "obb":  # boxes: the coordinate axes
        assert np.all(V.obbs[used, 3:12] == np.eye(3).reshape(-1))


def test_obb_never_looser_than_box(trees):
    box, obb = trees["aabb"].volumes.obbs, trees["obb"].volumes.obbs
    used = trees["obb"].volumes.vrefs[:, 1] >= 0
    assert np.all(np.prod(obb[used, 12:], axis=1) <= np.prod(box[used, 12:], axis=1) * (1 + 1e-9))


def test_fit_measure_per_level(trees):
    fits = {}
    for vol, acc in trees.items():
        info = acc.info()
        assert info["volume"] == vol
        f = info["fit"]
        assert f["levels"] and f["levels"][0]["level"] == 0 and f["levels"][0]["nodes"] == 1
        for lvl in f["levels"]:
            assert 0.0 <= lvl["p10"] <= lvl["median"] <= lvl["p90"] <= 1.0 + 1e-9
        fits[vol] = f["mean"]
    # the lecture's order: the oriented box fits best, the sphere worst
    assert fits["sphere"] < fits["aabb"] <= fits["obb"]


@pytest.mark.parametrize("volume", ["sphere", "obb"])
def test_rays_agree_with_brute(blob, trees, volume):
    acc, box, oracle = trees[volume], trees["aabb"], st.build(blob, "brute")
    o, d = random_rays(blob, 3000, seed=5)
    h, ref = acc.intersect(o, d), oracle.intersect(o, d)
    np.testing.assert_array_equal(h.prim, ref.prim)
    np.testing.assert_array_equal(h.t, box.intersect(o, d).t)  # float32 t may differ from brute's in the last bits
    np.testing.assert_array_equal(acc.occluded(o, d, tmax=0.7), oracle.occluded(o, d, tmax=0.7))
    np.testing.assert_array_equal(acc.count(o, d), oracle.count(o, d))
    every, ref_all = acc.intersect_all(o, d), oracle.intersect_all(o, d)
    key, key_ref = np.lexsort((every.prim, every.ray)), np.lexsort((ref_all.prim, ref_all.ray))
    np.testing.assert_array_equal(every.prim[key], ref_all.prim[key_ref])
    # rays aimed at shared edges and vertices: the same triangles and distances as the box walk of
    # the same tree, bit for bit (where several triangles tie, the house's tie rule picks the same)
    for o, d in (aimed_rays(blob, 400, seed=6, kind="edge"), aimed_rays(blob, 400, seed=7, kind="vertex")):
        h, ref = acc.intersect(o, d), box.intersect(o, d)
        np.testing.assert_array_equal(h.prim, ref.prim)
        np.testing.assert_array_equal(h.t, ref.t)
        np.testing.assert_array_equal(acc.occluded(o, d, tmax=0.7), box.occluded(o, d, tmax=0.7))
        np.testing.assert_array_equal(acc.count(o, d), box.count(o, d))
    # rays from inside every volume, and rays along the OBB axes (zero direction components)
    axes = acc.volumes.obbs[-1, 3:12].reshape(3, 3)
    o = np.zeros((6, 3))
    d = np.concatenate([axes, -axes])
    h = acc.intersect(o, d)
    assert h.hit.all() and np.array_equal(h.hit, oracle.intersect(o, d).hit)
    np.testing.assert_array_equal(h.prim, box.intersect(o, d).prim)


def test_volume_option_checked_and_saved(blob, trees, tmp_path):
    with pytest.raises(ValueError, match="volume"):
        st.build(blob, "bvh", volume="capsule")
    path = tmp_path / "obb.npz"
    trees["obb"].save(path)
    back = st.load_structure(path)
    assert back.options["volume"] == "obb"
    o, d = random_rays(blob, 200, seed=9)
    np.testing.assert_array_equal(back.intersect(o, d).prim, trees["obb"].intersect(o, d).prim)


def test_real_mesh_fit(mesh_name="teapot.obj"):
    scene = st.load(mesh_path(mesh_name))
    f = st.build(scene, "bvh", volume="obb").fit(per_level=8)
    assert 0.0 < f["mean"] <= 1.0


def test_eigh3_matches_lapack():
    """The OBB axes come from a Jacobi eigen-solver (no LAPACK, no scipy): same spectrum and an
    orthonormal basis that diagonalises the matrix, on random, diagonal, repeated and zero matrices."""
    from spacetrees.bvh._volumes import eigh3

    rng = np.random.default_rng(0)
    cases = [np.zeros((3, 3)), np.eye(3), np.diag([3.0, 1.0, 2.0]), np.ones((3, 3))]
    for _ in range(200):
        m = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-6, 6)
        cases.append(m @ m.T)
    for c in cases:
        w, v = eigh3(c)
        scale = 1.0 + np.abs(c).max()
        np.testing.assert_allclose(w, np.linalg.eigvalsh(c), atol=1e-12 * scale)
        np.testing.assert_allclose(v.T @ v, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(v @ np.diag(w) @ v.T, c, atol=1e-12 * scale)
