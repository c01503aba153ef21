"""The painter's renderer over a BSP tree (:func:`paint`) and the z-buffer oracle it is tested
against (:func:`zbuffer_render`)."""

from __future__ import annotations

import time
import weakref
from typing import NamedTuple

import numpy as np

from ..bsp import BSPTree
from ..camera import Camera
from . import _monsters, _raster
from ._volumes import frustum_volume, portal_volumes


class Painting(NamedTuple):
    """Result of :func:`paint` with ``full=True``.

    Attributes
    ----------
    image : (h, w, 3) uint8
        The picture.
    ids : (h, w) int64
        Scene triangle index drawn at each pixel, -1 for the background; a pixel of a dynamic object
        holds ``n_triangles + row``, its triangles numbered after the scene's in the order given.
    stats : dict
        Work counters: ``nodes_visited`` / ``nodes_total``, ``nodes_culled`` (subtrees outside every
        culling volume), ``nodes_occluded`` (subtrees behind filled spans), ``polygons_total``,
        ``polygons_visited``, ``backface_culled``, ``outside_volume``, ``drawn``, ``hidden`` (facing
        polygons that found no open pixel), ``skipped`` (``polygons_total - drawn``), ``pixels``,
        ``image_full``, ``seconds``, and for portals ``cells_visible`` / ``cells_total``, ``beams``.
        With ``dynamic``: ``painter_seconds``, ``monster_seconds`` (placing and z-buffering the
        objects), ``monsters``, ``monsters_culled`` (boxes outside every culling volume),
        ``monster_triangles``, ``monster_drawn`` (triangles that wrote a pixel), ``monster_pixels``.
    depth : (h, w) float64 or None
        With ``depth=True``: distance along the view axis of the surface drawn at each pixel (``inf``
        for the background), as the painter filled it and the dynamic objects updated it.
    """

    image: np.ndarray
    ids: np.ndarray
    stats: dict
    depth: np.ndarray | None = None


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


def palette(n):
    """``n`` distinct, light base colours (0..255), by the golden-ratio hue walk."""
    import colorsys

    return np.array([colorsys.hsv_to_rgb((0.13 + 0.618034 * i) % 1.0, 0.45, 1.0) for i in range(max(n, 1))]) * 255.0


#: Per tree: the base colour of each fragment and the triangles in float64 (see :func:`_paint_arrays`).
_ARRAYS = weakref.WeakKeyDictionary()


def _paint_arrays(tree):
    """Per-fragment base colours (the polygon's object; merged polygons hold one object only) and
    the triangles in float64, cached per tree."""
    arrays = _ARRAYS.get(tree)
    if arrays is None:
        L = tree.layout
        first = tree.fragment_triangles
        geom = tree.scene.geom[first] if len(L.frag_src) else np.zeros(0, np.int64)
        colours = palette(len(tree.scene.names))
        colors = np.ascontiguousarray(colours[np.minimum(geom, len(colours) - 1)].reshape(-1, 3))
        arrays = _ARRAYS[tree] = (colors, np.ascontiguousarray(L.tris, dtype=np.float64))
    return arrays


