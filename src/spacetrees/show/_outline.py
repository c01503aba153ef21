"""The lines that show how a structure divides space: 3-D segments, each with a level (tree depth or
grid level), read from the structure's layout arrays.

* ``bvh``: the boxes of the nodes, per level of the (4-wide) tree;
* ``octree``: the cells that hold triangles (leaves), by depth;
* ``grid``: the occupied cells, coloured by the triangles they list; ``nested_grid``: every grid's box
  by level and the occupied cells of each grid at its level;
* ``kdtree``: each split as the rectangle where its plane cuts its node's box, by depth;
* ``bsp``: each node's plane clipped to its cell (the root box cut by the half-spaces of its
  ancestors), by depth;
* ``brute``: the scene's box.
"""

from __future__ import annotations

import numpy as np

#: Corner pairs of the 12 edges of a box whose corner ``c`` has bits (x, y, z) = (c & 1, c & 2, c & 4).
_EDGES = np.array([(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)])


def box_segments(boxes):
    """(12 n, 2, 3) edges of (n, 6) boxes ``lo, hi``."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 6)
    c = np.arange(8)
    bits = np.stack([c & 1, (c >> 1) & 1, (c >> 2) & 1], 1).astype(bool)  # (8, 3)
    corners = np.where(bits[None], boxes[:, None, 3:], boxes[:, None, :3])  # (n, 8, 3)
    return corners[:, _EDGES].reshape(-1, 2, 3)


def _polygon_segments(poly):
    poly = np.asarray(poly, float)
    return np.stack([poly, np.roll(poly, -1, axis=0)], 1)


def _cap(boxes, level, limit, rng=None):
    """At most ``limit`` boxes, evenly subsampled."""
    if len(boxes) <= limit:
        return boxes, level
    keep = np.linspace(0, len(boxes) - 1, limit).astype(np.int64)
    return boxes[keep], level[keep]


def outline(accel, max_level=None, max_boxes=20000):
    """Segments that draw ``accel``'s partition of space.

    Parameters
    ----------
    accel : Accelerator
    max_level : int, optional
        Deepest level drawn (default per structure: BVH 3, k-d tree 8, BSP 6, octree and grids all).
    max_boxes : int
        Boxes or cells beyond this many are evenly subsampled (drawn pictures stay legible).

    Returns
    -------
    segments : (s, 2, 3) float64
    level : (s,) int64
    label : str
        What the level means, for the legend.
    """
    name = accel.NAME
    fn = _OUTLINES.get(name)
    if fn is None:
        lo, hi = accel.scene.bounds
        return box_segments(np.r_[lo, hi]), np.zeros(12, np.int64), "scene box"
    return fn(accel, max_level, max_boxes)


def _bvh(accel, max_level, max_boxes):
    max_level = 3 if max_level is None else max_level
    L = accel.layout
    nodes = L.nodes.astype(np.float64)
    if len(nodes) == 0:
        return np.zeros((0, 2, 3)), np.zeros(0, np.int64), "BVH level"
    W = nodes.shape[1] // 8
    refs = L.nodes.view(np.int32 if L.nodes.dtype == np.float32 else np.int64)[:, 6 * W:].reshape(-1, W, 2)
    boxes, levels = [np.asarray(L.root, np.float64)[None]], [0]
    frontier = [0]
    level = 1
    while frontier and level <= max_level:
        nxt = []
        for row in frontier:
            for s in range(W):
                b = nodes[row, [s, W + s, 2 * W + s, 3 * W + s, 4 * W + s, 5 * W + s]]
                if b[0] > b[3]:
                    continue
                boxes.append(b[None])
                levels.append(level)
                if refs[row, s, 1] == 0:
                    nxt.append(int(refs[row, s, 0]))
        frontier = nxt
        level += 1
    boxes = np.concatenate(boxes)
    lev = np.asarray(levels, np.int64)
    boxes, lev = _cap(boxes, lev, max_boxes)
    return box_segments(boxes), np.repeat(lev, 12), "BVH level"


def _octree(accel, max_level, max_boxes):
    L = accel.layout
    if len(L.nodes) == 0:
        return np.zeros((0, 2, 3)), np.zeros(0, np.int64), "octree depth"
    cx, cy, cz, h = (float(x) for x in L.cube)
    boxes, levels = [], []
    stack = [(0, cx, cy, cz, h, 0)]
    while stack:
        node, x, y, z, hh, d = stack.pop()
        a, b = int(L.nodes[node, 0]), int(L.nodes[node, 1])
        if b < 0 and (max_level is None or d < max_level):
            q = hh / 2
            for c in range(8):
                stack.append((a + c, x + (q if c & 1 else -q), y + (q if c & 2 else -q), z + (q if c & 4 else -q), q, d + 1))
        elif b != 0:
            boxes.append((x - hh, y - hh, z - hh, x + hh, y + hh, z + hh))
            levels.append(d)
    boxes = np.array(boxes, np.float64).reshape(-1, 6)
    lev = np.asarray(levels, np.int64)
    boxes, lev = _cap(boxes, lev, max_boxes)
    return box_segments(boxes), np.repeat(lev, 12), "octree depth"


def _grid(accel, max_level, max_boxes):
    L = accel.layout
    boxes, levels = [], []
    n_grids = len(L.grid_box)
    level_of = np.zeros(n_grids, np.int64)
    for g in range(n_grids):
        nx, ny, nz, first = (int(v) for v in L.grid_dims[g])
        lo, hi = L.grid_box[g, :3], L.grid_box[g, 3:]
        cs = (hi - lo) / np.array([nx, ny, nz])
        cells = L.cells[first:first + nx * ny * nz]
        for child in np.flatnonzero(cells <= -2):
            level_of[-2 - int(cells[child])] = level_of[g] + 1
        if max_level is not None and level_of[g] > max_level:
            continue
        occ = np.flatnonzero(cells >= 0)
        i, j, k = occ % nx, (occ // nx) % ny, occ // (nx * ny)
        clo = lo + np.stack([i, j, k], 1) * cs
        if n_grids == 1:  # one level: colour the occupied cells by the triangles they list instead
            r = cells[occ].astype(np.int64)
            boxes.append(np.concatenate([clo, clo + cs], 1))
            levels.append((L.list_start[r + 1] - L.list_start[r]).astype(np.int64))
            continue
        boxes.append(L.grid_box[g][None])
        levels.append([level_of[g]])
        boxes.append(np.concatenate([clo, clo + cs], 1))
        levels.append(np.full(len(occ), level_of[g]))
    boxes = np.concatenate(boxes) if boxes else np.zeros((0, 6))
    lev = np.concatenate(levels).astype(np.int64) if levels else np.zeros(0, np.int64)
    boxes, lev = _cap(boxes, lev, max_boxes)
    return box_segments(boxes), np.repeat(lev, 12), "grid level" if n_grids > 1 else "triangles per occupied cell"


def _kdtree(accel, max_level, max_boxes):
    max_level = 8 if max_level is None else max_level
    L = accel.layout
    segs, levels = [], []
    if len(L.nodes):
        split = L.nodes.view(np.float32)[:, 0]
        code = L.nodes[:, 1].astype(np.int64)
        stack = [(0, np.asarray(L.box, np.float64), 0)]
        while stack and len(segs) < max_boxes:
            node, box, d = stack.pop()
            c = code[node]
            if c < 0 or d > max_level:
                continue
            axis, child, p = c & 3, c >> 4, float(split[node])
            u, v = [a for a in range(3) if a != axis]
            quad = np.empty((4, 3))
            quad[:, axis] = p
            quad[:, u] = [box[u], box[3 + u], box[3 + u], box[u]]
            quad[:, v] = [box[v], box[v], box[3 + v], box[3 + v]]
            segs.append(_polygon_segments(quad))
            levels.append(np.full(4, d))
            lo_box, hi_box = box.copy(), box.copy()
            lo_box[3 + axis] = p
            hi_box[axis] = p
            stack.append((child, lo_box, d + 1))
            stack.append((child + 1, hi_box, d + 1))
    if not segs:
        return np.zeros((0, 2, 3)), np.zeros(0, np.int64), "k-d depth"
    return np.concatenate(segs), np.concatenate(levels).astype(np.int64), "k-d depth"


def _bsp(accel, max_level, max_boxes):
    from ..painter._volumes import _clip_polygon

    max_level = 6 if max_level is None else max_level
    L = accel.layout
    segs, levels = [], []
    if len(L.planes) and len(L.bounds):
        box = np.asarray(L.bounds[0], np.float64)
        pad = 1e-6 * float(np.abs(box).max() + 1)
        box_planes = np.array([[1, 0, 0, -box[0] + pad], [-1, 0, 0, box[3] + pad], [0, 1, 0, -box[1] + pad],
                               [0, -1, 0, box[4] + pad], [0, 0, 1, -box[2] + pad], [0, 0, -1, box[5] + pad]], float)
        big = float(np.linalg.norm(box[3:] - box[:3])) * 2 + 1
        centre = (box[:3] + box[3:]) / 2
        stack = [(0, [], 0)]
        while stack and len(segs) < max_boxes:
            node, halves, d = stack.pop()
            if node < 0 or d > max_level:
                continue
            n, dd = L.planes[node, :3], float(L.planes[node, 3])
            # a big square in the node's plane around the point of the plane nearest the box centre
            p0 = centre - (n @ centre + dd) * n
            a = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
            a /= np.linalg.norm(a)
            b = np.cross(n, a)
            quad = [p0 + big * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            poly = _clip_polygon(quad, np.concatenate([box_planes, np.array(halves).reshape(-1, 4)]))
            if len(poly) >= 3:
                segs.append(_polygon_segments(poly))
                levels.append(np.full(len(poly), d))
            plane = np.r_[n, dd]
            stack.append((int(L.children[node, 0]), halves + [plane], d + 1))
            stack.append((int(L.children[node, 1]), halves + [-plane], d + 1))
    if not segs:
        return np.zeros((0, 2, 3)), np.zeros(0, np.int64), "BSP depth"
    return np.concatenate(segs), np.concatenate(levels).astype(np.int64), "BSP depth"


_OUTLINES = {"bvh": _bvh, "octree": _octree, "grid": _grid, "nested_grid": _grid, "kdtree": _kdtree, "bsp": _bsp}
