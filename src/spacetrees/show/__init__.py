"""Pictures of the structures at work: how each one divides space, drawn over the mesh, and where the
work of a ray query goes (per-pixel heat maps of the work counters), for ``spacetrees show`` and
``spacetrees report``.

* :func:`structure_picture` — the mesh, shaded, with the structure's boxes, cells or planes projected
  over it and coloured by level (:func:`outline` gives the 3-D segments);
* :func:`heatmap_picture` — nodes visited or triangle tests per pixel of ``accel.intersect(...,
  stats=True)``, as a colour map with a legend;
* the 2-D teaching pictures (quadtree, k-d tree, BSP lines) live in :mod:`spacetrees.planar`.

Examples
--------
>>> import spacetrees as st
>>> from spacetrees.show import structure_picture, heatmap_picture
>>> scene = st.demo_scene("cornell")
>>> cam = st.Camera.default_for(scene, 64, 48)
>>> structure_picture(st.build(scene, "kdtree"), cam).shape
(48, 64, 3)
>>> image, nodes = heatmap_picture(st.build(scene, "bvh"), cam, "nodes")
>>> nodes.shape, bool(nodes.min() >= 1)
((48, 64), True)
"""

from __future__ import annotations

from ._draw import heatmap_picture, save_png, shade, structure_picture
from ._outline import box_segments, outline

__all__ = ["box_segments", "heatmap_picture", "outline", "save_png", "shade", "structure_picture"]
