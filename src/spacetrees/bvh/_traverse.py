"""BVH traversal kernels: ordered, stack-based, rays in parallel chunks.

At an interior node both children's boxes are tested against ``[tmin, best_t]``; the nearer child is
visited first and the farther one pushed with its entry distance, so that it is skipped on pop when a
closer hit has been found meanwhile. The stack is sized from the tree's depth bound
(``STACK_SIZE > max_depth``): at most one entry is pushed per level.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import RAY_CHUNK, parallel_kernel
from .._geometry import INF, closer, ray_setup, ray_slack, slab, sort_hits, tri_hit, widen

#: Traversal stack entries; the builder caps ``max_depth`` below this.
STACK_SIZE = 128


@parallel_kernel
def closest(bounds, meta, tris, prim_ids, O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v, counters):
    n = O.shape[0]
    want = counters.shape[0] > 0
    empty = bounds.shape[0] == 0
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    scale = _scale(bounds)
    for c in prange(n_chunks):
        stack = np.empty(STACK_SIZE, np.int32)
        stack_t = np.empty(STACK_SIZE)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            best_t = INF
            best_p = -1
            bu = 0.0
            bv = 0.0
            visits = 0
            tests = 0
            tmin = TMIN[i]
            tmax = TMAX[i]
            ox = O[i, 0]
            oy = O[i, 1]
            oz = O[i, 2]
            dx = D[i, 0]
            dy = D[i, 1]
            dz = D[i, 2]
            ix = 1.0 / dx
            iy = 1.0 / dy
            iz = 1.0 / dz
            ok = (tmin <= tmax) and not empty
            slack = ray_slack(ox, oy, oz, dx, dy, dz, scale)
            if ok:
                visits += 1
                ok, tn = slab(bounds, 0, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
            if ok:
                kx, ky, kz, sx, sy, sz = ray_setup(dx, dy, dz)
                okx = O[i, kx]
                oky = O[i, ky]
                okz = O[i, kz]
                node = 0
                sp = 0
                while True:
                    cnt = meta[node, 1]
                    first = meta[node, 0]
                    if cnt > 0:
                        for j in range(first, first + cnt):
                            tests += 1
                            t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                            if t < INF:
                                p = prim_ids[j]
                                if closer(t, p, best_t, best_p):
                                    best_t = t
                                    best_p = p
                                    bu = u
                                    bv = v
                                    tmax = t
                    else:
                        visits += 2
                        h0, t0 = slab(bounds, first, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
                        h1, t1 = slab(bounds, first + 1, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
                        if h0 and h1:
                            if t1 < t0:
                                stack[sp] = first
                                stack_t[sp] = t0
                                node = first + 1
                            else:
                                stack[sp] = first + 1
                                stack_t[sp] = t1
                                node = first
                            sp += 1
                            continue
                        elif h0:
                            node = first
                            continue
                        elif h1:
                            node = first + 1
                            continue
                    # pop the next node that may still hold a closer hit
                    found = False
                    while sp > 0:
                        sp -= 1
                        if stack_t[sp] <= widen(tmax, slack):
                            node = stack[sp]
                            found = True
                            break
                    if not found:
                        break
            out_t[i] = best_t
            out_prim[i] = best_p
            out_u[i] = bu
            out_v[i] = bv
            if want:
                counters[i, 0] = visits
                counters[i, 1] = tests
                counters[i, 2] = 0


@parallel_kernel
def any_hit(bounds, meta, tris, prim_ids, O, D, TMIN, TMAX, out_prim, counters):
    n = O.shape[0]
    want = counters.shape[0] > 0
    empty = bounds.shape[0] == 0
    n_chunks = (n + RAY_CHUNK - 1) // RAY_CHUNK
    scale = _scale(bounds)
    for c in prange(n_chunks):
        stack = np.empty(STACK_SIZE, np.int32)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            found_p = -1
            visits = 0
            tests = 0
            tmin = TMIN[i]
            tmax = TMAX[i]
            ox = O[i, 0]
            oy = O[i, 1]
            oz = O[i, 2]
            dx = D[i, 0]
            dy = D[i, 1]
            dz = D[i, 2]
            ix = 1.0 / dx
            iy = 1.0 / dy
            iz = 1.0 / dz
            ok = (tmin <= tmax) and not empty
            slack = ray_slack(ox, oy, oz, dx, dy, dz, scale)
            if ok:
                visits += 1
                ok, tn = slab(bounds, 0, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
            if ok:
                kx, ky, kz, sx, sy, sz = ray_setup(dx, dy, dz)
                okx = O[i, kx]
                oky = O[i, ky]
                okz = O[i, kz]
                node = 0
                sp = 0
                while True:
                    cnt = meta[node, 1]
                    first = meta[node, 0]
                    if cnt > 0:
                        for j in range(first, first + cnt):
                            tests += 1
                            t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                            if t < INF:
                                found_p = prim_ids[j]
                                break
                        if found_p >= 0:
                            break
                    else:
                        visits += 2
                        h0, t0 = slab(bounds, first, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
                        h1, t1 = slab(bounds, first + 1, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
                        if h0 and h1:
                            if t1 < t0:
                                stack[sp] = first
                                node = first + 1
                            else:
                                stack[sp] = first + 1
                                node = first
                            sp += 1
                            continue
                        elif h0:
                            node = first
                            continue
                        elif h1:
                            node = first + 1
                            continue
                    if sp == 0:
                        break
                    sp -= 1
                    node = stack[sp]
            out_prim[i] = found_p
            if want:
                counters[i, 0] = visits
                counters[i, 1] = tests
                counters[i, 2] = 0


@parallel_kernel
def count(bounds, meta, tris, prim_ids, O, D, TMIN, TMAX, out_count, counters):
    n = O.shape[0]
    want = counters.shape[0] > 0
    for i in prange(n):
        hits, visits, tests = _walk_all(bounds, meta, tris, prim_ids, O, D, TMIN, TMAX, i, out_count, out_count, 0, False)
        out_count[i] = hits
        if want:
            counters[i, 0] = visits
            counters[i, 1] = tests
            counters[i, 2] = 0


@parallel_kernel
def fill(bounds, meta, tris, prim_ids, O, D, TMIN, TMAX, offsets, out_prim, out_t):
    n = O.shape[0]
    for i in prange(n):
        if offsets[i + 1] > offsets[i]:
            _walk_all(bounds, meta, tris, prim_ids, O, D, TMIN, TMAX, i, out_prim, out_t, offsets[i], True)
            sort_hits(out_t, out_prim, offsets[i], offsets[i + 1])


from .._config import kernel  # noqa: E402


@kernel
def _scale(bounds):
    """Largest absolute coordinate of the root box (0 for an empty tree)."""
    if bounds.shape[0] == 0:
        return 0.0
    s = 0.0
    for q in range(6):
        s = max(s, abs(np.float64(bounds[0, q])))
    return s


@kernel
def _walk_all(bounds, meta, tris, prim_ids, O, D, TMIN, TMAX, i, out_prim, out_t, offset, write):
    """Visit every leaf the ray meets; count hits, or write them from ``offset`` when ``write``."""
    hits = 0
    visits = 0
    tests = 0
    tmin = TMIN[i]
    tmax = TMAX[i]
    if bounds.shape[0] == 0 or not (tmin <= tmax):
        return 0, 0, 0
    ox = O[i, 0]
    oy = O[i, 1]
    oz = O[i, 2]
    ix = 1.0 / D[i, 0]
    iy = 1.0 / D[i, 1]
    iz = 1.0 / D[i, 2]
    slack = ray_slack(ox, oy, oz, D[i, 0], D[i, 1], D[i, 2], _scale(bounds))
    visits += 1
    ok, tn = slab(bounds, 0, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
    if not ok:
        return 0, visits, 0
    kx, ky, kz, sx, sy, sz = ray_setup(D[i, 0], D[i, 1], D[i, 2])
    okx = O[i, kx]
    oky = O[i, ky]
    okz = O[i, kz]
    stack = np.empty(STACK_SIZE, np.int32)
    sp = 0
    node = 0
    while True:
        cnt = meta[node, 1]
        first = meta[node, 0]
        if cnt > 0:
            for j in range(first, first + cnt):
                tests += 1
                t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                if t < INF:
                    if write:
                        out_prim[offset + hits] = prim_ids[j]
                        out_t[offset + hits] = t
                    hits += 1
        else:
            visits += 2
            h0, t0 = slab(bounds, first, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
            h1, t1 = slab(bounds, first + 1, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
            if h0 and h1:
                stack[sp] = first + 1
                sp += 1
                node = first
                continue
            elif h0:
                node = first
                continue
            elif h1:
                node = first + 1
                continue
        if sp == 0:
            break
        sp -= 1
        node = stack[sp]
    return hits, visits, tests
