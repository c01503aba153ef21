"""BSP trees and the painter's algorithm: the lecture's 2-D example, drawing orders against true
visibility, the painter against a z-buffer oracle, span filling / frustum / portal culling against full
painting, and robustness cases."""

from __future__ import annotations

import numpy as np
import pytest

import spacetrees as st
from spacetrees.bsp import BSP2D, BSPTree
from spacetrees.painter import paint, zbuffer_render

# ---------------------------------------------------------------------------- helpers


def _soup(n, seed, size=0.35):
    rng = np.random.default_rng(seed)
    c = rng.uniform(0, 1, (n, 1, 3))
    tri = c + rng.normal(scale=size, size=(n, 3, 3))
    return st.Scene(tri.reshape(-1, 3), np.arange(3 * n).reshape(-1, 3))


def _pixel_depths(scene, camera, ids):
    """Distance along the view axis of triangle ``ids[r, c]`` on pixel ``(r, c)``'s ray (inf where -1)."""
    _, d = camera.rays()
    d = d.reshape(camera.height, camera.width, 3)
    d = d / (d @ camera.forward)[..., None]
    tri = scene.vertices[scene.faces]
    hit = ids >= 0
    v = tri[np.where(hit, ids, 0)]
    n = np.cross(v[..., 1, :] - v[..., 0, :], v[..., 2, :] - v[..., 0, :])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("...k,...k", n, v[..., 0, :] - camera.eye) / np.einsum("...k,...k", n, d)
    return np.where(hit, t, np.inf)


def assert_same_visible(scene, camera, got, want, max_fraction=0.02):
    """``got`` and ``want`` (triangle-id images) agree except where polygons meet at a pixel: on the
    outline of a region of ``want`` or where both triangles lie at the same depth there."""
    diff = got != want
    edge = np.zeros_like(diff)
    pad = np.pad(want, 1, mode="edge")
    h, w = want.shape
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            edge |= pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] != want
    dg = _pixel_depths(scene, camera, got)
    dw = _pixel_depths(scene, camera, want)
    tie = np.isclose(dg, dw, rtol=1e-6, atol=0) | (np.isinf(dg) & np.isinf(dw))
    bad = diff & ~edge & ~tie
    assert not bad.any(), f"{bad.sum()} pixels differ away from polygon boundaries (first {np.argwhere(bad)[:5]})"
    assert (diff & ~tie).mean() <= max_fraction, f"{(diff & ~tie).mean():.3%} of the pixels differ"


def _random_cameras(scene, n, seed, size=(48, 40), inside=False):
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    centre = (lo + hi) / 2
    radius = float(np.linalg.norm(hi - lo)) / 2
    cams = []
    while len(cams) < n:
        if inside:
            eye = rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo))
            target = eye + rng.normal(size=3)
        else:
            d = rng.normal(size=3)
            eye = centre + d / np.linalg.norm(d) * radius * rng.uniform(1.3, 2.5)
            target = centre + rng.normal(scale=0.1 * radius, size=3)
        try:
            cams.append(st.Camera(eye, target, (0, 0, 1), float(rng.uniform(35, 70)), *size))
        except ValueError:
            continue
    return cams


_CACHE = {}


def _tree(name, **opts):
    key = (name, tuple(sorted(opts.items())))
    if key not in _CACHE:
        scenes = {
            "cornell": lambda: st.demo_scene("cornell"),
            "building": lambda: st.demo_scene("building", rooms_x=3, rooms_y=2, furniture=2, ball_subdivisions=1),
            "soup": lambda: _soup(60, 3),
            "sphere": lambda: st.demo_scene("sphere", triangles=320),
        }
        scene = scenes[name]()
        _CACHE[key] = BSPTree(scene, **opts)
    return _CACHE[key]


