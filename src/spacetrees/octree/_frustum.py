"""Hierarchical view-frustum culling over the octree: the three answers per cell (outside: skip;
inside: take the subtree untested; partial: recurse with the straddled planes only), see
:mod:`spacetrees._kernels.frustums`. Cells are implicit (halving the root cube)."""

from __future__ import annotations

import numpy as np

from .._config import kernel
from .._kernels.frustums import OUTSIDE, classify_box, clip_scratch, keep_triangle
from ._traverse import MAX_DEPTH

#: Depth-first with eight children pushed per cell: at most 7 per level plus the root's eight.
STACK = 8 * (MAX_DEPTH + 2)


@kernel
def cull(cube, nodes, leaf_ids, tris, prim_ids, planes, tol, exact, mark, counters):
    """:func:`spacetrees.bvh._frustum.cull` over the octree's implicit cells: ``mark[prim]`` for every
    triangle that may lie in the frustum ``planes`` (same ``tol``, ``exact`` and ``counters``; a cell
    answered inside is taken with its whole subtree, cells and all)."""
    k = nodes.shape[0]
    if k == 0:
        return
    full = (np.int64(1) << planes.shape[0]) - 1
    buf = clip_scratch(planes)
    # every node is pushed at most once, and the depth is at most MAX_DEPTH (checked on build and load)
    size = min(k + 1, STACK)
    s_node = np.empty(size, np.int64)
    s_mask = np.empty(size, np.int64)
    s_c = np.empty((size, 4))
    s_node[0] = 0
    s_mask[0] = full
    s_c[0, 0] = cube[0]
    s_c[0, 1] = cube[1]
    s_c[0, 2] = cube[2]
    s_c[0, 3] = cube[3]
    sp = 1
    while sp > 0:
        sp -= 1
        node = s_node[sp]
        m = s_mask[sp]
        cx, cy, cz, h = s_c[sp, 0], s_c[sp, 1], s_c[sp, 2], s_c[sp, 3]
        if m == 0:
            counters[3] += 1
        else:
            ans, m = classify_box(planes, m, cx - h, cy - h, cz - h, cx + h, cy + h, cz + h, tol)
            counters[ans] += 1
            if ans == OUTSIDE:
                continue
        a = np.int64(nodes[node, 0])
        b = np.int64(nodes[node, 1])
        if b < 0:
            q = 0.5 * h
            for c in range(8):
                s_node[sp] = a + c
                s_mask[sp] = m
                s_c[sp, 0] = cx + (q if c & 1 else -q)
                s_c[sp, 1] = cy + (q if c & 2 else -q)
                s_c[sp, 2] = cz + (q if c & 4 else -q)
                s_c[sp, 3] = q
                sp += 1
        else:
            for r in range(a, a + b):
                j = leaf_ids[r]
                p = prim_ids[j]
                if mark[p]:  # already taken through another cell
                    continue
                if m == 0:
                    mark[p] = True
                else:
                    counters[4] += 1
                    if keep_triangle(planes, m, tris, j, tol, exact, buf):
                        mark[p] = True
