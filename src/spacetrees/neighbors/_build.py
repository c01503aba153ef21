"""k-d tree over points: median splits by selection (Friedman, Bentley and Finkel 1977) or sliding
midpoint splits (Maneewongvatana and Mount 1999), and the Morton order of query points.

J. H. Friedman, J. L. Bentley and R. A. Finkel, "An Algorithm for Finding Best Matches in Logarithmic
Expected Time", ACM Transactions on Mathematical Software 3(3), 1977.
S. Maneewongvatana and D. M. Mount, "It's okay to be skinny, if your friends are fat", 4th CGC Workshop
on Computational Geometry, 1999.

The builder reorders a copy of the points in place (rows move with their original index), so that every
node owns the contiguous rows ``start:end`` and a leaf's points are read sequentially by the queries.
A node is split on the axis of largest spread of its box; the median split is an in-place Hoare
selection (``nth_element``, expected O(n) per node), so the build is O(n log n) without any sort. Its
partition passes (and the sliding midpoint's) are Lomuto's, without branches: every row is swapped
with the first row of the upper part, which grows by the comparison's result; on points in random
order this is about twice as fast as Hoare's scans, whose branches mispredict half the time.
"""

from __future__ import annotations

import numpy as np

import numba
from numba import prange

from .._config import inline_kernel, kernel, parallel_kernel


@inline_kernel
def _swap_rows(pts, perm, i, j):
    if pts.shape[1] == 3:
        a0 = pts[i, 0]
        a1 = pts[i, 1]
        a2 = pts[i, 2]
        pts[i, 0] = pts[j, 0]
        pts[i, 1] = pts[j, 1]
        pts[i, 2] = pts[j, 2]
        pts[j, 0] = a0
        pts[j, 1] = a1
        pts[j, 2] = a2
    else:
        for c in range(pts.shape[1]):
            t = pts[i, c]
            pts[i, c] = pts[j, c]
            pts[j, c] = t
    t2 = perm[i]
    perm[i] = perm[j]
    perm[j] = t2


#: Ranges of more than this many rows take the selection's pivot from a sample (below: median of 3).
SAMPLE_ABOVE = 512
#: Size of that sample.
SAMPLE = 31


