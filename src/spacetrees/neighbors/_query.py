"""Query kernels of the point k-d tree: k nearest neighbours and fixed-radius (ball) search.

Both walk the tree depth first, nearer child first, with the exact distance from the query to each
node's box as the lower bound of the node (Friedman, Bentley and Finkel 1977); a node is skipped when
that bound exceeds the current radius times ``1 / (1 + eps)**p``, which makes the k-NN search the
``(1 + eps)``-approximate search of Arya, Mount, Netanyahu, Silverman and Wu ("An optimal algorithm for
approximate nearest neighbor searching in fixed dimensions", JACM 45(6), 1998). Distances are kept as
their ``p``-th powers (squares for ``p = 2``) until the end, as scipy's ``cKDTree`` does, so that the
comparisons with the radius are the same as scipy's. Coordinates stored as float32 are widened to
float64 before any arithmetic.

A periodic box (``box[c] > 0``) wraps every coordinate difference into ``[-box/2, box/2]`` and measures
node boxes on the torus.

The outer loop runs over chunks of :data:`CHUNK` queries in parallel, in the order ``order`` (Morton
order, so that a chunk's queries are close together and share nodes and leaf points in cache); each
chunk allocates its stack and heap once. The k-NN heap is a bounded max-heap of ``kmax`` entries.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import inline_kernel, kernel, parallel_kernel

#: Queries per parallel task.
CHUNK = 64

#: ``pmode`` values: ``p = 2`` (squares), ``p = 1``, ``p = inf`` (maximum) and any other ``p``.
P2, P1, PINF, PGEN = 0, 1, 2, 3

#: Ball query modes: count the points, write their indices, write indices and distances, or add
#: the weights of the pairs into distance bins (``count_neighbors``).
COUNT, FILL, FILL_DIST, HIST = 0, 1, 2, 3


@inline_kernel
def _acc(acc, t, pmode, p):
    if pmode == P2:
        return acc + t * t
    if pmode == P1:
        return acc + t
    if pmode == PINF:
        return t if t > acc else acc
    return acc + t**p


@inline_kernel
def _box_min(x, lo, hi, node, m, pmode, p, box, periodic):
    """``p``-th power of the distance from ``x`` to the box of ``node``."""
    acc = 0.0
    for c in range(m):
        v = x[c]
        a = lo[node, c]
        b = hi[node, c]
        t = 0.0
        if v < a:
            t = a - v
            if periodic and box[c] > 0.0:
                u = v + box[c] - b
                if u < t:
                    t = u
        elif v > b:
            t = v - b
            if periodic and box[c] > 0.0:
                u = a + box[c] - v
                if u < t:
                    t = u
        acc = _acc(acc, t, pmode, p)
    return acc


@inline_kernel
def _box_max(x, lo, hi, node, m, pmode, p):
    """``p``-th power of the largest distance from ``x`` to a point of the box (not periodic)."""
    acc = 0.0
    for c in range(m):
        t = abs(x[c] - lo[node, c])
        u = abs(x[c] - hi[node, c])
        if u > t:
            t = u
        acc = _acc(acc, t, pmode, p)
    return acc


@inline_kernel
def _point(x, pts, j, m, pmode, p, box, periodic, bound):
    """``p``-th power of the distance from ``x`` to row ``j``, or a value above ``bound`` as soon as
    the partial sum exceeds it."""
    acc = 0.0
    for c in range(m):
        t = abs(x[c] - np.float64(pts[j, c]))
        if periodic:
            if box[c] > 0.0 and t > 0.5 * box[c]:
                t = box[c] - t
        acc = _acc(acc, t, pmode, p)
        if acc > bound:
            break
    return acc


@inline_kernel
def _gap2(x, a, b):
    """Squared distance from ``x`` to the interval ``[a, b]`` (0 inside)."""
    t = 0.0
    if x < a:
        t = a - x
    elif x > b:
        t = x - b
    return t * t


@inline_kernel
def _box3(x0, x1, x2, lo, hi, node):
    return (_gap2(x0, lo[node, 0], hi[node, 0]) + _gap2(x1, lo[node, 1], hi[node, 1])
            + _gap2(x2, lo[node, 2], hi[node, 2]))


@inline_kernel
def _box2(x0, x1, lo, hi, node):
    return _gap2(x0, lo[node, 0], hi[node, 0]) + _gap2(x1, lo[node, 1], hi[node, 1])


@inline_kernel
def _node_lb(x, lo, hi, node, m, pmode, p, box, periodic, fast):
    if fast == 3:
        return _box3(x[0], x[1], x[2], lo, hi, node)
    if fast == 2:
        return _box2(x[0], x[1], lo, hi, node)
    return _box_min(x, lo, hi, node, m, pmode, p, box, periodic)


@inline_kernel
def _sift_down(hd, hix, k, d, idx):
    """Put ``(d, idx)`` at the root of the max-heap ``hd[:k]`` (its old root removed) and sift it down."""
    i = 0
    while True:
        lft = 2 * i + 1
        if lft >= k:
            break
        c = lft
        if lft + 1 < k and hd[lft + 1] > hd[lft]:
            c = lft + 1
        if hd[c] <= d:
            break
        hd[i] = hd[c]
        hix[i] = hix[c]
        i = c
    hd[i] = d
    hix[i] = idx


@inline_kernel
def _heap_push(hd, hix, size, k, d, idx):
    """Insert ``(d, idx)`` into the max-heap ``hd/hix`` of ``size`` (< ``k``: grow; else replace the top)."""
    if size < k:
        i = size
        size += 1
        while i > 0:
            par = (i - 1) >> 1
            if hd[par] >= d:
                break
            hd[i] = hd[par]
            hix[i] = hix[par]
            i = par
        hd[i] = d
        hix[i] = idx
        return size
    _sift_down(hd, hix, k, d, idx)
    return size


@inline_kernel
def _heap_sort(hd, hix, size):
    """Sort the heap's ``size`` entries by ascending distance, in place."""
    for last in range(size - 1, 0, -1):
        d = hd[last]
        idx = hix[last]
        hd[last] = hd[0]
        hix[last] = hix[0]
        _sift_down(hd, hix, last, d, idx)


