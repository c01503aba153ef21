"""Robust ray/triangle and ray/box kernels shared by every structure.

* :func:`ray_setup` and :func:`tri_hit` implement the watertight ray/triangle test of
  Woop, Benthin and Wald, "Watertight Ray/Triangle Intersection", JCGT 2(1), 2013. Vertices may be
  stored in float32 or float64; arithmetic is always carried out in float64, so the edge functions of
  two triangles sharing an edge are exact negations of each other and no ray slips through a shared
  edge or vertex of a closed mesh.
* :func:`slab` is the slab test with the conservative far-distance scaling of Ize, "Robust BVH Ray
  Traversal", JCGT 2(2), 2013 (``tfar *= 1 + 2*gamma(3)``), with NaNs from ``0 * inf`` (a ray lying
  in a box face) dropped by the comparison order.

Conventions: a hit is accepted when ``tmin <= t <= tmax``. The barycentrics returned are Embree's:
``p = (1 - u - v) * v0 + u * v1 + v * v2``. Among hits at exactly the same ``t`` the smaller primitive
id wins (see :func:`closer`), so every structure reports the same primitive as the brute-force oracle.
"""

from __future__ import annotations

import numpy as np

from ._config import inline_kernel, kernel

_EPS = 2.0**-53
GAMMA3 = 3 * _EPS / (1 - 3 * _EPS)
#: Ize (2013): scale on the far slab distance that makes the float64 slab test conservative.
SLAB_SCALE = 1.0 + 2.0 * GAMMA3
INF = np.inf


@inline_kernel
def ray_setup(dx, dy, dz):
    """Per-ray constants of the watertight test.

    Parameters
    ----------
    dx, dy, dz : float
        Ray direction (need not be normalised, must not be zero).

    Returns
    -------
    kx, ky, kz : int
        Axis permutation: ``kz`` is the dominant axis of the direction; ``kx`` and ``ky`` are swapped
        when ``d[kz] < 0`` to keep the winding.
    sx, sy, sz : float
        Shear constants.
    """
    ax = abs(dx)
    ay = abs(dy)
    az = abs(dz)
    if ax > ay:
        kz = 0 if ax > az else 2
    else:
        kz = 1 if ay > az else 2
    kx = kz + 1
    if kx == 3:
        kx = 0
    ky = kx + 1
    if ky == 3:
        ky = 0
    if kz == 0:
        dkz = dx
    elif kz == 1:
        dkz = dy
    else:
        dkz = dz
    if dkz < 0.0:
        kx, ky = ky, kx
    dkx = dx if kx == 0 else (dy if kx == 1 else dz)
    dky = dx if ky == 0 else (dy if ky == 1 else dz)
    return kx, ky, kz, dkx / dkz, dky / dkz, 1.0 / dkz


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
def closer(t, prim, best_t, best_prim):
    """True when a hit ``(t, prim)`` beats ``(best_t, best_prim)``: nearer, or as near with a smaller id."""
    return t < best_t or (t == best_t and prim < best_prim and t < INF)


@inline_kernel
def ray_slack(ox, oy, oz, dx, dy, dz, scale):
    """Absolute rounding slack of a ray's distances, for comparing box distances with hit distances.

    A triangle's hit distance is computed from coordinates of magnitude ``|o| + scale`` (``scale`` =
    largest absolute coordinate of the structure's bounds), so it carries an absolute error of a few
    ulps of that magnitude divided by the dominant direction component, which is far more than a
    relative ulp of a small ``t``. Boxes (cells) are culled against ``t + slack`` so that a box
    holding a hit at the same computed distance as the best one is still visited.
    """
    m = max(abs(dx), max(abs(dy), abs(dz)))
    if not m > 0.0:
        return 0.0
    mag = max(abs(ox), max(abs(oy), abs(oz))) + scale
    return 16.0 * _EPS * mag / m


@inline_kernel
def ray_begin(O, D, TMIN, TMAX, i, scale):
    """Per-ray set-up shared by every traversal kernel.

    Parameters
    ----------
    O, D : (n, 3) float64
        Ray origins and directions (already sanitised by the caller).
    TMIN, TMAX : (n,) float64
    i : int
        The ray.
    scale : float
        Largest absolute coordinate of the structure's bounds (see :func:`ray_slack`).

    Returns
    -------
    tmin, tmax, ox, oy, oz, dx, dy, dz, ix, iy, iz, slack
        The interval, origin, direction, reciprocal direction (``+-inf`` for zero components) and
        the ray's absolute rounding slack.
    """
    ox = O[i, 0]
    oy = O[i, 1]
    oz = O[i, 2]
    dx = D[i, 0]
    dy = D[i, 1]
    dz = D[i, 2]
    return (TMIN[i], TMAX[i], ox, oy, oz, dx, dy, dz, 1.0 / dx, 1.0 / dy, 1.0 / dz,
            ray_slack(ox, oy, oz, dx, dy, dz, scale))


