"""Top-down BVH builders: binned SAH (Wald 2007) and spatial-median splits.

I. Wald, "On fast Construction of SAH-based Bounding Volume Hierarchies", IEEE Symposium on
Interactive Ray Tracing, 2007. Centroids are binned into ``bins`` equal intervals per axis; the split
minimising ``C_t + C_i * (A_L N_L + A_R N_R) / A_P`` is taken, or a leaf when that is no cheaper than
``C_i * N`` and ``N <= max_leaf_size``. Depth is bounded by ``max_depth``: a node at that depth becomes
a leaf whatever its size, so traversal stacks can be sized from the bound.
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel


@kernel
def _area(b0, b1, b2, b3, b4, b5):
    dx = b3 - b0
    dy = b4 - b1
    dz = b5 - b2
    if dx < 0.0 or dy < 0.0 or dz < 0.0:
        return 0.0
    return 2.0 * (dx * dy + dy * dz + dz * dx)


@inline_kernel
def _grow(b0, b1, b2, b3, b4, b5, lo, hi, p):
    """The box ``(b0..b5)`` grown to hold the box ``lo[p], hi[p]`` (rows of 3 coordinates)."""
    return (min(b0, lo[p, 0]), min(b1, lo[p, 1]), min(b2, lo[p, 2]),
            max(b3, hi[p, 0]), max(b4, hi[p, 1]), max(b5, hi[p, 2]))


#: Builds over more than this many boxes run in parallel (:func:`build_tree`; tests lower it).
PARALLEL_MIN = 4096
#: The top of a parallel build splits nodes until no subtree holds more than ``1 / TOP_TASKS`` of the boxes.
TOP_TASKS = 16
#: Nodes of the top of a parallel build holding at least this many boxes are binned by all threads.
PARALLEL_BIN_MIN = 1 << 15


@inline_kernel
def _grow_row(b0, b1, b2, b3, b4, b5, refs, k):
    """The box ``(b0..b5)`` grown to hold the reference box ``refs[k]`` (``lo, hi`` as 6 float32)."""
    return (min(b0, np.float64(refs[k, 0])), min(b1, np.float64(refs[k, 1])), min(b2, np.float64(refs[k, 2])),
            max(b3, np.float64(refs[k, 3])), max(b4, np.float64(refs[k, 4])), max(b5, np.float64(refs[k, 5])))


@inline_kernel
def _grow_cent(c0, c1, c2, c3, c4, c5, refs, k):
    """The box ``(c0..c5)`` grown to hold the doubled centroid ``lo + hi`` of ``refs[k]`` (exact in float64)."""
    x = np.float64(refs[k, 0]) + np.float64(refs[k, 3])
    y = np.float64(refs[k, 1]) + np.float64(refs[k, 4])
    z = np.float64(refs[k, 2]) + np.float64(refs[k, 5])
    return min(c0, x), min(c1, y), min(c2, z), max(c3, x), max(c4, y), max(c5, z)


@kernel
def _make_refs(lo, hi, refs, idx, a, b, out):
    """Rows ``a:b`` of the build's primitive references: ``refs[k]`` is the box ``lo[k], hi[k]`` rounded
    outwards to float32 (exact for boxes of float32 triangles), ``idx[k] = k``.

    ``out`` (13,) receives the box of the rows (0:6), the box of their doubled centroids ``lo + hi``
    (6:12) and 1.0 at 12 when some coordinate was rounded (else 0.0)."""
    b0 = b1 = b2 = c0 = c1 = c2 = np.inf
    b3 = b4 = b5 = c3 = c4 = c5 = -np.inf
    rounded = False
    for k in range(a, b):
        for q in range(3):
            x = lo[k, q]
            f = np.float32(x)
            if np.float64(f) > x:
                f = np.nextafter(f, np.float32(-np.inf))
                rounded = True
            refs[k, q] = f
            y = hi[k, q]
            g = np.float32(y)
            if np.float64(g) < y:
                g = np.nextafter(g, np.float32(np.inf))
                rounded = True
            refs[k, 3 + q] = g
        idx[k] = k
        b0, b1, b2, b3, b4, b5 = _grow_row(b0, b1, b2, b3, b4, b5, refs, k)
        c0, c1, c2, c3, c4, c5 = _grow_cent(c0, c1, c2, c3, c4, c5, refs, k)
    for q, v in enumerate((b0, b1, b2, b3, b4, b5, c0, c1, c2, c3, c4, c5)):
        out[q] = v
    out[12] = 1.0 if rounded else 0.0


@kernel
def _range_box(refs, start, end, out, at):
    """Box (``out[at:at+6]``) and doubled-centroid box (``out[at+6:at+12]``) of ``refs[start:end]``."""
    b0 = b1 = b2 = c0 = c1 = c2 = np.inf
    b3 = b4 = b5 = c3 = c4 = c5 = -np.inf
    for k in range(start, end):
        b0, b1, b2, b3, b4, b5 = _grow_row(b0, b1, b2, b3, b4, b5, refs, k)
        c0, c1, c2, c3, c4, c5 = _grow_cent(c0, c1, c2, c3, c4, c5, refs, k)
    for q, v in enumerate((b0, b1, b2, b3, b4, b5, c0, c1, c2, c3, c4, c5)):
        out[at + q] = v


@kernel
def _bin(refs, start, end, cmins, scales, nbins, bin_count, bin_box):
    """Bin the doubled centroids of ``refs[start:end]`` on the three axes at once (bin ``int((c - cmins[a])
    * scales[a])``, clamped; an axis of scale 0 puts everything in bin 0): ``bin_count`` (3, nbins) and
    ``bin_box`` (3, nbins, 6) are reset and filled with each bin's count and box."""
    for ax in range(3):
        for b in range(nbins):
            bin_count[ax, b] = 0
            for q in range(3):
                bin_box[ax, b, q] = np.inf
                bin_box[ax, b, 3 + q] = -np.inf
    for k in range(start, end):
        x0 = np.float64(refs[k, 0])
        x1 = np.float64(refs[k, 1])
        x2 = np.float64(refs[k, 2])
        x3 = np.float64(refs[k, 3])
        x4 = np.float64(refs[k, 4])
        x5 = np.float64(refs[k, 5])
        for ax in range(3):
            c = (x0 + x3) if ax == 0 else ((x1 + x4) if ax == 1 else (x2 + x5))
            b = int((c - cmins[ax]) * scales[ax])
            if b >= nbins:
                b = nbins - 1
            if b < 0:
                b = 0
            bin_count[ax, b] += 1
            bin_box[ax, b, 0] = min(bin_box[ax, b, 0], x0)
            bin_box[ax, b, 1] = min(bin_box[ax, b, 1], x1)
            bin_box[ax, b, 2] = min(bin_box[ax, b, 2], x2)
            bin_box[ax, b, 3] = max(bin_box[ax, b, 3], x3)
            bin_box[ax, b, 4] = max(bin_box[ax, b, 4], x4)
            bin_box[ax, b, 5] = max(bin_box[ax, b, 5], x5)


