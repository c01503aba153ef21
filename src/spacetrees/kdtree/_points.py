"""Point kernels of the k-d tree: nearest-first closest point.

The walk keeps each node's box on its stack (the root box cut by the splitting planes above it: the
low child's box ends at the plane, the high child's starts there), visits the child on the point's side
of the plane first and the other only while its box lies within the best distance found
(:func:`~spacetrees._kernels.points.box_dist2`); empty children (the ``e_L`` / ``e_H`` bits of the node
record) are never pushed. A triangle listed in several leaves is tested again there with the same result,
so repeats change nothing.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import RAY_CHUNK, parallel_kernel
from .._kernels.points import PRUNE, box_dist2, point_begin, take_nearer, write_point
from ._traverse import STACK_SIZE


@parallel_kernel
def _closest(box, words, planes, tris, prim_ids, P, r2, out_d, out_prim, out_u, out_v, out_q):
    n = P.shape[0]
    empty = words.shape[0] == 0
    for c in prange((n + RAY_CHUNK - 1) // RAY_CHUNK):
        stack_k = np.empty(STACK_SIZE + 4, np.int64)
        stack_b = np.empty((STACK_SIZE + 4, 7))
        parent = np.empty(7)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            px, py, pz, best_d2, best_p, best_j, bu, bv = point_begin(P, i, r2)
            pt = (px, py, pz)
            sp = 0
            if not empty:
                stack_k[0] = 0
                for q in range(6):
                    stack_b[0, q] = box[q]
                stack_b[0, 6] = box_dist2(box[0], box[1], box[2], box[3], box[4], box[5], px, py, pz)
                sp = 1
            while sp > 0:
                sp -= 1
                k = stack_k[sp]
                if stack_b[sp, 6] > best_d2 * PRUNE:
                    continue
                code = words[2 * k + 1]
                if code < 0:
                    first = words[2 * k]
                    for j in range(first, first - 1 - code):
                        best_d2, best_p, best_j, bu, bv = take_nearer(tris, prim_ids, j, px, py, pz, best_d2, best_p,
                                                                             best_j, bu, bv)
                    continue
                axis = code & 3
                child = code >> 4
                split = np.float64(planes[2 * k])
                for q in range(7):
                    parent[q] = stack_b[sp, q]
                lo_first = pt[axis] < split
                for side in range(2):  # the far child first, so the near one is popped next
                    high = lo_first if side == 0 else not lo_first
                    if (code >> (3 if high else 2)) & 1:
                        continue  # an empty leaf
                    for q in range(6):
                        stack_b[sp, q] = parent[q]
                    stack_b[sp, axis if high else 3 + axis] = split  # the high child starts at the plane
                    d = box_dist2(stack_b[sp, 0], stack_b[sp, 1], stack_b[sp, 2], stack_b[sp, 3], stack_b[sp, 4],
                                  stack_b[sp, 5], px, py, pz)
                    if d > best_d2 * PRUNE:
                        continue
                    stack_k[sp] = child + (1 if high else 0)
                    stack_b[sp, 6] = d
                    sp += 1
            write_point(tris, i, best_j, best_p, best_d2, bu, bv, out_d, out_prim, out_u, out_v, out_q)


def closest(accel, P, r2, out_d, out_prim, out_u, out_v, out_q):
    """Closest point of every point of ``P`` (n, 3) within ``sqrt(r2)`` (the point-query entry point)."""
    L = accel.layout
    _closest(L.box, L.nodes.reshape(-1), L.nodes.view(np.float32).reshape(-1), L.tris, L.prim_ids, P, r2,
             out_d, out_prim, out_u, out_v, out_q)
