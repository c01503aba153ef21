"""Bounding volumes other than boxes over the BVH's own topology: spheres and oriented boxes.

The hierarchy is the one the BVH ray traces (the same rows and slots); this module fits one more
volume to every child slot and to the root, so a tree of ``volume="sphere"`` or ``"obb"`` is the box
tree with a second, tighter (or looser) volume per node. Volumes are indexed by *volume id*: slot
``s`` of row ``r`` is ``4 r + s`` (``WIDTH = 4`` slots per row), the root is ``4 R`` (``R`` rows).

* Spheres: Ritter's two-pass sphere (J. Ritter, "An efficient bounding sphere", Graphics Gems, 1990),
  replaced by the sphere around the box centre when that one is smaller.
* Oriented boxes: axes from the eigenvectors of the area-weighted covariance of the node's triangles'
  surface (S. Gottschalk, M. C. Lin, D. Manocha, "OBBTree: a hierarchical structure for rapid
  interference detection", SIGGRAPH 1996, eq. for the covariance of a triangulated surface; they use
  the convex hull's surface, we use the triangles themselves, which needs no hull per node), extents
  from the vertices projected on the axes; the axis-aligned box is kept when its volume is smaller.

Every volume is padded by ``PAD`` times the tree's coordinate scale, so tests computed in float64 on
it stay conservative (no triangle pokes out of its volume by a rounding error).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._config import kernel

#: Relative padding of every fitted volume (times the largest absolute coordinate of the root box).
PAD = 1e-9
#: Volume kinds (runtime constants of the volume traversals).
AABB, SPHERE, OBB = 0, 1, 2
KINDS = {"aabb": AABB, "sphere": SPHERE, "obb": OBB}
#: The volume walk's kind for a tree that mixes kinds per volume (:mod:`._mixed`).
MIXED = 3


class VolumeLayout(NamedTuple):
    """Per-volume arrays over the BVH's slots (``V = 4 R + 1``; volume ``4 r + s`` is slot ``s`` of row
    ``r``, volume ``4 R`` the root).

    Attributes
    ----------
    vrefs : (V, 2) int64
        ``(index, count)``: ``count > 0`` a leaf of ``tris[index:index+count]``; ``count == 0`` an
        interior node whose children are the slots of row ``index``; ``count == -1`` an unused slot.
    spheres : (V, 4) float64
        Centre ``x, y, z`` and radius (padded).
    obbs : (V, 15) float64
        Centre (3), axes as rows (9: ``a0, a1, a2``, orthonormal, right-handed) and half-extents
        (3, padded). For ``volume="aabb"`` trees (and wherever the box is smaller) the axes are the
        coordinate axes.
    ranges : (V, 2) int64
        First and one-past-last row of ``tris`` under the volume (subtrees are contiguous).
    """

    vrefs: np.ndarray
    spheres: np.ndarray
    obbs: np.ndarray
    ranges: np.ndarray



@kernel
def eigh3(C):
    """Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations (Golub and Van Loan,
    section 8.5), so the oriented boxes need no LAPACK (Numba's ``np.linalg.eigh`` calls scipy's).

    Returns ``(w, V)``: eigenvalues ascending and the matching unit eigenvectors as the columns of
    ``V``, like ``np.linalg.eigh``.
    """
    A = C.copy()
    V = np.eye(3)
    for _sweep in range(32):
        off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        scale = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2]
        if not off > 1e-30 * scale:  # also ends on an all-zero (or NaN) matrix
            break
        for p in range(2):
            for q in range(p + 1, 3):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                sn = t * c
                for k in range(3):  # A <- A J
                    akp = A[k, p]
                    akq = A[k, q]
                    A[k, p] = c * akp - sn * akq
                    A[k, q] = sn * akp + c * akq
                for k in range(3):  # A <- J^T A
                    apk = A[p, k]
                    aqk = A[q, k]
                    A[p, k] = c * apk - sn * aqk
                    A[q, k] = sn * apk + c * aqk
                for k in range(3):
                    vkp = V[k, p]
                    vkq = V[k, q]
                    V[k, p] = c * vkp - sn * vkq
                    V[k, q] = sn * vkp + c * vkq
    w = np.array([A[0, 0], A[1, 1], A[2, 2]])
    order = np.argsort(w)
    return w[order], V[:, order].copy()


@kernel
def _slot_refs(boxes, refs):
    """Volume references and triangle ranges of every slot, children rows before parents (rows come
    after their parent, so a reverse sweep sees every child row first)."""
    R, W = refs.shape[0], refs.shape[1]
    V = W * R + 1
    vrefs = np.empty((V, 2), np.int64)
    ranges = np.zeros((V, 2), np.int64)
    row_lo = np.zeros(R, np.int64)
    row_hi = np.zeros(R, np.int64)
    for r in range(R - 1, -1, -1):
        lo = np.int64(1) << 62
        hi = np.int64(-1)
        for s in range(W):
            v = W * r + s
            used = boxes[r, s, 0] <= boxes[r, s, 3]
            if not used:
                vrefs[v, 0] = 0
                vrefs[v, 1] = -1
                continue
            idx = refs[r, s, 0]
            cnt = refs[r, s, 1]
            vrefs[v, 0] = idx
            vrefs[v, 1] = cnt
            if cnt > 0:
                a, b = idx, idx + cnt
            else:
                a, b = row_lo[idx], row_hi[idx]
            ranges[v, 0] = a
            ranges[v, 1] = b
            lo = min(lo, a)
            hi = max(hi, b)
        row_lo[r] = lo if hi >= 0 else 0
        row_hi[r] = hi if hi >= 0 else 0
    root = W * R
    if R > 0:
        vrefs[root, 0] = 0
        vrefs[root, 1] = 0
        ranges[root, 0] = row_lo[0]
        ranges[root, 1] = row_hi[0]
    else:
        vrefs[root, 0] = 0
        vrefs[root, 1] = -1
    return vrefs, ranges


@kernel
def _fit_spheres(tris, ranges, vrefs, pad):
    V = ranges.shape[0]
    out = np.zeros((V, 4))
    for v in range(V):
        if vrefs[v, 1] < 0:
            out[v, 3] = -1.0
            continue
        a, b = ranges[v, 0], ranges[v, 1]
        # box centre sphere
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for j in range(a, b):
            for k in range(3):
                for q in range(3):
                    x = np.float64(tris[j, 3 * k + q])
                    lo[q] = min(lo[q], x)
                    hi[q] = max(hi[q], x)
        bc = 0.5 * (lo + hi)
        br2 = 0.0
        # Ritter: x = first vertex, y farthest from x, z farthest from y
        px = np.empty(3)
        for q in range(3):
            px[q] = tris[a, q]
        py = px.copy()
        best = -1.0
        for j in range(a, b):
            for k in range(3):
                d2 = 0.0
                e2 = 0.0
                for q in range(3):
                    x = np.float64(tris[j, 3 * k + q])
                    d2 += (x - px[q]) ** 2
                    e2 += (x - bc[q]) ** 2
                br2 = max(br2, e2)
                if d2 > best:
                    best = d2
                    for q in range(3):
                        py[q] = tris[j, 3 * k + q]
        pz = py.copy()
        best = -1.0
        for j in range(a, b):
            for k in range(3):
                d2 = 0.0
                for q in range(3):
                    d2 += (np.float64(tris[j, 3 * k + q]) - py[q]) ** 2
                if d2 > best:
                    best = d2
                    for q in range(3):
                        pz[q] = tris[j, 3 * k + q]
        c = 0.5 * (py + pz)
        rad = 0.5 * np.sqrt(best)
        for j in range(a, b):  # grow to hold every vertex
            for k in range(3):
                d2 = 0.0
                for q in range(3):
                    d2 += (np.float64(tris[j, 3 * k + q]) - c[q]) ** 2
                if d2 > rad * rad:
                    d = np.sqrt(d2)
                    new = 0.5 * (rad + d)
                    shift = (new - rad) / d
                    for q in range(3):
                        c[q] += (np.float64(tris[j, 3 * k + q]) - c[q]) * shift
                    rad = new
        # the growth steps round: make the radius exact for the final centre
        r2 = 0.0
        for j in range(a, b):
            for k in range(3):
                d2 = 0.0
                for q in range(3):
                    d2 += (np.float64(tris[j, 3 * k + q]) - c[q]) ** 2
                r2 = max(r2, d2)
        if br2 < r2:
            c = bc
            r2 = br2
        for q in range(3):
            out[v, q] = c[q]
        out[v, 3] = np.sqrt(r2) * (1.0 + 1e-12) + pad
    return out


@kernel
def _fit_obbs(tris, ranges, vrefs, pad, oriented):
    V = ranges.shape[0]
    out = np.zeros((V, 15))
    for v in range(V):
        if vrefs[v, 1] < 0:
            out[v, 3] = 1.0
            out[v, 7] = 1.0
            out[v, 11] = 1.0
            out[v, 12:15] = -1.0
            continue
        a, b = ranges[v, 0], ranges[v, 1]
        axes = np.eye(3)
        best_vol = np.inf
        best_c = np.zeros(3)
        best_h = np.zeros(3)
        best_axes = np.eye(3)
        for attempt in range(2 if oriented else 1):
            if attempt == 1:
                # area-weighted covariance of the surface (Gottschalk et al. 1996)
                area = 0.0
                mean = np.zeros(3)
                C = np.zeros((3, 3))
                for j in range(a, b):
                    p = np.empty((3, 3))
                    for k in range(3):
                        for q in range(3):
                            p[k, q] = tris[j, 3 * k + q]
                    e1 = p[1] - p[0]
                    e2 = p[2] - p[0]
                    cx = e1[1] * e2[2] - e1[2] * e2[1]
                    cy = e1[2] * e2[0] - e1[0] * e2[2]
                    cz = e1[0] * e2[1] - e1[1] * e2[0]
                    A = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)
                    m = (p[0] + p[1] + p[2]) / 3.0
                    area += A
                    mean += A * m
                    for r_ in range(3):
                        for s_ in range(3):
                            C[r_, s_] += A / 12.0 * (9.0 * m[r_] * m[s_] + p[0, r_] * p[0, s_]
                                                     + p[1, r_] * p[1, s_] + p[2, r_] * p[2, s_])
                if not area > 0.0:
                    continue
                mean /= area
                for r_ in range(3):
                    for s_ in range(3):
                        C[r_, s_] = C[r_, s_] / area - mean[r_] * mean[s_]
                w, vec = eigh3(C)
                for k in range(3):
                    for q in range(3):
                        axes[k, q] = vec[q, 2 - k]  # largest spread first
                # right-handed
                axes[2, 0] = axes[0, 1] * axes[1, 2] - axes[0, 2] * axes[1, 1]
                axes[2, 1] = axes[0, 2] * axes[1, 0] - axes[0, 0] * axes[1, 2]
                axes[2, 2] = axes[0, 0] * axes[1, 1] - axes[0, 1] * axes[1, 0]
            lo = np.full(3, np.inf)
            hi = np.full(3, -np.inf)
            for j in range(a, b):
                for k in range(3):
                    x = np.float64(tris[j, 3 * k])
                    y = np.float64(tris[j, 3 * k + 1])
                    z = np.float64(tris[j, 3 * k + 2])
                    for q in range(3):
                        d = axes[q, 0] * x + axes[q, 1] * y + axes[q, 2] * z
                        lo[q] = min(lo[q], d)
                        hi[q] = max(hi[q], d)
            h = 0.5 * (hi - lo)
            vol = (h[0] + pad) * (h[1] + pad) * (h[2] + pad)
            if vol < best_vol:
                best_vol = vol
                mid = 0.5 * (hi + lo)
                for q in range(3):
                    best_c[q] = axes[0, q] * mid[0] + axes[1, q] * mid[1] + axes[2, q] * mid[2]
                best_h[:] = h
                best_axes[:, :] = axes
        out[v, 0:3] = best_c
        for k in range(3):
            for q in range(3):
                out[v, 3 + 3 * k + q] = best_axes[k, q]
        for q in range(3):
            out[v, 12 + q] = best_h[q] * (1.0 + 1e-12) + pad
    return out


def fit_volumes(root, nodes, refs_view, tris, volume):
    """Fit ``volume`` (``"aabb"``, ``"sphere"`` or ``"obb"``) over the slots of a BVH layout.

    Parameters
    ----------
    root : (6,) float
    nodes : (R, 8 W) float
        The BVH rows (see :class:`spacetrees.bvh.BVHLayout`).
    refs_view : (R, 8 W) int
        ``nodes`` viewed as integers.
    tris : (m, 9) float

    Returns
    -------
    VolumeLayout
        Spheres are always fitted (they are cheap and bound the distance queries); OBBs are fitted
        for ``"obb"`` and are the slot boxes otherwise.
    """
    R = len(nodes)
    W = nodes.shape[1] // 8 if R else 4
    boxes = np.ascontiguousarray(nodes[:, : 6 * W].reshape(R, 6, W).transpose(0, 2, 1), dtype=np.float64)
    refs = np.ascontiguousarray(refs_view[:, 6 * W:].reshape(R, W, 2), dtype=np.int64)
    vrefs, ranges = _slot_refs(boxes.reshape(R, W, 6), refs)
    finite = np.isfinite(root)
    scale = float(np.abs(root[finite]).max()) if finite.any() else 1.0
    pad = PAD * max(scale, 1e-300)
    spheres = _fit_spheres(tris, ranges, vrefs, pad)
    obbs = _fit_obbs(tris, ranges, vrefs, pad, volume == "obb")
    return VolumeLayout(vrefs, spheres, obbs, ranges)


def fit_report(tris, vl, volume, per_level=64, seed=0, kinds=None):
    """The lecture's fit measure per level: object volume / bounding-volume volume.

    The object's volume under a node is the volume of the convex hull of its vertices (scipy's
    Qhull; a flat node has volume 0). At most ``per_level`` nodes per level are measured (a seeded
    sample), so the report costs well under a second on 100k triangles. ``kinds`` (``(V,)`` kind per
    volume id, a tree mixing volume types, :mod:`._mixed`) measures each node against its own kind and
    adds ``"kinds"`` (nodes of each kind) to every level.

    Returns
    -------
    dict
        ``{"volume": ..., "mean": mean over every measured node, "levels": [{"level", "nodes",
        "measured", "mean", "p10", "median", "p90"}, ...]}``.
    """
    from scipy.spatial import ConvexHull, QhullError

    V = len(vl.vrefs)
    R = (V - 1) // 4
    level = np.full(V, -1, np.int64)
    level[V - 1] = 0
    order = [V - 1]
    for v in order:  # breadth first
        idx, cnt = vl.vrefs[v]
        if cnt == 0:
            for s in range(4):
                c = 4 * idx + s
                if vl.vrefs[c, 1] >= 0 and c < V - 1:
                    level[c] = level[v] + 1
                    order.append(c)
    rng = np.random.default_rng(seed)
    levels, everything = [], []
    for L in range(int(level.max()) + 1 if R else 0):
        ids = np.flatnonzero(level == L)
        pick = ids if len(ids) <= per_level else rng.choice(ids, per_level, replace=False)
        fits = []
        for v in pick:
            a, b = vl.ranges[v]
            pts = np.asarray(tris[a:b], np.float64).reshape(-1, 3)
            try:
                hull = ConvexHull(pts).volume
            except (QhullError, ValueError):
                hull = 0.0
            kind = volume if kinds is None else _NAMES[kinds[v]]
            fits.append(hull / max(_bv_volume(vl, v, kind), 1e-300))
        fits = np.array(fits)
        everything.extend(fits.tolist())
        levels.append({"level": L, "nodes": int(len(ids)), "measured": int(len(pick)), "mean": float(fits.mean()),
                       "p10": float(np.percentile(fits, 10)), "median": float(np.median(fits)),
                       "p90": float(np.percentile(fits, 90))})
        if kinds is not None:
            names, counts = np.unique(kinds[ids], return_counts=True)
            levels[-1]["kinds"] = {_NAMES[int(c)]: int(n) for c, n in zip(names, counts)}
    return {"volume": volume, "mean": float(np.mean(everything)) if everything else 0.0, "levels": levels}


_NAMES = {code: name for name, code in KINDS.items()}


def _bv_volume(vl, v, volume):
    if volume == "sphere":
        return 4.0 / 3.0 * np.pi * vl.spheres[v, 3] ** 3
    return float(np.prod(2.0 * vl.obbs[v, 12:15]))
