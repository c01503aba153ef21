"""Points: the exact point/triangle distance, the point/box distance that prunes nearest-first walks,
and the solid angle of a triangle (the generalized winding number), all in float64.

* :func:`closest_on_triangle` classifies the query point into the Voronoi regions of the triangle's
  vertices, edges and face (D. Eberly, "Distance Between Point and Triangle in 3D", Geometric Tools,
  1999; in the region-test form of C. Ericson, *Real-Time Collision Detection*, 2005, §5.1.5), so each
  point costs a handful of dot products and at most one division; a zero-area triangle falls back to its
  three edges.
* :func:`box_dist2` is the squared distance from a point to an axis-aligned box (0 inside): the lower
  bound on the distance to anything in the box, by which every structure's walk is pruned.
* :func:`solid_angle` is the signed solid angle of a triangle seen from a point (A. van Oosterom and
  J. Strackee, "The Solid Angle of a Plane Triangle", IEEE Trans. Biomed. Eng. 30(2), 1983); divided by
  ``4 pi`` and summed over a mesh it is the generalized winding number (A. Jacobson, L. Kavan and
  O. Sorkine-Hornung, "Robust Inside-Outside Segmentation using Generalized Winding Numbers", SIGGRAPH
  2013): 1 inside a closed outward-oriented mesh, 0 outside, fractional near holes.
* :func:`closer_point` is the tie rule of point queries: nearer, or as near with a smaller triangle id
  (so every structure reports the same triangle as the brute-force oracle).
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel
from .floats import INF

#: ``1 / (4 pi)``: solid angle to winding number.
INV_4PI = 1.0 / (4.0 * np.pi)
#: Relative margin on box distances when pruning: a box is skipped only when its squared distance
#: exceeds the best squared distance by more than the rounding of either (so ties are never lost).
PRUNE = 1.0 + 1e-12


@inline_kernel
def _segment(px, py, pz, ax, ay, az, bx, by, bz):
    """Closest point of segment ``ab`` to ``p``: returns ``(s, d2)``, ``q = a + s (b - a)``."""
    ex = bx - ax
    ey = by - ay
    ez = bz - az
    ee = ex * ex + ey * ey + ez * ez
    s = 0.0
    if ee > 0.0:
        s = ((px - ax) * ex + (py - ay) * ey + (pz - az) * ez) / ee
        s = min(1.0, max(0.0, s))
    dx = ax + s * ex - px
    dy = ay + s * ey - py
    dz = az + s * ez - pz
    return s, dx * dx + dy * dy + dz * dz


@inline_kernel
def tri_edges(tris, j):
    """Vertex ``v0`` and edges ``v1 - v0``, ``v2 - v0`` of triangle row ``j`` in float64:
    ``(ax, ay, az, abx, aby, abz, acx, acy, acz)``."""
    ax = np.float64(tris[j, 0])
    ay = np.float64(tris[j, 1])
    az = np.float64(tris[j, 2])
    return (ax, ay, az, np.float64(tris[j, 3]) - ax, np.float64(tris[j, 4]) - ay, np.float64(tris[j, 5]) - az,
            np.float64(tris[j, 6]) - ax, np.float64(tris[j, 7]) - ay, np.float64(tris[j, 8]) - az)


@inline_kernel
def _dots(abx, aby, abz, acx, acy, acz, qx, qy, qz):
    """``(ab . q, ac . q)``."""
    return abx * qx + aby * qy + abz * qz, acx * qx + acy * qy + acz * qz


@inline_kernel
def point_begin(P, i, r2):
    """The start of a point walk: ``(px, py, pz, best_d2, best_p, best_j, u, v)`` for point ``i`` of
    ``P`` with squared search radius ``r2`` (nothing found yet: ``best_p = best_j = -1``)."""
    return P[i, 0], P[i, 1], P[i, 2], r2, np.int64(-1), np.int64(-1), 0.0, 0.0


@inline_kernel
def closest_on_triangle(tris, j, px, py, pz):
    """Closest point of triangle ``j`` of ``tris`` to the point ``p`` (exact region test, float64).

    Parameters
    ----------
    tris : (m, 9) float32 or float64
        Rows ``v0, v1, v2`` (storage precision; read as float64).
    j : int
        Which row.
    px, py, pz : float
        Query point.

    Returns
    -------
    d2 : float
        Squared distance from ``p`` to the triangle.
    u, v : float
        Barycentrics of the closest point ``q = (1-u-v) v0 + u v1 + v v2`` (Embree's convention, as
        for ray hits).
    """
    ax, ay, az, abx, aby, abz, acx, acy, acz = tri_edges(tris, j)
    apx = px - ax
    apy = py - ay
    apz = pz - az
    d1, d2 = _dots(abx, aby, abz, acx, acy, acz, apx, apy, apz)
    if d1 <= 0.0 and d2 <= 0.0:  # vertex region of v0
        return _at(ax, ay, az, abx, aby, abz, acx, acy, acz, 0.0, 0.0, px, py, pz)
    d3, d4 = _dots(abx, aby, abz, acx, acy, acz, apx - abx, apy - aby, apz - abz)
    if d3 >= 0.0 and d4 <= d3:  # vertex region of v1
        return _at(ax, ay, az, abx, aby, abz, acx, acy, acz, 1.0, 0.0, px, py, pz)
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:  # edge v0 v1
        return _at(ax, ay, az, abx, aby, abz, acx, acy, acz, d1 / (d1 - d3), 0.0, px, py, pz)
    d5, d6 = _dots(abx, aby, abz, acx, acy, acz, apx - acx, apy - acy, apz - acz)
    if d6 >= 0.0 and d5 <= d6:  # vertex region of v2
        return _at(ax, ay, az, abx, aby, abz, acx, acy, acz, 0.0, 1.0, px, py, pz)
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:  # edge v0 v2
        return _at(ax, ay, az, abx, aby, abz, acx, acy, acz, 0.0, d2 / (d2 - d6), px, py, pz)
    va = d3 * d6 - d5 * d4
    e43 = d4 - d3
    e56 = d5 - d6
    if va <= 0.0 and e43 >= 0.0 and e56 >= 0.0:  # edge v1 v2
        w = e43 / (e43 + e56)
        return _at(ax, ay, az, abx, aby, abz, acx, acy, acz, 1.0 - w, w, px, py, pz)
    den = va + vb + vc
    if den > 0.0:  # face region
        return _at(ax, ay, az, abx, aby, abz, acx, acy, acz, vb / den, vc / den, px, py, pz)
    # zero area (after rounding): the nearest of the three edges
    s0, q0 = _segment(px, py, pz, ax, ay, az, ax + abx, ay + aby, az + abz)
    s1, q1 = _segment(px, py, pz, ax, ay, az, ax + acx, ay + acy, az + acz)
    s2, q2 = _segment(px, py, pz, ax + abx, ay + aby, az + abz, ax + acx, ay + acy, az + acz)
    if q1 < q0 and q1 <= q2:
        return q1, 0.0, s1
    if q2 < q0:
        return q2, 1.0 - s2, s2
    return q0, s0, 0.0


@inline_kernel
def _at(ax, ay, az, abx, aby, abz, acx, acy, acz, u, v, px, py, pz):
    """``(d2, u, v)`` of the point ``a + u ab + v ac`` (the closest point found) to ``p``."""
    qx = ax + u * abx + v * acx - px
    qy = ay + u * aby + v * acy - py
    qz = az + u * abz + v * acz - pz
    return qx * qx + qy * qy + qz * qz, u, v


@inline_kernel
def closer_point(d2, p, best_d2, best_p):
    """True when triangle ``p`` at squared distance ``d2`` beats ``(best_d2, best_p)``: nearer, or as
    near with a smaller id (``best_p = -1`` means nothing found yet; ``best_d2`` then holds the squared
    search radius, which is accepted itself: the radius is a closed bound)."""
    return d2 < best_d2 or (d2 == best_d2 and (best_p < 0 or p < best_p))


@inline_kernel
def take_nearer(tris, prim_ids, j, px, py, pz, best_d2, best_p, best_j, bu, bv):
    """Test triangle row ``j`` (scene id ``prim_ids[j]``) against the best so far ``(best_d2, best_p,
    best_j, bu, bv)`` by :func:`closer_point`; returns the updated best."""
    d2, u, v = closest_on_triangle(tris, j, px, py, pz)
    p = prim_ids[j]
    if closer_point(d2, p, best_d2, best_p):
        return d2, p, j, u, v
    return best_d2, best_p, best_j, bu, bv


@inline_kernel
def box_dist2(lox, loy, loz, hix, hiy, hiz, px, py, pz):
    """Squared distance from ``p`` to the box ``[lo, hi]`` (0 inside; ``inf`` for an inverted empty box
    with infinite corners)."""
    dx = max(lox - px, max(0.0, px - hix))
    dy = max(loy - py, max(0.0, py - hiy))
    dz = max(loz - pz, max(0.0, pz - hiz))
    return dx * dx + dy * dy + dz * dz


@inline_kernel
def solid_angle(tris, j, px, py, pz):
    """Signed solid angle of triangle ``j`` seen from ``p`` (van Oosterom and Strackee 1983), in
    ``[-2 pi, 2 pi]``: positive when ``p`` lies behind the triangle (on the side opposite its normal
    ``(v1-v0) x (v2-v0)``); 0 for a point in the triangle's plane."""
    ax, ay, az, abx, aby, abz, acx, acy, acz = tri_edges(tris, j)
    ax -= px
    ay -= py
    az -= pz
    bx, by, bz = ax + abx, ay + aby, az + abz
    cx, cy, cz = ax + acx, ay + acy, az + acz
    la = np.sqrt(ax * ax + ay * ay + az * az)
    lb = np.sqrt(bx * bx + by * by + bz * bz)
    lc = np.sqrt(cx * cx + cy * cy + cz * cz)
    det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
    den = la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (ax * cx + ay * cy + az * cz) * lb \
        + (bx * cx + by * cy + bz * cz) * la
    if det == 0.0 and den >= 0.0:
        return 0.0
    return 2.0 * np.arctan2(det, den)


