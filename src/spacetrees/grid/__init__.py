"""``grid`` and ``nested_grid``: uniform and nested grids of cells with 3-D DDA traversal and mailboxing.

The lecture's second family of structures (space subdivision): a 3-D array of cells tiling the scene
bounds, each listing the triangles that really overlap it (Akenine-Möller's exact triangle/box test),
traversed cell by cell with the DDA of Amanatides and Woo (1987). The nested grid refines every
crowded cell into its own finer grid, recursively, for clumpy scenes such as the teapot in a stadium.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..accel import Accelerator
from .._kernels.triangles import valid_triangles
from .._validate import check_float, check_int
from . import _build, _traverse

#: Default cells per triangle, chosen from ``benchmarks/grid_resolution.py``: with cell bounds the
#: rays/s curve is flat on ``uniform`` from 0.25 to 4 cells per triangle (0.74-0.84x the BVH, camera
#: and random rays), and ``sphere`` (a surface: its non-empty cells hold ~26 triangles at density 2)
#: gains up to density 4-8; 2 is within noise of the best on both at 70 bytes per triangle (4: 84).
DEFAULT_DENSITY = 2.0
#: Default limit on the total number of cells (about 12 bytes each).
DEFAULT_MAX_CELLS = 1 << 25
#: Triangle references allowed per allowed cell (the pair arrays cost 12 bytes per reference).
REFS_PER_CELL = 4
#: Minimum thickness of a grid along a flat axis, relative to its largest extent.
MIN_THICKNESS = 1e-3


class GridLayout(NamedTuple):
    """Flat arrays of a uniform or nested grid (a uniform grid is a nested grid of one level).

    Attributes
    ----------
    grid_box : (g, 6) float64
        Box ``lox, loy, loz, hix, hiy, hiz`` of each grid; grid 0 is the root. Cell ``(i, j, k)`` of
        a grid spans ``lo + (i, j, k) * cs`` to ``lo + (i+1, j+1, k+1) * cs`` with
        ``cs = (hi - lo) / (nx, ny, nz)``; a child grid's box is the cell box of its parent cell.
    grid_dims : (g, 4) int64
        ``nx, ny, nz, first``: the grid's resolution and its first cell in the cell arrays (cells of a
        grid are consecutive, x fastest: ``first + (k*ny + j)*nx + i``).
    cells : (c,) int32
        One entry per cell: ``r >= 0``, the cell lists ``items[list_start[r]:list_start[r+1]]``;
        ``-1`` (:data:`~spacetrees.grid._traverse.EMPTY`), the cell is empty; ``<= -2``, it holds the
        finer grid ``-2 - value`` instead (nested grids), which always comes after its parent in the
        grid order. Lists are numbered in cell order.
    occupied : (ceil(c / 8),) uint8
        Bit ``c & 7`` of byte ``c >> 3`` is set when cell ``c`` is not empty (little-endian bit order,
        ``np.packbits(cells != -1, bitorder="little")``): the walk reads this bit for every cell it
        crosses and the cell's entry only when the bit is set.
    list_start : (r + 1,) int32
        Start of each list in ``items`` (non-decreasing; ``list_start[r+1]`` ends list ``r``).
    list_box : (r, 6) float64
        Bounds of each list's triangles clipped to its (slightly padded) cell, ``lo, hi``: a ray is
        tested against it before the list's triangles.
    items : (k,) int32
        Rows of ``tris`` listed by the cells, ascending within a cell.
    tris : (m', 9) float32 or float64
        Non-degenerate triangles, in first-reference order (the order the lists first name them),
        so that a cell's triangles are (mostly) consecutive rows.
    prim_ids : (m',) int64
        Scene triangle index of each row of ``tris``.
    params : (2,) int64
        ``mailbox`` entries (0 or a power of two) and the number of grid levels.
    """

    grid_box: np.ndarray
    grid_dims: np.ndarray
    cells: np.ndarray
    occupied: np.ndarray
    list_start: np.ndarray
    list_box: np.ndarray
    items: np.ndarray
    tris: np.ndarray
    prim_ids: np.ndarray
    params: np.ndarray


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


#: Probe grid of the nested grid's root rule: about this many triangles per probe cell...
PROBE_TRIANGLES_PER_CELL = 16
#: ...and a probe cell holding more than this many times the mean count of the non-empty probe cells
#: is a cluster, whose triangles the root resolution leaves to finer levels.
CLUSTER_FACTOR = 8.0


def spread_triangles(tris, lo, hi):
    """Number of triangles that are not in dense clusters (the root rule of :class:`NestedGrid`).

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
    c = tris.astype(np.float64).reshape(m, 3, 3).mean(axis=1)
    idx = np.clip(((c - lo) / (hi - lo) * res).astype(np.int64), 0, res - 1)
    flat = (idx[:, 2] * res[1] + idx[:, 1]) * res[0] + idx[:, 0]
    counts = np.bincount(flat, minlength=int(np.prod(res)))
    nonempty = counts[counts > 0]
    mean = m / max(1, len(nonempty))
    return max(1, int(nonempty[nonempty <= CLUSTER_FACTOR * mean].sum()))


def _root_box(tris):
    """Bounds of the triangles, with a minimum thickness on flat axes and a tiny margin."""
    t = tris.astype(np.float64).reshape(-1, 3)
    lo, hi = t.min(axis=0), t.max(axis=0)
    ext = hi - lo
    big = max(float(ext.max()), 1e-300)
    thin = np.maximum(MIN_THICKNESS * big - ext, 0.0) * 0.5
    margin = 1e-6 * big + 1e-12 * np.abs(np.concatenate([lo, hi])).max()
    return lo - thin - margin, hi + thin + margin


def _check_cells(total, max_cells, what):
    if total > max_cells:
        raise ValueError(
            f"{what} needs {int(total):,} cells, more than max_cells={max_cells:,}; "
            "lower the resolution/density or raise max_cells"
        )


def build_grids(tris, resolution, sub_density, threshold, max_depth, max_cells, max_sub_cells=None):
    """Bin ``tris`` into a root grid of ``resolution`` and, while ``max_depth`` allows, a finer grid in
    every cell listing more than ``threshold`` triangles (``sub_density`` cells per triangle of it).

    Returns the layout arrays ``grid_box, grid_dims, cells, list_start, list_box, items`` (see
    :class:`GridLayout`; triangle rows as in ``tris``) and the number of levels built.
    """
    m = len(tris)
    lo, hi = _root_box(tris)
    scale = float(np.abs(np.concatenate([lo, hi])).max())
    res = np.asarray(resolution, np.int64)
    total = int(np.prod(res))
    _check_cells(total, max_cells, f"a {res[0]}x{res[1]}x{res[2]} grid")
    boxes = [np.concatenate([lo, hi])[None, :]]
    dims = [np.array([[res[0], res[1], res[2], 0]], np.int64)]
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
        counts = np.empty(len(task_tri), np.int64)
        _build.count_pass(tris, task_tri, task_grid, grid_box, grid_dims, scale, counts)
        offsets = np.zeros(len(task_tri) + 1, np.int64)
        np.cumsum(counts, out=offsets[1:])
        refs = int(offsets[-1])
        if refs > REFS_PER_CELL * max_cells:
            raise ValueError(
                f"the grid would hold {refs:,} triangle references, more than {REFS_PER_CELL} per allowed "
                f"cell (max_cells={max_cells:,}); lower the resolution/density or raise max_cells"
            )
        pair_cell = np.empty(refs, np.int64)
        pair_tri = np.empty(refs, np.int32)
        _build.fill_pass(tris, task_tri, task_grid, grid_box, grid_dims, scale, offsets, pair_cell, pair_tri)
        c0, c1 = level_cells
        cell_counts, items = _build.sort_pairs(pair_cell, pair_tri, c0, c1 - c0)
        del pair_cell, pair_tri
        child = np.full(c1 - c0, -1, np.int32)
        crowded = np.flatnonzero(cell_counts > threshold) if levels <= max_depth else np.zeros(0, np.int64)
        per_level.append([cell_counts, items, child])
        if len(crowded) == 0:
            break
        # the crowded cells' boxes become the next level's grids
        firsts = grid_dims[level_grids, 3]
        owner = level_grids[np.searchsorted(firsts, crowded + c0, side="right") - 1]
        local = crowded + c0 - grid_dims[owner, 3]
        n = grid_dims[owner, :3]
        idx = np.stack([local % n[:, 0], (local // n[:, 0]) % n[:, 1], local // (n[:, 0] * n[:, 1])], 1)
        glo = grid_box[owner, :3]
        cs = (grid_box[owner, 3:] - glo) / n
        clo = glo + idx * cs
        chi = glo + (idx + 1) * cs
        want = sub_density * cell_counts[crowded]
        if max_sub_cells is not None:
            want = np.minimum(want, max_sub_cells)
        sub = auto_resolution(chi - clo, want)
        n_sub = np.prod(sub, axis=1)
        _check_cells(total + int(n_sub.sum()), max_cells, f"a nested grid of {levels + 1} levels")
        first_grid = len(grid_dims)
        new_ids = first_grid + np.arange(len(crowded), dtype=np.int64)
        child[crowded] = new_ids
        sub_first = total + np.concatenate([[0], np.cumsum(n_sub)[:-1]])
        boxes.append(np.concatenate([clo, chi], axis=1))
        dims.append(np.concatenate([sub, sub_first[:, None]], axis=1).astype(np.int64))
        # tasks: the triangles of each crowded cell, binned into its child grid
        starts = np.concatenate([[0], np.cumsum(cell_counts)[:-1]])[crowded]
        cnt = cell_counts[crowded]
        run = np.concatenate([[0], np.cumsum(cnt)[:-1]])
        pos = np.repeat(starts - run, cnt) + np.arange(int(cnt.sum()))
        task_tri = np.ascontiguousarray(items[pos])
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
    cells = np.full(len(counts), _traverse.EMPTY, np.int32)
    cells[listed] = np.arange(len(listed), dtype=np.int32)
    nested = child >= 0
    cells[nested] = (_traverse.CHILD0 - child[nested]).astype(np.int32)
    list_start = np.zeros(len(listed) + 1, np.int32)
    np.cumsum(counts[listed], out=list_start[1:])
    list_box = np.empty((len(listed), 6))
    if len(listed):
        _build.list_boxes(tris, items, list_start, _padded_cell_boxes(grid_box, grid_dims, listed, scale), list_box)
    return grid_box, grid_dims, cells, list_start, list_box, items, levels


def _padded_cell_boxes(grid_box, grid_dims, cells, scale):
    """Boxes ``(k, 6)`` of global cells ``cells``, enlarged on every side by twice the binning pad
    (:func:`_build.cell_pad`), so that they hold every point a cell's list was binned for."""
    owner = np.searchsorted(grid_dims[:, 3], cells, side="right") - 1
    n = grid_dims[owner, :3]
    local = cells - grid_dims[owner, 3]
    idx = np.stack([local % n[:, 0], (local // n[:, 0]) % n[:, 1], local // (n[:, 0] * n[:, 1])], 1)
    lo = grid_box[owner, :3]
    cs = (grid_box[owner, 3:] - lo) / n
    pad = 2.0 * (_build.REL_PAD * cs + _build.ABS_PAD * scale)
    return np.ascontiguousarray(np.concatenate([lo + idx * cs - pad, lo + (idx + 1) * cs + pad], axis=1))


class _GridBase(Accelerator):
    """Shared build, validation and description of :class:`Grid` and :class:`NestedGrid`."""

    Layout = GridLayout
    kernels = _traverse

    def _nesting(self, o):  # (sub_density, threshold, max_depth, max_sub_cells)
        return 1.0, 1, 0, None

    def _root_triangles(self, tris, lo, hi):  # the N of the root's ``density * N`` cells
        return len(tris)

    def _build(self, scene, o):
        max_cells = check_int("max_cells", o["max_cells"], 1, 1 << 40)
        mailbox = check_int("mailbox", o["mailbox"], 0, 1 << 12)
        if mailbox & (mailbox - 1):
            raise ValueError(f"mailbox must be 0 or a power of two, got {mailbox}")
        sub_density, threshold, max_depth, max_sub = self._nesting(o)
        res_opt, dens_opt = o["resolution"], o["density"]
        if res_opt is not None and dens_opt is not None:
            raise ValueError("give resolution or density, not both")
        if res_opt is not None:
            if isinstance(res_opt, (int, np.integer)) and not isinstance(res_opt, bool):
                res_opt = (res_opt,) * 3
            try:
                res = [check_int("resolution", r, 1, 1 << 20) for r in res_opt]
            except TypeError:
                raise TypeError(f"resolution must be an int or 3 ints (nx, ny, nz), got {res_opt!r}") from None
            if len(res) != 3:
                raise ValueError(f"resolution must be 3 ints (nx, ny, nz), got {res_opt!r}")
            o["resolution"] = res
            _check_cells(int(np.prod(res)), max_cells, f"a {res[0]}x{res[1]}x{res[2]} grid")
        else:
            density = self.DEFAULT_DENSITY if dens_opt is None else check_float("density", dens_opt, 0.0)
            if not density > 0:
                raise ValueError(f"density must be > 0 cells per triangle, got {dens_opt!r}")
        tris, ids = valid_triangles(scene, self.dtype)
        if len(tris) == 0:
            e = np.zeros
            self.layout = GridLayout(e((0, 6)), e((0, 4), np.int64), e(0, np.int32), e(0, np.uint8),
                                     e(1, np.int32), e((0, 6)),
                                     e(0, np.int32), tris, ids, np.array([mailbox, 0], np.int64))
            self._restore()
            return
        if res_opt is None:
            lo, hi = _root_box(tris)
            want = density * self._root_triangles(tris, lo, hi)
            _check_cells(want, max_cells, f"density {density} over {len(tris):,} triangles")
            res = auto_resolution((hi - lo)[None], [want])[0]
            _check_cells(int(np.prod(res)), max_cells, f"density {density} over {len(tris):,} triangles")
        grid_box, grid_dims, cells, list_start, list_box, items, levels = build_grids(
            tris, res, sub_density, threshold, max_depth, max_cells, max_sub)
        perm, items = _build.first_reference_order(items, len(tris))  # a cell's triangles: nearby rows
        occupied = np.packbits(cells != _traverse.EMPTY, bitorder="little")
        self.layout = GridLayout(grid_box, grid_dims, cells, occupied, list_start, list_box, items,
                                 np.ascontiguousarray(tris[perm]), ids[perm], np.array([mailbox, levels], np.int64))
        self._restore()

    def _kernel_args(self):
        # the layout, then the per-grid cell sizes derived from it (not stored: see _restore)
        return tuple(self.layout) + (self._grid_cs,)

    def _restore(self):
        L = self.layout

        def fail(why):
            raise ValueError(f"corrupt {self.NAME} structure: {why}")

        want = {"grid_box": (np.float64, 2), "grid_dims": (np.int64, 2), "cells": (np.int32, 1),
                "occupied": (np.uint8, 1), "list_start": (np.int32, 1), "list_box": (np.float64, 2),
                "items": (np.int32, 1), "prim_ids": (np.int64, 1), "params": (np.int64, 1)}
        for name, (dt, nd) in want.items():
            a = getattr(L, name)
            if not isinstance(a, np.ndarray) or a.dtype != dt or a.ndim != nd:
                fail(f"{name} must be a {nd}-D {np.dtype(dt).name} array")
        if L.tris.dtype != np.dtype(self.dtype) or L.tris.ndim != 2 or L.tris.shape[1] != 9:
            fail(f"tris must be (m, 9) {np.dtype(self.dtype).name}")
        g = len(L.grid_box)
        c = len(L.cells)
        r = len(L.list_start) - 1
        if L.grid_box.shape != (g, 6) or L.grid_dims.shape != (g, 4) or r < 0 or L.list_box.shape != (r, 6):
            fail("grid and list arrays have inconsistent shapes")
        if not np.array_equal(L.occupied, np.packbits(L.cells != _traverse.EMPTY, bitorder="little")):
            fail("occupied must hold one bit per cell, set where the cell is not empty")
        if L.prim_ids.shape != (len(L.tris),) or L.params.shape != (2,):
            fail("prim_ids or params have the wrong shape")
        mb, levels = int(L.params[0]), int(L.params[1])
        if mb < 0 or mb > 1 << 12 or (mb & (mb - 1)) or not 0 <= levels <= _traverse.MAX_LEVELS:
            fail("params out of range")
        if not np.isfinite(L.grid_box).all() or np.any(L.grid_box[:, 3:] <= L.grid_box[:, :3]):
            fail("grid boxes must be finite and non-empty")
        if g and (np.any(L.grid_dims[:, :3] < 1) or np.any(L.grid_dims[:, 3] < 0)):
            fail("grid resolutions must be positive")
        if g and np.any(np.prod(L.grid_dims[:, :3].astype(np.float64), axis=1) + L.grid_dims[:, 3] > c):
            fail("a grid's cells lie outside the cell arrays")
        starts = L.list_start.astype(np.int64)
        if starts[0] < 0 or np.any(np.diff(starts) < 0) or starts[-1] > len(L.items):
            fail("cell lists lie outside items")
        if c and L.cells.max() >= r:
            fail("cells name lists that do not exist")
        child = np.where(L.cells <= _traverse.CHILD0, _traverse.CHILD0 - L.cells.astype(np.int64), -1)
        if len(L.items) and (L.items.min() < 0 or L.items.max() >= len(L.tris)):
            fail("cell items out of range")
        if c and child.max() >= g:
            fail("cell children out of range")
        if len(L.prim_ids) and (L.prim_ids.min() < 0 or L.prim_ids.max() >= self.scene.n_triangles):
            fail("prim_ids out of range")
        if (g == 0) != (c == 0):
            fail("cells without grids")
        depth = _build.grid_depths(L.grid_dims, child)
        if g and (depth.min() < 0 or depth.max() >= _traverse.MAX_LEVELS):
            fail("grid nesting is inconsistent or deeper than the traversal supports")
        self.depth = int(depth.max()) if g else 0
        # cell size (hi - lo) / n of every grid (the same division as the builder's) and its inverse,
        # so that entering or resuming a grid in the walk costs no division
        cs = (L.grid_box[:, 3:] - L.grid_box[:, :3]) / np.maximum(L.grid_dims[:, :3], 1)
        self._grid_cs = np.ascontiguousarray(np.concatenate([cs, 1.0 / cs], axis=1))

    def _info(self):
        L = self.layout
        leaf = L.cells > _traverse.CHILD0
        sizes = np.diff(L.list_start.astype(np.int64))
        counts = np.where(L.cells >= 0, sizes[np.maximum(L.cells, 0)] if len(sizes) else 0, 0)
        nonempty = counts > 0
        out = {
            "depth": self.depth,
            "grids": int(len(L.grid_box)),
            "cells": int(len(L.cells)),
            "nonempty_cells": int(nonempty.sum()),
            "empty_cell_fraction": float(1 - nonempty.sum() / max(1, leaf.sum())),
            "references": int(len(L.items)),
            "references_per_triangle": float(len(L.items) / max(1, len(L.tris))),
            "mean_triangles_per_nonempty_cell": float(counts[nonempty].mean()) if nonempty.any() else 0.0,
            "max_triangles_per_cell": int(counts.max()) if len(counts) else 0,
            "cells_per_triangle": float(len(L.cells) / max(1, len(L.tris))),
            "mailbox": int(L.params[0]),
        }
        if len(L.grid_box):
            n = L.grid_dims[0, :3]
            out["resolution"] = [int(x) for x in n]
            out["cell_size"] = [float(x) for x in (L.grid_box[0, 3:] - L.grid_box[0, :3]) / n]
            out["bounds"] = [float(x) for x in L.grid_box[0]]
        return out


class Grid(_GridBase):
    """Uniform grid: a 3-D array of cells tiling the scene bounds, each listing the triangles that
    really overlap it; 3-D DDA traversal (Amanatides and Woo 1987) with a per-ray mailbox.

    Options
    -------
    resolution : (3,) int or int, optional
        Cells along x, y, z. Default: from ``density``.
    density : float, optional
        Cells per (non-degenerate) triangle, ``cells = density * N``, with (nearly) cubic cells.
        Default :data:`DEFAULT_DENSITY`, chosen from the rays/s curve of
        ``benchmarks/grid_resolution.py``.
    max_cells : int
        Largest number of cells a build may allocate (a larger request is a ``ValueError``); triangle
        references are limited to ``4 * max_cells``.
    mailbox : int
        Entries of the per-ray mailbox (a power of two; 0 disables mailboxing).
    dtype : {"float32", "float64"}
        Storage precision of the triangles (arithmetic is float64 either way).
    """

    NAME = "grid"
    DEFAULT_DENSITY = DEFAULT_DENSITY
    OPTIONS = {"resolution": None, "density": None, "max_cells": DEFAULT_MAX_CELLS, "mailbox": 64,
               "dtype": "float32"}


class NestedGrid(_GridBase):
    """Nested grid: a coarse uniform grid whose crowded cells hold their own finer grid, recursively;
    3-D DDA at every level (the lecture's answer to clumpy scenes, e.g. the teapot in a stadium).

    Options
    -------
    resolution, density : optional
        Of the root grid, as for :class:`Grid` (default density :data:`NestedGrid.DEFAULT_DENSITY`).
    threshold : int
        A cell listing more than this many triangles gets a finer grid (while ``max_depth`` allows).
    sub_density : float
        Cells per triangle of a refined cell's own grid.
    max_depth : int
        Levels of refinement below the root (0 = a uniform grid); at most
        ``spacetrees.grid._traverse.MAX_LEVELS - 1``.
    max_cells, mailbox, dtype
        As for :class:`Grid` (``max_cells`` counts the cells of all levels).
    """

    NAME = "nested_grid"
    DEFAULT_DENSITY = 1.0
    OPTIONS = {"resolution": None, "density": None, "threshold": 16, "sub_density": 2.0, "max_depth": 3,
               "max_sub_cells": 512, "max_cells": DEFAULT_MAX_CELLS, "mailbox": 64, "dtype": "float32"}

    def _nesting(self, o):
        sub = check_float("sub_density", o["sub_density"], 0.0)
        if not sub > 0:
            raise ValueError(f"sub_density must be > 0, got {o['sub_density']!r}")
        threshold = check_int("threshold", o["threshold"], 1)
        depth = check_int("max_depth", o["max_depth"], 0, _traverse.MAX_LEVELS - 1)
        max_sub = o.get("max_sub_cells")
        max_sub = None if max_sub is None else check_int("max_sub_cells", max_sub, 1)
        return sub, threshold, depth, max_sub

    def _root_triangles(self, tris, lo, hi):
        return spread_triangles(tris, lo, hi)
