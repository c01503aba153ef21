"""Ray traversal of the BVH's rows through sphere or oriented-box volumes (see :mod:`._volumes`).

The same ordered stack walk as :mod:`._traverse`, but each child slot is tested with its fitted
volume instead of its box: a ray/sphere test (the quadratic, entry distance ``-b - sqrt(disc)``) or a
ray/OBB test (the ray carried into the box's frame, then the slab test against ``[-h, h]``). Both are
conservative: volumes are padded (``_volumes.PAD``), entry distances are rounded down and exit
distances up by the ray's slack, and NaNs from ``0 * inf`` are dropped by the comparison order.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import RAY_CHUNK, inline_kernel, parallel_kernel
from .._kernels.floats import INF, SLAB_SCALE, widen
from .._kernels.hits import no_hit, sort_hits, take_closer
from .._kernels.queries import ANY, CLOSEST, FILL, count_work, record
from .._kernels.rays import ray_begin, ray_watertight
from .._kernels.triangles import tri_hit
from ._traverse import STACK_SIZE, WIDTH, _scale
from ._volumes import MIXED, SPHERE


@inline_kernel
def ray_sphere(spheres, v, ox, oy, oz, dx, dy, dz, tmin, tmax, slack):
    """Conservative ray/sphere test of volume ``v``: ``(hit, entry distance)`` within ``[tmin, tmax]``."""
    r = spheres[v, 3]
    if r < 0.0:
        return False, INF
    px = ox - spheres[v, 0]
    py = oy - spheres[v, 1]
    pz = oz - spheres[v, 2]
    a = dx * dx + dy * dy + dz * dz
    b = px * dx + py * dy + pz * dz
    # c = |p|^2 - r^2 written as (|p| - r)(|p| + r) keeps its sign exact for distant spheres
    pn = np.sqrt(px * px + py * py + pz * pz)
    c = (pn - r) * (pn + r)
    disc = b * b - a * c
    # relative rounding of disc is a few ulps of b^2 and a c: accept within that
    tol = 8e-16 * (b * b + abs(a * c))
    if disc < -tol:
        return False, INF
    sq = np.sqrt(max(disc, 0.0) + tol)
    t0 = (-b - sq) / a
    t1 = (-b + sq) / a
    t0 = t0 - abs(t0) * 1e-12 - slack
    t1 = t1 + abs(t1) * 1e-12 + slack
    if t0 < tmin:
        t0 = tmin
    if t1 > tmax:
        t1 = tmax
    return t0 <= t1, t0


@inline_kernel
def ray_obb(obbs, v, ox, oy, oz, dx, dy, dz, tmin, tmax, slack):
    """Conservative ray/OBB test of volume ``v``: the ray in the box frame, then slabs ``[-h, h]``."""
    px = ox - obbs[v, 0]
    py = oy - obbs[v, 1]
    pz = oz - obbs[v, 2]
    t0 = tmin
    t1 = INF
    for k in range(3):
        ax = obbs[v, 3 + 3 * k]
        ay = obbs[v, 4 + 3 * k]
        az = obbs[v, 5 + 3 * k]
        h = obbs[v, 12 + k]
        o = ax * px + ay * py + az * pz
        d = ax * dx + ay * dy + az * dz
        inv = 1.0 / d
        a = (-h - o) * inv
        b = (h - o) * inv
        lo = a if a < b else b
        hi = b if a < b else a
        if lo != lo:  # 0 * inf: the ray lies in the slab's plane
            lo = -INF
        if hi != hi:
            hi = INF
        t0 = lo if lo > t0 else t0
        t1 = hi if hi < t1 else t1
    t1 = t1 * SLAB_SCALE + slack
    t0 = t0 - abs(t0) * 1e-12 - slack if t0 > tmin else tmin
    if t1 > tmax:
        t1 = tmax
    return t0 <= t1, t0


@inline_kernel
def _test(vkind, vrefs, spheres, obbs, v, ox, oy, oz, dx, dy, dz, tmin, tmax, slack):
    """Test volume ``v`` of kind ``vkind``; for ``MIXED`` (volume types per level, :mod:`._mixed`) the
    kind is ``vrefs[v, 2]`` and boxes are stored as axis-aligned OBBs."""
    if vkind == SPHERE or (vkind == MIXED and vrefs[v, 2] == SPHERE):
        return ray_sphere(spheres, v, ox, oy, oz, dx, dy, dz, tmin, tmax, slack)
    return ray_obb(obbs, v, ox, oy, oz, dx, dy, dz, tmin, tmax, slack)


@inline_kernel
def _walk(root, tris, prim_ids, vkind, vrefs, spheres, obbs, O, D, TMIN, TMAX, i, scale, mode, out_prim, out_t,
          offset, stack_v, stack_t, hit_t, hit_v):
    """Ordered stack walk of ray ``i`` over volume ids (root ``len(vrefs) - 1``); see
    :func:`spacetrees.bvh._traverse._walk` for the modes. Returns ``(t, prim, u, v, hits, visits, tests)``."""
    W = WIDTH
    best_t, best_p, bu, bv, hits, visits, tests, _ = no_hit()
    tmin, tmax, ox, oy, oz, dx, dy, dz, ix, iy, iz, slack = ray_begin(O, D, TMIN, TMAX, i, scale)
    kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(ox, oy, oz, dx, dy, dz)
    rootv = vrefs.shape[0] - 1
    ok = tmin <= tmax and vrefs[rootv, 1] >= 0
    if ok:
        visits += 1
        ok, t0 = _test(vkind, vrefs, spheres, obbs, rootv, ox, oy, oz, dx, dy, dz, tmin, tmax, slack)
    if ok:
        cur = rootv
        sp = 0
        done = False
        while True:
            idx = vrefs[cur, 0]
            cnt = vrefs[cur, 1]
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
                nh = 0
                limit = widen(tmax, slack)
                for s in range(W):
                    c = W * idx + s
                    if vrefs[c, 1] < 0:
                        continue
                    hit, t0 = _test(vkind, vrefs, spheres, obbs, c, ox, oy, oz, dx, dy, dz, tmin, limit, slack)
                    if hit:
                        q = nh
                        while q > 0 and hit_t[q - 1] > t0:
                            hit_t[q] = hit_t[q - 1]
                            hit_v[q] = hit_v[q - 1]
                            q -= 1
                        hit_t[q] = t0
                        hit_v[q] = c
                        nh += 1
                if nh > 0:
                    for q in range(nh - 1, 0, -1):
                        stack_v[sp] = hit_v[q]
                        stack_t[sp] = hit_t[q]
                        sp += 1
                    cur = hit_v[0]
                    continue
            found = False
            limit = widen(tmax, slack)
            while sp > 0:
                sp -= 1
                if mode != CLOSEST or stack_t[sp] <= limit:
                    cur = stack_v[sp]
                    found = True
                    break
            if not found:
                break
    return best_t, best_p, bu, bv, hits, visits, tests


@parallel_kernel
def query(root, tris, prim_ids, vkind, vrefs, spheres, obbs, O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v,
          offsets, counters):
    """Every query of :mod:`spacetrees._kernels.queries` over sphere (``vkind = SPHERE``) or OBB
    volumes, rays in parallel chunks of ``RAY_CHUNK``."""
    n = O.shape[0]
    scale = _scale(root)
    for c in prange((n + RAY_CHUNK - 1) // RAY_CHUNK):
        stack_v = np.empty(STACK_SIZE, np.int64)
        stack_t = np.empty(STACK_SIZE)
        hit_t = np.empty(WIDTH)
        hit_v = np.empty(WIDTH, np.int64)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            offset = 0
            if mode == FILL:
                offset = offsets[i]
                if offsets[i + 1] == offset:
                    continue
            t, p, u, v, hits, visits, tests = _walk(root, tris, prim_ids, vkind, vrefs, spheres, obbs, O, D, TMIN,
                                                    TMAX, i, scale, mode, out_prim, out_t, offset,
                                                    stack_v, stack_t, hit_t, hit_v)
            if mode == FILL:
                sort_hits(out_t, out_prim, offset, offsets[i + 1])
            record(mode, i, t, p, u, v, hits, out_t, out_prim, out_u, out_v)
            count_work(counters, i, visits, tests, 0)
