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


@inline_kernel
def _partition(order, cent, start, end, mid, a, by_bin, cmin, scale, nbins, best_bin, split):
    """Partition ``order[start:end]`` in place: centroids left of the split first. The split is the
    SAH's (``by_bin``: centroid bin ``<= best_bin``, bins of ``1/scale`` from ``cmin`` on axis ``a``) or
    the spatial median's (``cent[., a] < split``). Returns the first index of the right side, or
    ``mid`` when one side is empty."""
    i = start
    j = end - 1
    while i <= j:
        p = order[i]
        if by_bin:
            b = int((cent[p, a] - cmin) * scale)
            if b >= nbins:
                b = nbins - 1
            left = b <= best_bin
        else:
            left = cent[p, a] < split
        if left:
            i += 1
        else:
            order[i] = order[j]
            order[j] = p
            j -= 1
    if i > start and i < end:
        return i
    return mid


@kernel
def _build_range(lo, hi, cent, order, bounds, meta, root, start0, end0, depth0, node_base, max_leaf,
                 max_depth, nbins, use_sah, cost_t, cost_i, max_tasks, task_out):
    """Build the subtree of node ``root`` over ``order[start0:end0]``, allocating new nodes from
    ``node_base`` on. With ``max_tasks > 0``, stop splitting nodes of more than ``max_tasks``... (see
    :func:`build_tree`): nodes that would be split are instead written to ``task_out`` as
    ``(node, start, end, depth)`` rows, breadth first, until that many are pending.

    Returns ``(nodes allocated end, deepest depth, number of tasks written)``.
    """
    stack_node = np.empty(2 * max_depth + 8, np.int64)
    stack_start = np.empty(2 * max_depth + 8, np.int64)
    stack_end = np.empty(2 * max_depth + 8, np.int64)
    stack_depth = np.empty(2 * max_depth + 8, np.int64)
    stack_node[0] = root
    stack_start[0] = start0
    stack_end[0] = end0
    stack_depth[0] = depth0
    sp = 1
    n_nodes = node_base
    deepest = depth0
    n_tasks = 0
    head = 0  # breadth-first queue mode (max_tasks > 0) uses the stack arrays as a FIFO
    bin_count = np.empty((3, nbins), np.int64)
    bin_box = np.empty((3, nbins, 6))
    right_area = np.empty(nbins)
    right_count = np.empty(nbins, np.int64)
    while sp > head:
        if max_tasks > 0:
            if sp - head + n_tasks >= max_tasks:
                # enough independent subtrees: hand the pending ones over
                for q in range(head, sp):
                    task_out[n_tasks, 0] = stack_node[q]
                    task_out[n_tasks, 1] = stack_start[q]
                    task_out[n_tasks, 2] = stack_end[q]
                    task_out[n_tasks, 3] = stack_depth[q]
                    n_tasks += 1
                break
            node = stack_node[head]
            start = stack_start[head]
            end = stack_end[head]
            depth = stack_depth[head]
            head += 1
        else:
            sp -= 1
            node = stack_node[sp]
            start = stack_start[sp]
            end = stack_end[sp]
            depth = stack_depth[sp]
        n = end - start
        # node bounds and centroid bounds
        b0 = b1 = b2 = np.inf
        b3 = b4 = b5 = -np.inf
        c0 = c1 = c2 = np.inf
        c3 = c4 = c5 = -np.inf
        for k in range(start, end):
            p = order[k]
            b0, b1, b2, b3, b4, b5 = _grow(b0, b1, b2, b3, b4, b5, lo, hi, p)
            c0, c1, c2, c3, c4, c5 = _grow(c0, c1, c2, c3, c4, c5, cent, cent, p)
        for q, value in enumerate((b0, b1, b2, b3, b4, b5)):
            bounds[node, q] = value
        if depth > deepest:
            deepest = depth
        if n <= 1 or depth >= max_depth:
            meta[node, 0] = start
            meta[node, 1] = n
            continue
        ext0 = c3 - c0
        ext1 = c4 - c1
        ext2 = c5 - c2
        best_axis = -1
        best_bin = -1
        best_cost = np.inf
        mid = start + n // 2
        if ext0 <= 0.0 and ext1 <= 0.0 and ext2 <= 0.0:
            # all centroids coincide: split by index to keep the depth logarithmic
            if n <= max_leaf:
                meta[node, 0] = start
                meta[node, 1] = n
                continue
        elif use_sah:
            for a in range(3):
                cmin = c0 if a == 0 else (c1 if a == 1 else c2)
                ext = ext0 if a == 0 else (ext1 if a == 1 else ext2)
                if ext <= 0.0:
                    continue
                scale = nbins / ext
                for b in range(nbins):
                    bin_count[a, b] = 0
                    bin_box[a, b, 0] = np.inf
                    bin_box[a, b, 1] = np.inf
                    bin_box[a, b, 2] = np.inf
                    bin_box[a, b, 3] = -np.inf
                    bin_box[a, b, 4] = -np.inf
                    bin_box[a, b, 5] = -np.inf
                for k in range(start, end):
                    p = order[k]
                    b = int((cent[p, a] - cmin) * scale)
                    if b >= nbins:
                        b = nbins - 1
                    if b < 0:
                        b = 0
                    bin_count[a, b] += 1
                    for q in range(3):
                        if lo[p, q] < bin_box[a, b, q]:
                            bin_box[a, b, q] = lo[p, q]
                        if hi[p, q] > bin_box[a, b, 3 + q]:
                            bin_box[a, b, 3 + q] = hi[p, q]
                # sweep from the right
                blo = bin_box[a, :, :3]
                bhi = bin_box[a, :, 3:]
                r0 = r1 = r2 = np.inf
                r3 = r4 = r5 = -np.inf
                rc = 0
                for b in range(nbins - 1, 0, -1):
                    rc += bin_count[a, b]
                    r0, r1, r2, r3, r4, r5 = _grow(r0, r1, r2, r3, r4, r5, blo, bhi, b)
                    right_count[b] = rc
                    right_area[b] = _area(r0, r1, r2, r3, r4, r5)
                l0 = l1 = l2 = np.inf
                l3 = l4 = l5 = -np.inf
                lc = 0
                for b in range(0, nbins - 1):
                    lc += bin_count[a, b]
                    l0, l1, l2, l3, l4, l5 = _grow(l0, l1, l2, l3, l4, l5, blo, bhi, b)
                    rcount = right_count[b + 1]
                    if lc == 0 or rcount == 0:
                        continue
                    cost = _area(l0, l1, l2, l3, l4, l5) * lc + right_area[b + 1] * rcount
                    if cost < best_cost:
                        best_cost = cost
                        best_axis = a
                        best_bin = b
            parent_area = _area(b0, b1, b2, b3, b4, b5)
            if best_axis >= 0 and parent_area > 0.0:
                split_cost = cost_t + cost_i * best_cost / parent_area
            else:
                split_cost = np.inf
            if n <= max_leaf and cost_i * n <= split_cost:
                meta[node, 0] = start
                meta[node, 1] = n
                continue
            if best_axis >= 0:
                cmin = c0 if best_axis == 0 else (c1 if best_axis == 1 else c2)
                ext = ext0 if best_axis == 0 else (ext1 if best_axis == 1 else ext2)
                mid = _partition(order, cent, start, end, mid, best_axis, True, cmin, nbins / ext, nbins, best_bin, 0.0)
        else:
            if n <= max_leaf:
                meta[node, 0] = start
                meta[node, 1] = n
                continue
            # spatial median of the centroid bounds on the widest axis
            a = 0
            if ext1 > ext0 and ext1 >= ext2:
                a = 1
            elif ext2 > ext0 and ext2 > ext1:
                a = 2
            split = 0.5 * ((c0 if a == 0 else (c1 if a == 1 else c2)) + (c3 if a == 0 else (c4 if a == 1 else c5)))
            mid = _partition(order, cent, start, end, mid, a, False, 0.0, 0.0, 0, 0, split)
        left = n_nodes
        n_nodes += 2
        meta[node, 0] = left
        meta[node, 1] = 0
        if max_tasks > 0 and sp + 2 > stack_node.shape[0]:
            # FIFO full: compact it to the front
            for q in range(head, sp):
                stack_node[q - head] = stack_node[q]
                stack_start[q - head] = stack_start[q]
                stack_end[q - head] = stack_end[q]
                stack_depth[q - head] = stack_depth[q]
            sp -= head
            head = 0
        # push right then left so the left subtree is laid out first
        stack_node[sp] = left + 1
        stack_start[sp] = mid
        stack_end[sp] = end
        stack_depth[sp] = depth + 1
        sp += 1
        stack_node[sp] = left
        stack_start[sp] = start
        stack_end[sp] = mid
        stack_depth[sp] = depth + 1
        sp += 1
    return n_nodes, deepest, n_tasks


