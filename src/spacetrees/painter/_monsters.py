"""Moving objects in a BSP-painted world (the lecture's slide 19: "add a few monsters and such after
the environment is drawn").

The static environment is drawn by the painter over its BSP tree, which writes each pixel's depth as
it writes its colour (a *z-fill*: depth is written, never tested, see :func:`._raster.paint`); then
the dynamic objects, small meshes each placed by its own 4x4 pose every frame, are drawn with an
ordinary z-buffer test against that depth image. This is how Quake drew its world and its monsters
(M. Abrash, "Quake's Hidden-Surface Removal", *Graphics Programming Black Book*, ch. 66-67, 1997):
the world's sorted spans filled the z-buffer without reading it, and the moving "alias models" were
then z-buffered against it.

* :func:`prepare_dynamic` — the ``dynamic=[(mesh, pose), ...]`` argument of :func:`.paint` as flat
  world-space triangles.
* :func:`draw_dynamic` — the compiled pass over the objects: each object's bounding box is tested
  against the painter's culling volumes (the view frustum, or the beams through the portals), then
  its triangles are z-buffered against the painter's depth (:func:`._raster.zbuffer_range`).
* :func:`figure` and :func:`walk_poses` — a low-poly figure and the poses of monsters walking from
  room to room through the doorways of a scene with cells and portals (the ``"building"`` scene),
  for ``spacetrees flythrough --monsters N``.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from .._config import kernel
from ._raster import _box_in_volumes, zbuffer_range


class Dynamic(NamedTuple):
    """Dynamic objects placed in the world for one frame.

    Attributes
    ----------
    tris : (m, 9) float64
        World-space triangles of every object, object after object (winding kept outward under
        mirroring poses).
    obj_off : (k+1,) int64
        Triangles of object ``i``: ``tris[obj_off[i]:obj_off[i+1]]``.
    obj_box : (k, 6) float64
        World axis box ``lo, hi`` of each object.
    tri_ids : (m,) int64
        Id written to the painting's ``ids`` image: ``n_static + row`` (objects' triangles are
        numbered after the scene's own, in the order given).
    colors : (m, 3) float64
        Base colour of each triangle (0..255): one per object.
    """

    tris: np.ndarray
    obj_off: np.ndarray
    obj_box: np.ndarray
    tri_ids: np.ndarray
    colors: np.ndarray


def monster_palette(n):
    """``n`` saturated base colours (0..255), set apart from the scene's light ones."""
    import colorsys

    return np.array([colorsys.hsv_to_rgb((0.02 + 0.618034 * i) % 1.0, 0.85, 1.0) for i in range(max(n, 1))]) * 255.0


def prepare_dynamic(dynamic, n_static):
    """Check ``dynamic`` (a sequence of ``(mesh, pose)`` pairs) and place every mesh in the world.

    Parameters
    ----------
    dynamic : list or tuple of (Scene or trimesh.Trimesh, (4, 4) float)
        Each object and its affine object-to-world transform (``None``: the identity).
    n_static : int
        Triangles of the static scene (the first id of the objects' triangles).

    Returns
    -------
    Dynamic

    Raises
    ------
    TypeError, ValueError
        Naming ``dynamic`` or ``dynamic[i]`` and what was expected.
    """
    from ..accel import _as_scene
    from ..instances import check_transform

    if isinstance(dynamic, (str, bytes)) or not isinstance(dynamic, (list, tuple)):
        raise TypeError(f"dynamic must be a sequence of (mesh, pose) pairs, got {type(dynamic).__name__}")
    parts, boxes, counts = [], [], []
    for i, item in enumerate(dynamic):
        if not isinstance(item, (tuple, list)) or len(item) != 2:
            raise TypeError(f"dynamic[{i}] must be a (mesh, pose) pair, got {type(item).__name__}")
        mesh, pose = item
        try:
            if isinstance(mesh, (str, bytes, os.PathLike)):  # not loaded anew every frame
                raise TypeError
            scene = _as_scene(mesh)
        except TypeError:
            raise TypeError(f"dynamic[{i}] mesh must be a spacetrees.Scene or a trimesh mesh, "
                            f"got {type(mesh).__name__}") from None
        m = check_transform(pose, f"dynamic[{i}] pose")
        v = scene.vertices @ m[:3, :3].T + m[:3, 3]
        f = scene.faces if np.linalg.det(m[:3, :3]) > 0 else scene.faces[:, ::-1]
        parts.append(v[f].reshape(-1, 9))
        counts.append(len(f))
        boxes.append(np.concatenate([v.min(axis=0), v.max(axis=0)]) if len(v) else np.full(6, np.nan))
    k = len(parts)
    obj_off = np.zeros(k + 1, np.int64)
    obj_off[1:] = np.cumsum(counts)
    tris = np.ascontiguousarray(np.concatenate(parts)) if k else np.zeros((0, 9))
    colors = np.ascontiguousarray(np.repeat(monster_palette(k)[:k], counts, axis=0)).reshape(-1, 3)
    obj_box = np.array(boxes, np.float64).reshape(k, 6)
    return Dynamic(tris, obj_off, obj_box, n_static + np.arange(len(tris), dtype=np.int64), colors)