def paint(tree, camera, *, order="back_to_front", cull=True, frustum=False, portals=None, full=False, dynamic=None,
          depth=False):
    """Draw a static scene from ``camera`` by traversing its BSP tree, with no z-buffer; and moving
    objects over it with one that the painter fills.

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
    dynamic : sequence of (Scene or trimesh.Trimesh, (4, 4) float), optional
        Moving objects ("monsters", the lecture's slide 19) and their object-to-world poses for this
        frame. The painter then writes each pixel's depth as it writes its colour (a z-fill: written,
        never tested), and the objects' triangles are drawn after it with an ordinary z-buffer test
        against that depth (Quake's world and its models, Abrash 1997), each object skipped when its
        box lies outside the culling volumes (the frustum, or the portals' beams with ``portals``).
        Backface culling (``cull``) applies to them too.
    depth : bool
        Also return the depth image: ``(image, depth)``, or the :class:`Painting`'s ``depth``.

    Returns
    -------
    (h, w, 3) uint8, or (image, (h, w) float64) with ``depth``, or Painting
    """
    if not isinstance(tree, BSPTree):
        raise TypeError(f"tree must be a spacetrees.BSPTree, got {type(tree).__name__}")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a spacetrees.Camera, got {type(camera).__name__}")
    kinds = {"back_to_front": _raster.PAINTER, "front_to_back": _raster.SPANS}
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
        vol_box, vol_planes, vol_off = frustum_volume(camera)
        use_vol = True
    else:
        vol_box, vol_planes, vol_off = np.zeros((0, 6)), np.zeros((0, 4)), np.zeros(1, np.int64)
        use_vol = False
    tm = time.perf_counter()
    placed = None if dynamic is None else _monsters.prepare_dynamic(dynamic, tree.scene.n_triangles)
    monster_seconds = time.perf_counter() - tm
    zfill = bool(depth) or placed is not None
    zbuf = np.full((h, w) if zfill else (1, 1), np.inf)
    colors, tris = _paint_arrays(tree)
    image = np.zeros((h, w, 3), np.uint8)
    ids = np.full((h, w), -1, np.int64)
    counters = np.zeros(_raster.N_COUNTERS, np.int64)
    _raster.paint(L.planes, L.children, L.node_polys, L.sub_box, L.frag_off, L.frag_verts, colors, L.frag_src,
                 L.poly_toff, L.poly_tris, L.prim_ids, tris, cam, w, h, kinds[order], bool(cull), use_vol, vol_box,
                 vol_planes, vol_off, max(tree.depth, 1), int(L.params[4]), image, ids, counters, zfill, zbuf)
    if placed is not None:
        tm = time.perf_counter()
        if not use_vol:
            vol_box, vol_planes, vol_off = frustum_volume(camera)
        dyn = np.zeros(3, np.int64)
        _monsters.draw_dynamic(placed.tris, placed.obj_off, placed.obj_box, placed.tri_ids, placed.colors, cam, w, h,
                               bool(cull), vol_box, vol_planes, vol_off, image, ids, zbuf, dyn)
        monster_seconds += time.perf_counter() - tm
    if not full:
        return (image, zbuf) if depth else image
    c = counters
    stats = {
        "order": order,
        "nodes_total": len(L.planes), "nodes_visited": int(c[_raster.C_NODES]),
        "nodes_culled": int(c[_raster.C_NODES_CULLED]), "nodes_occluded": int(c[_raster.C_NODES_OCCLUDED]),
        "polygons_total": tree.n_fragments, "polygons_visited": int(c[_raster.C_POLYS]),
        "backface_culled": int(c[_raster.C_BACKFACE]), "outside_volume": int(c[_raster.C_OUTSIDE]),
        "drawn": int(c[_raster.C_DRAWN]), "hidden": int(c[_raster.C_HIDDEN]),
        "skipped": tree.n_fragments - int(c[_raster.C_DRAWN]), "pixels": int(c[_raster.C_PIXELS]),
        "image_full": bool(c[_raster.C_FULL]), "seconds": time.perf_counter() - t0,
    }
    stats.update(extra)
    if placed is not None:
        stats.update(painter_seconds=stats["seconds"] - monster_seconds, monster_seconds=monster_seconds,
                     monsters=len(placed.obj_off) - 1, monsters_culled=int(dyn[_monsters.D_CULLED]),
                     monster_triangles=len(placed.tris), monster_drawn=int(dyn[_monsters.D_DRAWN]),
                     monster_pixels=int(dyn[_monsters.D_PIXELS]))
    return Painting(image, ids, stats, zbuf if depth else None)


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
    tris = np.ascontiguousarray(scene.vertices[scene.faces].reshape(-1, 9).astype(dtype).astype(np.float64))
    lo, hi = scene.bounds if scene.n_triangles else (np.zeros(3), np.ones(3))
    znear = 1e-4 * max(float(np.linalg.norm(hi - lo)), 1e-12)
    cam = camera_array(camera, znear)
    colours = palette(len(scene.names))
    colors = np.ascontiguousarray(colours[np.minimum(scene.geom, len(colours) - 1)].reshape(-1, 3))
    image = np.zeros((camera.height, camera.width, 3), np.uint8)
    ids = np.full((camera.height, camera.width), -1, np.int64)
    depth = _raster.zbuffer(tris, np.arange(len(tris), dtype=np.int64), colors, cam, camera.width, camera.height,
                           bool(cull), image, ids)
    return image, ids, depth
