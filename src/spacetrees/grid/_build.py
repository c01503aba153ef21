"""Grid builder: the resolution rules, exact triangle/cell binning into flat CSR arrays (in parallel
over triangles), the levels of a nested grid, and the assembly of the layout arrays.

Resolution: :func:`auto_resolution` turns a wanted number of cells into (nearly) cubic cells; the
uniform grid wants ``density * N`` cells, the nested grid ``density`` times the triangles that are
not in dense clusters (:func:`spread_triangles`).

Binning: each triangle is tested against every cell of its bounding box's cell range with the
separating-axis test of Akenine-Möller ("Fast 3D Triangle-Box Overlap Testing", JGT 6(1), 2001),
against cell boxes enlarged by :func:`cell_pad` so that no triangle touching a cell (up to the
rounding of the traversal) is left out. Two parallel passes of :func:`bin_tasks` over (grid,
triangle) tasks, count then fill, produce the (cell, triangle) pairs; a stable counting sort by cell
turns them into CSR arrays whose triangle lists are in ascending row order.

Levels: the same kernels bin the root grid and every level of a nested grid (:func:`build_grids`): a
level is a batch of grids (the children of the previous level's crowded cells), each task a triangle
of the parent cell. :func:`build` assembles the arrays of :class:`~spacetrees.grid.GridLayout`.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import inline_kernel, kernel, parallel_kernel
from .._kernels.triangles import prim_extent, tri_box_overlap, triangle_boxes
from ._traverse import CHILD0, EMPTY

#: Cell boxes are enlarged by this fraction of the cell size...
REL_PAD = 1e-6
#: ...plus this fraction of the grid's scale (largest absolute coordinate of its box, :func:`grid_scales`).
ABS_PAD = 1e-9
#: Triangle references allowed per allowed cell (the pair arrays cost 12 bytes per reference).
REFS_PER_CELL = 4
#: Minimum thickness of a grid along a flat axis, relative to its largest extent.
MIN_THICKNESS = 1e-3
#: Probe grid of the nested grid's root rule: about this many triangles per probe cell...
PROBE_TRIANGLES_PER_CELL = 16
#: ...and a probe cell holding more than this many times the mean count of the non-empty probe cells
#: is a cluster, whose triangles the root resolution leaves to finer levels.
CLUSTER_FACTOR = 8.0
#: A refined cell's own grid has at least this many cells (when its triangles are clustered, the
#: cluster's cell is refined again, so the grid shrinks by at least ~4x per axis per level).
MIN_SUB_CELLS = 64
#: A cell is refined only while its child grid's cells stay larger than this many binning pads
#: (``ABS_PAD`` times the largest coordinate of the child's box): the resolution limit on depth.
MIN_CELL_PADS = 64.0


def grid_scales(grid_box):
    """Scale of each grid, ``(g,)``: its box's largest absolute coordinate (a grid's binning pad is
    ``ABS_PAD`` times it, so a small object near the origin gets cells as fine as its own size)."""
    return np.ascontiguousarray(np.abs(grid_box).max(axis=1))


@inline_kernel
def cell_pad(cs, scale):
    """Enlargement of a cell's half size ``cs/2`` for the conservative overlap test."""
    return REL_PAD * cs + ABS_PAD * scale


