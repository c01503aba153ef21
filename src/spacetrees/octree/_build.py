"""Top-down octree build: a cube recursively split into eight equal sub-cubes.

A cell is split while it holds more than ``max_leaf_size`` triangles and lies above ``max_depth``.
Children receive the triangles that really overlap them: a bounding-box rejection, then the exact
separating-axis triangle/box test of Akenine-Möller (2001) on the child cube enlarged by a few ulps
of the scene scale, so that no triangle touching a cell is ever left out. Cells are never split when
splitting cannot separate anything (every non-empty child would receive all of the parent's
triangles, e.g. many copies of one triangle), and a global cap on the references written stops any
adversarial blow-up, so build time and memory stay bounded on every input.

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


@kernel
def child_center(c, h, bit):
    """Centre coordinate of a child on one axis: ``c - h/2`` (low side) or ``c + h/2`` (high side)."""
    q = 0.5 * h
    return c + q if bit else c - q


@kernel
def build(tris, tlo, thi, cube, max_leaf, max_depth, ref_cap, pad):
    """Build the octree over ``tris`` ((m, 9) float64) with boxes ``tlo, thi`` and root ``cube``.

    Parameters
    ----------
    cube : (4,) float64
        Root centre and half size.
    pad : float
        Absolute enlargement of every cell in the overlap tests.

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
    S = 7 * max_depth + 16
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
        leaf = n <= max_leaf or depth >= max_depth or n_refs >= ref_cap
        if not leaf:
            q = 0.5 * h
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
            for b in range(8):
                if counts[b] > 0:
                    nonempty += 1
                if counts[b] == n:
                    full += 1
            if nonempty >= 2 and full == nonempty:
                leaf = True  # splitting separates nothing
            else:
                first = n_nodes
                n_nodes += 8
                if n_nodes > cap:
                    cap = 2 * cap
                    grown = np.zeros((cap, 2), np.int32)
                    grown[:first] = nodes[:first]
                    nodes = grown
                nodes[node, 0] = first
                nodes[node, 1] = -1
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
