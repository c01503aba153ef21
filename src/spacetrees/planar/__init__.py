"""The 2-D teaching case: points and segments in the plane with their quadtree, k-d tree and BSP lines.

* :class:`QuadTree` — the 2-D octree (slide 13 of the lecture): a square split into four equal
  quadrants while a cell holds more than ``leaf_size`` items; points and segments alike (a segment is
  listed in every leaf it crosses), with nearest-point and box queries (compiled kernels in
  :mod:`spacetrees.planar._quadtree`). Point queries agree with :class:`spacetrees.neighbors.KDTree`
  and :class:`spacetrees.neighbors.PointGrid` (see ``tests/test_show.py``).
* :func:`teaching_scene` — a small 2-D scene: clustered points and wall-like segments.
* :func:`picture` — the scene with one structure's cells or splitting lines (``quadtree``,
  ``kdtree``: :class:`spacetrees.neighbors.KDTree`'s splits, ``bsp``:
  :class:`spacetrees.bsp.BSP2D`'s lines clipped to their cells), coloured by depth;
  :func:`heatmap` — cells visited by the quadtree's nearest-point query from each pixel.

Examples
--------
>>> import numpy as np
>>> from spacetrees.planar import QuadTree
>>> tree = QuadTree(points=[[0.1, 0.1], [0.9, 0.9], [0.2, 0.15]], leaf_size=1)
>>> dist, idx = tree.nearest([[0.0, 0.0], [1.0, 1.0]])
>>> idx.tolist(), tree.in_box((0.0, 0.0), (0.5, 0.5)).tolist()
([0, 1], [0, 2])
"""

from __future__ import annotations

from ._draw import heatmap, picture, structure_lines
from ._tree import MAX_DEPTH, STRUCTURES, QuadTree, teaching_scene

__all__ = ["MAX_DEPTH", "QuadTree", "STRUCTURES", "heatmap", "picture", "structure_lines", "teaching_scene"]
