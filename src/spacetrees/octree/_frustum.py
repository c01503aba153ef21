"""Hierarchical view-frustum culling over the octree: the three answers per cell (outside: skip;
inside: take the subtree untested; partial: recurse with the straddled planes only), see
:mod:`spacetrees._kernels.frustums`. Cells are implicit (halving the root cube).

An inside subtree is taken without walking its cells: the build writes the leaves' references in
depth-first order, so the references of every subtree are one contiguous range of ``leaf_ids``
(:func:`subtree_spans` finds it, and the subtree's cell count, per block of eight children), and
the walk marks that range's triangles (each triangle is listed in ~5 leaves on the carrier; marking
a triangle twice costs one store). Where a layout's references are not in that order (a saved file
written otherwise), the walk takes those subtrees cell by cell: the answer is the same.
"""

from __future__ import annotations

import numpy as np

from .._config import kernel
from .._kernels.frustums import OUTSIDE, classify_box, clip_scratch, keep_triangle
from ._traverse import MAX_DEPTH

#: Depth-first with eight children pushed per cell: at most 7 per level plus the root's eight.
STACK = 8 * (MAX_DEPTH + 2)


@kernel
def subtree_spans(nodes):
    """The contiguous reference range and the cell count of every interior cell's subtree.

    Children come in blocks of eight at rows ``1 + 8 t`` (the build's allocation); the row of an
    interior cell whose children start at ``first`` is ``t = (first - 1) // 8``.

    Parameters
    ----------
    nodes : (k, 2) int32
        :attr:`OctreeLayout.nodes <spacetrees.octree.OctreeLayout.nodes>`.

    Returns
    -------
    spans : (t, 3) int32
        Per block: ``first, last`` such that ``leaf_ids[first:last]`` lists exactly the references of
        the leaves below the cell (in some order, each once), or ``-1, -1`` when they are not one
        contiguous range; then the number of cells below it that the walk would visit (interior
        cells and leaves that list something; empty leaves are never visited). Empty (0 rows) when the children do not
        come in such blocks: the walk then takes every subtree cell by cell.
    """
    k = nodes.shape[0]
    n_blocks = (k - 1) // 8 if k > 0 else 0
    spans = np.empty((n_blocks, 3), np.int32)
    refs = np.zeros(n_blocks, np.int64)  # references below each block's parent
    seen = np.zeros(n_blocks, np.bool_)
    for i in range(k):
        if nodes[i, 1] < 0:
            a = np.int64(nodes[i, 0])
            t = (a - 1) // 8
            if a < 1 or (a - 1) % 8 != 0 or t >= n_blocks or seen[t]:
                return spans[:0]
            seen[t] = True
    for i in range(k - 1, -1, -1):  # children come after their parent: bottom-up
        if nodes[i, 1] >= 0:
            continue
        a = np.int64(nodes[i, 0])
        lo = np.int64(-1)
        hi = np.int64(-1)
        n = np.int64(0)
        cells = np.int64(0)
        contiguous = True
        for c in range(a, a + 8):
            if nodes[c, 1] < 0:
                u = (np.int64(nodes[c, 0]) - 1) // 8
                clo = np.int64(spans[u, 0])
                chi = np.int64(spans[u, 1])
                cn = refs[u]
                cells += 1 + spans[u, 2]
                if cn > 0 and clo < 0:
                    contiguous = False
            else:
                clo = np.int64(nodes[c, 0])
                cn = np.int64(nodes[c, 1])
                chi = clo + cn
                if cn > 0:
                    cells += 1
            if cn > 0:
                lo = clo if lo < 0 else min(lo, clo)
                hi = max(hi, chi)
                n += cn
        t = (a - 1) // 8
        refs[t] = n
        if n == 0:
            lo = 0
            hi = 0
        elif not contiguous or hi - lo != n:
            lo = -1
            hi = -1
        spans[t, 0] = lo
        spans[t, 1] = hi
        spans[t, 2] = cells
    return spans


@kernel
def cull(cube, nodes, leaf_ids, tris, prim_ids, spans, planes, tol, exact, mark, counters):
    """:func:`spacetrees.bvh._frustum.cull` over the octree's implicit cells: ``mark[prim]`` for every
    triangle that may lie in the frustum ``planes`` (same ``tol``, ``exact`` and ``counters``; a cell
    answered inside is taken with its whole subtree: its :func:`subtree_spans` range of references,
    its cells counted as taken untested)."""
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
        if b < 0 and m == 0 and spans.shape[0] > 0:
            t = (a - 1) // 8
            lo = np.int64(spans[t, 0])
            if lo >= 0:  # the whole subtree: one range of references, its cells untouched
                counters[3] += spans[t, 2]
                for r in range(lo, np.int64(spans[t, 1])):
                    mark[prim_ids[leaf_ids[r]]] = True
                continue
        if b < 0:
            q = 0.5 * h
            for c in range(8):
                if nodes[a + c, 1] == 0:  # an empty leaf: nothing to take, nothing to test
                    continue
                s_node[sp] = a + c
                s_mask[sp] = m
                s_c[sp, 0] = cx + (q if c & 1 else -q)
                s_c[sp, 1] = cy + (q if c & 2 else -q)
                s_c[sp, 2] = cz + (q if c & 4 else -q)
                s_c[sp, 3] = q
                sp += 1
        else:
            for r in range(a, a + b):
                j = np.int64(leaf_ids[r])  # the helpers are compiled for int64 rows (shared with the BVH)
                p = prim_ids[j]
                if mark[p]:  # already taken through another cell
                    continue
                if m == 0:
                    mark[p] = True
                else:
                    counters[4] += 1
                    if keep_triangle(planes, m, tris, j, tol, exact, buf):
                        mark[p] = True
