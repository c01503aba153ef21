"""Grid builders: exact triangle/cell binning into flat CSR arrays, in parallel over triangles.

Each triangle is tested against every cell of its bounding box's cell range with the separating-axis
test of Akenine-Möller ("Fast 3D Triangle-Box Overlap Testing", JGT 6(1), 2001), against cell boxes
enlarged by :func:`cell_pad` so that no triangle touching a cell (up to the rounding of the traversal)
is left out. Two parallel passes over (grid, triangle) tasks, count then fill, produce the
(cell, triangle) pairs; a stable counting sort by cell turns them into CSR arrays whose triangle lists
are in ascending row order.

The same kernels bin the root grid and every level of a nested grid: a level is a batch of grids
(the children of the previous level's crowded cells), each task a triangle of the parent cell.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import inline_kernel, kernel, parallel_kernel
from .._kernels.triangles import tri_box_overlap

#: Cell boxes are enlarged by this fraction of the cell size...
REL_PAD = 1e-6
#: ...plus this fraction of the scene's scale (largest absolute coordinate of the root box).
ABS_PAD = 1e-9


@inline_kernel
def cell_pad(cs, scale):
    """Enlargement of a cell's half size ``cs/2`` for the conservative overlap test."""
    return REL_PAD * cs + ABS_PAD * scale


@inline_kernel
def _range(lo, hi, glo, cs, n, e):
    """Cell index range ``[i0, i1]`` (clamped) of the interval ``[lo, hi]`` grown by ``e``."""
    a = np.floor((lo - e - glo) / cs)
    b = np.floor((hi + e - glo) / cs)
    i0 = 0 if not a >= 0.0 else (n - 1 if a >= n - 1 else int(a))
    i1 = 0 if not b >= 0.0 else (n - 1 if b >= n - 1 else int(b))
    single = a == b
    return i0, i1, single


@kernel
def _bin(tris, j, grid_box, grid_dims, g, scale, write, out_cell, out_tri, start):
    """Count (or, when ``write``, store from ``start``) the cells of grid ``g`` that triangle row ``j``
    overlaps."""
    glx = grid_box[g, 0]
    gly = grid_box[g, 1]
    glz = grid_box[g, 2]
    nx = grid_dims[g, 0]
    ny = grid_dims[g, 1]
    nz = grid_dims[g, 2]
    first = grid_dims[g, 3]
    csx = (grid_box[g, 3] - glx) / nx
    csy = (grid_box[g, 4] - gly) / ny
    csz = (grid_box[g, 5] - glz) / nz
    ex = cell_pad(csx, scale)
    ey = cell_pad(csy, scale)
    ez = cell_pad(csz, scale)
    t = tris
    x0 = min(np.float64(t[j, 0]), min(np.float64(t[j, 3]), np.float64(t[j, 6])))
    x1 = max(np.float64(t[j, 0]), max(np.float64(t[j, 3]), np.float64(t[j, 6])))
    y0 = min(np.float64(t[j, 1]), min(np.float64(t[j, 4]), np.float64(t[j, 7])))
    y1 = max(np.float64(t[j, 1]), max(np.float64(t[j, 4]), np.float64(t[j, 7])))
    z0 = min(np.float64(t[j, 2]), min(np.float64(t[j, 5]), np.float64(t[j, 8])))
    z1 = max(np.float64(t[j, 2]), max(np.float64(t[j, 5]), np.float64(t[j, 8])))
    ix0, ix1, sx = _range(x0, x1, glx, csx, nx, ex)
    iy0, iy1, sy = _range(y0, y1, gly, csy, ny, ey)
    iz0, iz1, sz = _range(z0, z1, glz, csz, nz, ez)
    trivial = sx and sy and sz  # the bounding box lies inside one cell: it overlaps that cell
    k = 0
    hx = 0.5 * csx + ex
    hy = 0.5 * csy + ey
    hz = 0.5 * csz + ez
    for cz in range(iz0, iz1 + 1):
        for cy in range(iy0, iy1 + 1):
            for cx in range(ix0, ix1 + 1):
                if not trivial:
                    if not tri_box_overlap(tris, j, glx + (cx + 0.5) * csx, gly + (cy + 0.5) * csy,
                                           glz + (cz + 0.5) * csz, hx, hy, hz):
                        continue
                if write:
                    out_cell[start + k] = first + (cz * ny + cy) * nx + cx
                    out_tri[start + k] = j
                k += 1
    return k


@parallel_kernel
def count_pass(tris, task_tri, task_grid, grid_box, grid_dims, scale, counts):
    """Pass 1: ``counts[k]`` = number of cells of grid ``task_grid[k]`` that ``task_tri[k]`` overlaps."""
    dummy_c = np.empty(0, np.int64)
    dummy_t = np.empty(0, np.int32)
    for k in prange(task_tri.shape[0]):
        counts[k] = _bin(tris, task_tri[k], grid_box, grid_dims, task_grid[k], scale, False, dummy_c, dummy_t, 0)