@kernel
def _select(pts, perm, d, s, e, k, samp):
    """Reorder rows ``s:e`` so that row ``k`` holds the ``k - s``-th smallest coordinate ``d`` and rows
    before (after) it are not larger (smaller): Hoare's selection (FIND) over branch-free partitions
    (:func:`_partition`), whose pivot on large ranges is
    the element of an evenly spaced sample at the rank of ``k`` in the range (as in Floyd and Rivest's
    SELECT), so that each partition pass leaves only a small range around ``k``; median of three on
    small ranges. ``samp`` ((SAMPLE,) float64) is scratch. Expected O(e - s)."""
    lo = s
    hi = e - 1
    while hi > lo:
        size = hi - lo + 1
        if size > SAMPLE_ABOVE:
            step = size // SAMPLE
            for t in range(SAMPLE):
                v = pts[lo + t * step + step // 2, d]
                u = t
                while u > 0 and samp[u - 1] > v:
                    samp[u] = samp[u - 1]
                    u -= 1
                samp[u] = v
            r = ((k - lo) * SAMPLE) // size
            pivot = samp[min(max(r, 0), SAMPLE - 1)]
        else:
            mid = (lo + hi) >> 1
            a = pts[lo, d]
            b = pts[mid, d]
            c = pts[hi, d]
            if a > b:
                a, b = b, a
            if b > c:
                b = c
            if a > b:
                b = a
            pivot = b
        m = _partition(pts, perm, d, lo, hi + 1, pivot, True)
        if k < m:
            hi = m - 1  # the pivot's row is not below it: the range shrinks
        elif m > lo:
            lo = m
        else:  # the pivot is the least value: split off the rows equal to it
            m = _partition(pts, perm, d, lo, hi + 1, pivot, False)
            if k < m:
                break  # row k holds the pivot, rows before are equal, rows after larger
            lo = m


@kernel
def _partition(pts, perm, d, s, e, pivot, strict):
    """Lomuto's partition of rows ``s:e`` on coordinate ``d``: rows with a coordinate below ``pivot``
    (``strict``; at most ``pivot`` otherwise) first, in one pass without branches (every row is
    swapped with the first row of the upper part, which then grows by the comparison), which beats
    Hoare's scans on data whose order is random (no mispredicted branches). Returns the first row of
    the upper part."""
    m = s
    if strict:
        for i in range(s, e):
            v = pts[i, d]
            _swap_rows(pts, perm, i, m)
            m += v < pivot
    else:
        for i in range(s, e):
            v = pts[i, d]
            _swap_rows(pts, perm, i, m)
            m += v <= pivot
    return m


@kernel
def _bounds(pts, s, e, lo, hi, node):
    m = pts.shape[1]
    if m == 3:
        lx = hx = np.float64(pts[s, 0])
        ly = hy = np.float64(pts[s, 1])
        lz = hz = np.float64(pts[s, 2])
        for i in range(s + 1, e):
            vx = np.float64(pts[i, 0])
            vy = np.float64(pts[i, 1])
            vz = np.float64(pts[i, 2])
            lx = min(lx, vx)
            hx = max(hx, vx)
            ly = min(ly, vy)
            hy = max(hy, vy)
            lz = min(lz, vz)
            hz = max(hz, vz)
        lo[node, 0] = lx
        lo[node, 1] = ly
        lo[node, 2] = lz
        hi[node, 0] = hx
        hi[node, 1] = hy
        hi[node, 2] = hz
        return
    if m == 2:
        lx = hx = np.float64(pts[s, 0])
        ly = hy = np.float64(pts[s, 1])
        for i in range(s + 1, e):
            vx = np.float64(pts[i, 0])
            vy = np.float64(pts[i, 1])
            lx = min(lx, vx)
            hx = max(hx, vx)
            ly = min(ly, vy)
            hy = max(hy, vy)
        lo[node, 0] = lx
        lo[node, 1] = ly
        hi[node, 0] = hx
        hi[node, 1] = hy
        return
    for c in range(m):
        v = np.float64(pts[s, c])
        lo[node, c] = v
        hi[node, c] = v
    for i in range(s + 1, e):
        for c in range(m):
            v = np.float64(pts[i, c])
            if v < lo[node, c]:
                lo[node, c] = v
            elif v > hi[node, c]:
                hi[node, c] = v


@kernel
def _grow(pts, perm, lo, hi, start, end, child, split_dim, split, level, root, base, leafsize, balanced,
          compact, stop):
    """Split node ``root`` (its ``start``, ``end``, box and ``level`` set) recursively, numbering new
    nodes from ``base``; a node of at most ``stop`` points is left unsplit with ``child = -2`` (built
    later, in parallel). Returns the first unused node number."""
    m = pts.shape[1]
    count = base
    stack = np.empty(2 * (end[root] - start[root]) + 4, np.int64)
    stack[0] = root
    top = 1
    tlo = np.empty(m)
    thi = np.empty(m)
    samp = np.empty(SAMPLE)
    while top > 0:
        top -= 1
        node = stack[top]
        s = start[node]
        e = end[node]
        child[node] = -1
        split_dim[node] = -1
        split[node] = 0.0
        if e - s <= leafsize:
            continue
        if e - s <= stop:
            child[node] = -2
            continue
        # true bounds of the points choose the axis (and detect all-equal points)
        if compact:
            for c in range(m):
                tlo[c] = lo[node, c]
                thi[c] = hi[node, c]
        else:
            for c in range(m):
                tlo[c] = np.float64(pts[s, c])
                thi[c] = tlo[c]
            for i in range(s + 1, e):
                for c in range(m):
                    v = np.float64(pts[i, c])
                    if v < tlo[c]:
                        tlo[c] = v
                    elif v > thi[c]:
                        thi[c] = v
        d = 0
        best = -1.0
        for c in range(m):
            ext = (hi[node, c] - lo[node, c]) if not compact else (thi[c] - tlo[c])
            if thi[c] - tlo[c] <= 0.0:
                ext = -0.5  # a flat axis of the points cannot be split
            if ext > best:
                best = ext
                d = c
        if best < 0.0:
            continue  # every point equal: a leaf, whatever its size
        if balanced:
            mid = s + (e - s) // 2
            _select(pts, perm, d, s, e, mid, samp)
            sv = np.float64(pts[mid, d])
        else:
            sv = 0.5 * (lo[node, d] + hi[node, d])
            mid = _partition(pts, perm, d, s, e, sv, True)
            if mid == s:  # slide to the smallest coordinate
                jmin = s
                for r in range(s + 1, e):
                    if pts[r, d] < pts[jmin, d]:
                        jmin = r
                _swap_rows(pts, perm, s, jmin)
                sv = np.float64(pts[s, d])
                mid = s + 1
            elif mid == e:  # slide to the largest
                jmax = s
                for r in range(s + 1, e):
                    if pts[r, d] > pts[jmax, d]:
                        jmax = r
                _swap_rows(pts, perm, e - 1, jmax)
                sv = np.float64(pts[e - 1, d])
                mid = e - 1
        a = count
        count += 2
        child[node] = a
        split_dim[node] = d
        split[node] = sv
        start[a] = s
        end[a] = mid
        start[a + 1] = mid
        end[a + 1] = e
        level[a] = level[node] + 1
        level[a + 1] = level[node] + 1
        if compact:
            _bounds(pts, s, mid, lo, hi, a)
            _bounds(pts, mid, e, lo, hi, a + 1)
        else:
            for c in range(m):
                lo[a, c] = lo[node, c]
                hi[a, c] = hi[node, c]
                lo[a + 1, c] = lo[node, c]
                hi[a + 1, c] = hi[node, c]
            hi[a, d] = sv
            lo[a + 1, d] = sv
        # right first, so that the left subtree is built (and its rows touched) next
        stack[top] = a + 1
        stack[top + 1] = a
        top += 2
    return count


@parallel_kernel
def _grow_all(pts, perm, lo, hi, start, end, child, split_dim, split, level, roots, bases, leafsize,
              balanced, compact, used):
    for k in prange(len(roots)):
        used[k] = _grow(pts, perm, lo, hi, start, end, child, split_dim, split, level, roots[k], bases[k],
                        leafsize, balanced, compact, 0) - bases[k]


#: Trees over at least this many points build their lower subtrees in parallel.
PARALLEL_BUILD = 65536
#: Subtrees per thread left to the parallel phase: median splits give subtrees of equal size, so one
#: per thread balances the work; sliding midpoint subtrees vary, so more are made.
SUBTREES_BALANCED = 1
SUBTREES_SLIDING = 8


def build_tree(pts, perm, leafsize, balanced, compact, root_box=None):
    """Build the tree over ``pts`` ((n, m), reordered in place together with ``perm``).

    The top levels are split serially until about :data:`SUBTREES_BALANCED` (or
    :data:`SUBTREES_SLIDING`) subtrees per thread remain, which are then built in parallel (they own
    disjoint rows and node ranges).

    Parameters
    ----------
    pts : (n, m) float32 or float64
        Points; on return in tree order.
    perm : (n,) int64
        Original index of each row; permuted with the rows.
    leafsize : int
        A node of at most this many points is a leaf (as are nodes whose points are all equal).
    balanced : bool
        Median split (True) or sliding midpoint split (False).
    compact : bool
        Node boxes are the bounds of their points (True) or the cells cut by the splits (False).
    root_box : tuple of two (m,) float64, optional
        ``(mins, maxes)`` of the points when known (saves a pass over them).

    Returns
    -------
    lo, hi : (s, m) float64
        Node boxes.
    start, end : (s,) int64
        Rows of each node.
    child : (s,) int64
        First child (the second is ``child + 1``), ``-1`` for a leaf.
    split_dim : (s,) int64
        Split axis (``-1`` for a leaf).
    split : (s,) float64
        Split coordinate: rows of the left child are ``<= split`` and those of the right ``>= split``
        on ``split_dim``.
    depth : int
        Number of levels (1 for a single leaf).
    """
    n, m = pts.shape
    # an exact bound on the node count: median splits leave at least (leafsize + 1) // 2 points in a
    # leaf, sliding midpoint splits at least one
    per_leaf = (leafsize + 1) // 2 if balanced else 1

    def alloc(cap):
        # every entry of a node is written when its parent splits (the root's here): nothing to clear
        return (np.empty((cap, m)), np.empty((cap, m)), np.empty(cap, np.int64), np.empty(cap, np.int64),
                np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap), np.empty(cap, np.int64))

    threads = numba.get_num_threads()
    subtrees = threads * (SUBTREES_BALANCED if balanced else SUBTREES_SLIDING)
    stop = max(leafsize, n // subtrees) if n >= PARALLEL_BUILD and threads > 1 else 0
    cap = 2 * (n // per_leaf) + 1 if stop == 0 else 4 * subtrees * (1 + leafsize) + 1
    arrays = alloc(cap)
    lo, hi, start, end = arrays[:4]
    start[0] = 0
    end[0] = n
    arrays[7][0] = 1
    if root_box is not None:
        lo[0], hi[0] = root_box
    elif n:
        _bounds(pts, 0, n, lo, hi, 0)
    else:
        lo[0] = hi[0] = 0.0
    count = _grow(pts, perm, *arrays, 0, 1, leafsize, balanced, compact, stop)
    if stop:
        child = arrays[4]
        roots = np.flatnonzero(child[:count] == -2)
        caps = 2 * ((end[roots] - start[roots]) // per_leaf)
        bases = count + np.concatenate([[0], np.cumsum(caps)[:-1]]).astype(np.int64)
        full = alloc(count + int(caps.sum()))
        for a, b in zip(full, arrays):
            a[:count] = b[:count]
        arrays = full
        used = np.zeros(len(roots), np.int64)
        _grow_all(pts, perm, *arrays, roots, bases, leafsize, balanced, compact, used)
        # close the gaps between the subtrees' node ranges (contiguous pieces: slices, not gathers)
        pieces = [(0, count)] + [(int(b), int(b + u)) for b, u in zip(bases, used)]
        newbase = np.cumsum([0] + [b - a for a, b in pieces])
        c = arrays[4]
        shifted = c.copy()
        for (a, b), nb in zip(pieces[1:], newbase[1:-1]):
            inside = (c >= a) & (c < b)
            shifted[inside] = c[inside] - a + nb
        arrays = [np.concatenate([x[a:b] for a, b in pieces]) for x in arrays[:4]] + \
                 [np.concatenate([shifted[a:b] for a, b in pieces])] + \
                 [np.concatenate([x[a:b] for a, b in pieces]) for x in arrays[5:]]
        lo, hi, start, end, child, split_dim, split, level = arrays
        return lo, hi, start, end, child, split_dim, split, int(level.max())
    lo, hi, start, end, child, split_dim, split, level = (a[:count].copy() for a in arrays)
    return lo, hi, start, end, child, split_dim, split, int(level.max())


@kernel
def copy_checked(arr, out, lo, hi):
    """Copy the points ``arr`` ((n, m), C order) into ``out`` (same shape and dtype) and their bounds
    into ``lo``, ``hi`` ((m,) float64) in one pass; returns whether every coordinate is finite (the
    bounds are then meaningless). ``n`` must be at least 1."""
    n, m = arr.shape
    for c in range(m):
        lo[c] = np.float64(arr[0, c])
        hi[c] = lo[c]
    ok = True
    for i in range(n):
        for c in range(m):
            v = arr[i, c]
            out[i, c] = v
            w = np.float64(v)
            if not (w - w == 0.0):  # NaN and +-inf give NaN
                ok = False
            lo[c] = min(lo[c], w)
            hi[c] = max(hi[c], w)
    return ok


def morton_order(x, lo, hi):
    """Order of the query points ``x`` ((q, m) float64) along a Morton (Z-order) curve over their first
    three coordinates, quantised to 21 bits each inside ``lo .. hi``; nearby queries become neighbours
    in the order and share the tree nodes and leaf points in cache.

    Returns
    -------
    (q,) int64
    """
    q, m = x.shape
    if q < 2 or m == 0:
        return np.arange(q, dtype=np.int64)
    dims = min(m, 3)
    bits = 63 // dims
    scale = np.where(hi[:dims] > lo[:dims], ((1 << bits) - 1) / np.maximum(hi[:dims] - lo[:dims], 1e-300), 0.0)
    code = _morton_codes(x, lo[:dims].astype(np.float64), scale, bits)
    return np.argsort(code, kind="stable")


@kernel
def _morton_codes(x, lo, scale, bits):
    q = x.shape[0]
    dims = lo.shape[0]
    out = np.empty(q, np.uint64)
    top = np.float64((1 << bits) - 1)
    for i in range(q):
        code = np.uint64(0)
        for c in range(dims):
            v = (x[i, c] - lo[c]) * scale[c]
            if not v > 0.0:
                v = 0.0
            if v > top:
                v = top
            u = np.uint64(v)
            for b in range(bits):
                code |= ((u >> np.uint64(b)) & np.uint64(1)) << np.uint64(b * dims + c)
        out[i] = code
    return out
