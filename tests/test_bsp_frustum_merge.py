"""``spacetrees.bsp.clip_to_frustum``: a BSP tree clipped to the view frustum by merging it with the
frustum's own tree paints the same image as the whole tree and as the painter's box culling, and keeps
exactly the fragments that meet the frustum."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from spacetrees.bsp import BSPTree, clip_to_frustum
from spacetrees.bsp._frustum_merge import _clip, frustum_planes
from spacetrees.painter import paint

_TREES = {}


def _tree(name):
    if name not in _TREES:
        scenes = {
            "building": lambda: st.demo_scene("building", rooms_x=3, rooms_y=2, furniture=2, ball_subdivisions=1),
            "stadium": lambda: st.demo_scene("stadium", triangles=3000),
        }
        _TREES[name] = BSPTree(scenes[name]())
    return _TREES[name]


def _cameras(scene, size=(48, 40)):
    """The default view, views from inside along the camera path (building), and random ones."""
    cams = [st.Camera.default_for(scene, *size)]
    path = scene.camera_path
    if path is not None:
        for k in range(0, len(path) - 1, max(1, (len(path) - 1) // 3)):
            cams.append(st.Camera(path[k], path[k + 1], (0, 0, 1), 70.0, *size))
    rng = np.random.default_rng(5)
    lo, hi = scene.bounds
    while len(cams) < 7:
        eye = rng.uniform(lo, hi)
        try:
            cams.append(st.Camera(eye, eye + rng.normal(size=3), (0, 0, 1), float(rng.uniform(30, 80)), *size))
        except ValueError:
            continue
    return cams


def _meets_frustum(tree, planes, eps):
    """Brute force: the fragments of ``tree`` that meet the convex set of ``planes``."""
    L = tree.layout
    return {f for f in range(len(L.frag_src))
            if _clip(L.frag_verts[L.frag_off[f]:L.frag_off[f + 1]], planes, eps)[0] is not None}


@pytest.mark.parametrize("name", ["building", "stadium"])
def test_merged_tree_paints_the_same_image(name):
    tree = _tree(name)
    for cam in _cameras(tree.scene):
        clipped, s = clip_to_frustum(tree, cam)
        full = paint(tree, cam, full=True)
        box = paint(tree, cam, frustum=True, full=True)
        merged = paint(clipped, cam, full=True)
        np.testing.assert_array_equal(merged.ids, full.ids)
        np.testing.assert_array_equal(merged.image, full.image)
        np.testing.assert_array_equal(box.ids, full.ids)
        # every kept node is drawn through, no culling test left
        assert merged.stats["nodes_visited"] == merged.stats["nodes_total"] == s["nodes_kept"]
        assert s["nodes_kept"] <= s["nodes_visited"] <= s["nodes_total"] == len(tree.layout.planes)
        assert merged.stats["polygons_total"] == s["fragments_kept"] <= s["fragments_tested"] <= s["fragments_total"]
        assert merged.stats["drawn"] == box.stats["drawn"] == full.stats["drawn"]
        # the exact merge never keeps more polygons than the box test visits
        assert s["fragments_kept"] <= box.stats["polygons_visited"]


@pytest.mark.parametrize("name", ["building", "stadium"])
def test_keeps_exactly_the_fragments_in_the_frustum(name):
    tree = _tree(name)
    L = tree.layout
    eps = float(L.params[0])
    for cam in _cameras(tree.scene):
        clipped, s = clip_to_frustum(tree, cam)
        kept = set(s["source_fragment"].tolist())
        assert len(kept) == len(s["source_fragment"])
        # the same clip over every fragment, without the tree: the merge cut no subtree that meets the frustum
        assert kept == _meets_frustum(tree, frustum_planes(cam), eps)
        # every fragment really in the (unwidened) frustum is kept
        assert _meets_frustum(tree, cam.frustum_planes(), -eps) <= kept
        # the kept fragments are clipped to the (widened) frustum and keep their polygons
        planes = frustum_planes(cam)
        C = clipped.layout
        if len(C.frag_verts):
            assert np.all(C.frag_verts @ planes[:, :3].T + planes[:, 3] >= -10 * eps)
        np.testing.assert_array_equal(C.frag_src, L.frag_src[s["source_fragment"]])
        np.testing.assert_array_equal(clipped.fragment_triangles, tree.fragment_triangles[s["source_fragment"]])


def test_looking_away_and_errors():
    tree = _tree("stadium")
    lo, hi = tree.scene.bounds
    eye = hi + (hi - lo)
    cam = st.Camera(eye, eye + (hi - lo), (0, 0, 1), 40.0, 32, 24)
    clipped, s = clip_to_frustum(tree, cam)
    assert s["nodes_kept"] == 0 and clipped.n_fragments == 0 and s["nodes_visited"] <= 1
    p = paint(clipped, cam, full=True)
    assert not p.image.any() and np.all(p.ids == -1)
    with pytest.raises(TypeError, match="tree"):
        clip_to_frustum(tree.scene, cam)
    with pytest.raises(TypeError, match="camera"):
        clip_to_frustum(tree, "camera")


def test_cli_paint_merge_frustum(tmp_path, capsys):
    from PIL import Image

    from spacetrees.cli import main

    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert main(["paint", "cornell", "-o", str(a), "--size", "32x24", "--merge-frustum"]) == 0
    assert "merged with the frustum's tree" in capsys.readouterr().out
    assert main(["paint", "cornell", "-o", str(b), "--size", "32x24"]) == 0
    np.testing.assert_array_equal(np.asarray(Image.open(a)), np.asarray(Image.open(b)))