@inline_kernel
def write_knn(hd, hix, size, kmax, pmode, p, perm, n, out_d, out_i, q):
    """Sort the heap and write row ``q`` of the k-nearest answer (distances, original indices),
    padded with ``inf`` / ``n`` (scipy's sentinels) past the ``size`` found."""
    _heap_sort(hd, hix, size)
    for t in range(size):
        out_d[q, t] = _finish(hd[t], pmode, p)
        out_i[q, t] = perm[hix[t]]
    for t in range(size, kmax):
        out_d[q, t] = np.inf
        out_i[q, t] = n


@inline_kernel
def _finish(d, pmode, p):
    if pmode == P2:
        return np.sqrt(d)
    if pmode == PGEN:
        return d ** (1.0 / p)
    return d


@parallel_kernel
def knn(pts, perm, lo, hi, start, end, child, depth, xs, order, kmax, pmode, p, epsfac, bound0, box,
        out_d, out_i):
    """The ``kmax`` nearest rows of ``pts`` to each query ``xs[q]`` closer than ``bound0``.

    Parameters
    ----------
    pts : (n, m) float32 or float64
        Points in tree order; ``perm[j]`` is the caller's index of row ``j``.
    lo, hi, start, end, child, depth
        The tree (:class:`~spacetrees.neighbors.KDTreeLayout`).
    xs : (q, m) float64
        Queries (wrapped into the box for periodic trees).
    order : (q,) int64
        Processing order of the queries.
    kmax : int
        Neighbours per query (>= 1).
    pmode, p : int, float
        Minkowski norm (:data:`P2`, :data:`P1`, :data:`PINF`, :data:`PGEN` with its ``p``).
    epsfac : float
        ``1 / (1 + eps)**p`` (``1 / (1 + eps)`` for ``p = inf``): nodes farther than the current
        k-th distance times this are skipped.
    bound0 : float
        ``p``-th power of ``distance_upper_bound``; only points strictly closer are returned.
    box : (m,) float64
        Periodic box sizes (0: not periodic along that axis).
    out_d : (q, kmax) float64
        Distances, ascending; ``inf`` where fewer than ``kmax`` points were found.
    out_i : (q, kmax) int64
        Indices (``perm`` values); ``n`` where no point was found.
    """
    n, m = pts.shape
    nq = xs.shape[0]
    periodic = False
    for c in range(m):
        if box[c] > 0.0:
            periodic = True
    fast = 0
    if pmode == P2 and not periodic:
        if m == 3:
            fast = 3
        elif m == 2:
            fast = 2
    nchunks = (nq + CHUNK - 1) // CHUNK
    for ch in prange(nchunks):
        snode = np.empty(depth + 2, np.int64)
        slb = np.empty(depth + 2)
        hd = np.empty(kmax)
        hix = np.empty(kmax, np.int64)
        for oq in range(ch * CHUNK, min(nq, (ch + 1) * CHUNK)):
            q = order[oq]
            x = xs[q]
            x0 = x[0]
            x1 = x[1] if m > 1 else 0.0
            x2 = x[2] if m > 2 else 0.0
            size = 0
            bound = bound0
            if n > 0:
                top = 1
                snode[0] = 0
                slb[0] = 0.0
                while top > 0:
                    top -= 1
                    node = snode[top]
                    lb = slb[top]
                    if lb > bound * epsfac:
                        continue
                    skip = False
                    while child[node] >= 0:
                        c = child[node]
                        la = 0.0
                        lb2 = 0.0
                        for side in range(2):
                            v = _node_lb(x, lo, hi, c + side, m, pmode, p, box, periodic, fast)
                            if side == 0:
                                la = v
                            else:
                                lb2 = v
                        if lb2 < la:
                            near = c + 1
                            far = c
                            lnear = lb2
                            lfar = la
                        else:
                            near = c
                            far = c + 1
                            lnear = la
                            lfar = lb2
                        lim = bound * epsfac
                        if lfar <= lim:
                            snode[top] = far
                            slb[top] = lfar
                            top += 1
                        if lnear > lim:
                            skip = True
                            break
                        node = near
                    if skip:
                        continue
                    s = start[node]
                    e = end[node]
                    for j in range(s, e):
                        if fast == 3:
                            d0 = x0 - np.float64(pts[j, 0])
                            d1 = x1 - np.float64(pts[j, 1])
                            d2 = x2 - np.float64(pts[j, 2])
                            d = d0 * d0 + d1 * d1 + d2 * d2
                        elif fast == 2:
                            d0 = x0 - np.float64(pts[j, 0])
                            d1 = x1 - np.float64(pts[j, 1])
                            d = d0 * d0 + d1 * d1
                        else:
                            d = _point(x, pts, j, m, pmode, p, box, periodic, bound)
                        if d < bound:
                            size = _heap_push(hd, hix, size, kmax, d, j)
                            if size == kmax:
                                bound = hd[0]
            write_knn(hd, hix, size, kmax, pmode, p, perm, n, out_d, out_i, q)


