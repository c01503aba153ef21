"""Grid traversal kernels: the 3-D DDA of Amanatides and Woo, nested, with a per-ray mailbox.

J. Amanatides and A. Woo, "A Fast Voxel Traversal Algorithm for Ray Tracing", Eurographics 1987.
The ray is clipped to the root grid's box; traversal starts in the cell holding the entry point (or
the origin, when it lies inside) and steps to the face neighbour whose boundary plane the ray crosses
first. Each boundary distance is recomputed from the cell index (``(lo + i*cs - o) / d``) rather than
accumulated, so no drift builds up over long walks. A cell that holds a finer grid (nested grids) is
entered by pushing the current DDA state on a stack bounded by :data:`MAX_LEVELS` and starting a DDA
in the child over the parent cell's t-range.

Closest hit: a cell is visited only while its entry distance is ``<= widen(best_t, slack)``; a hit
found in a cell but lying beyond that cell's exit ("the ray hit the object, but not in this cell")
is kept as the current best, and the walk continues until the next cell starts beyond it (the
lecture's "be careful" rule). Any hit stops at the first hit in ``[tmin, tmax]``. All hits walk every
cell up to ``tmax`` and keep each triangle once (a sorted per-ray list), whatever the mailbox did.

Mailbox: a direct-mapped cache of the last tested triangle rows, ``params[0]`` entries (a power of
two; 0 disables it), allocated once per chunk of rays and so private to the thread tracing them: it
works with rays in parallel and costs no memory per triangle (a stamp per triangle per thread would
cost ``4 m`` bytes per chunk). Entries are keyed by ``(ray index, row)``, so nothing is reset between
rays. Triangles that share cells are neighbours in mesh order, so their low bits rarely collide; 64
entries avoid about 90% of the repeated tests that an unbounded mailbox would (see
``benchmarks/grid_resolution.py``).
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import RAY_CHUNK, inline_kernel, kernel, parallel_kernel
from .._geometry import INF, SLAB_SCALE, closer, ray_setup, ray_slack, sort_hits, tri_hit, widen

#: Grid levels a walk can descend through (root included); builders cap ``max_depth`` below it.
MAX_LEVELS = 8
CLOSEST = 0
ANY = 1
ALL = 2


@inline_kernel
def _scale(grid_box):
    """Largest absolute coordinate of the root grid's box (0 when there is no grid)."""
    if grid_box.shape[0] == 0:
        return 0.0
    s = 0.0
    for q in range(6):
        s = max(s, abs(grid_box[0, q]))
    return s


@inline_kernel
def _clip(grid_box, ox, oy, oz, ix, iy, iz, tmin, tmax, slack):
    """Conservative ``[t0, t1]`` of the ray inside the root grid's box (as :func:`ray_interval_box`)."""
    t0 = tmin
    t1 = widen(tmax, slack)
    for axis in range(3):
        if axis == 0:
            o, inv = ox, ix
        elif axis == 1:
            o, inv = oy, iy
        else:
            o, inv = oz, iz
        lo = grid_box[0, axis]
        hi = grid_box[0, axis + 3]
        if inv >= 0.0:
            a = (lo - o) * inv
            b = (hi - o) * inv
        else:
            a = (hi - o) * inv
            b = (lo - o) * inv
        b = b * SLAB_SCALE + slack
        if a > t0:
            t0 = a
        if b < t1:
            t1 = b
    return t0, t1


@inline_kernel
def _cell_of(p, lo, cs, n):
    """Index of the cell holding coordinate ``p`` along one axis, clamped to ``[0, n-1]``."""
    x = np.floor((p - lo) / cs)
    if not x >= 0.0:  # also catches NaN
        return 0
    if x >= n - 1:
        return n - 1
    return int(x)


@inline_kernel
def _cross(c, lo, cs, o, d, inv):
    """Distance at which the ray leaves cell ``c`` along one axis (``inf`` when parallel to it)."""
    if d > 0.0 and inv < INF:
        return (lo + (c + 1) * cs - o) * inv
    if d < 0.0 and inv > -INF:
        return (lo + c * cs - o) * inv
    return INF


@inline_kernel
def _step(d, inv):
    if d > 0.0 and inv < INF:
        return 1
    if d < 0.0 and inv > -INF:
        return -1
    return 0