@kernel
def _bins_for(nbins, n):
    """Bins per axis for a node of ``n`` references: ``min(nbins, 4 + n / 20)``, Embree's rule (fewer bins
    for small nodes, whose per-node cost of clearing and sweeping the bins dominates)."""
    return max(2, min(nbins, 4 + n // 20))


@kernel
def _split_node(refs, idx, bounds, meta, node, start, end, depth, box, n_nodes, max_leaf, max_depth, nbins,
                use_sah, cost_t, cost_i, binned, bin_count, bin_box, cmins, scales, work, kids):
    """Make node ``node`` over ``refs[start:end]`` (box and doubled-centroid box ``box`` (12,)) a leaf, or
    split it: bin (unless ``binned``: ``bin_count, bin_box`` hold the bins already, made by :func:`_bin`
    with the ``cmins, scales`` this function sets when called with ``binned = False`` and
    ``n_nodes = -1``), take the cheapest SAH split (or the spatial median with ``use_sah`` False),
    partition the references in place and write both children's boxes and centroid boxes to ``kids``
    (24,), left first. The children are nodes ``n_nodes`` and ``n_nodes + 1``; ``work`` is (2 nbins,)
    scratch.

    Returns the first reference of the right child, or -1 for a leaf (or, with ``n_nodes = -1``, 0 when
    the node is to be binned, after setting ``cmins, scales``)."""
    n = end - start
    nb = _bins_for(nbins, n)
    b0, b1, b2, b3, b4, b5 = box[0], box[1], box[2], box[3], box[4], box[5]
    c0, c1, c2, c3, c4, c5 = box[6], box[7], box[8], box[9], box[10], box[11]
    for q in range(6):
        bounds[node, q] = box[q]
    if n <= 1 or depth >= max_depth:
        meta[node, 0] = start
        meta[node, 1] = n
        return -1
    ext0 = c3 - c0
    ext1 = c4 - c1
    ext2 = c5 - c2
    mid = start + n // 2
    kind = 0  # 0: split by index, 1: at an SAH bin, 2: at the spatial median
    a = 0
    cmin = 0.0
    scale = 0.0
    best_bin = -1
    split = 0.0
    if ext0 <= 0.0 and ext1 <= 0.0 and ext2 <= 0.0:
        # all centroids coincide: split by index to keep the depth logarithmic
        if n <= max_leaf:
            meta[node, 0] = start
            meta[node, 1] = n
            return -1
    elif use_sah:
        if not binned:
            cmins[0] = c0
            cmins[1] = c1
            cmins[2] = c2
            scales[0] = nb / ext0 if ext0 > 0.0 else 0.0
            scales[1] = nb / ext1 if ext1 > 0.0 else 0.0
            scales[2] = nb / ext2 if ext2 > 0.0 else 0.0
            if n_nodes < 0:
                return 0
            _bin(refs, start, end, cmins, scales, nb, bin_count, bin_box)
        best_axis = -1
        best_cost = np.inf
        right_area = work[:nb]
        right_count = work[nb:]  # counts, exact in float64
        for ax in range(3):
            if scales[ax] == 0.0:
                continue
            # sweep from the right
            blo = bin_box[ax, :, :3]
            bhi = bin_box[ax, :, 3:]
            r0 = r1 = r2 = np.inf
            r3 = r4 = r5 = -np.inf
            rc = 0
            for b in range(nb - 1, 0, -1):
                rc += bin_count[ax, b]
                r0, r1, r2, r3, r4, r5 = _grow(r0, r1, r2, r3, r4, r5, blo, bhi, b)
                right_count[b] = rc
                right_area[b] = _area(r0, r1, r2, r3, r4, r5)
            l0 = l1 = l2 = np.inf
            l3 = l4 = l5 = -np.inf
            lc = 0
            for b in range(0, nb - 1):
                lc += bin_count[ax, b]
                l0, l1, l2, l3, l4, l5 = _grow(l0, l1, l2, l3, l4, l5, blo, bhi, b)
                rcount = right_count[b + 1]
                if lc == 0 or rcount == 0.0:
                    continue
                cost = _area(l0, l1, l2, l3, l4, l5) * lc + right_area[b + 1] * rcount
                if cost < best_cost:
                    best_cost = cost
                    best_axis = ax
                    best_bin = b
        parent_area = _area(b0, b1, b2, b3, b4, b5)
        if best_axis >= 0 and parent_area > 0.0:
            split_cost = cost_t + cost_i * best_cost / parent_area
        else:
            split_cost = np.inf
        if n <= max_leaf and cost_i * n <= split_cost:
            meta[node, 0] = start
            meta[node, 1] = n
            return -1
        if best_axis >= 0:
            kind = 1
            a = best_axis
            cmin = cmins[a]
            scale = scales[a]
    else:
        if n <= max_leaf:
            meta[node, 0] = start
            meta[node, 1] = n
            return -1
        # spatial median of the centroid bounds on the widest axis
        kind = 2
        if ext1 > ext0 and ext1 >= ext2:
            a = 1
        elif ext2 > ext0 and ext2 > ext1:
            a = 2
        split = 0.5 * ((c0 if a == 0 else (c1 if a == 1 else c2)) + (c3 if a == 0 else (c4 if a == 1 else c5)))
    if n_nodes < 0:
        return 0
    if kind != 0:
        # partition in place, gathering both sides' boxes and centroid boxes
        l0 = l1 = l2 = lc0 = lc1 = lc2 = r0 = r1 = r2 = rc0 = rc1 = rc2 = np.inf
        l3 = l4 = l5 = lc3 = lc4 = lc5 = r3 = r4 = r5 = rc3 = rc4 = rc5 = -np.inf
        i = start
        j = end - 1
        while i <= j:
            ca = np.float64(refs[i, a]) + np.float64(refs[i, 3 + a])
            if kind == 1:
                b = int((ca - cmin) * scale)
                if b >= nb:
                    b = nb - 1
                left = b <= best_bin
            else:
                left = ca < split
            if left:
                l0, l1, l2, l3, l4, l5 = _grow_row(l0, l1, l2, l3, l4, l5, refs, i)
                lc0, lc1, lc2, lc3, lc4, lc5 = _grow_cent(lc0, lc1, lc2, lc3, lc4, lc5, refs, i)
                i += 1
            else:
                r0, r1, r2, r3, r4, r5 = _grow_row(r0, r1, r2, r3, r4, r5, refs, i)
                rc0, rc1, rc2, rc3, rc4, rc5 = _grow_cent(rc0, rc1, rc2, rc3, rc4, rc5, refs, i)
                for q in range(6):
                    t = refs[i, q]
                    refs[i, q] = refs[j, q]
                    refs[j, q] = t
                t_id = idx[i]
                idx[i] = idx[j]
                idx[j] = t_id
                j -= 1
        if i > start and i < end:
            mid = i
            for q, v in enumerate((l0, l1, l2, l3, l4, l5, lc0, lc1, lc2, lc3, lc4, lc5,
                                   r0, r1, r2, r3, r4, r5, rc0, rc1, rc2, rc3, rc4, rc5)):
                kids[q] = v
        else:
            kind = 0  # one side empty: split by index
    if kind == 0:
        at = n // n  # 1, not a literal (a literal argument would compile _range_box once per value)
        _range_box(refs, start, mid, kids, 0 * at)
        _range_box(refs, mid, end, kids, 12 * at)
    meta[node, 0] = n_nodes
    meta[node, 1] = 0
    return mid


@kernel
def _build_range(refs, idx, bounds, meta, root, start0, end0, depth0, box0, node_base, max_leaf, max_depth,
                 nbins, use_sah, cost_t, cost_i):
    """Build the subtree of node ``root`` over the references ``refs[start0:end0]`` (box and doubled-centroid
    box ``box0`` (12,)), depth first, allocating new nodes from ``node_base`` on.

    The references (``refs`` (m, 6) float32 boxes, ``idx`` (m,) their primitive) are contiguous and
    partitioned in place, so every pass over a node reads memory in order. A node costs two passes
    (:func:`_split_node`): one bins the centroids on the three axes at once (Wald 2007's bins, each with
    its count and box), one partitions at the chosen split and gathers both children's boxes and centroid
    boxes, which go down the stack with them (no separate bounds pass).

    Returns ``(nodes allocated end, deepest depth)``.
    """
    cap = 2 * max_depth + 8
    st_int = np.empty((cap, 4), np.int64)
    st_box = np.empty((cap, 12))
    st_int[0, 0] = root
    st_int[0, 1] = start0
    st_int[0, 2] = end0
    st_int[0, 3] = depth0
    for q in range(12):
        st_box[0, q] = box0[q]
    sp = 1
    n_nodes = node_base
    deepest = depth0
    bin_count = np.empty((3, nbins), np.int64)
    bin_box = np.empty((3, nbins, 6))
    cmins = np.empty(3)
    scales = np.empty(3)
    work = np.empty(2 * nbins)
    kids = np.empty(24)
    binned = sp < 0  # False, not as a literal: the top of a parallel build calls _split_node with a bool
    while sp > 0:
        sp -= 1
        node = st_int[sp, 0]
        start = st_int[sp, 1]
        end = st_int[sp, 2]
        depth = st_int[sp, 3]
        if depth > deepest:
            deepest = depth
        mid = _split_node(refs, idx, bounds, meta, node, start, end, depth, st_box[sp], n_nodes, max_leaf,
                          max_depth, nbins, use_sah, cost_t, cost_i, binned, bin_count, bin_box, cmins, scales, work, kids)
        if mid < 0:
            continue
        left = n_nodes
        n_nodes += 2
        # push right then left so the left subtree is laid out first
        for side in range(2):
            st_int[sp, 0] = left + 1 - side
            st_int[sp, 1] = mid if side == 0 else start
            st_int[sp, 2] = end if side == 0 else mid
            st_int[sp, 3] = depth + 1
            for q in range(12):
                st_box[sp, q] = kids[12 * (1 - side) + q]
            sp += 1
    return n_nodes, deepest


@kernel
def _exact_bounds(lo, hi, order, bounds, meta, used):
    """Node boxes from the exact boxes ``lo, hi`` (float64), bottom up: the build bins float32 boxes rounded
    outwards, so for boxes that are not float32 values its node boxes are slightly loose. Children
    always come after their parent; unused slots (``count < 0``) are skipped."""
    for k in range(used - 1, -1, -1):
        count = meta[k, 1]
        if count < 0:
            continue
        b0 = b1 = b2 = np.inf
        b3 = b4 = b5 = -np.inf
        if count > 0:
            first = meta[k, 0]
            for s in range(first, first + count):
                b0, b1, b2, b3, b4, b5 = _grow(b0, b1, b2, b3, b4, b5, lo, hi, order[s])
        else:
            c = meta[k, 0]
            for s in range(c, c + 2):
                b0 = min(b0, bounds[s, 0])
                b1 = min(b1, bounds[s, 1])
                b2 = min(b2, bounds[s, 2])
                b3 = max(b3, bounds[s, 3])
                b4 = max(b4, bounds[s, 4])
                b5 = max(b5, bounds[s, 5])
        for q, value in enumerate((b0, b1, b2, b3, b4, b5)):
            bounds[k, q] = value


def build_tree(lo, hi, max_leaf, max_depth, nbins, use_sah, cost_t, cost_i, threads=None):
    """Build a binary BVH over boxes ``lo, hi`` ((m, 3) float64).

    The boxes are copied into float32 references (rounded outwards) that are partitioned in place
    (:func:`_build_range`). Over more than :data:`PARALLEL_MIN` boxes the build runs on a thread pool of
    compiled, GIL-free calls: the top of the tree is split largest node first, each node's centroids
    binned in parallel (one share of the references per thread, bins merged) when it holds at least
    :data:`PARALLEL_BIN_MIN`, until no pending subtree holds more than ``1 /`` :data:`TOP_TASKS` of the
    boxes (or ``4 TOP_TASKS`` are pending); those subtrees are then built concurrently, largest first,
    each into its own block of ``2 n - 2`` node slots (unused slots are marked ``count = -1`` and skipped
    by :func:`collapse` and :func:`sah_cost`, which only follow references from the root). The tree does
    not depend on the number of threads. When some box was rounded, the node boxes are recomputed from
    the exact boxes at the end (:func:`_exact_bounds`).

    Returns
    -------
    bounds : (k, 6) float64
        Node boxes; children of an interior node are adjacent (``first``, ``first + 1``).
    meta : (k, 2) int32
        ``(first, count)``: a leaf when ``count > 0`` (primitives ``order[first:first+count]``),
        otherwise an interior node whose children are ``first`` and ``first + 1``.
    order : (m,) int32
        Primitive permutation in leaf order.
    depth : int
        Depth of the deepest leaf (root = 0).
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    import numba

    m = len(lo)
    workers = max(1, threads or min(numba.get_num_threads(), os.cpu_count() or 1))
    cap = max(2 * m - 1, 1)
    bounds = np.empty((cap, 6))
    meta = np.zeros((cap, 2), np.int32)
    idx = np.empty(m, np.int32)
    if m == 0:
        return bounds[:0], meta[:0], idx, 0
    lo = np.ascontiguousarray(lo, np.float64)
    hi = np.ascontiguousarray(hi, np.float64)
    refs = np.empty((m, 6), np.float32)
    parallel = m > PARALLEL_MIN
    pool = ThreadPoolExecutor(max_workers=workers) if parallel and workers > 1 else None
    try:
        cuts = [m * k // workers for k in range(workers + 1)] if pool else [0, m]
        parts = np.empty((len(cuts) - 1, 13))

        def make(q):
            _make_refs(lo, hi, refs, idx, cuts[q], cuts[q + 1], parts[q])

        list(pool.map(make, range(len(cuts) - 1))) if pool else make(0)
        box0 = np.concatenate([parts[:, :3].min(0), parts[:, 3:6].max(0), parts[:, 6:9].min(0), parts[:, 9:12].max(0)])
        rounded = bool(parts[:, 12].any())
        args = (max_leaf, max_depth, nbins, bool(use_sah), float(cost_t), float(cost_i))
        if not parallel:
            used, deepest = _build_range(refs, idx, bounds, meta, 0, 0, m, 0, box0, 1, *args)
            depths = [deepest]
        else:
            used, depths, tasks = _build_top(refs, idx, bounds, meta, box0, pool, workers, *args)
            sizes = np.array([t[2] - t[1] for t in tasks], np.int64)
            base = used + np.concatenate([[0], np.cumsum(np.maximum(2 * sizes - 2, 0))])
            total = int(base[-1])
            if total > len(bounds):
                grown_b = np.empty((total, 6))
                grown_m = np.zeros((total, 2), np.int32)
                grown_b[:used] = bounds[:used]
                grown_m[:used] = meta[:used]
                bounds, meta = grown_b, grown_m
            meta[used:total, 1] = -1

            def one(q):
                node, start, end, depth, box = tasks[q]
                return _build_range(refs, idx, bounds, meta, node, start, end, depth, box, int(base[q]), *args)[1]

            todo = [int(q) for q in np.argsort(-sizes, kind="stable")]  # largest first: the pool stays balanced
            depths += list(pool.map(one, todo)) if pool else [one(q) for q in todo]
            used = total
    finally:
        if pool is not None:
            pool.shutdown()
    if rounded:
        _exact_bounds(lo, hi, idx, bounds, meta, used)
    return bounds[:used], meta[:used], idx, int(max(depths))


def _build_top(refs, idx, bounds, meta, box0, pool, workers, max_leaf, max_depth, nbins, use_sah, cost_t, cost_i):
    """The top of a parallel build (see :func:`build_tree`): returns ``(nodes used, depths, tasks)``,
    ``tasks`` the pending subtrees as ``(node, start, end, depth, box)``."""
    m = len(refs)
    task_size = m // TOP_TASKS
    bin_count = np.empty((3, nbins), np.int64)
    bin_box = np.empty((3, nbins, 6))
    cmins = np.empty(3)
    scales = np.empty(3)
    work = np.empty(2 * nbins)
    kids = np.empty(24)
    part_count = np.empty((workers, 3, nbins), np.int64)
    part_box = np.empty((workers, 3, nbins, 6))
    pending = [(0, 0, m, 0, box0)]
    used = 1
    depths = [0]
    while pending:
        k = max(range(len(pending)), key=lambda q: pending[q][2] - pending[q][1])  # the first largest
        node, start, end, depth, box = pending[k]
        if end - start <= task_size or len(pending) >= 4 * TOP_TASKS:
            break
        pending.pop(k)
        depths.append(depth)
        common = (refs, idx, bounds, meta, node, start, end, depth, box)
        split = (max_leaf, max_depth, nbins, use_sah, cost_t, cost_i)
        if _split_node(*common, -1, *split, False, bin_count, bin_box, cmins, scales, work, kids) < 0:
            continue  # a leaf
        binned = pool is not None and use_sah and end - start >= PARALLEL_BIN_MIN
        if binned:
            cuts = [start + (end - start) * q // workers for q in range(workers + 1)]
            nb = _bins_for(nbins, end - start)
            list(pool.map(lambda q: _bin(refs, cuts[q], cuts[q + 1], cmins, scales, nb, part_count[q], part_box[q]),
                          range(workers)))
            bin_count[:, :nb] = part_count[:, :, :nb].sum(axis=0)
            bin_box[:, :nb, :3] = part_box[:, :, :nb, :3].min(axis=0)
            bin_box[:, :nb, 3:] = part_box[:, :, :nb, 3:].max(axis=0)
        mid = _split_node(*common, used, *split, binned, bin_count, bin_box, cmins, scales, work, kids)
        if mid < 0:
            continue
        pending.append((used, start, mid, depth + 1, kids[:12].copy()))
        pending.append((used + 1, mid, end, depth + 1, kids[12:].copy()))
        used += 2
    return used, depths, pending


@kernel
def sah_cost(bounds, meta, cost_t, cost_i):
    """SAH cost of a built tree: node areas relative to the root's, times their costs (from the root)."""
    if bounds.shape[0] == 0:
        return 0.0
    root = _area(bounds[0, 0], bounds[0, 1], bounds[0, 2], bounds[0, 3], bounds[0, 4], bounds[0, 5])
    if root <= 0.0:
        root = 1.0
    total = 0.0
    stack = np.empty(256, np.int64)
    stack[0] = 0
    sp = 1
    while sp > 0:
        sp -= 1
        k = stack[sp]
        a = _area(bounds[k, 0], bounds[k, 1], bounds[k, 2], bounds[k, 3], bounds[k, 4], bounds[k, 5]) / root
        if meta[k, 1] > 0:
            total += a * cost_i * meta[k, 1]
        else:
            total += a * cost_t
            stack[sp] = meta[k, 0]
            stack[sp + 1] = meta[k, 0] + 1
            sp += 2
    return total


@kernel
def collapse(bounds, meta, width):
    """Collapse a binary BVH into rows of ``width`` child slots (a BVH2 with child boxes stored in the
    parent when ``width == 2``, a BVH4 when ``width == 4``).

    Each binary interior node that becomes a row takes its two children, then repeatedly replaces the
    interior child of largest surface area by that child's two children until it has ``width`` slots
    or only leaves (the usual greedy collapse, e.g. Wald, Benthin and Boulos 2008, "Getting rid of
    packets"; Dammertz et al. 2008, "Shallow bounding volume hierarchies").

    Returns
    -------
    boxes : (r, width, 6) float64
        Child boxes per row; unused slots hold an inverted box (``lo = inf, hi = -inf``) that no ray
        can hit.
    refs : (r, width, 2) int64
        ``(index, count)`` per slot: a leaf of ``count > 0`` triangles starting at ``index``, or
        (``count == 0``) the row ``index``.
    """
    k = meta.shape[0]
    n_inner = 0
    for r in range(k):
        if meta[r, 1] == 0:
            n_inner += 1  # unused slots (count -1) are not counted
    rows = max(n_inner, 1)
    boxes = np.empty((rows, width, 6))
    refs = np.zeros((rows, width, 2), np.int64)
    for r in range(rows):
        for s in range(width):
            for q in range(3):
                boxes[r, s, q] = np.inf
                boxes[r, s, 3 + q] = -np.inf
            refs[r, s, 1] = 1  # an unreachable one-triangle leaf
    if k == 0:
        return boxes[:0], refs[:0]
    if meta[0, 1] > 0:  # the whole tree is one leaf
        for q in range(6):
            boxes[0, 0, q] = bounds[0, q]
        refs[0, 0, 0] = meta[0, 0]
        refs[0, 0, 1] = meta[0, 1]
        return boxes[:1], refs[:1]
    queue = np.empty(rows, np.int64)
    queue[0] = 0
    n_rows = 1
    head = 0
    kids = np.empty(width, np.int64)
    while head < n_rows:
        node = queue[head]
        row = head
        head += 1
        kids[0] = meta[node, 0]
        kids[1] = meta[node, 0] + 1
        nk = 2
        while nk < width:
            best = -1
            best_area = -1.0
            for s in range(nk):
                c = kids[s]
                if meta[c, 1] == 0:
                    a = _area(bounds[c, 0], bounds[c, 1], bounds[c, 2], bounds[c, 3], bounds[c, 4], bounds[c, 5])
                    if a > best_area:
                        best_area = a
                        best = s
            if best < 0:
                break
            c = kids[best]
            kids[best] = meta[c, 0]
            kids[nk] = meta[c, 0] + 1
            nk += 1
        for s in range(nk):
            c = kids[s]
            for q in range(6):
                boxes[row, s, q] = bounds[c, q]
            if meta[c, 1] > 0:
                refs[row, s, 0] = meta[c, 0]
                refs[row, s, 1] = meta[c, 1]
            else:
                refs[row, s, 0] = n_rows
                refs[row, s, 1] = 0
                queue[n_rows] = c
                n_rows += 1
    return boxes[:n_rows], refs[:n_rows]
