"""View frustums: the three answers of a box against a convex set of planes, and triangle tests.

A frustum is a (k, 4) float64 array of inward planes ``n.x + d >= 0`` (unit ``n``), at most
:data:`MAX_PLANES` of them. Hierarchical view-frustum culling (Clark, "Hierarchical geometric models
for visible surface algorithms", CACM 19(10), 1976; the plane masks of Bishop, Eberly et al.,
"Designing a PC game engine", IEEE CG&A 18(1), 1998, and Assarsson and Möller, "Optimized view
frustum culling algorithms for bounding boxes", JGT 5(1), 2000) classifies each node's box as

* ``OUTSIDE``: the box lies wholly behind one plane (its "positive" corner, the corner furthest along
  that plane's normal, is behind it): the subtree is skipped;
* ``INSIDE``: the box lies in front of every plane still active (its "negative" corner is in front of
  each): the whole subtree is taken without further tests;
* ``PARTIAL``: otherwise; the planes the box is wholly in front of are cleared from the bit mask that
  the children inherit, so they are never tested again below.

Every comparison carries an absolute tolerance ``tol`` (the storage rounding of the boxes and
triangles), always on the conservative side: a box or triangle is declared outside only when it is
behind a plane by more than ``tol``.
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel

OUTSIDE = 0
INSIDE = 1
PARTIAL = 2
#: Most planes a frustum may have (the mask is an int64 bit set).
MAX_PLANES = 32
#: Counters written by the culling walks: nodes answered outside, inside and partial (each after a
#: box test), nodes taken inside a subtree without a test, and triangle tests.
N_COUNTERS = 5


@kernel
def classify_box(planes, mask, lox, loy, loz, hix, hiy, hiz, tol):
    """The three answers for the box ``lo..hi`` against the planes whose bits are set in ``mask``.

    Not inlined: compiled once for every walk (it does not depend on the storage dtype).

    Returns
    -------
    answer : int
        ``OUTSIDE``, ``INSIDE`` or ``PARTIAL``.
    mask : int
        The planes still straddled by the box (0 unless ``PARTIAL``).
    """
    out = mask
    for i in range(planes.shape[0]):
        bit = np.int64(1) << i
        if mask & bit:
            nx, ny, nz, d = planes[i, 0], planes[i, 1], planes[i, 2], planes[i, 3]
            px = hix if nx >= 0.0 else lox
            py = hiy if ny >= 0.0 else loy
            pz = hiz if nz >= 0.0 else loz
            if nx * px + ny * py + nz * pz + d < -tol:
                return OUTSIDE, np.int64(0)
            qx = lox if nx >= 0.0 else hix
            qy = loy if ny >= 0.0 else hiy
            qz = loz if nz >= 0.0 else hiz
            if nx * qx + ny * qy + nz * qz + d >= tol:
                out &= ~bit
    if out == 0:
        return INSIDE, out
    return PARTIAL, out


@kernel
def keep_triangle(planes, mask, tris, j, tol, exact, buf):
    """The leaf test of the culling walks (:func:`triangle_kept`, not inlined: compiled once per
    dtype and shared by the BVH and octree walks, which test ~1,000 triangles per view)."""
    return triangle_kept(planes, mask, tris, j, tol, exact, buf)


@inline_kernel
def triangle_kept(planes, mask, tris, j, tol, exact, buf):
    """:func:`triangle_in_frustum` when ``exact``, else not :func:`triangle_outside` (inlined into
    :func:`cull_triangles`, whose loop over every triangle a call per triangle would slow 3x). A sphere
    row (NaN tag in column 6) is kept unless its centre lies behind one plane by more than its radius
    (plus ``tol``)."""
    if tris[j, 6] != tris[j, 6]:
        return not sphere_outside(planes, mask, tris, j, tol)
    if exact:
        return triangle_in_frustum(planes, mask, tris, j, tol, buf)
    return not triangle_outside(planes, mask, tris, j, tol)


@inline_kernel
def sphere_outside(planes, mask, tris, j, tol):
    """True when the sphere in row ``j`` (centre in columns 0-2, radius in 3) lies wholly behind one of
    the planes in ``mask`` (by ``tol``)."""
    r = np.float64(tris[j, 3])
    for i in range(planes.shape[0]):
        if mask & (np.int64(1) << i):
            s = (planes[i, 0] * np.float64(tris[j, 0]) + planes[i, 1] * np.float64(tris[j, 1])
                 + planes[i, 2] * np.float64(tris[j, 2]) + planes[i, 3])
            if s < -(r + tol):
                return True
    return False


@inline_kernel
def triangle_outside(planes, mask, tris, j, tol):
    """True when row ``j`` of ``tris`` lies wholly behind one of the planes in ``mask`` (by ``tol``).

    Conservative: a triangle that straddles the frustum's corner (outside, but behind no single
    plane) is kept.
    """
    for i in range(planes.shape[0]):
        if mask & (np.int64(1) << i):
            nx, ny, nz, d = planes[i, 0], planes[i, 1], planes[i, 2], planes[i, 3]
            behind = True
            for q in range(3):
                s = (nx * np.float64(tris[j, 3 * q]) + ny * np.float64(tris[j, 3 * q + 1])
                     + nz * np.float64(tris[j, 3 * q + 2]) + d)
                if s >= -tol:
                    behind = False
                    break
            if behind:
                return True
    return False


@inline_kernel
def clip_scratch(planes):
    """Scratch rows for :func:`triangle_in_frustum` (allocated once per walk, not per triangle)."""
    return np.empty((7, planes.shape[0] + 4))


@inline_kernel
def triangle_in_frustum(planes, mask, tris, j, tol, buf):
    """Exact test: does triangle ``j`` of ``tris`` meet the closed convex set of the planes in ``mask``,
    each moved out by ``tol``?

    The triangle is clipped by each plane in turn (Sutherland and Hodgman, "Reentrant polygon
    clipping", CACM 17(1), 1974); it meets the set when something (a polygon, a segment or a point) is
    left. With ``tol = 0`` and every plane this is the brute-force reference of the culling walks.
    ``buf`` is :func:`clip_scratch` (a convex polygon clipped by k planes has at most 3 + k vertices).
    """
    px = buf[0]
    py = buf[1]
    pz = buf[2]
    qx = buf[3]
    qy = buf[4]
    qz = buf[5]
    s = buf[6]
    for q in range(3):
        px[q] = np.float64(tris[j, 3 * q])
        py[q] = np.float64(tris[j, 3 * q + 1])
        pz[q] = np.float64(tris[j, 3 * q + 2])
    n = 3
    for i in range(planes.shape[0]):
        if not mask & (np.int64(1) << i):
            continue
        nx, ny, nz, d = planes[i, 0], planes[i, 1], planes[i, 2], planes[i, 3] + tol
        inside = 0
        for a in range(n):
            s[a] = nx * px[a] + ny * py[a] + nz * pz[a] + d
            if s[a] >= 0.0:
                inside += 1
        if inside == 0:
            return False
        if inside == n:
            continue
        m = 0
        for a in range(n):
            b = a + 1 if a + 1 < n else 0
            if s[a] >= 0.0:
                qx[m] = px[a]
                qy[m] = py[a]
                qz[m] = pz[a]
                m += 1
            if (s[a] >= 0.0) != (s[b] >= 0.0):
                w = s[a] / (s[a] - s[b])
                qx[m] = px[a] + (px[b] - px[a]) * w
                qy[m] = py[a] + (py[b] - py[a]) * w
                qz[m] = pz[a] + (pz[b] - pz[a]) * w
                m += 1
        for a in range(m):
            px[a] = qx[a]
            py[a] = qy[a]
            pz[a] = qz[a]
        n = m
    return n > 0


@kernel
def cull_triangles(planes, tris, prim_ids, tol, exact, mark, counters):
    """Test every row of ``tris`` against the frustum (no hierarchy): the brute-force answer.

    Parameters
    ----------
    planes : (k, 4) float64
    tris : (m, 9) float32 or float64
    prim_ids : (m,) int64
        Scene triangle id of each row.
    tol : float
        Tolerance of the tests (planes moved out by it).
    exact : bool
        Clip each triangle (:func:`triangle_in_frustum`) instead of the conservative plane test.
    mark : (n_scene_triangles,) bool
        Set where a triangle may be visible.
    counters : (N_COUNTERS,) int64
        Triangle tests are added to counter 4.
    """
    full = (np.int64(1) << planes.shape[0]) - 1
    buf = clip_scratch(planes)
    for j in range(tris.shape[0]):
        if triangle_kept(planes, full, tris, j, tol, exact, buf):
            mark[prim_ids[j]] = True
    counters[4] += tris.shape[0]
