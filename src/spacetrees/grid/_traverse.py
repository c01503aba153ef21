"""Grid traversal kernels: the 3-D DDA of Amanatides and Woo, nested, with cell bounds and a mailbox.

J. Amanatides and A. Woo, "A Fast Voxel Traversal Algorithm for Ray Tracing", Eurographics 1987.
The ray is clipped to the root grid's box; traversal starts in the cell holding the entry point (or
the origin, when it lies inside) and steps to the face neighbour whose boundary plane the ray crosses
first. The per-ray, per-grid constants (step, flat index step, exit index, boundary offset) are set up
once per grid; a step updates one cell coordinate and the flat cell index, and recomputes the crossed
axis' next boundary distance from the cell index (``(lo + (i + off) * cs - o) / d``) rather than
accumulating it, so no drift builds up over long walks. A cell that holds a finer grid (nested grids)
is entered by pushing the current DDA state on a stack bounded by :data:`MAX_LEVELS` and starting a
DDA in the child over the part of the parent cell's t-range inside the child's box (which covers only
the cell's triangles: a ray that misses it skips the whole child grid with one box test).

Occupancy: a bit per cell (``occupied``, 1/32 of the cell array, so it stays in cache) says whether
the cell is empty; the cell's entry is only loaded for the few cells that are not.

Cell bounds: every non-empty cell stores the bounding box of its triangles clipped to the (padded)
cell, and the ray is slab-tested against it (conservatively, as the BVH tests its boxes) before the
cell's triangles are: a ray that crosses a cell but misses the part of it the triangles occupy tests
none of them. The triangles themselves are stored in first-reference (cell) order, so that a cell's
triangles are (mostly) consecutive rows.

Closest hit: a cell is visited only while its entry distance is ``<= widen(best_t, slack)``; a hit
found in a cell but lying beyond that cell's exit ("the ray hit the object, but not in this cell")
is kept as the current best, and the walk continues until the next cell starts beyond it (the
lecture's "be careful" rule). Any hit stops at the first hit in ``[tmin, tmax]``. All hits walk every
cell up to ``tmax`` and keep each triangle once (a sorted per-ray list), whatever the mailbox did.

Mailbox: a direct-mapped cache of the last tested triangle rows, ``params[0]`` entries (a power of
two; 0 disables it), allocated once per chunk of rays and so private to the thread tracing them: it
works with rays in parallel and costs no memory per triangle. Entries are keyed by ``(ray index,
row)``, so nothing is reset between rays; rows of a cell are (nearly) consecutive, so their low bits
rarely collide.

Compilation: the walk is written once, in one serial kernel, :func:`_trace_chunk`, that traces a
chunk of rays in any of the three modes; one parallel kernel, :func:`_trace`, splits the rays into
chunks and calls it, and the four entry points (:func:`closest`, :func:`any_hit`, :func:`count`,
:func:`fill`) are plain functions that call :func:`_trace` with their mode and empty arrays for the
outputs they do not write. The mode is a plain ``int64``, not a literal, so that Numba does not
specialise the walk per query kind (the mode tests sit off the per-cell path): the walk and the
parallel lowering are compiled once per storage dtype for all four queries. The walk itself stays
out of the parallel lowering, which is slow on a large loop body; it costs one call per chunk of
:data:`RAY_CHUNK` rays.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._kernels import queries
from .._config import RAY_CHUNK, inline_kernel, kernel, parallel_kernel
from .._kernels.floats import INF, t_err, widen
from .._kernels.hits import no_hit, sort_hits, take_closer
from .._kernels.queries import count_work, record
from .._kernels.rays import ray_begin, ray_watertight
from .._kernels.triangles import tri_hit
from .._kernels.volumes import ray_interval_box, slab

#: Grid levels a walk can descend through (root included); builders cap ``max_depth`` below it.
MAX_LEVELS = 24
#: ``cells`` value of an empty cell; a value ``<= CHILD0`` holds the finer grid ``CHILD0 - value``.
EMPTY = -1
CHILD0 = -2
CLOSEST = 0
ANY = 1
ALL = 2  # == spacetrees._kernels.queries.COUNT (record() writes the count for it)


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
def _cell_of(p, lo, inv_cs, n):
    """Index of the cell holding coordinate ``p`` along one axis (``inv_cs`` = 1 / cell size),
    clamped to ``[0, n-1]``. Rounding can put a point within an ulp of a boundary in the neighbour
    cell; the walk then starts there, over a sliver of t-range, and every triangle of that sliver is
    also listed by the neighbour (cells are binned with padded boxes), so no hit is lost."""
    x = np.floor((p - lo) * inv_cs)
    if not x >= 0.0:  # also catches NaN
        return 0
    if x >= n - 1:
        return n - 1
    return int(x)


@inline_kernel
def _step(d, inv):
    """DDA step along one axis: +1, -1, or 0 when the ray is parallel to it (``1/d`` infinite)."""
    if d > 0.0 and inv < INF:
        return 1
    if d < 0.0 and inv > -INF:
        return -1
    return 0


@inline_kernel
def _next_t(c, off, lo, cs, o, inv, st):
    """Distance at which the ray leaves cell ``c`` along one axis (``inf`` when parallel to it):
    the boundary ``lo + (c + off) * cs`` with ``off = 1`` stepping up, ``0`` stepping down."""
    if st == 0:
        return INF
    return (lo + (c + off) * cs - o) * inv


@inline_kernel
def _exit_index(n, st):
    """Cell index at which a walk stepping by ``st`` leaves a grid of ``n`` cells (never, for 0)."""
    if st > 0:
        return n
    if st < 0:
        return -1
    return -2


@inline_kernel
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


@kernel
def _trace_chunk(grid_box, grid_dims, cells, occupied, list_start, list_box, items, tris, prim_ids, params, grid_cs,
                 scale, O, D, TMIN, TMAX, i0, i1, mode, out_t, out_prim, out_u, out_v, counters,
                 offsets, fill_prim, fill_t):
    """Trace rays ``i0 .. i1-1`` through the (nested) grid in ``mode`` and write their results.

    ``CLOSEST`` writes ``out_t, out_prim, out_u, out_v``; ``ANY`` writes ``out_prim``; ``ALL``
    writes the number of distinct hits to ``out_prim`` when ``offsets`` is empty, else the hits of
    ray ``i`` (sorted by ``t``, then prim) to ``fill_prim/fill_t[offsets[i]:offsets[i+1]]``.
    ``counters`` (``(n, 3)`` or ``(0, 3)``) gets cells visited, tests and mailbox skips.

    The walk is written out in the ray loop rather than in a helper: an inlined helper taking the
    layout arrays makes Numba reference-count each of them on every call (two atomic operations per
    array per ray, about as long as the whole walk of a ray that crosses a few empty cells).
    """
    filling = offsets.shape[0] > 0
    mb = params[0]
    mbox = np.full(max(mb, 1), -1, np.int64)
    si = np.empty((MAX_LEVELS, 6), np.int64)
    sf = np.empty((MAX_LEVELS, 5))
    cap = 16 if mode == ALL else 1
    buf_p = np.empty(cap, np.int64)
    buf_t = np.empty(cap)
    have_grid = grid_box.shape[0] > 0
    for i in range(i0, i1):
        if filling and offsets[i + 1] == offsets[i]:
            continue
        tmin = TMIN[i]
        tmax = TMAX[i]
        while True:  # one walk (again only when the ALL buffers overflowed)
            best_t, best_p, bu, bv, nh, visits, tests, skips = no_hit()
            if not (have_grid and tmin <= tmax):
                break
            _, _, ox, oy, oz, dx, dy, dz, ivx, ivy, ivz, slack = ray_begin(O, D, TMIN, TMAX, i, scale)
            _, t0, t1 = ray_interval_box((grid_box[0, 0], grid_box[0, 1], grid_box[0, 2]),
                                         (grid_box[0, 3], grid_box[0, 4], grid_box[0, 5]),
                                         ox, oy, oz, ivx, ivy, ivz, tmin, tmax, slack)
            if not t0 <= t1:
                break
            kx, ky, kz, shx, shy, shz, okx, oky, okz = ray_watertight(ox, oy, oz, dx, dy, dz)
            stamp = i * 2147483648  # mailbox keys are (ray, row): no reset between rays
            stx = _step(dx, ivx)
            sty = _step(dy, ivy)
            stz = _step(dz, ivz)
            offx = 1 if stx > 0 else 0
            offy = 1 if sty > 0 else 0
            offz = 1 if stz > 0 else 0
            cur_tmax = tmax  # tmax for the triangle and cell-bounds tests: shrinks to the best hit
            limit = widen(tmax, slack)  # cells starting beyond this are not visited
            done = False  # any hit found, or the ALL buffers are full
            # DDA state of the grid being walked (saved in si/sf when a child grid is entered)
            lev = 0
            g = 0
            ta = t0
            tend = t1
            fresh = True
            cx = 0
            cy = 0
            cz = 0
            cell = 0
            last = False
            tmx = INF
            tmy = INF
            tmz = INF
            tcur = t0
            while True:  # (re)entered for every grid pushed or resumed
                lox = grid_box[g, 0]
                loy = grid_box[g, 1]
                loz = grid_box[g, 2]
                nx = grid_dims[g, 0]
                ny = grid_dims[g, 1]
                nz = grid_dims[g, 2]
                csx = grid_cs[g, 0]
                csy = grid_cs[g, 1]
                csz = grid_cs[g, 2]
                ex = _exit_index(nx, stx)
                ey = _exit_index(ny, sty)
                ez = _exit_index(nz, stz)
                fsy = sty * nx
                fsz = stz * nx * ny
                if fresh:  # start the DDA of grid g over [ta, tend]
                    cx = _cell_of(ox + ta * dx, lox, grid_cs[g, 3], nx)
                    cy = _cell_of(oy + ta * dy, loy, grid_cs[g, 4], ny)
                    cz = _cell_of(oz + ta * dz, loz, grid_cs[g, 5], nz)
                    tmx = _next_t(cx, offx, lox, csx, ox, ivx, stx)
                    tmy = _next_t(cy, offy, loy, csy, oy, ivy, sty)
                    tmz = _next_t(cz, offz, loz, csz, oz, ivz, stz)
                    cell = grid_dims[g, 3] + (cz * ny + cy) * nx + cx
                    tcur = ta
                    last = False
                    fresh = False
                stop = False
                while True:
                    if tcur > limit:
                        stop = True
                        break
                    # the cell's t-range is [tcur, t_out]; then advance this level to its next cell
                    cur = cell
                    t_in = tcur
                    if tmx <= tmy and tmx <= tmz:
                        t_out = tmx
                        if t_out >= tend:
                            t_out = tend
                            last = True
                        else:
                            cx += stx
                            if cx == ex:
                                last = True
                            else:
                                cell += stx
                                tmx = _next_t(cx, offx, lox, csx, ox, ivx, stx)
                    elif tmy <= tmz:
                        t_out = tmy
                        if t_out >= tend:
                            t_out = tend
                            last = True
                        else:
                            cy += sty
                            if cy == ey:
                                last = True
                            else:
                                cell += fsy
                                tmy = _next_t(cy, offy, loy, csy, oy, ivy, sty)
                    else:
                        t_out = tmz
                        if t_out >= tend:
                            t_out = tend
                            last = True
                        else:
                            cz += stz
                            if cz == ez:
                                last = True
                            else:
                                cell += fsz
                                tmz = _next_t(cz, offz, loz, csz, oz, ivz, stz)
                    tcur = t_out
                    visits += 1
                    r = cells[cur] if (occupied[cur >> 3] >> (cur & 7)) & 1 else EMPTY
                    if r >= 0:  # a list: test the cell's bounds, then its triangles
                        hit_box, tn = slab(list_box, r, ox, oy, oz, ivx, ivy, ivz, tmin, cur_tmax, slack)
                        if hit_box:
                            for q in range(list_start[r], list_start[r + 1]):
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
                                        best_t, best_p, bu, bv, cur_tmax = take_closer(t, p, u, v, best_t, best_p, bu,
                                                                                       bv, cur_tmax)
                                        limit = widen(cur_tmax, slack)
                                    elif mode == ANY:
                                        best_t = t
                                        best_p = p
                                        bu = u
                                        bv = v
                                        done = True
                                        break
                                    else:
                                        nh = _insert(buf_p, buf_t, nh, p, t)
                                        if nh > buf_p.shape[0]:
                                            done = True
                                            break
                            if done:
                                stop = True
                                break
                    elif r <= CHILD0 and lev + 1 < MAX_LEVELS:  # the cell holds a finer grid: walk it first
                        # (over the part of the cell's t-range inside the child's box)
                        gc = CHILD0 - r
                        inside, ca, cb = ray_interval_box(
                            (grid_box[gc, 0], grid_box[gc, 1], grid_box[gc, 2]),
                            (grid_box[gc, 3], grid_box[gc, 4], grid_box[gc, 5]),
                            ox, oy, oz, ivx, ivy, ivz, t_in, t_out, slack)
                        if not inside:
                            if last:
                                break
                            continue
                        si[lev, 0] = g
                        si[lev, 1] = cx
                        si[lev, 2] = cy
                        si[lev, 3] = cz
                        si[lev, 4] = cell
                        si[lev, 5] = 1 if last else 0
                        sf[lev, 0] = tmx
                        sf[lev, 1] = tmy
                        sf[lev, 2] = tmz
                        sf[lev, 3] = tend
                        sf[lev, 4] = tcur
                        lev += 1
                        g = gc
                        ta = max(t_in, ca - t_err(ca, slack))
                        tend = min(t_out, cb)
                        fresh = True
                        break
                    if last:
                        break
                if stop:
                    break
                if fresh:
                    continue
                # this grid is done: resume the nearest enclosing walk that has cells left
                resumed = False
                while lev > 0:
                    lev -= 1
                    g = si[lev, 0]
                    cx = si[lev, 1]
                    cy = si[lev, 2]
                    cz = si[lev, 3]
                    cell = si[lev, 4]
                    last = si[lev, 5] != 0
                    tmx = sf[lev, 0]
                    tmy = sf[lev, 1]
                    tmz = sf[lev, 2]
                    tend = sf[lev, 3]
                    tcur = sf[lev, 4]
                    if not last:
                        resumed = True
                        break
                if not resumed:
                    break
            if nh <= buf_p.shape[0]:
                break
            # more distinct hits than the buffers hold: grow them and walk again
            buf_p = np.empty(2 * buf_p.shape[0], np.int64)
            buf_t = np.empty(2 * buf_t.shape[0])
            mbox[:] = -1
        if filling:
            start = offsets[i]
            k = min(nh, offsets[i + 1] - start)
            for q in range(k):
                fill_prim[start + q] = buf_p[q]
                fill_t[start + q] = buf_t[q]
            sort_hits(fill_t, fill_prim, start, start + k)
        else:  # (the walk's ALL is the queries' COUNT)
            record(mode, i, best_t, best_p, bu, bv, nh, out_t, out_prim, out_u, out_v)
        count_work(counters, i, visits, tests, skips)


@parallel_kernel
def _trace(grid_box, grid_dims, cells, occupied, list_start, list_box, items, tris, prim_ids, params, grid_cs,
           O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v, counters, offsets, fill_prim, fill_t):
    """Trace every ray in ``mode``, chunks of :data:`RAY_CHUNK` rays in parallel (see :func:`_trace_chunk`)."""
    n = O.shape[0]
    scale = _scale(grid_box)
    for c in prange((n + RAY_CHUNK - 1) // RAY_CHUNK):
        _trace_chunk(grid_box, grid_dims, cells, occupied, list_start, list_box, items, tris, prim_ids, params, grid_cs,
                     scale, O, D, TMIN, TMAX, c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK), mode,
                     out_t, out_prim, out_u, out_v, counters, offsets, fill_prim, fill_t)


# The entry points (the Accelerator convention): the query's mode and empty arrays for the outputs it
# does not write, all of the types of the real ones, so that the four share one compiled _trace.
_NO_I = np.zeros(0, np.int64)
_NO_F = np.zeros(0)
_NO_COUNTERS = np.zeros((0, 3), np.int64)


def query(grid_box, grid_dims, cells, occupied, list_start, list_box, items, tris, prim_ids, params, grid_cs,
          O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v, offsets, counters):
    """The :mod:`spacetrees._kernels.queries` entry point: :func:`_trace` in the walk's own mode
    (``COUNT`` and ``FILL`` are both its ``ALL`` walk, which fills when given ``offsets``)."""
    L = (grid_box, grid_dims, cells, occupied, list_start, list_box, items, tris, prim_ids, params, grid_cs,
         O, D, TMIN, TMAX)
    if mode == queries.FILL:
        _trace(*L, ALL, _NO_F, _NO_I, _NO_F, _NO_F, _NO_COUNTERS, offsets, out_prim, out_t)
    elif mode == queries.COUNT:
        _trace(*L, ALL, _NO_F, out_prim, _NO_F, _NO_F, counters, _NO_I, _NO_I, _NO_F)
    else:
        _trace(*L, CLOSEST if mode == queries.CLOSEST else ANY, out_t, out_prim, out_u, out_v, counters, _NO_I, _NO_I,
               _NO_F)
