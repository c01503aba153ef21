"""Query kernels of the uniform point grid: k nearest neighbours by rings of cells, and ball search.

The k-NN search visits the cells at Chebyshev distance ``0, 1, 2, ...`` (in cells) from the query's
cell; after ring ``r`` every unvisited point lies beyond one of the faces of the ``(2r+1)^m`` cube of
cells that still has cells behind it, so the search stops as soon as the k-th distance is at most the
distance from the query to the nearest such face (any Minkowski norm is at least its largest
coordinate difference). Cells whose box is farther than the current k-th distance are skipped. The
ball search scans the cells that overlap the query's bounding cube. Both share the k-d tree's
distance, heap and ordering helpers.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import inline_kernel, parallel_kernel
from ._query import CHUNK, COUNT, _acc, _heap_push, _point, write_knn


@inline_kernel
def _next_cell(cur, clo, chi, m):
    """Step the cell odometer ``cur`` over the box ``[clo, chi]``; False when it has wrapped."""
    c = 0
    while c < m:
        cur[c] += 1
        if cur[c] <= chi[c]:
            return True
        cur[c] = clo[c]
        c += 1
    return False


@parallel_kernel
def grid_knn(pts, perm, lo, cs, dims, cell_start, xs, order, kmax, pmode, p, epsfac, bound0, out_d, out_i):
    """The ``kmax`` nearest points to each query, as :func:`~spacetrees.neighbors._query.knn`.

    Parameters
    ----------
    pts : (n, m) float32 or float64
        Points sorted by cell (x fastest).
    perm : (n,) int64
        Caller's index of each row.
    lo, cs : (m,) float64
        Grid origin and cell size.
    dims : (m,) int64
        Cells per axis.
    cell_start : (c + 1,) int64
        Rows of cell ``c`` are ``cell_start[c]:cell_start[c + 1]``.
    xs, order, kmax, pmode, p, epsfac, bound0, out_d, out_i
        As for the tree's kernel (``epsfac`` here multiplies the stopping distance).
    """
    n, m = pts.shape
    nq = xs.shape[0]
    box = np.zeros(m)
    maxr = 0
    for c in range(m):
        if dims[c] > maxr:
            maxr = dims[c]
    nchunks = (nq + CHUNK - 1) // CHUNK
    for ch in prange(nchunks):
        hd = np.empty(kmax)
        hix = np.empty(kmax, np.int64)
        ic = np.empty(m, np.int64)
        cur = np.empty(m, np.int64)
        clo = np.empty(m, np.int64)
        chi = np.empty(m, np.int64)
        for oq in range(ch * CHUNK, min(nq, (ch + 1) * CHUNK)):
            q = order[oq]
            x = xs[q]
            size = 0
            bound = bound0
            if n > 0:
                for c in range(m):
                    v = np.floor((x[c] - lo[c]) / cs[c])
                    if v < 0:
                        v = 0.0
                    if v > dims[c] - 1:
                        v = dims[c] - 1.0
                    ic[c] = np.int64(v)
                for r in range(maxr + 1):
                    # the cube of cells of ring r, clamped to the grid
                    for c in range(m):
                        clo[c] = max(ic[c] - r, 0)
                        chi[c] = min(ic[c] + r, dims[c] - 1)
                        cur[c] = clo[c]
                    while True:
                        ring = False
                        for c in range(m):
                            if cur[c] == ic[c] - r or cur[c] == ic[c] + r:
                                ring = True
                        if ring:
                            # cell box distance and flat index
                            lb = 0.0
                            flat = 0
                            stride = 1
                            for c in range(m):
                                a = lo[c] + cur[c] * cs[c]
                                b = a + cs[c]
                                t = 0.0
                                if x[c] < a:
                                    t = a - x[c]
                                elif x[c] > b:
                                    t = x[c] - b
                                lb = _acc(lb, t, pmode, p)
                                flat += cur[c] * stride
                                stride *= dims[c]
                            if lb < bound:
                                for j in range(cell_start[flat], cell_start[flat + 1]):
                                    d = _point(x, pts, j, m, pmode, p, box, False, bound)
                                    if d < bound:
                                        size = _heap_push(hd, hix, size, kmax, d, j)
                                        if size == kmax:
                                            bound = hd[0]
                        # next cell of the cube (odometer)
                        if not _next_cell(cur, clo, chi, m):
                            break
                    # distance to the nearest face of the cube that has cells behind it
                    gap = np.inf
                    for c in range(m):
                        if ic[c] - r > 0:
                            g = x[c] - (lo[c] + (ic[c] - r) * cs[c])
                            if g < gap:
                                gap = g
                        if ic[c] + r < dims[c] - 1:
                            g = lo[c] + (ic[c] + r + 1) * cs[c] - x[c]
                            if g < gap:
                                gap = g
                    if gap == np.inf:
                        break
                    if gap < 0.0:
                        gap = 0.0
                    gp = _acc(0.0, gap, pmode, p)
                    if gp * epsfac >= bound:
                        break
            write_knn(hd, hix, size, kmax, pmode, p, perm, n, out_d, out_i, q)


@parallel_kernel
def grid_ball(pts, perm, lo, cs, dims, cell_start, xs, order, radius, rlin, pmode, p, mode, offsets, counts,
              out_i):
    """Points within ``radius`` (``p``-th powers; ``rlin`` the radii themselves) of each query:
    :data:`~spacetrees.neighbors._query.COUNT` writes ``counts[q]``, ``FILL`` writes the indices at
    ``out_i[offsets[q]:offsets[q + 1]]``."""
    n, m = pts.shape
    nq = xs.shape[0]
    box = np.zeros(m)
    nchunks = (nq + CHUNK - 1) // CHUNK
    for ch in prange(nchunks):
        cur = np.empty(m, np.int64)
        clo = np.empty(m, np.int64)
        chi = np.empty(m, np.int64)
        for oq in range(ch * CHUNK, min(nq, (ch + 1) * CHUNK)):
            q = order[oq]
            x = xs[q]
            r = radius[q]
            cnt = 0
            w = offsets[q]
            empty = n == 0
            for c in range(m):
                a = np.floor((x[c] - rlin[q] - lo[c]) / cs[c])
                b = np.floor((x[c] + rlin[q] - lo[c]) / cs[c])
                if a < 0:
                    a = 0.0
                if b > dims[c] - 1:
                    b = dims[c] - 1.0
                if a > b:
                    empty = True
                    a = b
                clo[c] = np.int64(a)
                chi[c] = np.int64(b)
                cur[c] = clo[c]
            if not empty:
                while True:
                    flat = 0
                    stride = 1
                    for c in range(m):
                        flat += cur[c] * stride
                        stride *= dims[c]
                    for j in range(cell_start[flat], cell_start[flat + 1]):
                        d = _point(x, pts, j, m, pmode, p, box, False, r)
                        if d <= r:
                            if mode == COUNT:
                                cnt += 1
                            else:
                                out_i[w] = perm[j]
                                w += 1
                    if not _next_cell(cur, clo, chi, m):
                        break
            if mode == COUNT:
                counts[q] = cnt
