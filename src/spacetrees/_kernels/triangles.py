"""Triangles: the watertight ray/triangle test, exact triangle/box overlap, and the triangle arrays
every structure stores (in its storage precision, degenerate triangles flagged and left out).

* :func:`tri_hit` is the watertight test of Woop, Benthin and Wald, "Watertight Ray/Triangle
  Intersection", JCGT 2(1), 2013. Vertices may be stored in float32 or float64; arithmetic is always
  float64, so the edge functions of two triangles sharing an edge are exact negations of each other and
  no ray slips through a shared edge or vertex of a closed mesh. Barycentrics are Embree's:
  ``p = (1 - u - v) * v0 + u * v1 + v * v2``.
* :func:`tri_cross` is the same test with an edge rule for *crossing counts* (ray parity): where an
  edge function is exactly zero (the ray meets an edge or a vertex), its sign is taken from the ray
  origin displaced by the symbolic perturbation ``(eps, eps^2)`` in the sheared plane (Edelsbrunner
  and Mücke's simulation of simplicity, 1990), so a ray through an edge shared by two triangles on
  opposite sides crosses exactly one of them, and one through a shared vertex exactly one triangle of
  the fan around it. :func:`tri_hit` (closest/any/all hits) keeps edges inclusive: there a ray through
  an edge hits both triangles, which is what a closest-hit query wants.
* :func:`tri_box_overlap` is Akenine-Möller's separating-axis test (2001).
"""

from __future__ import annotations

import numpy as np

from numba import prange

from .._config import inline_kernel, kernel, parallel_kernel
from .floats import INF
from .rays import ray_setup


@inline_kernel
def _sheared(tris, j, okx, oky, okz, kx, ky, kz, sx, sy):
    """Vertices of triangle ``j`` relative to the ray origin, permuted and sheared (Woop et al. 2013):
    ``(ax, ay, bx, by, cx, cy, akz, bkz, ckz)``, the same arithmetic as :func:`tri_hit`'s (kept written
    out there, in the hot loop of every traversal); the same floating-point values for a vertex whatever
    triangle it belongs to, which is what makes the test watertight."""
    akx = np.float64(tris[j, kx]) - okx
    aky = np.float64(tris[j, ky]) - oky
    akz = np.float64(tris[j, kz]) - okz
    bkx = np.float64(tris[j, 3 + kx]) - okx
    bky = np.float64(tris[j, 3 + ky]) - oky
    bkz = np.float64(tris[j, 3 + kz]) - okz
    ckx = np.float64(tris[j, 6 + kx]) - okx
    cky = np.float64(tris[j, 6 + ky]) - oky
    ckz = np.float64(tris[j, 6 + kz]) - okz
    return (akx - sx * akz, aky - sy * akz, bkx - sx * bkz, bky - sy * bkz, ckx - sx * ckz, cky - sy * ckz,
            akz, bkz, ckz)


@inline_kernel
def tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax):
    """Watertight intersection of one ray with triangle ``j`` of ``tris``.

    Parameters
    ----------
    tris : (m, 9) float32 or float64
        Triangle vertices ``v0, v1, v2`` flattened.
    j : int
        Triangle row.
    okx, oky, okz : float
        Ray origin permuted by ``(kx, ky, kz)`` from :func:`ray_setup`.
    kx, ky, kz, sx, sy, sz
        Output of :func:`ray_setup`.
    tmin, tmax : float
        Accepted interval (closed).

    Returns
    -------
    t : float
        Hit distance, ``inf`` on a miss. Degenerate (zero-area) triangles never hit.
    u, v : float
        Barycentrics of ``v1`` and ``v2``.
    """
    akx = np.float64(tris[j, kx]) - okx
    aky = np.float64(tris[j, ky]) - oky
    akz = np.float64(tris[j, kz]) - okz
    bkx = np.float64(tris[j, 3 + kx]) - okx
    bky = np.float64(tris[j, 3 + ky]) - oky
    bkz = np.float64(tris[j, 3 + kz]) - okz
    ckx = np.float64(tris[j, 6 + kx]) - okx
    cky = np.float64(tris[j, 6 + ky]) - oky
    ckz = np.float64(tris[j, 6 + kz]) - okz
    ax = akx - sx * akz
    ay = aky - sy * akz
    bx = bkx - sx * bkz
    by = bky - sy * bkz
    cx = ckx - sx * ckz
    cy = cky - sy * ckz
    e0 = cx * by - cy * bx
    e1 = ax * cy - ay * cx
    e2 = bx * ay - by * ax
    if (e0 < 0.0 or e1 < 0.0 or e2 < 0.0) and (e0 > 0.0 or e1 > 0.0 or e2 > 0.0):
        return INF, 0.0, 0.0
    det = e0 + e1 + e2
    if det == 0.0:
        return INF, 0.0, 0.0
    tt = (e0 * (sz * akz) + e1 * (sz * bkz) + e2 * (sz * ckz)) / det
    if tt >= tmin and tt <= tmax:
        return tt, e1 / det, e2 / det
    return INF, 0.0, 0.0