# ---------------------------------------------------------------------------- the lecture's 2-D example
# Line 2 is split by the line of line 3 into 2a (beyond line 3, seen from the viewpoint) and 2b;
# line 1 lies beyond both line 3 and line 2a.
LINES = np.array([
    [[5.0, 3.0], [3.0, 3.0]],   # line 1
    [[4.0, 2.0], [1.0, 2.0]],   # line 2 (crosses the line x = 2 of line 3)
    [[2.0, -1.0], [2.0, 1.0]],  # line 3
])
VIEW = (0.0, 0.0)


def test_lecture_example_with_2_as_root():
    order = [1, 0, 2]  # 2 first: "using line 1 or 2 as root is easy"
    bsp = BSP2D(LINES[order], names=["2", "1", "3"], heuristic="first")
    labels, front, back = bsp.tree()
    assert labels == ("2",)
    assert len(bsp.labels) == 3  # no split
    children = {front[0], back[0]}
    assert children == {("1",), ("3",)}
    # 1 and 3 lie on opposite sides of line 2, the viewpoint on the side of 3
    assert bsp.side("2", LINES[0, 0]) == -bsp.side("2", LINES[2, 0])
    assert bsp.side("2", VIEW) == bsp.side("2", LINES[2, 0])
    assert bsp.back_to_front(VIEW) == ["1", "2", "3"]
    assert bsp.front_to_back(VIEW) == ["3", "2", "1"]


def test_lecture_example_with_3_as_root_splits_line_2():
    order = [2, 1, 0]  # 3 first: "using line 3 for the root requires a split"
    bsp = BSP2D(LINES[order], names=["3", "2", "1"], heuristic="first")
    assert sorted(bsp.labels) == ["1", "2a", "2b", "3"]
    info = bsp.layout.params
    assert int(info[5]) == 1  # one split
    labels, front, back = bsp.tree()
    assert labels == ("3",)
    near, far = (front, back) if bsp.side("3", VIEW) > 0 else (back, front)
    assert near == (("2b",), None, None)
    # the far side holds 2a with line 1 beyond it
    assert far[0] == ("2a",)
    beyond = far[2] if bsp.side("2a", VIEW) > 0 else far[1]
    assert beyond == (("1",), None, None)
    # slide 22: far side of 3 (far side of 2a: line 1; then 2a), then 3, then the near side (2b)
    assert bsp.back_to_front(VIEW) == ["1", "2a", "3", "2b"]
    assert bsp.front_to_back(VIEW) == ["2b", "3", "2a", "1"]
    # 2a is the part beyond line 3
    ends = bsp.fragment_ends[bsp.labels.index("2a")]
    assert np.all(ends[:, 0] >= 2.0 - 1e-12)


def test_2d_heuristics_and_validation():
    rng = np.random.default_rng(0)
    seg = rng.uniform(0, 10, (40, 2, 2))
    for h in ("first", "random", "fewest_splits", "balanced", "mix"):
        bsp = BSP2D(seg, heuristic=h)
        # every original segment is covered by its fragments
        assert set(bsp.fragment_segment.tolist()) == set(range(40))
        assert len(bsp.back_to_front((5.0, 5.0))) == len(bsp.labels)
    with pytest.raises(ValueError, match="heuristic"):
        BSP2D(seg, heuristic="best")
    with pytest.raises(ValueError, match="segments"):
        BSP2D(np.zeros((3, 3)))


# ---------------------------------------------------------------------------- drawing orders


def _occlusion_pairs(tree, eye, seed):
    """(i, j) pairs of fragments where i hides part of j from ``eye`` (sample points of j)."""
    L = tree.layout
    tris, owner = [], []
    for f in range(tree.n_fragments):
        p = tree.fragment(f)
        for q in range(1, len(p) - 1):
            tris.append([p[0], p[q], p[q + 1]])
            owner.append(f)
    tris = np.array(tris)
    owner = np.array(owner)
    fs = st.Scene(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))
    oracle = st.build(fs, "brute", dtype="float64")
    rng = np.random.default_rng(seed)
    bary = rng.dirichlet([2, 2, 2], size=4)
    targets = np.einsum("sk,tkd->tsd", bary, tris).reshape(-1, 3)
    tgt_owner = np.repeat(owner, len(bary))
    d = targets - eye
    hits = oracle.intersect_all(np.broadcast_to(eye, d.shape), d, 0.0, 1 - 1e-7)
    i = owner[hits.prim]
    j = tgt_owner[hits.ray]
    keep = i != j
    assert len(L.frag_src) == tree.n_fragments
    return np.unique(np.stack([i[keep], j[keep]], 1), axis=0)


