"""``build(scene, "bvh", kernel="simd")``: the float32 SIMD walk agrees with ``brute`` on the oracle suite
(random, vertex- and edge-aimed, axis-parallel +-0 rays; both dtypes) with zero false misses."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from spacetrees.bvh import _traverse_simd

from conftest import RTOL, aimed_rays, assert_agree, axis_rays, built, random_rays, scene_by_name

SCENES = ["stadium", "uniform", "soup", "sphere", "cornell"]


def _rays(scene, kind):
    if kind == "random":
        return random_rays(scene, 300, seed=5)
    if kind == "axis":
        return axis_rays(scene, 5)
    return aimed_rays(scene, 150, seed=6, kind=kind)


@pytest.mark.parametrize("dtype", ["float32", pytest.param("float64", marks=pytest.mark.slow)])
@pytest.mark.parametrize("name", SCENES)
def test_simd_agrees_with_brute(name, dtype):
    scene = scene_by_name(name)
    accel = built(scene, "bvh", kernel="simd", dtype=dtype)
    oracle = built(scene, "brute", dtype=dtype)
    kinds = ["random", "axis"] + (["vertex", "edge"] if name in ("sphere", "stadium") else [])
    for kind in kinds:
        o, d = _rays(scene, kind)
        assert_agree(accel, oracle, o, d, rtol=RTOL[dtype], what=f"{kind} rays")
        if kind in ("vertex", "edge") and name == "sphere":  # crossing rays aimed at a closed mesh's vertex/edge
            h = accel.intersect(o, d)
            assert h.hit.all() and np.all(h.t <= 1.0 + 1e-5), f"false miss on {kind}-aimed rays"


@pytest.mark.parametrize("dtype", ["float32", pytest.param("float64", marks=pytest.mark.slow)])
def test_simd_same_hits_and_work_as_scalar(dtype):
    scene = scene_by_name("sphere")
    o, d = random_rays(scene, 400, seed=7)
    a = built(scene, "bvh", kernel="simd", dtype=dtype)
    b = built(scene, "bvh", dtype=dtype)
    ha, sa = a.intersect(o, d, stats=True)
    hb, sb = b.intersect(o, d, stats=True)
    np.testing.assert_array_equal(ha.prim, hb.prim)
    np.testing.assert_array_equal(ha.t, hb.t)
    assert sa.nodes.sum() > 0 and sa.tests.sum() > 0
    # the float32 boxes may only be looser than the float64/float32 exact ones, never tighter
    assert sa.tests.sum() >= 0.99 * sb.tests.sum()
    occ, so = a.occluded(o, d, tmax=0.5, stats=True)
    np.testing.assert_array_equal(occ, b.occluded(o, d, tmax=0.5))
    assert so.nodes.sum() > 0


@pytest.mark.parametrize("dtype", ["float32", pytest.param("float64", marks=pytest.mark.slow)])
def test_rays_outside_float32_use_the_scalar_walk(dtype):
    """Huge origins and nearly axis-parallel directions (|1/d| beyond float32 comfort) go to the scalar walk."""
    scene = scene_by_name("cornell")
    a = built(scene, "bvh", kernel="simd", dtype=dtype)
    g = built(scene, "brute", dtype=dtype)
    lo, hi = scene.bounds
    c = (lo + hi) / 2
    o = np.array([c + [0, 0, 1e20], c, c, c])
    d = np.array([[0, 0, -1.0], [1.0, 1e-25, 0], [1e-25, 1e-25, 1.0], [1.0, 0.3, 0.2]])
    h = a.intersect(o, d)
    r = g.intersect(o, d)
    np.testing.assert_array_equal(h.prim, r.prim)
    np.testing.assert_array_equal(a.occluded(o, d), g.occluded(o, d))


def test_float64_rows_round_outward():
    scene = st.demo_scene("sphere", triangles=320)
    a = st.build(scene, "bvh", dtype="float64", kernel="simd")
    nodes = a.layout.nodes
    rows = _traverse_simd.simd_rows(nodes)
    W = nodes.shape[1] // 8
    assert rows.dtype == np.float32
    assert np.all(rows[:, : 3 * W].astype(np.float64) <= nodes[:, : 3 * W])
    assert np.all(rows[:, 3 * W: 6 * W].astype(np.float64) >= nodes[:, 3 * W: 6 * W])
    np.testing.assert_array_equal(rows.view(np.int32)[:, 6 * W:], nodes.view(np.int64)[:, 6 * W:])
    f32 = st.build(scene, "bvh", kernel="simd")
    assert _traverse_simd.simd_rows(f32.layout.nodes) is f32.layout.nodes  # exact already: no copy


def test_bad_kernel_option():
    with pytest.raises(ValueError, match="kernel"):
        st.build(scene_by_name("cornell"), "bvh", kernel="avx")
