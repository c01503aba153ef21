"""BSP solids: a closed mesh's BSP tree read as a partition of space into *in* and *out* cells, and
the classification of polygons against such a tree.

The autopartition of a closed, outward-oriented polyhedron (:class:`spacetrees.bsp.BSPTree`) is a
BSP solid (Thibault and Naylor, "Set Operations on Polyhedra Using Binary Space Partitioning Trees",
SIGGRAPH 1987): every node's plane is the plane of a boundary polygon with its outward normal as the
front side, so an empty front child is a cell outside the solid and an empty back child a cell
inside it. Sending a convex polygon down the tree (split at every plane it straddles) cuts it into
pieces that each lie in one cell: in or out. A piece lying *in* a node's plane follows a rule given
by the caller (front or back, by whether it faces like the plane or against it): that decides the
coplanar faces of the set operations (see :mod:`spacetrees.bsp._boolean`), as in Naylor, Amanatides
and Thibault, "Merging BSP Trees Yields Polyhedral Set Operations", SIGGRAPH 1990.
"""

from __future__ import annotations

import numpy as np

from .._config import kernel
from ._build import _FRONT, _OPP, _SAME, _SPLIT, _classify, _grow1, _grow2, _split

#: Leaf codes of the classification walk: a missing front child is outside, a missing back child inside.
OUT, IN = -1, -2


@kernel
def _ensure_rows(a, need):
    if need <= a.shape[0]:
        return a
    return _grow2(a, max(need, 2 * a.shape[0]))


@kernel
def _ensure(a, need):
    if need <= a.shape[0]:
        return a
    return _grow1(a, max(need, 2 * a.shape[0]))


@kernel
def _child(children, node, side):
    c = children[node, side]
    if c >= 0:
        return c
    return OUT if side == 0 else IN