@pytest.mark.parametrize("name", ["soup", "sphere"])
def test_orders_respect_true_visibility(name):
    tree = _tree(name, heuristic="random")
    rng = np.random.default_rng(1)
    lo, hi = tree.scene.bounds
    for k in range(4):
        eye = rng.uniform(lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo))
        btf = tree.back_to_front(eye)
        ftb = tree.front_to_back(eye)
        assert sorted(btf.tolist()) == list(range(tree.n_fragments))
        np.testing.assert_array_equal(ftb, btf[::-1])
        pos = np.empty(tree.n_fragments, np.int64)
        pos[btf] = np.arange(len(btf))
        pairs = _occlusion_pairs(tree, eye, k)
        if len(pairs):
            # an occluder is drawn after what it hides
            wrong = pos[pairs[:, 0]] < pos[pairs[:, 1]]
            assert not wrong.any(), f"{wrong.sum()} of {len(pairs)} occluding pairs drawn in the wrong order"


def test_culled_order_keeps_front_faces_only():
    tree = _tree("cornell")
    eye = np.array([0.0, -0.9, 0.1])
    order = tree.back_to_front(eye, cull=True)
    tris = tree.scene.vertices[tree.scene.faces]
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    facing = np.einsum("ij,ij->i", n, eye - tris[:, 0]) > 0
    assert set(tree.triangles_of(order).tolist()) == set(np.flatnonzero(facing).tolist())


# ---------------------------------------------------------------------------- the painter


@pytest.mark.parametrize("name,cull", [("cornell", True), ("soup", False), ("building", True)])
def test_painter_equals_zbuffer(name, cull):
    tree = _tree(name)
    scene = tree.scene
    inside = name in ("cornell", "building")
    cams = _random_cameras(scene, 3, seed=2, inside=inside)
    if hasattr(scene, "default_view"):
        cams.append(st.Camera.default_for(scene, 48, 40))
    for cam in cams:
        p = paint(tree, cam, cull=cull, full=True)
        _, zids, _ = zbuffer_render(scene, cam, cull=cull, dtype=np.float32)
        assert_same_visible(scene, cam, p.ids, zids)
        assert p.image.shape == (cam.height, cam.width, 3) and p.image.dtype == np.uint8
        assert np.all((p.ids >= 0) == p.image.any(axis=2) | (p.ids >= 0))
        if cull:
            assert p.stats["backface_culled"] > 0


def test_painter_ids_match_ray_casting():
    tree = _tree("soup")
    accel = st.build(tree.scene, "bsp")
    for cam in _random_cameras(tree.scene, 2, seed=5):
        ids = paint(tree, cam, cull=False, full=True).ids
        o, d = cam.rays()
        hit = accel.intersect(o, d).prim.reshape(ids.shape)
        assert_same_visible(tree.scene, cam, ids, hit)


@pytest.mark.parametrize("name", ["cornell", "building", "soup"])
def test_spans_and_frustum_draw_the_same_image(name):
    tree = _tree(name)
    cull = name != "soup"
    for cam in _random_cameras(tree.scene, 3, seed=7, inside=name != "soup"):
        full = paint(tree, cam, cull=cull, full=True)
        spans = paint(tree, cam, order="front_to_back", cull=cull, full=True)
        frus = paint(tree, cam, cull=cull, frustum=True, full=True)
        both = paint(tree, cam, order="front_to_back", cull=cull, frustum=True, full=True)
        for other in (spans, frus, both):
            np.testing.assert_array_equal(other.ids, full.ids)
            np.testing.assert_array_equal(other.image, full.image)
        assert spans.stats["polygons_visited"] <= full.stats["polygons_visited"]
        assert frus.stats["nodes_visited"] <= full.stats["nodes_visited"] == full.stats["nodes_total"]
        s = spans.stats
        assert s["drawn"] + s["hidden"] + s["backface_culled"] == s["polygons_visited"]