@kernel
def _build_top(lo, hi, max_leaf, max_depth, nbins, use_sah, cost_t, cost_i, n_top_tasks):
    """Centroids, then the top of the tree breadth first until ``n_top_tasks`` subtrees are pending."""
    m = lo.shape[0]
    order = np.arange(m).astype(np.int32)
    cent = np.empty((m, 3))
    for i in range(m):
        for a in range(3):
            cent[i, a] = 0.5 * (lo[i, a] + hi[i, a])
    cap = max(2 * m - 1, 1)
    bounds = np.empty((cap, 6))
    meta = np.zeros((cap, 2), np.int32)
    tasks = np.zeros((max(n_top_tasks, 1) + 2, 4), np.int64)
    if m == 0:
        return bounds, meta, order, cent, 0, 0, tasks, 0
    used, deepest, nt = _build_range(lo, hi, cent, order, bounds, meta, 0, 0, m, 0, 1, max_leaf, max_depth,
                                     nbins, use_sah, cost_t, cost_i, n_top_tasks, tasks)
    return bounds, meta, order, cent, used, deepest, tasks, nt


def build_tree(lo, hi, max_leaf, max_depth, nbins, use_sah, cost_t, cost_i, threads=None):
    """Build a binary BVH over boxes ``lo, hi`` ((m, 3) float64).

    The top of the tree is built breadth first until 16 independent subtrees are pending; those are
    then built concurrently by compiled, GIL-free calls from a thread pool, each into its own block of
    ``2 n - 2`` node slots (unused slots are marked ``count = -1`` and skipped by :func:`collapse` and
    :func:`sah_cost`, which only follow references from the root).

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
    n_top = 16 if m > 4096 else 0
    bounds, meta, order, cent, used, deepest, tasks, nt = _build_top(
        lo, hi, max_leaf, max_depth, nbins, use_sah, cost_t, cost_i, n_top)
    if nt == 0:
        return bounds[:used], meta[:used], order, int(deepest)
    sizes = tasks[:nt, 2] - tasks[:nt, 1]
    base = used + np.concatenate([[0], np.cumsum(np.maximum(2 * sizes - 2, 0))])
    total = int(base[-1])
    if total > len(bounds):
        grown_b = np.empty((total, 6))
        grown_m = np.zeros((total, 2), np.int32)
        grown_b[:used] = bounds[:used]
        grown_m[:used] = meta[:used]
        bounds, meta = grown_b, grown_m
    meta[used:total, 1] = -1
    dummy = np.zeros((1, 4), np.int64)

    def one(q):
        _, dq, _ = _build_range(lo, hi, cent, order, bounds, meta, tasks[q, 0], tasks[q, 1], tasks[q, 2], tasks[q, 3],
                                base[q], max_leaf, max_depth, nbins, use_sah, cost_t, cost_i, 0, dummy)
        return dq

    workers = threads or min(numba.get_num_threads(), os.cpu_count() or 1)
    # largest subtrees first, so the pool stays balanced
    todo = list(np.argsort(-sizes))
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        depths = list(pool.map(one, todo))
    return bounds[:total], meta[:total], order, int(max(deepest, max(depths)))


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
