"""The painter's renderer over a BSP tree, its culling volumes (view frustum, portal beams), and the
z-buffer oracle it is tested against."""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from . import _paint


class Painting(NamedTuple):
    """Result of :func:`paint` with ``full=True``.

    Attributes
    ----------
    image : (h, w, 3) uint8
        The picture.
    ids : (h, w) int64
        Scene triangle index drawn at each pixel, -1 for the background.
    stats : dict
        Work counters: ``nodes_visited`` / ``nodes_total``, ``nodes_culled`` (subtrees outside every
        culling volume), ``nodes_occluded`` (subtrees behind filled spans), ``polygons_total``,
        ``polygons_visited``, ``backface_culled``, ``outside_volume``, ``drawn``, ``hidden`` (facing
        polygons that found no open pixel), ``skipped`` (``polygons_total - drawn``), ``pixels``,
        ``image_full``, ``seconds``, and for portals ``cells_visible`` / ``cells_total``, ``beams``.
    """

    image: np.ndarray
    ids: np.ndarray
    stats: dict


class Cells(NamedTuple):
    """Cells and portals of an architectural scene.

    Attributes
    ----------
    boxes : (c, 6) float64
        Axis box ``lo, hi`` of each cell (cells may share faces; together they hold the scene).
    portal_cells : (p, 2) int64
        The two cells each portal joins.
    portal_polys : (p, q, 3) float64
        Each portal as a convex planar polygon (the opening seen from either cell).
    """

    boxes: np.ndarray
    portal_cells: np.ndarray
    portal_polys: np.ndarray


def camera_array(camera, znear):
    """The (16,) camera parameters of the compiled painter."""
    half = np.tan(np.radians(camera.fov) / 2)
    cam = np.zeros(16)
    cam[0:3] = camera.eye
    cam[3:6] = camera.forward
    cam[6:9] = camera.right
    cam[9:12] = camera.true_up
    cam[12] = half * camera.width / camera.height
    cam[13] = half
    cam[14] = znear
    return cam


def _diag(tree):
    L = tree.layout
    if len(L.sub_box) == 0:
        return 1.0
    b = L.sub_box[0]
    return max(float(np.linalg.norm(b[3:] - b[:3])), 1e-12)


def frustum_planes(camera, pad=1e-3):
    """(5, 4) inward planes ``n.x + d >= 0`` of the (slightly widened) view frustum: the four sides
    and ``z >= 0`` along the view axis."""
    half = np.tan(np.radians(camera.fov) / 2) * (1 + pad)
    hx = half * camera.width / camera.height
    f, r, u, e = camera.forward, camera.right, camera.true_up, camera.eye
    normals = [r + hx * f, -r + hx * f, u + half * f, -u + half * f, f]
    out = np.array([[*n, -float(np.dot(n, e))] for n in normals])
    out[:, :3] /= np.linalg.norm(out[:, :3], axis=1, keepdims=True)
    out[:, 3] = -np.sum(out[:, :3] * e, axis=1)
    return out


def _clip_polygon(poly, planes):
    """Sutherland-Hodgman clip of a convex polygon by inward planes (``n.x + d >= 0``)."""
    pts = [np.asarray(p, float) for p in poly]
    for pl in planes:
        if len(pts) < 3:
            return []
        out = []
        n = len(pts)
        for i in range(n):
            p, q = pts[i], pts[(i + 1) % n]
            sp = float(np.dot(pl[:3], p) + pl[3])
            sq = float(np.dot(pl[:3], q) + pl[3])
            if sp >= 0:
                out.append(p)
            if (sp >= 0) != (sq >= 0):
                out.append(p + (q - p) * (sp / (sp - sq)))
        pts = out
    return pts if len(pts) >= 3 else []


def _beam(eye, poly, pad):
    """Inward planes of the beam from ``eye`` through the convex polygon ``poly`` (beyond it), or
    ``None`` when the eye lies (nearly) in the polygon's plane."""
    poly = np.asarray(poly, float)
    c = poly.mean(axis=0)
    n = np.cross(poly[1] - poly[0], poly[2] - poly[0])
    for i in range(2, len(poly) - 1):
        if np.linalg.norm(n) > 0:
            break
        n = np.cross(poly[i] - poly[0], poly[i + 1] - poly[0])
    ln = np.linalg.norm(n)
    if not ln > 0:
        return None
    n /= ln
    d = -float(np.dot(n, c))
    se = float(np.dot(n, eye) + d)
    if abs(se) <= pad:
        return None
    if se > 0:  # inside = the far side of the portal
        n, d = -n, -d
    planes = [[*n, d + pad]]
    for i in range(len(poly)):
        p, q = poly[i], poly[(i + 1) % len(poly)]
        m = np.cross(p - eye, q - eye)
        lm = np.linalg.norm(m)
        if not lm > 0:
            continue
        m /= lm
        if np.dot(m, c - eye) < 0:
            m = -m
        planes.append([*m, -float(np.dot(m, eye)) + pad])
    return np.array(planes)


