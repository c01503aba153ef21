"""Refitting a built BVH to moved vertices (same topology): the boxes recomputed bottom-up, no rebuild.

The tree's topology (which triangles share a leaf, which rows are children of which) is kept; only
the child boxes stored in each row and the root box change. Rows are laid out breadth first, so a
child row always comes after its parent: one pass over the rows from the last to the first sees
every child before its parent. A leaf slot's box is the bounds of its stored triangles (exact in the
storage precision), an interior slot's box the union of its child row's slot boxes. This is the
"refitting" of dynamic BVHs in Wald, Boulos and Shirley, "Ray Tracing Deformable Scenes using Dynamic
Bounding Volume Hierarchies", ACM TOG 26(1), 2007, and Lauterbach, Yoon, Manocha and Tuft, "RT-DEFORM:
Interactive Ray Tracing of Dynamic Scenes using BVHs", IEEE RT 2006: the tree stays valid (every box
holds its triangles), but its quality decays when the motion is not coherent, which the SAH cost
of the refitted tree measures (:func:`wide_cost`).
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel


@inline_kernel
def _slot_area(nodes, row, s, W):
    """Surface area of child slot ``s`` of ``row`` (0 for an empty, inverted slot)."""
    dx = np.float64(nodes[row, 3 * W + s]) - np.float64(nodes[row, s])
    dy = np.float64(nodes[row, 4 * W + s]) - np.float64(nodes[row, W + s])
    dz = np.float64(nodes[row, 5 * W + s]) - np.float64(nodes[row, 2 * W + s])
    if not (dx >= 0.0 and dy >= 0.0 and dz >= 0.0):
        return 0.0
    return 2.0 * (dx * dy + dy * dz + dz * dx)


@kernel
def wide_cost(root, nodes, refs, cost_t, cost_i):
    """SAH cost of a wide BVH as traversed (the ``sah_cost_wide`` of ``info()``): each row costs
    ``W * C_t`` box tests weighted by the probability of reaching it (the area of its box over the
    root's), each leaf ``C_i * count`` weighted the same way.

    Parameters
    ----------
    root : (6,) float
        Box of the whole tree.
    nodes : (r, 8 W) float
        Rows (see :class:`spacetrees.bvh.BVHLayout`).
    refs : (r, 8 W) int
        The same memory viewed as integers.
    cost_t, cost_i : float

    Returns
    -------
    float
        0 for an empty tree.
    """
    r = nodes.shape[0]
    if r == 0:
        return 0.0
    W = nodes.shape[1] // 8
    ex = np.float64(root[3]) - np.float64(root[0])
    ey = np.float64(root[4]) - np.float64(root[1])
    ez = np.float64(root[5]) - np.float64(root[2])
    a_root = 2.0 * (ex * ey + ey * ez + ez * ex)
    if not a_root > 0.0:
        a_root = 1e-300
    rows = a_root  # row 0 is reached with probability 1
    leaves = 0.0
    for row in range(r):
        for s in range(W):
            if not np.float64(nodes[row, s]) <= np.float64(nodes[row, 3 * W + s]):
                continue  # empty slot
            a = _slot_area(nodes, row, s, W)
            cnt = refs[row, 6 * W + 2 * s + 1]
            if cnt > 0:
                leaves += a * cnt
            else:
                rows += a
    return (rows * W * cost_t + leaves * cost_i) / a_root


@kernel
def refit(root, nodes, refs, tris):
    """Recompute every child box of ``nodes`` and ``root`` in place from the triangles ``tris``.

    Parameters
    ----------
    root : (6,) float
        Box of the whole tree, overwritten.
    nodes : (r, 8 W) float
        Rows; the box columns of the used slots are overwritten (empty slots, stored as inverted
        boxes, stay empty).
    refs : (r, 8 W) int
        The same memory viewed as integers (slot ``(index, count)`` references, unchanged).
    tris : (m', 9) float
        The stored triangles in leaf order, already moved.
    """
    r = nodes.shape[0]
    W = nodes.shape[1] // 8
    for row in range(r - 1, -1, -1):
        for s in range(W):
            if not nodes[row, s] <= nodes[row, 3 * W + s]:
                continue  # empty slot
            idx = refs[row, 6 * W + 2 * s]
            cnt = refs[row, 6 * W + 2 * s + 1]
            lx = ly = lz = np.inf
            hx = hy = hz = -np.inf
            if cnt > 0:
                for j in range(idx, idx + cnt):
                    for c in range(3):
                        x = np.float64(tris[j, 3 * c])
                        y = np.float64(tris[j, 3 * c + 1])
                        z = np.float64(tris[j, 3 * c + 2])
                        lx = min(lx, x)
                        ly = min(ly, y)
                        lz = min(lz, z)
                        hx = max(hx, x)
                        hy = max(hy, y)
                        hz = max(hz, z)
            else:
                for q in range(W):
                    if not nodes[idx, q] <= nodes[idx, 3 * W + q]:
                        continue
                    lx = min(lx, np.float64(nodes[idx, q]))
                    ly = min(ly, np.float64(nodes[idx, W + q]))
                    lz = min(lz, np.float64(nodes[idx, 2 * W + q]))
                    hx = max(hx, np.float64(nodes[idx, 3 * W + q]))
                    hy = max(hy, np.float64(nodes[idx, 4 * W + q]))
                    hz = max(hz, np.float64(nodes[idx, 5 * W + q]))
            nodes[row, s] = lx
            nodes[row, W + s] = ly
            nodes[row, 2 * W + s] = lz
            nodes[row, 3 * W + s] = hx
            nodes[row, 4 * W + s] = hy
            nodes[row, 5 * W + s] = hz
    if r:
        for q in range(3):
            lo = np.inf
            hi = -np.inf
            for s in range(W):
                if nodes[0, s] <= nodes[0, 3 * W + s]:
                    lo = min(lo, np.float64(nodes[0, q * W + s]))
                    hi = max(hi, np.float64(nodes[0, (3 + q) * W + s]))
            root[q] = lo
            root[3 + q] = hi
