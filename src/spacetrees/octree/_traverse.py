"""Octree traversal: children visited in the order the ray meets them, front to back.

An interior cell is crossed as three implicit binary splits at its mid-planes (x, then y, then z),
each handled like a k-d tree node (:func:`spacetrees._kernels.planes.plane_split`: near side first,
far side pushed with its parametric interval). This visits exactly the one to four children the ray
pierces (a ray grazing a mid-plane within rounding visits both sides), in the order it meets them: an
ordered scheme equivalent to the parametric traversal of Revelles, Urena and Lastra, "An Efficient
Parametric Algorithm for Octree Traversal", WSCG 2000, but with robust handling of ``+-0.0``
direction components and of origins on mid-planes. Closest hit resumes only at pushed cells that
start no later than the best hit (widened by the ray's slack), so it stops at the first leaf holding a
hit safely inside that leaf's interval (a ray lying in a mid-plane visits both sides over the same
interval, so the leaf's own interval is not the test); a direct-mapped per-ray mailbox avoids re-testing triangles that
lie in several leaves (skips counted in ``counters[:, 2]``); ``count``/``intersect_all`` de-duplicate
hits exactly.

The per-cell walk (:func:`_descend`) and the root clip are inlined into each query kernel (a call per
leaf had cost 3-28% of the time: 0.72-0.97x the ns per ray on stadium and bunny rays, same hits).

The stack holds at most three entries per level (one per mid-plane), so ``STACK_SIZE >= 3 * max_depth
+ 1`` (checked at build and on load) means it never overflows. ``counters[:, 0]`` counts cells entered.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import RAY_CHUNK, inline_kernel, kernel, parallel_kernel
from .._kernels.floats import INF, t_err, widen
from .._kernels.hits import MAILBOX, closer, mailbox_seen, push_hit, unique_hits
from .._kernels.rays import ray_begin, ray_watertight
from .._kernels.triangles import tri_hit
from .._kernels.volumes import ray_interval_box
from .._kernels.planes import plane_split
from ._build import child_center

#: Largest accepted depth bound.
MAX_DEPTH = 24
#: Traversal stack entries (three per level).
STACK_SIZE = 3 * MAX_DEPTH + 4


@kernel
def _scale(cube):
    return max(abs(cube[0]), max(abs(cube[1]), abs(cube[2]))) + cube[3]


@inline_kernel
def _root_interval(cube, ox, oy, oz, ix, iy, iz, tmin, tmax, slack):
    h = cube[3]
    lo = (cube[0] - h, cube[1] - h, cube[2] - h)
    hi = (cube[0] + h, cube[1] + h, cube[2] + h)
    ok, t0, t1 = ray_interval_box(lo, hi, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
    t0 = max(tmin, t0 - t_err(t0, slack))
    return ok, t0, t1


@inline_kernel
def _descend(nodes, node, level, bits, cx, cy, cz, h, ox, oy, oz, dx, dy, dz, ix, iy, iz, tn, tf, slack,
             st_i, st_f, sp):
    """Walk down from a (cell, mid-plane level) state to the next leaf, pushing far sides.

    Returns ``(leaf, tn, tf, sp, visits, ok)``; ``ok`` is False when the interval emptied.
    """
    visits = 0
    while True:
        if level == 0:
            visits += 1
            if nodes[node, 1] >= 0:
                return node, tn, tf, sp, visits, True
        elif level == 3:
            first = nodes[node, 0]
            cx = child_center(cx, h, bits & 1)
            cy = child_center(cy, h, (bits >> 1) & 1)
            cz = child_center(cz, h, (bits >> 2) & 1)
            h = 0.5 * h
            node = first + bits
            level = 0
            bits = 0
            continue
        if level == 0:
            near, vn, ntf, vf, ftn = plane_split(ox, dx, ix, cx, tn, tf, slack)
        elif level == 1:
            near, vn, ntf, vf, ftn = plane_split(oy, dy, iy, cy, tn, tf, slack)
        else:
            near, vn, ntf, vf, ftn = plane_split(oz, dz, iz, cz, tn, tf, slack)
        if vn and vf:
            st_i[sp, 0] = node
            st_i[sp, 1] = level + 1
            st_i[sp, 2] = bits | ((1 - near) << level)
            st_f[sp, 0] = cx
            st_f[sp, 1] = cy
            st_f[sp, 2] = cz
            st_f[sp, 3] = h
            st_f[sp, 4] = ftn
            st_f[sp, 5] = tf
            sp += 1
            bits = bits | (near << level)
            tf = ntf
        elif vn:
            bits = bits | (near << level)
            tf = ntf
        elif vf:
            bits = bits | ((1 - near) << level)
            tn = ftn
        else:
            return node, tn, tf, sp, visits, False
        level += 1


#: Walk modes: what a leaf does and how the walk is pruned (a constant at each call site of
#: :func:`_walk`, folded after inlining).
CLOSEST, ANY, COUNT, FILL = 0, 1, 2, 3


@inline_kernel
def _walk(cube, nodes, leaf_ids, tris, prim_ids, O, D, TMIN, TMAX, i, scale, empty, mode, st_i, st_f, mbox,
          buf_p, buf_t):
    """Ordered walk of ray ``i`` through the octree (inlined, ``mode`` a constant at each call site).

    ``CLOSEST`` shrinks ``tmax`` to each nearer hit and resumes only at pushed cells that start no
    later than the best hit (widened by the ray's slack); ``ANY`` stops at the first hit; ``COUNT`` and
    ``FILL`` collect every hit in the growable buffers ``buf_p, buf_t`` and de-duplicate them (sorted by
    ``(t, prim)``). Returns ``(t, prim, u, v, hits, buf_p, buf_t, visits, tests, skips)`` (the buffers
    may have been reallocated).
    """
    best_t = INF
    best_p = -1
    bu = 0.0
    bv = 0.0
    nh = 0
    visits = 0
    tests = 0
    skips = 0
    tmin, tmax, ox, oy, oz, dx, dy, dz, ix, iy, iz, slack = ray_begin(O, D, TMIN, TMAX, i, scale)
    ok = (tmin <= tmax) and not empty
    tn = 0.0
    tf = 0.0
    if ok:
        ok, tn, tf = _root_interval(cube, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
    if ok:
        kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(ox, oy, oz, dx, dy, dz)
        mbox[:] = -1
        node = 0
        level = 0
        bits = 0
        cx = cube[0]
        cy = cube[1]
        cz = cube[2]
        h = cube[3]
        sp = 0
        while True:
            node, tn, tf, sp, vis, live = _descend(nodes, node, level, bits, cx, cy, cz, h, ox, oy, oz, dx, dy, dz,
                                                   ix, iy, iz, tn, tf, slack, st_i, st_f, sp)
            visits += vis
            if live:
                cnt = nodes[node, 1]
                first = nodes[node, 0]
                for q in range(first, first + cnt):
                    j = leaf_ids[q]
                    if mailbox_seen(mbox, j):
                        skips += 1
                        continue
                    tests += 1
                    t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                    if t < INF:
                        p = prim_ids[j]
                        if mode == CLOSEST:
                            if closer(t, p, best_t, best_p):
                                best_t = t
                                best_p = p
                                bu = u
                                bv = v
                                tmax = t
                        elif mode == ANY:
                            best_t = t
                            best_p = p
                            break
                        else:
                            buf_p, buf_t = push_hit(buf_p, buf_t, nh, p, t)
                            nh += 1
                if mode == ANY and best_p >= 0:
                    break
            # resume at the nearest pending cell; for CLOSEST only one that may hold a closer hit: once
            # the best hit lies (safely) inside the current leaf's interval, every pending cell starts
            # beyond it and the walk stops. (Not tested against the leaf's own interval: a ray lying in
            # a splitting plane visits both sides over the same interval.)
            found = False
            wt = widen(best_t, slack)
            while sp > 0:
                sp -= 1
                if mode != CLOSEST or st_f[sp, 4] <= wt:
                    node = st_i[sp, 0]
                    level = st_i[sp, 1]
                    bits = st_i[sp, 2]
                    cx = st_f[sp, 0]
                    cy = st_f[sp, 1]
                    cz = st_f[sp, 2]
                    h = st_f[sp, 3]
                    tn = st_f[sp, 4]
                    tf = st_f[sp, 5]
                    found = True
                    break
            if not found:
                break
        if mode == COUNT or mode == FILL:
            nh = unique_hits(buf_p, buf_t, nh)
    return best_t, best_p, bu, bv, nh, buf_p, buf_t, visits, tests, skips


@kernel
def _walk_all(cube, nodes, leaf_ids, tris, prim_ids, O, D, TMIN, TMAX, i, scale, empty, st_i, st_f, mbox, buf_p,
              buf_t):
    """:func:`_walk` in mode ``COUNT`` as one compiled function, shared by ``count`` and ``fill``.

    Returns ``(hits, buf_p, buf_t, visits, tests, skips)``.
    """
    _, _, _, _, nh, buf_p, buf_t, visits, tests, skips = _walk(cube, nodes, leaf_ids, tris, prim_ids, O, D, TMIN, TMAX,
                                                               i, scale, empty, COUNT, st_i, st_f, mbox, buf_p, buf_t)
    return nh, buf_p, buf_t, visits, tests, skips


@inline_kernel
def _start(cube, nodes, O, counters):
    """Per-call set-up of an entry point: ``(rays, chunks, scale, empty tree, counters wanted)``."""
    n = O.shape[0]
    return n, (n + RAY_CHUNK - 1) // RAY_CHUNK, _scale(cube), nodes.shape[0] == 0, counters.shape[0] > 0


@inline_kernel
def _scratch(hits):
    """Per-chunk scratch: the stack (ints, floats), the mailbox and hit buffers of ``hits`` entries."""
    return (np.empty((STACK_SIZE, 3), np.int64), np.empty((STACK_SIZE, 6)), np.empty(MAILBOX, np.int64),
            np.empty(hits, np.int64), np.empty(hits))


@inline_kernel
def _count_work(counters, i, visits, tests, skips):
    counters[i, 0] = visits
    counters[i, 1] = tests
    counters[i, 2] = skips


# The entry points: a parallel loop over chunks of RAY_CHUNK rays, each with its own scratch.

@parallel_kernel
def closest(cube, nodes, leaf_ids, tris, prim_ids, O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v, counters):
    n, chunks, scale, empty, want = _start(cube, nodes, O, counters)
    for c in prange(chunks):
        st_i, st_f, mbox, buf_p, buf_t = _scratch(0)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            t, p, u, v, _, _, _, visits, tests, skips = _walk(cube, nodes, leaf_ids, tris, prim_ids, O, D, TMIN, TMAX, i,
                                                              scale, empty, CLOSEST, st_i, st_f, mbox, buf_p, buf_t)
            out_t[i] = t
            out_prim[i] = p
            out_u[i] = u
            out_v[i] = v
            if want:
                _count_work(counters, i, visits, tests, skips)


@parallel_kernel
def any_hit(cube, nodes, leaf_ids, tris, prim_ids, O, D, TMIN, TMAX, out_prim, counters):
    n, chunks, scale, empty, want = _start(cube, nodes, O, counters)
    for c in prange(chunks):
        st_i, st_f, mbox, buf_p, buf_t = _scratch(0)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            _, p, _, _, _, _, _, visits, tests, skips = _walk(cube, nodes, leaf_ids, tris, prim_ids, O, D, TMIN, TMAX, i,
                                                              scale, empty, ANY, st_i, st_f, mbox, buf_p, buf_t)
            out_prim[i] = p
            if want:
                _count_work(counters, i, visits, tests, skips)


@parallel_kernel
def count(cube, nodes, leaf_ids, tris, prim_ids, O, D, TMIN, TMAX, out_count, counters):
    n, chunks, scale, empty, want = _start(cube, nodes, O, counters)
    for c in prange(chunks):
        st_i, st_f, mbox, buf_p, buf_t = _scratch(64)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            nh, buf_p, buf_t, visits, tests, skips = _walk_all(cube, nodes, leaf_ids, tris, prim_ids, O, D, TMIN, TMAX,
                                                               i, scale, empty, st_i, st_f, mbox, buf_p, buf_t)
            out_count[i] = nh
            if want:
                _count_work(counters, i, visits, tests, skips)


@parallel_kernel
def fill(cube, nodes, leaf_ids, tris, prim_ids, O, D, TMIN, TMAX, offsets, out_prim, out_t):
    n, chunks, scale, empty, _ = _start(cube, nodes, O, offsets)
    for c in prange(chunks):
        st_i, st_f, mbox, buf_p, buf_t = _scratch(64)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            if offsets[i + 1] > offsets[i]:
                nh, buf_p, buf_t, _, _, _ = _walk_all(cube, nodes, leaf_ids, tris, prim_ids, O, D, TMIN, TMAX, i, scale,
                                                      empty, st_i, st_f, mbox, buf_p, buf_t)
                for q in range(min(nh, offsets[i + 1] - offsets[i])):
                    out_prim[offsets[i] + q] = buf_p[q]
                    out_t[offsets[i] + q] = buf_t[q]
