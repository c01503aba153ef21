"""Point kernels of the uniform grid: closest point by shells of cells searched outward.

The search starts in the cell holding the point (the nearest cell for a point outside the grid) and
visits the cells at Chebyshev distance ``r = 0, 1, 2, ...`` from it, shell by shell; a cell's triangles
are tested when the bounds of its list (:attr:`GridLayout.list_box`) lie within the best distance found.
The search stops when every cell of the next shell is farther than the best distance: their distance
is at least the gap, along some axis, between the point and the block of cells already searched.
A triangle listed in several cells is tested again there with the same result.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import RAY_CHUNK, kernel, parallel_kernel
from .._kernels.points import PRUNE, box_dist2, point_begin, take_nearer, write_point


@kernel
def _cell(occupied, cells, list_start, list_box, items, tris, prim_ids, c, px, py, pz, best_d2, best_p, best_j,
          bu, bv):
    if not (occupied[c >> 3] >> (c & 7)) & 1:
        return best_d2, best_p, best_j, bu, bv
    r = cells[c]
    if r < 0:
        return best_d2, best_p, best_j, bu, bv
    d = box_dist2(list_box[r, 0], list_box[r, 1], list_box[r, 2], list_box[r, 3], list_box[r, 4], list_box[r, 5],
                  px, py, pz)
    if d > best_d2 * PRUNE:
        return best_d2, best_p, best_j, bu, bv
    for q in range(list_start[r], list_start[r + 1]):
        best_d2, best_p, best_j, bu, bv = take_nearer(tris, prim_ids, items[q], px, py, pz, best_d2, best_p, best_j,
                                                      bu, bv)
    return best_d2, best_p, best_j, bu, bv


@parallel_kernel
def _closest(box, dims, occupied, cells, list_start, list_box, items, tris, prim_ids, P, r2,
             out_d, out_prim, out_u, out_v, out_q):
    n = P.shape[0]
    nx, ny, nz, first = dims[0], dims[1], dims[2], dims[3]
    lo = (box[0], box[1], box[2])
    cs = ((box[3] - box[0]) / nx, (box[4] - box[1]) / ny, (box[5] - box[2]) / nz)
    nn = (nx, ny, nz)
    # a cell-boundary margin: the builder's cells are padded, so allow for rounding of lo + i * cs
    margin = 1e-9 * (max(abs(box[0]), max(abs(box[1]), abs(box[2]))) + max(abs(box[3]), max(abs(box[4]), abs(box[5]))))
    for ch in prange((n + RAY_CHUNK - 1) // RAY_CHUNK):
        for i in range(ch * RAY_CHUNK, min(n, (ch + 1) * RAY_CHUNK)):
            px, py, pz, best_d2, best_p, best_j, bu, bv = point_begin(P, i, r2)
            p3 = (px, py, pz)
            i0 = min(nx - 1, max(0, int(np.floor((px - lo[0]) / cs[0])))) if px == px else 0
            j0 = min(ny - 1, max(0, int(np.floor((py - lo[1]) / cs[1])))) if py == py else 0
            k0 = min(nz - 1, max(0, int(np.floor((pz - lo[2]) / cs[2])))) if pz == pz else 0
            c0 = (i0, j0, k0)
            r = 0
            while True:
                if r > 0:  # lower bound on the distance of shell r
                    lb = np.inf
                    for a in range(3):
                        if c0[a] + r <= nn[a] - 1:
                            lb = min(lb, max(0.0, lo[a] + (c0[a] + r) * cs[a] - p3[a] - margin))
                        if c0[a] - r >= 0:
                            lb = min(lb, max(0.0, p3[a] - (lo[a] + (c0[a] - r + 1) * cs[a]) - margin))
                    if lb == np.inf or lb * lb > best_d2 * PRUNE:
                        break
                for k in range(max(0, k0 - r), min(nz - 1, k0 + r) + 1):
                    face_k = abs(k - k0) == r
                    for j in range(max(0, j0 - r), min(ny - 1, j0 + r) + 1):
                        if face_k or abs(j - j0) == r:
                            for ii in range(max(0, i0 - r), min(nx - 1, i0 + r) + 1):
                                c = first + (k * ny + j) * nx + ii
                                best_d2, best_p, best_j, bu, bv = _cell(
                                    occupied, cells, list_start, list_box, items, tris, prim_ids, c, px, py, pz,
                                    best_d2, best_p, best_j, bu, bv)
                        else:
                            for ii in (i0 - r, i0 + r):
                                if ii >= 0 and ii < nx:
                                    c = first + (k * ny + j) * nx + ii
                                    best_d2, best_p, best_j, bu, bv = _cell(
                                        occupied, cells, list_start, list_box, items, tris, prim_ids, c, px, py, pz,
                                        best_d2, best_p, best_j, bu, bv)
                r += 1
            write_point(tris, i, best_j, best_p, best_d2, bu, bv, out_d, out_prim, out_u, out_v, out_q)


def closest(accel, P, r2, out_d, out_prim, out_u, out_v, out_q):
    """Closest point of every point of ``P`` (n, 3) within ``sqrt(r2)`` (the point-query entry point).
    Uniform grids only (the root grid's cells list triangles, none holds a finer grid)."""
    L = accel.layout
    if len(L.grid_box) == 0:
        out_d[:] = np.inf
        out_prim[:] = -1
        out_u[:] = 0.0
        out_v[:] = 0.0
        out_q[:] = np.nan
        return
    _closest(L.grid_box[0], L.grid_dims[0], L.occupied, L.cells, L.list_start, L.list_box, L.items, L.tris,
             L.prim_ids, P, r2, out_d, out_prim, out_u, out_v, out_q)