def test_portals_draw_the_same_image_with_less_work():
    tree = _tree("building")
    scene = tree.scene
    saved = []
    cams = [st.Camera.default_for(scene, 64, 48)]
    rng = np.random.default_rng(3)
    path = scene.camera_path
    for k in range(4):
        a, b = path[k % len(path)], path[(k + 1) % len(path)]
        eye = a + rng.uniform(-0.8, 0.8, 3) * [1, 1, 0.3]
        cams.append(st.Camera(eye, b + rng.normal(scale=0.5, size=3), (0, 0, 1), 70.0, 64, 48))
    for cam in cams:
        full = paint(tree, cam, full=True)
        port = paint(tree, cam, portals=True, full=True)
        np.testing.assert_array_equal(port.ids, full.ids)
        s = port.stats
        assert not s["fallback"] and 1 <= s["cells_visible"] <= s["cells_total"] == 6
        saved.append(s["drawn"] < full.stats["drawn"])
        assert s["nodes_visited"] <= full.stats["nodes_visited"]
    assert any(saved)
    # given cells and portals work too, and an eye outside every cell falls back to the frustum
    cam = st.Camera((-5.0, -5.0, 1.5), (2.0, 2.0, 1.0), (0, 0, 1), 60.0, 48, 40)
    out = paint(tree, cam, portals=scene.cells, full=True)
    assert out.stats["fallback"]
    np.testing.assert_array_equal(out.ids, paint(tree, cam, full=True).ids)


# ---------------------------------------------------------------------------- robustness


def _quad(x0, y0, x1, y1, z):
    v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)
    return v[[0, 1, 2]], v[[0, 2, 3]]


def _robust_scenes():
    rng = np.random.default_rng(11)
    out = {}
    # coplanar overlapping triangles, and polygons lying exactly in other polygons' planes
    tris = []
    for k in range(12):
        x, y = rng.uniform(0, 1, 2)
        tris += list(_quad(x, y, x + 0.5, y + 0.4, 0.0))  # all coplanar (z = 0), overlapping
        tris += list(_quad(x, 0, x + 0.3, 0.6, 0.25 * (k % 3)))  # exactly in shared planes
    out["coplanar"] = np.array(tris)
    # T-junctions: a big quad next to two small ones, plus a wall through them
    t = list(_quad(0, 0, 1, 1, 0)) + list(_quad(1, 0, 2, 0.5, 0)) + list(_quad(1, 0.5, 2, 1, 0))
    t += [np.array([[0.5, -0.5, -0.5], [0.5, 1.5, -0.5], [0.5, 0.5, 1.0]])]
    out["tjunction"] = np.array(t)
    # slivers: long, very thin triangles crossing each other
    s = []
    for k in range(20):
        a = rng.uniform(0, 1, 3)
        b = rng.uniform(0, 1, 3)
        s.append([a, b, a + 1e-6 * rng.normal(size=3) + (b - a) * 0.5])
    s += [np.array([[0, 0, 0.5], [1, 0, 0.5], [0, 1, 0.5]])]
    out["slivers"] = np.array(s)
    # exact duplicates (and reversed duplicates)
    base = _soup(15, 4).vertices.reshape(-1, 3, 3)
    out["duplicates"] = np.concatenate([base, base, base[:, ::-1]])
    return out