@inline_kernel
def _walk(grid_box, grid_dims, cells, items, tris, prim_ids, params, scale,
          ray, ox, oy, oz, dx, dy, dz, tmin, tmax, mode, mbox, si, sf, buf_p, buf_t):
    """Trace one ray through the (nested) grid.

    Returns
    -------
    best_t, best_p, bu, bv : closest (or any) hit; ``best_p = -1`` on a miss
    visits, tests, skips : cells visited, triangle tests, tests avoided by the mailbox
    nh : number of distinct hits in ``buf_p[:nh]`` / ``buf_t[:nh]`` (``mode == ALL``), or
        ``len(buf_p) + 1`` when they do not fit (the caller grows the buffers and walks again)
    """
    best_t = INF
    best_p = -1
    bu = 0.0
    bv = 0.0
    visits = 0
    tests = 0
    skips = 0
    nh = 0
    if grid_box.shape[0] == 0 or not (tmin <= tmax):
        return best_t, best_p, bu, bv, visits, tests, skips, nh
    ivx = 1.0 / dx
    ivy = 1.0 / dy
    ivz = 1.0 / dz
    slack = ray_slack(ox, oy, oz, dx, dy, dz, scale)
    t0, t1 = _clip(grid_box, ox, oy, oz, ivx, ivy, ivz, tmin, tmax, slack)
    if not t0 <= t1:
        return best_t, best_p, bu, bv, visits, tests, skips, nh
    kx, ky, kz, shx, shy, shz = ray_setup(dx, dy, dz)
    if kx == 0:
        okx = ox
    elif kx == 1:
        okx = oy
    else:
        okx = oz
    if ky == 0:
        oky = ox
    elif ky == 1:
        oky = oy
    else:
        oky = oz
    if kz == 0:
        okz = ox
    elif kz == 1:
        okz = oy
    else:
        okz = oz
    mb = params[0]
    stamp = ray * 2147483648  # mailbox keys are (ray, row): no reset between rays
    stx = _step(dx, ivx)
    sty = _step(dy, ivy)
    stz = _step(dz, ivz)
    cur_tmax = tmax  # tmax for the triangle tests: shrinks to the best hit
    # ---- start the DDA in the root grid over [t0, t1]
    lev = 0
    g = 0
    ta = t0
    tend = t1
    while True:  # (re)entered for every grid pushed; `ta`, `tend` give its t-range
        lox = grid_box[g, 0]
        loy = grid_box[g, 1]
        loz = grid_box[g, 2]
        nx = grid_dims[g, 0]
        ny = grid_dims[g, 1]
        nz = grid_dims[g, 2]
        first = grid_dims[g, 3]
        csx = (grid_box[g, 3] - lox) / nx
        csy = (grid_box[g, 4] - loy) / ny
        csz = (grid_box[g, 5] - loz) / nz
        cx = _cell_of(ox + ta * dx, lox, csx, nx)
        cy = _cell_of(oy + ta * dy, loy, csy, ny)
        cz = _cell_of(oz + ta * dz, loz, csz, nz)
        tmx = _cross(cx, lox, csx, ox, dx, ivx)
        tmy = _cross(cy, loy, csy, oy, dy, ivy)
        tmz = _cross(cz, loz, csz, oz, dz, ivz)
        tcur = ta
        last = False
        pushed = False
        while True:
            if tcur > widen(cur_tmax, slack):
                break
            # the cell's t-range is [tcur, t_out]
            if tmx <= tmy and tmx <= tmz:
                axis = 0
                t_out = tmx
            elif tmy <= tmz:
                axis = 1
                t_out = tmy
            else:
                axis = 2
                t_out = tmz
            if t_out >= tend:
                t_out = tend
                last = True
            cell = first + (cz * ny + cy) * nx + cx
            visits += 1
            t_in = tcur
            # advance this level to its next cell before descending or testing
            if not last:
                if axis == 0:
                    cx += stx
                    if cx < 0 or cx >= nx:
                        last = True
                    else:
                        tmx = _cross(cx, lox, csx, ox, dx, ivx)
                elif axis == 1:
                    cy += sty
                    if cy < 0 or cy >= ny:
                        last = True
                    else:
                        tmy = _cross(cy, loy, csy, oy, dy, ivy)
                else:
                    cz += stz
                    if cz < 0 or cz >= nz:
                        last = True
                    else:
                        tmz = _cross(cz, loz, csz, oz, dz, ivz)
            tcur = t_out
            c0 = cells[cell, 0]
            cn = cells[cell, 1]
            if cn < 0 and lev + 1 < MAX_LEVELS:  # the cell holds grid -cn-1
                si[lev, 0] = g
                si[lev, 1] = cx
                si[lev, 2] = cy
                si[lev, 3] = cz
                si[lev, 4] = 1 if last else 0
                sf[lev, 0] = tmx
                sf[lev, 1] = tmy
                sf[lev, 2] = tmz
                sf[lev, 3] = tend
                sf[lev, 4] = tcur
                lev += 1
                g = -cn - 1
                ta = t_in
                tend = t_out
                pushed = True
                break
            for q in range(c0, c0 + cn):
                j = items[q]
                if mb > 0:
                    slot = j & (mb - 1)
                    key = stamp + j
                    if mbox[slot] == key:
                        skips += 1
                        continue
                    mbox[slot] = key
                tests += 1
                t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, shx, shy, shz, tmin, cur_tmax)
                if t < INF:
                    p = prim_ids[j]
                    if mode == CLOSEST:
                        if closer(t, p, best_t, best_p):
                            best_t = t
                            best_p = p
                            bu = u
                            bv = v
                            cur_tmax = t
                    elif mode == ANY:
                        return t, p, u, v, visits, tests, skips, nh
                    else:
                        nh = _insert(buf_p, buf_t, nh, p, t)
                        if nh > buf_p.shape[0]:
                            return best_t, best_p, bu, bv, visits, tests, skips, nh
            while last and lev > 0:  # this grid is done: resume the parent's walk
                lev -= 1
                g = si[lev, 0]
                lox = grid_box[g, 0]
                loy = grid_box[g, 1]
                loz = grid_box[g, 2]
                nx = grid_dims[g, 0]
                ny = grid_dims[g, 1]
                nz = grid_dims[g, 2]
                first = grid_dims[g, 3]
                csx = (grid_box[g, 3] - lox) / nx
                csy = (grid_box[g, 4] - loy) / ny
                csz = (grid_box[g, 5] - loz) / nz
                cx = si[lev, 1]
                cy = si[lev, 2]
                cz = si[lev, 3]
                last = si[lev, 4] != 0
                tmx = sf[lev, 0]
                tmy = sf[lev, 1]
                tmz = sf[lev, 2]
                tend = sf[lev, 3]
                tcur = sf[lev, 4]
            if last:
                break
        if not pushed:
            break
    return best_t, best_p, bu, bv, visits, tests, skips, nh


