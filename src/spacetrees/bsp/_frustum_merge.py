"""Clipping a scene's BSP tree to a view frustum by merging it with the frustum's own BSP tree.

The lecture (slide 24) and Naylor, Amanatides and Thibault, "Merging BSP Trees Yields Polyhedral
Set Operations" (SIGGRAPH 1990): the view frustum is itself a small BSP solid, a chain of its
planes (left, right, bottom, top, near: the in cell behind the last). The intersection of the
scene's tree with it is the merge: walk the scene's tree from the root carrying the frustum's tree
*restricted to the node's cell*, and at every node partition that restricted tree by the node's
plane. Since the frustum is convex, its restriction to a (convex) cell is one convex polytope, so the
partition is the split of a convex polytope by a plane (kept as its boundary polygons, each split
by Sutherland-Hodgman, plus the cap where the plane cuts it). Where one side of the split is empty,
the node's cell on that side does not meet the frustum and the whole subtree is cut off; the
fragments of a node are clipped to the frustum (they lie in its cell already). What is left is a
smaller tree over the clipped fragments, drawn by the painter like any other, without per-node box
tests; the frustum's own planes end up below the scene tree's leaves (they bound the in cells and
carry no polygons, so they are not stored).

This is the exact counterpart of the painter's box-against-planes culling
(``spacetrees.paint(..., frustum=True)``): a subtree is cut only when its cell misses the frustum,
never because of a loose box, and the work is done once per view rather than per node and frame.
"""

from __future__ import annotations

import time

import numpy as np

from .._config import kernel
from ._build import subtree_boxes

#: The frustum's half angles are widened by this fraction (as the painter's culling planes are), so
#: that clipped polygon edges lie just outside the image.
PAD = 1e-3


def _clip(poly, planes, eps):
    """Sutherland-Hodgman clip of a convex polygon by inward planes ``n.x + d >= 0``; ``(poly, cut)``
    with ``poly`` ``None`` when nothing is left and ``cut`` True when a plane cut it."""
    cut = False
    for pl in planes:
        s = poly @ pl[:3] + pl[3]
        if np.all(s >= -eps):
            continue
        if np.all(s <= eps):
            return None, True
        cut = True
        out = []
        n = len(poly)
        for i in range(n):
            j = (i + 1) % n
            if s[i] >= -eps:
                out.append(poly[i])
            if (s[i] > eps and s[j] < -eps) or (s[i] < -eps and s[j] > eps):
                t = s[i] / (s[i] - s[j])
                out.append(poly[i] + t * (poly[j] - poly[i]))
        if len(out) < 3:
            return None, True
        poly = np.array(out)
    return poly, cut


