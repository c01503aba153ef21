"""``painter``: drawing a static scene through its BSP tree, with no z-buffer.

* :func:`paint` — back to front (the painter's algorithm) or front to back with span filling;
  backface culling, view-frustum culling and portals (:class:`Painting` with ``full=True``).
* :class:`Cells` — the cells and portals of an architectural scene (e.g. the ``"building"`` demo
  scene), and the culling volumes seen through them (:func:`portal_volumes`, :func:`frustum_planes`).
* :func:`zbuffer_render` — the z-buffer oracle with the same rasteriser and fill rule.
* :func:`camera_path` — the views of a fly-through.
* ``paint(..., dynamic=[(mesh, pose), ...])`` — moving objects ("monsters") z-buffered against the depth
  the painter fills as it draws (``_monsters``); :func:`figure` and :func:`walk_poses` make monsters
  that walk through the rooms of the ``"building"`` scene.
* The command line's ``paint`` and ``flythrough`` (``_cli``, a plugin of :mod:`spacetrees.cli`).

Modules: ``_raster`` (the compiled rasteriser, span filling, volume culling and z-buffer), ``_render``
(:func:`paint`, :func:`zbuffer_render`), ``_volumes`` (frustum and portal beams), ``_path`` (cameras).
The tree and its drawing orders are :mod:`spacetrees.bsp`.
"""

from __future__ import annotations

from ._monsters import figure, walk_poses
from ._path import camera_path, default_camera
from ._render import Painting, paint, zbuffer_render
from ._volumes import Cells, frustum_planes, portal_volumes

__all__ = ["Cells", "Painting", "camera_path", "default_camera", "figure", "frustum_planes", "paint", "portal_volumes",
           "walk_poses", "zbuffer_render"]
