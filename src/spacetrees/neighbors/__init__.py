"""Nearest neighbours over points: the post-office problem.

:class:`KDTree` (also named :class:`cKDTree`) is a drop-in for ``scipy.spatial.KDTree`` /
``cKDTree``: the same constructor, methods, arguments, return types and errors, with its kernels
compiled by Numba. :class:`PointGrid` answers the same ``query`` / ``query_ball_point`` with a uniform
grid of cells, the other classic answer to the post-office problem.

References
----------
J. H. Friedman, J. L. Bentley and R. A. Finkel, "An Algorithm for Finding Best Matches in Logarithmic
Expected Time", ACM TOMS 3(3), 1977 (the k-d tree search with bounds-overlap-ball pruning).
J. L. Bentley, "Multidimensional binary search trees used for associative searching", CACM 18(9), 1975.
S. Arya, D. M. Mount, N. S. Netanyahu, R. Silverman and A. Y. Wu, "An optimal algorithm for approximate
nearest neighbor searching in fixed dimensions", JACM 45(6), 1998 (``eps``-approximate search).
S. Maneewongvatana and D. M. Mount, "It's okay to be skinny, if your friends are fat", 4th CGC Workshop
on Computational Geometry, 1999 (sliding midpoint splits, as scipy uses with ``balanced_tree=False``).
"""

from __future__ import annotations

from ._kdtree import KDTree, KDTreeLayout, cKDTree
from ._grid import PointGrid, PointGridLayout


__all__ = ["KDTree", "cKDTree", "KDTreeLayout", "PointGrid", "PointGridLayout"]
