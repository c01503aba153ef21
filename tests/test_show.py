"""Pictures of the structures (``spacetrees show``): every structure's picture and heat maps at the
expected size and not blank, the outlines inside the structure's bounds, the heat map equal to the
work counters, and the 2-D quadtree checked against brute force and the k-d tree and grid."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

import spacetrees as st
from spacetrees.cli import main
from spacetrees.planar import QuadTree, heatmap, picture, structure_lines, teaching_scene
from spacetrees.show import heatmap_picture, outline, shade, structure_picture

from conftest import mesh_path

W, H = 64, 48
RAY_STRUCTURES = [s for s in st.structures() if s != "brute"]


@pytest.fixture(scope="session")
def small_stadium():
    return st.demo_scene("stadium", triangles=1500)


@pytest.fixture(scope="session")
def shown(small_stadium):
    cam = st.Camera.default_for(small_stadium, W, H)
    return cam, {s: st.build(small_stadium, s) for s in RAY_STRUCTURES}


def _nonblank(image):
    image = np.asarray(image)
    return image.ndim == 3 and float(image.astype(float).std()) > 5.0


@pytest.mark.parametrize("structure", RAY_STRUCTURES)
def test_structure_picture_and_heatmaps(shown, structure):
    cam, built = shown
    accel = built[structure]
    img = structure_picture(accel, cam)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8 and _nonblank(img)
    plain = (np.repeat(shade(accel, cam)[..., None], 3, axis=2) * 255).astype(np.uint8)
    assert np.abs(img.astype(int) - plain).sum() > 0  # lines and legend drawn over the mesh
    segs, level, label = outline(accel)
    assert segs.ndim == 3 and segs.shape[1:] == (2, 3) and len(segs) == len(level) and label
    lo, hi = accel.scene.bounds
    pad = 1.01 * np.max(hi - lo)  # octree cubes and grids reach a little beyond the scene
    assert np.all(segs >= lo - pad) and np.all(segs <= hi + pad)
    o, d = cam.rays()
    _, stats = accel.intersect(o, d, stats=True)
    counter = ("nodes", "tests")[RAY_STRUCTURES.index(structure) % 2]  # each counter on half the structures
    image, values = heatmap_picture(accel, cam, counter)
    assert image.shape == (H, W, 3) and _nonblank(image)
    assert np.array_equal(values, getattr(stats, counter).reshape(H, W))


def test_outlines_follow_the_layouts(shown, small_stadium):
    _, built = shown
    segs, level, _ = outline(built["bvh"], max_level=0)
    assert len(segs) == 12 and np.all(level == 0)  # the root box only
    lo, hi = small_stadium.bounds
    assert np.allclose(segs.reshape(-1, 3).min(0), lo, rtol=1e-5, atol=1e-4)
    segs, level, _ = outline(built["kdtree"], max_level=2)
    assert len(segs) <= 4 * 7 and set(level.tolist()) <= {0, 1, 2}  # split rectangles of the first 3 levels
    axis0 = segs[level == 0].reshape(-1, 3)
    assert (np.ptp(axis0, axis=0) == 0).sum() == 1  # the root split is one axis-aligned rectangle
    segs, level, _ = outline(built["bsp"], max_level=3)
    assert len(segs) and level.max() <= 3
    with pytest.raises(ValueError, match="counter"):
        heatmap_picture(built["bvh"], st.Camera.default_for(small_stadium, 8, 6), "bogus")


def test_show_command(tmp_path):
    out = tmp_path / "o.png"
    assert main(["show", "cornell", "--structure", "octree", "-o", str(out), "--size", f"{W}x{H}"]) == 0
    assert Image.open(out).size == (W, H) and _nonblank(Image.open(out).convert("RGB"))
    assert main(["show", "cornell", "--heatmap", "tests", "-o", str(out), "--size", f"{W}x{H}"]) == 0
    assert Image.open(out).size == (W, H)
    for s in ("quadtree", "kdtree", "bsp"):
        assert main(["show", "planar", "--structure", s, "-o", str(out), "--size", f"{W}x{H}"]) == 0
        assert Image.open(out).size == (W, H) and _nonblank(Image.open(out).convert("RGB"))
    assert main(["show", "planar", "--heatmap", "nodes", "-o", str(out), "--size", f"{W}x{H}"]) == 0
    assert main(["show", "planar", "--structure", "octree", "-o", str(out)]) == 2
    assert main(["show", "cornell", "--structure", "nope", "-o", str(out)]) == 2


def test_bunny_picture():
    scene = st.load(mesh_path("bunny.obj"))
    accel = st.build(scene, "bvh")
    img = structure_picture(accel, st.Camera.default_for(scene, W, H))
    assert img.shape == (H, W, 3) and _nonblank(img)


# ----------------------------------------------------------------------------------------- planar


def _seg_meets_box(a, b, lo, hi):
    """Independent oracle: an endpoint inside, or a crossing of one of the box's four edges."""
    def inside(p):
        return lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1]

    def orient(p, q, r):
        return np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    def on(p, q, r):
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(p[1], q[1])

    def cross(p1, p2, p3, p4):
        d1, d2, d3, d4 = orient(p3, p4, p1), orient(p3, p4, p2), orient(p1, p2, p3), orient(p1, p2, p4)
        if d1 * d2 < 0 and d3 * d4 < 0:
            return True
        return ((d1 == 0 and on(p3, p4, p1)) or (d2 == 0 and on(p3, p4, p2)) or (d3 == 0 and on(p1, p2, p3))
                or (d4 == 0 and on(p1, p2, p4)))

    if inside(a) or inside(b):
        return True
    c = [(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])]
    return any(cross(a, b, c[i], c[(i + 1) % 4]) for i in range(4))


