"""Traversal kernels of the wide BVH: ordered, stack-based, rays in parallel chunks.

A row (node) stores the boxes of its ``W`` children (``W`` = 2 or 4) and their references in one
contiguous record, so visiting a node touches one or two cache lines. All ``W`` child boxes are tested
against ``[tmin, best_t]``; the hit children are sorted by entry distance, the nearest is visited next
and the others are pushed farthest first with their entry distance, so that on pop a subtree that
starts beyond the closest hit found meanwhile is skipped. At most ``W - 1`` entries are pushed per
level, so the stack is sized from the depth bound (``STACK_SIZE``).

Row layout (``nodes``, shape ``(r, 8 W)`` with ``W = WIDTH = 4``, storage dtype; ``refs`` is the same memory viewed as an
integer array of the same item size), structure of arrays: columns ``k W + s`` (``k = 0..5`` for
``lox, loy, loz, hix, hiy, hiz``) hold the box of slot ``s``; columns ``6 W + 2 s`` and ``6 W + 2 s + 1``
hold the slot's ``(index, count)``. Keeping each plane of the ``W`` slots contiguous makes the slot loop
a run of equal-stride loads.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import inline_kernel, kernel, parallel_kernel
from .._kernels.floats import INF, SLAB_SCALE, widen
from .._kernels.hits import no_hit, sort_hits, take_closer
from .._kernels.queries import ANY, CLOSEST, FILL, count_work, record
from .._kernels.rays import ray_begin, ray_chunk, ray_watertight
from .._kernels.triangles import tri_hit
from .._kernels.volumes import slab_axis

#: Deepest tree the builder makes (``max_depth`` option bound).
MAX_DEPTH = 100
#: Traversal stack entries: at most ``W - 1 <= 3`` pushes per level.
STACK_SIZE = 3 * MAX_DEPTH + 8


@kernel
def _scale(root):
    s = 0.0
    for q in range(6):
        v = abs(np.float64(root[q]))
        if v < np.inf and v > s:
            s = v
    return s


#: Child slots per row; the kernels are compiled for exactly this width (narrower trees leave slots
#: empty), so that the slot loop is unrolled.
WIDTH = 4


@inline_kernel
def _visit_row(nodes, refs, row, nx, ny, nz, ox, oy, oz, ix, iy, iz, tmin, tlimit, slack, hit_t, hit_i, hit_c):
    """Test the ``WIDTH`` child boxes of ``row`` (conservative slab tests, Ize 2013) against
    ``[tmin, tlimit]``; return how many were hit, sorted by entry distance into ``hit_t, hit_i, hit_c``.

    ``nx, ny, nz`` are the per-ray column offsets of the near planes (see :func:`_ray_start`); the far
    planes are ``3 W`` columns away. The far distance is scaled by ``1 + 2 gamma(3)`` and widened by
    ``slack`` once, after taking the minimum over the axes (the scaling is monotone, so this equals
    scaling each axis). NaNs from ``0 * inf`` (a ray lying in a box face) are dropped by the
    comparison order. ``hit_t`` has ``3 W`` entries: the slab results go to ``hit_t[W:3W]`` first (a
    branch-free loop over the slots), then the hit slots are insertion-sorted into ``hit_t[:W]``.
    Indices are unsigned so that the loads carry no negative-index wraparound.
    """
    W = WIDTH
    r = np.uint64(row)
    ux = np.uint64(nx)
    uy = np.uint64(ny)
    uz = np.uint64(nz)
    fx = np.uint64(3 * W - nx)
    fy = np.uint64(5 * W - ny)
    fz = np.uint64(7 * W - nz)
    for s in range(W):
        us = np.uint64(s)
        a = (np.float64(nodes[r, ux + us]) - ox) * ix
        b = (np.float64(nodes[r, fx + us]) - ox) * ix
        t0 = a if a > tmin else tmin
        bm = b if b < INF else INF
        a = (np.float64(nodes[r, uy + us]) - oy) * iy
        b = (np.float64(nodes[r, fy + us]) - oy) * iy
        t0 = a if a > t0 else t0
        bm = b if b < bm else bm
        a = (np.float64(nodes[r, uz + us]) - oz) * iz
        b = (np.float64(nodes[r, fz + us]) - oz) * iz
        t0 = a if a > t0 else t0
        bm = b if b < bm else bm
        t1 = bm * SLAB_SCALE + slack
        hit_t[W + s] = t0
        hit_t[2 * W + s] = tlimit if tlimit < t1 else t1
    nh = 0
    for s in range(W):
        t0 = hit_t[W + s]
        if t0 <= hit_t[2 * W + s]:
            us = np.uint64(6 * W + 2 * s)
            idx = refs[r, us]
            cnt = refs[r, us + np.uint64(1)]
            q = nh
            while q > 0 and hit_t[q - 1] > t0:
                hit_t[q] = hit_t[q - 1]
                hit_i[q] = hit_i[q - 1]
                hit_c[q] = hit_c[q - 1]
                q -= 1
            hit_t[q] = t0
            hit_i[q] = idx
            hit_c[q] = cnt
            nh += 1
    return nh


@inline_kernel
def _root_hit(root, ox, oy, oz, ix, iy, iz, tmin, tmax, slack):
    """The conservative slab test of the root box (Ize 2013), read in place: a ``root.reshape(1, 6)``
    for :func:`~spacetrees._kernels.volumes.slab` costs a call into Numba's runtime per ray."""
    t0, t1 = slab_axis(np.float64(root[0]), np.float64(root[3]), ox, ix, tmin, widen(tmax, slack), slack)
    t0, t1 = slab_axis(np.float64(root[1]), np.float64(root[4]), oy, iy, t0, t1, slack)
    t0, t1 = slab_axis(np.float64(root[2]), np.float64(root[5]), oz, iz, t0, t1, slack)
    return t0 <= t1