@inline_kernel
def _edge_sign(e, px, py, qx, qy):
    """Sign of the edge function ``e = px qy - py qx`` for the ray origin perturbed by ``(eps, eps^2)``:
    ``e`` itself when non-zero, else ``py - qy``, else ``qx - px`` (0 only for a degenerate edge)."""
    if e != 0.0:
        return 1 if e > 0.0 else -1
    a = py - qy
    if a != 0.0:
        return 1 if a > 0.0 else -1
    b = qx - px
    if b != 0.0:
        return 1 if b > 0.0 else -1
    return 0


@inline_kernel
def tri_cross(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax):
    """Like :func:`tri_hit` (same arguments) but with the edge rule of crossing counts: a ray through an
    edge or vertex counts for exactly the triangles that its perturbed copy crosses. Returns the hit
    distance, ``inf`` when the perturbed ray misses."""
    ax, ay, bx, by, cx, cy, akz, bkz, ckz = _sheared(tris, j, okx, oky, okz, kx, ky, kz, sx, sy)
    e0 = cx * by - cy * bx
    e1 = ax * cy - ay * cx
    e2 = bx * ay - by * ax
    s0 = _edge_sign(e0, cx, cy, bx, by)
    s1 = _edge_sign(e1, ax, ay, cx, cy)
    s2 = _edge_sign(e2, bx, by, ax, ay)
    if s0 == 0 or s0 != s1 or s1 != s2:
        return INF
    det = e0 + e1 + e2
    if det == 0.0:
        return INF
    tt = (e0 * (sz * akz) + e1 * (sz * bkz) + e2 * (sz * ckz)) / det
    if tt >= tmin and tt <= tmax:
        return tt
    return INF


@kernel
def pair_crosses(tris, prims, rays, O, D, TMIN, TMAX, out):
    """``out[k] = True`` where ray ``rays[k]`` crosses triangle row ``prims[k]`` of ``tris`` under the
    edge rule of :func:`tri_cross` (pairs from an all-hits query, a superset)."""
    for k in range(prims.shape[0]):
        i = rays[k]
        kx, ky, kz, sx, sy, sz = ray_setup(D[i, 0], D[i, 1], D[i, 2])
        t = tri_cross(tris, prims[k], O[i, kx], O[i, ky], O[i, kz], kx, ky, kz, sx, sy, sz, TMIN[i], TMAX[i])
        out[k] = t < INF


@kernel
def _axis_test(px, py, pz, ax, ay, az, hx, hy, hz):
    """Separating-axis test on axis ``a`` for projections ``p`` of the three vertices; True = separated."""
    # px, py, pz are the projections of the three vertices on the axis
    mn = min(px, min(py, pz))
    mx = max(px, max(py, pz))
    r = hx * abs(ax) + hy * abs(ay) + hz * abs(az)
    return mn > r or mx < -r


@kernel
def tri_box_overlap(tris, j, cx, cy, cz, hx, hy, hz):
    """Exact triangle/box overlap by the separating axis theorem.

    T. Akenine-Möller, "Fast 3D Triangle-Box Overlap Testing", Journal of Graphics Tools 6(1), 2001:
    13 axes (the 3 box normals, the triangle normal, and the 9 edge cross products).

    Parameters
    ----------
    tris : (m, 9) float
        Triangles.
    j : int
        Row of the triangle.
    cx, cy, cz : float
        Box centre.
    hx, hy, hz : float
        Box half sizes. Callers that need a conservative answer (a structure must never leave out a
        triangle that touches a cell) pass half sizes enlarged by a small relative epsilon.

    Returns
    -------
    bool
        True when the closed triangle and the closed box share a point.
    """
    v0x = np.float64(tris[j, 0]) - cx
    v0y = np.float64(tris[j, 1]) - cy
    v0z = np.float64(tris[j, 2]) - cz
    v1x = np.float64(tris[j, 3]) - cx
    v1y = np.float64(tris[j, 4]) - cy
    v1z = np.float64(tris[j, 5]) - cz
    v2x = np.float64(tris[j, 6]) - cx
    v2y = np.float64(tris[j, 7]) - cy
    v2z = np.float64(tris[j, 8]) - cz
    # box normals: the triangle's bounding box against the box
    if min(v0x, min(v1x, v2x)) > hx or max(v0x, max(v1x, v2x)) < -hx:
        return False
    if min(v0y, min(v1y, v2y)) > hy or max(v0y, max(v1y, v2y)) < -hy:
        return False
    if min(v0z, min(v1z, v2z)) > hz or max(v0z, max(v1z, v2z)) < -hz:
        return False
    e0x, e0y, e0z = v1x - v0x, v1y - v0y, v1z - v0z
    e1x, e1y, e1z = v2x - v1x, v2y - v1y, v2z - v1z
    e2x, e2y, e2z = v0x - v2x, v0y - v2y, v0z - v2z
    # triangle normal
    nx = e0y * e2z - e0z * e2y
    ny = e0z * e2x - e0x * e2z
    nz = e0x * e2y - e0y * e2x
    d = nx * v0x + ny * v0y + nz * v0z
    r = hx * abs(nx) + hy * abs(ny) + hz * abs(nz)
    if d > r or d < -r:
        return False
    # the nine edge cross-product axes a = e x unit_axis
    for k in range(3):
        if k == 0:
            ex, ey, ez = e0x, e0y, e0z
        elif k == 1:
            ex, ey, ez = e1x, e1y, e1z
        else:
            ex, ey, ez = e2x, e2y, e2z
        # axis X x e = (0, -ez, ey)
        ay, az = -ez, ey
        if _axis_test(ay * v0y + az * v0z, ay * v1y + az * v1z, ay * v2y + az * v2z, 0.0, ay, az, hx, hy, hz):
            return False
        # axis Y x e = (ez, 0, -ex)
        ax, az = ez, -ex
        if _axis_test(ax * v0x + az * v0z, ax * v1x + az * v1z, ax * v2x + az * v2z, ax, 0.0, az, hx, hy, hz):
            return False
        # axis Z x e = (-ey, ex, 0)
        ax, ay = -ey, ex
        if _axis_test(ax * v0x + ay * v0y, ax * v1x + ay * v1y, ax * v2x + ay * v2y, ax, ay, 0.0, hx, hy, hz):
            return False
    return True


