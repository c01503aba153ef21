"""Polyhedral set operations of closed meshes by BSP solids (Naylor, Amanatides and Thibault,
"Merging BSP Trees Yields Polyhedral Set Operations", SIGGRAPH 1990; Thibault and Naylor 1987).

Each mesh becomes a BSP solid (its autopartition, :mod:`spacetrees.bsp._solid`). The boundary of
``A op B`` is made of pieces of the two boundaries: every fragment of ``A``'s tree is sent down
``B``'s tree and cut into pieces lying in ``B``'s in or out cells, and the other way round; a piece
is kept by the cell it lies in:

=============  ====================  =====================================
op             pieces of ``A``       pieces of ``B``
=============  ====================  =====================================
union          outside ``B``         outside ``A``
intersection   inside ``B``          inside ``A``
difference     outside ``B``         inside ``A``, turned inside out
=============  ====================  =====================================

Coplanar faces (a piece lying in a node's plane): the piece is classified by the region on one of
its sides, chosen per operation and operand so that two coincident faces give one face when the
solids lie on the same side and none when they lie on opposite sides (touching solids).

The pieces are then made into one closed triangle mesh: vertices within a small tolerance are
welded (the same point reached by cutting ``A``'s polygon with ``B``'s plane and ``B``'s polygon
with ``A``'s differs by rounding), T-junctions are removed by inserting into each unmatched edge the
vertices lying on it (the cuts of a tree do not cut the neighbour across an edge at the same
points), and each convex piece is triangulated (a fan from a corner, or from its centroid when it has
vertices in the middle of its sides).
"""

from __future__ import annotations

import numpy as np

from .._config import kernel
from ._merge import _find
from ._solid import boundary_fragments, classify_polygons

#: Per operation: (keep A pieces inside B, A's coplanar rule same/opposite -> back, keep B pieces
#: inside A, B's rule, turn B's pieces inside out).
RULES = {
    "union": (False, False, True, False, True, True, False),
    "intersection": (True, True, False, True, False, False, False),
    "difference": (False, True, False, True, False, False, True),
}

#: Plane half thickness of the solids, relative to the diagonal of both meshes' box; vertices
#: closer than ``WELD`` times it are welded.
EPS, WELD = 1e-10, 4.0
#: Least plane thickness relative to the largest coordinate (a few hundred float64 roundings).
ROUNDING = 256 * np.finfo(np.float64).eps
#: Build options of the solids: a cheap scored choice (on a 3,000-triangle armadillo: 0.18 s and
#: 5,824 fragments, against 5.4 s and 4,953 with the painter's default sampling, 0.13 s and 9,932
#: with random splitters).
TREE_OPTIONS = {"heuristic": "mix", "lookahead": 0, "candidates": 8, "area_candidates": 0, "eval_sample": 256}


@kernel
def weld_points(P, tol):
    """Union of points within ``tol`` (a sweep along a generic direction). Returns ``(rep (n,),
    n_unique)``: ``rep[i]`` is the index of point ``i``'s group, in ``0 .. n_unique-1``."""
    n = P.shape[0]
    gx, gy, gz = 0.5773502691896258 + 0.1234, 0.5773502691896258 - 0.0567, 0.5773502691896258 - 0.0321
    ln = np.sqrt(gx * gx + gy * gy + gz * gz)
    proj = np.empty(n)
    for i in range(n):
        proj[i] = (gx * P[i, 0] + gy * P[i, 1] + gz * P[i, 2]) / ln
    order = np.argsort(proj)
    parent = np.arange(n)
    t2 = tol * tol
    for ii in range(n):
        i = order[ii]
        for jj in range(ii + 1, n):
            j = order[jj]
            if proj[j] - proj[i] > tol:
                break
            dx = P[i, 0] - P[j, 0]
            dy = P[i, 1] - P[j, 1]
            dz = P[i, 2] - P[j, 2]
            if dx * dx + dy * dy + dz * dz <= t2:
                ri = _find(parent, i)
                rj = _find(parent, j)
                if ri != rj:
                    parent[max(ri, rj)] = min(ri, rj)
    rep = np.empty(n, np.int64)
    ids = np.full(n, -1, np.int64)
    m = 0
    for i in range(n):
        r = _find(parent, i)
        if ids[r] < 0:
            ids[r] = m
            m += 1
        rep[i] = ids[r]
    return rep, m


