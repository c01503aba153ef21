"""Differential tests against the peers (skipped with a reason when a peer is not installed)."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from conftest import mesh_path, random_rays


def _embree_hits(scene, o, d):
    rtcs = pytest.importorskip("embreex.rtcore_scene", reason="embreex (Embree) not installed")
    from embreex.mesh_construction import TriangleMesh

    es = rtcs.EmbreeScene()
    TriangleMesh(es, scene.vertices[scene.faces].astype(np.float32))
    res = es.run(o.astype(np.float32), d.astype(np.float32), output=1)
    prim = np.asarray(res["primID"]).astype(np.int64)
    t = np.where(prim >= 0, np.asarray(res["tfar"], np.float64), np.inf)
    return t, prim


@pytest.mark.parametrize("name", ["sphere", "stadium"])
def test_bvh_agrees_with_embree(name):
    scene = st.demo_scene(name, triangles=20000)
    o, d = st.Camera.default_for(scene, 96, 96).rays()
    ro, rd = random_rays(scene, 5000, seed=11)
    o = np.concatenate([o, ro]).astype(np.float32).astype(np.float64)
    d = np.concatenate([d, rd]).astype(np.float32).astype(np.float64)
    t_e, p_e = _embree_hits(scene, o, d)
    h = st.build(scene, "bvh").intersect(o, d)
    # Embree is not watertight: allow a handful of disagreements, on silhouettes and edges only
    differ = (p_e >= 0) != h.hit
    assert differ.mean() < 2e-3, f"hit/miss differs from Embree on {differ.sum()} of {len(o)} rays"
    both = (p_e >= 0) & h.hit
    rel = np.abs(h.t[both] - t_e[both]) / np.maximum(t_e[both], 1e-12)
    assert np.median(rel) < 1e-6 and np.quantile(rel, 0.999) < 1e-3


def test_bvh_agrees_with_embree_on_a_real_mesh():
    scene = st.load(mesh_path("bunny.obj"))
    o, d = st.Camera.default_for(scene, 80, 80).rays()
    t_e, p_e = _embree_hits(scene, o, d)
    h = st.build(scene, "bvh").intersect(o, d)
    assert ((p_e >= 0) != h.hit).mean() < 2e-3
