"""k-d tree builders: the O(N log N) SAH sweep of Wald & Havran, and spatial-median splits.

I. Wald and V. Havran, "On building fast kd-Trees for Ray Tracing, and on doing that in O(N log N)",
IEEE Symposium on Interactive Ray Tracing, 2006.

* Every triangle contributes, per axis, a *start* and an *end* event at the ends of its extent
  clipped to the node ("perfect splits": the extent is that of the triangle clipped to the node box
  by Sutherland-Hodgman, not of its bounding box), or one *planar* event when that extent is flat.
  Extents are rounded outward to float32, the precision of the stored planes, so every candidate
  plane strictly inside a node is stored exactly and the SAH is evaluated for the stored tree.
* The three per-axis event lists are sorted once, at the root, by ``(position, type)`` with
  ``end < planar < start``. A node sweeps its lists once (O(N)) evaluating the SAH
  ``lambda * (C_t + C_i * (A_L N_L + A_R N_R) / A)`` at every candidate plane, with planar triangles
  in the plane tried on the left and on the right (both are kept correct: a planar triangle in the
  split plane goes to the side that was cheaper, never to neither). ``lambda = empty_bonus`` when a
  side is empty (the empty-space bonus), 1 otherwise.
* Splitting classifies triangles as left-only / right-only / both from the events of the split axis;
  the children's lists are the parent's list filtered (order is kept, so they stay sorted) merged with
  freshly generated, sorted events of the few triangles that straddle the plane, re-clipped to each
  child. No list is re-sorted as a whole, hence O(N log N) overall.
* A node becomes a leaf when no split is cheaper than ``C_i * N``, at the depth bound, when it holds
  no triangle, or (safety net against adversarial input) when the references already written reach a
  cap. Cuts of empty space (one child without triangles) do not count against the depth bound, so
  deep narrow chains (a small object far inside a large enclosure) cost none of it; every node lies
  within ``max_depth`` separating splits, and within the traversal's stack bound, of the root.

The ``median`` method uses the same machinery with the plane at the middle of the node's longest axis,
until ``max_leaf_size`` triangles or the depth bound; a split that separates nothing becomes a leaf.
"""

from __future__ import annotations

import numpy as np
from numba import types
from numba.typed import List

from .._config import kernel
from .._kernels.triangles import prim_extent

END = 0
PLANAR = 1
START = 2
BOTH = 0
LEFT = 1
RIGHT = 2
_EPS = 2.0**-52


def initial_events(tlo, thi):
    """Sorted root events of each axis from the triangles' boxes ((m, 3) float64).

    Returns
    -------
    pos : (e,) float64
        Event positions, axis 0 first, then 1, then 2, each sorted by ``(pos, type)``.
    code : (e,) int64
        ``tri * 4 + type``.
    off : (4,) int64
        Axis ``a`` occupies ``[off[a], off[a+1])``.
    """
    m = len(tlo)
    tri = np.arange(m, dtype=np.int64)
    # round outward to float32 (the precision of the stored planes); exact for float32 storage
    lo32 = tlo.astype(np.float32)
    lo32 = np.where(lo32 > tlo, np.nextafter(lo32, np.float32(-np.inf)), lo32)
    hi32 = thi.astype(np.float32)
    hi32 = np.where(hi32 < thi, np.nextafter(hi32, np.float32(np.inf)), hi32)
    tlo = lo32.astype(np.float64)
    thi = hi32.astype(np.float64)
    def axis_events(a):
        flat = tlo[:, a] == thi[:, a]
        nf = ~flat
        p = np.concatenate([thi[nf, a], tlo[flat, a], tlo[nf, a]])
        ty = np.concatenate([np.full(nf.sum(), END), np.full(flat.sum(), PLANAR), np.full(nf.sum(), START)])
        tr = np.concatenate([tri[nf], tri[flat], tri[nf]])
        # generated in type order END, PLANAR, START: a stable sort by position gives (pos, type), ties in
        # triangle order (what a lexsort by (pos, type) gives, in one sort instead of two)
        order = np.argsort(p, kind="stable")
        return p[order], tr[order] * 4 + ty[order]

    if m > PARALLEL_MIN:  # numpy's sorts release the GIL: the three axes on a thread pool
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=3) as pool:
            parts = list(pool.map(axis_events, range(3)))
    else:
        parts = [axis_events(a) for a in range(3)]
    pos_parts = [q[0] for q in parts]
    code_parts = [q[1] for q in parts]
    off = [0]
    for q in pos_parts:
        off.append(off[-1] + len(q))
    return (np.ascontiguousarray(np.concatenate(pos_parts)), np.ascontiguousarray(np.concatenate(code_parts)),
            np.array(off, np.int64))