#: counters of :func:`draw_dynamic`
D_CULLED, D_DRAWN, D_PIXELS = range(3)


@kernel
def draw_dynamic(tris, obj_off, obj_box, tri_ids, colors, cam, w, h, cull, vol_box, vol_planes, vol_off, image, ids,
                 zbuf, counters):
    """Z-buffer the objects' triangles against the depth image ``zbuf`` the painter filled.

    Parameters
    ----------
    tris, obj_off, obj_box, tri_ids, colors
        The objects (:class:`Dynamic`).
    cam : (16,) float64
        The painter's camera array (same near plane).
    w, h : int
    cull : bool
        Backface culling by each triangle's own plane.
    vol_box, vol_planes, vol_off
        Culling volumes (the painter's): an object whose box meets none of them is skipped.
    image : (h, w, 3) uint8
    ids : (h, w) int64
    zbuf : (h, w) float64
        Read and updated.
    counters : (3,) int64
        Objects culled, triangles that wrote a pixel, pixels written.
    """
    for o in range(obj_off.shape[0] - 1):
        if not _box_in_volumes(obj_box[o, 0], obj_box[o, 1], obj_box[o, 2], obj_box[o, 3], obj_box[o, 4], obj_box[o, 5],
                               vol_box, vol_planes, vol_off):
            counters[D_CULLED] += 1
            continue
        drawn, pixels = zbuffer_range(tris, obj_off[o], obj_off[o + 1], tri_ids, colors, cam, w, h, cull, image, ids,
                                      zbuf)
        counters[D_DRAWN] += drawn
        counters[D_PIXELS] += pixels


# ---------------------------------------------------------------------------- monsters for a fly-through


def figure(height=1.5):
    """A low-poly figure standing on ``z = 0`` and facing ``+x``: legs, body, arms and head, 6 boxes
    (72 triangles), ``height`` tall.

    Returns
    -------
    Scene
    """
    import trimesh

    from ..scene import Scene

    s = height / 1.5
    boxes = [  # (centre, extents) in metres for a 1.5 m figure
        ((0.0, -0.1, 0.35), (0.16, 0.14, 0.7)),   # legs
        ((0.0, 0.1, 0.35), (0.16, 0.14, 0.7)),
        ((0.0, 0.0, 0.95), (0.22, 0.46, 0.5)),    # body
        ((0.0, -0.29, 0.92), (0.12, 0.1, 0.46)),  # arms
        ((0.0, 0.29, 0.92), (0.12, 0.1, 0.46)),
        ((0.02, 0.0, 1.35), (0.26, 0.24, 0.3)),   # head
    ]
    verts, faces = [], []
    for c, e in boxes:
        m = trimesh.creation.box(extents=np.array(e) * s)
        m.apply_translation(np.array(c) * s)
        faces.append(np.asarray(m.faces) + sum(len(v) for v in verts))
        verts.append(np.asarray(m.vertices))
    return Scene(np.concatenate(verts), np.concatenate(faces))