@kernel
def _clean_polygons(ids, off):
    """Drop consecutive repeats (cyclically) from each polygon of vertex ids, and polygons left with
    fewer than 3 vertices."""
    n = off.shape[0] - 1
    out = np.empty(ids.shape[0], np.int64)
    ooff = np.zeros(n + 1, np.int64)
    m = 0
    no = 0
    for p in range(n):
        s = m
        for q in range(off[p], off[p + 1]):
            v = ids[q]
            if m > s and out[m - 1] == v:
                continue
            out[m] = v
            m += 1
        while m - s > 1 and out[m - 1] == out[s]:
            m -= 1
        if m - s < 3:
            m = s
            continue
        no += 1
        ooff[no] = m
    return out[:m].copy(), ooff[:no + 1].copy()


@kernel
def _insert_on_edges(P, ids, off, unmatched, cand, tol):
    """Insert into every unmatched edge of the polygons the candidate vertices lying on it (within
    ``tol`` of the segment, strictly between its ends), in order along the edge.

    Returns the new ``(ids, off)`` and ``(n,) bool``: polygons that got a vertex.
    """
    n = off.shape[0] - 1
    nc = cand.shape[0]
    cx = np.empty(nc)
    for i in range(nc):
        cx[i] = P[cand[i], 0]
    o = np.argsort(cx)
    cs = cand[o]
    cxs = cx[o]
    cap = ids.shape[0] + 16
    out = np.empty(cap, np.int64)
    ooff = np.zeros(n + 1, np.int64)
    grew = np.zeros(n, np.bool_)
    m = 0
    tbuf = np.empty(16)
    vbuf = np.empty(16, np.int64)
    for p in range(n):
        c = off[p + 1] - off[p]
        for q in range(c):
            u = ids[off[p] + q]
            v = ids[off[p] + (q + 1) % c]
            if m + 1 > out.shape[0]:
                tmp = np.empty(2 * out.shape[0], np.int64)
                tmp[:m] = out[:m]
                out = tmp
            out[m] = u
            m += 1
            if not unmatched[off[p] + q]:
                continue
            ux, uy, uz = P[u, 0], P[u, 1], P[u, 2]
            dx, dy, dz = P[v, 0] - ux, P[v, 1] - uy, P[v, 2] - uz
            l2 = dx * dx + dy * dy + dz * dz
            if not l2 > 0.0:
                continue
            lo = min(ux, P[v, 0]) - tol
            hi = max(ux, P[v, 0]) + tol
            k = 0
            j = np.searchsorted(cxs, lo)
            while j < nc and cxs[j] <= hi:
                w = cs[j]
                j += 1
                if w == u or w == v:
                    continue
                wx, wy, wz = P[w, 0] - ux, P[w, 1] - uy, P[w, 2] - uz
                t = (wx * dx + wy * dy + wz * dz) / l2
                if t <= 0.0 or t >= 1.0:
                    continue
                ex, ey, ez = wx - t * dx, wy - t * dy, wz - t * dz
                if ex * ex + ey * ey + ez * ez > tol * tol:
                    continue
                if k == tbuf.shape[0]:
                    t2 = np.empty(2 * k)
                    t2[:k] = tbuf
                    tbuf = t2
                    v2 = np.empty(2 * k, np.int64)
                    v2[:k] = vbuf
                    vbuf = v2
                tbuf[k] = t
                vbuf[k] = w
                k += 1
            if k:
                grew[p] = True
                srt = np.argsort(tbuf[:k])
                if m + k > out.shape[0]:
                    tmp = np.empty(2 * (m + k), np.int64)
                    tmp[:m] = out[:m]
                    out = tmp
                for r in range(k):
                    out[m] = vbuf[srt[r]]
                    m += 1
        ooff[p + 1] = m
    return out[:m].copy(), ooff, grew


