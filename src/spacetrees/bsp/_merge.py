"""Merging edge-adjacent coplanar triangles into convex polygons before the BSP build.

A BSP tree's size is driven by the number of polygons it partitions: a wall made of 200 triangles
gives 200 candidate splitters (all with the same plane) and, when another plane cuts it, up to 200
splits where one would do. Merging the triangles of a planar region into a few convex polygons
first therefore gives fewer nodes and fewer fragments.

The merge is the greedy diagonal removal of Hertel and Mehlhorn ("Fast Triangulation of Simple
Polygons", FCT 1983): starting from the triangles, an edge shared by two coplanar pieces is removed
whenever the union stays convex, which only has to be checked at the edge's two endpoints. Pieces
are kept as cycles of half-edges (a doubly connected edge list, Muller and Preparata 1978), so a
merge is four pointer updates; pieces are grouped with a union-find. Edges are tried longest first
(fewer, fatter polygons).

Adjacency is exact: vertices are welded by identical position, and two triangles are neighbours
when one has the directed edge ``a -> b`` and the other ``b -> a`` (and no other triangle uses that
edge). Two triangles (and two pieces) are coplanar when their unit normals agree within
``cos_tol`` and every vertex of the piece merged in lies within ``dist_tol`` of the plane of the
piece it joins (the plane of that piece's first triangle, so tolerances never accumulate along a
chain of merges). Every vertex of every triangle stays on its polygon's boundary (a removed edge
never leaves an interior vertex), so a polygon of ``n`` vertices holds ``n - 2`` triangles.
"""

from __future__ import annotations

import numpy as np

from .._config import kernel
from ._build import unreliable


@kernel
def _find(parent, x):
    root = x
    while parent[root] != root:
        root = parent[root]
    while parent[x] != root:
        nx = parent[x]
        parent[x] = root
        x = nx
    return root


@kernel
def _turn_ok(P, x, a, y, nx, ny, nz):
    """True when the boundary ``x -> a -> y`` turns left (or goes straight on) about the normal."""
    ux = P[a, 0] - P[x, 0]
    uy = P[a, 1] - P[x, 1]
    uz = P[a, 2] - P[x, 2]
    wx = P[y, 0] - P[a, 0]
    wy = P[y, 1] - P[a, 1]
    wz = P[y, 2] - P[a, 2]
    cr = nx * (uy * wz - uz * wy) + ny * (uz * wx - ux * wz) + nz * (ux * wy - uy * wx)
    lu = np.sqrt(ux * ux + uy * uy + uz * uz)
    lw = np.sqrt(wx * wx + wy * wy + wz * wz)
    tol = 1e-12 * lu * lw
    if cr > tol:
        return True
    if cr < -tol:
        return False
    # (nearly) collinear: straight on is fine, a spike (turning back) is not
    return ux * wx + uy * wy + uz * wz > 0.0


def _candidates(P, vid, group, mergeable, dist_tol, cos_tol):
    """Triangle planes ``(m, 4)``, and the shared edges worth trying, longest first: ``(h1, h2)``
    half-edge pairs ``a -> b`` / ``b -> a`` of two mergeable, coplanar triangles of one group."""
    m = len(vid)
    a, b, c = P[vid[:, 0]], P[vid[:, 1]], P[vid[:, 2]]
    n = np.cross(b - a, c - a)
    ln = np.linalg.norm(n, axis=1)
    good = ln > 0
    n[good] /= ln[good, None]
    n[~good] = 0.0
    nrm = np.empty((m, 4))
    nrm[:, :3] = n
    nrm[:, 3] = -np.einsum("ij,ij->i", n, (a + b + c) / 3.0)
    org = vid.reshape(-1)
    dst = vid[:, [1, 2, 0]].reshape(-1)
    key = np.minimum(org, dst) * np.int64(len(P)) + np.maximum(org, dst)
    srt = np.argsort(key, kind="stable")
    ks = key[srt]
    if len(ks) < 2:
        return nrm, np.zeros(0, np.int64), np.zeros(0, np.int64)
    same = ks[1:] == ks[:-1]
    # pairs (srt[i], srt[i+1]) whose key occurs exactly twice
    first = np.flatnonzero(same)
    prev_same = np.zeros(len(ks), bool)
    prev_same[1:] = same
    next2 = np.zeros(len(ks), bool)
    next2[:-2] = same[1:]
    first = first[~prev_same[first] & ~next2[first]]
    h1, h2 = srt[first], srt[first + 1]
    t1, t2 = h1 // 3, h2 // 3
    o1 = vid[t1, (h1 % 3 + 2) % 3]
    o2 = vid[t2, (h2 % 3 + 2) % 3]
    s1 = np.einsum("ij,ij->i", nrm[t2, :3], P[o1]) + nrm[t2, 3]
    s2 = np.einsum("ij,ij->i", nrm[t1, :3], P[o2]) + nrm[t1, 3]
    ok = ((org[h1] != org[h2]) & (t1 != t2) & mergeable[t1] & mergeable[t2] & (group[t1] == group[t2])
          & (np.einsum("ij,ij->i", nrm[t1, :3], nrm[t2, :3]) >= cos_tol)
          & (np.abs(s1) <= dist_tol) & (np.abs(s2) <= dist_tol))
    h1, h2 = h1[ok], h2[ok]
    length = np.linalg.norm(P[org[h1]] - P[dst[h1]], axis=1)
    o = np.argsort(-length, kind="stable")
    return nrm, np.ascontiguousarray(h1[o]), np.ascontiguousarray(h2[o])