@kernel
def _insert(buf_p, buf_t, nh, p, t):
    """Insert hit ``(p, t)`` into the prim-sorted list ``buf_p[:nh]`` unless ``p`` is already there;
    returns the new length (``len(buf_p) + 1`` when it does not fit)."""
    lo = 0
    hi = nh
    while lo < hi:
        mid = (lo + hi) >> 1
        if buf_p[mid] < p:
            lo = mid + 1
        else:
            hi = mid
    if lo < nh and buf_p[lo] == p:
        return nh
    if nh == buf_p.shape[0]:
        return nh + 1
    for k in range(nh, lo, -1):
        buf_p[k] = buf_p[k - 1]
        buf_t[k] = buf_t[k - 1]
    buf_p[lo] = p
    buf_t[lo] = t
    return nh + 1


@parallel_kernel
def closest(grid_box, grid_dims, cells, items, tris, prim_ids, params,
            O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v, counters):
    n = O.shape[0]
    want = counters.shape[0] > 0
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    scale = _scale(grid_box)
    for c in prange(n_chunks):
        mbox = np.full(max(params[0], 1), -1, np.int64)
        si = np.empty((MAX_LEVELS, 5), np.int64)
        sf = np.empty((MAX_LEVELS, 5))
        buf_p = np.empty(1, np.int64)
        buf_t = np.empty(1)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            bt, bp, bu, bv, visits, tests, skips, nh = _walk(
                grid_box, grid_dims, cells, items, tris, prim_ids, params, scale, i,
                O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2], TMIN[i], TMAX[i], CLOSEST,
                mbox, si, sf, buf_p, buf_t)
            out_t[i] = bt
            out_prim[i] = bp
            out_u[i] = bu
            out_v[i] = bv
            if want:
                counters[i, 0] = visits
                counters[i, 1] = tests
                counters[i, 2] = skips


