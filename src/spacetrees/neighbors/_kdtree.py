"""The public point k-d tree: scipy's ``KDTree`` / ``cKDTree`` interface over the Numba kernels."""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from .. import _dask
from .._config import set_threads
from . import _build, _query

#: Queries below this count are processed in their given order (the Morton sort would cost more).
SORT_MIN_QUERIES = 4096


class KDTreeLayout(NamedTuple):
    """Flat arrays of a point k-d tree (node 0 is the root; ``s`` nodes).

    Attributes
    ----------
    points : (n, m) float32 or float64
        The points in tree order (the dtype of the data): node ``i`` owns rows
        ``start[i]:end[i]``, and the rows of a leaf are read one after the other by the queries.
    indices : (n,) int64
        Index in the caller's data of each row of ``points``.
    lo, hi : (s, m) float64
        Box of each node: the bounds of its points (``compact_nodes=True``) or the cell cut out by
        the splits above it.
    start, end : (s,) int64
        Rows of each node.
    child : (s,) int64
        First child of each inner node (the second is ``child + 1``; the first holds the points with
        the smaller coordinates); ``-1`` for a leaf.
    split_dim : (s,) int64
        Split axis of each inner node, ``-1`` for a leaf.
    split : (s,) float64
        Split coordinate of each inner node.
    params : (1,) int64
        The number of levels (the traversal stacks hold ``levels + 2`` entries).
    """

    points: np.ndarray
    indices: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    start: np.ndarray
    end: np.ndarray
    child: np.ndarray
    split_dim: np.ndarray
    split: np.ndarray
    params: np.ndarray


def _as_points(value, name):
    arr = np.asarray(value)
    if arr.dtype.kind == "c":
        raise TypeError(f"KDTree does not work with complex data ({name})")
    if arr.dtype not in (np.float32, np.float64):
        arr = arr.astype(np.float64)
    return arr


def _workers(workers):
    if workers is None:
        return 1
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)):
        raise TypeError(f"workers must be an int, got {type(workers).__name__}")
    workers = int(workers)
    if workers == -1:
        count = os.cpu_count()
        if count is None:
            raise NotImplementedError(
                "Cannot determine the number of cpus using os.cpu_count(), cannot use -1 for the number of workers")
        return count
    if workers < 1:
        raise ValueError(f"Invalid number of workers {workers}, must be -1 or > 0")
    return workers


def _pmode(p):
    try:
        p = float(p)
    except (TypeError, ValueError):
        raise TypeError(f"p must be a number, got {type(p).__name__}") from None
    if not p >= 1:
        raise ValueError("Only p-norms with 1<=p<=infinity permitted (p must be >= 1)")
    if p == 2.0:
        return _query.P2, 2.0
    if p == 1.0:
        return _query.P1, 1.0
    if np.isinf(p):
        return _query.PINF, np.inf
    return _query.PGEN, p


def _power(r, pmode, p):
    """``p``-th power of the radii ``r`` (the kernels compare powers, as scipy does)."""
    r = np.asarray(r, np.float64)
    if pmode == _query.P2:
        return r * r
    if pmode == _query.PGEN:
        return np.where(np.isinf(r), r, r**p)
    return r


def _epsfac(eps, pmode, p):
    eps = float(eps)
    if not eps >= 0:
        raise ValueError(f"eps must be >= 0, got {eps}")
    if eps == 0:
        return 1.0
    if pmode == _query.PINF:
        return 1.0 / (1.0 + eps)
    return 1.0 / (1.0 + eps) ** p