@kernel
def classify_polygons(verts, off, normals, planes, children, eps, same_back, opp_back):
    """Cut convex polygons by a BSP solid into pieces that each lie in one cell.

    Parameters
    ----------
    verts : (V, 3) float64
        Polygon ``p`` is ``verts[off[p]:off[p+1]]`` (convex, planar).
    off : (n+1,) int64
    normals : (n, 3) float64
        Each polygon's outward unit normal (decides "same" or "opposite" at a coplanar node).
    planes : (k, 4) float64
        The solid's node planes (front = outside of the polygon that made the node).
    children : (k, 2) int32
        Front and back child, -1 when empty (an out cell in front, an in cell behind).
    eps : float
        Half thickness of a plane (absolute): vertices within it are on the plane.
    same_back, opp_back : bool
        Where a piece lying in a node's plane goes: behind the plane (``True``) or in front, for
        pieces facing like the plane's normal and against it.

    Returns
    -------
    piece_off : (q+1,) int64
    piece_verts : (Vq, 3) float64
        Piece ``j`` is ``piece_verts[piece_off[j]:piece_off[j+1]]``, wound like its polygon.
    piece_src : (q,) int64
        The polygon it was cut from.
    piece_in : (q,) bool
        True when the piece lies in an in cell.
    """
    n = off.shape[0] - 1
    k = planes.shape[0]
    fv = np.empty((64, 3))
    fstart = np.empty(16, np.int64)
    fcount = np.empty(16, np.int64)
    st_f = np.empty(16, np.int64)
    st_n = np.empty(16, np.int64)
    ov = np.empty((max(16, 2 * off[n]), 3))
    ooff = np.zeros(max(16, 2 * n + 1), np.int64)
    osrc = np.empty(max(16, 2 * n), np.int64)
    oin = np.empty(max(16, 2 * n), np.bool_)
    nov = 0
    nout = 0
    fbuf = np.empty((16, 3))
    bbuf = np.empty((16, 3))
    normal = np.zeros((1, 4))
    fsrc = np.zeros(16, np.int64)
    for p in range(n):
        cnt = off[p + 1] - off[p]
        fv = _ensure_rows(fv, cnt)
        for q in range(cnt):
            fv[q, 0] = verts[off[p] + q, 0]
            fv[q, 1] = verts[off[p] + q, 1]
            fv[q, 2] = verts[off[p] + q, 2]
        nv = cnt
        fstart[0] = 0
        fcount[0] = cnt
        nf = 1
        st_f[0] = 0
        st_n[0] = 0 if k > 0 else OUT
        sp = 1
        # every piece has source 0: the polygon's plane (its outward normal) for the coplanar test
        normal[0, 0] = normals[p, 0]
        normal[0, 1] = normals[p, 1]
        normal[0, 2] = normals[p, 2]
        while sp > 0:
            sp -= 1
            f = st_f[sp]
            node = st_n[sp]
            if node < 0:
                c = fcount[f]
                ov = _ensure_rows(ov, nov + c)
                ooff = _ensure(ooff, nout + 2)
                osrc = _ensure(osrc, nout + 1)
                oin = _ensure(oin, nout + 1)
                s0 = fstart[f]
                for q in range(c):
                    ov[nov + q, 0] = fv[s0 + q, 0]
                    ov[nov + q, 1] = fv[s0 + q, 1]
                    ov[nov + q, 2] = fv[s0 + q, 2]
                nov += c
                osrc[nout] = p
                oin[nout] = node == IN
                nout += 1
                ooff[nout] = nov
                continue
            a = planes[node, 0]
            b = planes[node, 1]
            cc = planes[node, 2]
            d = planes[node, 3]
            if fsrc.shape[0] < nf:
                fsrc = np.zeros(2 * nf, np.int64)
            side = _classify(fv, fstart, fcount, f, a, b, cc, d, eps, normal, fsrc)
            st_f = _ensure(st_f, sp + 2)
            st_n = _ensure(st_n, sp + 2)
            if side == _SPLIT:
                c = fcount[f]
                if fbuf.shape[0] < c + 2:
                    fbuf = np.empty((2 * c + 2, 3))
                    bbuf = np.empty((2 * c + 2, 3))
                n_front, n_back = _split(fv, fstart, fcount, f, a, b, cc, d, eps, fbuf, bbuf)
                fv = _ensure_rows(fv, nv + n_front + n_back)
                fstart = _ensure(fstart, nf + 2)
                fcount = _ensure(fcount, nf + 2)
                for buf, cnt, sd in ((fbuf, n_front, 0), (bbuf, n_back, 1)):
                    if cnt >= 3:
                        fv[nv:nv + cnt] = buf[:cnt]
                        fstart[nf] = nv
                        fcount[nf] = cnt
                        nv += cnt
                        st_f[sp] = nf
                        st_n[sp] = _child(children, node, sd)
                        sp += 1
                        nf += 1
                continue
            if side == _SAME or side == _OPP:
                back = same_back if side == _SAME else opp_back
                sd = 1 if back else 0
            else:
                sd = 0 if side == _FRONT else 1
            st_f[sp] = f
            st_n[sp] = _child(children, node, sd)
            sp += 1
    return ooff[:nout + 1].copy(), ov[:nov].copy(), osrc[:nout].copy(), oin[:nout].copy()


def boundary_fragments(tree):
    """The fragments of a BSP tree with their outward normals.

    Returns
    -------
    verts : (V, 3) float64
    off : (F+1,) int64
    normals : (F, 3) float64
        The node plane's normal for fragments facing like it, its negation for the others.
    """
    L = tree.layout
    F = len(L.frag_src)
    sign = np.ones(F)
    node_of = np.zeros(F, np.int64)
    for node, (first, ns, no) in enumerate(L.node_polys):
        node_of[first:first + ns + no] = node
        sign[first + ns:first + ns + no] = -1.0
    normals = np.ascontiguousarray(L.planes[node_of, :3] * sign[:, None]) if F else np.zeros((0, 3))
    return L.frag_verts, L.frag_off, normals


def point_in_solid(planes, children, points):
    """(n,) bool: points in an in cell of the solid (points on a plane go to its front). A check helper."""
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    out = np.zeros(len(pts), bool)
    for i, x in enumerate(pts):
        node = 0 if len(planes) else OUT
        while node >= 0:
            side = 0 if planes[node, :3] @ x + planes[node, 3] >= 0 else 1
            node = int(children[node, side]) if children[node, side] >= 0 else (OUT if side == 0 else IN)
        out[i] = node == IN
    return out
