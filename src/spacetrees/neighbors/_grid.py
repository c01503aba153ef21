"""A uniform grid of cells over points: the other classic answer to the post-office problem."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import _grid_query, _query
from ._kdtree import _as_points, _epsfac, _pmode, _power, KDTree

#: Default mean number of points per cell.
POINTS_PER_CELL = 2.0
#: Largest number of cells a grid may have.
MAX_CELLS = 1 << 26


class PointGridLayout(NamedTuple):
    """Flat arrays of a uniform point grid (``c`` cells, x fastest).

    Attributes
    ----------
    points : (n, m) float32 or float64
        The points sorted by cell (the dtype of the data).
    indices : (n,) int64
        Data index of each row of ``points``.
    lo : (m,) float64
        Grid origin (the lower corner of the data's bounds).
    cell : (m,) float64
        Cell size along each axis.
    dims : (m,) int64
        Cells along each axis; cell ``(i0, i1, ...)`` is ``i0 + dims[0] * (i1 + dims[1] * ...)``.
    cell_start : (c + 1,) int64
        Rows of cell ``c`` are ``cell_start[c]:cell_start[c + 1]``.
    """

    points: np.ndarray
    indices: np.ndarray
    lo: np.ndarray
    cell: np.ndarray
    dims: np.ndarray
    cell_start: np.ndarray


class PointGrid:
    """Uniform grid over ``n`` points of dimension ``m`` with :class:`KDTree`'s ``query`` and
    ``query_ball_point`` (same arguments, results and errors; no periodic box).

    A grid answers the post-office query in O(1) expected time when the points are spread evenly; on
    clustered points most cells are empty and a few are crowded, which is where a tree wins.

    Parameters
    ----------
    data : (n, m) array_like
        Points (float32 and float64 kept as given; distances in float64).
    cell : float or (m,) array_like, optional
        Cell size. Default: cubic cells holding :data:`POINTS_PER_CELL` points on average over the
        data's bounds.

    Attributes
    ----------
    data : (n, m) ndarray
    n, m : int
    maxes, mins : (m,) float64
    layout : PointGridLayout

    Raises
    ------
    ValueError
        On a wrong shape, non-finite points, a non-positive ``cell`` or more than :data:`MAX_CELLS`
        cells.

    Examples
    --------
    >>> import numpy as np
    >>> from spacetrees.neighbors import PointGrid
    >>> grid = PointGrid(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [3.0, 3.0]]))
    >>> d, i = grid.query([[0.9, 0.1], [2.0, 2.5]], k=2)
    >>> d.round(3).tolist(), i.tolist()
    ([[0.141, 0.906], [1.118, 2.062]], [[1, 0], [3, 2]])
    """

    def __init__(self, data, cell=None):
        arr = _as_points(data, "data")
        if arr.ndim != 2:
            raise ValueError("data must be of shape (n, m), where there are n points of dimension m")
        if arr.size and not np.isfinite(arr).all():
            raise ValueError("data must be finite, check for nan or inf values")
        self.data = arr
        self.n, self.m = int(arr.shape[0]), int(arr.shape[1])
        self.mins = arr.min(axis=0).astype(np.float64) if self.n else np.zeros(self.m)
        self.maxes = arr.max(axis=0).astype(np.float64) if self.n else np.zeros(self.m)
        ext = self.maxes - self.mins
        if cell is None:
            active = ext > 0
            k = int(active.sum())
            if k == 0 or self.n == 0:
                size = np.ones(self.m)
            else:
                vol = float(np.prod(ext[active]))
                side = (vol * POINTS_PER_CELL / self.n) ** (1.0 / k)
                size = np.full(self.m, side)
        else:
            size = np.empty(self.m)
            try:
                size[:] = cell
            except ValueError as exc:
                raise ValueError(f"cell must be a number or {self.m} numbers, got {cell!r}") from exc
            if not (np.isfinite(size).all() and (size > 0).all()):
                raise ValueError(f"cell must be positive and finite, got {cell!r}")
        dims = np.maximum(1, np.ceil(ext / size * (1 + 1e-12)).astype(np.int64))
        dims = np.where(ext / size >= dims, dims + 1, dims)  # the largest point falls inside
        if float(np.prod(dims.astype(np.float64))) > MAX_CELLS:
            raise ValueError(f"cell={cell!r} gives {int(np.prod(dims.astype(np.float64))):,} cells, more than "
                             f"{MAX_CELLS:,}; use larger cells")
        if self.m == 0:
            dims = np.zeros(0, np.int64)
        ids = np.zeros(self.n, np.int64)
        stride = 1
        for c in range(self.m):
            i = np.clip(np.floor((arr[:, c] - self.mins[c]) / size[c]).astype(np.int64), 0, dims[c] - 1)
            ids += i * stride
            stride *= int(dims[c])
        order = np.argsort(ids, kind="stable")
        counts = np.bincount(ids, minlength=stride)
        cell_start = np.zeros(stride + 1, np.int64)
        np.cumsum(counts, out=cell_start[1:])
        self.layout = PointGridLayout(np.ascontiguousarray(arr[order]), order.astype(np.int64),
                                      self.mins.copy(), size, dims.astype(np.int64), cell_start)

    _queries = KDTree._queries
    _order = KDTree._order
    _run = KDTree._run
    boxsize = None
    _box = None

    def query(self, x, k=1, eps=0, p=2, distance_upper_bound=np.inf, workers=1):
        """The ``k`` nearest neighbours of each query point; arguments, results and errors as
        :meth:`KDTree.query`."""
        shape, xs = self._queries(x)
        if np.ndim(k) == 0:
            if k is None or isinstance(k, bool) or not float(k) == int(k) or int(k) < 1:
                raise ValueError(f"k must be >= 1, got {k!r}")
            ks, single = np.arange(1, int(k) + 1, dtype=np.int64), True
        else:
            ks = np.asarray(k)
            if ks.ndim != 1 or ks.dtype.kind not in "iu" or (len(ks) and ks.min() < 1):
                raise ValueError(f"k must be >= 1, got {k!r}")
            ks, single = ks.astype(np.int64), False
        pmode, pp = _pmode(p)
        epsfac = _epsfac(eps, pmode, pp)
        dub = float(distance_upper_bound)
        if np.isnan(dub) or dub < 0:
            raise ValueError(f"distance_upper_bound must be >= 0, got {distance_upper_bound!r}")
        kmax = int(ks.max()) if len(ks) else 1
        out_d = np.empty((len(xs), kmax))
        out_i = np.empty((len(xs), kmax), np.int64)
        L = self.layout
        if len(xs):
            self._run(_grid_query.grid_knn, workers, L.points, L.indices, L.lo, L.cell, L.dims, L.cell_start,
                      xs, self._order(xs), kmax, pmode, pp, epsfac, float(_power(dub, pmode, pp)), out_d, out_i)
        out_i = out_i.astype(np.intp, copy=False)
        if single and kmax == 1:
            if shape == ():
                return np.float64(out_d[0, 0]), np.intp(out_i[0, 0])
            return out_d[:, 0].reshape(shape), out_i[:, 0].reshape(shape)
        sel = ks - 1
        return out_d[:, sel].reshape(shape + (len(ks),)), out_i[:, sel].reshape(shape + (len(ks),))

    def query_ball_point(self, x, r, p=2.0, eps=0, workers=1, return_sorted=None, return_length=False):
        """Indices of the points within ``r`` of each query point; arguments, results and errors as
        :meth:`KDTree.query_ball_point` (``eps`` is accepted and checked; the grid search is exact)."""
        shape, xs = self._queries(x)
        rr = np.asarray(r, np.float64)
        if rr.size and (np.isnan(rr).any() or (rr < 0).any()):
            raise ValueError(f"r must be >= 0 (the ball radius), got {r!r}")
        rr = np.ascontiguousarray(np.broadcast_to(rr, shape)).reshape(-1)
        pmode, pp = _pmode(p)
        _epsfac(eps, pmode, pp)
        rp = np.ascontiguousarray(_power(rr, pmode, pp), np.float64)
        L = self.layout
        nq = len(xs)
        order = self._order(xs)
        counts = np.zeros(nq, np.int64)
        offsets = np.zeros(nq + 1, np.int64)
        args = (L.points, L.indices, L.lo, L.cell, L.dims, L.cell_start, xs, order, rp, rr, pmode, pp)
        self._run(_grid_query.grid_ball, workers, *args, _query.COUNT, offsets, counts, np.zeros(0, np.int64))
        np.cumsum(counts, out=offsets[1:])
        if return_length:
            c = counts.astype(np.intp)
            return int(c[0]) if shape == () else c.reshape(shape)
        out_i = np.empty(int(offsets[-1]), np.int64)
        self._run(_grid_query.grid_ball, workers, *args, _query.FILL, offsets, counts, out_i)
        if len(out_i):
            o = np.lexsort((out_i, np.repeat(np.arange(nq), counts)))
            out_i = out_i[o]
        flat, off = out_i.tolist(), offsets.tolist()
        if shape == ():
            return flat
        res = np.empty(nq, dtype=object)
        for q in range(nq):
            res[q] = flat[off[q]:off[q + 1]]
        return res.reshape(shape)

    def __repr__(self):
        return f"PointGrid(n={self.n}, m={self.m}, dims={self.layout.dims.tolist()})"