@inline_kernel
def _first_bin(rbins, d, a, b):
    """First bin ``i`` in ``a..b`` with ``d <= rbins[i]`` (``b`` when none below ``b``)."""
    return a + np.searchsorted(rbins[a:b], d)


@parallel_kernel
def ball(pts, perm, lo, hi, start, end, child, depth, xs, order, radius, pmode, p, epsfac, box, mode,
         offsets, counts, out_i, out_d, rbins, wpts, wq, hist, chunk):
    """Points within ``radius`` (inclusive) of each query, in one of four modes.

    Parameters
    ----------
    pts, perm, lo, hi, start, end, child, depth, xs, order, pmode, p, box
        As for :func:`knn`.
    radius : (q,) float64
        ``p``-th power of each query's radius (the largest bin for :data:`HIST`).
    epsfac : float
        ``1 / (1 + eps)**p``: nodes nearer than ``radius * epsfac`` are searched, nodes entirely within
        ``radius / epsfac`` are taken whole (not periodic, :data:`COUNT` and :data:`FILL` only), and a
        point within ``radius / epsfac`` is accepted (every point within ``radius * epsfac`` is found,
        none beyond ``radius / epsfac`` is returned).
    mode : int
        :data:`COUNT` writes ``counts[q]``; :data:`FILL` writes the indices of query ``q`` at
        ``out_i[offsets[q]:offsets[q + 1]]`` (in tree order); :data:`FILL_DIST` also writes
        the distances into ``out_d``; :data:`HIST` adds ``wq[q] * wpts[i]`` of every pair into
        ``hist[task, b]`` for the first bin ``b`` with ``d <= rbins[b]`` (``p``-th powers).
    offsets : (q + 1,) int64
    counts : (q,) int64
    out_i : (total,) int64
    out_d : (total,) float64
    rbins : (b,) float64
    wpts : (n,) float64
    wq : (q,) float64
    hist : (tasks, b) float64
        One row per task of ``chunk`` queries.
    chunk : int
        Queries per parallel task.
    """
    n, m = pts.shape
    nq = xs.shape[0]
    periodic = False
    for c in range(m):
        if box[c] > 0.0:
            periodic = True
    bulk = (not periodic) and (mode == COUNT or mode == FILL)
    nb = rbins.shape[0]
    nchunks = (nq + chunk - 1) // chunk
    for ch in prange(nchunks):
        snode = np.empty(depth + 2, np.int64)
        for oq in range(ch * chunk, min(nq, (ch + 1) * chunk)):
            q = order[oq]
            x = xs[q]
            r = radius[q]
            if n == 0 or not r >= 0.0:
                if mode == COUNT:
                    counts[q] = 0
                continue
            rin = r / epsfac
            cnt = 0
            w = offsets[q] if (mode == FILL or mode == FILL_DIST) else 0
            top = 1
            snode[0] = 0
            while top > 0:
                top -= 1
                node = snode[top]
                if _box_min(x, lo, hi, node, m, pmode, p, box, periodic) > r * epsfac:
                    continue
                s = start[node]
                e = end[node]
                if bulk and _box_max(x, lo, hi, node, m, pmode, p) < r / epsfac:
                    if mode == COUNT:
                        cnt += e - s
                    else:
                        for j in range(s, e):
                            out_i[w] = perm[j]
                            w += 1
                    continue
                c = child[node]
                if c >= 0:
                    snode[top] = c + 1
                    snode[top + 1] = c
                    top += 2
                    continue
                for j in range(s, e):
                    d = _point(x, pts, j, m, pmode, p, box, periodic, rin)
                    if d <= rin:
                        if mode == COUNT:
                            cnt += 1
                        elif mode == FILL:
                            out_i[w] = perm[j]
                            w += 1
                        elif mode == FILL_DIST:
                            out_i[w] = perm[j]
                            out_d[w] = _finish(d, pmode, p)
                            w += 1
                        else:
                            a = _first_bin(rbins, d, 0, nb)
                            if a < nb:
                                hist[ch, a] += wq[q] * wpts[perm[j]]
            if mode == COUNT:
                counts[q] = cnt


