"""Culling volumes of the painter: the view frustum, and the beams through portals of the cells an
eye sees (Teller and Séquin, SIGGRAPH 1991; Luebke and Georges, I3D 1995)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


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
        return frustum_volume(camera) + (fallback,)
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
            return frustum_volume(camera) + (fallback,)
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


def frustum_volume(camera):
    planes = frustum_planes(camera)
    box = np.array([[-np.inf, -np.inf, -np.inf, np.inf, np.inf, np.inf]])
    return box, np.ascontiguousarray(planes), np.array([0, len(planes)], np.int64)
