"""The procedural ``"building"`` scene: a grid of rooms joined by doorways, with its cells and portals."""

from __future__ import annotations

import numpy as np

from .._validate import check_float, check_int
from ..scene import Scene
from ._render import Cells


def _box(lo, hi):
    """8 vertices and 12 outward-facing triangles of an axis box."""
    import trimesh

    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation((lo + hi) / 2)
    return np.asarray(m.vertices), np.asarray(m.faces)


def building(rooms_x=4, rooms_y=3, room=4.0, height=3.0, wall=0.2, door=1.0, door_height=2.2, furniture=3,
             ball_subdivisions=2, seed=0):
    """A one-storey building: ``rooms_x * rooms_y`` rooms of ``room`` x ``room`` metres, thick walls
    (closed boxes) with a doorway in the middle of every inner wall, a floor and ceiling tile per
    room, and some furniture (boxes and a ball) in each room.

    The scene carries ``cells`` (:class:`~spacetrees.bsp.Cells`: one cell per room, the boxes
    meeting at the wall centre planes, and one portal per doorway, its opening in that plane),
    ``camera_path`` (room centres in a snake order, for fly-throughs) and a ``default_view``.
    """
    nx = check_int("rooms_x", rooms_x, 1, 64)
    ny = check_int("rooms_y", rooms_y, 1, 64)
    S = check_float("room", room, 1e-3)
    H = check_float("height", height, 1e-3)
    t = check_float("wall", wall, 1e-4)
    dw = check_float("door", door, 1e-4)
    dh = check_float("door_height", door_height, 1e-4)
    furniture = check_int("furniture", furniture, 0, 100)
    ball_subdivisions = check_int("ball_subdivisions", ball_subdivisions, 0, 5)
    if not (dw < S - 2 * t and dh < H):
        raise ValueError("doors must fit in the walls (door < room - 2*wall, door_height < height)")
    rng = np.random.default_rng(seed)
    parts = []

    def add(name, lo, hi):
        v, f = _box(lo, hi)
        parts.append((name, v, f))

    half = t / 2
    # walls along x = i*S (spanning y), full length including the corners
    for i in range(nx + 1):
        x = i * S
        for j in range(ny):
            y0, y1 = j * S - half, (j + 1) * S + half
            inner = 0 < i < nx
            if inner:
                c = (j + 0.5) * S
                add("wall", (x - half, y0, 0), (x + half, c - dw / 2, H))
                add("wall", (x - half, c + dw / 2, 0), (x + half, y1, H))
                add("wall", (x - half, c - dw / 2, dh), (x + half, c + dw / 2, H))
            else:
                add("wall", (x - half, y0, 0), (x + half, y1, H))
    # walls along y = j*S (spanning x), between the x-walls
    for j in range(ny + 1):
        y = j * S
        for i in range(nx):
            x0, x1 = i * S + half, (i + 1) * S - half
            if 0 < j < ny:
                c = (i + 0.5) * S
                add("wall", (x0, y - half, 0), (c - dw / 2, y + half, H))
                add("wall", (c + dw / 2, y - half, 0), (x1, y + half, H))
                add("wall", (c - dw / 2, y - half, dh), (c + dw / 2, y + half, H))
            else:
                add("wall", (x0, y - half, 0), (x1, y + half, H))
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=ball_subdivisions)
    for i in range(nx):
        for j in range(ny):
            x0, y0 = i * S + half, j * S + half
            x1, y1 = (i + 1) * S - half, (j + 1) * S - half
            add("floor", (x0, y0, -0.1), (x1, y1, 0.0))
            add("ceiling", (x0, y0, H), (x1, y1, H + 0.1))
            for _ in range(furniture):
                w, d, hgt = rng.uniform(0.3, 0.9), rng.uniform(0.3, 0.9), rng.uniform(0.4, 1.4)
                # keep the middle cross (the walkway between the doors) free
                qx = rng.choice([-1, 1]) * rng.uniform(0.3 * S, 0.42 * S - w / 2)
                qy = rng.choice([-1, 1]) * rng.uniform(0.3 * S, 0.42 * S - d / 2)
                cx, cy = (i + 0.5) * S + qx, (j + 0.5) * S + qy
                add("furniture", (cx - w / 2, cy - d / 2, 0.0), (cx + w / 2, cy + d / 2, hgt))
            r = 0.35
            cx = (i + 0.5) * S + rng.choice([-1, 1]) * 0.3 * S
            cy = (j + 0.5) * S + rng.choice([-1, 1]) * 0.3 * S
            parts.append(("ball", np.asarray(ball.vertices) * r + (cx, cy, r), np.asarray(ball.faces)))
    names = ["wall", "floor", "ceiling", "furniture", "ball"]
    verts, faces, geom = [], [], []
    off = 0
    for name, v, f in parts:
        verts.append(v)
        faces.append(f + off)
        geom.append(np.full(len(f), names.index(name), np.int32))
        off += len(v)
    scene = Scene(np.concatenate(verts), np.concatenate(faces), np.concatenate(geom), names)
    # cells: one per room, meeting at the wall centre planes (outer ones reach the outer wall faces)
    boxes = []
    for i in range(nx):
        for j in range(ny):
            lo = [i * S - (half if i == 0 else 0), j * S - (half if j == 0 else 0), -0.1]
            hi = [(i + 1) * S + (half if i == nx - 1 else 0), (j + 1) * S + (half if j == ny - 1 else 0), H + 0.1]
            boxes.append(lo + hi)
    pc, pp = [], []
    for i in range(1, nx):
        for j in range(ny):
            x, c = i * S, (j + 0.5) * S
            pc.append(((i - 1) * ny + j, i * ny + j))
            pp.append([(x, c - dw / 2, 0), (x, c + dw / 2, 0), (x, c + dw / 2, dh), (x, c - dw / 2, dh)])
    for j in range(1, ny):
        for i in range(nx):
            y, c = j * S, (i + 0.5) * S
            pc.append((i * ny + j - 1, i * ny + j))
            pp.append([(c - dw / 2, y, 0), (c + dw / 2, y, 0), (c + dw / 2, y, dh), (c - dw / 2, y, dh)])
    scene.cells = Cells(np.array(boxes, float), np.array(pc, np.int64).reshape(-1, 2),
                        np.array(pp, float).reshape(-1, 4, 3))
    path = []
    for i in range(nx):
        js = range(ny) if i % 2 == 0 else range(ny - 1, -1, -1)
        for j in js:
            path.append(((i + 0.5) * S, (j + 0.5) * S, 1.6))
    scene.camera_path = np.array(path)
    first = scene.camera_path[0]
    target = scene.camera_path[1] if len(path) > 1 else first + (1, 0, 0)
    scene.default_view = {"eye": tuple(first - 0.3 * (target - first)), "target": tuple(target), "up": (0, 0, 1),
                          "fov": 70.0}
    return scene