@kernel
def _triangulate(P, ids, off, centroid):
    """Triangles of the convex polygons: a fan from the first vertex, or (``centroid[p]``) from a new
    vertex at the polygon's centroid. Returns ``(faces (t, 3), centres (c, 3))``; centre ``j`` is
    vertex ``P.shape[0] + j``."""
    n = off.shape[0] - 1
    nt = 0
    nc = 0
    for p in range(n):
        c = off[p + 1] - off[p]
        if centroid[p]:
            nt += c
            nc += 1
        else:
            nt += c - 2
    faces = np.empty((nt, 3), np.int64)
    centres = np.empty((nc, 3))
    t = 0
    j = 0
    base = P.shape[0]
    for p in range(n):
        s = off[p]
        c = off[p + 1] - s
        if centroid[p]:
            x = 0.0
            y = 0.0
            z = 0.0
            for q in range(c):
                x += P[ids[s + q], 0]
                y += P[ids[s + q], 1]
                z += P[ids[s + q], 2]
            centres[j, 0] = x / c
            centres[j, 1] = y / c
            centres[j, 2] = z / c
            for q in range(c):
                faces[t, 0] = base + j
                faces[t, 1] = ids[s + q]
                faces[t, 2] = ids[s + (q + 1) % c]
                t += 1
            j += 1
        else:
            for q in range(1, c - 1):
                faces[t, 0] = ids[s]
                faces[t, 1] = ids[s + q]
                faces[t, 2] = ids[s + q + 1]
                t += 1
    return faces, centres


def _flat_corners(P, ids, off, tol):
    """(n,) bool: polygons with a vertex (nearly) on the line of its neighbours."""
    n = len(off) - 1
    if n == 0:
        return np.zeros(0, bool)
    owner = np.repeat(np.arange(n), np.diff(off))
    idx = np.arange(len(ids))
    start = off[owner]
    cnt = np.diff(off)[owner]
    prv = ids[start + (idx - start - 1) % cnt]
    nxt = ids[start + (idx - start + 1) % cnt]
    a, b, c = P[prv], P[ids], P[nxt]
    u, w = b - a, c - b
    cross = np.linalg.norm(np.cross(u, w), axis=1)
    lu, lw = np.linalg.norm(u, axis=1), np.linalg.norm(w, axis=1)
    # distance of the corner from the line through its neighbours
    height = cross / np.maximum(np.linalg.norm(c - a, axis=1), 1e-300)
    flat = (height <= tol) | (cross <= 1e-12 * lu * lw)
    bad = np.zeros(n, bool)
    np.logical_or.at(bad, owner, flat)
    return bad


def assemble(verts, off, tol):
    """One triangle mesh from convex polygons (wound outward) that together bound a solid.

    Parameters
    ----------
    verts : (V, 3) float64
    off : (n+1,) int64
        Polygon ``p`` is ``verts[off[p]:off[p+1]]``.
    tol : float
        Weld distance.

    Returns
    -------
    vertices : (v, 3) float64
    faces : (t, 3) int64
    """
    if len(off) < 2:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    verts = np.ascontiguousarray(verts, np.float64)
    rep, m = weld_points(verts, float(tol))
    P = np.zeros((m, 3))
    P[rep] = verts  # one of each group's points (all lie within tol)
    ids, off = _clean_polygons(rep, np.ascontiguousarray(off, np.int64))
    # half-edges with no reverse twin: T-junctions (or slivers)
    n = len(off) - 1
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    owner = np.repeat(np.arange(n), np.diff(off))
    idx = np.arange(len(ids))
    nxt = ids[off[owner] + (idx - off[owner] + 1) % np.diff(off)[owner]]
    key = ids * np.int64(m) + nxt
    rev = nxt * np.int64(m) + ids
    unmatched = ~np.isin(rev, key)
    grew = np.zeros(n, bool)
    if unmatched.any():
        cand = np.unique(np.concatenate([ids[unmatched], nxt[unmatched]]))
        ids, off, grew = _insert_on_edges(P, ids, off, unmatched, cand, float(tol))
    centroid = grew | _flat_corners(P, ids, off, float(tol))
    faces, centres = _triangulate(P, ids, off, centroid)
    vertices = np.concatenate([P, centres]) if len(centres) else P
    used = np.zeros(len(vertices), bool)
    used[faces.reshape(-1)] = True
    remap = np.cumsum(used) - 1
    return np.ascontiguousarray(vertices[used]), np.ascontiguousarray(remap[faces])