class _TreeNode:
    """A read-only view of one node of a :class:`KDTree` (``KDTree.tree`` is the root's), with the
    attributes of both of scipy's node views: ``cKDTreeNode`` (``split_dim``, ``split``, ``children``,
    ``level``, ``start_idx``, ``end_idx``, ``indices``, ``data_points``, ``lesser``, ``greater``) and
    ``KDTree.node`` (``_node``, ``less``, ``greater``, ``idx``). Nodes compare by identity, as scipy's.
    """

    def __init__(self, tree=None, index=0):
        self._tree = tree
        self._index = int(index)

    @staticmethod
    def _create(tree, index):
        leaf = tree.layout.child[index] < 0
        return (KDTree.leafnode if leaf else KDTree.innernode)(tree, index)

    def __lt__(self, other):
        return id(self) < id(other)

    def __gt__(self, other):
        return id(self) > id(other)

    def __le__(self, other):
        return id(self) <= id(other)

    def __ge__(self, other):
        return id(self) >= id(other)

    def __eq__(self, other):
        return id(self) == id(other)

    __hash__ = object.__hash__

    @property
    def _node(self):
        return self

    @property
    def _L(self):
        return self._tree.layout

    @property
    def split_dim(self):
        return int(self._L.split_dim[self._index]) if self._tree is not None else -1

    @property
    def split(self):
        return float(self._L.split[self._index]) if self._tree is not None else 0.0

    @property
    def start_idx(self):
        return int(self._L.start[self._index]) if self._tree is not None else 0

    @property
    def end_idx(self):
        return int(self._L.end[self._index]) if self._tree is not None else 0

    @property
    def children(self):
        return self.end_idx - self.start_idx

    @property
    def indices(self):
        """Data indices of the node's points, ``(children,) intp``."""
        if self._tree is None:
            return np.zeros(0, np.intp)
        return self._tree.indices[self.start_idx:self.end_idx]

    idx = indices

    @property
    def data_points(self):
        """The node's points, ``(children, m)``, as in ``data``."""
        return self._tree.data[self.indices]

    @property
    def lesser(self):
        c = int(self._L.child[self._index]) if self._tree is not None else -1
        return None if c < 0 else _TreeNode._create(self._tree, c)

    @property
    def greater(self):
        c = int(self._L.child[self._index]) if self._tree is not None else -1
        return None if c < 0 else _TreeNode._create(self._tree, c + 1)

    less = lesser


class _LeafNode(_TreeNode):
    """A leaf (``split_dim == -1``)."""


class _InnerNode(_TreeNode):
    """An inner node: ``lesser`` (``less``) holds the points with the smaller ``split_dim`` coordinates."""