@kernel
def split_polytope(fv, foff, a, b, c, d, eps):
    """Split a convex polytope by the plane ``a x + b y + c z + d = 0``.

    Parameters
    ----------
    fv : (V, 3) float64
        Vertices of its boundary polygons, polygon ``i`` being ``fv[foff[i]:foff[i+1]]`` (convex).
    foff : (n+1,) int64
    a, b, c, d : float
        The plane (unit normal).
    eps : float
        Half thickness of the plane.

    Returns
    -------
    front_v, front_off, back_v, back_off
        The two parts as polygons (Sutherland-Hodgman on every polygon, plus the cap where the plane
        cuts: the cut points in angular order).
    has_front, has_back : bool
        Whether the polytope has a point farther than ``eps`` on that side (the part is empty when not).
    """
    nv = fv.shape[0]
    n = foff.shape[0] - 1
    s = np.empty(nv)
    has_front = False
    has_back = False
    for i in range(nv):
        s[i] = a * fv[i, 0] + b * fv[i, 1] + c * fv[i, 2] + d
        if s[i] > eps:
            has_front = True
        elif s[i] < -eps:
            has_back = True
    if not has_back or not has_front:
        return fv, foff, fv, foff, has_front, has_back
    cap = 2 * (nv + 2 * n) + 8
    out_v = np.empty((2, cap, 3))
    out_off = np.zeros((2, n + 2), np.int64)
    m = np.zeros(2, np.int64)
    nfc = np.zeros(2, np.int64)
    cut = np.empty((nv + 2 * n, 3))
    nc = 0
    e2 = 16.0 * eps * eps
    x = np.empty(3)
    for f in range(n):
        s0 = foff[f]
        k = foff[f + 1] - s0
        start = m.copy()
        for i in range(k):
            p = s0 + i
            q = s0 + (i + 1) % k
            if abs(s[p]) <= eps:
                for r in range(3):
                    cut[nc, r] = fv[p, r]
                nc += 1
            for side in range(2):
                keep = s[p] >= -eps if side == 0 else s[p] <= eps
                if keep:
                    _push(out_v, m, side, start[side], fv[p, 0], fv[p, 1], fv[p, 2], e2)
            if (s[p] > eps and s[q] < -eps) or (s[p] < -eps and s[q] > eps):
                t = s[p] / (s[p] - s[q])
                for r in range(3):
                    x[r] = fv[p, r] + t * (fv[q, r] - fv[p, r])
                    cut[nc, r] = x[r]
                nc += 1
                for side in range(2):
                    _push(out_v, m, side, start[side], x[0], x[1], x[2], e2)
        for side in range(2):
            _close(out_v, m, nfc, out_off, side, start[side], e2)
    # the cap: distinct cut points in angular order about their centroid
    keep = np.ones(nc, np.bool_)
    for i in range(nc):
        if keep[i]:
            for j in range(i + 1, nc):
                if keep[j]:
                    dx = cut[i, 0] - cut[j, 0]
                    dy = cut[i, 1] - cut[j, 1]
                    dz = cut[i, 2] - cut[j, 2]
                    if dx * dx + dy * dy + dz * dz <= e2:
                        keep[j] = False
    P = cut[:nc][keep]
    if P.shape[0] >= 3:
        cx = P[:, 0].mean()
        cy = P[:, 1].mean()
        cz = P[:, 2].mean()
        far = 0
        best = -1.0
        for i in range(P.shape[0]):
            r2 = (P[i, 0] - cx) ** 2 + (P[i, 1] - cy) ** 2 + (P[i, 2] - cz) ** 2
            if r2 > best:
                best = r2
                far = i
        ux = P[far, 0] - cx
        uy = P[far, 1] - cy
        uz = P[far, 2] - cz
        lu = np.sqrt(ux * ux + uy * uy + uz * uz)
        if lu > eps:
            ux /= lu
            uy /= lu
            uz /= lu
            vx = b * uz - c * uy
            vy = c * ux - a * uz
            vz = a * uy - b * ux
            ang = np.empty(P.shape[0])
            for i in range(P.shape[0]):
                px = P[i, 0] - cx
                py = P[i, 1] - cy
                pz = P[i, 2] - cz
                ang[i] = np.arctan2(px * vx + py * vy + pz * vz, px * ux + py * uy + pz * uz)
            o = np.argsort(ang)
            for side in range(2):
                st = m[side]
                for i in range(o.shape[0]):
                    _push(out_v, m, side, st, P[o[i], 0], P[o[i], 1], P[o[i], 2], e2)
                _close(out_v, m, nfc, out_off, side, st, e2)
    fo = out_off[0, :nfc[0] + 1].copy()
    bo = out_off[1, :nfc[1] + 1].copy()
    return out_v[0, :m[0]].copy(), fo, out_v[1, :m[1]].copy(), bo, True, True


@kernel
def _push(out_v, m, side, start, x, y, z, e2):
    """Append a vertex to the polygon being built on ``side`` unless it repeats the previous one."""
    j = m[side]
    if j > start:
        dx = out_v[side, j - 1, 0] - x
        dy = out_v[side, j - 1, 1] - y
        dz = out_v[side, j - 1, 2] - z
        if dx * dx + dy * dy + dz * dz <= e2:
            return
    out_v[side, j, 0] = x
    out_v[side, j, 1] = y
    out_v[side, j, 2] = z
    m[side] = j + 1


@kernel
def _close(out_v, m, nfc, out_off, side, start, e2):
    """End the polygon being built on ``side``: drop a last vertex repeating the first, and the
    polygon when fewer than 3 vertices are left."""
    j = m[side]
    if j - start >= 2:
        dx = out_v[side, j - 1, 0] - out_v[side, start, 0]
        dy = out_v[side, j - 1, 1] - out_v[side, start, 1]
        dz = out_v[side, j - 1, 2] - out_v[side, start, 2]
        if dx * dx + dy * dy + dz * dz <= e2:
            j -= 1
    if j - start < 3:
        m[side] = start
        return
    m[side] = j
    nfc[side] += 1
    out_off[side, nfc[side]] = j


def box_polytope(lo, hi):
    """The six faces of the box ``lo..hi``."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    c = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], float)
    quads = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (2, 3, 7, 6), (1, 2, 6, 5), (0, 4, 7, 3)]
    fv = np.ascontiguousarray(np.concatenate([c[list(q)] for q in quads]))
    return fv, np.arange(0, 25, 4, dtype=np.int64)


def frustum_planes(camera, pad=PAD, near=0.0, far=np.inf):
    """(k, 4) inward planes of the camera's frustum with its half angles widened by ``pad``."""
    fov = float(np.degrees(2 * np.arctan(np.tan(np.radians(camera.fov) / 2) * (1 + pad))))
    wide = type(camera)(camera.eye, camera.target, camera.up, fov, camera.width, camera.height)
    return wide.frustum_planes(near, far)