@pytest.mark.parametrize("case", ["coplanar", "tjunction", "slivers", "duplicates"])
def test_robust_inputs(case):
    tris = _robust_scenes()[case]
    scene = st.Scene(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))
    for heuristic in ("first", "fewest_splits", "balanced"):
        tree = BSPTree(scene, heuristic=heuristic, dtype="float64")
        info = tree.info()
        assert info["depth"] <= info["polygons_in"] and info["fragments"] >= info["polygons_in"] - 1
        for cam in _random_cameras(scene, 2, seed=13):
            p = paint(tree, cam, cull=False, full=True)
            _, zids, _ = zbuffer_render(scene, cam, cull=False)
            assert_same_visible(scene, cam, p.ids, zids, max_fraction=0.05)
            np.testing.assert_array_equal(paint(tree, cam, order="front_to_back", cull=False, full=True).ids, p.ids)
    # and the ray structure agrees with brute force
    accel = st.build(scene, "bsp")  # float32: the kernels the other tests compile already
    brute = st.build(scene, "brute", dtype="float32")
    o = np.random.default_rng(2).uniform(-0.5, 1.5, (300, 3))
    d = np.random.default_rng(3).normal(size=(300, 3))
    np.testing.assert_array_equal(accel.intersect(o, d).t, brute.intersect(o, d).t)
    np.testing.assert_array_equal(accel.count(o, d), brute.count(o, d))


def test_viewpoint_exactly_on_a_plane():
    tree = _tree("cornell")
    # the tall block's face x = -0.1 and the room's floor plane z = -1 contain these eyes
    for eye, target in [((-0.1, -0.9, 0.2), (0.3, 0.5, -0.3)), ((0.3, -0.5, -1.0), (0.0, 0.5, -0.5))]:
        cam = st.Camera(eye, target, (0, 0, 1), 70.0, 48, 40)
        for cull in (True, False):
            p = paint(tree, cam, cull=cull, full=True)
            _, zids, _ = zbuffer_render(tree.scene, cam, cull=cull, dtype=np.float32)
            assert_same_visible(tree.scene, cam, p.ids, zids)
        order = tree.back_to_front(np.array(eye))
        assert sorted(order.tolist()) == list(range(tree.n_fragments))


def test_empty_scene():
    scene = st.Scene(np.zeros((0, 3)), np.zeros((0, 3), int))
    tree = BSPTree(scene)
    assert tree.info()["nodes"] == 0 and tree.n_fragments == 0
    assert tree.back_to_front((0, 0, 1)).shape == (0,)
    cam = st.Camera((0, -3, 0), (0, 0, 0), (0, 0, 1), 45.0, 16, 12)
    for order in ("back_to_front", "front_to_back"):
        p = paint(tree, cam, order=order, frustum=True, full=True)
        assert not p.image.any() and np.all(p.ids == -1)


# ---------------------------------------------------------------------------- the tree itself


def test_heuristics_info_and_options():
    scene = st.demo_scene("building", rooms_x=2, rooms_y=2, furniture=1, ball_subdivisions=0)
    frags = {}
    for h in ("first", "random", "fewest_splits", "balanced", "mix"):
        tree = BSPTree(scene, heuristic=h, candidates=8)
        info = tree.info()
        for key in ("polygons_in", "fragments", "splits", "depth", "balance", "nodes", "dropped"):
            assert key in info
        assert info["fragments"] == info["polygons_in"] + info["splits"] - info["dropped"]
        assert 0 <= info["balance"] <= 1
        frags[h] = info["fragments"]
    assert frags["fewest_splits"] <= frags["random"]
    with pytest.raises(ValueError, match="heuristic"):
        BSPTree(scene, heuristic="smart")
    with pytest.raises(ValueError, match="unknown option"):
        BSPTree(scene, splits=3)
    with pytest.raises(ValueError, match="max_fragments"):
        BSPTree(_soup(300, 1, size=0.5), heuristic="first", max_fragments=400)
    with pytest.raises(TypeError, match="camera"):
        paint(BSPTree(scene), "camera")
    with pytest.raises(ValueError, match="order"):
        paint(BSPTree(scene), st.Camera.default_for(scene, 8, 8), order="sideways")