@kernel
def _area(dx, dy, dz):
    return 2.0 * (dx * dy + dy * dz + dz * dx)


@kernel
def down32(x):
    """Largest float32 value ``<= x`` (as float64): event positions, hence candidate planes, are
    float32 values, the precision of the stored planes."""
    q = np.float32(x)
    if np.float64(q) > x:
        q = np.nextafter(q, np.float32(-np.inf))
    return np.float64(q)


@kernel
def up32(x):
    """Smallest float32 value ``>= x`` (as float64)."""
    q = np.float32(x)
    if np.float64(q) < x:
        q = np.nextafter(q, np.float32(np.inf))
    return np.float64(q)


@kernel
def clip_extent(tris, j, box, poly, pad, out):
    """Bounds of triangle ``j`` clipped to ``box`` (Sutherland-Hodgman against its six planes).

    The bounds are padded by ``pad`` (absolute, a few ulps of the scene scale) and intersected with
    the box, so they are conservative; when clipping leaves nothing (the triangle only touches the box,
    after rounding) the triangle's bounding box intersected with the box is used.

    Parameters
    ----------
    tris : (m, 9) float
    j : int
    box : (6,) float64
        ``lo, hi``.
    poly : (2, 12, 3) float64
        Scratch.
    pad : float
    out : (6,) float64
        Written: ``lo, hi`` of the clipped extent.

    A sphere row is clipped conservatively: its padded box (:func:`prim_extent`) intersected with
    the box.
    """
    if tris[j, 6] != tris[j, 6]:
        for q in range(3):
            lo, hi = prim_extent(tris, j, q)
            out[q] = max(down32(lo), box[q])
            out[3 + q] = min(up32(hi), box[3 + q])
        return
    n = 3
    for v in range(3):
        for q in range(3):
            poly[0, v, q] = np.float64(tris[j, 3 * v + q])
    src = 0
    for plane in range(6):
        a = plane % 3
        bound = box[plane]
        dst = 1 - src
        mm = 0
        for v in range(n):
            w = v + 1
            if w == n:
                w = 0
            pv = poly[src, v, a]
            pw = poly[src, w, a]
            if plane < 3:
                inv_ = pv >= bound
                inw = pw >= bound
            else:
                inv_ = pv <= bound
                inw = pw <= bound
            if inv_:
                for q in range(3):
                    poly[dst, mm, q] = poly[src, v, q]
                mm += 1
            if inv_ != inw:
                s = (bound - pv) / (pw - pv)
                for q in range(3):
                    poly[dst, mm, q] = poly[src, v, q] + s * (poly[src, w, q] - poly[src, v, q])
                poly[dst, mm, a] = bound
                mm += 1
        n = mm
        src = dst
        if n == 0:
            break
    if n == 0:
        for q in range(3):
            lo = np.float64(min(tris[j, q], min(tris[j, 3 + q], tris[j, 6 + q])))
            hi = np.float64(max(tris[j, q], max(tris[j, 3 + q], tris[j, 6 + q])))
            out[q] = max(down32(lo), box[q])
            out[3 + q] = min(up32(hi), box[3 + q])
        return
    for q in range(3):
        lo = np.inf
        hi = -np.inf
        for v in range(n):
            x = poly[src, v, q]
            lo = min(lo, x)
            hi = max(hi, x)
        out[q] = max(down32(lo - pad), box[q])
        out[3 + q] = min(up32(hi + pad), box[3 + q])


