"""Brute-force point kernels: each point against every triangle. The oracle of the point queries
(closest point, distance) and of inside/outside (the exact generalized winding number, Jacobson et al.
2013: the sum of every triangle's solid angle). Serial kernels: the oracle is for checking, and a
serial kernel compiles about three times faster than a parallel one."""

from __future__ import annotations

from .._config import kernel
from .._kernels.points import INV_4PI, closer_point, closest_on_triangle, solid_angle, write_point


@kernel
def _closest(tris, P, r2, out_d, out_prim, out_u, out_v, out_q):
    n = P.shape[0]
    m = tris.shape[0]
    for i in range(n):
        px = P[i, 0]
        py = P[i, 1]
        pz = P[i, 2]
        best_d2 = r2
        best_p = -1
        bu = 0.0
        bv = 0.0
        for j in range(m):
            d2, u, v = closest_on_triangle(tris, j, px, py, pz)
            if closer_point(d2, j, best_d2, best_p):
                best_d2, best_p, bu, bv = d2, j, u, v
        write_point(tris, i, best_p, best_p, best_d2, bu, bv, out_d, out_prim, out_u, out_v, out_q)


@kernel
def _winding(tris, P, out_w):
    n = P.shape[0]
    m = tris.shape[0]
    for i in range(n):
        w = 0.0
        for j in range(m):
            w += solid_angle(tris, j, P[i, 0], P[i, 1], P[i, 2])
        out_w[i] = w * INV_4PI


def closest(accel, P, r2, out_d, out_prim, out_u, out_v, out_q):
    """Closest point of every point of ``P`` (n, 3) within ``sqrt(r2)`` (the point-query entry point)."""
    _closest(accel.layout.tris, P, r2, out_d, out_prim, out_u, out_v, out_q)


def winding(accel, P, out_w, exact=True):
    """Generalized winding number of the mesh at every point of ``P`` (n, 3), exactly."""
    _winding(accel.layout.tris, P, out_w)