@parallel_kernel
def any_hit(grid_box, grid_dims, cells, items, tris, prim_ids, params,
            O, D, TMIN, TMAX, out_prim, counters):
    n = O.shape[0]
    want = counters.shape[0] > 0
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    scale = _scale(grid_box)
    for c in prange(n_chunks):
        mbox = np.full(max(params[0], 1), -1, np.int64)
        si = np.empty((MAX_LEVELS, 5), np.int64)
        sf = np.empty((MAX_LEVELS, 5))
        buf_p = np.empty(1, np.int64)
        buf_t = np.empty(1)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            bt, bp, bu, bv, visits, tests, skips, nh = _walk(
                grid_box, grid_dims, cells, items, tris, prim_ids, params, scale, i,
                O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2], TMIN[i], TMAX[i], ANY,
                mbox, si, sf, buf_p, buf_t)
            out_prim[i] = bp
            if want:
                counters[i, 0] = visits
                counters[i, 1] = tests
                counters[i, 2] = skips


@parallel_kernel
def count(grid_box, grid_dims, cells, items, tris, prim_ids, params,
          O, D, TMIN, TMAX, out_count, counters):
    n = O.shape[0]
    want = counters.shape[0] > 0
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    scale = _scale(grid_box)
    for c in prange(n_chunks):
        mbox = np.full(max(params[0], 1), -1, np.int64)
        si = np.empty((MAX_LEVELS, 5), np.int64)
        sf = np.empty((MAX_LEVELS, 5))
        buf_p = np.empty(16, np.int64)
        buf_t = np.empty(16)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            bt, bp, bu, bv, visits, tests, skips, nh = _walk(
                grid_box, grid_dims, cells, items, tris, prim_ids, params, scale, i,
                O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2], TMIN[i], TMAX[i], ALL,
                mbox, si, sf, buf_p, buf_t)
            while nh > buf_p.shape[0]:  # more distinct hits than the buffers hold: grow, walk again
                buf_p = np.empty(2 * buf_p.shape[0], np.int64)
                buf_t = np.empty(2 * buf_t.shape[0])
                mbox[:] = -1
                bt, bp, bu, bv, visits, tests, skips, nh = _walk(
                    grid_box, grid_dims, cells, items, tris, prim_ids, params, scale, i,
                    O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2], TMIN[i], TMAX[i], ALL,
                    mbox, si, sf, buf_p, buf_t)
            out_count[i] = nh
            if want:
                counters[i, 0] = visits
                counters[i, 1] = tests
                counters[i, 2] = skips


@parallel_kernel
def fill(grid_box, grid_dims, cells, items, tris, prim_ids, params,
         O, D, TMIN, TMAX, offsets, out_prim, out_t):
    n = O.shape[0]
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    scale = _scale(grid_box)
    for c in prange(n_chunks):
        mbox = np.full(max(params[0], 1), -1, np.int64)
        si = np.empty((MAX_LEVELS, 5), np.int64)
        sf = np.empty((MAX_LEVELS, 5))
        buf_p = np.empty(16, np.int64)
        buf_t = np.empty(16)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            start = offsets[i]
            end = offsets[i + 1]
            if end == start:
                continue
            bt, bp, bu, bv, visits, tests, skips, nh = _walk(
                grid_box, grid_dims, cells, items, tris, prim_ids, params, scale, i,
                O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2], TMIN[i], TMAX[i], ALL,
                mbox, si, sf, buf_p, buf_t)
            while nh > buf_p.shape[0]:  # more distinct hits than the buffers hold: grow, walk again
                buf_p = np.empty(2 * buf_p.shape[0], np.int64)
                buf_t = np.empty(2 * buf_t.shape[0])
                mbox[:] = -1
                bt, bp, bu, bv, visits, tests, skips, nh = _walk(
                    grid_box, grid_dims, cells, items, tris, prim_ids, params, scale, i,
                    O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2], TMIN[i], TMAX[i], ALL,
                    mbox, si, sf, buf_p, buf_t)
            k = min(nh, end - start)
            for q in range(k):
                out_prim[start + q] = buf_p[q]
                out_t[start + q] = buf_t[q]
            sort_hits(out_t, out_prim, start, start + k)