def clip_to_frustum(tree, camera, near=0.0, far=np.inf):
    """See :func:`spacetrees.bsp.clip_to_frustum`; returns ``(layout fields dict, stats)``."""
    t0 = time.perf_counter()
    L = tree.layout
    k = len(L.planes)
    planes_f = frustum_planes(camera, near=near, far=far)
    stats = {"nodes_total": k, "fragments_total": len(L.frag_src), "frustum_nodes": len(planes_f)}
    box = L.sub_box[0] if k else np.zeros(6)
    scale = max(float(np.abs(box).max()) if k else 1.0, float(np.abs(camera.eye).max()), 1e-300)
    eps = max(float(L.params[0]), 1e-12 * scale) if k else 1e-12 * scale
    visited = 0
    tested = 0
    clipped = 0
    cut_subtrees = 0
    kept_frags = {}
    child_of = {}
    order = []
    if k:
        ext = np.maximum(box[3:] - box[:3], 1e-9 * scale)
        region = box_polytope(box[:3] - 0.01 * ext, box[3:] + 0.01 * ext)
        # the frustum's tree restricted to the scene's box: its chain of planes, applied in turn
        for pl in planes_f:
            if region is not None:
                fv, fo, _, _, has_front, _ = split_polytope(region[0], region[1], pl[0], pl[1], pl[2], pl[3], eps)
                region = (fv, fo) if has_front else None
        stack = [(0, region)] if region is not None else []
        while stack:
            node, region = stack.pop()
            visited += 1
            order.append(node)
            first, ns, no = (int(x) for x in L.node_polys[node])
            frags = []
            for f in range(first, first + ns + no):
                tested += 1
                poly, was_cut = _clip(L.frag_verts[L.frag_off[f]:L.frag_off[f + 1]], planes_f, eps)
                if poly is not None:
                    frags.append((f, poly, f < first + ns))
                    clipped += bool(was_cut)
            kept_frags[node] = frags
            pl = L.planes[node]
            fv, fo, bv, bo, has_front, has_back = split_polytope(region[0], region[1], pl[0], pl[1], pl[2], pl[3], eps)
            kids = []
            for side, part in ((0, (fv, fo) if has_front else None), (1, (bv, bo) if has_back else None)):
                c = int(L.children[node, side])
                if c < 0:
                    kids.append(-1)
                    continue
                if part is None:
                    cut_subtrees += 1
                    kids.append(-1)
                    continue
                kids.append(c)
                stack.append((c, part))
            child_of[node] = kids
    # keep a node when it holds a fragment or a kept child (children were visited after parents)
    keep = {}
    for node in reversed(order):
        kids = [c for c in child_of[node] if c >= 0 and keep.get(c, False)]
        child_of[node] = [c if c >= 0 and keep.get(c, False) else -1 for c in child_of[node]]
        keep[node] = bool(kept_frags[node]) or bool(kids)
    # emit the kept nodes in preorder (children after parents)
    new_id = {}
    emit = []
    stack = [0] if k and keep.get(0, False) else []
    while stack:
        node = stack.pop()
        new_id[node] = len(emit)
        emit.append(node)
        for c in reversed(child_of[node]):
            if c >= 0:
                stack.append(c)
    m = len(emit)
    planes = np.ascontiguousarray(L.planes[emit]) if m else np.zeros((0, 4))
    children = np.full((m, 2), -1, np.int32)
    node_polys = np.zeros((m, 3), np.int64)
    verts, off, src, orig = [], [0], [], []
    for i, node in enumerate(emit):
        for side in (0, 1):
            c = child_of[node][side]
            children[i, side] = new_id[c] if c >= 0 else -1
        frags = sorted(kept_frags[node], key=lambda x: not x[2])
        node_polys[i] = (len(src), sum(1 for x in frags if x[2]), sum(1 for x in frags if not x[2]))
        for f, poly, _ in frags:
            verts.append(poly)
            off.append(off[-1] + len(poly))
            src.append(int(L.frag_src[f]))
            orig.append(f)
    frag_verts = np.ascontiguousarray(np.concatenate(verts)) if verts else np.zeros((0, 3))
    frag_off = np.array(off, np.int64)
    sub_box = subtree_boxes(children, node_polys, frag_off, frag_verts) if m else np.zeros((0, 6))
    fields = L._asdict()
    fields.update(planes=planes, children=children, node_polys=node_polys, sub_box=np.ascontiguousarray(sub_box),
                  frag_off=frag_off, frag_verts=frag_verts, frag_src=np.array(src, np.int64),
                  params=L.params.copy())
    stats.update(nodes_visited=visited, nodes_kept=m, subtrees_cut=cut_subtrees, fragments_tested=tested,
                 fragments_kept=len(src), fragments_clipped=clipped, source_fragment=np.array(orig, np.int64),
                 seconds=time.perf_counter() - t0)
    return fields, stats
