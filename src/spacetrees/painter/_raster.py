"""Compiled painter's algorithm over a BSP tree, span filling, view-volume culling, and a z-buffer oracle.

* Drawing order: the tree's in-order walk (:mod:`spacetrees.bsp._traverse`, Fuchs, Kedem
  and Naylor, SIGGRAPH 1980): at each node the sign of ``Ax + By + Cz + D`` at the viewpoint picks
  the farther child (drawn first, back to front) or the nearer one (front to back). Backface culling
  uses the same sign.
* Rasteriser: convex polygons, clipped against the near plane, filled at pixel centres with edge
  functions (Pineda, "A Parallel Algorithm for Polygon Rasterization", SIGGRAPH 1988) and the
  top-left fill rule; each edge function is evaluated from the lexicographically smaller endpoint,
  so two polygons sharing an edge get exactly opposite values and neither overlap nor leave gaps.
* Span filling (front to back): each scanline keeps its filled pixels as a skip list (``nxt[r, c]``
  is the first open column at or after ``c``, with path halving), so a polygon only touches open
  pixels; a subtree whose bounding box projects onto filled pixels only is skipped, and drawing
  stops when the image is full.
* Culling volumes: a list of convex volumes (an axis box and inward planes each): the view frustum,
  or one beam per cell seen through portals (Teller and Séquin, "Visibility Preprocessing for
  Interactive Walkthroughs", SIGGRAPH 1991; Luebke and Georges, "Portals and Mirrors", I3D 1995). A
  subtree (and a polygon) is skipped when its bounding box misses every volume.
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel
from ..bsp._build import empty_box, grow_box
from ..bsp._traverse import node_fragment, push_node, walk_pop, walk_stack

# counters
C_NODES, C_NODES_CULLED, C_NODES_OCCLUDED, C_POLYS, C_BACKFACE, C_OUTSIDE, C_DRAWN, C_HIDDEN, C_PIXELS, C_FULL = range(10)
N_COUNTERS = 10
PAINTER, SPANS, ZBUFFER = 0, 1, 2


@kernel
def _find(nxt, r, c):
    """First open column at or after ``c`` on scanline ``r`` (``w`` when none), with path halving."""
    while nxt[r, c] != c:
        nc = nxt[r, c]
        nxt[r, c] = nxt[r, nc]
        c = nc
    return c


@kernel
def _lex_less2(ax, ay, bx, by):
    if ax != bx:
        return ax < bx
    return ay < by


@kernel
def _to_camera(x, y, z, cam):
    px = x - cam[0]
    py = y - cam[1]
    pz = z - cam[2]
    cz = px * cam[3] + py * cam[4] + pz * cam[5]
    cx = px * cam[6] + py * cam[7] + pz * cam[8]
    cy = px * cam[9] + py * cam[10] + pz * cam[11]
    return cx, cy, cz


@kernel
def _prepare(verts, start, n, cam, w, h, qx, qy, qz, sxs, sys_):
    """Near-clip polygon ``verts[start:start+n]`` in camera space and project it; returns the vertex
    count of the clipped polygon, with screen coordinates in ``sxs, sys_``."""
    znear = cam[14]
    n_in = 0
    for i in range(n):
        cx, cy, cz = _to_camera(verts[start + i, 0], verts[start + i, 1], verts[start + i, 2], cam)
        qx[i] = cx
        qy[i] = cy
        qz[i] = cz
        if cz >= znear:
            n_in += 1
    m = 0
    if n_in == n:
        for i in range(n):
            sxs[i] = qx[i]
            sys_[i] = qy[i]
            qz[n + i] = qz[i]
        m = n
    elif n_in == 0:
        return 0
    else:
        # Sutherland-Hodgman against z >= znear; results in sxs, sys_ (camera x, y) and qz[n + ...] (z)
        for i in range(n):
            j = (i + 1) % n
            zi = qz[i]
            zj = qz[j]
            if zi >= znear:
                sxs[m] = qx[i]
                sys_[m] = qy[i]
                qz[n + m] = zi
                m += 1
            if (zi >= znear) != (zj >= znear):
                # canonical endpoint order
                if zi < zj or (zi == zj and _lex_less2(qx[i], qy[i], qx[j], qy[j])):
                    a = i
                    b = j
                else:
                    a = j
                    b = i
                t = (znear - qz[a]) / (qz[b] - qz[a])
                sxs[m] = qx[a] + t * (qx[b] - qx[a])
                sys_[m] = qy[a] + t * (qy[b] - qy[a])
                qz[n + m] = znear
                m += 1
    for i in range(m):
        z = qz[n + i]
        sxs[i] = (sxs[i] / (z * cam[12]) + 1.0) * 0.5 * w
        sys_[i] = (1.0 - sys_[i] / (z * cam[13])) * 0.5 * h
    return m


@kernel
def _edges(sxs, sys_, m, base, ebx, eby, eex, eey, ek, einc):
    """Edge functions of the convex screen polygon ``(sxs, sys_)[:m]`` into rows ``base..base+m-1``;
    returns ``(ok, xmin, xmax, ymin, ymax)`` (``ok`` False for a polygon of zero area)."""
    area = 0.0
    xmin = np.inf
    xmax = -np.inf
    ymin = np.inf
    ymax = -np.inf
    for i in range(m):
        j = (i + 1) % m
        area += sxs[i] * sys_[j] - sxs[j] * sys_[i]
        xmin = min(xmin, sxs[i])
        xmax = max(xmax, sxs[i])
        ymin = min(ymin, sys_[i])
        ymax = max(ymax, sys_[i])
    if not (area > 0.0 or area < 0.0):
        return False, xmin, xmax, ymin, ymax
    sgn = 1.0 if area > 0.0 else -1.0
    for i in range(m):
        j = (i + 1) % m
        e = base + i
        if _lex_less2(sxs[i], sys_[i], sxs[j], sys_[j]):
            ebx[e] = sxs[i]
            eby[e] = sys_[i]
            eex[e] = sxs[j] - sxs[i]
            eey[e] = sys_[j] - sys_[i]
            ek[e] = sgn
        else:
            ebx[e] = sxs[j]
            eby[e] = sys_[j]
            eex[e] = sxs[i] - sxs[j]
            eey[e] = sys_[i] - sys_[j]
            ek[e] = -sgn
        # directed edge in the counter-clockwise orientation: its boundary belongs to the polygon
        # when it is a "top" or "left" edge of this fixed convention
        ddx = sgn * (sxs[j] - sxs[i])
        ddy = sgn * (sys_[j] - sys_[i])
        einc[e] = ddy < 0.0 or (ddy == 0.0 and ddx > 0.0)
    return True, xmin, xmax, ymin, ymax


@inline_kernel
def _pixel_depth(px, py, w, h, cam, pa, pb, pc, pd):
    """Distance along the view axis of the plane ``pa x + pb y + pc z + pd = 0`` on the ray through the
    image point ``(px, py)`` (the exact ray/plane distance; ``inf`` for a plane along the ray)."""
    dxr = cam[3] + ((2.0 * px / w) - 1.0) * cam[12] * cam[6] + (1.0 - 2.0 * py / h) * cam[13] * cam[9]
    dyr = cam[4] + ((2.0 * px / w) - 1.0) * cam[12] * cam[7] + (1.0 - 2.0 * py / h) * cam[13] * cam[10]
    dzr = cam[5] + ((2.0 * px / w) - 1.0) * cam[12] * cam[8] + (1.0 - 2.0 * py / h) * cam[13] * cam[11]
    den = pa * dxr + pb * dyr + pc * dzr
    return -(pa * cam[0] + pb * cam[1] + pc * cam[2] + pd) / den if den != 0.0 else np.inf


@kernel
def _raster(sxs, sys_, m, txs, tys, mt, w, h, kind, image, ids, cr, cg, cb, tid, nxt, zbuf, cam, pa, pb, pc, pd,
            ebx, eby, eex, eey, ek, einc, row_open, zfill=False):
    """Fill the convex screen polygon ``(sxs, sys_)[:m]``, intersected with the convex polygon
    ``(txs, tys)[:mt]`` when ``mt > 0`` (one original triangle of a merged polygon); returns the number
    of pixels written. With ``zfill`` (painter and span kinds) each pixel written also gets its depth
    on the plane ``(pa, pb, pc, pd)`` in ``zbuf``."""
    if m < 3 or (mt > 0 and mt < 3):
        return 0
    ok, xmin, xmax, ymin, ymax = _edges(sxs, sys_, m, 0, ebx, eby, eex, eey, ek, einc)
    if not ok:
        return 0
    ne = m
    if mt > 0:
        ok, x2, x3, y2, y3 = _edges(txs, tys, mt, m, ebx, eby, eex, eey, ek, einc)
        if not ok:
            return 0
        xmin = max(xmin, x2)
        xmax = min(xmax, x3)
        ymin = max(ymin, y2)
        ymax = min(ymax, y3)
        ne = m + mt
    c0f = max(0.0, np.ceil(xmin - 0.5))
    c1f = min(w - 1.0, np.floor(xmax - 0.5))
    r0f = max(0.0, np.ceil(ymin - 0.5))
    r1f = min(h - 1.0, np.floor(ymax - 0.5))
    if c0f > c1f or r0f > r1f:
        return 0
    c0 = int(c0f)
    c1 = int(c1f)
    r0 = int(r0f)
    r1 = int(r1f)
    written = 0
    for r in range(r0, r1 + 1):
        py = r + 0.5
        if kind == SPANS:
            c = _find(nxt, r, c0)
        else:
            c = c0
        while c <= c1:
            px = c + 0.5
            inside = True
            for i in range(ne):
                val = ek[i] * (eex[i] * (py - eby[i]) - eey[i] * (px - ebx[i]))
                if val < 0.0 or (val == 0.0 and not einc[i]):
                    inside = False
                    break
            if inside:
                write = True
                if kind == ZBUFFER:
                    depth = _pixel_depth(px, py, w, h, cam, pa, pb, pc, pd)
                    if not (depth < zbuf[r, c]) or not (depth > 0.0):
                        write = False
                    else:
                        zbuf[r, c] = depth
                elif zfill:
                    # the painter's z-fill: depth written with the colour, never tested
                    zbuf[r, c] = _pixel_depth(px, py, w, h, cam, pa, pb, pc, pd)
                if write:
                    image[r, c, 0] = cr
                    image[r, c, 1] = cg
                    image[r, c, 2] = cb
                    ids[r, c] = tid
                    written += 1
                    if kind == SPANS:
                        nxt[r, c] = c + 1
                        row_open[r] -= 1
            if kind == SPANS:
                c = _find(nxt, r, c + 1)
            else:
                c += 1
    return written


@kernel
def _scratch(size):
    """Scratch arrays of the rasteriser for polygons of fewer than ``size`` vertices (near-clipping adds
    one): camera-space ``qx, qy`` (``size``), and ``qz``, screen ``sxs, sys_`` and the edge functions
    ``ebx, eby, eex, eey, ek, einc`` of two polygons (``2 * size`` each)."""
    return (np.empty(size), np.empty(size), np.empty(2 * size), np.empty(2 * size), np.empty(2 * size),
            np.empty(2 * size), np.empty(2 * size), np.empty(2 * size), np.empty(2 * size), np.empty(2 * size),
            np.empty(2 * size, np.bool_))


@kernel
def _box_in_volumes(lo0, lo1, lo2, hi0, hi1, hi2, vol_box, vol_planes, vol_off):
    """True when the box meets (conservatively) at least one culling volume."""
    for v in range(vol_box.shape[0]):
        a0 = max(lo0, vol_box[v, 0])
        a1 = max(lo1, vol_box[v, 1])
        a2 = max(lo2, vol_box[v, 2])
        b0 = min(hi0, vol_box[v, 3])
        b1 = min(hi1, vol_box[v, 4])
        b2 = min(hi2, vol_box[v, 5])
        if a0 > b0 or a1 > b1 or a2 > b2:
            continue
        inside = True
        for q in range(vol_off[v], vol_off[v + 1]):
            a = vol_planes[q, 0]
            b = vol_planes[q, 1]
            c = vol_planes[q, 2]
            s = vol_planes[q, 3]
            s += a * (b0 if a > 0.0 else a0)
            s += b * (b1 if b > 0.0 else a1)
            s += c * (b2 if c > 0.0 else a2)
            if s < 0.0:
                inside = False
                break
        if inside:
            return True
    return False


@kernel
def _box_occluded(box, node, cam, w, h, nxt):
    """True when the projection of the box covers no open pixel centre (span filling)."""
    xmin = np.inf
    xmax = -np.inf
    ymin = np.inf
    ymax = -np.inf
    for corner in range(8):
        x = box[node, 3] if corner & 1 else box[node, 0]
        y = box[node, 4] if corner & 2 else box[node, 1]
        z = box[node, 5] if corner & 4 else box[node, 2]
        cx, cy, cz = _to_camera(x, y, z, cam)
        if not cz > cam[14]:
            return False
        sx = (cx / (cz * cam[12]) + 1.0) * 0.5 * w
        sy = (1.0 - cy / (cz * cam[13])) * 0.5 * h
        xmin = min(xmin, sx)
        xmax = max(xmax, sx)
        ymin = min(ymin, sy)
        ymax = max(ymax, sy)
    # one pixel of margin for rounding
    c0f = max(0.0, np.ceil(xmin - 1.5))
    c1f = min(w - 1.0, np.floor(xmax + 0.5))
    r0f = max(0.0, np.ceil(ymin - 1.5))
    r1f = min(h - 1.0, np.floor(ymax + 0.5))
    if c0f > c1f or r0f > r1f:
        return True
    c0 = int(c0f)
    c1 = int(c1f)
    for r in range(int(r0f), int(r1f) + 1):
        if _find(nxt, r, c0) <= c1:
            return False
    return True


@kernel
def paint(planes, children, node_polys, sub_box, frag_off, frag_verts, frag_color, frag_src, poly_toff, poly_tris,
          prim_ids, tris, cam, w, h, kind, cull, use_vol, vol_box, vol_planes, vol_off, depth, max_verts, image, ids,
          counters, zfill, zbuf):
    """Draw the tree into ``image`` / ``ids`` without a z-buffer (but filling one when ``zfill``).

    Parameters
    ----------
    planes, children, node_polys, sub_box, frag_off, frag_verts
        The tree.
    frag_color : (F, 3) float64
        Base colour of each fragment (0..255).
    frag_src, poly_toff, poly_tris, prim_ids
        Polygon of each fragment, its triangles (rows of ``tris``) and their scene ids: the id written
        to ``ids``. A fragment of a merged polygon is drawn as its intersection with each of the
        polygon's triangles in turn (the same rasteriser and fill rule), so every pixel gets the
        original triangle the z-buffer would give it.
    tris : (m, 9) float64
        The triangles.
    cam : (16,) float64
        ``eye, forward, right, up, tan(fov/2)*aspect, tan(fov/2), znear``.
    w, h : int
        Image size.
    kind : int
        ``PAINTER`` (back to front, overwrite) or ``SPANS`` (front to back into open spans only).
    cull : bool
        Backface culling by the node's sign test.
    use_vol : bool
        Skip subtrees and polygons outside every culling volume ``vol_box, vol_planes, vol_off``.
    depth, max_verts : int
        Tree depth and largest fragment vertex count (size the scratch arrays).
    image : (h, w, 3) uint8
    ids : (h, w) int64
        Outputs (filled with the background by the caller).
    counters : (N_COUNTERS,) int64
        Work counters (see the module constants).
    zfill : bool
        Write each drawn pixel's depth (distance along the view axis on the node's plane) into ``zbuf``
        as its colour is written, never testing it: the z-buffer later dynamic objects are drawn
        against (:mod:`spacetrees.painter._monsters`).
    zbuf : (h, w) float64, or (1, 1) when not ``zfill``
        Filled with ``inf`` by the caller.
    """
    k = planes.shape[0]
    if k == 0:
        return
    qx, qy, qz, sxs, sys_, ebx, eby, eex, eey, ek, einc = _scratch(max_verts + 4)
    frag_box = np.empty((1, 6))
    txs = np.empty(8)
    tys = np.empty(8)
    tv = np.empty((3, 3))
    nxt = np.empty((h if kind == SPANS else 1, w + 1), np.int64)
    row_open = np.zeros(h, np.int64)
    open_total = 0
    if kind == SPANS:
        for r in range(h):
            for c in range(w + 1):
                nxt[r, c] = c
            row_open[r] = w
        open_total = w * h
    front_to_back = kind == SPANS
    stack, sp = walk_stack(depth)
    while sp > 0:
        node, own, s, sp = walk_pop(planes, cam, stack, sp)
        if own:
            for q in range(node_polys[node, 1] + node_polys[node, 2]):
                f, facing = node_fragment(node_polys, node, q, s, front_to_back)
                counters[C_POLYS] += 1
                if cull and not facing:
                    counters[C_BACKFACE] += 1
                    continue
                a = frag_off[f]
                nv = frag_off[f + 1] - a
                if use_vol:
                    empty_box(frag_box, 0)
                    grow_box(frag_box, 0, frag_verts, a, a + nv)
                    if not _box_in_volumes(frag_box[0, 0], frag_box[0, 1], frag_box[0, 2], frag_box[0, 3],
                                           frag_box[0, 4], frag_box[0, 5], vol_box, vol_planes, vol_off):
                        counters[C_OUTSIDE] += 1
                        continue
                m = _prepare(frag_verts, a, nv, cam, w, h, qx, qy, qz, sxs, sys_)
                # headlight shading: |cos| between the plane normal and the view axis
                shade = abs(planes[node, 0] * cam[3] + planes[node, 1] * cam[4] + planes[node, 2] * cam[5])
                shade = 0.25 + 0.75 * shade
                cr = np.uint8(min(255.0, frag_color[f, 0] * shade))
                cg = np.uint8(min(255.0, frag_color[f, 1] * shade))
                cb = np.uint8(min(255.0, frag_color[f, 2] * shade))
                poly = frag_src[f]
                t0 = poly_toff[poly]
                if poly_toff[poly + 1] - t0 == 1:
                    px = _raster(sxs, sys_, m, txs, tys, 0, w, h, kind, image, ids, cr, cg, cb,
                                 prim_ids[poly_tris[t0]], nxt, zbuf, cam, planes[node, 0], planes[node, 1],
                                 planes[node, 2], planes[node, 3], ebx, eby, eex, eey, ek, einc, row_open, zfill)
                else:
                    px = 0
                    if m >= 3:
                        for qt in range(t0, poly_toff[poly + 1]):
                            row = poly_tris[qt]
                            for q in range(3):
                                tv[q, 0] = tris[row, 3 * q]
                                tv[q, 1] = tris[row, 3 * q + 1]
                                tv[q, 2] = tris[row, 3 * q + 2]
                            mt = _prepare(tv, 0, 3, cam, w, h, qx, qy, qz, txs, tys)
                            if mt >= 3:
                                px += _raster(sxs, sys_, m, txs, tys, mt, w, h, kind, image, ids, cr, cg, cb,
                                              prim_ids[row], nxt, zbuf, cam, planes[node, 0], planes[node, 1],
                                              planes[node, 2], planes[node, 3], ebx, eby, eex, eey, ek, einc,
                                              row_open, zfill)
                if px > 0:
                    counters[C_DRAWN] += 1
                    counters[C_PIXELS] += px
                    if kind == SPANS:
                        open_total -= px
                        if open_total == 0:
                            counters[C_FULL] = 1
                            return
                else:
                    counters[C_HIDDEN] += 1
            continue
        counters[C_NODES] += 1
        if use_vol and not _box_in_volumes(sub_box[node, 0], sub_box[node, 1], sub_box[node, 2], sub_box[node, 3],
                                           sub_box[node, 4], sub_box[node, 5], vol_box, vol_planes, vol_off):
            counters[C_NODES_CULLED] += 1
            continue
        if kind == SPANS and _box_occluded(sub_box, node, cam, w, h, nxt):
            counters[C_NODES_OCCLUDED] += 1
            continue
        sp = push_node(children, node, s, front_to_back, stack, sp)


@kernel
def zbuffer(tris, tri_ids, colors, cam, w, h, cull, image, ids):
    """Reference z-buffer rendering of triangles (the oracle of the painter's tests).

    Each pixel keeps the triangle with the smallest distance along its pixel ray (the exact
    ray/plane distance, not an interpolated one); the same rasteriser and fill rule as the painter.
    Backface culling (``cull``) uses each triangle's own plane.
    """
    zb = np.full((h, w), np.inf)
    zbuffer_range(tris, 0, tris.shape[0], tri_ids, colors, cam, w, h, cull, image, ids, zb)
    return zb


@kernel
def zbuffer_range(tris, lo, hi, tri_ids, colors, cam, w, h, cull, image, ids, zb):
    """Draw triangles ``tris[lo:hi]`` into ``image`` / ``ids`` with a z-buffer test against ``zb``
    (and update it): the loop of :func:`zbuffer` over a range, for objects drawn over a depth image
    that is already there. Returns ``(triangles that wrote a pixel, pixels written)``."""
    qx, qy, qz, sxs, sys_, ebx, eby, eex, eey, ek, einc = _scratch(8)
    nxt = np.empty((1, 1), np.int64)
    row_open = np.zeros(1, np.int64)
    verts = np.empty((3, 3))
    drawn = 0
    pixels = 0
    for j in range(lo, hi):
        for q in range(3):
            verts[q, 0] = tris[j, 3 * q]
            verts[q, 1] = tris[j, 3 * q + 1]
            verts[q, 2] = tris[j, 3 * q + 2]
        ux = verts[1, 0] - verts[0, 0]
        uy = verts[1, 1] - verts[0, 1]
        uz = verts[1, 2] - verts[0, 2]
        vx = verts[2, 0] - verts[0, 0]
        vy = verts[2, 1] - verts[0, 1]
        vz = verts[2, 2] - verts[0, 2]
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
        ln = np.sqrt(nx * nx + ny * ny + nz * nz)
        if not ln > 0.0:
            continue
        nx /= ln
        ny /= ln
        nz /= ln
        d = -(nx * verts[0, 0] + ny * verts[0, 1] + nz * verts[0, 2])
        s = nx * cam[0] + ny * cam[1] + nz * cam[2] + d
        if cull and not s > 0.0:
            continue
        m = _prepare(verts, 0, 3, cam, w, h, qx, qy, qz, sxs, sys_)
        shade = 0.25 + 0.75 * abs(nx * cam[3] + ny * cam[4] + nz * cam[5])
        cr = np.uint8(min(255.0, colors[j, 0] * shade))
        cg = np.uint8(min(255.0, colors[j, 1] * shade))
        cb = np.uint8(min(255.0, colors[j, 2] * shade))
        px = _raster(sxs, sys_, m, sxs, sys_, 0, w, h, ZBUFFER, image, ids, cr, cg, cb, tri_ids[j], nxt, zb, cam,
                     nx, ny, nz, d, ebx, eby, eex, eey, ek, einc, row_open, False)
        if px > 0:
            drawn += 1
            pixels += px
    return drawn, pixels
