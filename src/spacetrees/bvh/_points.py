"""Point kernels of the wide BVH: nearest-first closest point, and the fast generalized winding number.

Closest point: a walk from the root that tests the ``WIDTH`` child boxes of a row by their squared
distance to the point (:func:`~spacetrees._kernels.points.box_dist2`), tests the triangles of the leaf
children nearest first, and pushes the interior children farthest first, so the nearest subtree is
visited next; a popped subtree whose box lies beyond the best distance found is skipped.

Winding number: the hierarchical evaluation of Barill, Dickson, Schmidt, Levin and Jacobson, "Fast
Winding Numbers for Soups and Clouds" (SIGGRAPH 2018), to first order: each child slot of a row carries
the area-weighted normal sum ``N`` of its triangles, their area-weighted centroid ``c`` and the radius
``r`` of a ball about ``c`` holding them; a slot with ``|p - c| > beta r`` contributes its dipole
``N . (c - p) / (4 pi |c - p|^3)``, nearer slots are opened, and leaves sum exact solid angles.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .._config import RAY_CHUNK, kernel, parallel_kernel
from .._kernels.points import (INV_4PI, PRUNE, box_dist2, dipole, point_begin, take_nearer,
                               solid_angle, tri_edges, write_point)
from ._traverse import STACK_SIZE, WIDTH

#: Barill et al.'s accuracy parameter: a cluster is approximated when the point is farther than
#: ``BETA`` times its radius from its centre.
BETA = 2.0
#: Columns of the per-slot cluster data: ``nx, ny, nz, cx, cy, cz, r, area``.
CLUSTER = 8


@parallel_kernel
def _closest(root, nodes, refs, tris, prim_ids, P, r2, out_d, out_prim, out_u, out_v, out_q):
    n = P.shape[0]
    W = WIDTH
    rows = nodes.shape[0]
    for c in prange((n + RAY_CHUNK - 1) // RAY_CHUNK):
        stack_r = np.empty(STACK_SIZE + W, np.int64)
        stack_d = np.empty(STACK_SIZE + W)
        sd = np.empty(W)
        ss = np.empty(W, np.int64)
        warm = -1
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            px, py, pz, best_d2, best_p, best_j, bu, bv = point_begin(P, i, r2)
            sp = 0
            if warm >= 0:  # the previous point's triangle bounds the distance (points come in Morton order)
                best_d2, best_p, best_j, bu, bv = take_nearer(tris, prim_ids, warm, px, py, pz, best_d2, best_p, best_j,
                                                              bu, bv)
            if rows > 0:
                stack_r[0] = 0
                stack_d[0] = box_dist2(np.float64(root[0]), np.float64(root[1]), np.float64(root[2]),
                                       np.float64(root[3]), np.float64(root[4]), np.float64(root[5]), px, py, pz)
                sp = 1
            while sp > 0:
                sp -= 1
                row = stack_r[sp]
                if stack_d[sp] > best_d2 * PRUNE:
                    continue
                k = 0
                for s in range(W):
                    lox = np.float64(nodes[row, s])
                    hix = np.float64(nodes[row, 3 * W + s])
                    if not lox <= hix:  # unused slot (inverted box)
                        continue
                    d = box_dist2(lox, np.float64(nodes[row, W + s]), np.float64(nodes[row, 2 * W + s]),
                                  hix, np.float64(nodes[row, 4 * W + s]), np.float64(nodes[row, 5 * W + s]),
                                  px, py, pz)
                    if d > best_d2 * PRUNE:
                        continue
                    q = k  # insertion by distance, ascending
                    while q > 0 and sd[q - 1] > d:
                        sd[q] = sd[q - 1]
                        ss[q] = ss[q - 1]
                        q -= 1
                    sd[q] = d
                    ss[q] = s
                    k += 1
                for q in range(k):  # leaves, nearest first
                    s = ss[q]
                    cnt = refs[row, 6 * W + 2 * s + 1]
                    if cnt > 0 and sd[q] <= best_d2 * PRUNE:
                        first = refs[row, 6 * W + 2 * s]
                        for j in range(first, first + cnt):
                            best_d2, best_p, best_j, bu, bv = take_nearer(tris, prim_ids, j, px, py, pz, best_d2, best_p,
                                                                                 best_j, bu, bv)
                for q in range(k - 1, -1, -1):  # interior children, farthest pushed first
                    s = ss[q]
                    if refs[row, 6 * W + 2 * s + 1] == 0 and sd[q] <= best_d2 * PRUNE:
                        stack_r[sp] = refs[row, 6 * W + 2 * s]
                        stack_d[sp] = sd[q]
                        sp += 1
            write_point(tris, i, best_j, best_p, best_d2, bu, bv, out_d, out_prim, out_u, out_v, out_q)
            warm = best_j


@kernel
def _clusters(nodes, refs, tris, out):
    """Fill ``out`` (r, W, CLUSTER) bottom up (children rows come after their parents)."""
    W = WIDTH
    for row in range(nodes.shape[0] - 1, -1, -1):
        for s in range(W):
            for q in range(CLUSTER):
                out[row, s, q] = 0.0
            if not np.float64(nodes[row, s]) <= np.float64(nodes[row, 3 * W + s]):
                continue
            idx = refs[row, 6 * W + 2 * s]
            cnt = refs[row, 6 * W + 2 * s + 1]
            nx = ny = nz = 0.0
            cx = cy = cz = 0.0
            area = 0.0
            if cnt > 0:
                for j in range(idx, idx + cnt):
                    ax, ay, az, ux, uy, uz, vx, vy, vz = tri_edges(tris, j)
                    tx = 0.5 * (uy * vz - uz * vy)
                    ty = 0.5 * (uz * vx - ux * vz)
                    tz = 0.5 * (ux * vy - uy * vx)
                    a = np.sqrt(tx * tx + ty * ty + tz * tz) + 1e-300
                    nx += tx
                    ny += ty
                    nz += tz
                    cx += a * (ax + (ux + vx) / 3.0)
                    cy += a * (ay + (uy + vy) / 3.0)
                    cz += a * (az + (uz + vz) / 3.0)
                    area += a
                cx /= area
                cy /= area
                cz /= area
                r = 0.0
                for j in range(idx, idx + cnt):
                    for k in range(3):
                        dx = np.float64(tris[j, 3 * k]) - cx
                        dy = np.float64(tris[j, 3 * k + 1]) - cy
                        dz = np.float64(tris[j, 3 * k + 2]) - cz
                        r = max(r, np.sqrt(dx * dx + dy * dy + dz * dz))
            else:
                for t in range(W):
                    a = out[idx, t, 7]
                    if a > 0.0:
                        nx += out[idx, t, 0]
                        ny += out[idx, t, 1]
                        nz += out[idx, t, 2]
                        cx += a * out[idx, t, 3]
                        cy += a * out[idx, t, 4]
                        cz += a * out[idx, t, 5]
                        area += a
                if area > 0.0:
                    cx /= area
                    cy /= area
                    cz /= area
                r = 0.0
                for t in range(W):
                    if out[idx, t, 7] > 0.0:
                        dx = out[idx, t, 3] - cx
                        dy = out[idx, t, 4] - cy
                        dz = out[idx, t, 5] - cz
                        r = max(r, np.sqrt(dx * dx + dy * dy + dz * dz) + out[idx, t, 6])
            out[row, s, 0] = nx
            out[row, s, 1] = ny
            out[row, s, 2] = nz
            out[row, s, 3] = cx
            out[row, s, 4] = cy
            out[row, s, 5] = cz
            out[row, s, 6] = r * (1.0 + 1e-12)
            out[row, s, 7] = area


@parallel_kernel
def _winding(nodes, refs, tris, clusters, P, beta, out_w):
    """Winding number at each point; ``beta <= 0`` opens every cluster (exact)."""
    n = P.shape[0]
    W = WIDTH
    rows = nodes.shape[0]
    b2 = beta * beta
    for c in prange((n + RAY_CHUNK - 1) // RAY_CHUNK):
        stack = np.empty(4 * STACK_SIZE + W, np.int64)
        for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
            px = P[i, 0]
            py = P[i, 1]
            pz = P[i, 2]
            w = 0.0
            sp = 0
            if rows > 0:
                stack[0] = 0
                sp = 1
            while sp > 0:
                sp -= 1
                row = stack[sp]
                for s in range(W):
                    area = clusters[row, s, 7]
                    if not area > 0.0:
                        continue
                    cx = clusters[row, s, 3]
                    cy = clusters[row, s, 4]
                    cz = clusters[row, s, 5]
                    r = clusters[row, s, 6]
                    dx = cx - px
                    dy = cy - py
                    dz = cz - pz
                    if beta > 0.0 and dx * dx + dy * dy + dz * dz > b2 * r * r:
                        w += dipole(clusters[row, s, 0], clusters[row, s, 1], clusters[row, s, 2],
                                    cx, cy, cz, px, py, pz)
                        continue
                    idx = refs[row, 6 * W + 2 * s]
                    cnt = refs[row, 6 * W + 2 * s + 1]
                    if cnt > 0:
                        acc = 0.0
                        for j in range(idx, idx + cnt):
                            acc += solid_angle(tris, j, px, py, pz)
                        w += acc * INV_4PI
                    else:
                        stack[sp] = idx
                        sp += 1
            out_w[i] = w


def _layout(accel):
    L = accel.layout
    refs = L.nodes.view(np.int32 if L.nodes.dtype.itemsize == 4 else np.int64)
    return L.root, L.nodes, refs, L.tris, L.prim_ids


def closest(accel, P, r2, out_d, out_prim, out_u, out_v, out_q):
    """Closest point of every point of ``P`` (n, 3) within ``sqrt(r2)`` (the point-query entry point)."""
    _closest(*_layout(accel), P, r2, out_d, out_prim, out_u, out_v, out_q)


def winding(accel, P, out_w, exact=False):
    """Generalized winding number at every point of ``P`` (n, 3): Barill's first-order hierarchy
    (``BETA``), or every triangle's solid angle when ``exact``. The cluster data are computed on first use
    and kept on ``accel``."""
    _, nodes, refs, tris, _ = _layout(accel)
    clusters = getattr(accel, "_winding_clusters", None)
    if clusters is None:
        clusters = np.zeros((len(nodes), WIDTH, CLUSTER))
        if len(nodes):
            _clusters(nodes, refs, tris, clusters)
        accel._winding_clusters = clusters
    _winding(nodes, refs, tris, clusters, P, -1.0 if exact else BETA, out_w)