@parallel_kernel
def fill_pass(tris, task_tri, task_grid, grid_box, grid_dims, scale, offsets, out_cell, out_tri):
    """Pass 2: the (global cell, triangle row) pairs of task ``k`` go to ``offsets[k]:offsets[k+1]``."""
    for k in prange(task_tri.shape[0]):
        _bin(tris, task_tri[k], grid_box, grid_dims, task_grid[k], scale, True, out_cell, out_tri, offsets[k])


@kernel
def sort_pairs(pair_cell, pair_tri, cell0, n_cells):
    """Stable counting sort of pairs by cell (cells ``cell0 .. cell0 + n_cells - 1``).

    Returns
    -------
    counts : (n_cells,) int64
    items : (k,) int32
        Triangle rows grouped by cell, each group in pair order.
    """
    counts = np.zeros(n_cells, np.int64)
    for q in range(pair_cell.shape[0]):
        counts[pair_cell[q] - cell0] += 1
    cursor = np.empty(n_cells, np.int64)
    s = 0
    for c in range(n_cells):
        cursor[c] = s
        s += counts[c]
    items = np.empty(pair_cell.shape[0], np.int32)
    for q in range(pair_cell.shape[0]):
        c = pair_cell[q] - cell0
        items[cursor[c]] = pair_tri[q]
        cursor[c] += 1
    return counts, items


@kernel
def grid_depths(grid_dims, cell_child):
    """Depth of every grid (root = 0) from the child links, or -1 when the links are inconsistent
    (a child that does not come after its parent, or a cell range out of bounds)."""
    g = grid_dims.shape[0]
    depth = np.full(g, -1, np.int64)
    if g == 0:
        return depth
    depth[0] = 0
    n_cells = cell_child.shape[0]
    for k in range(g):
        if depth[k] < 0:
            return depth  # unreachable grid
        first = grid_dims[k, 3]
        cells = grid_dims[k, 0] * grid_dims[k, 1] * grid_dims[k, 2]
        if first < 0 or first + cells > n_cells:
            depth[0] = -1
            return depth
        for c in range(first, first + cells):
            ch = cell_child[c]
            if ch >= 0:
                if ch <= k or ch >= g:
                    depth[0] = -1
                    return depth
                depth[ch] = max(depth[ch], depth[k] + 1)
    return depth


@parallel_kernel
def list_boxes(tris, items, list_start, cell_box, out):
    """Bounds of each cell list's triangles clipped to the cell: ``out[r]`` is the union over the
    triangles ``items[list_start[r]:list_start[r+1]]`` of (triangle bounding box ∩ ``cell_box[r]``),
    so it holds every point of those triangles inside the (padded) cell box. A list whose clipped
    boxes come out empty (only possible through rounding) gets the whole cell box."""
    for r in prange(out.shape[0]):
        lx = np.inf
        ly = np.inf
        lz = np.inf
        hx = -np.inf
        hy = -np.inf
        hz = -np.inf
        for q in range(list_start[r], list_start[r + 1]):
            j = items[q]
            x0 = min(np.float64(tris[j, 0]), min(np.float64(tris[j, 3]), np.float64(tris[j, 6])))
            x1 = max(np.float64(tris[j, 0]), max(np.float64(tris[j, 3]), np.float64(tris[j, 6])))
            y0 = min(np.float64(tris[j, 1]), min(np.float64(tris[j, 4]), np.float64(tris[j, 7])))
            y1 = max(np.float64(tris[j, 1]), max(np.float64(tris[j, 4]), np.float64(tris[j, 7])))
            z0 = min(np.float64(tris[j, 2]), min(np.float64(tris[j, 5]), np.float64(tris[j, 8])))
            z1 = max(np.float64(tris[j, 2]), max(np.float64(tris[j, 5]), np.float64(tris[j, 8])))
            lx = min(lx, max(x0, cell_box[r, 0]))
            ly = min(ly, max(y0, cell_box[r, 1]))
            lz = min(lz, max(z0, cell_box[r, 2]))
            hx = max(hx, min(x1, cell_box[r, 3]))
            hy = max(hy, min(y1, cell_box[r, 4]))
            hz = max(hz, min(z1, cell_box[r, 5]))
        if not (lx <= hx and ly <= hy and lz <= hz):
            lx, ly, lz = cell_box[r, 0], cell_box[r, 1], cell_box[r, 2]
            hx, hy, hz = cell_box[r, 3], cell_box[r, 4], cell_box[r, 5]
        out[r, 0] = lx
        out[r, 1] = ly
        out[r, 2] = lz
        out[r, 3] = hx
        out[r, 4] = hy
        out[r, 5] = hz


@kernel
def first_reference_order(items, m):
    """Renumber ``m`` triangle rows in the order the cell lists first reference them.

    Returns
    -------
    perm : (m,) int64
        Old row of each new row (rows no list references come last, in their old order).
    new_items : (k,) int32
        ``items`` in the new numbering.
    """
    new = np.full(m, -1, np.int64)
    perm = np.empty(m, np.int64)
    k = 0
    for q in range(items.shape[0]):
        j = items[q]
        if new[j] < 0:
            new[j] = k
            perm[k] = j
            k += 1
    for j in range(m):
        if new[j] < 0:
            new[j] = k
            perm[k] = j
            k += 1
    out = np.empty(items.shape[0], np.int32)
    for q in range(items.shape[0]):
        out[q] = new[items[q]]
    return perm, out
