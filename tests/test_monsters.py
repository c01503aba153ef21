"""Moving objects in a BSP-painted world (lecture slide 19): the painter fills a z-buffer as it draws,
and the "monsters" drawn after it with a z-buffer test give the same picture as one plain z-buffer
rendering of the static and dynamic triangles together (up to pixels on polygon outlines)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

import spacetrees as st
from spacetrees.painter import figure, paint, walk_poses, zbuffer_render

W, H = 64, 48
#: A composite may differ from the plain z-buffer rendering only on the outline of a region of the
#: reference (a pixel with another id among its 8 neighbours), and on at most this fraction of the
#: pixels (measured: none differ on these scenes, nor on 30 frames of the full building at 512x512 in both orders).
MAX_EDGE_FRACTION = 0.01


@pytest.fixture(scope="module")
def world():
    scene = st.demo_scene("building", rooms_x=3, rooms_y=2, furniture=2, ball_subdivisions=1)
    return scene, st.BSPTree(scene, dtype="float64")


@pytest.fixture(scope="module")
def monster():
    return figure()


def _pose(x, y, yaw=0.0, z=0.0):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1.0]])


def _placed(dynamic):
    """World-space vertices and faces of every (mesh, pose)."""
    verts, faces, off = [], [], 0
    for mesh, pose in dynamic:
        v = mesh.vertices @ pose[:3, :3].T + pose[:3, 3]
        verts.append(v)
        faces.append((mesh.faces if np.linalg.det(pose[:3, :3]) > 0 else mesh.faces[:, ::-1]) + off)  # outward
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def _reference(scene, dynamic, cam, cull=True):
    """Plain z-buffer rendering of the static and dynamic triangles together (ids: the scene's
    triangles, then the objects' in the order given, as paint numbers them)."""
    if not dynamic:
        return zbuffer_render(scene, cam, cull=cull)
    v, f = _placed(dynamic)
    both = st.Scene(np.concatenate([scene.vertices, v]), np.concatenate([scene.faces, f + len(scene.vertices)]))
    return zbuffer_render(both, cam, cull=cull)


def _lone(dynamic, cam, n_static, cull=True):
    """The objects alone (ids shifted as paint numbers them)."""
    v, f = _placed(dynamic)
    _, ids, depth = zbuffer_render(st.Scene(v, f), cam, cull=cull)
    return np.where(ids >= 0, ids + n_static, -1), depth


def _edge(ids):
    pad = np.pad(ids, 1, mode="edge")
    out = np.zeros(ids.shape, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out |= pad[1 + dy:1 + dy + ids.shape[0], 1 + dx:1 + dx + ids.shape[1]] != ids
    return out


def assert_composite(got, want, got_depth=None, want_depth=None):
    """``got`` equals ``want`` (id images) except on outlines of ``want``, on few pixels; with the
    depths, pixels where both show a surface at the same depth (coplanar overlapping walls) are ties."""
    diff = got != want
    if got_depth is not None:
        diff &= ~np.isclose(got_depth, want_depth, rtol=1e-9, atol=0)
    off = diff & ~_edge(want)
    assert not off.any(), f"{off.sum()} pixels differ away from outlines (first {np.argwhere(off)[:5].tolist()})"
    assert diff.mean() <= MAX_EDGE_FRACTION, f"{diff.mean():.2%} of the pixels differ"
    return int(diff.sum())


def _cameras(scene, n, seed):
    """Eye-height cameras inside the building, looking along the walkways (where monsters walk)."""
    rng = np.random.default_rng(seed)
    path = scene.camera_path
    cams = [st.Camera.default_for(scene, W, H)]
    for k in range(n):
        a, b = path[k % len(path)], path[(k + 1) % len(path)]
        eye = a + rng.uniform(-0.8, 0.8, 3) * [1, 1, 0.3]
        cams.append(st.Camera(eye, b + rng.normal(scale=0.5, size=3), (0, 0, 1), 70.0, W, H))
    return cams


# ---------------------------------------------------------------------------- against the plain z-buffer


@pytest.mark.parametrize("order", ["back_to_front", "front_to_back"])
def test_composite_equals_plain_zbuffer(world, monster, order):
    scene, tree = world
    n = scene.n_triangles
    poses = walk_poses(scene, 6, 10, speed=0.5, seed=4)
    seen = 0
    for k, cam in enumerate(_cameras(scene, 4, seed=1)):
        dynamic = [(monster, P) for P in poses[2 * k]]
        got = paint(tree, cam, order=order, dynamic=dynamic, full=True, depth=True)
        _, want, zdepth = _reference(scene, dynamic, cam)
        assert_composite(got.ids, want)
        seen += int((got.ids >= n).sum())
        # the monsters' pixels: the same as the reference's away from outlines
        mine, ref = got.ids >= n, want >= n
        assert not (mine != ref)[~_edge(want)].any()
        # depth: the painter's z-fill and the monsters' updates equal the reference's where the ids agree
        same = got.ids == want
        np.testing.assert_allclose(got.depth[same], zdepth[same], rtol=1e-9)
        s = got.stats
        assert s["monsters"] == 6 and s["monster_triangles"] == 6 * monster.n_triangles
        assert s["monster_pixels"] >= mine.sum() and s["monster_drawn"] <= s["monster_triangles"]
        assert s["painter_seconds"] > 0 and s["monster_seconds"] > 0
    assert seen > 0  # some monster was in view


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=hs.integers(0, 2**32 - 1), count=hs.integers(1, 5),
       order=hs.sampled_from(["back_to_front", "front_to_back"]), portals=hs.booleans())
def test_random_monsters_anywhere(world, monster, seed, count, order, portals):
    """Monsters anywhere (through walls and furniture, into each other, tilted, scaled, mirrored),
    seen from anywhere in the building: still the plain z-buffer's picture."""
    scene, tree = world
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    dynamic = []
    for _ in range(count):
        q = rng.normal(size=4)
        a, b, c, d = q / np.linalg.norm(q)
        R = np.array([[a*a + b*b - c*c - d*d, 2*(b*c - a*d), 2*(b*d + a*c)],
                      [2*(b*c + a*d), a*a - b*b + c*c - d*d, 2*(c*d - a*b)],
                      [2*(b*d - a*c), 2*(c*d + a*b), a*a - b*b - c*c + d*d]])
        P = np.eye(4)
        P[:3, :3] = R * rng.uniform(0.5, 2.0) * (np.diag([1, 1, -1]) if rng.random() < 0.2 else np.eye(3))
        P[:3, 3] = rng.uniform(lo, hi)
        dynamic.append((monster, P))
    box = scene.cells.boxes[rng.integers(len(scene.cells.boxes))]
    eye = rng.uniform(box[:3] + 0.3, box[3:] - 0.3)  # in a room, out of the walls (portals assume so)
    cam = st.Camera(eye, eye + rng.normal(size=3), (0, 0, 1), float(rng.uniform(40, 90)), 32, 24)
    got = paint(tree, cam, order=order, portals=portals, dynamic=dynamic, full=True, depth=True)
    _, want, zdepth = _reference(scene, dynamic, cam)
    assert_composite(got.ids, want, got.depth, zdepth)


def test_zero_monsters_is_plain_paint(world):
    scene, tree = world
    for cam in _cameras(scene, 2, seed=2):
        for order in ("back_to_front", "front_to_back"):
            plain = paint(tree, cam, order=order, full=True)
            none = paint(tree, cam, order=order, dynamic=[], full=True, depth=True)
            np.testing.assert_array_equal(none.image, plain.image)
            np.testing.assert_array_equal(none.ids, plain.ids)
            assert plain.depth is None and none.stats["monsters"] == 0 and none.stats["monster_pixels"] == 0
            img, depth = paint(tree, cam, order=order, depth=True)
            np.testing.assert_array_equal(img, plain.image)
            np.testing.assert_array_equal(depth, none.depth)
            np.testing.assert_array_equal(paint(tree, cam, order=order), plain.image)


def test_painter_depth_is_the_zbuffer_depth(world):
    """The depth the painter writes with its colours: the same in both orders, and the z-buffer's
    where they draw the same triangle; the background stays inf."""
    scene, tree = world
    cam = st.Camera((-3.0, -2.0, 4.0), (6.0, 4.0, 0.0), (0, 0, 1), 60.0, W, H)  # from outside, background in view
    back = paint(tree, cam, full=True, depth=True)
    front = paint(tree, cam, order="front_to_back", full=True, depth=True)
    np.testing.assert_array_equal(back.ids, front.ids)
    np.testing.assert_array_equal(back.depth, front.depth)
    _, zids, zdepth = zbuffer_render(scene, cam)
    same = back.ids == zids
    assert same.mean() > 0.97
    np.testing.assert_allclose(back.depth[same], zdepth[same], rtol=1e-9)
    assert np.all(np.isinf(back.depth[back.ids < 0])) and np.all(np.isfinite(back.depth[back.ids >= 0]))
    assert (back.ids < 0).any()


# ---------------------------------------------------------------------------- hidden, shown, clipped


def test_monster_behind_a_wall_is_hidden_and_in_front_shown(world, monster):
    scene, tree = world
    n = scene.n_triangles
    # room (0, 0) is [0, 4]^2; its doorway to room (1, 0) is at x = 4, y in [1.5, 2.5]
    cam = st.Camera((1.0, 1.0, 1.6), (6.0, 1.0, 1.3), (0, 0, 1), 70.0, W, H)
    behind = [(monster, _pose(6.0, 1.0))]  # in room (1, 0), behind the solid wall at y = 1
    p = paint(tree, cam, dynamic=behind, full=True)
    assert not (p.ids >= n).any() and p.stats["monster_pixels"] == 0
    assert p.stats["monsters_culled"] == 0  # it is in the frustum: the z-test hid it
    np.testing.assert_array_equal(p.image, paint(tree, cam))
    lone, _ = _lone(behind, cam, n)
    assert (lone >= 0).sum() > 10  # it would be seen without the wall
    # through the portals its cell is seen, but its box lies outside the beam through the doorway
    q = paint(tree, cam, dynamic=behind, portals=True, full=True)
    assert q.stats["monsters_culled"] == 1 and not (q.ids >= n).any()
    # in front, in the same room: every pixel of its own rendering, and nothing else changed
    front = [(monster, _pose(3.0, 1.0, yaw=np.pi))]
    p = paint(tree, cam, dynamic=front, full=True)
    lone, _ = _lone(front, cam, n)
    np.testing.assert_array_equal(p.ids >= n, lone >= 0)
    np.testing.assert_array_equal(p.ids[lone >= 0], lone[lone >= 0])
    np.testing.assert_array_equal(p.ids[lone < 0], paint(tree, cam, full=True).ids[lone < 0])
    # both: the one behind stays hidden
    both = paint(tree, cam, dynamic=behind + front, full=True)
    assert set(np.unique(both.ids[both.ids >= n]) - n) <= set(range(monster.n_triangles, 2 * monster.n_triangles))


def test_monsters_partly_outside_the_view_are_clipped(world, monster):
    scene, tree = world
    n = scene.n_triangles
    cam = st.Camera((2.0, 1.0, 1.4), (2.0, 4.0, 1.4), (0, 0, 1), 70.0, W, H)  # looking +y in room (0, 0)
    lying = np.array([[1.0, 0, 0, 2.5], [0, 0, 1, 0.3], [0, -1, 0, 1.0], [0, 0, 0, 1]])  # head first along +y
    dynamic = [
        (monster, _pose(0.9, 2.2, yaw=0.5)),   # across the left border of the image
        (monster, lying),                      # from behind the eye (y 0.3..1.8): across the near plane,
                                               # the right and the bottom borders
        (monster, _pose(2.0, 2.8, yaw=-0.3)),  # in the middle
        (monster, _pose(2.0, -0.5)),           # behind the eye (beyond the outer wall)
    ]
    got = paint(tree, cam, dynamic=dynamic, full=True)
    _, want, _ = _reference(scene, dynamic, cam)
    assert_composite(got.ids, want)
    left, _ = _lone(dynamic[:1], cam, n)
    near, _ = _lone(dynamic[1:2], cam, n)
    assert (left[:, 0] >= 0).any() and (near[:, -1] >= 0).any() and (near[-1, :] >= 0).any()
    assert got.stats["monsters_culled"] == 1  # the one behind the eye
    obj = (got.ids - n) // monster.n_triangles
    for k in range(3):
        assert ((got.ids >= n) & (obj == k)).any(), f"monster {k} not drawn"
    assert not ((got.ids >= n) & (obj == 3)).any()


def test_mirrored_pose_keeps_outward_faces(world, monster):
    scene, tree = world
    n = scene.n_triangles
    cam = st.Camera((1.0, 1.0, 1.6), (6.0, 1.0, 1.3), (0, 0, 1), 70.0, W, H)
    mirror = _pose(3.0, 1.0) @ np.diag([1.0, -1.0, 1.0, 1.0])
    p = paint(tree, cam, dynamic=[(monster, mirror)], full=True)
    q = paint(tree, cam, dynamic=[(monster, _pose(3.0, 1.0))], full=True)
    # the figure is symmetric in y: the mirrored one covers the same pixels
    np.testing.assert_array_equal(p.ids >= n, q.ids >= n)
    assert (p.ids >= n).sum() > 50


# ---------------------------------------------------------------------------- walking, bad input, command line


def test_walk_poses_walk_through_doorways(world):
    scene, _ = world
    poses = walk_poses(scene, 5, 40, speed=0.3, seed=0)
    assert poses.shape == (40, 5, 4, 4)
    R = poses[:, :, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    pos = poses[:, :, :3, 3]
    boxes = scene.cells.boxes
    inside = np.all((boxes[:, None, None, :3] <= pos) & (pos <= boxes[:, None, None, 3:]), axis=-1).any(axis=0)
    assert inside.all()
    assert np.all((pos[..., 2] >= 0) & (pos[..., 2] < 0.1))
    # on the walkways (room centre lines), so through the doorways and clear of the furniture
    S = 4.0
    off = np.minimum(np.abs(pos[..., 0] % S - S / 2), np.abs(pos[..., 1] % S - S / 2))
    assert np.all(off <= 0.05 + 1e-9)  # the outer cells reach the outer walls' faces: centres 0.05 off
    moved = np.linalg.norm(np.diff(pos, axis=0), axis=-1)
    assert np.all(moved > 0) and np.all(moved < 0.3 * 1.3 + 0.1)
    with pytest.raises(ValueError, match="cells"):
        walk_poses(st.demo_scene("cornell"), 1, 2)


def test_bad_dynamic_is_refused(world, monster):
    scene, tree = world
    cam = st.Camera.default_for(scene, 16, 12)
    with pytest.raises(TypeError, match="dynamic"):
        paint(tree, cam, dynamic=monster)
    with pytest.raises(TypeError, match=r"dynamic\[0\]"):
        paint(tree, cam, dynamic=[monster])
    with pytest.raises(TypeError, match=r"dynamic\[1\] mesh"):
        paint(tree, cam, dynamic=[(monster, None), ("nope", None)])
    with pytest.raises(ValueError, match=r"dynamic\[0\] pose"):
        paint(tree, cam, dynamic=[(monster, np.eye(3))])
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match=r"dynamic\[0\] pose"):
        paint(tree, cam, dynamic=[(monster, bad)])
    with pytest.raises(ValueError, match=r"dynamic\[0\] pose"):
        paint(tree, cam, dynamic=[(monster, np.zeros((4, 4)))])
    # a trimesh mesh and an identity pose are fine
    import trimesh

    box = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    img = paint(tree, cam, dynamic=[(box, None)])
    assert img.shape == (12, 16, 3)


def test_cli_flythrough_with_monsters(tmp_path, capsys):
    from PIL import Image

    from spacetrees.cli import main

    gif = tmp_path / "m.gif"
    args = ["flythrough", "building", "-o", str(gif), "--frames", "3", "--size", "32x24", "--monsters", "4",
            "--order", "front_to_back", "--lookahead", "0", "--candidates", "4", "--area-candidates", "4"]
    assert main(args) == 0
    assert Image.open(gif).n_frames == 3
    text = capsys.readouterr().out
    assert text.count("painter") >= 3 and "monsters" in text and "polygons drawn" in text
    assert main(["flythrough", "cornell", "-o", str(tmp_path / "c.gif"), "--frames", "2", "--monsters", "1"]) == 2