@inline_kernel
def ray_watertight(ox, oy, oz, dx, dy, dz):
    """Constants of the watertight test for a ray: :func:`ray_setup`'s ``kx, ky, kz, sx, sy, sz`` and
    the origin permuted by them, ``okx, oky, okz`` (the arguments :func:`tri_hit` takes), picked from
    the values already in registers rather than reloaded from the ray arrays."""
    kx, ky, kz, sx, sy, sz = ray_setup(dx, dy, dz)
    okx = ox if kx == 0 else (oy if kx == 1 else oz)
    oky = ox if ky == 0 else (oy if ky == 1 else oz)
    okz = ox if kz == 0 else (oy if kz == 1 else oz)
    return kx, ky, kz, sx, sy, sz, okx, oky, okz


@inline_kernel
def widen(t, slack):
    """``t`` enlarged by ``2*gamma(3)`` of its magnitude (Ize 2013) plus the ray's absolute ``slack``
    (see :func:`ray_slack`)."""
    if t < INF:
        return t + abs(t) * (2.0 * GAMMA3) + slack
    return t


@inline_kernel
def slab(bounds, k, ox, oy, oz, ix, iy, iz, tmin, tmax, slack):
    """Conservative ray/box test against row ``k`` of ``bounds`` (Ize 2013).

    Parameters
    ----------
    bounds : (n, 6) float
        Boxes as ``lox, loy, loz, hix, hiy, hiz``.
    k : int
        Row.
    ox, oy, oz : float
        Ray origin.
    ix, iy, iz : float
        Reciprocal of the direction (``1/±0.0 = ±inf``).
    tmin, tmax : float
        Interval of the ray.
    slack : float
        Absolute widening of ``tmax`` (:func:`ray_slack`; 0 for a strict test).

    Returns
    -------
    hit : bool
    tnear : float
        Entry distance (``>= tmin``) when ``hit``.
    """
    if ix >= 0.0:
        a = (np.float64(bounds[k, 0]) - ox) * ix
        b = (np.float64(bounds[k, 3]) - ox) * ix
    else:
        a = (np.float64(bounds[k, 3]) - ox) * ix
        b = (np.float64(bounds[k, 0]) - ox) * ix
    t0 = tmin
    t1 = widen(tmax, slack)
    b = b * SLAB_SCALE + slack
    if a > t0:
        t0 = a
    if b < t1:
        t1 = b
    if iy >= 0.0:
        a = (np.float64(bounds[k, 1]) - oy) * iy
        b = (np.float64(bounds[k, 4]) - oy) * iy
    else:
        a = (np.float64(bounds[k, 4]) - oy) * iy
        b = (np.float64(bounds[k, 1]) - oy) * iy
    b = b * SLAB_SCALE + slack
    if a > t0:
        t0 = a
    if b < t1:
        t1 = b
    if iz >= 0.0:
        a = (np.float64(bounds[k, 2]) - oz) * iz
        b = (np.float64(bounds[k, 5]) - oz) * iz
    else:
        a = (np.float64(bounds[k, 5]) - oz) * iz
        b = (np.float64(bounds[k, 2]) - oz) * iz
    b = b * SLAB_SCALE + slack
    if a > t0:
        t0 = a
    if b < t1:
        t1 = b
    return t0 <= t1, t0


@kernel
def ray_interval_box(lo, hi, ox, oy, oz, ix, iy, iz, tmin, tmax, slack):
    """Like :func:`slab` for one box given as two 3-tuples; returns ``(hit, tnear, tfar)``."""
    t0 = tmin
    t1 = widen(tmax, slack)
    for axis in range(3):
        if axis == 0:
            o, inv, l, h = ox, ix, lo[0], hi[0]
        elif axis == 1:
            o, inv, l, h = oy, iy, lo[1], hi[1]
        else:
            o, inv, l, h = oz, iz, lo[2], hi[2]
        if inv >= 0.0:
            a = (l - o) * inv
            b = (h - o) * inv
        else:
            a = (h - o) * inv
            b = (l - o) * inv
        b = b * SLAB_SCALE + slack
        if a > t0:
            t0 = a
        if b < t1:
            t1 = b
    return t0 <= t1, t0, t1


@kernel
def sort_hits(ts, prims, start, end):
    """Insertion-sort ``ts[start:end]`` (and ``prims`` with it) by ``(t, prim)``."""
    for i in range(start + 1, end):
        t = ts[i]
        p = prims[i]
        j = i - 1
        while j >= start and (ts[j] > t or (ts[j] == t and prims[j] > p)):
            ts[j + 1] = ts[j]
            prims[j + 1] = prims[j]
            j -= 1
        ts[j + 1] = t
        prims[j + 1] = p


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
