"""Brute-force kernels: each ray against every triangle, rays in parallel."""

from __future__ import annotations

from numba import prange

from .._config import parallel_kernel
from .._kernels.floats import INF
from .._kernels.hits import sort_hits, take_closer
from .._kernels.queries import ANY, CLOSEST, FILL, count_work, record
from .._kernels.rays import ray_watertight
from .._kernels.triangles import tri_hit


@parallel_kernel
def query(tris, O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v, offsets, counters):
    """Every query of :mod:`spacetrees._kernels.queries`: each ray against every triangle."""
    n = O.shape[0]
    m = tris.shape[0]
    for i in prange(n):
        best_t = INF
        best_p = -1
        bu = 0.0
        bv = 0.0
        hits = 0
        tests = 0
        tmin = TMIN[i]
        tmax = TMAX[i]
        k = 0
        end = 0
        if mode == FILL:
            k = offsets[i]
            end = offsets[i + 1]
        if tmin <= tmax and (mode != FILL or k < end):
            kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2])
            for j in range(m):
                tests += 1
                t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                if t < INF:
                    if mode == CLOSEST:
                        best_t, best_p, bu, bv, tmax = take_closer(t, j, u, v, best_t, best_p, bu, bv, tmax)
                    elif mode == ANY:
                        best_p = j
                        break
                    else:
                        if mode == FILL and k < end:
                            out_prim[k] = j
                            out_t[k] = t
                            k += 1
                        hits += 1
            if mode == FILL:
                sort_hits(out_t, out_prim, offsets[i], end)
        record(mode, i, best_t, best_p, bu, bv, hits, out_t, out_prim, out_u, out_v)
        count_work(counters, i, 0, tests, 0)