@kernel
def _new_events(tris, both, nb, box, poly, pad, ext, a, pos, code, start):
    """Write sorted events on axis ``a`` of the ``both`` triangles clipped to ``box``; returns the end."""
    k = start
    # generate in type order END, PLANAR, START, then a stable sort by position gives (pos, type)
    for q in range(nb):
        if ext[q, a] != ext[q, 3 + a]:
            pos[k] = ext[q, 3 + a]
            code[k] = both[q] * 4 + END
            k += 1
    for q in range(nb):
        if ext[q, a] == ext[q, 3 + a]:
            pos[k] = ext[q, a]
            code[k] = both[q] * 4 + PLANAR
            k += 1
    for q in range(nb):
        if ext[q, a] != ext[q, 3 + a]:
            pos[k] = ext[q, a]
            code[k] = both[q] * 4 + START
            k += 1
    if k - start > 32:
        order = np.argsort(pos[start:k], kind="mergesort")
        sp = pos[start:k][order]
        sc = code[start:k][order]
        pos[start:k] = sp
        code[start:k] = sc
    else:  # the usual few straddling triangles: a stable insertion sort in place, no allocation
        for i in range(start + 1, k):
            p = pos[i]
            c = code[i]
            j = i - 1
            while j >= start and pos[j] > p:
                pos[j + 1] = pos[j]
                code[j + 1] = code[j]
                j -= 1
            pos[j + 1] = p
            code[j + 1] = c
    return k


@kernel
def _less(p1, c1, p2, c2):
    return p1 < p2 or (p1 == p2 and (c1 & 3) < (c2 & 3))


@kernel
def _child_lists(tris, pos, code, off, side, keep, both, nb, ext, cbox, poly, pad):
    """Sorted event lists of one child: the parent's events of triangles on that side only, merged
    with new events of the straddling triangles ``both`` clipped to the child box (extents ``ext``)."""
    total = 0
    for i in range(off[0], off[3]):
        if side[code[i] >> 2] == keep:
            total += 1
    for q in range(nb):
        for a in range(3):
            total += 1 if ext[q, a] == ext[q, 3 + a] else 2
    cpos = np.empty(total)
    ccode = np.empty(total, np.int64)
    coff = np.zeros(4, np.int64)
    tmp_pos = np.empty(2 * nb)
    tmp_code = np.empty(2 * nb, np.int64)
    k = 0
    for a in range(3):
        coff[a] = k
        ne = _new_events(tris, both, nb, cbox, poly, pad, ext, a, tmp_pos, tmp_code, 0)
        i = off[a]
        end = off[a + 1]
        r = 0
        while True:
            while i < end and side[code[i] >> 2] != keep:
                i += 1
            if i < end and (r >= ne or not _less(tmp_pos[r], tmp_code[r], pos[i], code[i])):
                cpos[k] = pos[i]
                ccode[k] = code[i]
                k += 1
                i += 1
            elif r < ne:
                cpos[k] = tmp_pos[r]
                ccode[k] = tmp_code[r]
                k += 1
                r += 1
            else:
                break
    coff[3] = k
    return cpos, ccode, coff


