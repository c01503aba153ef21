"""Simultaneous descent of two volume trees (collision, self-collision, distance, batched poses).

Both trees are BVHs with fitted volumes (:class:`spacetrees.bvh._volumes.VolumeLayout`): volume ids,
``vrefs`` ``(index, count)`` (leaf of ``tris[index:index+count]``, or children ``4 index + s``),
spheres and oriented boxes. ``b`` is placed in ``a``'s frame by ``R, t``. A pair of volumes is
pruned by its bounding spheres (when it is pushed), then (``use_obb``) by the 15-axis separating axis
test (when it is popped); the larger volume (by sphere radius) of a surviving pair is opened, the
other kept; two leaves test their triangles exactly. Stacks are NumPy arrays that grow by doubling, so no tree depth overflows them.

Flags are passed as run-time booleans (``np.bool_(True)``, never a bare ``True``): Numba compiles a
separate specialisation of a callee for every literal argument, and the walk is the costliest thing
here to compile, so every caller shares one.
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel
from ._kernels import (obb_disjoint, obb_gap, sphere_gap, transform, tri_tri, tri_tri_distance,
                       tri_tri_distance_inline, tri_tri_inline, vertex)
from ._pack import unpack

#: Initial stack entries (grown on demand) and pair-buffer rows.
STACK0 = 256
PAIRS0 = 64


@kernel
def _grow_stack(sa, sb, sl):
    n = 2 * len(sa)
    na = np.empty(n, np.int64)
    nb = np.empty(n, np.int64)
    nl = np.empty(n)
    na[: len(sa)] = sa
    nb[: len(sb)] = sb
    nl[: len(sl)] = sl
    return na, nb, nl


@kernel
def _push_pair(pairs, n, p, q):
    if n == len(pairs):
        bigger = np.empty((2 * len(pairs) + 1, 2), np.int64)
        bigger[:n] = pairs[:n]
        pairs = bigger
    pairs[n, 0] = p
    pairs[n, 1] = q
    return pairs


@inline_kernel
def _overlap(sph_a, obb_a, va, sph_b, obb_b, vb, R, t, use_obb):
    if sphere_gap(sph_a, va, sph_b, vb, R, t) > 0.0:
        return False
    if use_obb:
        return not obb_disjoint(obb_a, va, obb_b, vb, R, t)
    return True


@kernel
def _adjacent(faces, i, j):
    for k in range(3):
        for q in range(3):
            if faces[i, k] == faces[j, q]:
                return True
    return False


@inline_kernel
def _leaf_pairs(tris_a, ids_a, ia, ca, tris_b, ids_b, ib, cb, R, t, first, pairs, n, faces, self_mode, same):
    """Exact triangle tests of two leaves; returns ``(pairs, n, stop)``."""
    for j in range(ib, ib + cb):
        u0 = transform(R, t, vertex(tris_b, j, 0))
        u1 = transform(R, t, vertex(tris_b, j, 1))
        u2 = transform(R, t, vertex(tris_b, j, 2))
        start = ia
        if same:
            start = j + 1
        for i in range(start, ia + ca):
            if self_mode and _adjacent(faces, i, j):
                continue
            if tri_tri_inline(vertex(tris_a, i, 0), vertex(tris_a, i, 1), vertex(tris_a, i, 2), u0, u1, u2):
                pairs = _push_pair(pairs, n, i, j)
                n += 1
                if first:
                    return pairs, n, True
    return pairs, n, False


@inline_kernel
def _push_child(sa, sb, sl, base, sp, sph_a, va, sph_b, vb, R, t):
    """Push the pair ``(va, vb)`` unless its bounding spheres are apart, keeping the entries pushed
    since ``base`` sorted by sphere gap, most overlapping on top (popped first). Returns ``sp``."""
    g = sphere_gap(sph_a, va, sph_b, vb, R, t)
    if g > 0.0:
        return sp
    q = sp
    while q > base and sl[q - 1] < g:
        sa[q] = sa[q - 1]
        sb[q] = sb[q - 1]
        sl[q] = sl[q - 1]
        q -= 1
    sa[q] = va
    sb[q] = vb
    sl[q] = g
    return sp + 1


@kernel
def collide_trees(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, R, t, use_obb, first,
                  faces, self_mode, sa, sb, sl, pairs):
    """Every pair of intersecting triangles (or the first found), as rows ``(i, j)`` of ``tris_a, tris_b``.

    A pair of children is pushed only when its bounding spheres meet, the pushed siblings ordered by
    sphere gap (the most overlapping first: a first contact is found after fewer pairs), and its
    oriented boxes are tested when it is popped (a pair under a first contact is never tested).

    With ``self_mode`` the two trees are one (``R = I, t = 0``): a node is paired with itself and its
    children pairs ``i <= j`` only, pairs sharing a vertex (``faces``, per stored triangle) are
    skipped, and each pair is reported once.

    Returns ``(n, pairs, sa, sb, sl)`` (the stacks, possibly grown, for reuse).
    """
    n = 0
    ra = vrefs_a.shape[0] - 1
    rb = vrefs_b.shape[0] - 1
    if vrefs_a[ra, 1] < 0 or vrefs_b[rb, 1] < 0:
        return n, pairs, sa, sb, sl
    if not self_mode and not _overlap(sph_a, obb_a, ra, sph_b, obb_b, rb, R, t, use_obb):
        return n, pairs, sa, sb, sl
    sa[0] = ra
    sb[0] = rb
    sp = 1
    while sp > 0:
        sp -= 1
        va = sa[sp]
        vb = sb[sp]
        same = self_mode and va == vb
        if use_obb and not same and obb_disjoint(obb_a, va, obb_b, vb, R, t):
            continue
        ia, ca = vrefs_a[va, 0], vrefs_a[va, 1]
        ib, cb = vrefs_b[vb, 0], vrefs_b[vb, 1]
        if ca > 0 and cb > 0:
            pairs, n, stop = _leaf_pairs(tris_a, ids_a, ia, ca, tris_b, ids_b, ib, cb, R, t, first, pairs, n, faces,
                                         self_mode, same)
            if stop:
                break
            continue
        if sp + 16 > len(sa):
            sa, sb, sl = _grow_stack(sa, sb, sl)
        base = sp
        if same:
            for s in range(4):
                c = 4 * ia + s
                if vrefs_a[c, 1] < 0:
                    continue
                for q in range(s, 4):
                    d = 4 * ia + q
                    if vrefs_a[d, 1] < 0:
                        continue
                    if c == d:  # a node with itself: no volume test
                        sa[sp] = c
                        sb[sp] = d
                        sl[sp] = np.inf
                        sp += 1
                    else:
                        sp = _push_child(sa, sb, sl, base, sp, sph_a, c, sph_b, d, R, t)
        elif cb > 0 or (ca == 0 and sph_a[va, 3] >= sph_b[vb, 3]):
            for s in range(4):
                c = 4 * ia + s
                if vrefs_a[c, 1] >= 0:
                    sp = _push_child(sa, sb, sl, base, sp, sph_a, c, sph_b, vb, R, t)
        else:
            for s in range(4):
                c = 4 * ib + s
                if vrefs_b[c, 1] >= 0:
                    sp = _push_child(sa, sb, sl, base, sp, sph_a, va, sph_b, c, R, t)
    return n, pairs, sa, sb, sl


@kernel
def collide_one(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, R, t, use_obb, first,
                faces, self_mode, scene_ids=True):
    """:func:`collide_trees` with fresh buffers; returns ``pairs[:n]``, as scene triangle ids (or
    rows of ``tris``: ``scene_ids=False``)."""
    sa = np.empty(STACK0, np.int64)
    sb = np.empty(STACK0, np.int64)
    sl = np.empty(STACK0)
    pairs = np.empty((1 if first else PAIRS0, 2), np.int64)
    n, pairs, sa, sb, sl = collide_trees(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b,
                                         R, t, use_obb, first, faces, self_mode, sa, sb, sl, pairs)
    if scene_ids:
        for k in range(n):
            p = ids_a[pairs[k, 0]]
            q = ids_b[pairs[k, 1]]
            if self_mode and q < p:
                p, q = q, p
            pairs[k, 0] = p
            pairs[k, 1] = q
    return pairs[:n]


@kernel
def collide_poses(buf_a, buf_b, Rs, ts, out, lo, hi):
    """``out[k]`` for ``lo <= k < hi``: does ``b`` at pose ``(Rs[k], ts[k])`` (in ``a``'s frame) meet
    ``a``? (Trees as :mod:`._pack` buffers.) Serial and ``nogil``: callers run ranges of poses on
    several threads (:func:`spacetrees._config.run_in_threads`), one set of stacks per range."""
    vrefs_a, sph_a, obb_a, tris_a, ids_a = unpack(buf_a)
    vrefs_b, sph_b, obb_b, tris_b, ids_b = unpack(buf_b)
    use_obb = buf_a[2] != 0 and buf_b[2] != 0
    faces = np.zeros((0, 3), np.int64)
    sa = np.empty(STACK0, np.int64)
    sb = np.empty(STACK0, np.int64)
    sl = np.empty(STACK0)
    pairs = np.empty((1, 2), np.int64)
    first = np.bool_(True)
    self_mode = np.bool_(False)
    for k in range(lo, hi):
        m, pairs, sa, sb, sl = collide_trees(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b,
                                             ids_b, Rs[k], ts[k], use_obb, first, faces, self_mode, sa, sb, sl, pairs)
        out[k] = m > 0


@kernel
def touching(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, R, t, use_obb):
    """First intersecting pair, as :func:`distance_trees` returns it (distance 0 and a point of the
    intersection), or prim ``-1`` when the meshes are apart."""
    pairs = collide_one(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, R, t, use_obb,
                        np.bool_(True), np.zeros((0, 3), np.int64), np.bool_(False), np.bool_(False))
    pa = np.zeros(3)
    pb = np.zeros(3)
    if len(pairs) == 0:
        return np.inf, pa, pb, -1, -1
    ia = pairs[0, 0]
    ib = pairs[0, 1]
    d, x, y = tri_tri_distance(vertex(tris_a, ia, 0), vertex(tris_a, ia, 1), vertex(tris_a, ia, 2),
                                    transform(R, t, vertex(tris_b, ib, 0)), transform(R, t, vertex(tris_b, ib, 1)),
                                    transform(R, t, vertex(tris_b, ib, 2)))
    for q in range(3):
        pa[q] = x[q]
        pb[q] = y[q]
    return 0.0, pa, pb, ids_a[ia], ids_b[ib]


@inline_kernel
def _lower_bound(sph_a, obb_a, va, sph_b, obb_b, vb, R, t, use_obb):
    g = sphere_gap(sph_a, va, sph_b, vb, R, t)
    if use_obb:  # the face axes of flat boxes bound far tighter than spheres on curved surfaces
        g = max(g, obb_gap(obb_a, va, obb_b, vb, R, t))
    return max(g, 0.0)


@kernel
def distance_trees(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, R, t, use_obb):
    """Smallest triangle/triangle distance between the trees (branch and bound, nearest pair of
    children first). Returns ``(d, point_a, point_b, prim_a, prim_b)`` in ``a``'s frame."""
    pa = np.zeros(3)
    pb = np.zeros(3)
    best = np.inf
    best_i = -1
    best_j = -1
    ra = vrefs_a.shape[0] - 1
    rb = vrefs_b.shape[0] - 1
    if vrefs_a[ra, 1] < 0 or vrefs_b[rb, 1] < 0:
        return best, pa, pb, best_i, best_j
    sa = np.empty(STACK0, np.int64)
    sb = np.empty(STACK0, np.int64)
    sl = np.empty(STACK0)
    ca_v = np.empty(4, np.int64)
    cb_v = np.empty(4, np.int64)
    cl = np.empty(4)
    sa[0] = ra
    sb[0] = rb
    sl[0] = 0.0
    sp = 1
    while sp > 0:
        sp -= 1
        if sl[sp] >= best:
            continue
        va = sa[sp]
        vb = sb[sp]
        ia, ca = vrefs_a[va, 0], vrefs_a[va, 1]
        ib, cb = vrefs_b[vb, 0], vrefs_b[vb, 1]
        if ca > 0 and cb > 0:
            for j in range(ib, ib + cb):
                u0 = transform(R, t, vertex(tris_b, j, 0))
                u1 = transform(R, t, vertex(tris_b, j, 1))
                u2 = transform(R, t, vertex(tris_b, j, 2))
                for i in range(ia, ia + ca):
                    d, x, y = tri_tri_distance_inline(vertex(tris_a, i, 0), vertex(tris_a, i, 1), vertex(tris_a, i, 2),
                                               u0, u1, u2)
                    if d < best:
                        best = d
                        best_i = ids_a[i]
                        best_j = ids_b[j]
                        for q in range(3):
                            pa[q] = x[q]
                            pb[q] = y[q]
            if best == 0.0:
                break
            continue
        if sp + 8 > len(sa):
            sa, sb, sl = _grow_stack(sa, sb, sl)
        nc = 0
        open_a = cb > 0 or (ca == 0 and sph_a[va, 3] >= sph_b[vb, 3])
        for s in range(4):
            if open_a:
                x = 4 * ia + s
                y = vb
                if vrefs_a[x, 1] < 0:
                    continue
            else:
                x = va
                y = 4 * ib + s
                if vrefs_b[y, 1] < 0:
                    continue
            lb = _lower_bound(sph_a, obb_a, x, sph_b, obb_b, y, R, t, use_obb)
            if lb >= best:
                continue
            q = nc
            while q > 0 and cl[q - 1] < lb:  # farthest first
                cl[q] = cl[q - 1]
                ca_v[q] = ca_v[q - 1]
                cb_v[q] = cb_v[q - 1]
                q -= 1
            cl[q] = lb
            ca_v[q] = x
            cb_v[q] = y
            nc += 1
        for q in range(nc):
            sa[sp] = ca_v[q]
            sb[sp] = cb_v[q]
            sl[sp] = cl[q]
            sp += 1
    return best, pa, pb, best_i, best_j


@kernel
def _window(sweep, order):
    """``(lo, hi, sorted_lo, width)`` of a sweep over x: the boxes, their low x in sweep order and the
    widest box in x (so a box that starts before ``x - width`` ends before ``x``)."""
    lo = sweep[:, 0:3]
    hi = sweep[:, 3:6]
    sorted_lo = sweep[order, 0]
    width = 0.0
    for j in range(sweep.shape[0]):
        width = max(width, hi[j, 0] - lo[j, 0])
    return lo, hi, sorted_lo, width


@kernel
def brute_pairs(buf_a, buf_b, R, t, sweep, order, counts, out, fill):
    """The oracle: every triangle of ``a`` against the triangles of ``b`` whose boxes meet its box
    (``b`` sorted by the low x of its boxes, so each triangle of ``a`` scans a window), exact tests.
    ``sweep`` ``(m, 6)``: the boxes of ``b``'s triangles placed by ``R, t`` (padded, conservative),
    ``order`` their order by low x (both from :func:`spacetrees.collide._sweep`: NumPy's sort, so
    no sort is compiled here).
    ``fill=False`` counts pairs per triangle of ``a`` into ``counts``; ``fill=True`` writes them to
    ``out`` from ``offsets = cumsum(counts)``. (Trees as :mod:`._pack` buffers.)"""
    _va, _sa, _oa, tris_a, ids_a = unpack(buf_a)
    _vb, _sb, _ob, tris_b, ids_b = unpack(buf_b)
    m = tris_b.shape[0]
    lo, hi, sorted_lo, width = _window(sweep, order)
    starts = np.zeros(tris_a.shape[0] + 1, np.int64)
    if fill:
        for i in range(tris_a.shape[0]):
            starts[i + 1] = starts[i] + counts[i]
    for i in range(tris_a.shape[0]):
        v0 = vertex(tris_a, i, 0)
        v1 = vertex(tris_a, i, 1)
        v2 = vertex(tris_a, i, 2)
        alo0 = min(v0[0], v1[0], v2[0])
        ahi0 = max(v0[0], v1[0], v2[0])
        k0 = np.searchsorted(sorted_lo, alo0 - width, "left")
        n = 0
        for kk in range(k0, m):
            if sorted_lo[kk] > ahi0:
                break
            j = order[kk]
            sep = False
            for q in range(3):
                if max(v0[q], v1[q], v2[q]) < lo[j, q] or min(v0[q], v1[q], v2[q]) > hi[j, q]:
                    sep = True
            if sep or hi[j, 0] < alo0:
                continue
            u0 = transform(R, t, vertex(tris_b, j, 0))
            u1 = transform(R, t, vertex(tris_b, j, 1))
            u2 = transform(R, t, vertex(tris_b, j, 2))
            if tri_tri(v0, v1, v2, u0, u1, u2):
                if fill:
                    out[starts[i] + n, 0] = ids_a[i]
                    out[starts[i] + n, 1] = ids_b[j]
                n += 1
        if not fill:
            counts[i] = n


@kernel
def brute_distance(buf_a, buf_b, R, t, sweep, order, cutoff, out):
    """The oracle of ``distance``: ``out[i]`` the smallest distance from triangle ``i`` of ``a`` to any
    triangle of ``b`` whose box is within ``cutoff`` of its box (``inf`` when none is)."""
    tris_a = unpack(buf_a)[3]
    tris_b = unpack(buf_b)[3]
    m = tris_b.shape[0]
    lo, hi, sorted_lo, width = _window(sweep, order)
    for i in range(tris_a.shape[0]):
        v0 = vertex(tris_a, i, 0)
        v1 = vertex(tris_a, i, 1)
        v2 = vertex(tris_a, i, 2)
        alo = (min(v0[0], v1[0], v2[0]), min(v0[1], v1[1], v2[1]), min(v0[2], v1[2], v2[2]))
        ahi = (max(v0[0], v1[0], v2[0]), max(v0[1], v1[1], v2[1]), max(v0[2], v1[2], v2[2]))
        k0 = np.searchsorted(sorted_lo, alo[0] - width - cutoff, "left")
        best = np.inf
        for kk in range(k0, m):
            if sorted_lo[kk] > ahi[0] + cutoff:
                break
            j = order[kk]
            sep = False
            for q in range(3):
                if ahi[q] + cutoff < lo[j, q] or alo[q] - cutoff > hi[j, q]:
                    sep = True
            if sep:
                continue
            u0 = transform(R, t, vertex(tris_b, j, 0))
            u1 = transform(R, t, vertex(tris_b, j, 1))
            u2 = transform(R, t, vertex(tris_b, j, 2))
            d, x, y = tri_tri_distance(v0, v1, v2, u0, u1, u2)
            if d < best:
                best = d
        out[i] = best
