"""``bsp``: binary space partitioning trees and the painter's algorithm.

* :class:`BSPTree` — autopartition of a scene's polygons (Fuchs, Kedem and Naylor, SIGGRAPH 1980):
  its triangles, with edge-adjacent coplanar ones first merged into convex polygons
  (``merge_coplanar=True``, Hertel-Mehlhorn), selectable split heuristics, drawing orders for any
  viewpoint, and ray queries as the registered structure ``"bsp"`` (``spacetrees.build(scene, "bsp")``).
* :func:`paint` — drawing a static scene without a z-buffer: back to front (painter's algorithm) or
  front to back with span filling; backface culling, view-frustum culling and portals.
* :class:`BSP2D` — the same tree over line segments in the plane (the lecture's worked example).
* The procedural ``"building"`` scene (rooms joined by doorways, with its cells and portals),
  registered with :func:`spacetrees.demo.register_scene`.
"""

from __future__ import annotations

from ..demo import register_scene
from ._building import building
from ._render import Cells, Painting, frustum_planes, paint, portal_volumes, zbuffer_render
from ._tree import BSP2D, BSPLayout, BSPTree

register_scene("building", building)

__all__ = ["BSP2D", "BSPLayout", "BSPTree", "Cells", "Painting", "building", "frustum_planes", "paint",
           "portal_volumes", "zbuffer_render"]