def merge_coplanar(P, vid, group, mergeable, dist_tol, cos_tol, max_verts):
    """Greedy merge of edge-adjacent coplanar triangles into convex polygons.

    Parameters
    ----------
    P : (V, 3) float64
        Welded vertex positions (one row per distinct position).
    vid : (m, 3) int64
        Vertex rows of each triangle (counter-clockwise about its normal).
    group : (m,) int64
        Only triangles of the same group are merged (the scene's geometry id: one colour each).
    mergeable : (m,) bool
        Triangles that may be merged (the others stay single).
    dist_tol : float
        Largest distance of a merged vertex from the plane of the piece it joins.
    cos_tol : float
        Smallest cosine between the normals of two pieces that are merged.
    max_verts : int
        Largest vertex count of a merged polygon.

    Returns
    -------
    poly_verts : (Vp, 3) float64
        Polygon vertices, polygon ``p`` being ``poly_verts[poly_voff[p]:poly_voff[p+1]]``
        (counter-clockwise, convex).
    poly_voff : (n+1,) int64
    poly_toff : (n+1,) int64
    poly_tris : (m,) int64
        Triangles of polygon ``p``: ``poly_tris[poly_toff[p]:poly_toff[p+1]]`` (ascending). Polygons
        come in the order of their first triangle.
    merges : int
        Number of edges removed (``m - n``).
    """
    P = np.ascontiguousarray(P, np.float64)
    vid = np.ascontiguousarray(vid, np.int64)
    nrm, h1, h2 = _candidates(P, vid, np.asarray(group), np.asarray(mergeable, bool), dist_tol, cos_tol)
    return _greedy(P, vid, nrm, h1, h2, float(dist_tol), float(cos_tol), int(max_verts))