@kernel
def _gather(verts, faces, tris, valid):
    for j in range(faces.shape[0]):
        for c in range(3):
            for q in range(3):
                tris[j, 3 * c + q] = verts[faces[j, c], q]
        # degenerate after rounding: zero cross product in float64 (exact zero test)
        ax = np.float64(tris[j, 3]) - np.float64(tris[j, 0])
        ay = np.float64(tris[j, 4]) - np.float64(tris[j, 1])
        az = np.float64(tris[j, 5]) - np.float64(tris[j, 2])
        bx = np.float64(tris[j, 6]) - np.float64(tris[j, 0])
        by = np.float64(tris[j, 7]) - np.float64(tris[j, 1])
        bz = np.float64(tris[j, 8]) - np.float64(tris[j, 2])
        cx = ay * bz - az * by
        cy = az * bx - ax * bz
        cz = ax * by - ay * bx
        valid[j] = cx != 0.0 or cy != 0.0 or cz != 0.0


@kernel
def _boxes(tris, lo, hi):
    for j in range(tris.shape[0]):
        for q in range(3):
            a = np.float64(tris[j, q])
            b = np.float64(tris[j, 3 + q])
            c = np.float64(tris[j, 6 + q])
            lo[j, q] = min(a, min(b, c))
            hi[j, q] = max(a, max(b, c))


def triangle_arrays(scene, dtype):
    """Triangles of ``scene`` in the storage precision, with degenerate ones flagged.

    Returns
    -------
    tris : (m, 9) dtype
        ``v0, v1, v2`` per triangle, rounded to ``dtype``.
    valid : (m,) bool
        False for triangles with zero area (after rounding) or repeated vertices: they can never be
        hit by the watertight test, so structures leave them out.
    """
    verts = np.ascontiguousarray(scene.vertices.astype(dtype))
    m = scene.n_triangles
    tris = np.empty((m, 9), dtype)
    valid = np.empty(m, np.bool_)
    if m:
        _gather(verts, scene.faces, tris, valid)
    return tris, valid


def triangle_boxes(tris):
    """(m, 3) lower and upper corners of each triangle (exact in the storage precision) as float64."""
    m = tris.shape[0]
    lo = np.empty((m, 3))
    hi = np.empty((m, 3))
    if m:
        _boxes(np.ascontiguousarray(tris), lo, hi)
    return lo, hi


def valid_triangles(scene, dtype):
    """The scene's non-degenerate triangles in the storage precision: what every structure indexes.

    Parameters
    ----------
    scene : Scene
    dtype : numpy float type
        Storage precision.

    Returns
    -------
    tris : (m', 9) dtype
        Contiguous rows ``v0, v1, v2`` of the triangles that can be hit (see :func:`triangle_arrays`).
    ids : (m',) int64
        Scene triangle index of each row.
    """
    tris, valid = triangle_arrays(scene, dtype)
    ids = np.flatnonzero(valid).astype(np.int64)
    return np.ascontiguousarray(tris[ids]), ids


@parallel_kernel
def prim_blocks(tris, prims, O, D, TMIN, TMAX, out):
    """``out[i] = True`` where triangle row ``prims[i]`` (>= 0) of ``tris`` meets ray ``i`` within
    ``[TMIN[i], TMAX[i]]`` (the watertight test; ``prims[i] = -1`` or an invalid ray: False)."""
    for i in prange(O.shape[0]):
        j = prims[i]
        out[i] = False
        if j < 0 or not (TMIN[i] <= TMAX[i]):
            continue
        kx, ky, kz, sx, sy, sz = ray_setup(D[i, 0], D[i, 1], D[i, 2])
        t, u, v = tri_hit(tris, j, O[i, kx], O[i, ky], O[i, kz], kx, ky, kz, sx, sy, sz, TMIN[i], TMAX[i])
        out[i] = t < INF
