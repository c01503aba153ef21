"""Hierarchies from the model (issue 18 item 5): the BVH's top levels follow the file's node graph
(``build(scene, "bvh", hierarchy="model")``), every ray query agrees with brute force, transforms are
applied, volume kinds mix per level, bad options are refused.

Everything here is float32 and reuses the kernels the oracle suite compiles (the box walk, the volume
walk, brute force), so the file adds little compile time."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from spacetrees.bvh._traverse import WIDTH
from spacetrees.demo import FIGURE_PARTS

from conftest import assert_agree, axis_rays, mesh_path, random_rays, scene_by_name


@pytest.fixture(scope="module")
def figure():
    return st.demo_scene("figure", subdivisions=1)


@pytest.fixture(scope="module")
def oracle(figure):
    return st.build(figure, "brute")


@pytest.fixture(scope="module")
def model_bvh(figure):
    return st.build(figure, "bvh", hierarchy="model")


def outside_rays(scene, n, seed=0):
    """Rays from a sphere around the scene towards random points of its bounds (float32 structures
    round ``t`` of rays that start a few millimetres off a surface differently from the oracle, with or
    without the model's hierarchy, so the comparisons start outside), and random directions from the
    bounds' corners region."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    c, r = 0.5 * (lo + hi), np.linalg.norm(hi - lo)
    u = rng.normal(size=(n, 3))
    o = c + r * u / np.linalg.norm(u, axis=1, keepdims=True)
    d = rng.uniform(lo, hi, (n, 3)) - o
    return o, d


def test_figure_agrees_with_brute(figure, oracle, model_bvh):
    o, d = outside_rays(figure, 1500)
    h = assert_agree(model_bvh, oracle, o, d, what="rays at the figure")
    assert h.hit.mean() > 0.2
    o, d = axis_rays(figure, n_side=4)
    o = o + np.where(np.abs(d) > 0, -3.0 * np.sign(d), 0.0)  # start outside, along the axis
    assert_agree(model_bvh, oracle, o, d, what="axis-parallel rays")
    o, d = outside_rays(figure, 300, seed=1)
    assert_agree(model_bvh, oracle, o, d, 0.5, 2.5, what="rays in [0.5, 2.5]")
    (_, stats) = model_bvh.intersect(o, d, stats=True)
    assert (stats.nodes > 0).all() and stats.tests.sum() > 0


def test_top_levels_follow_the_node_graph(figure, model_bvh):
    h, m = figure.hierarchy, model_bvh.model
    # the file's graph: world -> pelvis -> ...; world has no triangles and one child, so it is passed through
    assert h.names[0] == "world" and m.file_nodes == len(FIGURE_PARTS) + 1
    assert sorted(m.names) == sorted(p[0] for p in FIGURE_PARTS) and m.names[0] == "pelvis"
    parent_name = {p[0]: p[1] for p in FIGURE_PARTS}
    for i, name in enumerate(m.names):
        assert h.names[m.node[i]] == name
        assert (m.names[m.parent[i]] if m.parent[i] >= 0 else None) == parent_name[name]
    L = model_bvh.layout
    R = len(L.nodes)
    W = L.nodes.shape[1] // 8
    boxes = L.nodes[:, : 6 * W].reshape(R, 6, W).transpose(0, 2, 1)
    tri_geom = figure.geom[L.prim_ids]
    for i, name in enumerate(m.names):
        # the node's subtree: its own part and every part below it in the file, contiguous in the layout
        below = {name}
        for _ in range(len(FIGURE_PARTS)):
            below |= {p for p, q in parent_name.items() if q in below}
        geoms = {figure.names.index(n) for n in below}
        span = slice(m.first[i], m.first[i] + m.count[i])
        assert set(tri_geom[span].tolist()) == geoms and m.count[i] == np.isin(figure.geom, list(geoms)).sum()
        stored = L.tris[span].reshape(-1, 3)
        box = np.concatenate([stored.min(0), stored.max(0)])
        v = m.volume[i]
        got = L.root if v == WIDTH * R else boxes[v // WIDTH, v % WIDTH]
        np.testing.assert_array_equal(got, box)  # the slot bounds exactly the node's subtree
        kids = [j for j in range(len(m.names)) if m.parent[j] == i]
        if kids:  # its row: its own triangles, then one slot per child (the figure's nodes have <= 3 children)
            r = m.row[i]
            assert r >= 0 and sorted(m.volume[j] // WIDTH for j in kids) == [r] * len(kids)
            used = np.isfinite(boxes[r]).all(axis=1)
            assert used.sum() == len(kids) + 1
        else:
            assert m.row[i] == -1
    assert m.group_rows == 0 and set(m.model_rows) == set(m.row[m.row >= 0])
    info = model_bvh.info()
    assert info["hierarchy"] == "model" and info["model"]["nodes"] == 15 and info["model"]["levels"] == 5


def test_transforms_applied_and_glb_roundtrip(tmp_path, figure):
    path = tmp_path / "figure.glb"
    st.demo_scene("figure", subdivisions=1, path=path)
    loaded = st.load(path)
    h = loaded.hierarchy
    assert sorted(h.names[1:]) == sorted(p[0] for p in FIGURE_PARTS)
    # world transforms are the products of the local ones down the graph, and match the parts' poses
    for i in range(1, len(h.names)):
        np.testing.assert_allclose(h.world[i], h.world[h.parent[i]] @ h.local[i], atol=1e-12)
    import trimesh

    by_name = {p[0]: p for p in FIGURE_PARTS}
    for i, name in enumerate(h.names[1:], 1):
        _, _, offset, (axis, deg), centre, radii = by_name[name]
        turn = trimesh.transformations.rotation_matrix(np.radians(deg), np.eye(3)["xyz".index(axis)])
        np.testing.assert_allclose(h.local[i], trimesh.transformations.translation_matrix(offset) @ turn, atol=1e-6)
        g = h.names.index(name)
        tris = loaded.triangles[loaded.geom == np.flatnonzero(h.geom_node == g)[0]].reshape(-1, 3)
        local = (np.linalg.inv(h.world[i]) @ np.c_[tris, np.ones(len(tris))].T).T[:, :3]
        # back in the part's own frame, every vertex lies on its ellipsoid (icosphere vertices are unit)
        np.testing.assert_allclose(np.linalg.norm((local - centre) / radii, axis=1), 1.0, atol=1e-5)
    # the file holds the same triangles as the scene made in memory (float32 in the file)
    key = lambda s: np.sort(s.triangles.reshape(len(s.faces), -1).round(5), axis=0)  # noqa: E731
    np.testing.assert_allclose(key(loaded), key(figure), atol=2e-5)
    accel = st.build(loaded, "bvh", hierarchy="model")
    o, d = outside_rays(loaded, 500, seed=2)
    assert_agree(accel, st.build(loaded, "brute"), o, d, what="rays at the loaded figure")


def test_real_multi_object_file():
    scene = st.load(mesh_path("cornell_box.obj"))
    assert scene.hierarchy is not None and len(scene.hierarchy.names) == 9  # world and 8 OBJ groups
    accel = st.build(scene, "bvh", hierarchy="model", max_leaf_size=2)
    m = accel.model
    assert m.names[0] == "world" and len(m.names) == 9 and (m.parent[1:] == 0).all()
    assert m.group_rows > 0  # 8 groups under one root: grouped by the SAH into rows of 4
    oracle = st.build(scene, "brute")
    o, d = random_rays(scene, 1500, seed=5)
    # rtol 1e-4: on a ray starting 1e-3 off a wall the float32 BVH (flat or not) rounds t 2e-5 apart from brute
    assert_agree(accel, oracle, o, d, rtol=1e-4, what="random rays in the cornell box")
    o, d = outside_rays(scene, 500, seed=6)
    assert_agree(accel, oracle, o, d, what="rays at the cornell box")


@pytest.mark.parametrize("width", [4, 2])
def test_scene_without_graph_uses_geometries(width):
    scene = scene_by_name("uniform")  # 125 objects, no node graph: root -> one node per geometry id
    accel = st.build(scene, "bvh", hierarchy="model", width=width)
    m = accel.model
    assert m.names[0] == "scene" and len(m.names) == 126 and m.node[0] == -1
    assert sorted(m.node[1:].tolist()) == list(range(125)) and m.group_rows > 0
    o, d = random_rays(scene, 1000, seed=7)
    assert_agree(accel, st.build(scene, "brute"), o, d, rtol=1e-4, what=f"random rays, uniform, width {width}")


def test_mixed_volumes_per_level(figure, oracle, model_bvh):
    o, d = outside_rays(figure, 800, seed=3)
    plain = model_bvh.intersect(o, d, stats=True)[1].nodes
    for opts in ({"volume": ("sphere", "sphere", "aabb")}, {"model_volume": "sphere"},
                 {"model_volume": "obb", "volume": "aabb"}):
        accel = st.build(figure, "bvh", hierarchy="model", **opts)
        assert_agree(accel, oracle, o, d, what=f"rays at the figure, {opts}")
        _, stats = accel.intersect(o, d, stats=True)
        assert stats.nodes.sum() > 0
        levels = accel.info()["fit"]["levels"]
        if "model_volume" not in opts:
            assert [list(lv["kinds"]) for lv in levels[:4]] == [["sphere"], ["sphere"], ["aabb"], ["aabb"]]
        else:  # the model's levels (root, node rows) take model_volume, the SAH subtrees the boxes
            assert levels[0]["kinds"] == {opts["model_volume"]: 1}
            assert set(levels[1]["kinds"]) == {opts["model_volume"]}
            assert set(levels[-1]["kinds"]) == {"aabb"}
    # the same tree walked through its boxes as volumes: the same node visits but where two children's
    # entry distances round into another order
    boxes = st.build(figure, "bvh", hierarchy="model", volume=("aabb",))
    walked = boxes.intersect(o, d, stats=True)[1].nodes
    assert np.mean(walked != plain) < 0.02 and abs(walked.sum() / plain.sum() - 1) < 0.01


def test_flat_volume_sequence_on_the_sah_tree():
    scene = scene_by_name("sphere")
    accel = st.build(scene, "bvh", volume=("sphere", "obb", "aabb"))
    o, d = random_rays(scene, 600, seed=8)
    assert_agree(accel, st.build(scene, "brute"), o, d, rtol=1e-4, what="random rays, per-level volumes")
    assert accel.info()["hierarchy"] == "flat" and accel.model is None


def test_save_load(tmp_path, figure, oracle, model_bvh):
    model_bvh.save(tmp_path / "m.npz")
    again = st.load_structure(tmp_path / "m.npz")
    o, d = outside_rays(figure, 300, seed=4)
    assert_agree(again, oracle, o, d, what="reloaded model tree")
    st.build(figure, "bvh", hierarchy="model", model_volume="sphere").save(tmp_path / "mv.npz")
    with pytest.raises(ValueError, match="model_volume"):
        st.load_structure(tmp_path / "mv.npz")


def test_one_object_and_one_leaf():
    tri = st.Scene([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    accel = st.build(tri, "bvh", hierarchy="model")
    assert accel.intersect([0.2, 0.2, 1.0], [0, 0, -1.0]).prim.tolist() == 0
    assert accel.model.names == ["geometry_0"] and accel.model.row.tolist() == [-1]
    empty = st.build(st.Scene(np.zeros((0, 3)), np.zeros((0, 3), int)), "bvh", hierarchy="model")
    assert empty.intersect([0, 0, 0], [0, 0, 1.0]).prim.tolist() == -1


@pytest.mark.parametrize("opts, name", [
    ({"hierarchy": "tree"}, "hierarchy"), ({"hierarchy": "model", "volume": ("sphere", "cube")}, "volume"),
    ({"volume": []}, "volume"), ({"volume": 3}, "volume"), ({"model_volume": "sphere"}, "model_volume"),
    ({"hierarchy": "model", "model_volume": "cube"}, "model_volume"),
])
def test_bad_options(figure, opts, name):
    with pytest.raises(ValueError, match=name):
        st.build(figure, "bvh", **opts)


def test_point_queries_on_the_model_tree(figure, oracle, model_bvh):
    P = np.random.default_rng(9).uniform(*figure.bounds, (300, 3))
    a, b = model_bvh.closest_point(P), oracle.closest_point(P)
    # float32 trees: the distance within the stored vertices' rounding (1e-7 of the figure's 2 m), and
    # exactly the flat SAH tree's answer (the same stored triangles)
    np.testing.assert_allclose(a.distance, b.distance, rtol=0, atol=1e-6)
    flat = st.build(figure, "bvh").closest_point(P)
    np.testing.assert_array_equal(a.distance, flat.distance)
    np.testing.assert_array_equal(a.prim, flat.prim)
    assert model_bvh.info()["depth"] <= st.bvh._traverse.MAX_DEPTH