def portal_volumes(cells, camera, pad, max_beams=4096):
    """Culling volumes of the cells seen from ``camera`` through portals.

    Starting with the view frustum in the camera's cell, each portal of a reached cell is clipped by
    the current volume; when something is left, the neighbour cell is reached with the beam from the
    eye through what is left (planes through the eye and each edge of the clipped portal, and the
    portal's own plane), recursively along paths without repeated cells. This is the cell-to-cell
    visibility of Teller and Séquin (1991) evaluated for one eye point, in the simple form of Luebke
    and Georges (1995).

    Returns
    -------
    vol_box : (v, 6) float64
    vol_planes : (P, 4) float64
    vol_off : (v+1,) int64
    info : dict
        ``cells_visible``, ``cells_total``, ``beams``, ``fallback`` (True when the eye is in no cell
        or the beam budget ran out: the whole frustum is used instead).
    """
    eye = camera.eye
    boxes = np.asarray(cells.boxes, float)
    frustum = frustum_planes(camera)
    inside = np.all((boxes[:, :3] - pad <= eye) & (eye <= boxes[:, 3:] + pad), axis=1)
    n_cells = len(boxes)
    fallback = dict(cells_visible=n_cells, cells_total=n_cells, beams=1, fallback=True)
    if not inside.any():
        return _frustum_volume(camera) + (fallback,)
    start = int(np.flatnonzero(inside)[0])
    adj = [[] for _ in range(n_cells)]
    for p, (a, b) in enumerate(np.asarray(cells.portal_cells)):
        adj[a].append((p, b))
        adj[b].append((p, a))
    vols = []
    stack = [(start, frustum, (start,))]
    while stack:
        cell, planes, path = stack.pop()
        vols.append((cell, planes))
        if len(vols) > max_beams:
            return _frustum_volume(camera) + (fallback,)
        for p, other in adj[cell]:
            if other in path:
                continue
            clipped = _clip_polygon(cells.portal_polys[p], planes)
            if not clipped:
                continue
            beam = _beam(eye, clipped, pad)
            stack.append((other, planes if beam is None else beam, path + (other,)))
    vol_box = np.array([boxes[c] + np.array([-pad] * 3 + [pad] * 3) for c, _ in vols])
    vol_off = np.zeros(len(vols) + 1, np.int64)
    vol_off[1:] = np.cumsum([len(p) for _, p in vols])
    vol_planes = np.ascontiguousarray(np.concatenate([p for _, p in vols]))
    info = dict(cells_visible=len({c for c, _ in vols}), cells_total=n_cells, beams=len(vols), fallback=False)
    return vol_box, vol_planes, vol_off, info


def _frustum_volume(camera):
    planes = frustum_planes(camera)
    box = np.array([[-np.inf, -np.inf, -np.inf, np.inf, np.inf, np.inf]])
    return box, np.ascontiguousarray(planes), np.array([0, len(planes)], np.int64)


