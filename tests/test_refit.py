"""``Accelerator.refit``: BVH boxes refitted to moved vertices agree with brute force on the moved mesh;
the rebuild rule; structures that cannot refit rebuild and say so; bad vertices are refused."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from spacetrees.accel import REBUILD_RATIO

from conftest import assert_agree, mesh_path, random_rays


def _twist(v, angle):
    """Vertices twisted about the z axis by ``angle`` radians per unit of height."""
    th = angle * v[:, 2]
    out = v.copy()
    out[:, 0] = v[:, 0] * np.cos(th) - v[:, 1] * np.sin(th)
    out[:, 1] = v[:, 0] * np.sin(th) + v[:, 1] * np.cos(th)
    return out


@pytest.fixture(scope="module")
def small():
    return st.demo_scene("stadium", triangles=3000)


@pytest.fixture(scope="module")
def bunny():
    return st.load(mesh_path("bunny.obj"))


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_refit_agrees_with_brute_on_the_moved_mesh(small, dtype):
    accel = st.build(small, "bvh", dtype=dtype)
    moved = _twist(small.vertices, 0.3) * 1.1 + [0.5, -0.25, 0.125]
    r = accel.refit(moved, rebuild=False)
    assert r.refitted and not r.rebuilt and r.reason == "refitted"
    assert r.cost_before == pytest.approx(r.cost_built) and r.cost_after == r.cost_refit
    np.testing.assert_array_equal(accel.scene.vertices, moved)
    oracle = st.build(accel.scene, "brute", dtype=dtype)
    o, d = random_rays(accel.scene, 600, seed=3)
    assert_agree(accel, oracle, o, d, rtol=0, what="rays on the twisted stadium")
    # the refitted boxes are exactly the bounds of what they hold: refitting again changes nothing
    nodes = accel.layout.nodes.copy()
    again = accel.refit(moved, rebuild=False)
    np.testing.assert_array_equal(accel.layout.nodes, nodes)
    assert again.ratio == pytest.approx(r.ratio)
    # and the root box is the moved mesh's bounds (in the storage precision)
    lo, hi = accel.scene.bounds
    np.testing.assert_array_equal(accel.layout.root, np.concatenate([lo, hi]).astype(dtype))


def test_refit_bunny_random_offsets(bunny):
    """The issue's case: every vertex of the bunny moved by a small random offset."""
    accel = st.build(bunny, "bvh")
    lo, hi = bunny.bounds
    rng = np.random.default_rng(0)
    moved = bunny.vertices + rng.normal(scale=1e-3 * np.linalg.norm(hi - lo), size=bunny.vertices.shape)
    r = accel.refit(moved)
    assert r.refitted and r.ratio < REBUILD_RATIO and not r.rebuilt
    oracle = st.build(accel.scene, "brute", dtype="float32")
    o, d = random_rays(accel.scene, 200, seed=5)
    assert_agree(accel, oracle, o, d, rtol=0, what="rays on the moved bunny")
    cam_o, cam_d = st.Camera.default_for(accel.scene, 16, 16).rays()
    assert_agree(accel, oracle, cam_o, cam_d, rtol=0, what="camera rays on the moved bunny")


def test_rebuild_rule(small):
    moved = _twist(small.vertices, 2.0)
    auto = st.build(small, "bvh")
    r = auto.refit(moved)  # rebuild="auto"
    assert r.refitted and r.ratio > REBUILD_RATIO and r.rebuilt
    assert r.reason.startswith("cost ratio") and r.reason.endswith(f"> {REBUILD_RATIO:g}: rebuilt")
    assert r.cost_after == pytest.approx(st.build(auto.scene, "bvh").info()["sah_cost_wide"])
    keep = st.build(small, "bvh")
    r2 = keep.refit(moved, rebuild=False)
    assert not r2.rebuilt and r2.ratio == pytest.approx(r.ratio)
    lax = st.build(small, "bvh").refit(moved, max_cost_ratio=1e9)
    assert not lax.rebuilt
    forced = st.build(small, "bvh").refit(small.vertices, rebuild=True)
    assert forced.rebuilt and not forced.refitted and forced.reason == "rebuild=True: rebuilt"
    # the rule's baseline is the cost at the last build: after a rebuild it is the new tree's
    again = auto.refit(moved)
    assert again.ratio == pytest.approx(1.0) and not again.rebuilt
    o, d = random_rays(auto.scene, 300, seed=1)
    assert_agree(auto, st.build(auto.scene, "brute", dtype="float32"), o, d, rtol=0)


@pytest.mark.parametrize("name", ["grid", "octree", "kdtree", "bsp", "brute"])
def test_structures_that_cannot_refit_rebuild(name):
    scene = st.demo_scene("cornell")
    accel = st.build(scene, name)
    assert not accel.supports("refit")
    moved = _twist(scene.vertices, 0.2) + 0.1
    r = accel.refit(moved)
    assert r.rebuilt and not r.refitted and r.reason == f"{name} cannot refit: rebuilt"
    assert np.isnan(r.ratio) and r.rebuild_seconds > 0
    o, d = random_rays(accel.scene, 300, seed=2)
    assert_agree(accel, st.build(accel.scene, "brute", dtype=accel.options["dtype"]), o, d, rtol=0)


def test_triangle_degenerate_at_build_is_not_lost():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [2, 0, 1]], float)
    scene = st.Scene(v, [[0, 1, 2], [3, 4, 5]])  # the second triangle is a segment
    accel = st.build(scene, "bvh")
    moved = v.copy()
    moved[5] = [0, 1, 1]
    r = accel.refit(moved, rebuild=False)
    assert r.rebuilt and "degenerate" in r.reason
    assert accel.intersect([0.2, 0.2, 2.0], [0, 0, -1]).prim == 1


def test_refit_after_loading(small, tmp_path):
    accel = st.build(small, "bvh")
    accel.save(tmp_path / "s.npz")
    loaded = st.load_structure(tmp_path / "s.npz")
    r = loaded.refit(small.vertices * 2.0)
    assert r.refitted and r.ratio == pytest.approx(1.0)


def test_refit_bad_vertices(small):
    accel = st.build(small, "bvh")
    v = small.vertices
    for bad in (v[:-1], v[:, :2], v.reshape(-1), v[None]):
        with pytest.raises(ValueError, match="vertices"):
            accel.refit(bad)
    nan = v.copy()
    nan[3, 1] = np.nan
    with pytest.raises(ValueError, match="vertices"):
        accel.refit(nan)
    with pytest.raises(TypeError, match="vertices"):
        accel.refit(v.astype(str))
    for bad in ("sometimes", 1, None):
        with pytest.raises(ValueError, match="rebuild"):
            accel.refit(v, rebuild=bad)
    with pytest.raises(ValueError, match="max_cost_ratio"):
        accel.refit(v, max_cost_ratio=0.5)
    with pytest.raises(ValueError, match="vertices"):
        st.build(small, "grid").refit(v[:5])
    assert accel.refit(v).refitted  # nothing was changed by the refused calls