@inline_kernel
def _extent(tris, j, a):
    """Bounds ``lo, hi`` of triangle (or sphere) row ``j`` along axis ``a`` (float64)."""
    return prim_extent(tris, j, a)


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
def _bin(tris, j, grid_box, grid_dims, g, scales, write, out_cell, out_tri, start):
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
    scale = scales[g]
    ex = cell_pad(csx, scale)
    ey = cell_pad(csy, scale)
    ez = cell_pad(csz, scale)
    x0, x1 = _extent(tris, j, 0)
    y0, y1 = _extent(tris, j, 1)
    z0, z1 = _extent(tris, j, 2)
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
def bin_tasks(tris, task_tri, task_grid, grid_box, grid_dims, scales, write, offsets, out_cell, out_tri):
    """Both passes over the tasks (triangle row ``task_tri[k]`` into grid ``task_grid[k]``), one kernel so
    that it and :func:`_bin` compile once: ``write`` False counts the cells task ``k`` overlaps into
    ``offsets[k + 1]``; ``write`` True stores its (global cell, triangle row) pairs in
    ``out_cell, out_tri[offsets[k]:offsets[k+1]]`` (``offsets`` holding the running sums by then)."""
    for k in prange(task_tri.shape[0]):
        start = offsets[k] if write else 0
        c = _bin(tris, task_tri[k], grid_box, grid_dims, task_grid[k], scales, write, out_cell, out_tri, start)
        if not write:
            offsets[k + 1] = c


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
        for a in range(3):
            out[r, a] = np.inf
            out[r, a + 3] = -np.inf
        for q in range(list_start[r], list_start[r + 1]):
            j = items[q]
            for a in range(3):
                lo, hi = _extent(tris, j, a)
                out[r, a] = min(out[r, a], max(lo, cell_box[r, a]))
                out[r, a + 3] = max(out[r, a + 3], min(hi, cell_box[r, a + 3]))
        if not (out[r, 0] <= out[r, 3] and out[r, 1] <= out[r, 4] and out[r, 2] <= out[r, 5]):
            for a in range(6):
                out[r, a] = cell_box[r, a]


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


@kernel
def group_spread(cent, rows, run, cnt, box, probe):
    """Triangles of each group outside dense clusters (the root rule, per child grid).

    Group ``g`` is ``rows[run[g]:run[g]+cnt[g]]`` (triangle rows, centroids ``cent``) inside box
    ``box[g]``; its centroids are counted in the ``probe[g]`` grid, and those of probe cells holding
    more than ``CLUSTER_FACTOR`` times the mean count of the non-empty probe cells are left out.
    """
    k = cnt.shape[0]
    out = np.empty(k, np.int64)
    for g in range(k):
        nx = probe[g, 0]
        ny = probe[g, 1]
        nz = probe[g, 2]
        counts = np.zeros(nx * ny * nz, np.int64)
        for q in range(run[g], run[g] + cnt[g]):
            j = rows[q]
            f = 0
            mul = 1
            for a in range(3):
                n = probe[g, a]
                x = np.floor((cent[j, a] - box[g, a]) / (box[g, a + 3] - box[g, a]) * n)
                i = 0 if not x >= 0.0 else (n - 1 if x >= n - 1 else int(x))
                f += i * mul
                mul *= n
            counts[f] += 1
        nonempty = 0
        for c in range(counts.shape[0]):
            if counts[c] > 0:
                nonempty += 1
        mean = cnt[g] / max(1, nonempty)
        kept = 0
        for c in range(counts.shape[0]):
            if counts[c] <= CLUSTER_FACTOR * mean:
                kept += counts[c]
        out[g] = max(1, kept)
    return out


def child_boxes(tlo, thi, rows, run, clo, chi):
    """Boxes of the child grids of crowded cells: the bounds of each cell's triangles (group ``g``:
    ``rows[run[g]:...]``) clipped to the cell ``clo[g], chi[g]``, with a tiny margin and a minimum
    thickness on flat axes (:data:`MIN_THICKNESS` of the largest extent), kept inside the cell."""
    lo = np.minimum.reduceat(tlo[rows], run, axis=0)
    hi = np.maximum.reduceat(thi[rows], run, axis=0)
    lo = np.maximum(lo, clo)
    hi = np.minimum(hi, chi)
    hi = np.maximum(hi, lo)
    ext = hi - lo
    big = ext.max(axis=1, keepdims=True)
    margin = 1e-6 * big + 4.0 * ABS_PAD * np.maximum(np.abs(clo), np.abs(chi)).max(axis=1, keepdims=True)
    need = np.maximum(ext, MIN_THICKNESS * big) + 2.0 * margin
    mid = 0.5 * (lo + hi)
    lo = np.maximum(mid - 0.5 * need, clo)
    hi = np.minimum(lo + need, chi)
    lo = np.maximum(np.minimum(lo, hi - need), clo)
    return lo, hi