@inline_kernel
def _near_planes(ix, iy, iz):
    """Per-ray column offsets of the near planes in a row (SoA: x lows at 0, y lows at ``W``, z lows
    at ``2 W``, x highs at ``3 W``, ...)."""
    nx = 0 if ix >= 0.0 else 3 * WIDTH
    ny = WIDTH if iy >= 0.0 else 4 * WIDTH
    nz = 2 * WIDTH if iz >= 0.0 else 5 * WIDTH
    return nx, ny, nz


@inline_kernel
def _ray_start(root, O, D, TMIN, TMAX, i, scale, empty):
    """Per-ray set-up shared by every traversal: interval, reciprocal direction, near-plane offsets,
    rounding slack, the root box test (``ok``) and the watertight-test constants."""
    tmin, tmax, ox, oy, oz, dx, dy, dz, ix, iy, iz, slack = ray_begin(O, D, TMIN, TMAX, i, scale)
    nx, ny, nz = _near_planes(ix, iy, iz)
    ok = (tmin <= tmax) and not empty
    if ok:
        ok = _root_hit(root, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
    kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(ox, oy, oz, dx, dy, dz)
    return (ok, tmin, tmax, ox, oy, oz, ix, iy, iz, nx, ny, nz, slack, kx, ky, kz, sx, sy, sz, okx, oky, okz)


@inline_kernel
def _walk(root, nodes, refs, tris, prim_ids, O, D, TMIN, TMAX, i, scale, empty, mode, out_prim, out_t, offset,
          stack_i, stack_c, stack_t, hit_t, hit_i, hit_c):
    """Ordered stack walk of ray ``i`` for query ``mode`` (:mod:`spacetrees._kernels.queries`).

    ``CLOSEST`` shrinks ``tmax`` to each nearer hit and skips popped subtrees that start beyond it;
    ``ANY`` stops at the first hit; ``COUNT`` counts every hit and ``FILL`` also writes them to
    ``out_prim, out_t`` from ``offset``. Returns ``(t, prim, u, v, hits, nodes visited, tests)``.
    """
    W = WIDTH
    best_t, best_p, bu, bv, hits, visits, tests, _ = no_hit()
    tmin, tmax, ox, oy, oz, dx, dy, dz, ix, iy, iz, slack = ray_begin(O, D, TMIN, TMAX, i, scale)
    ok = False
    if tmin <= tmax and not empty:
        visits += 1
        ok = _root_hit(root, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
    if ok:  # the rest of the set-up only for rays that enter the root box
        nx, ny, nz = _near_planes(ix, iy, iz)
        kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(ox, oy, oz, dx, dy, dz)
        idx = 0
        cnt = 0
        sp = 0
        done = False
        while True:
            if cnt > 0:
                for j in range(idx, idx + cnt):
                    tests += 1
                    t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                    if t < INF:
                        p = prim_ids[j]
                        if mode == CLOSEST:
                            best_t, best_p, bu, bv, tmax = take_closer(t, p, u, v, best_t, best_p, bu, bv, tmax)
                        elif mode == ANY:
                            best_t = t
                            best_p = p
                            done = True
                            break
                        else:
                            if mode == FILL:
                                out_prim[offset + hits] = p
                                out_t[offset + hits] = t
                            hits += 1
                if done:
                    break
            else:
                visits += W
            found, idx, cnt, sp = next_node(nodes, refs, cnt == 0, idx, cnt, mode, nx, ny, nz, ox, oy, oz, ix, iy, iz,
                                            tmin, tmax, slack, stack_i, stack_c, stack_t, hit_t, hit_i, hit_c, sp)
            if not found:
                break
    return best_t, best_p, bu, bv, hits, visits, tests


@inline_kernel
def pop_entry(stack_i, stack_c, stack_t, sp, mode, lim, idx, cnt):
    """Pop the nearest pending entry (for ``CLOSEST``, one that starts within ``lim``): ``(found, idx, cnt, sp)``."""
    while sp > 0:
        sp -= 1
        if mode != CLOSEST or stack_t[sp] <= lim:
            return True, stack_i[sp], stack_c[sp], sp
    return False, idx, cnt, sp


@inline_kernel
def next_node(nodes, refs, at_row, idx, cnt, mode, nx, ny, nz, ox, oy, oz, ix, iy, iz, tmin, tmax, slack,
              stack_i, stack_c, stack_t, hit_t, hit_i, hit_c, sp):
    """The next step of an ordered walk. At a row (``at_row``), test its child boxes (:func:`_visit_row`),
    go to the nearest one hit and push the others farthest first; otherwise, or when no child was hit,
    pop the nearest pending entry (for ``CLOSEST``, one that does not start beyond ``tmax``).

    Returns ``(found, idx, cnt, sp)``: ``found`` is False when the walk is over.
    """
    if at_row:
        nh = _visit_row(nodes, refs, idx, nx, ny, nz, ox, oy, oz, ix, iy, iz, tmin,
                        widen(tmax, slack), slack, hit_t, hit_i, hit_c)
        if nh > 0:
            for q in range(nh - 1, 0, -1):
                stack_i[sp] = hit_i[q]
                stack_c[sp] = hit_c[q]
                stack_t[sp] = hit_t[q]
                sp += 1
            return True, hit_i[0], hit_c[0], sp
    return pop_entry(stack_i, stack_c, stack_t, sp, mode, widen(tmax, slack), idx, cnt)


@inline_kernel
def _scratch():
    """Per-chunk traversal scratch: the stack (index, count, entry distance) and the row-test slots."""
    return (np.empty(STACK_SIZE, np.int64), np.empty(STACK_SIZE, np.int64), np.empty(STACK_SIZE),
            np.empty(3 * WIDTH), np.empty(WIDTH, np.int64), np.empty(WIDTH, np.int64))


@parallel_kernel
def query(root, nodes, refs, tris, prim_ids, O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v, offsets,
          counters):
    """Every query of :mod:`spacetrees._kernels.queries` (``mode`` a runtime value), rays in parallel
    chunks (:func:`~spacetrees._kernels.rays.ray_chunk`), each chunk with its own stack."""
    n = O.shape[0]
    empty = nodes.shape[0] == 0
    scale = _scale(root)
    size = ray_chunk(n)
    for c in prange((n + size - 1) // size):
        stack_i, stack_c, stack_t, hit_t, hit_i, hit_c = _scratch()
        for i in range(c * size, min(n, (c + 1) * size)):
            offset = 0
            if mode == FILL:
                offset = offsets[i]
                if offsets[i + 1] == offset:
                    continue
            t, p, u, v, hits, visits, tests = _walk(root, nodes, refs, tris, prim_ids, O, D, TMIN, TMAX, i, scale,
                                                    empty, mode, out_prim, out_t, offset,
                                                    stack_i, stack_c, stack_t, hit_t, hit_i, hit_c)
            if mode == FILL:
                sort_hits(out_t, out_prim, offset, offsets[i + 1])
            record(mode, i, t, p, u, v, hits, out_t, out_prim, out_u, out_v)
            count_work(counters, i, visits, tests, 0)
