"""Compiled kernels of the 2-D quadtree: the bucket (PR) build over items with boxes (points are
boxes of zero size, segments are clipped exactly against each cell), nearest-point and box queries.

Finkel and Bentley, "Quad trees: a data structure for retrieval on composite keys", Acta Informatica
4(1), 1974; the bucket/PR variant and segment storage as in Samet, "The Design and Analysis of Spatial
Data Structures", 1990 (the PMR quadtree's rule: a cell splits once it holds more than the bucket size).
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel


@inline_kernel
def _overlaps(items, k, x0, y0, x1, y1):
    """Does item ``k`` (a point when ``items[k, 0:2] == items[k, 2:4]``, else the segment between them)
    meet the closed square ``[x0, x1] x [y0, y1]``? Segments are clipped exactly (Liang and Barsky,
    "A new concept and method for line clipping", ACM TOG 3(1), 1984)."""
    ax, ay, bx, by = items[k, 0], items[k, 1], items[k, 2], items[k, 3]
    t0, t1 = 0.0, 1.0
    dx, dy = bx - ax, by - ay
    for axis in range(2):
        o = ax if axis == 0 else ay
        d = dx if axis == 0 else dy
        lo = x0 if axis == 0 else y0
        hi = x1 if axis == 0 else y1
        if d == 0.0:
            if o < lo or o > hi:
                return False
        else:
            ta = (lo - o) / d
            tb = (hi - o) / d
            if ta > tb:
                ta, tb = tb, ta
            t0 = max(t0, ta)
            t1 = min(t1, tb)
            if t0 > t1:
                return False
    return True


@kernel
def build(items, square, leaf_size, max_depth, ref_cap):
    """Build the quadtree over ``items``.

    Parameters
    ----------
    items : (n, 4) float64
        ``ax, ay, bx, by`` per item (a point has ``a == b``).
    square : (3,) float64
        Root square ``cx, cy, half``.
    leaf_size : int
        A cell with more items than this is split (unless at ``max_depth``).
    max_depth : int
    ref_cap : int
        Capacity of the reference buffer.

    Returns
    -------
    nodes : (k, 2) int32
        Interior: ``(first_child, -1)``, children ``first_child + b``, ``b = bx + 2 by`` (bit set =
        high half). Leaf: ``(first, count)`` into ``refs``.
    refs : (r,) int32
        Item ids listed by the leaves.
    depth : int
        Deepest level reached; ``-1`` when ``ref_cap`` was too small (build again with more).
    """
    n = items.shape[0]
    cap_nodes = 4 * (n + 1) * (max_depth + 1) + 1
    nodes = np.zeros((min(cap_nodes, 4 * ref_cap + 1), 2), np.int32)
    scratch = np.empty(ref_cap, np.int32)  # the item lists of the cells still to process
    out = np.empty(ref_cap, np.int32)
    for k in range(n):
        scratch[k] = k
    # stack: node, list start/end in scratch, square, depth
    s_node = np.empty(4 * (max_depth + 2), np.int64)
    s_a = np.empty(4 * (max_depth + 2), np.int64)
    s_b = np.empty(4 * (max_depth + 2), np.int64)
    s_sq = np.empty((4 * (max_depth + 2), 3))
    s_d = np.empty(4 * (max_depth + 2), np.int64)
    s_node[0] = 0
    s_a[0] = 0
    s_b[0] = n
    s_sq[0, 0] = square[0]
    s_sq[0, 1] = square[1]
    s_sq[0, 2] = square[2]
    s_d[0] = 0
    sp = 1
    n_nodes = 1
    top = n  # end of the used part of scratch
    n_out = 0
    deepest = 0
    while sp > 0:
        sp -= 1
        node, a, b, d = s_node[sp], s_a[sp], s_b[sp], s_d[sp]
        cx, cy, h = s_sq[sp, 0], s_sq[sp, 1], s_sq[sp, 2]
        deepest = max(deepest, d)
        if b - a <= leaf_size or d >= max_depth or n_nodes + 4 > nodes.shape[0]:
            if n_out + (b - a) > ref_cap:
                return nodes[:0], out[:0], -1
            nodes[node, 0] = n_out
            nodes[node, 1] = b - a
            for r in range(a, b):
                out[n_out] = scratch[r]
                n_out += 1
            top = a if b == top else top  # the last list pushed is freed when consumed
            continue
        first = n_nodes
        n_nodes += 4
        nodes[node, 0] = first
        nodes[node, 1] = -1
        q = 0.5 * h
        start = top
        for c in range(4):
            x = cx + (q if c & 1 else -q)
            y = cy + (q if c & 2 else -q)
            c0 = top
            for r in range(a, b):
                k = scratch[r]
                if _overlaps(items, k, x - q, y - q, x + q, y + q):
                    if top >= ref_cap:
                        return nodes[:0], out[:0], -1
                    scratch[top] = k
                    top += 1
            s_node[sp] = first + c
            s_a[sp] = c0
            s_b[sp] = top
            s_sq[sp, 0] = x
            s_sq[sp, 1] = y
            s_sq[sp, 2] = q
            s_d[sp] = d + 1
            sp += 1
        if b == start:  # the parent's list sat at the end of scratch: move the children's down over it
            shift = b - a
            for r in range(start, top):
                scratch[r - shift] = scratch[r]
            for t in range(sp - 4, sp):
                s_a[t] -= shift
                s_b[t] -= shift
            top -= shift
    return nodes[:n_nodes].copy(), out[:n_out].copy(), deepest


@inline_kernel
def _push(s_node, s_sq, sp, node, cx, cy, h):
    """Push ``node`` with its square ``cx, cy, h`` on the walk's stack; returns the new height."""
    s_node[sp] = node
    s_sq[sp, 0] = cx
    s_sq[sp, 1] = cy
    s_sq[sp, 2] = h
    return sp + 1