# ---------------------------------------------------------------------- resolution rules


def auto_resolution(extent, cells):
    """Resolutions with (nearly) cubic cells and about ``cells`` cells per box.

    Parameters
    ----------
    extent : (k, 3) float
        Box extents (all positive).
    cells : (k,) float
        Wanted number of cells of each box.

    Returns
    -------
    (k, 3) int64
        ``n_a = max(1, round(extent_a / s))`` for the cube side ``s`` that gives ``cells`` cells when
        every axis is at least one cell thick (axes thinner than ``s`` get one cell and the side is
        recomputed over the others, so flat boxes get square cells).
    """
    ext = np.asarray(extent, np.float64).reshape(-1, 3)
    want = np.maximum(np.asarray(cells, np.float64).reshape(-1), 1.0)
    active = np.ones(ext.shape, bool)
    for _ in range(3):
        k = active.sum(axis=1)
        vol = np.prod(np.where(active, ext, 1.0), axis=1)
        side = (vol / want) ** (1.0 / np.maximum(k, 1))
        newly = active & (ext < side[:, None])
        if not newly.any():
            break
        active &= ~newly
    res = np.where(active, np.rint(ext / side[:, None]), 1.0)
    return np.clip(res, 1, 1 << 20).astype(np.int64)


def spread_triangles(tris, lo, hi):
    """Number of triangles that are not in dense clusters (the root rule of :class:`~spacetrees.grid.NestedGrid`).

    Triangle centroids are counted in a probe grid of about ``m / PROBE_TRIANGLES_PER_CELL`` cubic
    cells; the triangles of probe cells holding more than ``CLUSTER_FACTOR`` times the mean count of
    the non-empty probe cells are left out. A uniform scene keeps (nearly) all of its triangles; the
    teapot in a stadium keeps only the stadium's, so the root grid is sized for the sparse part of
    the scene and the clusters get their own finer grids (the hierarchy of uniform grids of Jevans
    and Wyvill 1989 and Cazals, Drettakis and Puech 1995).

    Returns
    -------
    int
        At least 1.
    """
    m = len(tris)
    res = auto_resolution((hi - lo)[None], [max(1.0, m / PROBE_TRIANGLES_PER_CELL)])[0]
    c = triangle_boxes(tris, centroids=True)[2]
    idx = np.clip(((c - lo) / (hi - lo) * res).astype(np.int64), 0, res - 1)
    flat = (idx[:, 2] * res[1] + idx[:, 1]) * res[0] + idx[:, 0]
    counts = np.bincount(flat, minlength=int(np.prod(res)))
    nonempty = counts[counts > 0]
    mean = m / max(1, len(nonempty))
    return max(1, int(nonempty[nonempty <= CLUSTER_FACTOR * mean].sum()))


def root_box(tris):
    """Bounds of the triangles, with a minimum thickness on flat axes and a tiny margin."""
    tlo, thi = triangle_boxes(tris)
    lo, hi = tlo.min(axis=0), thi.max(axis=0)
    ext = hi - lo
    big = max(float(ext.max()), 1e-300)
    thin = np.maximum(MIN_THICKNESS * big - ext, 0.0) * 0.5
    margin = 1e-6 * big + 1e-12 * np.abs(np.concatenate([lo, hi])).max()
    return lo - thin - margin, hi + thin + margin


def check_cells(total, max_cells, what):
    """``ValueError`` when ``what`` needs more than ``max_cells`` cells."""
    if total > max_cells:
        raise ValueError(
            f"{what} needs {int(total):,} cells, more than max_cells={max_cells:,}; "
            "lower the resolution/density or raise max_cells"
        )


# ---------------------------------------------------------------------- levels and layout