def test_area_candidates_try_large_polygons_first():
    # a 100 x 100 floor (two triangles, merged into one quad) under a soup of small triangles
    soup = _soup(60, 5, size=0.2)
    v = np.concatenate([soup.vertices + [0.0, 0.0, 1.0],
                        [[-50.0, -50.0, 0.0], [50.0, -50.0, 0.0], [50.0, 50.0, 0.0], [-50.0, 50.0, 0.0]]])
    n = len(soup.vertices)
    f = np.concatenate([soup.faces, [[n, n + 1, n + 2], [n, n + 2, n + 3]]])
    scene = st.Scene(v, f)
    # drawn by area only, the floor (99.9% of the area) is the root's splitter
    tree = BSPTree(scene, heuristic="fewest_splits", candidates=0, area_candidates=1, dtype="float64")
    assert np.allclose(np.abs(tree.layout.planes[0]), [0, 0, 1, 0], atol=1e-9)
    for opts in ({}, {"candidates": 0, "area_candidates": 4}, {"area_candidates": 0}):
        tree = BSPTree(scene, heuristic="fewest_splits", **opts)
        info = tree.info()
        assert info["fragments"] == info["polygons_in"] + info["splits"] - info["dropped"]
        again = BSPTree(scene, heuristic="fewest_splits", **opts)
        assert np.array_equal(tree.layout.planes, again.layout.planes)  # seeded: the same tree
        eye = np.array([0.3, -2.0, 2.5])
        order = tree.back_to_front(eye)
        assert sorted(order.tolist()) == list(range(tree.n_fragments))
    with pytest.raises(ValueError, match="area_candidates"):
        BSPTree(scene, candidates=0, area_candidates=0)
    with pytest.raises(ValueError, match="area_candidates"):
        BSPTree(scene, area_candidates=-1)


def test_save_load_paints_the_same(tmp_path):
    tree = _tree("building")
    path = tmp_path / "bsp.npz"
    tree.save(path)
    back = st.load_structure(path)
    cam = st.Camera.default_for(tree.scene, 40, 30)
    np.testing.assert_array_equal(paint(back, cam, full=True).ids, paint(tree, cam, full=True).ids)
    assert back.info()["fragments"] == tree.info()["fragments"]


def test_building_is_a_demo_scene():
    assert "building" in st.demo_scenes()
    s = st.demo_scene("building", rooms_x=2, rooms_y=1)
    assert s.cells.boxes.shape == (2, 6) and s.cells.portal_cells.shape == (1, 2)
    with pytest.raises(ValueError, match="door"):
        st.demo_scene("building", door=10.0)


def test_cli_paint_and_flythrough(tmp_path, capsys):
    from PIL import Image

    from spacetrees.cli import main

    out = tmp_path / "c.png"
    assert main(["paint", "cornell", "-o", str(out), "--size", "32x24", "--order", "front_to_back"]) == 0
    assert Image.open(out).size == (32, 24)
    gif = tmp_path / "f.gif"
    args = ["flythrough", "building", "-o", str(gif), "--frames", "3", "--size", "32x24", "--portals"]
    assert main(args) == 0
    assert Image.open(gif).n_frames == 3
    text = capsys.readouterr().out
    assert "build" in text and "ms/frame" in text
    assert main(["flythrough", "cornell", "-o", str(tmp_path / "x.avi"), "--frames", "2"]) == 2


# ---------------------------------------------------------------------------- merging coplanar triangles


def _grid_scene(nx, ny, z=0.0, mask=None):
    """Unit squares ``[i, i+1] x [j, j+1]`` (two triangles each, shared vertices) where ``mask[i, j]``."""
    mask = np.ones((nx, ny), bool) if mask is None else mask
    vid = lambda i, j: i * (ny + 1) + j  # noqa: E731
    verts = np.array([[i, j, z] for i in range(nx + 1) for j in range(ny + 1)], float)
    faces = []
    for i in range(nx):
        for j in range(ny):
            if mask[i, j]:
                faces += [[vid(i, j), vid(i + 1, j), vid(i + 1, j + 1)], [vid(i, j), vid(i + 1, j + 1), vid(i, j + 1)]]
    return verts, np.array(faces)