@inline_kernel
def _pop(s_node, s_sq, sp):
    """Pop the walk's stack: the new height, the node and its square ``cx, cy, h``."""
    sp -= 1
    return sp, s_node[sp], s_sq[sp, 0], s_sq[sp, 1], s_sq[sp, 2]


@inline_kernel
def _box_dist2(px, py, cx, cy, h):
    dx = max(abs(px - cx) - h, 0.0)
    dy = max(abs(py - cy) - h, 0.0)
    return dx * dx + dy * dy


@kernel
def nearest(items, square, nodes, refs, queries, out_d, out_i, counters):
    """Nearest point item of each query (Euclidean), nearer child first, cells pruned by distance.

    ``out_d`` gets the distance, ``out_i`` the item id (the smaller id among equals); ``counters`` (q,
    2) int64: cells visited and distance computations per query.
    """
    depth_cap = 4 * 64 + 4
    s_node = np.empty(depth_cap, np.int64)
    s_sq = np.empty((depth_cap, 3))
    for i in range(queries.shape[0]):
        px, py = queries[i, 0], queries[i, 1]
        best = np.inf
        besti = -1
        visits = 0
        tests = 0
        sp = 0
        if nodes.shape[0] > 0:
            sp = _push(s_node, s_sq, 0, 0, square[0], square[1], square[2])
        while sp > 0:
            sp, node, cx, cy, h = _pop(s_node, s_sq, sp)
            if _box_dist2(px, py, cx, cy, h) > best:
                continue
            visits += 1
            a, b = nodes[node, 0], nodes[node, 1]
            if b >= 0:
                for r in range(a, a + b):
                    k = refs[r]
                    dx = items[k, 0] - px
                    dy = items[k, 1] - py
                    d2 = dx * dx + dy * dy
                    tests += 1
                    if d2 < best or (d2 == best and k < besti):
                        best = d2
                        besti = k
                continue
            q = 0.5 * h
            # push the far children first so that the child holding the query is popped first
            near = (1 if px >= cx else 0) + (2 if py >= cy else 0)
            if sp + 4 > depth_cap:
                continue
            for j in range(4):
                # far children first: the diagonal one, then the two beside, then the near one
                c = near ^ (3 if j == 0 else (1 if j == 1 else (2 if j == 2 else 0)))
                sp = _push(s_node, s_sq, sp, a + c, cx + (q if c & 1 else -q), cy + (q if c & 2 else -q), q)
        out_d[i] = np.sqrt(best)
        out_i[i] = besti
        if counters.shape[0]:
            counters[i, 0] = visits
            counters[i, 1] = tests


@kernel
def in_box(items, square, nodes, refs, x0, y0, x1, y1, mark):
    """``mark[k] = True`` for every item meeting the closed box ``[x0, x1] x [y0, y1]``; returns the
    cells visited."""
    if nodes.shape[0] == 0:
        return 0
    s_node = np.empty(4 * 64 + 4, np.int64)
    s_sq = np.empty((4 * 64 + 4, 3))
    sp = _push(s_node, s_sq, 0, 0, square[0], square[1], square[2])
    visits = 0
    while sp > 0:
        sp, node, cx, cy, h = _pop(s_node, s_sq, sp)
        if cx + h < x0 or cx - h > x1 or cy + h < y0 or cy - h > y1:
            continue
        visits += 1
        a, b = nodes[node, 0], nodes[node, 1]
        if b >= 0:
            for r in range(a, a + b):
                k = refs[r]
                if not mark[k] and _overlaps(items, k, x0, y0, x1, y1):
                    mark[k] = True
            continue
        q = 0.5 * h
        for c in range(4):
            sp = _push(s_node, s_sq, sp, a + c, cx + (q if c & 1 else -q), cy + (q if c & 2 else -q), q)
    return visits