def build(tris, ids, resolution, density, spread, nesting, max_cells, mailbox):
    """The arrays of a (nested) grid over ``tris``, in the field order of :class:`~spacetrees.grid.GridLayout`.

    Parameters
    ----------
    tris, ids : (m, 9) float, (m,) int64
        Non-degenerate triangles and their scene indices (:func:`~spacetrees._kernels.triangles.valid_triangles`).
    resolution : (3,) int or None
        Root resolution; ``None``: ``density`` cells per triangle counted by the root rule, every
        triangle or, when ``spread``, those outside dense clusters (:func:`spread_triangles`).
    nesting : tuple
        ``(sub_density, threshold, max_depth, max_sub_cells)`` of :func:`build_grids`.
    max_cells, mailbox : int
        Checked options.
    """
    if len(tris) == 0:
        e = np.zeros
        return (e((0, 6)), e((0, 4), np.int64), e(0, np.int32), e(0, np.uint8), e(1, np.int32), e((0, 6)),
                e(0, np.int32), tris, ids, np.array([mailbox, 0], np.int64))
    if resolution is None:
        lo, hi = root_box(tris)
        want = density * (spread_triangles(tris, lo, hi) if spread else len(tris))
        what = f"density {density} over {len(tris):,} triangles"
        check_cells(want, max_cells, what)
        resolution = auto_resolution((hi - lo)[None], [want])[0]
        check_cells(int(np.prod(resolution)), max_cells, what)
    sub_density, threshold, max_depth, max_sub_cells = nesting
    grid_box, grid_dims, cells, list_start, list_box, items, levels = build_grids(
        tris, resolution, sub_density, threshold, max_depth, max_cells, max_sub_cells)
    perm, items = first_reference_order(items, len(tris))  # a cell's triangles: nearby rows
    occupied = np.packbits(cells != EMPTY, bitorder="little")
    return (grid_box, grid_dims, cells, occupied, list_start, list_box, items,
            np.ascontiguousarray(tris[perm]), ids[perm], np.array([mailbox, levels], np.int64))


_NO_CELLS = np.zeros(0, np.int64)  # the pair arrays of the counting pass (never written)
_NO_ROWS = np.zeros(0, np.int32)