def test_quadtree_nearest_against_brute_kdtree_and_grid():
    from spacetrees.neighbors import KDTree, PointGrid

    pts, _ = teaching_scene(points=500, seed=2)
    pts = np.concatenate([pts, pts[:20]])  # duplicates: ties go to the smaller index
    q = np.random.default_rng(4).uniform(-0.3, 1.3, (400, 2))
    q[:20] = pts[:20]
    tree = QuadTree(pts, leaf_size=3)
    d, i, counters = tree.nearest(q, stats=True)
    full = np.linalg.norm(q[:, None] - pts[None], axis=2)
    assert np.allclose(d, full.min(1), rtol=0, atol=1e-12) and np.array_equal(i, full.argmin(1))
    kd_d, kd_i = KDTree(pts).query(q)
    grid_d, _ = PointGrid(pts).query(q)
    assert np.allclose(d, kd_d, atol=1e-12) and np.allclose(d, grid_d, atol=1e-12)
    assert np.all(pts[i] == pts[kd_i])
    assert counters[:, 0].mean() < len(tree.nodes) and counters[:, 1].mean() < len(pts) / 4
    lo, hi = np.array([0.2, 0.1]), np.array([0.7, 0.5])
    inside = np.flatnonzero(np.all((pts >= lo) & (pts <= hi), axis=1))
    assert np.array_equal(tree.in_box(lo, hi), inside)
    empty = QuadTree(np.zeros((0, 2)))
    assert empty.nearest([[0.0, 0.0]])[1].tolist() == [-1] and empty.in_box((0, 0), (1, 1)).size == 0


def test_quadtree_segments_listed_in_every_leaf_they_cross():
    pts, segs = teaching_scene(points=60, segments=30, seed=1)
    tree = QuadTree(pts, segs, leaf_size=2, max_depth=8)
    boxes, depth, count = tree.cells()
    assert len(boxes) == len(tree.nodes) and depth.max() == tree.depth
    n = len(pts)
    # walk the leaves in the same order as cells(): listed items == brute-force overlaps
    stack, leaf = [(0, *tree.square)], 0
    while stack:
        node, cx, cy, h = stack.pop()
        a, b = int(tree.nodes[node, 0]), int(tree.nodes[node, 1])
        if b < 0:
            q = h / 2
            stack += [(a + c, cx + (q if c & 1 else -q), cy + (q if c & 2 else -q), q) for c in range(4)]
            continue
        lo, hi = (cx - h, cy - h), (cx + h, cy + h)
        listed = set(tree.refs[a:a + b].tolist())
        expect = {n + k for k in range(len(segs)) if _seg_meets_box(segs[k, 0], segs[k, 1], lo, hi)}
        expect |= {k for k in range(n) if lo[0] <= pts[k, 0] <= hi[0] and lo[1] <= pts[k, 1] <= hi[1]}
        assert listed == expect
        leaf += 1
    assert leaf == int((tree.nodes[:, 1] >= 0).sum())
    lo, hi = (0.3, 0.3), (0.6, 0.55)
    got = tree.in_box(lo, hi)
    expect = [k for k in range(n) if lo[0] <= pts[k, 0] <= hi[0] and lo[1] <= pts[k, 1] <= hi[1]]
    expect += [n + k for k in range(len(segs)) if _seg_meets_box(segs[k, 0], segs[k, 1], lo, hi)]
    assert got.tolist() == sorted(expect)
    with pytest.raises(ValueError, match="point-only"):
        tree.nearest([[0.5, 0.5]])
    with pytest.raises(ValueError, match="segments"):
        QuadTree(segments=np.zeros((3, 2)))


def test_planar_pictures():
    pts, segs = teaching_scene(points=80, segments=12)
    for s in ("quadtree", "kdtree", "bsp"):
        lines, depth, label = structure_lines(pts, segs, s)
        assert len(lines) == len(depth) > 0 and label
        img = picture(pts, segs, s, (W, H))
        assert img.shape == (H, W, 3) and _nonblank(img)
    img, visits = heatmap(pts, (W, H))
    assert img.shape == (H, W, 3) and visits.shape == (H, W) and visits.min() >= 1
    with pytest.raises(ValueError, match="structure"):
        picture(pts, segs, "octree", (W, H))
