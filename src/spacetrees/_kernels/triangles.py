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

**Spheres** (analytic primitives beside triangles) are rows of the same ``(m, 9)`` arrays, so that every
structure stores, bins and walks them like triangles: a *sphere row* holds the centre in columns 0-2,
the radius in column 3, zeros in columns 4-5 and NaN in columns 6-8 (the tag, :func:`is_sphere`). The
one primitive test of every traversal, :func:`tri_hit`, keeps its signature: on a sphere row its
triangle arithmetic runs into NaN and reaches its final miss branch, where (and only there, a branch
triangles rarely take) it hands the row to :func:`sphere_hit`, which recovers the ray from the sheared
ray arguments. Boxes (:func:`triangle_boxes`, :func:`prim_extent`), cell membership
(:func:`tri_box_overlap`: exact sphere/box overlap, Arvo 1990), crossing counts (:func:`tri_cross`)
and the stored arrays (:func:`triangle_arrays`: scene triangles first, then the scene's spheres, so
row ``n_triangles + k`` is sphere ``k``) know both kinds.
"""

from __future__ import annotations

import numpy as np

from numba import prange

from .._config import inline_kernel, kernel, parallel_kernel
from .floats import EPS, INF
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
    if det != det and tris[j, 6] != tris[j, 6]:  # a sphere row (NaN tag): only reached here
        return sphere_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
    return INF, 0.0, 0.0


@inline_kernel
def is_sphere(tris, j):
    """True when row ``j`` of ``tris`` is a sphere (NaN in column 6; see the module notes)."""
    return tris[j, 6] != tris[j, 6]


@kernel
def sphere_roots(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz):
    """Both intersections of a ray with the sphere in row ``j`` (robust, float64).

    The ray is recovered from :func:`tri_hit`'s sheared-ray arguments: in the permuted axes
    ``(kx, ky, kz)`` its direction is ``d' = (sx, sy, 1)`` = ``D / D[kz]``, so a point at parameter
    ``s`` along ``d'`` lies at ``t = s * sz`` along ``D``; every structure passes the same arguments,
    so every structure computes the same roots. The test follows Haines, Günther and Akenine-Möller,
    "Precision Improvements for Ray/Sphere Intersection", Ray Tracing Gems, 2019: the discriminant
    is ``r^2 - |l|^2`` with ``l`` the centre's offset from its closest point on the line (no
    cancellation of the large ``b^2`` and ``a c`` terms when the origin is far away), the root of
    larger magnitude is ``s_c +- h`` and the other one ``c / (a q)`` (no cancellation when the origin
    is near the surface).

    Returns
    -------
    n : int
        0 (the line misses the sphere, or a radius <= 0), else 2 (a tangent line: two equal roots).
    t0, t1 : float
        The roots in units of the ray direction, ``t0 <= t1``.
    s0, s1 : float
        The same roots along ``d'`` (for the hit point ``o + s d'``).
    gx, gy, gz : float
        Centre minus origin in the permuted axes.
    """
    gx = np.float64(tris[j, kx]) - okx
    gy = np.float64(tris[j, ky]) - oky
    gz = np.float64(tris[j, kz]) - okz
    r = np.float64(tris[j, 3])
    if not r > 0.0:
        return 0, INF, INF, INF, INF, gx, gy, gz
    a = sx * sx + sy * sy + 1.0
    sc = (gx * sx + gy * sy + gz) / a  # closest approach of the line to the centre, along d'
    lx = gx - sc * sx
    ly = gy - sc * sy
    lz = gz - sc
    h2 = r * r - (lx * lx + ly * ly + lz * lz)
    if not h2 >= 0.0:
        return 0, INF, INF, INF, INF, gx, gy, gz
    h = np.sqrt(h2 / a)  # half chord along d'
    q = sc + h if sc >= 0.0 else sc - h
    if q == 0.0:
        s0 = 0.0
        s1 = 0.0
    else:
        c = gx * gx + gy * gy + gz * gz - r * r
        other = c / (a * q)
        s0 = min(q, other)
        s1 = max(q, other)
    t0 = s0 * sz
    t1 = s1 * sz
    if sz < 0.0:
        t0, t1 = t1, t0
        s0, s1 = s1, s0
    return 2, t0, t1, s0, s1, gx, gy, gz


@kernel
def sphere_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax):
    """Closest intersection in the closed interval ``[tmin, tmax]`` of a ray with the sphere in row
    ``j`` (arguments and results as :func:`tri_hit`; see :func:`sphere_roots`).

    The nearer root is taken when it lies in the interval, else the farther one (an origin inside the
    sphere hits its far side; a tangent ray hits at its one point). ``u, v`` are the hit's spherical
    coordinates: ``u = phi / (2 pi)`` in ``[0, 1)`` with ``phi = atan2(n_y, n_x)``, and
    ``v = theta / pi`` in ``[0, 1]`` with ``theta`` the angle of the outward normal ``n`` from ``+z``,
    so ``n = (sin(pi v) cos(2 pi u), sin(pi v) sin(2 pi u), cos(pi v))`` (:func:`sphere_normals`).
    """
    n, t0, t1, s0, s1, gx, gy, gz = sphere_roots(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz)
    if n == 0:
        return INF, 0.0, 0.0
    if t0 >= tmin and t0 <= tmax:
        t = t0
        s = s0
    elif t1 >= tmin and t1 <= tmax:
        t = t1
        s = s1
    else:
        return INF, 0.0, 0.0
    # outward normal (unnormalised) o + s d' - c, back in world axes
    pkx = s * sx - gx
    pky = s * sy - gy
    pkz = s - gz
    nx = pkx if kx == 0 else (pky if ky == 0 else pkz)
    ny = pkx if kx == 1 else (pky if ky == 1 else pkz)
    nz = pkx if kx == 2 else (pky if ky == 2 else pkz)
    u = np.arctan2(ny, nx) * (0.5 / np.pi)
    if u < 0.0:
        u += 1.0
        if u >= 1.0:
            u = 0.0
    v = np.arctan2(np.sqrt(nx * nx + ny * ny), nz) * (1.0 / np.pi)
    return t, u, v


def sphere_normals(u, v):
    """Outward unit normals ``(..., 3)`` of sphere hits from their ``u, v`` (see :func:`sphere_hit`)."""
    phi = 2.0 * np.pi * np.asarray(u, np.float64)
    theta = np.pi * np.asarray(v, np.float64)
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


@kernel
def sphere_cross(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax):
    """:func:`tri_cross` for a sphere row: the ray crosses the surface once in ``[tmin, tmax]`` when
    exactly one root lies there (its distance is returned); none or both (a tangent ray's double root
    included) count as no crossing (``inf``), which keeps the parity of inside/outside."""
    n, t0, t1, s0, s1, gx, gy, gz = sphere_roots(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz)
    if n == 0:
        return INF
    in0 = t0 >= tmin and t0 <= tmax
    in1 = t1 >= tmin and t1 <= tmax
    if in0 and not in1:
        return t0
    if in1 and not in0:
        return t1
    return INF


@kernel
def sphere_box_overlap(tris, j, cx, cy, cz, hx, hy, hz):
    """Exact overlap of the closed sphere in row ``j`` with a closed box (J. Arvo, "A Simple Method
    for Box-Sphere Intersection Testing", Graphics Gems, 1990): the squared distance from the centre
    to the box against ``r^2``, the radius grown by a few ulps of the coordinates so that rounding
    never leaves out a cell the sphere touches."""
    r = np.float64(tris[j, 3])
    d2 = 0.0
    mag = r
    for q in range(3):
        c = np.float64(tris[j, q])
        bc = cx if q == 0 else (cy if q == 1 else cz)
        h = hx if q == 0 else (hy if q == 1 else hz)
        e = abs(c - bc) - h
        if e > 0.0:
            d2 += e * e
        mag = max(mag, abs(c) + abs(bc) + h)
    rr = r + 8.0 * EPS * mag
    return d2 <= rr * rr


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
    distance, ``inf`` when the perturbed ray misses. A sphere row: :func:`sphere_cross`."""
    if tris[j, 6] != tris[j, 6]:
        return sphere_cross(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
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
        True when the closed triangle and the closed box share a point. A sphere row is tested by
        :func:`sphere_box_overlap`.
    """
    if tris[j, 6] != tris[j, 6]:
        return sphere_box_overlap(tris, j, cx, cy, cz, hx, hy, hz)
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


#: Relative padding of a sphere's box (of ``|centre| + radius``): the box must hold every point the
#: float64 ray/sphere test can report, whatever rounding the storage and the test carry.
SPHERE_PAD = 2.0**-40


@inline_kernel
def prim_extent(tris, j, a):
    """Bounds ``lo, hi`` (float64) of row ``j`` along axis ``a``: the triangle's, exact in the storage
    precision, or the sphere's ``c -+ r`` padded by :data:`SPHERE_PAD`."""
    p = np.float64(tris[j, a])
    if tris[j, 6] != tris[j, 6]:
        r = np.float64(tris[j, 3])
        pad = SPHERE_PAD * (max(abs(np.float64(tris[j, 0])), max(abs(np.float64(tris[j, 1])),
                                                                   abs(np.float64(tris[j, 2])))) + r)
        return p - r - pad, p + r + pad
    q = np.float64(tris[j, a + 3])
    r = np.float64(tris[j, a + 6])
    return min(p, min(q, r)), max(p, max(q, r))


@kernel
def _boxes(tris, lo, hi, cent):
    for j in range(tris.shape[0]):
        sphere = tris[j, 6] != tris[j, 6]
        for q in range(3):
            lo[j, q], hi[j, q] = prim_extent(tris, j, q)
            if sphere:
                cent[j, q] = np.float64(tris[j, q])
            else:
                cent[j, q] = (np.float64(tris[j, q]) + np.float64(tris[j, 3 + q]) + np.float64(tris[j, 6 + q])) / 3.0


@kernel
def _gather_spheres(centers, radii, tris, valid):
    m = tris.shape[0] - centers.shape[0]
    for k in range(centers.shape[0]):
        j = m + k
        for q in range(3):
            tris[j, q] = centers[k, q]
        tris[j, 3] = radii[k]
        tris[j, 4] = 0.0
        tris[j, 5] = 0.0
        for q in range(6, 9):
            tris[j, q] = np.nan
        r = np.float64(tris[j, 3])
        ok = r > 0.0 and r < np.inf  # a radius that rounds to 0 (or overflows) never hits: left out
        for q in range(3):
            if not abs(np.float64(tris[j, q])) < np.inf:
                ok = False
        valid[j] = ok


def triangle_arrays(scene, dtype):
    """Primitives of ``scene`` in the storage precision, with degenerate ones flagged: the triangles,
    then the scene's spheres as sphere rows (see the module notes), so row ``p`` is scene prim ``p``.

    Returns
    -------
    tris : (m + k, 9) dtype
        ``v0, v1, v2`` per triangle, rounded to ``dtype``; then ``cx, cy, cz, r, 0, 0, nan, nan, nan``
        per sphere.
    valid : (m + k,) bool
        False for triangles with zero area (after rounding) or repeated vertices, and for spheres whose
        radius rounds to 0 (or whose centre or radius overflows ``dtype``): they can never be hit, so
        structures leave them out.
    """
    verts = np.ascontiguousarray(scene.vertices.astype(dtype))
    m = scene.n_triangles
    centers, radii = _scene_spheres(scene)
    k = len(radii)
    tris = np.empty((m + k, 9), dtype)
    valid = np.empty(m + k, np.bool_)
    if m:
        _gather(verts, scene.faces, tris, valid)
    if k:
        with np.errstate(over="ignore"):
            _gather_spheres(np.ascontiguousarray(centers.astype(dtype)), np.ascontiguousarray(radii.astype(dtype)),
                            tris, valid)
    return tris, valid


def _scene_spheres(scene):
    """``(k, 3)`` centres and ``(k,)`` radii of the scene's spheres (float64; empty without)."""
    spheres = getattr(scene, "spheres", None)
    if spheres is None or len(spheres) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    return spheres[:, :3], spheres[:, 3]


def triangle_boxes(tris, centroids=False):
    """(m, 3) lower and upper corners of each row as float64: a triangle's exact box (in the storage
    precision), a sphere's ``c -+ r`` padded by :data:`SPHERE_PAD` (and rounded outwards to float32 for
    float32 rows); with ``centroids`` also the (m, 3)
    centroids (a triangle's vertex mean, a sphere's centre)."""
    m = tris.shape[0]
    lo = np.empty((m, 3))
    hi = np.empty((m, 3))
    cent = np.empty((m, 3))
    if m:
        _boxes(np.ascontiguousarray(tris), lo, hi, cent)
        if tris.dtype == np.float32 and has_spheres(tris):
            # rounded outwards to float32: a structure that stores the boxes in float32 keeps every sphere
            # inside its box (a triangle's box is made of float32 values already)
            lo32, hi32 = lo.astype(np.float32), hi.astype(np.float32)
            lo32 = np.where(lo32 > lo, np.nextafter(lo32, np.float32(-np.inf)), lo32)
            hi32 = np.where(hi32 < hi, np.nextafter(hi32, np.float32(np.inf)), hi32)
            lo, hi = lo32.astype(np.float64), hi32.astype(np.float64)
    return (lo, hi, cent) if centroids else (lo, hi)


def has_spheres(tris):
    """True when some row of ``tris`` is a sphere."""
    return bool(len(tris)) and bool(np.isnan(tris[:, 6]).any())


def valid_triangles(scene, dtype):
    """The scene's primitives that can be hit, in the storage precision: what every structure indexes.

    Parameters
    ----------
    scene : Scene
    dtype : numpy float type
        Storage precision.

    Returns
    -------
    tris : (m', 9) dtype
        Contiguous rows of the triangles and spheres that can be hit (see :func:`triangle_arrays`).
    ids : (m',) int64
        Scene prim index of each row (``n_triangles + k`` for sphere ``k``).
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