def paint(tree, camera, *, order="back_to_front", cull=True, frustum=False, portals=None, full=False):
    """Draw a static scene from ``camera`` by traversing its BSP tree, with no z-buffer.

    Parameters
    ----------
    tree : BSPTree
    camera : Camera
    order : {"back_to_front", "front_to_back"}
        The painter's algorithm (farther child first, every polygon drawn over what is behind it),
        or front to back with span filling (each pixel written once, by the nearest polygon; subtrees
        behind filled pixels are skipped; drawing stops when the image is full).
    cull : bool
        Backface culling by the node's sign test (polygons facing away are not drawn).
    frustum : bool
        Skip every subtree (and polygon) whose bounding box lies outside the view frustum.
    portals : Cells or bool, optional
        Cells and portals (``True``: those of the tree's scene, e.g. the ``"building"`` scene):
        only the cells seen through portals are drawn, each within the beam of its portals.
    full : bool
        Return a :class:`Painting` (image, triangle ids, counters) instead of the image alone.

    Returns
    -------
    (h, w, 3) uint8 or Painting
    """
    from ..camera import Camera
    from ._tree import BSPTree

    if not isinstance(tree, BSPTree):
        raise TypeError(f"tree must be a spacetrees.BSPTree, got {type(tree).__name__}")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a spacetrees.Camera, got {type(camera).__name__}")
    kinds = {"back_to_front": _paint.PAINTER, "front_to_back": _paint.SPANS}
    if order not in kinds:
        raise ValueError(f"order must be one of {tuple(kinds)}, got {order!r}")
    t0 = time.perf_counter()
    L = tree.layout
    diag = _diag(tree)
    znear = 1e-4 * diag
    cam = camera_array(camera, znear)
    w, h = camera.width, camera.height
    extra = {}
    if portals is not None and portals is not False:
        cells = getattr(tree.scene, "cells", None) if portals is True else portals
        if cells is None:
            raise ValueError("portals=True needs a scene with cells and portals (e.g. demo_scene('building'))")
        vol_box, vol_planes, vol_off, extra = portal_volumes(cells, camera, 1e-6 * diag)
        use_vol = True
    elif frustum:
        vol_box, vol_planes, vol_off = _frustum_volume(camera)
        use_vol = True
    else:
        vol_box, vol_planes, vol_off = np.zeros((0, 6)), np.zeros((0, 4)), np.zeros(1, np.int64)
        use_vol = False
    colors, tris = tree._paint_arrays()
    image = np.zeros((h, w, 3), np.uint8)
    ids = np.full((h, w), -1, np.int64)
    counters = np.zeros(_paint.N_COUNTERS, np.int64)
    _paint.paint(L.planes, L.children, L.node_polys, L.sub_box, L.frag_off, L.frag_verts, colors, L.frag_src,
                 L.poly_toff, L.poly_tris, L.prim_ids, tris, cam, w, h, kinds[order], bool(cull), use_vol, vol_box,
                 vol_planes, vol_off, max(tree.depth, 1), int(L.params[4]), image, ids, counters)
    if not full:
        return image
    c = counters
    stats = {
        "order": order,
        "nodes_total": len(L.planes), "nodes_visited": int(c[_paint.C_NODES]),
        "nodes_culled": int(c[_paint.C_NODES_CULLED]), "nodes_occluded": int(c[_paint.C_NODES_OCCLUDED]),
        "polygons_total": tree.n_fragments, "polygons_visited": int(c[_paint.C_POLYS]),
        "backface_culled": int(c[_paint.C_BACKFACE]), "outside_volume": int(c[_paint.C_OUTSIDE]),
        "drawn": int(c[_paint.C_DRAWN]), "hidden": int(c[_paint.C_HIDDEN]),
        "skipped": tree.n_fragments - int(c[_paint.C_DRAWN]), "pixels": int(c[_paint.C_PIXELS]),
        "image_full": bool(c[_paint.C_FULL]), "seconds": time.perf_counter() - t0,
    }
    stats.update(extra)
    return Painting(image, ids, stats)


def zbuffer_render(scene, camera, cull=True, dtype=np.float64):
    """Reference z-buffer rendering of ``scene``'s triangles (the painter's test oracle).

    Returns
    -------
    image : (h, w, 3) uint8
    ids : (h, w) int64
        Scene triangle per pixel, -1 for the background.
    depth : (h, w) float64
        Distance along the view axis of the surface drawn (``inf`` for the background).
    """
    from ._tree import _palette

    tris = np.ascontiguousarray(scene.vertices[scene.faces].reshape(-1, 9).astype(dtype).astype(np.float64))
    lo, hi = scene.bounds if scene.n_triangles else (np.zeros(3), np.ones(3))
    znear = 1e-4 * max(float(np.linalg.norm(hi - lo)), 1e-12)
    cam = camera_array(camera, znear)
    palette = _palette(len(scene.names))
    colors = np.ascontiguousarray(palette[np.minimum(scene.geom, len(palette) - 1)].reshape(-1, 3))
    image = np.zeros((camera.height, camera.width, 3), np.uint8)
    ids = np.full((camera.height, camera.width), -1, np.int64)
    depth = _paint.zbuffer(tris, np.arange(len(tris), dtype=np.int64), colors, cam, camera.width, camera.height,
                           bool(cull), image, ids)
    return image, ids, depth