def _check_polygons(tree):
    """Every input polygon is convex, planar and exactly the union of its triangles (by area)."""
    from spacetrees.bsp._merge import merge_polygons

    L = tree.layout
    verts = L.tris.astype(np.float64).reshape(-1, 3)
    pv, pvo, pto, ptr = merge_polygons(verts, tree.scene.geom[L.prim_ids], float(L.params[0]))
    np.testing.assert_array_equal(pto, L.poly_toff)
    np.testing.assert_array_equal(ptr, L.poly_tris)
    tri = L.tris.astype(np.float64).reshape(-1, 3, 3)
    tri_area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    for p in range(len(pvo) - 1):
        poly = pv[pvo[p]:pvo[p + 1]]
        rows = ptr[pto[p]:pto[p + 1]]
        assert len(poly) == len(rows) + 2  # every triangle vertex on the boundary
        n = np.cross(tri[rows[0], 1] - tri[rows[0], 0], tri[rows[0], 2] - tri[rows[0], 0])
        n /= np.linalg.norm(n)
        assert np.all(np.abs((poly - poly[0]) @ n) <= 0.5 * L.params[0] + 1e-12)  # planar within eps/2
        e = np.roll(poly, -1, axis=0) - poly
        turn = np.cross(e, np.roll(e, -1, axis=0)) @ n
        assert np.all(turn >= -1e-12), "merged polygon is not convex"
        area = 0.5 * abs(np.sum(np.cross(poly, np.roll(poly, -1, axis=0)) @ n))
        assert np.isclose(area, tri_area[rows].sum(), rtol=1e-9)
        np.testing.assert_array_equal(np.unique(tri[rows].reshape(-1, 3), axis=0), np.unique(poly, axis=0))
    return pvo, pto


def test_merge_l_shape_into_convex_pieces():
    # an L of three unit squares: not convex, so at least two pieces; a 2x1 rectangle and a square
    mask = np.array([[True, True], [True, False]])
    v, f = _grid_scene(2, 2, mask=mask)
    tree = BSPTree(st.Scene(v, f), heuristic="first")
    info = tree.info()
    assert info["triangles_in"] == 6 and info["polygons_in"] == 2 and info["merged_polygons"] == 2
    pvo, pto = _check_polygons(tree)
    assert sorted(np.diff(pto).tolist()) == [2, 4]
    # the whole L lies in one plane: no splits, and the fragments are the two polygons
    assert info["splits"] == 0 and info["fragments"] == 2 and info["nodes"] == 1
    off = BSPTree(st.Scene(v, f), heuristic="first", merge_coplanar=False).info()
    assert off["polygons_in"] == off["triangles_in"] == 6 and off["merged_polygons"] == 0


def test_merge_t_junctions_and_objects():
    # a big square next to two half squares: the big one's edge x = 1 has a T-junction at (1, 0.5),
    # so no edge is shared across it; the two halves share an edge and merge into one square
    t = list(_quad(0, 0, 1, 1, 0)) + list(_quad(1, 0, 2, 0.5, 0)) + list(_quad(1, 0.5, 2, 1, 0))
    verts = np.array(t).reshape(-1, 3)
    scene = st.Scene(verts, np.arange(len(verts)).reshape(-1, 3))  # unshared vertices: welded by position
    tree = BSPTree(scene, heuristic="first")
    pvo, pto = _check_polygons(tree)
    assert sorted(np.diff(pto).tolist()) == [2, 4]
    # two objects in the same plane are never merged
    v, f = _grid_scene(2, 1)
    assert BSPTree(st.Scene(v, f)).info()["polygons_in"] == 1
    two = st.Scene(v, f, geom=np.array([0, 0, 1, 1]), names=["a", "b"])
    assert BSPTree(two).info()["polygons_in"] == 2