@kernel
def dual_hist(pa, loa, hia, sa, ea, ca, wa, cwa, pb, lob, hib, sb, eb, cb, wb, cwb, depth, rbins, pmode, p,
              hist):
    """Weighted pair counts of two trees into distance bins by a dual-tree walk (A. G. Gray and A. W.
    Moore, "'N-Body' Problems in Statistical Learning", NIPS 2000): a pair of nodes whose every
    point pair falls into one bin (the bins of the smallest and the largest distance between their
    boxes agree) adds the product of the nodes' weights at once, a pair farther apart than the
    largest radius is dropped, and only pairs of leaves that straddle a bin edge are compared point
    by point. Not periodic.

    Parameters
    ----------
    pa, loa, hia, sa, ea, ca : arrays of tree A
        Points in tree order, node boxes, node rows and first children (as :func:`knn`'s).
    wa : (na,) float64
        Weight of each row of ``pa`` (tree order).
    cwa : (sa,) float64
        Sum of the weights of each node.
    pb, lob, hib, sb, eb, cb, wb, cwb
        The same for tree B.
    depth : int
        Sum of the two trees' levels (bounds the walk's stack).
    rbins : (nb,) float64
        Bin edges, ascending ``p``-th powers; a pair at ``d`` goes to the first bin with ``d <= rbins[i]``.
    hist : (nb,) float64
        Receives the sums.
    """
    m = pa.shape[1]
    nbin = rbins.shape[0]
    if pa.shape[0] == 0 or pb.shape[0] == 0 or nbin == 0:
        return
    cap = 4 * depth + 8
    sna = np.empty(cap, np.int64)
    snb = np.empty(cap, np.int64)
    sbl = np.empty(cap, np.int64)
    sbh = np.empty(cap, np.int64)
    sna[0] = 0
    snb[0] = 0
    sbl[0] = 0
    sbh[0] = nbin
    top = 1
    while top > 0:
        top -= 1
        na = sna[top]
        nb = snb[top]
        bl = sbl[top]
        bh = sbh[top]
        dmin = 0.0
        dmax = 0.0
        for c in range(m):
            gap = max(lob[nb, c] - hia[na, c], loa[na, c] - hib[nb, c], 0.0)
            far = max(hib[nb, c] - loa[na, c], hia[na, c] - lob[nb, c])
            dmin = _acc(dmin, gap, pmode, p)
            dmax = _acc(dmax, far, pmode, p)
        lo_bin = _first_bin(rbins, dmin, bl, bh)
        if lo_bin >= nbin:
            continue  # every pair beyond the largest radius
        hi_bin = _first_bin(rbins, dmax, lo_bin, bh)
        if hi_bin == lo_bin:
            hist[lo_bin] += cwa[na] * cwb[nb]
            continue
        kida = ca[na]
        kidb = cb[nb]
        if kida < 0 and kidb < 0:
            # each point of the first leaf against the second's box, then point by point
            bh = hi_bin + 1 if hi_bin < nbin else nbin
            for i in range(sa[na], ea[na]):
                pmin = 0.0
                pmax = 0.0
                for c in range(m):
                    v = np.float64(pa[i, c])
                    pmin = _acc(pmin, max(lob[nb, c] - v, v - hib[nb, c], 0.0), pmode, p)
                    pmax = _acc(pmax, max(hib[nb, c] - v, v - lob[nb, c]), pmode, p)
                b0 = _first_bin(rbins, pmin, lo_bin, bh)
                if b0 >= nbin:
                    continue
                b1 = _first_bin(rbins, pmax, b0, bh)
                if b1 == b0:
                    hist[b0] += wa[i] * cwb[nb]
                    continue
                b1 = b1 + 1 if b1 < nbin else nbin
                for j in range(sb[nb], eb[nb]):
                    d = 0.0
                    for c in range(m):
                        d = _acc(d, abs(np.float64(pa[i, c]) - np.float64(pb[j, c])), pmode, p)
                    b = _first_bin(rbins, d, b0, b1)
                    if b < nbin:
                        hist[b] += wa[i] * wb[j]
            continue
        # split the node with more points (a leaf is never split)
        split_a = kidb < 0 or (kida >= 0 and ea[na] - sa[na] >= eb[nb] - sb[nb])
        for t in range(2):
            sna[top] = kida + t if split_a else na
            snb[top] = nb if split_a else kidb + t
            sbl[top] = lo_bin
            sbh[top] = hi_bin + 1 if hi_bin < nbin else nbin
            top += 1