class KDTree:
    """k-d tree over ``n`` points of dimension ``m`` for nearest-neighbour and range queries; a drop-in
    for ``scipy.spatial.KDTree`` and ``scipy.spatial.cKDTree``.

    Parameters
    ----------
    data : (n, m) array_like
        Points. float32 and float64 arrays are stored in their own precision (other numbers as
        float64); every distance is computed in float64, so float32 points give the distances that
        scipy gives for the same points widened to float64.
    leafsize : int
        Nodes of at most this many points are leaves (default 16).
    compact_nodes : bool
        Node boxes are the bounds of their points (True, tighter pruning) or the cells cut by the
        splits (False).
    copy_data : bool
        Keep a copy of ``data`` instead of a reference (the tree's own reordered copy is used by the
        queries either way).
    balanced_tree : bool
        Split at the median, found by selection in O(n) per node (Friedman, Bentley and Finkel 1977);
        otherwise at the middle of the box, sliding to the nearest point when one side would be empty
        (Maneewongvatana and Mount 1999).
    boxsize : float or (m,) array_like, optional
        Periodic (toroidal) box: coordinate ``i`` wraps around ``boxsize[i]`` (0: not periodic along
        it). The data must lie in ``[0, boxsize)``.

    Attributes
    ----------
    data : (n, m) ndarray
        The data (the given array unless it had to be converted or ``copy_data`` is set).
    n, m : int
        Number and dimension of the points.
    leafsize : int
    maxes, mins : (m,) float64
        Bounds of the data.
    size : int
        Number of nodes.
    indices : (n,) intp
        Data index of each point in tree order.
    boxsize : (m,) float64 or None
    layout : KDTreeLayout
        The flat arrays of the tree.
    tree : KDTree.node
        View of the root node (``KDTree.innernode`` or ``KDTree.leafnode``).

    Raises
    ------
    ValueError
        On a wrong shape, NaN or infinite points, ``leafsize < 1`` or data outside ``boxsize``.
    TypeError
        On complex data.

    Examples
    --------
    >>> import numpy as np
    >>> from spacetrees.neighbors import KDTree
    >>> tree = KDTree(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]]))
    >>> d, i = tree.query([0.9, 0.1])
    >>> round(float(d), 4), int(i)
    (0.1414, 1)
    >>> tree.query_ball_point([0.0, 0.0], r=1.0)
    [0, 1]
    """

    node = _TreeNode
    leafnode = _LeafNode
    innernode = _InnerNode

    @property
    def tree(self):
        return _TreeNode._create(self, 0)

    def __init__(self, data, leafsize=16, compact_nodes=True, copy_data=False, balanced_tree=True, boxsize=None):
        arr = _as_points(data, "data")
        if arr.ndim != 2:
            raise ValueError("data must be of shape (n, m), where there are n points of dimension m")
        # the tree's own copy of the points, their bounds and the finiteness check: one pass
        pts = np.empty(arr.shape, arr.dtype)
        self.mins, self.maxes = np.zeros(arr.shape[1]), np.zeros(arr.shape[1])
        if arr.size and not _build.copy_checked(np.ascontiguousarray(arr), pts, self.mins, self.maxes):
            raise ValueError("data must be finite, check for nan or inf values")
        if isinstance(leafsize, bool) or not isinstance(leafsize, (int, np.integer)):
            raise TypeError(f"leafsize must be an int, got {type(leafsize).__name__}")
        if leafsize < 1:
            raise ValueError("leafsize must be at least 1")
        if copy_data:
            arr = arr.copy()
        self.data = arr
        self.n, self.m = int(arr.shape[0]), int(arr.shape[1])
        self.leafsize = int(leafsize)
        self.compact_nodes = bool(compact_nodes)
        self.balanced_tree = bool(balanced_tree)
        if boxsize is None:
            self.boxsize = None
            self._box = np.zeros(self.m)
        else:
            box = np.empty(self.m, np.float64)
            try:
                box[:] = boxsize
            except ValueError as exc:
                raise ValueError(f"boxsize must be a number or {self.m} numbers, got {boxsize!r}") from exc
            if not np.isfinite(box).all():
                raise ValueError("boxsize must be finite")
            periodic = box > 0
            if self.n and periodic.any():
                if (arr[:, periodic] >= box[periodic]).any():
                    raise ValueError("Some input data are greater than the size of the periodic box (boxsize).")
                if (arr[:, periodic] < 0).any():
                    raise ValueError("Negative input data are outside of the periodic box (boxsize).")
            self.boxsize = box
            self._box = np.where(periodic, box, 0.0)
        perm = np.arange(self.n, dtype=np.int64)
        lo, hi, start, end, child, split_dim, split, depth = _build.build_tree(
            pts, perm, self.leafsize, self.balanced_tree, self.compact_nodes, (self.mins, self.maxes))
        self.layout = KDTreeLayout(pts, perm, lo, hi, start, end, child, split_dim, split,
                                   np.array([depth], np.int64))
        self.size = int(len(child))
        self.indices = perm.astype(np.intp, copy=False)

    # ------------------------------------------------------------------ helpers
    def _queries(self, x, name="x"):
        x = np.asarray(x)
        if x.dtype.kind == "c":
            raise TypeError("KDTree does not work with complex data")
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 0 or x.shape[-1] != self.m:
            raise ValueError(f"x must consist of vectors of length {self.m} but has shape {np.shape(x)}")
        if x.size and not np.isfinite(x).all():
            raise ValueError(f"'{name}' must be finite, check for nan or inf values")
        flat = np.ascontiguousarray(x.reshape(-1, self.m))
        if self.boxsize is not None:
            per = self._box > 0
            if per.any():
                flat = flat.copy()
                flat[:, per] = np.mod(flat[:, per], self._box[per])
                # np.mod may round a tiny negative up to the box size itself
                over = flat[:, per] >= self._box[per]
                if over.any():
                    flat[:, per] = np.where(over, 0.0, flat[:, per])
        return x.shape[:-1], flat

    def _order(self, xs):
        if len(xs) < SORT_MIN_QUERIES:
            return np.arange(len(xs), dtype=np.int64)
        return _build.morton_order(xs, self.mins, self.maxes)

    def _run(self, kernel, workers, *args):
        previous = set_threads(_workers(workers))
        try:
            kernel(*args)
        finally:
            set_threads(previous)

    def _ball(self, xs, radius_p, pmode, p, epsfac, mode, workers, rbins=None, wpts=None, wq=None):
        """Run the ball kernel on the queries ``xs`` ((q, m) float64, wrapped) with ``p``-th power
        radii ``radius_p`` ((q,)); returns ``(offsets, indices, distances)`` or the histogram."""
        L = self.layout
        nq = len(xs)
        order = self._order(xs)
        depth = int(L.params[0])
        counts = np.zeros(nq, np.int64)
        empty_f = np.zeros(0)
        empty_i = np.zeros(0, np.int64)
        tree = (L.points, L.indices, L.lo, L.hi, L.start, L.end, L.child, depth)
        if mode == _query.HIST:
            chunk = max(_query.CHUNK, -(-nq // 256))
            hist = np.zeros((max(1, -(-nq // chunk)), len(rbins)))
            self._run(_query.ball, workers, *tree, xs, order, radius_p, pmode, p, epsfac, self._box, mode,
                      np.zeros(nq + 1, np.int64), counts, empty_i, empty_f, rbins, wpts, wq, hist, chunk)
            return hist.sum(axis=0)
        none = (empty_f, empty_f, empty_f, np.zeros((1, 1)))
        self._run(_query.ball, workers, *tree, xs, order, radius_p, pmode, p, epsfac, self._box, _query.COUNT,
                  np.zeros(nq + 1, np.int64), counts, empty_i, empty_f, *none, _query.CHUNK)
        offsets = np.zeros(nq + 1, np.int64)
        np.cumsum(counts, out=offsets[1:])
        if mode == _query.COUNT:
            return offsets, None, None
        total = int(offsets[-1])
        out_i = np.empty(total, np.int64)
        out_d = np.empty(total if mode == _query.FILL_DIST else 0)
        self._run(_query.ball, workers, *tree, xs, order, radius_p, pmode, p, epsfac, self._box, mode,
                  offsets, counts, out_i, out_d, *none, _query.CHUNK)
        if total:  # ascending indices within each query's list
            row = np.repeat(np.arange(nq, dtype=np.int64), counts)
            o = np.lexsort((out_i, row))
            out_i = out_i[o]
            if mode == _query.FILL_DIST:
                out_d = out_d[o]
        return offsets, out_i, out_d

    # ------------------------------------------------------------------ queries
    def query(self, x, k=1, eps=0, p=2, distance_upper_bound=np.inf, workers=1):
        """The ``k`` nearest neighbours of each query point.

        Parameters
        ----------
        x : (..., m) array_like
            Query points.
        k : int or sequence of int
            Number of neighbours (``k``-th nearest for ``1..k``), or the list of neighbour ranks to
            return (``[1, 3]``: the first and the third).
        eps : float
            Approximate search: the ``j``-th returned neighbour is at most ``1 + eps`` times farther
            than the true ``j``-th nearest (Arya and Mount).
        p : float
            Minkowski norm, ``1 <= p <= inf``.
        distance_upper_bound : float
            Only neighbours strictly closer than this are returned.
        workers : int
            Threads (``-1``: all cores).

        Returns
        -------
        d : float or (...,) or (..., k) or (..., len(k)) float64
            Distances, ascending; ``inf`` for missing neighbours. A single query point with ``k = 1``
            gives scalars (``np.float64``, ``np.intp``); ``k = 1`` drops the last axis, a list ``k`` keeps it.
        i : int or ndarray of intp
            Data indices of the neighbours, ``n`` for missing neighbours.

        Raises
        ------
        ValueError
            On a wrong shape, non-finite ``x``, ``k < 1``, ``p < 1``, ``eps < 0``, a negative
            ``distance_upper_bound`` or ``workers`` not ``-1`` or positive.
        """
        if _dask.is_lazy(x):  # Dask arrays in, lazy Dask arrays out
            return _dask.map_rows(self, "query", (x, 1), threads_arg=None, k=k, eps=eps, p=p, distance_upper_bound=distance_upper_bound, workers=workers)
        if np.ndim(k) == 0:
            if k is None or isinstance(k, bool) or not float(k) == int(k):
                raise ValueError(f"k must be an integer or a sequence of integers (>= 1), got {k!r}")
            kk = int(k)
            if kk < 1:
                raise ValueError(f"k must be >= 1, got {kk}")
            single_k = True
            ks = np.arange(1, kk + 1, dtype=np.int64)
        else:
            ks = np.asarray(k)
            if ks.ndim != 1 or ks.dtype.kind not in "iu":
                raise ValueError(f"k must be an integer or a 1-D sequence of integers, got {k!r}")
            if len(ks) and ks.min() < 1:
                raise ValueError(f"k must be >= 1, got {k!r}")
            ks = ks.astype(np.int64)
            single_k = False
        shape, xs = self._queries(x)
        pmode, pp = _pmode(p)
        epsfac = _epsfac(eps, pmode, pp)
        dub = float(distance_upper_bound)
        if np.isnan(dub) or dub < 0:
            raise ValueError(f"distance_upper_bound must be >= 0, got {distance_upper_bound!r}")
        bound0 = float(_power(dub, pmode, pp))
        kmax = int(ks.max()) if len(ks) else 1
        nq = len(xs)
        out_d = np.empty((nq, kmax))
        out_i = np.empty((nq, kmax), np.int64)
        L = self.layout
        if nq:
            self._run(_query.knn, workers, L.points, L.indices, L.lo, L.hi, L.start, L.end, L.child,
                      int(L.params[0]), xs, self._order(xs), kmax, pmode, pp, epsfac, bound0, self._box,
                      out_d, out_i)
        out_i = out_i.astype(np.intp, copy=False)
        if single_k and kmax == 1:
            d = out_d[:, 0].reshape(shape)
            i = out_i[:, 0].reshape(shape)
            if shape == ():
                return np.float64(d), np.intp(i)
            return d, i
        sel = ks - 1
        d = out_d[:, sel].reshape(shape + (len(ks),))
        i = out_i[:, sel].reshape(shape + (len(ks),))
        return d, i

    def query_ball_point(self, x, r, p=2.0, eps=0, workers=1, return_sorted=None, return_length=False):
        """Indices of the points within distance ``r`` (inclusive) of each query point.

        Parameters
        ----------
        x : (..., m) array_like
            Query points.
        r : float or array_like
            Radii, broadcast against ``x.shape[:-1]``; must be >= 0.
        p : float
            Minkowski norm, ``1 <= p <= inf``.
        eps : float
            Approximate search: nodes nearer than ``r / (1 + eps)`` are searched, nodes entirely
            within ``r * (1 + eps)`` are taken whole.
        workers : int
            Threads (``-1``: all cores).
        return_sorted : bool or None
            The lists are always in ascending index order here (which every setting allows).
        return_length : bool
            Return the number of points instead of their indices.

        Returns
        -------
        list of int, or (...,) ndarray of object (lists), or int / (...,) ndarray of intp
            One list (or count) per query point; a single query point gives a list (or an int).

        Raises
        ------
        ValueError
            On a wrong shape, non-finite ``x``, negative ``r``, ``p < 1``, ``eps < 0``.
        """
        shape, xs = self._queries(x)
        rr = np.asarray(r, np.float64)
        if rr.size and (np.isnan(rr).any() or (rr < 0).any()):
            raise ValueError(f"r must be >= 0 (the ball radius), got {r!r}")
        rr = np.ascontiguousarray(np.broadcast_to(rr, shape)).reshape(-1)
        pmode, pp = _pmode(p)
        epsfac = _epsfac(eps, pmode, pp)
        rp = np.ascontiguousarray(_power(rr, pmode, pp), np.float64)
        mode = _query.COUNT if return_length else _query.FILL
        offsets, out_i, _ = self._ball(xs, rp, pmode, pp, epsfac, mode, workers)
        if return_length:
            counts = np.diff(offsets).astype(np.intp)
            return int(counts[0]) if shape == () else counts.reshape(shape)
        if shape == ():
            return out_i.tolist()
        res = np.empty(len(xs), dtype=object)
        flat = out_i.tolist()
        off = offsets.tolist()
        for q in range(len(xs)):
            res[q] = flat[off[q]:off[q + 1]]
        return res.reshape(shape)

    def _check_other(self, other, method):
        if not isinstance(other, KDTree):
            raise TypeError(f"other must be a KDTree, got {type(other).__name__}")
        if other.m != self.m:
            raise ValueError(f"Trees passed to {method} have different dimensionality")

    def _own_queries(self, other):
        """``self``'s points as wrapped queries against ``other`` ((n, m) float64)."""
        xs = np.ascontiguousarray(self.data, np.float64).reshape(-1, self.m)
        per = other._box > 0
        if per.any():
            xs = xs.copy()
            xs[:, per] = np.mod(xs[:, per], other._box[per])
        return xs

    def _ball_setup(self, other, r, p, eps):
        """A ball search of ``other``'s points in this tree: the queries, the radius in the metric's
        power (per query), the metric and the eps factor (``r`` checked to be >= 0)."""
        r = float(r)
        if not r >= 0:
            raise ValueError(f"r must be >= 0, got {r}")
        pmode, pp = _pmode(p)
        epsfac = _epsfac(eps, pmode, pp)
        xs = self._own_queries(other)
        return xs, np.full(len(xs), float(_power(r, pmode, pp))), pmode, pp, epsfac

    def query_ball_tree(self, other, r, p=2.0, eps=0):
        """For each point of ``self``, the indices of the points of ``other`` within ``r``.

        Parameters
        ----------
        other : KDTree
            Tree of the same dimension.
        r : float
            Radius (>= 0).
        p, eps
            As for :meth:`query_ball_point`.

        Returns
        -------
        list of lists of int
            ``self.n`` lists, each in ascending index order.
        """
        self._check_other(other, "query_ball_tree")
        xs, rp, pmode, pp, epsfac = self._ball_setup(other, r, p, eps)
        offsets, out_i, _ = other._ball(xs, rp, pmode, pp, epsfac, _query.FILL, 1)
        flat = out_i.tolist()
        off = offsets.tolist()
        return [flat[off[q]:off[q + 1]] for q in range(len(xs))]

    def query_pairs(self, r, p=2.0, eps=0, output_type="set"):
        """All pairs ``(i, j)``, ``i < j``, of points within distance ``r`` of each other.

        Parameters
        ----------
        r : float
            Radius (>= 0).
        p, eps
            As for :meth:`query_ball_point`.
        output_type : {"set", "ndarray"}
            A set of ``(i, j)`` tuples, or a ``(k, 2)`` intp array sorted by ``i`` then ``j``.

        Returns
        -------
        set or (k, 2) ndarray of intp
        """
        if output_type not in ("set", "ndarray"):
            raise ValueError("Invalid output type (output_type must be 'set' or 'ndarray')")
        xs, rp, pmode, pp, epsfac = self._ball_setup(self, r, p, eps)
        offsets, out_i, _ = self._ball(xs, rp, pmode, pp, epsfac, _query.FILL, 1)
        rows = np.repeat(np.arange(len(xs), dtype=np.intp), np.diff(offsets))
        keep = rows < out_i
        pairs = np.stack([rows[keep], out_i[keep].astype(np.intp)], axis=1)
        if output_type == "ndarray":
            return np.ascontiguousarray(pairs.reshape(-1, 2))
        return set(map(tuple, pairs.tolist()))

    def count_neighbors(self, other, r, p=2.0, weights=None, cumulative=True):
        """Number (or weight) of pairs ``(x in self, y in other)`` with ``distance(x, y) <= r``.

        The two trees are walked together (:func:`~spacetrees.neighbors._query.dual_hist`): node pairs
        whose pairs all fall into one radius bin count at once. With a periodic ``boxsize`` each point
        of ``other`` is searched in this tree instead.

        Parameters
        ----------
        other : KDTree
            Tree of the same dimension.
        r : float or (b,) array_like
            Radii (>= 0); must be non-decreasing when ``cumulative`` is False.
        p : float
            Minkowski norm.
        weights : None, tuple or array_like
            ``(self_weights, other_weights)`` (either may be None), or one array when ``other`` is
            ``self``; pairs then count ``w_x * w_y``.
        cumulative : bool
            Counts of ``d <= r[i]`` (True) or of ``r[i-1] < d <= r[i]`` (False).

        Returns
        -------
        int or float or ndarray
            Shaped like ``r``: intp counts when unweighted, float64 sums when weighted.
        """
        self._check_other(other, "count_neighbors")
        rr = np.asarray(r, np.float64)
        if np.isnan(rr).any() or (rr < 0).any():
            raise ValueError(f"r must be >= 0, got {r!r}")
        if not cumulative and rr.ndim and np.any(np.diff(rr.reshape(-1)) < 0):
            raise ValueError("r must be non-decreasing for non-cumulative counting.")
        weighted = weights is not None
        if weights is None:
            w_self = w_other = None
        elif isinstance(weights, tuple):
            w_self, w_other = weights
        else:
            if other is not self:
                raise ValueError("Two different trees are used. Specify weights for both in a tuple.")
            w_self = w_other = weights
        w_self = np.ones(self.n) if w_self is None else np.ascontiguousarray(w_self, np.float64)
        w_other = np.ones(other.n) if w_other is None else np.ascontiguousarray(w_other, np.float64)
        if w_self.shape != (self.n,) or w_other.shape != (other.n,):
            raise ValueError("weights must have one entry per point of their tree")
        pmode, pp = _pmode(p)
        flat = rr.reshape(-1)
        order = np.argsort(flat, kind="stable")
        rbins = np.ascontiguousarray(_power(flat[order], pmode, pp), np.float64)
        if len(flat) and self.n and other.n and not (self._box > 0).any():
            hist = np.zeros(len(flat))
            A, B = self.layout, other.layout
            wa, wb = w_self[A.indices], w_other[B.indices]
            _query.dual_hist(A.points, A.lo, A.hi, A.start, A.end, A.child, wa, self._node_weights(wa),
                             B.points, B.lo, B.hi, B.start, B.end, B.child, wb, other._node_weights(wb),
                             int(A.params[0] + B.params[0]), rbins, pmode, pp, hist)
        elif len(flat) and self.n and other.n:  # periodic: one ball search per point of other
            xs = other._own_queries(self)
            hist = self._ball(xs, np.full(len(xs), rbins[-1]), pmode, pp, 1.0, _query.HIST, 1,
                              rbins=rbins, wpts=w_self, wq=w_other)
        else:
            hist = np.zeros(len(flat))
        if cumulative:
            sorted_counts = np.cumsum(hist)
            counts = np.empty_like(sorted_counts)
            counts[order] = sorted_counts
        else:
            counts = hist
        if not weighted:
            counts = np.rint(counts).astype(np.intp)
        if rr.ndim == 0:
            return counts[0].item() if weighted else int(counts[0])
        return counts.reshape(rr.shape)

    def sparse_distance_matrix(self, other, max_distance, p=2.0, output_type="dok_matrix"):
        """Distances between the points of ``self`` and ``other`` up to ``max_distance`` (inclusive).

        Parameters
        ----------
        other : KDTree
            Tree of the same dimension.
        max_distance : float
            Largest distance kept (>= 0).
        p : float
            Minkowski norm.
        output_type : {"dok_matrix", "coo_matrix", "dict", "ndarray"}
            A ``scipy.sparse`` matrix of shape ``(self.n, other.n)``, a dict ``{(i, j): d}``, or a
            structured array with fields ``i``, ``j`` (intp) and ``v`` (float64).
        """
        self._check_other(other, "sparse_distance_matrix")
        if output_type not in ("dok_matrix", "coo_matrix", "dict", "ndarray"):
            raise ValueError("Invalid output type (output_type must be dok_matrix, coo_matrix, dict or ndarray)")
        r = float(max_distance)
        if not r >= 0:
            raise ValueError(f"max_distance must be >= 0, got {max_distance!r}")
        pmode, pp = _pmode(p)
        xs = self._own_queries(other)
        rp = np.full(len(xs), float(_power(r, pmode, pp)))
        offsets, out_j, out_d = other._ball(xs, rp, pmode, pp, 1.0, _query.FILL_DIST, 1)
        rows = np.repeat(np.arange(len(xs), dtype=np.intp), np.diff(offsets))
        cols = out_j.astype(np.intp)
        if output_type == "dict":
            return dict(zip(zip(rows.tolist(), cols.tolist()), out_d.tolist()))
        if output_type == "ndarray":
            res = np.empty(len(rows), dtype=np.dtype([("i", np.intp), ("j", np.intp), ("v", np.float64)],
                                                       align=True))
            res["i"], res["j"], res["v"] = rows, cols, out_d
            return res
        import scipy.sparse

        coo = scipy.sparse.coo_matrix((out_d, (rows, cols)), shape=(self.n, other.n))
        return coo if output_type == "coo_matrix" else coo.todok()

    def _node_weights(self, w):
        """Sum of the weights ``w`` ((n,) float64, in tree order) over each node ((size,) float64)."""
        cum = np.concatenate([[0.0], np.cumsum(w)])
        return cum[self.layout.end] - cum[self.layout.start]

    def _build_weights(self, weights):
        """Sum of ``weights`` ((n,)) over each node, nodes in depth-first pre-order (as scipy's)."""
        weights = np.asarray(weights, np.float64)
        if weights.shape != (self.n,):
            raise ValueError("Number of weights differ from the number of data points")
        L = self.layout
        cum = np.concatenate([[0.0], np.cumsum(weights[L.indices])])
        out, stack = [], [0]
        while stack:
            node = stack.pop()
            out.append(cum[L.end[node]] - cum[L.start[node]])
            c = int(L.child[node])
            if c >= 0:
                stack += [c + 1, c]
        return np.array(out)

    def __repr__(self):
        return f"KDTree(n={self.n}, m={self.m}, leafsize={self.leafsize}, size={self.size})"


#: scipy's other name for the same class.
cKDTree = KDTree
