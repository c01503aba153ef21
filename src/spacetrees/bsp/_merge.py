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


@kernel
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
    m = vid.shape[0]
    nrm = np.zeros((m, 4))
    for t in range(m):
        a = vid[t, 0]
        b = vid[t, 1]
        c = vid[t, 2]
        ux = P[b, 0] - P[a, 0]
        uy = P[b, 1] - P[a, 1]
        uz = P[b, 2] - P[a, 2]
        wx = P[c, 0] - P[a, 0]
        wy = P[c, 1] - P[a, 1]
        wz = P[c, 2] - P[a, 2]
        nx = uy * wz - uz * wy
        ny = uz * wx - ux * wz
        nz = ux * wy - uy * wx
        ln = np.sqrt(nx * nx + ny * ny + nz * nz)
        if ln > 0.0:
            nx /= ln
            ny /= ln
            nz /= ln
            nrm[t, 0] = nx
            nrm[t, 1] = ny
            nrm[t, 2] = nz
            nrm[t, 3] = -(nx * (P[a, 0] + P[b, 0] + P[c, 0]) + ny * (P[a, 1] + P[b, 1] + P[c, 1])
                          + nz * (P[a, 2] + P[b, 2] + P[c, 2])) / 3.0
    # half-edge h = 3 t + k runs from vid[t, k] to vid[t, (k + 1) % 3]
    nh = 3 * m
    nv = P.shape[0]
    key = np.empty(nh, np.int64)
    for t in range(m):
        for k in range(3):
            a = vid[t, k]
            b = vid[t, (k + 1) % 3]
            key[3 * t + k] = min(a, b) * nv + max(a, b)
    srt = np.argsort(key)
    cand_h = np.empty(nh // 2 + 1, np.int64)
    cand_len = np.empty(nh // 2 + 1)
    nc = 0
    i = 0
    while i < nh:
        j = i + 1
        while j < nh and key[srt[j]] == key[srt[i]]:
            j += 1
        if j - i == 2:
            h1 = srt[i]
            h2 = srt[i + 1]
            t1 = h1 // 3
            t2 = h2 // 3
            a1 = vid[t1, h1 % 3]
            a2 = vid[t2, h2 % 3]
            if a1 != a2 and t1 != t2 and mergeable[t1] and mergeable[t2] and group[t1] == group[t2]:
                dot = nrm[t1, 0] * nrm[t2, 0] + nrm[t1, 1] * nrm[t2, 1] + nrm[t1, 2] * nrm[t2, 2]
                o1 = vid[t1, (h1 % 3 + 2) % 3]
                o2 = vid[t2, (h2 % 3 + 2) % 3]
                s1 = nrm[t2, 0] * P[o1, 0] + nrm[t2, 1] * P[o1, 1] + nrm[t2, 2] * P[o1, 2] + nrm[t2, 3]
                s2 = nrm[t1, 0] * P[o2, 0] + nrm[t1, 1] * P[o2, 1] + nrm[t1, 2] * P[o2, 2] + nrm[t1, 3]
                if dot >= cos_tol and abs(s1) <= dist_tol and abs(s2) <= dist_tol:
                    b1 = vid[t1, (h1 % 3 + 1) % 3]
                    ex = P[b1, 0] - P[a1, 0]
                    ey = P[b1, 1] - P[a1, 1]
                    ez = P[b1, 2] - P[a1, 2]
                    cand_h[nc] = h1 if h1 < h2 else h2
                    cand_len[nc] = -(ex * ex + ey * ey + ez * ez)
                    nc += 1
        i = j
    twin = np.full(nh, -1, np.int64)
    i = 0
    while i < nh:
        j = i + 1
        while j < nh and key[srt[j]] == key[srt[i]]:
            j += 1
        if j - i == 2:
            twin[srt[i]] = srt[i + 1]
            twin[srt[i + 1]] = srt[i]
        i = j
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
    order = np.argsort(cand_len[:nc], kind="mergesort")
    merges = 0
    for q in range(nc):
        h1 = cand_h[order[q]]
        h2 = twin[h1]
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