@pytest.mark.parametrize("name", ["cornell", "building"])
def test_merged_paints_like_unmerged_and_zbuffer(name):
    merged = _tree(name)
    plain = _tree(name, merge_coplanar=False)
    mi, pi = merged.info(), plain.info()
    assert mi["merged_polygons"] > 0 and mi["polygons_in"] < pi["polygons_in"] == mi["triangles_in"]
    assert mi["fragments"] < pi["fragments"]
    _check_polygons(merged)
    scene = merged.scene
    for cam in _random_cameras(scene, 3, seed=21, inside=True) + [st.Camera.default_for(scene, 48, 40)]:
        a = paint(merged, cam, full=True)
        b = paint(plain, cam, full=True)
        _, zids, _ = zbuffer_render(scene, cam, dtype=np.float32)
        assert_same_visible(scene, cam, a.ids, zids)
        assert_same_visible(scene, cam, a.ids, b.ids, max_fraction=0.005)
        spans = paint(merged, cam, order="front_to_back", full=True)
        np.testing.assert_array_equal(spans.ids, a.ids)


def test_merged_id_image_gives_every_original_triangle():
    # a 6 x 6 grid of squares seen from above: merged into a few polygons of many triangles, the id
    # image still shows all 72 triangles, each where the z-buffer puts it
    v, f = _grid_scene(6, 6)
    scene = st.Scene(v, f)
    tree = BSPTree(scene)
    info = tree.info()
    assert info["polygons_in"] < 20 and info["merged_polygons"] == info["polygons_in"]
    _check_polygons(tree)
    cam = st.Camera((3.0, 3.0, 9.0), (3.0, 3.0, 0.0), (0, 1, 0), 50.0, 96, 96)
    p = paint(tree, cam, cull=True, full=True)
    _, zids, _ = zbuffer_render(scene, cam, dtype=np.float32)
    assert_same_visible(scene, cam, p.ids, zids, max_fraction=0.0)
    assert set(np.unique(p.ids[p.ids >= 0]).tolist()) == set(range(72))
    # rays hit the original triangles
    accel = st.build(scene, "bsp")
    o, d = cam.rays()
    assert_same_visible(scene, cam, accel.intersect(o, d).prim.reshape(p.ids.shape), p.ids, max_fraction=0.0)
    with pytest.raises(ValueError, match="merge_coplanar"):
        BSPTree(scene, merge_coplanar="yes")


def test_lookahead_never_adds_fragments_and_paints_right():
    # every fragment a candidate everywhere (candidates >= any subset): the rollout starts from the
    # plain choice's subtree, so it can only remove fragments
    scene = _soup(40, 7, size=0.5)
    plain = BSPTree(scene, heuristic="fewest_splits", candidates=400, lookahead=0, dtype="float64")
    look = BSPTree(scene, heuristic="fewest_splits", candidates=400, lookahead=48, dtype="float64")
    some = BSPTree(scene, heuristic="fewest_splits", candidates=400, lookahead=48, lookahead_candidates=2,
                   dtype="float64")
    fp, fl, fs = plain.info()["fragments"], look.info()["fragments"], some.info()["fragments"]
    assert fl <= fp and fs <= fp
    assert look.info()["options"]["lookahead"] == 48
    for cam in _random_cameras(scene, 2, seed=3, inside=False):
        _, zids, _ = zbuffer_render(scene, cam, cull=False, dtype=np.float32)
        for tree in (look, some):
            info = tree.info()
            assert info["fragments"] == info["polygons_in"] + info["splits"] - info["dropped"]
            assert_same_visible(scene, cam, paint(tree, cam, cull=False, full=True).ids, zids)
    # the default (sampled candidates above 48 fragments) on a larger scene: a valid, seeded tree
    big = _soup(150, 2, size=0.4)
    a = BSPTree(big, heuristic="fewest_splits")
    b = BSPTree(big, heuristic="fewest_splits")
    assert np.array_equal(a.layout.planes, b.layout.planes)
    assert sorted(a.back_to_front(np.array([0.1, -3.0, 2.0])).tolist()) == list(range(a.n_fragments))
    with pytest.raises(ValueError, match="lookahead"):
        BSPTree(big, lookahead=-1)
