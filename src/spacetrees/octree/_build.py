"""Top-down octree build: a cube recursively split into eight equal sub-cubes, terminated by content.

A cell is split while it holds more than ``max_leaf_size`` triangles, the split pays by the cost
estimate of the lecture's ``n*B + m*I`` in the form of the surface area heuristic (a child cube has a
quarter of its parent's surface, so a ray that meets the parent meets a child with probability 1/4:
the split pays while ``SPLIT_COST + sum(child counts) / 4 < n``, in units of one triangle test), and
its children stay larger than :data:`MIN_CELL_ULPS` ulps of the scene's scale (the float64 limit: no
fixed depth; ``max_depth`` is only an optional cap). Children receive the triangles that really
overlap them: a bounding-box rejection, then the exact separating-axis triangle/box test of
Akenine-Möller (2001) on the child cube enlarged by a few ulps of the scene scale, so that no triangle
touching a cell is ever left out. Cells are never split when splitting cannot separate anything (every
non-empty child would receive all of the parent's triangles, e.g. many copies of one triangle), and a
global cap on the references written (the memory budget) stops any adversarial blow-up, so build time
and memory stay bounded on every input.

Narrow chains: when the bounds of a cell's triangles lie inside one child (farther than the overlap
pad from the mid-planes), that child gets them all without a test and its seven siblings are empty
leaves, so a small object deep inside a large cell costs O(depth) to reach, not O(depth * n) tests.
:func:`chains` then finds every such chain (cells with one non-empty child and seven empty leaves) and
records a jump from its head to the first cell below it that splits, which the traversal takes with
one box test (Havran's "skipping" of empty space; the cells of the chain stay in ``nodes``).

Child ``b`` of a cell with centre ``c`` and half size ``h`` has bits ``b = bx + 2 by + 4 bz`` (bit set:
the high side of that axis) and centre ``c +- h/2`` computed by :func:`child_center`, the same
arithmetic as the traversal's, so the planes the traversal splits at are the build's planes exactly.
"""

from __future__ import annotations

import numpy as np
from numba import types
from numba.typed import List

from .._config import kernel
from .._kernels.triangles import tri_box_overlap

#: Cost of a split in units of one triangle test (the ~2 child cells a ray visits, ~0.5 each).
SPLIT_COST = 1.0
#: Children are never smaller than this many ulps (of the scene's scale) in half size.
MIN_CELL_ULPS = 256.0
#: Depth that no tree reaches (cells would be below :data:`MIN_CELL_ULPS`): half sizes halve from at
#: most the scale down to ``MIN_CELL_ULPS * eps * scale``, 2**-44 of it.
DEPTH_LIMIT = 48


@kernel
def child_center(c, h, bit):
    """Centre coordinate of a child on one axis: ``c - h/2`` (low side) or ``c + h/2`` (high side)."""
    q = 0.5 * h
    return c + q if bit else c - q


@kernel
def child_cube(cx, cy, cz, h, b):
    """Centre and half size of child ``b`` (bits ``bx + 2 by + 4 bz``) of the cell ``cx, cy, cz, h``."""
    return (child_center(cx, h, b & 1), child_center(cy, h, (b >> 1) & 1), child_center(cz, h, (b >> 2) & 1),
            0.5 * h)


@kernel
def _children(nodes, node, first, cap):
    """Make ``node`` interior with its eight children at ``first`` (growing ``nodes``, capacity ``cap``)."""
    if first + 8 > cap:
        cap = 2 * cap
        grown = np.zeros((cap, 2), np.int32)
        grown[:first] = nodes[:first]
        nodes = grown
    nodes[node, 0] = first
    nodes[node, 1] = -1
    return nodes, cap