@kernel
def _build_nodes(tris, pos0, code0, off0, root, use_sah, max_depth, max_leaf, cost_t, cost_i, bonus, ref_cap, pad,
                 hard_depth, depth0, real0, task_size):
    """Build the k-d tree (``task_size == 0``) or subtree of a node over the events ``pos0, code0, off0`` in
    the box ``root`` (the root's: :func:`initial_events`), whose depths are ``depth0, real0``.

    With ``task_size > 0``, a node of at most that many triangle references is not built but handed
    back, as a leaf of no triangle for now, for :func:`build` to build concurrently: ``tasks`` rows
    ``(node, depth, real depth, box (6), event offsets (4))`` with its event lists in ``task_pos,
    task_code``. Returns ``(split, meta, leaf_ids, depth, task_pos, task_code, tasks)``, the first four as
    :func:`build` describes them.
    """
    n0 = 0
    for i in range(off0[0], off0[1]):
        if (code0[i] & 3) != END:
            n0 += 1
    cap = 2 * n0 + 16
    split = np.zeros(cap)
    meta = np.zeros((cap, 2), np.int32)
    rcap = 2 * n0 + 16
    leaf_ids = np.empty(rcap, np.int32)
    n_nodes = 1
    n_refs = 0
    deepest = 0
    side = np.zeros(tris.shape[0], np.int8)
    poly = np.empty((2, 12, 3))
    ext1 = np.empty(6)
    S = hard_depth + 4
    st_node = np.empty(S, np.int64)
    st_depth = np.empty(S, np.int64)
    st_real = np.empty(S, np.int64)
    st_box = np.empty((S, 6))
    st_off = np.empty((S, 4), np.int64)
    L_pos = List.empty_list(types.float64[::1])
    L_code = List.empty_list(types.int64[::1])
    st_node[0] = 0
    st_depth[0] = depth0
    st_real[0] = real0
    task_pos = List.empty_list(types.float64[::1])
    task_code = List.empty_list(types.int64[::1])
    tasks = np.empty((16, 13))
    n_tasks = 0
    st_box[0, :] = root
    st_off[0, :] = off0
    L_pos.append(pos0)
    L_code.append(code0)
    sp = 1
    box = np.empty(6)
    while sp > 0:
        sp -= 1
        node = st_node[sp]
        depth = st_depth[sp]
        real = st_real[sp]
        for q in range(6):
            box[q] = st_box[sp, q]
        off = st_off[sp].copy()
        pos = L_pos.pop()
        code = L_code.pop()
        if real > deepest:
            deepest = real
        n = 0
        for i in range(off[0], off[1]):
            if (code[i] & 3) != END:
                n += 1
        if task_size > 0 and 0 < n <= task_size and node > 0:
            if n_tasks == tasks.shape[0]:
                grown_t = np.empty((2 * n_tasks, 13))
                grown_t[:n_tasks] = tasks[:n_tasks]
                tasks = grown_t
            tasks[n_tasks, 0] = node
            tasks[n_tasks, 1] = depth
            tasks[n_tasks, 2] = real
            for q in range(6):
                tasks[n_tasks, 3 + q] = box[q]
            for q in range(4):
                tasks[n_tasks, 9 + q] = off[q]
            task_pos.append(pos)
            task_code.append(code)
            n_tasks += 1
            meta[node, 0] = -1
            meta[node, 1] = 0
            continue
        leaf = n == 0 or depth >= max_depth or real >= hard_depth or n_refs >= ref_cap
        best_k = -1
        best_p = 0.0
        best_left = True
        best_up = True
        if not leaf:
            dx = box[3] - box[0]
            dy = box[4] - box[1]
            dz = box[5] - box[2]
            area = _area(dx, dy, dz)
            if use_sah:
                best_cost = cost_i * n
                if area > 0.0:
                    inv_area = 1.0 / area
                    for k in range(3):
                        lo_k = box[k]
                        hi_k = box[3 + k]
                        if not hi_k > lo_k:
                            continue
                        if k == 0:
                            e1, e2 = dy, dz
                        elif k == 1:
                            e1, e2 = dx, dz
                        else:
                            e1, e2 = dx, dy
                        NL = 0
                        NR = n
                        i = off[k]
                        end = off[k + 1]
                        while i < end:
                            p = pos[i]
                            pe = 0
                            pp = 0
                            ps = 0
                            while i < end and pos[i] == p and (code[i] & 3) == END:
                                pe += 1
                                i += 1
                            while i < end and pos[i] == p and (code[i] & 3) == PLANAR:
                                pp += 1
                                i += 1
                            while i < end and pos[i] == p and (code[i] & 3) == START:
                                ps += 1
                                i += 1
                            NR -= pp + pe
                            if p > lo_k and p < hi_k:
                                wl = p - lo_k
                                wr = hi_k - p
                                pl = (2.0 * (wl * (e1 + e2) + e1 * e2)) * inv_area
                                pr = (2.0 * (wr * (e1 + e2) + e1 * e2)) * inv_area
                                # planar triangles on the left
                                nl = NL + pp
                                nr = NR
                                c = cost_t + cost_i * (pl * nl + pr * nr)
                                if nl == 0 or nr == 0:
                                    c *= bonus
                                if c < best_cost:
                                    best_cost = c
                                    best_k = k
                                    best_p = p
                                    best_left = True
                                    best_up = pe >= ps
                                if pp > 0:
                                    nl = NL
                                    nr = NR + pp
                                    c = cost_t + cost_i * (pl * nl + pr * nr)
                                    if nl == 0 or nr == 0:
                                        c *= bonus
                                    if c < best_cost:
                                        best_cost = c
                                        best_k = k
                                        best_p = p
                                        best_left = False
                                        best_up = pe >= ps
                            NL += ps + pp
            elif n > max_leaf:
                k = 0
                if dy > dx and dy >= dz:
                    k = 1
                elif dz > dx and dz > dy:
                    k = 2
                if box[3 + k] > box[k]:
                    p = 0.5 * (box[k] + box[3 + k])
                    if p > box[k] and p < box[3 + k]:
                        best_k = k
                        best_p = p
            leaf = best_k < 0
            if not leaf:
                # nodes store the plane in float32: move it to the adjacent float32 on the side that
                # keeps the chosen event's triangles on their side (up past triangles ending there,
                # down past triangles starting there); any plane is exact, the classification below
                # uses the stored one
                p32 = np.float32(best_p)
                if best_up and np.float64(p32) < best_p:
                    p32 = np.nextafter(p32, np.float32(np.inf))
                elif not best_up and np.float64(p32) > best_p:
                    p32 = np.nextafter(p32, np.float32(-np.inf))
                best_p = np.float64(p32)
                leaf = not (best_p > box[best_k] and best_p < box[3 + best_k])
        nl = 0
        nr = 0
        if not leaf:
            for i in range(off[0], off[1]):
                if (code[i] & 3) != END:
                    side[code[i] >> 2] = BOTH
            for i in range(off[best_k], off[best_k + 1]):
                ty = code[i] & 3
                t = code[i] >> 2
                p = pos[i]
                if ty == END:
                    if p <= best_p:
                        side[t] = LEFT
                elif ty == START:
                    if p >= best_p:
                        side[t] = RIGHT
                else:
                    if p < best_p or (p == best_p and best_left):
                        side[t] = LEFT
                    else:
                        side[t] = RIGHT
            for i in range(off[0], off[1]):
                if (code[i] & 3) != END:
                    s = side[code[i] >> 2]
                    if s != RIGHT:
                        nl += 1
                    if s != LEFT:
                        nr += 1
            if nl == n and nr == n:
                leaf = True  # separates nothing
        if leaf:
            meta[node, 0] = -1 - n
            meta[node, 1] = n_refs
            if n_refs + n > rcap:
                rcap = max(2 * rcap, n_refs + n)
                grown = np.empty(rcap, np.int32)
                grown[:n_refs] = leaf_ids[:n_refs]
                leaf_ids = grown
            for i in range(off[0], off[1]):
                if (code[i] & 3) != END:
                    leaf_ids[n_refs] = code[i] >> 2
                    n_refs += 1
            continue
        # ---- interior node: children boxes, straddling triangles re-clipped
        left = n_nodes
        n_nodes += 2
        if n_nodes > cap:
            cap = 2 * cap
            s2 = np.zeros(cap)
            m2 = np.zeros((cap, 2), np.int32)
            s2[:left] = split[:left]
            m2[:left] = meta[:left]
            split = s2
            meta = m2
        split[node] = best_p
        meta[node, 0] = best_k
        meta[node, 1] = left
        lbox = box.copy()
        lbox[3 + best_k] = best_p
        rbox = box.copy()
        rbox[best_k] = best_p
        nb = 0
        for i in range(off[0], off[1]):
            if (code[i] & 3) != END and side[code[i] >> 2] == BOTH:
                nb += 1
        both = np.empty(nb, np.int64)
        q = 0
        for i in range(off[0], off[1]):
            if (code[i] & 3) != END and side[code[i] >> 2] == BOTH:
                both[q] = code[i] >> 2
                q += 1
        extL = np.empty((nb, 6))
        extR = np.empty((nb, 6))
        for q in range(nb):
            clip_extent(tris, both[q], lbox, poly, pad, ext1)
            extL[q, :] = ext1
            clip_extent(tris, both[q], rbox, poly, pad, ext1)
            extR[q, :] = ext1
        posR, codeR, offR = _child_lists(tris, pos, code, off, side, RIGHT, both, nb, extR, rbox, poly, pad)
        posL, codeL, offL = _child_lists(tris, pos, code, off, side, LEFT, both, nb, extL, lbox, poly, pad)
        # push right then left: the left child is popped (laid out) first
        counted = depth if (nl == 0 or nr == 0) else depth + 1  # empty cuts are free
        st_node[sp] = left + 1
        st_depth[sp] = counted
        st_real[sp] = real + 1
        st_box[sp, :] = rbox
        st_off[sp, :] = offR
        L_pos.append(posR)
        L_code.append(codeR)
        sp += 1
        st_node[sp] = left
        st_depth[sp] = counted
        st_real[sp] = real + 1
        st_box[sp, :] = lbox
        st_off[sp, :] = offL
        L_pos.append(posL)
        L_code.append(codeL)
        sp += 1
    return split[:n_nodes], meta[:n_nodes], leaf_ids[:n_refs], deepest, task_pos, task_code, tasks[:n_tasks]


