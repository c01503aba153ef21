"""Hierarchical view-frustum culling over the BVH: the three answers per child box (outside: skip;
inside: take the subtree untested; partial: recurse with the straddled planes only), see
:mod:`spacetrees._kernels.frustums`."""

from __future__ import annotations

import numpy as np

from .._config import kernel
from .._kernels.frustums import OUTSIDE, classify_box, clip_scratch, keep_triangle
from ._traverse import MAX_DEPTH

#: Depth-first with up to four children pushed per row: at most 3 per level plus one.
STACK = 4 * (MAX_DEPTH + 2)


@kernel
def cull(root, nodes, refs, tris, prim_ids, planes, tol, exact, mark, counters):
    """Set ``mark[prim]`` for every triangle of the BVH that may lie in the frustum ``planes``.

    Parameters
    ----------
    root, nodes, refs, tris, prim_ids
        The :class:`~spacetrees.bvh.BVHLayout` arrays (``refs`` is ``nodes`` viewed as integers).
    planes : (k, 4) float64
        Inward planes ``n.x + d >= 0``.
    tol : float
        Absolute tolerance of the plane tests (conservative).
    exact : bool
        In partial leaves, clip each triangle by the straddled planes instead of the plane test.
    mark : (n_scene_triangles,) bool
    counters : (5,) int64
        Added to: nodes outside, inside, partial (tested), nodes taken untested, triangle tests.
    """
    if nodes.shape[0] == 0:
        return
    W = nodes.shape[1] // 8
    full = (np.int64(1) << planes.shape[0]) - 1
    buf = clip_scratch(planes)
    ans, mask = classify_box(planes, full, np.float64(root[0]), np.float64(root[1]), np.float64(root[2]),
                             np.float64(root[3]), np.float64(root[4]), np.float64(root[5]), tol)
    counters[ans] += 1
    if ans == OUTSIDE:
        return
    # every row is pushed at most once, and rows are at most MAX_DEPTH deep (checked on build and load)
    size = min(nodes.shape[0] + 1, STACK)
    stack_row = np.empty(size, np.int64)
    stack_mask = np.empty(size, np.int64)
    stack_row[0] = 0
    stack_mask[0] = mask
    sp = 1
    while sp > 0:
        sp -= 1
        row = stack_row[sp]
        m = stack_mask[sp]
        for s in range(W):
            lox = np.float64(nodes[row, s])
            hix = np.float64(nodes[row, 3 * W + s])
            if lox > hix:  # unused slot (inverted box)
                continue
            index = np.int64(refs[row, 6 * W + 2 * s])
            count = np.int64(refs[row, 6 * W + 2 * s + 1])
            cm = m
            if m == 0:
                counters[3] += 1
            else:
                ans, cm = classify_box(planes, m, lox, np.float64(nodes[row, W + s]), np.float64(nodes[row, 2 * W + s]),
                                       hix, np.float64(nodes[row, 4 * W + s]), np.float64(nodes[row, 5 * W + s]), tol)
                counters[ans] += 1
                if ans == OUTSIDE:
                    continue
            if count > 0:
                for j in range(index, index + count):
                    if cm == 0:
                        mark[prim_ids[j]] = True
                    else:
                        counters[4] += 1
                        if keep_triangle(planes, cm, tris, j, tol, exact, buf):
                            mark[prim_ids[j]] = True
            else:
                stack_row[sp] = index
                stack_mask[sp] = cm
                sp += 1