@kernel
def build(tris, tlo, thi, cube, max_leaf, max_depth, ref_cap, pad, min_half):
    """Build the octree over ``tris`` ((m, 9) float64) with boxes ``tlo, thi`` and root ``cube``.

    Parameters
    ----------
    cube : (4,) float64
        Root centre and half size.
    pad : float
        Absolute enlargement of every cell in the overlap tests.
    min_half : float
        Smallest half size of a child (the float64 limit, :data:`MIN_CELL_ULPS` ulps of the scale).

    Returns
    -------
    nodes : (k, 2) int32
        Interior: ``(first_child, -1)`` with the eight children at ``first_child + bits``.
        Leaf: ``(first, count)`` listing ``leaf_ids[first:first+count]``.
    leaf_ids : (r,) int32
    depth : int
    """
    m = tris.shape[0]
    cap = 8 * (m // 4) + 64
    nodes = np.zeros((cap, 2), np.int32)
    rcap = 2 * m + 16
    leaf_ids = np.empty(rcap, np.int32)
    n_nodes = 1
    n_refs = 0
    deepest = 0
    S = 7 * DEPTH_LIMIT + 16
    st_node = np.empty(S, np.int64)
    st_depth = np.empty(S, np.int64)
    st_c = np.empty((S, 4))
    L_ids = List.empty_list(types.int32[::1])
    st_node[0] = 0
    st_depth[0] = 0
    st_c[0, :] = cube
    L_ids.append(np.arange(m).astype(np.int32))
    sp = 1
    counts = np.zeros(8, np.int64)
    while sp > 0:
        sp -= 1
        node = st_node[sp]
        depth = st_depth[sp]
        cx = st_c[sp, 0]
        cy = st_c[sp, 1]
        cz = st_c[sp, 2]
        h = st_c[sp, 3]
        ids = L_ids.pop()
        n = ids.shape[0]
        if depth > deepest:
            deepest = depth
        q = 0.5 * h
        leaf = n <= max_leaf or depth >= max_depth or n_refs >= ref_cap or q < min_half
        chain = -1  # the one child that holds everything (bounds inside it, clear of the pad)
        if not leaf:
            chain = _inside_child(ids, tlo, thi, cx, cy, cz, pad)
        if chain >= 0:
            first = n_nodes
            n_nodes += 8
            nodes, cap = _children(nodes, node, first, cap)
            for b in range(8):
                if b != chain:
                    nodes[first + b, 0] = n_refs
                    nodes[first + b, 1] = 0
            if depth + 1 > deepest:
                deepest = depth + 1
            st_node[sp] = first + chain
            st_depth[sp] = depth + 1
            st_c[sp, 0] = child_center(cx, h, chain & 1)
            st_c[sp, 1] = child_center(cy, h, (chain >> 1) & 1)
            st_c[sp, 2] = child_center(cz, h, (chain >> 2) & 1)
            st_c[sp, 3] = q
            L_ids.append(ids)
            sp += 1
            continue
        if not leaf:
            hh = q + pad
            member = np.zeros((8, n), np.bool_)
            for b in range(8):
                counts[b] = 0
                ccx = child_center(cx, h, b & 1)
                ccy = child_center(cy, h, (b >> 1) & 1)
                ccz = child_center(cz, h, (b >> 2) & 1)
                for s in range(n):
                    j = ids[s]
                    if (tlo[j, 0] > ccx + hh or thi[j, 0] < ccx - hh or tlo[j, 1] > ccy + hh
                            or thi[j, 1] < ccy - hh or tlo[j, 2] > ccz + hh or thi[j, 2] < ccz - hh):
                        continue
                    if tri_box_overlap(tris, j, ccx, ccy, ccz, hh, hh, hh):
                        member[b, s] = True
                        counts[b] += 1
            nonempty = 0
            full = 0
            total = 0
            for b in range(8):
                if counts[b] > 0:
                    nonempty += 1
                if counts[b] == n:
                    full += 1
                total += counts[b]
            if nonempty >= 2 and full == nonempty:
                leaf = True  # splitting separates nothing
            elif SPLIT_COST + 0.25 * total >= n:
                leaf = True  # the split does not pay (surface area estimate)
            else:
                first = n_nodes
                n_nodes += 8
                nodes, cap = _children(nodes, node, first, cap)
                # push children in reverse so child 0 is popped (laid out) first
                for b in range(7, -1, -1):
                    sub = np.empty(counts[b], np.int32)
                    k = 0
                    for s in range(n):
                        if member[b, s]:
                            sub[k] = ids[s]
                            k += 1
                    st_node[sp] = first + b
                    st_depth[sp] = depth + 1
                    st_c[sp, 0] = child_center(cx, h, b & 1)
                    st_c[sp, 1] = child_center(cy, h, (b >> 1) & 1)
                    st_c[sp, 2] = child_center(cz, h, (b >> 2) & 1)
                    st_c[sp, 3] = q
                    L_ids.append(sub)
                    sp += 1
        if leaf:
            nodes[node, 0] = n_refs
            nodes[node, 1] = n
            if n_refs + n > rcap:
                rcap = max(2 * rcap, n_refs + n)
                grown_r = np.empty(rcap, np.int32)
                grown_r[:n_refs] = leaf_ids[:n_refs]
                leaf_ids = grown_r
            for s in range(n):
                leaf_ids[n_refs + s] = ids[s]
            n_refs += n
    return nodes[:n_nodes], leaf_ids[:n_refs], deepest


@kernel
def node_depths(nodes):
    """Depth of every node (children ``nodes[k, 0] + b`` come after node ``k``)."""
    depth = np.zeros(nodes.shape[0], np.int64)
    for k in range(nodes.shape[0]):
        if nodes[k, 1] < 0:
            for b in range(8):
                depth[nodes[k, 0] + b] = depth[k] + 1
    return depth


@kernel
def _inside_child(ids, tlo, thi, cx, cy, cz, pad):
    """The child (bits) whose cube holds the bounds of all triangles ``ids`` farther than ``pad`` from
    every mid-plane, or -1: then no triangle overlaps (even the padded) other children."""
    x0 = np.inf
    y0 = np.inf
    z0 = np.inf
    x1 = -np.inf
    y1 = -np.inf
    z1 = -np.inf
    for s in range(ids.shape[0]):
        j = ids[s]
        x0 = min(x0, tlo[j, 0])
        y0 = min(y0, tlo[j, 1])
        z0 = min(z0, tlo[j, 2])
        x1 = max(x1, thi[j, 0])
        y1 = max(y1, thi[j, 1])
        z1 = max(z1, thi[j, 2])
    bits = 0
    for a in range(3):
        lo = x0 if a == 0 else (y0 if a == 1 else z0)
        hi = x1 if a == 0 else (y1 if a == 1 else z1)
        c = cx if a == 0 else (cy if a == 1 else cz)
        if lo > c + pad:
            bits |= 1 << a
        elif not hi < c - pad:
            return -1
    return bits


@kernel
def chains(nodes, cube):
    """Jumps over the narrow chains of an octree.

    A chain cell is an interior cell with exactly one non-empty child (interior, or a leaf listing
    triangles) and seven empty leaves. For the first cell of every chain reached from the root, the
    jump leads to the first cell below it that is not a chain cell.

    Returns
    -------
    jump : (k,) int32
        Row of ``jumps`` for a chain's first cell, else -1.
    jumps : (j, 5) float64
        Target node, then the target cell's centre ``x, y, z`` and half size (the arithmetic of
        :func:`child_center`, exactly as the walk would have computed them).
    """
    k = nodes.shape[0]
    jump = np.full(k, -1, np.int32)
    rows = np.empty((max(k // 8, 1), 5))
    n_rows = 0
    if k == 0:
        return jump, rows[:0]
    st = np.empty((8 * DEPTH_LIMIT + 16, 5))
    st[0, 0] = 0
    st[0, 1:] = cube
    sp = 1
    while sp > 0:
        sp -= 1
        node = int(st[sp, 0])
        cx = st[sp, 1]
        cy = st[sp, 2]
        cz = st[sp, 3]
        h = st[sp, 4]
        if nodes[node, 1] >= 0:
            continue
        head = node
        moved = False
        while True:
            b = _only_child(nodes, node)
            if b < 0:
                break
            node = nodes[node, 0] + b
            cx, cy, cz, h = child_cube(cx, cy, cz, h, b)
            moved = True
            if nodes[node, 1] >= 0:
                break
        if moved:
            jump[head] = n_rows
            rows[n_rows, 0] = node
            rows[n_rows, 1] = cx
            rows[n_rows, 2] = cy
            rows[n_rows, 3] = cz
            rows[n_rows, 4] = h
            n_rows += 1
        if nodes[node, 1] < 0:
            first = nodes[node, 0]
            for b in range(8):
                st[sp, 0] = first + b
                st[sp, 1] = child_center(cx, h, b & 1)
                st[sp, 2] = child_center(cy, h, (b >> 1) & 1)
                st[sp, 3] = child_center(cz, h, (b >> 2) & 1)
                st[sp, 4] = 0.5 * h
                sp += 1
    return jump, rows[:n_rows].copy()


@kernel
def _only_child(nodes, node):
    """Bits of the one non-empty child of interior ``node`` when its seven others are empty leaves, else -1."""
    first = nodes[node, 0]
    only = -1
    for b in range(8):
        c = first + b
        if nodes[c, 1] < 0 or nodes[c, 1] > 0:
            if only >= 0:
                return -1
            only = b
    return only
