"""Point kernels of the octree: nearest-first closest point.

Cells are implicit (halving the root cube); the walk keeps each cell's centre and half size on its
stack, pushes the children of an interior cell farthest first (so the nearest is visited next), and
skips a cell whose cube lies beyond the best distance found (:func:`~spacetrees._kernels.points.box_dist2`).
A triangle listed in several leaves is tested again there with the same result.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import RAY_CHUNK, parallel_kernel
from .._kernels.points import PRUNE, box_dist2, point_begin, take_nearer, write_point
from ._traverse import MAX_DEPTH

#: Stack entries: at most 8 pushes per level.
STACK = 8 * MAX_DEPTH + 16


@parallel_kernel
def _closest(cube, nodes, leaf_ids, tris, prim_ids, P, r2, out_d, out_prim, out_u, out_v, out_q):
    n = P.shape[0]
    empty = nodes.shape[0] == 0
    for c in prange((n + RAY_CHUNK - 1) // RAY_CHUNK):
        stack_k = np.empty(STACK, np.int64)
        stack_b = np.empty((STACK, 5))
        kd = np.empty(8)
        kb = np.empty(8, np.int64)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            px, py, pz, best_d2, best_p, best_j, bu, bv = point_begin(P, i, r2)
            sp = 0
            if not empty:
                h = cube[3]
                stack_k[0] = 0
                stack_b[0, 0] = cube[0]
                stack_b[0, 1] = cube[1]
                stack_b[0, 2] = cube[2]
                stack_b[0, 3] = h
                stack_b[0, 4] = box_dist2(cube[0] - h, cube[1] - h, cube[2] - h, cube[0] + h, cube[1] + h,
                                          cube[2] + h, px, py, pz)
                sp = 1
            while sp > 0:
                sp -= 1
                k = stack_k[sp]
                if stack_b[sp, 4] > best_d2 * PRUNE:
                    continue
                a = nodes[k, 0]
                b = nodes[k, 1]
                if b >= 0:
                    for q in range(a, a + b):
                        best_d2, best_p, best_j, bu, bv = take_nearer(tris, prim_ids, leaf_ids[q], px, py, pz, best_d2, best_p,
                                                                             best_j, bu, bv)
                    continue
                cx = stack_b[sp, 0]
                cy = stack_b[sp, 1]
                cz = stack_b[sp, 2]
                h = 0.5 * stack_b[sp, 3]
                m = 0
                for t in range(8):
                    x = cx + h if t & 1 else cx - h
                    y = cy + h if t & 2 else cy - h
                    z = cz + h if t & 4 else cz - h
                    d = box_dist2(x - h, y - h, z - h, x + h, y + h, z + h, px, py, pz)
                    if d > best_d2 * PRUNE:
                        continue
                    q = m  # descending by distance: the nearest is pushed last
                    while q > 0 and kd[q - 1] < d:
                        kd[q] = kd[q - 1]
                        kb[q] = kb[q - 1]
                        q -= 1
                    kd[q] = d
                    kb[q] = t
                    m += 1
                for q in range(m):
                    t = kb[q]
                    stack_k[sp] = a + t
                    stack_b[sp, 0] = cx + h if t & 1 else cx - h
                    stack_b[sp, 1] = cy + h if t & 2 else cy - h
                    stack_b[sp, 2] = cz + h if t & 4 else cz - h
                    stack_b[sp, 3] = h
                    stack_b[sp, 4] = kd[q]
                    sp += 1
            write_point(tris, i, best_j, best_p, best_d2, bu, bv, out_d, out_prim, out_u, out_v, out_q)


def closest(accel, P, r2, out_d, out_prim, out_u, out_v, out_q):
    """Closest point of every point of ``P`` (n, 3) within ``sqrt(r2)`` (the point-query entry point)."""
    L = accel.layout
    _closest(L.cube, L.nodes, L.leaf_ids, L.tris, L.prim_ids, P, r2, out_d, out_prim, out_u, out_v, out_q)