#: Builds over more than this many triangles run in parallel (:func:`build`; tests lower it).
PARALLEL_MIN = 4096
#: A parallel build hands subtrees of at most ``1 / TOP_TASKS`` of the triangle references to the pool.
TOP_TASKS = 16


def build(tris, pos0, code0, off0, root, use_sah, max_depth, max_leaf, cost_t, cost_i, bonus, ref_cap, pad,
          hard_depth, threads=None):
    """Build a k-d tree over ``tris`` ((m, 9)) from the root events (:func:`initial_events`).

    Over more than :data:`PARALLEL_MIN` triangles the top of the tree is built first, depth first, down to
    the nodes of at most ``1 /`` :data:`TOP_TASKS` of the references (:func:`_build_nodes`); those
    subtrees are then built concurrently (compiled, GIL-free calls on a thread pool, largest first) and
    spliced in. Every node is decided from its own events alone, so the tree is the one the serial build
    makes (node numbering and leaf order aside), whatever the number of threads; only the safety-net
    cap ``ref_cap`` on references is shared out between the subtrees in proportion to their size.

    ``max_depth`` bounds the splits that separate triangles; a cut of empty space (a child with no
    triangle) does not count against it, so a small object deep inside a large empty node costs no
    depth budget (at most ``hard_depth`` levels in all: the traversal stack).

    Returns
    -------
    split : (k,) float64
        Plane position of each interior node.
    meta : (k, 2) int32
        Interior node: ``(axis, left)`` with the right child at ``left + 1``. Leaf:
        ``(-1 - count, first)``, listing ``leaf_ids[first:first+count]``.
    leaf_ids : (r,) int32
        Triangle rows referenced by the leaves.
    depth : int
        Depth of the deepest node (root = 0), empty cuts included.
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    import numba

    m = tris.shape[0]
    fixed = (use_sah, max_depth, max_leaf, cost_t, cost_i, bonus)
    if m <= PARALLEL_MIN:
        return _build_nodes(tris, pos0, code0, off0, root, *fixed, ref_cap, pad, hard_depth, 0, 0, 0)[:4]
    n_root = int(off0[1] - off0[0])  # events on axis 0: about one per reference (planar: one, else two)
    split, meta, leaf_ids, deepest, t_pos, t_code, tasks = _build_nodes(
        tris, pos0, code0, off0, root, *fixed, ref_cap, pad, hard_depth, 0, 0, max(1, m // TOP_TASKS))
    nt = len(tasks)
    if nt == 0:
        return split, meta, leaf_ids, deepest
    sizes = np.array([len(t_pos[q]) for q in range(nt)])
    left_cap = max(ref_cap - len(leaf_ids), 0)

    def one(q):
        off = tasks[q, 9:13].astype(np.int64)
        cap_q = int(left_cap * (off[1] - off[0]) // max(n_root, 1)) + (1 << 16)
        return _build_nodes(tris, t_pos[q], t_code[q], off - off[0], tasks[q, 3:9].copy(), *fixed, cap_q, pad,
                            hard_depth, int(tasks[q, 1]), int(tasks[q, 2]), 0)[:4]

    workers = max(1, threads or min(numba.get_num_threads(), os.cpu_count() or 1))
    todo = [int(q) for q in np.argsort(-sizes, kind="stable")]  # largest first: the pool stays balanced
    if workers > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            done = dict(zip(todo, pool.map(one, todo)))
    else:
        done = {q: one(q) for q in todo}
    # splice: task q's root takes its placeholder's slot, its other nodes and references are appended
    n_nodes = len(meta) + sum(len(done[q][1]) - 1 for q in range(nt))
    n_refs = len(leaf_ids) + sum(len(done[q][2]) for q in range(nt))
    all_split = np.empty(n_nodes)
    all_meta = np.empty((n_nodes, 2), np.int32)
    all_ids = np.empty(n_refs, np.int32)
    k, r = len(meta), len(leaf_ids)
    all_split[:k] = split
    all_meta[:k] = meta
    all_ids[:r] = leaf_ids
    for q in range(nt):
        s_q, m_q, ids_q, d_q = done[q]
        deepest = max(deepest, d_q)
        m_q = m_q.astype(np.int64)
        inner = m_q[:, 0] >= 0
        # local node j > 0 goes to k + j - 1; leaves' first reference moves by r
        m_q[:, 1] = np.where(inner, m_q[:, 1] + k - 1, m_q[:, 1] + r)
        node = int(tasks[q, 0])
        all_split[node] = s_q[0]
        all_meta[node] = m_q[0]
        all_split[k:k + len(m_q) - 1] = s_q[1:]
        all_meta[k:k + len(m_q) - 1] = m_q[1:]
        all_ids[r:r + len(ids_q)] = ids_q
        k += len(m_q) - 1
        r += len(ids_q)
    return all_split, all_meta, all_ids, deepest


@kernel
def treelet_order(meta, levels):
    """New index of every node of the builder's tree (children pair ``meta[k, 1]``, ``meta[k, 1] + 1``),
    siblings kept side by side, in cache-line treelets.

    The root goes to index 0 and a padding record to index 1, so every sibling pair starts at an even
    index (16-byte aligned: a pair never straddles a cache line). Below a treelet root, the sibling pairs
    of the next ``levels`` levels are laid out breadth-first in one contiguous run (``levels = 3``: up to
    14 records, 112 bytes), so a descent through them touches one or two adjacent cache lines instead
    of up to one line per level; the interior nodes of the treelet's last level root the next
    treelets, laid out depth-first (subtree clustering, the idea of van Emde Boas and other
    cache-oblivious tree layouts, at a fixed cache-line size).

    Returns
    -------
    new : (k,) int64
        New index of every builder node.
    size : int
        Number of records, padding included.
    """
    k = meta.shape[0]
    new = np.full(k, -1, np.int64)
    new[0] = 0
    cnt = 2
    stack = np.empty(k + 1, np.int64)
    stack[0] = 0
    sp = 1
    cur = np.empty(k + 1, np.int64)
    nxt = np.empty(k + 1, np.int64)
    while sp > 0:
        sp -= 1
        cur[0] = stack[sp]
        nc = 1
        for lev in range(levels):
            nn = 0
            for q in range(nc):
                x = cur[q]
                if meta[x, 0] >= 0:
                    c = meta[x, 1]
                    new[c] = cnt
                    new[c + 1] = cnt + 1
                    cnt += 2
                    nxt[nn] = c
                    nxt[nn + 1] = c + 1
                    nn += 2
            for q in range(nn):
                cur[q] = nxt[q]
            nc = nn
            if nc == 0:
                break
        # the last level's interior nodes root the next treelets (first one popped first)
        for q in range(nc - 1, -1, -1):
            if meta[cur[q], 0] >= 0:
                stack[sp] = cur[q]
                sp += 1
    return new, cnt


@kernel
def node_depths(meta):
    """Longest path from the root to every node of a packed tree: interior ``k`` has children ``meta[k, 1]``
    and ``meta[k, 1] + 1``, both after ``k`` (checked by the caller)."""
    depth = np.zeros(meta.shape[0], np.int64)
    for k in range(meta.shape[0]):
        if meta[k, 0] >= 0:
            d = depth[k] + 1
            c = meta[k, 1]
            if depth[c] < d:
                depth[c] = d
            if depth[c + 1] < d:
                depth[c + 1] = d
    return depth
