"""Brute-force kernels: each ray against every triangle, rays in parallel."""

from __future__ import annotations

from numba import prange

from .._config import parallel_kernel
from .._kernels.floats import INF
from .._kernels.hits import closer, sort_hits
from .._kernels.rays import ray_watertight
from .._kernels.triangles import tri_hit


@parallel_kernel
def closest(tris, O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v, counters):
    n = O.shape[0]
    m = tris.shape[0]
    want = counters.shape[0] > 0
    for i in prange(n):
        best_t = INF
        best_p = -1
        bu = 0.0
        bv = 0.0
        tmin = TMIN[i]
        tmax = TMAX[i]
        if tmin <= tmax:
            kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2])
            for j in range(m):
                t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                if t < INF and closer(t, j, best_t, best_p):
                    best_t = t
                    best_p = j
                    bu = u
                    bv = v
                    tmax = t
        out_t[i] = best_t
        out_prim[i] = best_p
        out_u[i] = bu
        out_v[i] = bv
        if want:
            counters[i, 0] = 0
            counters[i, 1] = m if TMIN[i] <= TMAX[i] else 0
            counters[i, 2] = 0


@parallel_kernel
def any_hit(tris, O, D, TMIN, TMAX, out_prim, counters):
    n = O.shape[0]
    m = tris.shape[0]
    want = counters.shape[0] > 0
    for i in prange(n):
        tmin = TMIN[i]
        tmax = TMAX[i]
        found = -1
        tests = 0
        if tmin <= tmax:
            kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2])
            for j in range(m):
                tests += 1
                t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                if t < INF:
                    found = j
                    break
        out_prim[i] = found
        if want:
            counters[i, 1] = tests


@parallel_kernel
def count(tris, O, D, TMIN, TMAX, out_count, counters):
    n = O.shape[0]
    m = tris.shape[0]
    want = counters.shape[0] > 0
    for i in prange(n):
        tmin = TMIN[i]
        tmax = TMAX[i]
        c = 0
        if tmin <= tmax:
            kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2])
            for j in range(m):
                t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                if t < INF:
                    c += 1
            if want:
                counters[i, 1] = m
        out_count[i] = c


@parallel_kernel
def fill(tris, O, D, TMIN, TMAX, offsets, out_prim, out_t):
    n = O.shape[0]
    m = tris.shape[0]
    for i in prange(n):
        k = offsets[i]
        end = offsets[i + 1]
        if k == end:
            continue
        tmin = TMIN[i]
        tmax = TMAX[i]
        kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2])
        for j in range(m):
            t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
            if t < INF and k < end:
                out_prim[k] = j
                out_t[k] = t
                k += 1
        sort_hits(out_t, out_prim, offsets[i], end)