def _classify(verts, off, normals, other, eps, same_back, opp_back):
    """:func:`classify_polygons` of the polygons that meet the other solid's box; those that do not
    lie outside it whole."""
    n = len(off) - 1
    if n == 0 or len(other.planes) == 0:
        return off, verts, np.zeros(n, bool)
    lo = np.minimum.reduceat(verts, off[:-1], axis=0)
    hi = np.maximum.reduceat(verts, off[:-1], axis=0)
    box = other.sub_box[0]
    far = np.any(lo > box[3:] + eps, axis=1) | np.any(hi < box[:3] - eps, axis=1)
    near = np.flatnonzero(~far)
    cnt = np.diff(off)
    sel = np.repeat(~far, cnt)
    n_off = np.zeros(len(near) + 1, np.int64)
    n_off[1:] = np.cumsum(cnt[near])
    p_off, p_v, _, p_in = classify_polygons(np.ascontiguousarray(verts[sel]), n_off, np.ascontiguousarray(normals[near]),
                                            other.planes, other.children, eps, same_back, opp_back)
    fv = verts[~sel]
    f_off = np.zeros(n - len(near) + 1, np.int64)
    f_off[1:] = np.cumsum(cnt[far])
    all_off = np.concatenate([p_off, p_off[-1] + f_off[1:]])
    return all_off, np.concatenate([p_v, fv]), np.concatenate([p_in, np.zeros(n - len(near), bool)])


def boolean_pieces(tree_a, tree_b, op, eps_abs):
    """The kept, outward-wound pieces of both boundaries for ``op`` (see the module's table):
    ``(verts (V, 3), off (q+1,), counts dict)``."""
    in_a, a_same, a_opp, in_b, b_same, b_opp, flip_b = RULES[op]
    va, oa, na = boundary_fragments(tree_a)
    vb, ob, nb = boundary_fragments(tree_b)
    La, Lb = tree_a.layout, tree_b.layout
    pa_off, pa_v, pa_in = _classify(va, oa, na, Lb, eps_abs, a_same, a_opp)
    pb_off, pb_v, pb_in = _classify(vb, ob, nb, La, eps_abs, b_same, b_opp)
    polys = []
    for p_off, p_v, p_in, want, flip in ((pa_off, pa_v, pa_in, in_a, False), (pb_off, pb_v, pb_in, in_b, flip_b)):
        for j in np.flatnonzero(p_in == want):
            poly = p_v[p_off[j]:p_off[j + 1]]
            polys.append(poly[::-1] if flip else poly)
    counts = {"fragments_a": len(oa) - 1, "fragments_b": len(ob) - 1, "pieces_a": len(pa_off) - 1,
              "pieces_b": len(pb_off) - 1, "kept": len(polys)}
    if not polys:
        return np.zeros((0, 3)), np.zeros(1, np.int64), counts
    off = np.zeros(len(polys) + 1, np.int64)
    off[1:] = np.cumsum([len(p) for p in polys])
    return np.ascontiguousarray(np.concatenate(polys)), off, counts