def _cell_graph(cells):
    """Walk points of each cell (its centre on the floor) and of each portal (its bottom centre)."""
    boxes = np.asarray(cells.boxes, float)
    polys = np.asarray(cells.portal_polys, float)
    floor = polys[:, :, 2].min(axis=1) if len(polys) else boxes[:, 2]
    centre = (boxes[:, :3] + boxes[:, 3:]) / 2
    centre[:, 2] = float(np.median(floor)) if len(polys) else boxes[:, 2]
    door = polys.mean(axis=1) if len(polys) else np.zeros((0, 3))
    if len(polys):
        door[:, 2] = floor
    adj = [[] for _ in range(len(boxes))]
    for p, (a, b) in enumerate(np.asarray(cells.portal_cells)):
        adj[a].append((p, b))
        adj[b].append((p, a))
    return centre, door, adj


def walk_poses(scene, n, frames, speed=0.08, height=0.0, seed=0):
    """Poses of ``n`` monsters walking from room to room through the doorways, for ``frames`` frames.

    Each monster starts in a random cell and walks at ``speed`` (scene units per frame, each monster
    0.7-1.3 times that) from the cell's centre to the bottom centre of a random portal of it and on to
    the centre of the cell beyond, and so on (a random walk over the cell graph that avoids going
    straight back), facing where it goes and bobbing a little.

    Parameters
    ----------
    scene : Scene
        With ``cells`` (:class:`~spacetrees.painter.Cells`), e.g. ``demo_scene("building")``.
    n, frames : int
    speed : float
    height : float
        Added to the floor height of the walk points.
    seed : int

    Returns
    -------
    (frames, n, 4, 4) float64
        Rigid object-to-world transforms (the object's ``+x`` along the walk, ``+z`` up).
    """
    from .._validate import check_float, check_int

    n = check_int("n", n, 0)
    frames = check_int("frames", frames, 1)
    speed = check_float("speed", speed, 0.0)
    height = check_float("height", height)
    cells = getattr(scene, "cells", None)
    if cells is None:
        raise ValueError("walking monsters need a scene with cells and portals (e.g. demo_scene('building'))")
    centre, door, adj = _cell_graph(cells)
    rng = np.random.default_rng(seed)
    out = np.zeros((frames, n, 4, 4))
    out[:, :, 3, 3] = 1.0
    for k in range(n):
        cell = int(rng.integers(len(centre)))
        pts = [centre[cell]]
        prev = -1
        v = speed * rng.uniform(0.7, 1.3)
        need = v * frames + 1e-9
        length = 0.0
        while length < need:
            options = [(p, b) for p, b in adj[cell] if b != prev] or adj[cell]
            if not options:  # a cell without portals: pace up and down in it
                pts.append(pts[-1] + (1.0, 0.0, 0.0) if len(pts) % 2 else centre[cell])
            else:
                p, b = options[int(rng.integers(len(options)))]
                pts += [door[p], centre[b]]
                prev, cell = cell, b
            length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
        pts = np.array(pts)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        phase = rng.uniform(0, 2 * np.pi)
        for f in range(frames):
            a = v * f
            i = min(int(np.searchsorted(s, a, side="right")) - 1, len(seg) - 1)
            while seg[i] == 0 and i > 0:
                i -= 1
            t = (a - s[i]) / seg[i] if seg[i] > 0 else 0.0
            pos = pts[i] + t * (pts[i + 1] - pts[i])
            dx, dy = (pts[i + 1] - pts[i])[:2]
            yaw = np.arctan2(dy, dx)
            c, sn = np.cos(yaw), np.sin(yaw)
            out[f, k, :3, :3] = [[c, -sn, 0], [sn, c, 0], [0, 0, 1]]
            out[f, k, :3, 3] = pos + (0.0, 0.0, height + 0.03 * abs(np.sin(phase + 0.6 * f)))
    return out
