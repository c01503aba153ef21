"""Primitive tests of the collision and distance queries, on 3-tuples (no allocation in the loops).

Compile time and speed decide the decorators. A call from one kernel to another that Numba loaded
from its on-disk cache is an indirect call into machine code (LLVM cannot inline it), so everything
on a hot path is inlined at the IR level (``inline_kernel``): the vector helpers, the volume tests and
the triangle tests in the walks (``tri_tri_inline``, ``tri_tri_distance_inline``). IR inlining
re-types the body at every call site, so each big body is inlined in as few places as possible: the
walks have one specialisation each, and the oracles and one-off calls use the plain kernels
:func:`tri_tri` and :func:`tri_tri_distance`. Rare branches (the coplanar case, the crossing point of
intersecting triangles) stay plain calls.

* Triangle/triangle intersection: T. Moller, "A fast triangle-triangle intersection test", Journal
  of Graphics Tools 2(2), 1997 (interval overlap on the line of the two planes; coplanar triangles by
  edge/edge and point-in-triangle tests in the plane of largest projection). Plane distances within
  ``TRI_EPS`` of the triangles' size are taken as 0 (Moller's epsilon), so nearly coplanar pairs go
  to the coplanar test; the brute force uses the same test, so they agree pair for pair.
* Triangle/triangle distance: for disjoint triangles the closest pair is an edge/edge pair (9 segment
  pairs, C. Ericson, *Real-Time Collision Detection*, 2005, 5.1.9) or a vertex over the other's face
  (6 projections); intersecting triangles are at distance 0 (a point where an edge crosses the other
  triangle is reported).
* OBB/OBB separating axis test, 15 axes (S. Gottschalk, M. C. Lin, D. Manocha, "OBBTree", SIGGRAPH
  1996), with a small epsilon on the rotation terms for near-parallel edges (conservative); its six
  face axes also give a lower bound of the distance between the boxes.
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel

#: Relative size of the plane distances taken as 0 in the triangle test (a few hundred ulps).
TRI_EPS = 1e-13
#: Added to the absolute rotation terms of the SAT (near-parallel edge pairs give a zero cross axis).
SAT_EPS = 1e-12


@inline_kernel
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@inline_kernel
def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@inline_kernel
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@inline_kernel
def axpy(a, s, b):
    """``a + s b``."""
    return (a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2])


@inline_kernel
def vertex(tris, j, k):
    """Vertex ``k`` of row ``j`` of a ``(m, 9)`` triangle array, as float64."""
    return (np.float64(tris[j, 3 * k]), np.float64(tris[j, 3 * k + 1]), np.float64(tris[j, 3 * k + 2]))


@inline_kernel
def transform(R, t, p):
    """``R p + t`` for a ``(3, 3)`` rotation and ``(3,)`` translation."""
    return (R[0, 0] * p[0] + R[0, 1] * p[1] + R[0, 2] * p[2] + t[0],
            R[1, 0] * p[0] + R[1, 1] * p[1] + R[1, 2] * p[2] + t[1],
            R[2, 0] * p[0] + R[2, 1] * p[1] + R[2, 2] * p[2] + t[2])


# ---------------------------------------------------------------- triangle / triangle intersection
@kernel
def _orient2(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@kernel
def _seg2(p1x, p1y, p2x, p2y, q1x, q1y, q2x, q2y):
    """Do two closed 2-D segments meet?"""
    o1 = _orient2(p1x, p1y, p2x, p2y, q1x, q1y)
    o2 = _orient2(p1x, p1y, p2x, p2y, q2x, q2y)
    o3 = _orient2(q1x, q1y, q2x, q2y, p1x, p1y)
    o4 = _orient2(q1x, q1y, q2x, q2y, p2x, p2y)
    if o1 == 0.0 and o2 == 0.0:  # collinear: overlap of the projections on both axes
        return (min(p1x, p2x) <= max(q1x, q2x) and min(q1x, q2x) <= max(p1x, p2x)
                and min(p1y, p2y) <= max(q1y, q2y) and min(q1y, q2y) <= max(p1y, p2y))
    return ((o1 <= 0.0 <= o2) or (o2 <= 0.0 <= o1)) and ((o3 <= 0.0 <= o4) or (o4 <= 0.0 <= o3))


@kernel
def _in_tri2(px, py, ax, ay, bx, by, cx, cy):
    d1 = _orient2(ax, ay, bx, by, px, py)
    d2 = _orient2(bx, by, cx, cy, px, py)
    d3 = _orient2(cx, cy, ax, ay, px, py)
    neg = d1 < 0.0 or d2 < 0.0 or d3 < 0.0
    pos = d1 > 0.0 or d2 > 0.0 or d3 > 0.0
    return not (neg and pos)


@kernel
def _coplanar(n, v0, v1, v2, u0, u1, u2):
    """Moller's coplanar case: project on the plane where ``n`` is largest, then edge/edge and
    vertex-in-triangle tests."""
    ax, ay, az = abs(n[0]), abs(n[1]), abs(n[2])
    if ax >= ay and ax >= az:
        i0, i1 = 1, 2
    elif ay >= az:
        i0, i1 = 0, 2
    else:
        i0, i1 = 0, 1
    V = ((v0[i0], v0[i1]), (v1[i0], v1[i1]), (v2[i0], v2[i1]))
    U = ((u0[i0], u0[i1]), (u1[i0], u1[i1]), (u2[i0], u2[i1]))
    for a in range(3):
        pa = V[a]
        pb = V[(a + 1) % 3]
        for b in range(3):
            qa = U[b]
            qb = U[(b + 1) % 3]
            if _seg2(pa[0], pa[1], pb[0], pb[1], qa[0], qa[1], qb[0], qb[1]):
                return True
    if _in_tri2(V[0][0], V[0][1], U[0][0], U[0][1], U[1][0], U[1][1], U[2][0], U[2][1]):
        return True
    return _in_tri2(U[0][0], U[0][1], V[0][0], V[0][1], V[1][0], V[1][1], V[2][0], V[2][1])


@inline_kernel
def _interval(p0, p1, p2, d0, d1, d2):
    """Interval of the line of intersection covered by one triangle (projections ``p*`` of its
    vertices on the line, signed distances ``d*`` to the other plane); ``ok=False`` when the
    triangle lies in the plane (coplanar case)."""
    if d0 * d1 > 0.0:  # vertex 2 alone on its side
        a = p2 + (p0 - p2) * d2 / (d2 - d0)
        b = p2 + (p1 - p2) * d2 / (d2 - d1)
    elif d0 * d2 > 0.0:  # vertex 1 alone
        a = p1 + (p0 - p1) * d1 / (d1 - d0)
        b = p1 + (p2 - p1) * d1 / (d1 - d2)
    elif d1 * d2 > 0.0 or d0 != 0.0:  # vertex 0 alone
        a = p0 + (p1 - p0) * d0 / (d0 - d1)
        b = p0 + (p2 - p0) * d0 / (d0 - d2)
    elif d1 != 0.0:
        a = p1 + (p0 - p1) * d1 / (d1 - d0)
        b = p1 + (p2 - p1) * d1 / (d1 - d2)
    elif d2 != 0.0:
        a = p2 + (p0 - p2) * d2 / (d2 - d0)
        b = p2 + (p1 - p2) * d2 / (d2 - d1)
    else:
        return False, 0.0, 0.0
    if a > b:
        a, b = b, a
    return True, a, b


@inline_kernel
def _plane_dists(n, p, a, b, c):
    """Signed distances (times ``|n|``) of ``a, b, c`` to the plane through ``p`` with normal ``n``;
    values within the rounding error of the dot products (Moller's epsilon, here relative to the
    triangles' size) are snapped to 0, so nearly coplanar triangles take the coplanar branch instead
    of intersecting two ill-conditioned intervals."""
    pa = sub(a, p)
    pb = sub(b, p)
    pc = sub(c, p)
    da = dot(n, pa)
    db = dot(n, pb)
    dc = dot(n, pc)
    s = max(abs(pa[0]), abs(pa[1]), abs(pa[2]), abs(pb[0]), abs(pb[1]), abs(pb[2]),
            abs(pc[0]), abs(pc[1]), abs(pc[2]))
    tol = TRI_EPS * (abs(n[0]) + abs(n[1]) + abs(n[2])) * s
    if abs(da) <= tol:
        da = 0.0
    if abs(db) <= tol:
        db = 0.0
    if abs(dc) <= tol:
        dc = 0.0
    return da, db, dc


def _tri_tri(v0, v1, v2, u0, u1, u2):
    """Do two triangles (closed sets) meet? Moller (1997)."""
    n1 = cross(sub(v1, v0), sub(v2, v0))
    du0, du1, du2 = _plane_dists(n1, v0, u0, u1, u2)
    if du0 * du1 > 0.0 and du0 * du2 > 0.0:
        return False
    n2 = cross(sub(u1, u0), sub(u2, u0))
    dv0, dv1, dv2 = _plane_dists(n2, u0, v0, v1, v2)
    if dv0 * dv1 > 0.0 and dv0 * dv2 > 0.0:
        return False
    if du0 == 0.0 and du1 == 0.0 and du2 == 0.0:
        return _coplanar(n1, v0, v1, v2, u0, u1, u2)
    d = cross(n1, n2)
    ax, ay, az = abs(d[0]), abs(d[1]), abs(d[2])
    k = 0
    if ay > ax:
        k = 1
        ax = ay
    if az > ax:
        k = 2
    ok1, a1, b1 = _interval(v0[k], v1[k], v2[k], dv0, dv1, dv2)
    ok2, a2, b2 = _interval(u0[k], u1[k], u2[k], du0, du1, du2)
    if not (ok1 and ok2):
        return _coplanar(n1, v0, v1, v2, u0, u1, u2)
    return not (b1 < a2 or b2 < a1)


tri_tri = kernel(_tri_tri)
tri_tri_inline = inline_kernel(_tri_tri)


# ---------------------------------------------------------------- distances
@inline_kernel
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@inline_kernel
def seg_seg(p1, q1, p2, q2):
    """Closest points of segments ``p1 q1`` and ``p2 q2`` (Ericson 2005, 5.1.9): ``(d2, c1, c2)``."""
    d1 = sub(q1, p1)
    d2 = sub(q2, p2)
    r = sub(p1, p2)
    a = dot(d1, d1)
    e = dot(d2, d2)
    f = dot(d2, r)
    c = dot(d1, r)
    b = dot(d1, d2)
    if a <= 0.0 and e <= 0.0:
        s = 0.0
        t = 0.0
    elif a <= 0.0:
        s = 0.0
        t = _clamp01(f / e)
    elif e <= 0.0:
        t = 0.0
        s = _clamp01(-c / a)
    else:
        denom = a * e - b * b
        s = _clamp01((b * f - c * e) / denom) if denom > 0.0 else 0.0
        t = (b * s + f) / e
        if t < 0.0:
            t = 0.0
            s = _clamp01(-c / a)
        elif t > 1.0:
            t = 1.0
            s = _clamp01((b - c) / a)
    c1 = axpy(p1, s, d1)
    c2 = axpy(p2, t, d2)
    w = sub(c1, c2)
    return dot(w, w), c1, c2


@inline_kernel
def point_face(p, a, b, c):
    """Squared distance from ``p`` to its projection on triangle ``abc`` when that projection falls
    inside the triangle (``inf`` otherwise: edges cover the rest), and the projection."""
    n = cross(sub(b, a), sub(c, a))
    nn = dot(n, n)
    if not nn > 0.0:
        return np.inf, p
    s = dot(sub(p, a), n) / nn
    q = axpy(p, -s, n)
    if (dot(cross(sub(b, a), sub(q, a)), n) >= 0.0 and dot(cross(sub(c, b), sub(q, b)), n) >= 0.0
            and dot(cross(sub(a, c), sub(q, c)), n) >= 0.0):
        return s * s * nn, q
    return np.inf, p


@kernel
def _edge_cross(p, q, a, b, c):
    """Where segment ``pq`` crosses triangle ``abc`` (``found``, point)."""
    n = cross(sub(b, a), sub(c, a))
    dp = dot(sub(p, a), n)
    dq = dot(sub(q, a), n)
    if dp * dq > 0.0 or dp == dq:
        return False, p
    x = axpy(p, dp / (dp - dq), sub(q, p))
    nn = dot(n, n)
    tol = -1e-12 * nn
    ok = (dot(cross(sub(b, a), sub(x, a)), n) >= tol and dot(cross(sub(c, b), sub(x, b)), n) >= tol
          and dot(cross(sub(a, c), sub(x, c)), n) >= tol)
    return ok, x


@kernel
def tri_tri_distance(v0, v1, v2, u0, u1, u2):
    """Distance of two triangles and a closest pair of points ``(d, pa, pb)``; 0 (and a point of
    the intersection) when they meet."""
    if tri_tri_inline(v0, v1, v2, u0, u1, u2):
        V = (v0, v1, v2)
        U = (u0, u1, u2)
        for k in range(3):
            ok, x = _edge_cross(V[k], V[(k + 1) % 3], u0, u1, u2)
            if ok:
                return 0.0, x, x
            ok, x = _edge_cross(U[k], U[(k + 1) % 3], v0, v1, v2)
            if ok:
                return 0.0, x, x
        # coplanar overlap: a vertex of one inside the other, or crossing edges
        best, pa, pb = _features(v0, v1, v2, u0, u1, u2)
        return 0.0, pa, pa
    best, pa, pb = _features(v0, v1, v2, u0, u1, u2)
    return np.sqrt(best), pa, pb


@inline_kernel
def _features(v0, v1, v2, u0, u1, u2):
    """Smallest squared distance over the 9 edge pairs and 6 vertex/face pairs."""
    V = (v0, v1, v2)
    U = (u0, u1, u2)
    best = np.inf
    pa = v0
    pb = u0
    for i in range(3):
        for j in range(3):
            d2, c1, c2 = seg_seg(V[i], V[(i + 1) % 3], U[j], U[(j + 1) % 3])
            if d2 < best:
                best = d2
                pa = c1
                pb = c2
    for i in range(3):
        d2, q = point_face(V[i], u0, u1, u2)
        if d2 < best:
            best = d2
            pa = V[i]
            pb = q
        d2, q = point_face(U[i], v0, v1, v2)
        if d2 < best:
            best = d2
            pa = q
            pb = U[i]
    return best, pa, pb


# ---------------------------------------------------------------- oriented boxes
@inline_kernel
def obb_row(obbs, v):
    """Box ``v`` of an ``(V, 15)`` array as tuples: ``(centre, axis 0, axis 1, axis 2, half-extents)``."""
    return ((obbs[v, 0], obbs[v, 1], obbs[v, 2]), (obbs[v, 3], obbs[v, 4], obbs[v, 5]),
            (obbs[v, 6], obbs[v, 7], obbs[v, 8]), (obbs[v, 9], obbs[v, 10], obbs[v, 11]),
            (obbs[v, 12], obbs[v, 13], obbs[v, 14]))


@inline_kernel
def obb_rel_rows(box_a, box_b, R, t):
    """Box ``box_b`` (placed by ``R, t`` in ``a``'s frame) relative to ``box_a`` (both as
    :func:`obb_row` gives them): ``(T, M)`` with ``T`` the centre offset in ``box_a``'s axes and
    ``M[i][j] = A_i . (R B_j)``."""
    cb = transform(R, t, box_b[0])
    ca = box_a[0]
    d = (cb[0] - ca[0], cb[1] - ca[1], cb[2] - ca[2])
    A0 = box_a[1]
    A1 = box_a[2]
    A2 = box_a[3]
    # rows of R^T A_i: the axes of va in b's frame
    P0 = (R[0, 0] * A0[0] + R[1, 0] * A0[1] + R[2, 0] * A0[2], R[0, 1] * A0[0] + R[1, 1] * A0[1] + R[2, 1] * A0[2],
          R[0, 2] * A0[0] + R[1, 2] * A0[1] + R[2, 2] * A0[2])
    P1 = (R[0, 0] * A1[0] + R[1, 0] * A1[1] + R[2, 0] * A1[2], R[0, 1] * A1[0] + R[1, 1] * A1[1] + R[2, 1] * A1[2],
          R[0, 2] * A1[0] + R[1, 2] * A1[1] + R[2, 2] * A1[2])
    P2 = (R[0, 0] * A2[0] + R[1, 0] * A2[1] + R[2, 0] * A2[2], R[0, 1] * A2[0] + R[1, 1] * A2[1] + R[2, 1] * A2[2],
          R[0, 2] * A2[0] + R[1, 2] * A2[1] + R[2, 2] * A2[2])
    B0 = box_b[1]
    B1 = box_b[2]
    B2 = box_b[3]
    T = (dot(d, A0), dot(d, A1), dot(d, A2))
    M = ((dot(P0, B0), dot(P0, B1), dot(P0, B2)), (dot(P1, B0), dot(P1, B1), dot(P1, B2)),
         (dot(P2, B0), dot(P2, B1), dot(P2, B2)))
    return T, M


@inline_kernel
def obb_rel(obbs_a, va, obbs_b, vb, R, t):
    """:func:`obb_rel_rows` of box ``va`` of ``a`` and box ``vb`` of ``b``."""
    return obb_rel_rows(obb_row(obbs_a, va), obb_row(obbs_b, vb), R, t)


@inline_kernel
def obb_disjoint_rows(box_a, box_b, R, t):
    """Separating axis test of two oriented boxes (15 axes, Gottschalk et al. 1996), given as
    :func:`obb_row` tuples: True when an axis separates them."""
    T, M = obb_rel_rows(box_a, box_b, R, t)
    ea = box_a[4]
    eb = box_b[4]
    Q = ((abs(M[0][0]) + SAT_EPS, abs(M[0][1]) + SAT_EPS, abs(M[0][2]) + SAT_EPS),
         (abs(M[1][0]) + SAT_EPS, abs(M[1][1]) + SAT_EPS, abs(M[1][2]) + SAT_EPS),
         (abs(M[2][0]) + SAT_EPS, abs(M[2][1]) + SAT_EPS, abs(M[2][2]) + SAT_EPS))
    for i in range(3):
        if abs(T[i]) > ea[i] + eb[0] * Q[i][0] + eb[1] * Q[i][1] + eb[2] * Q[i][2]:
            return True
    for j in range(3):
        if abs(T[0] * M[0][j] + T[1] * M[1][j] + T[2] * M[2][j]) > ea[0] * Q[0][j] + ea[1] * Q[1][j] + ea[2] * Q[2][j] + eb[j]:
            return True
    for i in range(3):
        i1 = (i + 1) % 3
        i2 = (i + 2) % 3
        for j in range(3):
            j1 = (j + 1) % 3
            j2 = (j + 2) % 3
            ra = ea[i1] * Q[i2][j] + ea[i2] * Q[i1][j]
            rb = eb[j1] * Q[i][j2] + eb[j2] * Q[i][j1]
            if abs(T[i2] * M[i1][j] - T[i1] * M[i2][j]) > ra + rb:
                return True
    return False


@inline_kernel
def obb_disjoint(obbs_a, va, obbs_b, vb, R, t):
    """:func:`obb_disjoint_rows` of box ``va`` of ``a`` and box ``vb`` of ``b``."""
    return obb_disjoint_rows(obb_row(obbs_a, va), obb_row(obbs_b, vb), R, t)


@inline_kernel
def obb_gap(obbs_a, va, obbs_b, vb, R, t):
    """Lower bound of the distance between two oriented boxes: the largest gap along the six face
    axes and the line of centres (the gap along any unit axis never exceeds the distance)."""
    T, M = obb_rel(obbs_a, va, obbs_b, vb, R, t)
    ea = (obbs_a[va, 12], obbs_a[va, 13], obbs_a[va, 14])
    eb = (obbs_b[vb, 12], obbs_b[vb, 13], obbs_b[vb, 14])
    g = 0.0
    for i in range(3):
        x = abs(T[i]) - (ea[i] + eb[0] * abs(M[i][0]) + eb[1] * abs(M[i][1]) + eb[2] * abs(M[i][2]))
        if x > g:
            g = x
    for j in range(3):
        x = (abs(T[0] * M[0][j] + T[1] * M[1][j] + T[2] * M[2][j])
             - (ea[0] * abs(M[0][j]) + ea[1] * abs(M[1][j]) + ea[2] * abs(M[2][j]) + eb[j]))
        if x > g:
            g = x
    # the line of centres: the best axis for small boxes far apart
    tn = np.sqrt(T[0] * T[0] + T[1] * T[1] + T[2] * T[2])
    if tn > 0.0:
        L = (T[0] / tn, T[1] / tn, T[2] / tn)
        ra = ea[0] * abs(L[0]) + ea[1] * abs(L[1]) + ea[2] * abs(L[2])
        rb = 0.0
        for j in range(3):
            rb += eb[j] * abs(L[0] * M[0][j] + L[1] * M[1][j] + L[2] * M[2][j])
        x = tn - ra - rb
        if x > g:
            g = x
    return g * (1.0 - 1e-12)


@inline_kernel
def sphere_gap_rows(ca, ra, cb, rb, R, t):
    """Distance between two spheres (centres ``ca``, ``cb`` as 3-tuples, ``cb`` placed by ``R, t``;
    negative when they overlap)."""
    c = transform(R, t, cb)
    dx = c[0] - ca[0]
    dy = c[1] - ca[1]
    dz = c[2] - ca[2]
    return np.sqrt(dx * dx + dy * dy + dz * dz) * (1.0 - 1e-12) - ra - rb


@inline_kernel
def sphere_gap(spheres_a, va, spheres_b, vb, R, t):
    """Distance between the bounding spheres (negative when they overlap)."""
    return sphere_gap_rows((spheres_a[va, 0], spheres_a[va, 1], spheres_a[va, 2]), spheres_a[va, 3],
                           (spheres_b[vb, 0], spheres_b[vb, 1], spheres_b[vb, 2]), spheres_b[vb, 3], R, t)


#: The two triangle tests inlined (at the IR level) into the collision and distance walks, where they
#: run per pair of leaf triangles (as calls the walks ran 1.3-1.5x slower); the walks have one
#: specialisation each, so this is one more copy of each body, and the oracles call the plain kernels.
tri_tri_distance_inline = inline_kernel(tri_tri_distance.py_func)