def build_grids(tris, resolution, sub_density, threshold, max_depth, max_cells, max_sub_cells=None):
    """Bin ``tris`` into a root grid of ``resolution`` and, while the content asks for it, a finer grid in
    every cell listing more than ``threshold`` triangles.

    A refined cell's grid covers the bounds of the cell's own triangles (clipped to the cell:
    :func:`child_boxes`), so a small object deep inside a large cell gets a grid of its own size at
    once, whatever the scale; its resolution is ``sub_density`` cells per triangle of the cell that is
    not in a dense cluster (:func:`group_spread`, the root rule applied again inside the cell), at least
    :data:`MIN_SUB_CELLS` and at most ``max_sub_cells``, and the cluster's cell is refined in turn.
    Refinement stops where a cell holds at most ``threshold`` triangles, where it did not separate
    anything (a cell listing as many triangles as the cell it refines, and at most ``threshold`` of
    them smaller than half the cell), where the child's cells would
    be under :data:`MIN_CELL_PADS` binning pads, at ``max_depth`` levels (at most
    ``MAX_LEVELS - 1``), and where the cells would exceed ``max_cells`` (then crowded cells keep their
    lists).

    Returns the layout arrays ``grid_box, grid_dims, cells, list_start, list_box, items`` (see
    :class:`~spacetrees.grid.GridLayout`; triangle rows as in ``tris``) and the number of levels built.
    """
    m = len(tris)
    lo, hi = root_box(tris)
    res = np.asarray(resolution, np.int64)
    total = int(np.prod(res))
    check_cells(total, max_cells, f"a {res[0]}x{res[1]}x{res[2]} grid")
    tlo, thi, cent = triangle_boxes(tris, centroids=True)
    boxes = [np.concatenate([lo, hi])[None, :]]
    dims = [np.array([[res[0], res[1], res[2], 0]], np.int64)]
    parent_count = [np.array([m + 1], np.int64)]  # triangles of the cell each grid refines
    task_tri = np.arange(m, dtype=np.int32)
    task_grid = np.zeros(m, np.int64)
    level_grids = np.array([0], np.int64)  # grids of the level being binned
    level_cells = (0, total)  # its cell range
    per_level = []  # (counts, items, child) per level
    levels = 0
    while True:
        levels += 1
        grid_box = np.ascontiguousarray(np.concatenate(boxes))
        grid_dims = np.ascontiguousarray(np.concatenate(dims))
        offsets = np.zeros(len(task_tri) + 1, np.int64)
        scales = grid_scales(grid_box)
        bin_tasks(tris, task_tri, task_grid, grid_box, grid_dims, scales, False, offsets, _NO_CELLS, _NO_ROWS)
        np.cumsum(offsets, out=offsets)
        refs = int(offsets[-1])
        if refs > REFS_PER_CELL * max_cells:
            raise ValueError(
                f"the grid would hold {refs:,} triangle references, more than {REFS_PER_CELL} per allowed "
                f"cell (max_cells={max_cells:,}); lower the resolution/density or raise max_cells"
            )
        pair_cell = np.empty(refs, np.int64)
        pair_tri = np.empty(refs, np.int32)
        bin_tasks(tris, task_tri, task_grid, grid_box, grid_dims, scales, True, offsets, pair_cell, pair_tri)
        c0, c1 = level_cells
        cell_counts, items = sort_pairs(pair_cell, pair_tri, c0, c1 - c0)
        del pair_cell, pair_tri
        child = np.full(c1 - c0, -1, np.int32)
        per_level.append([cell_counts, items, child])
        if levels > max_depth:
            break
        crowded = np.flatnonzero(cell_counts > threshold)
        firsts = grid_dims[level_grids, 3]
        owner = level_grids[np.searchsorted(firsts, crowded + c0, side="right") - 1]
        pcount = np.concatenate(parent_count)
        if len(crowded) == 0:
            break
        # the crowded cells' triangles' bounds (inside the cells) become the next level's grids
        local = crowded + c0 - grid_dims[owner, 3]
        n = grid_dims[owner, :3]
        idx = np.stack([local % n[:, 0], (local // n[:, 0]) % n[:, 1], local // (n[:, 0] * n[:, 1])], 1)
        glo = grid_box[owner, :3]
        cs = (grid_box[owner, 3:] - glo) / n
        starts = np.concatenate([[0], np.cumsum(cell_counts)[:-1]])[crowded]
        cnt = cell_counts[crowded]
        run = np.concatenate([[0], np.cumsum(cnt)[:-1]])
        rows = np.ascontiguousarray(items[np.repeat(starts - run, cnt) + np.arange(int(cnt.sum()))])
        clo, chi = child_boxes(tlo, thi, rows, run, glo + idx * cs, glo + (idx + 1) * cs)
        # progress: the level separated something, or the cell holds more than threshold triangles
        # smaller than half the cell (a small object among large triangles), which a finer grid can
        # separate; copies of one triangle, or slivers through one point, stop here
        small = np.all(thi[rows] - tlo[rows] < 0.5 * np.repeat(cs, cnt, axis=0), axis=1)
        progress = (cnt < pcount[owner]) | (np.add.reduceat(small.astype(np.int64), run) > threshold)
        ext = chi - clo
        want = sub_density * cnt.astype(np.float64)
        big = cnt >= CLUSTER_FACTOR * PROBE_TRIANGLES_PER_CELL
        if big.any():
            probe = auto_resolution(ext[big], cnt[big] / PROBE_TRIANGLES_PER_CELL)
            want[big] = sub_density * group_spread(cent, rows, run[big], cnt[big],
                                                   np.ascontiguousarray(np.concatenate([clo[big], chi[big]], 1)), probe)
        want = np.maximum(want, MIN_SUB_CELLS)
        if max_sub_cells is not None:
            want = np.minimum(want, max_sub_cells)
        sub = auto_resolution(ext, want)
        if max_sub_cells is not None:  # rounding may exceed the cap: take cells off the longest axis
            for _ in range(3 * 64):
                over = np.flatnonzero(np.prod(sub, axis=1) > max_sub_cells)
                if len(over) == 0:
                    break
                ax = np.argmax(sub[over], axis=1)
                sub[over, ax] = np.maximum(sub[over, ax] - 1, 1)
        local = np.maximum(np.abs(clo), np.abs(chi)).max(axis=1)
        fine = np.all(ext / sub >= MIN_CELL_PADS * ABS_PAD * local[:, None], axis=1)  # the resolution limit
        n_sub = np.prod(sub, axis=1)
        fits = total + np.cumsum(np.where(fine & progress, n_sub, 0)) <= max_cells  # the memory budget, in cell order
        keep = fine & fits & progress
        if not keep.any():
            break
        if not keep.all():
            rows = rows[np.repeat(keep, cnt)]
        crowded, clo, chi, sub, n_sub, cnt = (a[keep] for a in (crowded, clo, chi, sub, n_sub, cnt))
        first_grid = len(grid_dims)
        new_ids = first_grid + np.arange(len(crowded), dtype=np.int64)
        child[crowded] = new_ids
        sub_first = total + np.concatenate([[0], np.cumsum(n_sub)[:-1]])
        boxes.append(np.concatenate([clo, chi], axis=1))
        dims.append(np.concatenate([sub, sub_first[:, None]], axis=1).astype(np.int64))
        parent_count.append(cnt.astype(np.int64))
        # tasks: the triangles of each crowded cell, binned into its child grid
        task_tri = rows
        task_grid = np.repeat(new_ids, cnt)
        level_grids = new_ids
        level_cells = (total, total + int(n_sub.sum()))
        total = level_cells[1]
    # assemble: crowded cells give their lists to their child grids
    all_counts, all_items, all_child = [], [], []
    for cell_counts, items, child in per_level:
        keep = child < 0
        all_items.append(items[np.repeat(keep, cell_counts)])
        all_counts.append(np.where(keep, cell_counts, 0))
        all_child.append(child)
    counts = np.concatenate(all_counts)
    child = np.concatenate(all_child).astype(np.int64)
    items = np.ascontiguousarray(np.concatenate(all_items))
    if len(items) >= 2**31:
        raise ValueError("the grid would hold 2**31 or more triangle references; lower the resolution/density")
    grid_box = np.ascontiguousarray(np.concatenate(boxes))
    grid_dims = np.ascontiguousarray(np.concatenate(dims))
    listed = np.flatnonzero(counts > 0)  # child cells have count 0
    cells = np.full(len(counts), EMPTY, np.int32)
    cells[listed] = np.arange(len(listed), dtype=np.int32)
    nested = child >= 0
    cells[nested] = (CHILD0 - child[nested]).astype(np.int32)
    list_start = np.zeros(len(listed) + 1, np.int32)
    np.cumsum(counts[listed], out=list_start[1:])
    list_box = np.empty((len(listed), 6))
    if len(listed):
        list_boxes(tris, items, list_start, _padded_cell_boxes(grid_box, grid_dims, listed), list_box)
    return grid_box, grid_dims, cells, list_start, list_box, items, levels


def _padded_cell_boxes(grid_box, grid_dims, cells):
    """Boxes ``(k, 6)`` of global cells ``cells``, enlarged on every side by twice the binning pad
    (:func:`cell_pad`), so that they hold every point a cell's list was binned for."""
    owner = np.searchsorted(grid_dims[:, 3], cells, side="right") - 1
    n = grid_dims[owner, :3]
    local = cells - grid_dims[owner, 3]
    idx = np.stack([local % n[:, 0], (local // n[:, 0]) % n[:, 1], local // (n[:, 0] * n[:, 1])], 1)
    lo = grid_box[owner, :3]
    cs = (grid_box[owner, 3:] - lo) / n
    pad = 2.0 * (REL_PAD * cs + ABS_PAD * grid_scales(grid_box)[owner][:, None])
    return np.ascontiguousarray(np.concatenate([lo + idx * cs - pad, lo + (idx + 1) * cs + pad], axis=1))