@kernel
def _greedy(P, vid, nrm, cand_h1, cand_h2, dist_tol, cos_tol, max_verts):
    """The diagonal removal over the candidate edges, in their order (see :func:`merge_coplanar`)."""
    m = vid.shape[0]
    nh = 3 * m
    # half-edge cycles, one per triangle to begin with
    nxt = np.empty(nh, np.int64)
    prv = np.empty(nh, np.int64)
    org = np.empty(nh, np.int64)
    for t in range(m):
        for k in range(3):
            h = 3 * t + k
            nxt[h] = 3 * t + (k + 1) % 3
            prv[h] = 3 * t + (k + 2) % 3
            org[h] = vid[t, k]
    parent = np.arange(m)
    count = np.full(m, 3, np.int64)
    start = np.arange(0, nh, 3)
    merges = 0
    for q in range(cand_h1.shape[0]):
        h1 = cand_h1[q]
        h2 = cand_h2[q]
        r1 = _find(parent, h1 // 3)
        r2 = _find(parent, h2 // 3)
        if r1 == r2 or count[r1] + count[r2] - 2 > max_verts:
            continue
        # the pieces' reference planes are those of their root triangles
        nx = nrm[r1, 0]
        ny = nrm[r1, 1]
        nz = nrm[r1, 2]
        if nx * nrm[r2, 0] + ny * nrm[r2, 1] + nz * nrm[r2, 2] < cos_tol:
            continue
        ok = True
        h = h2
        for _ in range(count[r2]):
            v = org[h]
            if abs(nx * P[v, 0] + ny * P[v, 1] + nz * P[v, 2] + nrm[r1, 3]) > dist_tol:
                ok = False
                break
            h = nxt[h]
        if not ok:
            continue
        # h1: a -> b in piece 1, h2: b -> a in piece 2; new corners at a and at b
        a = org[h1]
        b = org[h2]
        if not _turn_ok(P, org[prv[h1]], a, org[nxt[nxt[h2]]], nx, ny, nz):
            continue
        if not _turn_ok(P, org[prv[h2]], b, org[nxt[nxt[h1]]], nx, ny, nz):
            continue
        p1 = prv[h1]
        n1 = nxt[h1]
        p2 = prv[h2]
        n2 = nxt[h2]
        nxt[p1] = n2
        prv[n2] = p1
        nxt[p2] = n1
        prv[n1] = p2
        parent[r2] = r1
        count[r1] += count[r2] - 2
        start[r1] = p1
        merges += 1
    # polygons in the order of their first triangle
    pid = np.full(m, -1, np.int64)
    roots = np.empty(m, np.int64)
    n = 0
    tri_poly = np.empty(m, np.int64)
    for t in range(m):
        r = _find(parent, t)
        if pid[r] < 0:
            pid[r] = n
            roots[n] = r
            n += 1
        tri_poly[t] = pid[r]
    poly_voff = np.zeros(n + 1, np.int64)
    for p in range(n):
        poly_voff[p + 1] = poly_voff[p] + count[roots[p]]
    poly_verts = np.empty((poly_voff[n], 3))
    for p in range(n):
        h = start[roots[p]]
        for q in range(count[roots[p]]):
            v = org[h]
            poly_verts[poly_voff[p] + q, 0] = P[v, 0]
            poly_verts[poly_voff[p] + q, 1] = P[v, 1]
            poly_verts[poly_voff[p] + q, 2] = P[v, 2]
            h = nxt[h]
    poly_toff = np.zeros(n + 1, np.int64)
    for t in range(m):
        poly_toff[tri_poly[t] + 1] += 1
    for p in range(n):
        poly_toff[p + 1] += poly_toff[p]
    fill = poly_toff[:n].copy()
    poly_tris = np.empty(m, np.int64)
    for t in range(m):
        p = tri_poly[t]
        poly_tris[fill[p]] = t
        fill[p] += 1
    return poly_verts, poly_voff, poly_toff, poly_tris, merges


def weld(verts):
    """Rows of identical positions: ``(P (V, 3), inverse (n,))`` with ``P[inverse] == verts``."""
    if len(verts) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    o = np.lexsort((verts[:, 2], verts[:, 1], verts[:, 0]))
    s = verts[o]
    new = np.ones(len(s), bool)
    new[1:] = np.any(s[1:] != s[:-1], axis=1)
    ids = np.cumsum(new) - 1
    inv = np.empty(len(verts), np.int64)
    inv[o] = ids
    return np.ascontiguousarray(s[new]), inv


#: Merge tolerances: a merged vertex lies within this fraction of ``eps`` of the plane of the polygon
#: it joins, normals agree within about 1.4e-3 rad, and a merged polygon has at most this many vertices
#: (so at most 30 triangles).
MERGE_DIST, MERGE_COS, MERGE_MAX_VERTS = 0.25, 1.0 - 1e-6, 32


def merge_polygons(verts, group, eps_abs):
    """Merge edge-adjacent coplanar triangles into convex polygons (see the module's docstring).

    Parameters
    ----------
    verts : (3m, 3) float64
        Triangle vertices, three rows per triangle.
    group : (m,) int64
        Triangles of different groups (objects) are never merged.
    eps_abs : float
        The tree's plane half-thickness.

    Returns
    -------
    poly_verts : (V, 3) float64
    poly_voff : (n+1,) int64
        Polygon ``p`` is ``poly_verts[poly_voff[p]:poly_voff[p+1]]``.
    poly_toff : (n+1,) int64
    poly_tris : (m,) int64
        Its triangles (rows) ``poly_tris[poly_toff[p]:poly_toff[p+1]]``.
    """
    m = len(verts) // 3
    P, inv = weld(verts)
    vid = np.ascontiguousarray(inv.reshape(m, 3))
    group = np.ascontiguousarray(group, dtype=np.int64)
    # triangles that would be left loose stay single
    _, _, bad = unreliable(verts, np.arange(0, 3 * m + 1, 3, dtype=np.int64), eps_abs)
    mergeable = ~bad
    while True:
        pv, pvo, pto, ptr, _ = merge_coplanar(P, vid, group, mergeable, MERGE_DIST * eps_abs, MERGE_COS,
                                                     MERGE_MAX_VERTS)
        # a merged polygon whose own plane does not hold its vertices within eps/2: un-merge it
        _, _, badp = unreliable(pv, pvo, eps_abs)
        badp &= np.diff(pto) > 1
        if not badp.any():
            return pv, pvo, pto, ptr
        counts = np.diff(pto)
        mergeable[ptr[np.repeat(badp, counts)]] = False