def signed_volume(vertices, faces):
    """Volume enclosed by a closed triangle mesh (negative when it is wound inward)."""
    if len(faces) == 0:
        return 0.0
    v = np.asarray(vertices, np.float64)
    c = v.mean(axis=0)
    a, b, d = v[faces[:, 0]] - c, v[faces[:, 1]] - c, v[faces[:, 2]] - c
    return float(np.einsum("ij,ij->i", a, np.cross(b, d)).sum() / 6.0)


def closed_scene(scene, name, scene_class, is_closed):
    """``scene`` with its vertices welded by position, checked closed and outward-wound.

    Raises
    ------
    TypeError
        ``scene`` is not a Scene.
    ValueError
        Naming ``name``: empty, not closed, or wound inside out.
    """
    if not isinstance(scene, scene_class):
        raise TypeError(f"{name} must be a spacetrees.Scene, got {type(scene).__name__}")
    from ._merge import weld

    if scene.n_triangles == 0:
        raise ValueError(f"{name} must be a closed mesh, got an empty scene")
    P, inv = weld(scene.vertices)
    faces = inv[scene.faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    faces = faces[keep]
    if not is_closed(faces):
        raise ValueError(f"{name} must be a closed mesh (every edge shared by exactly two triangles, once in each "
                         f"direction); got an open or non-manifold one")
    if not signed_volume(P, faces) > 0:
        raise ValueError(f"{name} is wound inside out (negative volume): reverse its faces")
    return scene_class(P, faces)


def solid_tree(scene, name, eps_abs, tree_class):
    """The BSP solid of a closed scene: its autopartition with every polygon in the tree."""
    lo, hi = scene.bounds
    diag = max(float(np.linalg.norm(hi - lo)), 1e-300)
    eps = eps_abs
    for _ in range(3):
        tree = tree_class(scene, eps=eps / diag, dtype="float64", **TREE_OPTIONS)
        L = tree.layout
        if len(L.loose) == 0 and L.params[6] == 0:
            return tree, eps
        eps *= 10.0
    raise ValueError(f"{name} has slivers whose planes cannot be resolved (nearly collinear triangles): "
                     "clean the mesh (e.g. trimesh's remove_degenerate_faces) first")


def boolean(a, b, op, tree_class, scene_class, is_closed):
    """See :func:`spacetrees.bsp.boolean`; returns ``(vertices, faces, info)``."""
    import time

    if not isinstance(op, str) or op not in RULES:
        raise ValueError(f"op must be one of {tuple(RULES)}, got {op!r}")
    t0 = time.perf_counter()
    sa = closed_scene(a, "a", scene_class, is_closed)
    sb = closed_scene(b, "b", scene_class, is_closed)
    lo = np.minimum(sa.bounds[0], sb.bounds[0])
    hi = np.maximum(sa.bounds[1], sb.bounds[1])
    # the plane's thickness: relative to the meshes' size, and at least the rounding of a plane
    # evaluated at coordinates as large as theirs (meshes far from the origin)
    scale = float(max(np.abs(lo).max(), np.abs(hi).max()))
    eps_abs = max(EPS * float(np.linalg.norm(hi - lo)), ROUNDING * scale, 1e-300)
    ta, eps_a = solid_tree(sa, "a", eps_abs, tree_class)
    tb, eps_b = solid_tree(sb, "b", eps_abs, tree_class)
    eps_abs = max(eps_a, eps_b)
    t1 = time.perf_counter()
    verts, off, info = boolean_pieces(ta, tb, op, eps_abs)
    t2 = time.perf_counter()
    V, F = assemble(verts, off, WELD * eps_abs)
    t3 = time.perf_counter()
    info.update(nodes_a=len(ta.layout.planes), nodes_b=len(tb.layout.planes), eps=eps_abs, closed=bool(is_closed(F)),
                seconds_trees=t1 - t0, seconds_classify=t2 - t1, seconds_mesh=t3 - t2, seconds=t3 - t0)
    return V, F, info