@inline_kernel
def dipole(nx, ny, nz, cx, cy, cz, px, py, pz):
    """First-order far-field winding number of a cluster of triangles with area-weighted normal sum
    ``n`` (half cross products) centred at ``c``, seen from ``p`` (Barill et al., "Fast Winding Numbers
    for Soups and Clouds", SIGGRAPH 2018, eq. 8 to first order): ``n . (c - p) / (4 pi |c - p|^3)``."""
    dx = cx - px
    dy = cy - py
    dz = cz - pz
    r2 = dx * dx + dy * dy + dz * dz
    if not r2 > 0.0:
        return 0.0
    return INV_4PI * (nx * dx + ny * dy + nz * dz) / (r2 * np.sqrt(r2))


@inline_kernel
def point_on(tris, j, u, v):
    """The point ``(1-u-v) v0 + u v1 + v v2`` of triangle ``j`` (as :func:`closest_on_triangle` forms it)."""
    ax, ay, az, abx, aby, abz, acx, acy, acz = tri_edges(tris, j)
    return ax + u * abx + v * acx, ay + u * aby + v * acy, az + u * abz + v * acz


@inline_kernel
def write_point(tris, i, j, p, d2, u, v, out_d, out_prim, out_u, out_v, out_q):
    """Write point ``i``'s result: distance, scene triangle ``p`` and the point on it (row ``j`` of
    ``tris``); a point with nothing within its radius gets ``inf``, ``-1``, ``0, 0`` and NaN."""
    if p < 0:
        out_d[i] = INF
        out_prim[i] = -1
        out_u[i] = 0.0
        out_v[i] = 0.0
        out_q[i, 0] = np.nan
        out_q[i, 1] = np.nan
        out_q[i, 2] = np.nan
    else:
        out_d[i] = np.sqrt(d2)
        out_prim[i] = p
        out_u[i] = u
        out_v[i] = v
        qx, qy, qz = point_on(tris, j, u, v)
        out_q[i, 0] = qx
        out_q[i, 1] = qy
        out_q[i, 2] = qz
