"""``grid`` and ``nested_grid``: uniform and nested grids of cells with 3-D DDA traversal and mailboxing.

The lecture's second family of structures (space subdivision): a 3-D array of cells tiling the scene
bounds, each listing the triangles that really overlap it (Akenine-Möller's exact triangle/box test),
traversed cell by cell with the DDA of Amanatides and Woo (1987). The nested grid refines every
crowded cell into its own finer grid, recursively, for clumpy scenes such as the teapot in a stadium.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..accel import Accelerator, POINT_QUERIES, RAY_QUERIES
from .._kernels.triangles import valid_triangles
from .._validate import check_float, check_int
from . import _build, _points, _traverse

#: Default cells per triangle, chosen from ``benchmarks/grid_resolution.py``: with cell bounds the
#: rays/s curve is flat on ``uniform`` from 0.25 to 4 cells per triangle (0.74-0.84x the BVH, camera
#: and random rays), and ``sphere`` (a surface: its non-empty cells hold ~26 triangles at density 2)
#: gains up to density 4-8; 2 is within noise of the best on both at 70 bytes per triangle (4: 84).
DEFAULT_DENSITY = 2.0
#: Default limit on the total number of cells (about 12 bytes each).
DEFAULT_MAX_CELLS = 1 << 25


class GridLayout(NamedTuple):
    """Flat arrays of a uniform or nested grid (a uniform grid is a nested grid of one level).

    Attributes
    ----------
    grid_box : (g, 6) float64
        Box ``lox, loy, loz, hix, hiy, hiz`` of each grid; grid 0 is the root. Cell ``(i, j, k)`` of
        a grid spans ``lo + (i, j, k) * cs`` to ``lo + (i+1, j+1, k+1) * cs`` with
        ``cs = (hi - lo) / (nx, ny, nz)``; a child grid's box lies inside the cell box of its parent
        cell (since 2026-12-15 it covers only the bounds of that cell's triangles, clipped to the
        cell; the parent cell's space outside it is empty).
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


class _GridBase(Accelerator):
    """Shared build, validation and description of :class:`Grid` and :class:`NestedGrid`."""

    Layout = GridLayout
    kernels = _traverse

    #: Root rule: ``density`` cells per triangle outside dense clusters (else per triangle).
    SPREAD_ROOT = False

    def _nesting(self, o):  # (sub_density, threshold, max_depth, max_sub_cells)
        return 1.0, 1, 0, None

    def _build(self, scene, o):
        max_cells = check_int("max_cells", o["max_cells"], 1, 1 << 40)
        mailbox = check_int("mailbox", o["mailbox"], 0, 1 << 12)
        if mailbox & (mailbox - 1):
            raise ValueError(f"mailbox must be 0 or a power of two, got {mailbox}")
        nesting = self._nesting(o)
        res_opt, dens_opt = o["resolution"], o["density"]
        if res_opt is not None and dens_opt is not None:
            raise ValueError("give resolution or density, not both")
        res = density = None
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
            _build.check_cells(int(np.prod(res)), max_cells, f"a {res[0]}x{res[1]}x{res[2]} grid")
        else:
            density = self.DEFAULT_DENSITY if dens_opt is None else check_float("density", dens_opt, 0.0)
            if not density > 0:
                raise ValueError(f"density must be > 0 cells per triangle, got {dens_opt!r}")
        tris, ids = valid_triangles(scene, self.dtype)
        self.layout = GridLayout(*_build.build(tris, ids, res, density, self.SPREAD_ROOT, nesting, max_cells, mailbox))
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
        if len(L.prim_ids) and (L.prim_ids.min() < 0 or L.prim_ids.max() >= self.scene.n_prims):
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
    #: Point queries through :mod:`._points` (closest point, distance).
    CAPABILITIES = RAY_QUERIES | POINT_QUERIES
    point_kernels = _points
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
        A cell listing more than this many triangles gets a finer grid over the bounds of its own
        triangles (unless the cell it refines held as many: nothing separates; or its cells would be
        under 256 ulps of the scale; or ``max_cells`` is spent).
    sub_density : float
        Cells per triangle of a refined cell's own grid, counting the cell's triangles outside dense
        clusters (the root rule again, so clusters are found at every level), at least 64 cells.
    max_depth : int or None
        Optional cap on the levels of refinement below the root (0 = a uniform grid); ``None``: up to
        ``spacetrees.grid._traverse.MAX_LEVELS - 1``, as the content asks.
    max_sub_cells : int or None
        Most cells of one refined cell's grid.
    max_cells, mailbox, dtype
        As for :class:`Grid` (``max_cells`` counts the cells of all levels).
    """

    NAME = "nested_grid"
    DEFAULT_DENSITY = 1.0
    SPREAD_ROOT = True
    OPTIONS = {"resolution": None, "density": None, "threshold": 16, "sub_density": 2.0, "max_depth": None,
               "max_sub_cells": 512, "max_cells": DEFAULT_MAX_CELLS, "mailbox": 64, "dtype": "float32"}

    def _nesting(self, o):
        sub = check_float("sub_density", o["sub_density"], 0.0)
        if not sub > 0:
            raise ValueError(f"sub_density must be > 0, got {o['sub_density']!r}")
        threshold = check_int("threshold", o["threshold"], 1)
        cap = _traverse.MAX_LEVELS - 1
        depth = cap if o["max_depth"] is None else check_int("max_depth", o["max_depth"], 0, cap)
        max_sub = o.get("max_sub_cells")
        max_sub = None if max_sub is None else check_int("max_sub_cells", max_sub, 1)
        return sub, threshold, depth, max_sub
