"""Compiled BSP builder: autopartition of convex polygons with an epsilon-thick plane.

The tree is the one of Fuchs, Kedem and Naylor, "On Visible Surface Generation by A Priori Tree
Structures", SIGGRAPH 1980: every node splits space with the plane of one of the remaining polygons
(an *autopartition*), keeps the polygons lying in that plane, and sends the others to its front
(``Ax + By + Cz + D > 0``) or back child, splitting those that straddle the plane in two
(Sutherland-Hodgman clipping of a convex polygon). The split choice heuristics (fewest splits,
balance, a weighted mix, sampled candidates for large inputs) follow Fuchs et al. and Thibault and
Naylor, "Set Operations on Polyhedra Using Binary Space Partitioning Trees", SIGGRAPH 1987; in small
subsets the fewest-splits choice looks ahead by rollouts (Bertsekas, Tsitsiklis and Wu, "Rollout
Algorithms for Combinatorial Optimization", Journal of Heuristics 1997).

Polygons live in a flat pool (``verts`` rows, with per-fragment ``start``/``count``); the build is an
explicit work stack (no recursion). Termination: a fragment always lies (within rounding, far below
``eps``) in the plane of its source polygon, so choosing a fragment of source ``P`` as splitter sends
every fragment of ``P`` in that subset to the node: a source plane is used at most once on any path,
so the depth is at most the number of input polygons and the build always ends. ``max_fragments``
bounds the memory on top of that.

From Python, :func:`build_layout` runs the build and returns the arrays of a
:class:`spacetrees.bsp.BSPLayout`; :func:`unreliable` marks the polygons kept out of the tree (also
used by the coplanar merge, :mod:`spacetrees.bsp._merge`).
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel

FIRST, RANDOM, FEWEST_SPLITS, BALANCED, MIX = 0, 1, 2, 3, 4
HEURISTICS = {"first": FIRST, "random": RANDOM, "fewest_splits": FEWEST_SPLITS, "balanced": BALANCED, "mix": MIX}

# classification results
_FRONT, _BACK, _SAME, _OPP, _SPLIT = 0, 1, 2, 3, 4


@kernel
def polygon_plane(verts, start, n):
    """Plane of a planar polygon by Newell's method (Sutherland, Sproull and Schumacker 1974).

    Coordinates are taken relative to the first vertex so that a polygon far from the origin keeps
    its precision. Returns ``(a, b, c, d, area)`` with a unit normal (zeros when degenerate) and
    ``area`` the polygon area.
    """
    x0 = verts[start, 0]
    y0 = verts[start, 1]
    z0 = verts[start, 2]
    nx = 0.0
    ny = 0.0
    nz = 0.0
    for i in range(n):
        a = start + i
        b = start + (i + 1) % n
        ax = verts[a, 0] - x0
        ay = verts[a, 1] - y0
        az = verts[a, 2] - z0
        bx = verts[b, 0] - x0
        by = verts[b, 1] - y0
        bz = verts[b, 2] - z0
        nx += ay * bz - az * by
        ny += az * bx - ax * bz
        nz += ax * by - ay * bx
    length = np.sqrt(nx * nx + ny * ny + nz * nz)
    if not length > 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    nx /= length
    ny /= length
    nz /= length
    # d from the centroid: the best fit for a nearly planar polygon
    cx = 0.0
    cy = 0.0
    cz = 0.0
    for i in range(n):
        cx += verts[start + i, 0]
        cy += verts[start + i, 1]
        cz += verts[start + i, 2]
    d = -(nx * cx + ny * cy + nz * cz) / n
    return nx, ny, nz, d, 0.5 * length


@kernel
def input_planes(verts, offsets):
    """(n, 4) planes and (n,) areas of the input polygons ``verts[offsets[i]:offsets[i+1]]``."""
    n = offsets.shape[0] - 1
    planes = np.zeros((n, 4))
    areas = np.zeros(n)
    for i in range(n):
        a, b, c, d, area = polygon_plane(verts, offsets[i], offsets[i + 1] - offsets[i])
        planes[i, 0] = a
        planes[i, 1] = b
        planes[i, 2] = c
        planes[i, 3] = d
        areas[i] = area
    return planes, areas


@kernel
def _grow2(a, cap):
    out = np.empty((cap, a.shape[1]), a.dtype)
    out[: a.shape[0]] = a
    return out


@kernel
def _grow1(a, cap):
    out = np.empty(cap, a.dtype)
    out[: a.shape[0]] = a
    return out


@inline_kernel
def _append_fragment(buf, cnt, src, area, fv, fstart, fcount, fsrc, farea, nv, nf):
    """Append fragment ``nf`` (the ``cnt`` vertices ``buf[:cnt]``, of source polygon ``src`` and area
    ``area``) to a fragment pool, growing its arrays by doubling. Returns the (possibly reallocated)
    arrays and the new vertex count ``(fv, fstart, fcount, fsrc, farea, nv)``."""
    if nf == fstart.shape[0]:
        cap = 2 * nf
        fstart = _grow1(fstart, cap)
        fcount = _grow1(fcount, cap)
        fsrc = _grow1(fsrc, cap)
        farea = _grow1(farea, cap)
    if nv + cnt > fv.shape[0]:
        fv = _grow2(fv, 2 * (nv + cnt))
    for q2 in range(cnt):
        fv[nv + q2, 0] = buf[q2, 0]
        fv[nv + q2, 1] = buf[q2, 1]
        fv[nv + q2, 2] = buf[q2, 2]
    fstart[nf] = nv
    fcount[nf] = cnt
    fsrc[nf] = src
    farea[nf] = area
    return fv, fstart, fcount, fsrc, farea, nv + cnt


@kernel
def _classify(fv, fstart, fcount, f, a, b, c, d, eps, src_plane, fsrc):
    pos = 0
    neg = 0
    s0 = fstart[f]
    for q in range(s0, s0 + fcount[f]):
        s = a * fv[q, 0] + b * fv[q, 1] + c * fv[q, 2] + d
        if s > eps:
            pos += 1
        elif s < -eps:
            neg += 1
    if pos == 0 and neg == 0:
        p = fsrc[f]
        dot = a * src_plane[p, 0] + b * src_plane[p, 1] + c * src_plane[p, 2]
        return _SAME if dot >= 0.0 else _OPP
    if neg == 0:
        return _FRONT
    if pos == 0:
        return _BACK
    return _SPLIT


@kernel
def _lex_less(ax, ay, az, bx, by, bz):
    if ax != bx:
        return ax < bx
    if ay != by:
        return ay < by
    return az < bz


@kernel
def _piece_area(buf, n):
    if n < 3:
        return 0.0
    x0 = buf[0, 0]
    y0 = buf[0, 1]
    z0 = buf[0, 2]
    nx = 0.0
    ny = 0.0
    nz = 0.0
    for i in range(1, n - 1):
        ax = buf[i, 0] - x0
        ay = buf[i, 1] - y0
        az = buf[i, 2] - z0
        bx = buf[i + 1, 0] - x0
        by = buf[i + 1, 1] - y0
        bz = buf[i + 1, 2] - z0
        nx += ay * bz - az * by
        ny += az * bx - ax * bz
        nz += ax * by - ay * bx
    return 0.5 * np.sqrt(nx * nx + ny * ny + nz * nz)


@kernel
def _split(fv, fstart, fcount, f, a, b, c, d, eps, fbuf, bbuf):
    """Clip fragment ``f`` by the plane into a front piece (``fbuf``) and a back piece (``bbuf``).

    Vertices within ``eps`` of the plane go to both pieces; an edge from a vertex beyond ``+eps`` to
    one beyond ``-eps`` contributes its crossing point to both. The crossing is computed from the
    lexicographically smaller endpoint, so two polygons sharing that edge get the same point.
    """
    s0 = fstart[f]
    n = fcount[f]
    nf = 0
    nb = 0
    for i in range(n):
        p = s0 + i
        q = s0 + (i + 1) % n
        sp = a * fv[p, 0] + b * fv[p, 1] + c * fv[p, 2] + d
        sq = a * fv[q, 0] + b * fv[q, 1] + c * fv[q, 2] + d
        if sp >= -eps:
            fbuf[nf, 0] = fv[p, 0]
            fbuf[nf, 1] = fv[p, 1]
            fbuf[nf, 2] = fv[p, 2]
            nf += 1
        if sp <= eps:
            bbuf[nb, 0] = fv[p, 0]
            bbuf[nb, 1] = fv[p, 1]
            bbuf[nb, 2] = fv[p, 2]
            nb += 1
        if (sp > eps and sq < -eps) or (sp < -eps and sq > eps):
            # canonical order of the endpoints
            if _lex_less(fv[p, 0], fv[p, 1], fv[p, 2], fv[q, 0], fv[q, 1], fv[q, 2]):
                u = p
                w = q
                su = sp
                sw = sq
            else:
                u = q
                w = p
                su = sq
                sw = sp
            t = su / (su - sw)
            x = fv[u, 0] + t * (fv[w, 0] - fv[u, 0])
            y = fv[u, 1] + t * (fv[w, 1] - fv[u, 1])
            z = fv[u, 2] + t * (fv[w, 2] - fv[u, 2])
            fbuf[nf, 0] = x
            fbuf[nf, 1] = y
            fbuf[nf, 2] = z
            nf += 1
            bbuf[nb, 0] = x
            bbuf[nb, 1] = y
            bbuf[nb, 2] = z
            nb += 1
    return nf, nb


@inline_kernel
def _cut(f, a, b, c, d, eps, area_min, fv, fstart, fcount, fsrc, farea, nv, nf, lists, counts):
    """Split fragment ``f`` of a fragment pool by the plane (:func:`_split`) and append each piece
    whose area is above ``area_min`` to the pool (as fragments ``nf, nf+1``) and to the list
    ``lists[_FRONT]`` or ``lists[_BACK]`` (``counts`` entries each). Returns ``(kept, fv, fstart,
    fcount, fsrc, farea, nv, nf)`` (``kept``: pieces appended, 0 to 2; the arrays are the pool, grown
    where needed)."""
    nvf = fcount[f]
    fbuf = np.empty((nvf + 2, 3))
    bbuf = np.empty((nvf + 2, 3))
    n1, n2 = _split(fv, fstart, fcount, f, a, b, c, d, eps, fbuf, bbuf)
    kept = 0
    for piece in range(2):
        buf = fbuf if piece == 0 else bbuf
        cnt = n1 if piece == 0 else n2
        piece_area = _piece_area(buf, cnt) if cnt >= 3 else 0.0
        if not piece_area > area_min:
            continue
        kept += 1
        fv, fstart, fcount, fsrc, farea, nv = _append_fragment(buf, cnt, fsrc[f], piece_area, fv, fstart, fcount, fsrc,
                                                               farea, nv, nf)
        side = _FRONT if piece == 0 else _BACK
        lists[side, counts[side]] = nf
        counts[side] += 1
        nf += 1
    return kept, fv, fstart, fcount, fsrc, farea, nv, nf


#: No fragment budget (the rollout's scratch pools).
_NO_BUDGET = 1 << 62


@inline_kernel
def _partition(ids, p, eps, area_min, max_fragments, fv, fstart, fcount, fsrc, farea, nv, nf, src_plane):
    """Partition the fragments ``ids`` of a pool by the plane of source polygon ``p``: those in front
    of it, behind it, in it facing the same way (the fragments of ``p`` itself always: progress is
    guaranteed) or the opposite way, and the two pieces of each one it splits (:func:`_cut`).

    A split that would take the pool past ``max_fragments`` fragments is not made (the fragment goes
    to the front list and ``over`` is set). Returns ``(front, back, same, opp, splits, dropped,
    over, fv, fstart, fcount, fsrc, farea, nv, nf)`` (the lists in the order of ``ids``; ``dropped``:
    pieces of a split not kept, at most two per split; the arrays are the pool, grown where needed).
    """
    m = ids.shape[0]
    a, b, c, d = src_plane[p, 0], src_plane[p, 1], src_plane[p, 2], src_plane[p, 3]
    # the lists _FRONT, _BACK, _SAME, _OPP
    lists = np.empty((4, m), np.int64)
    counts = np.zeros(4, np.int64)
    splits = 0
    dropped = 0
    over = False
    for q in range(m):
        f = ids[q]
        r = _SAME if fsrc[f] == p else _classify(fv, fstart, fcount, f, a, b, c, d, eps, src_plane, fsrc)
        if r == _SPLIT and not over and nf + 2 <= max_fragments:
            splits += 1
            kept, fv, fstart, fcount, fsrc, farea, nv, nf = _cut(f, a, b, c, d, eps, area_min, fv, fstart, fcount,
                                                                 fsrc, farea, nv, nf, lists, counts)
            dropped += 2 - kept
            continue
        if r == _SPLIT:
            over = True
            r = _FRONT
        lists[r, counts[r]] = f
        counts[r] += 1
    return (lists[_FRONT, :counts[_FRONT]], lists[_BACK, :counts[_BACK]], lists[_SAME, :counts[_SAME]],
            lists[_OPP, :counts[_OPP]], splits, dropped, over, fv, fstart, fcount, fsrc, farea, nv, nf)


@inline_kernel
def _sample(ids, m, k_cand, k_area, n_eval, farea):
    """Candidates and evaluation sample of a subset ``ids`` of ``m`` fragments: every fragment when
    ``m <= k_cand + k_area``, else ``k_area`` drawn with probability proportional to area and
    ``k_cand`` uniformly (with replacement); the evaluation sample is every fragment, or ``n_eval``
    drawn uniformly. Returns ``(cands, evals, n_e)`` (indices into ``ids``)."""
    if m <= k_cand + k_area:
        cands = np.arange(m)
    else:
        cands = np.empty(k_cand + k_area, np.int64)
        if k_area > 0:
            cum = np.empty(m)
            acc = 0.0
            for q in range(m):
                acc += farea[ids[q]]
                cum[q] = acc
            for j in range(k_area):
                q = np.searchsorted(cum, np.random.random() * acc, side="right")
                cands[j] = min(q, m - 1)
        for j in range(k_cand):
            cands[k_area + j] = np.random.randint(0, m)
    n_e = m if m <= n_eval else n_eval
    evals = np.empty(n_e, np.int64)
    if n_e == m:
        for q in range(m):
            evals[q] = q
    else:
        for q in range(n_e):
            evals[q] = np.random.randint(0, m)
    return cands, evals, n_e


@inline_kernel
def _seen_plane(p, cands, ci, ids, fsrc, indirect):
    """True when an earlier candidate (``cands[:ci]``, indices into ``ids`` when ``indirect``, else
    fragment ids) has the same source plane ``p``: it would get the same score."""
    for cj in range(ci):
        f = ids[cands[cj]] if indirect else cands[cj]
        if fsrc[f] == p:
            return True
    return False


@inline_kernel
def _plane_counts(p, ids, evals, n_e, indirect, cutoff, fv, fstart, fcount, eps, src_plane, fsrc):
    """Fragments of the sample in front of, behind, split by and in the plane of source polygon ``p``:
    ``(front, back, splits, cop)``, the sample being ``ids[evals[:n_e]]`` (``indirect``) or
    ``evals[:n_e]``; counting stops once ``splits`` exceeds ``cutoff``."""
    a, b, c, d = src_plane[p, 0], src_plane[p, 1], src_plane[p, 2], src_plane[p, 3]
    front = 0
    back = 0
    splits = 0
    cop = 0
    for q in range(n_e):
        f = ids[evals[q]] if indirect else evals[q]
        r = _classify(fv, fstart, fcount, f, a, b, c, d, eps, src_plane, fsrc)
        if r == _FRONT:
            front += 1
        elif r == _BACK:
            back += 1
        elif r == _SPLIT:
            splits += 1
            front += 1
            back += 1
            if splits > cutoff:
                break
        else:
            cop += 1
    return front, back, splits, cop


@inline_kernel
def _fewer_splits(splits, cop, bal, best_splits, best_cop, best_bal):
    """The fewest-splits order of candidate planes: fewer fragments split, then more fragments in the
    plane (they leave the problem), then a smaller ``|front - back|``."""
    return splits < best_splits or (splits == best_splits and (cop > best_cop or (cop == best_cop and bal < best_bal)))


@kernel
def _choose(ids, heuristic, k_cand, k_area, ws, wb, eps, n_eval, fv, fstart, fcount, fsrc, farea, src_plane):
    """Index (into ``ids``) of the splitter for this subset.

    Candidates: every fragment of a subset of at most ``k_cand + k_area`` fragments; in a larger one
    ``k_area`` fragments drawn with a probability proportional to their area and ``k_cand`` drawn
    uniformly (with replacement; a plane drawn twice is scored once). Each candidate's plane is
    scored on the whole subset, or on a uniform sample of ``n_eval`` of its fragments. ``FEWEST_SPLITS``
    takes the candidate splitting the fewest fragments, ties broken by the most fragments lying in the
    plane (they leave the problem), then by balance ``|front - back|``; ``BALANCED`` and ``MIX``
    minimise their weighted sums.
    """
    m = ids.shape[0]
    if heuristic == FIRST or m == 1:
        return 0
    if heuristic == RANDOM:
        return np.random.randint(0, m)
    if heuristic == BALANCED:
        w_split = 1.0 / (m + 1.0)
        w_bal = 1.0
    else:
        w_split = ws
        w_bal = wb
    cands, evals, n_e = _sample(ids, m, k_cand, k_area, n_eval, farea)
    best = 0
    best_score = np.inf
    best_splits = m + 1
    best_cop = -1
    best_bal = m + 1
    for ci in range(cands.shape[0]):
        cand = cands[ci]
        p = fsrc[ids[cand]]
        # a plane already scored (same source polygon) gives the same score
        if _seen_plane(p, cands, ci, ids, fsrc, True):
            continue
        front, back, splits, cop = _plane_counts(p, ids, evals, n_e, True, n_e + 1, fv, fstart, fcount, eps,
                                                 src_plane, fsrc)
        bal = abs(front - back)
        if heuristic == FEWEST_SPLITS:
            if _fewer_splits(splits, cop, bal, best_splits, best_cop, best_bal):
                best_splits, best_cop, best_bal, best = splits, cop, bal, cand
        else:
            score = w_split * splits + w_bal * bal
            if score < best_score:
                best_score = score
                best = cand
    return best


@kernel
def _greedy_pick(sub, fv, fstart, fcount, fsrc, src_plane, eps):
    """Index (into ``sub``) of the fewest-splits choice among every fragment of ``sub`` (ties: the
    most fragments in the plane, then balance; then the first), as :func:`_choose` on a small subset."""
    n = sub.shape[0]
    best = 0
    best_splits = n + 1
    best_cop = -1
    best_bal = n + 1
    for ci in range(n):
        p = fsrc[sub[ci]]
        if _seen_plane(p, sub, ci, sub, fsrc, False):
            continue
        front, back, splits, cop = _plane_counts(p, sub, sub, n, False, best_splits, fv, fstart, fcount, eps,
                                                 src_plane, fsrc)
        bal = abs(front - back)
        if _fewer_splits(splits, cop, bal, best_splits, best_cop, best_bal):
            best_splits, best_cop, best_bal, best = splits, cop, bal, ci
    return best


@kernel
def _scratch_copy(ids, fv, fstart, fcount, fsrc, farea):
    """A scratch fragment pool holding copies of the fragments ``ids`` (in that order)."""
    m = ids.shape[0]
    nvt = 0
    for q in range(m):
        nvt += fcount[ids[q]]
    lv = np.empty((4 * nvt + 64, 3))
    ls = np.empty(4 * m + 16, np.int64)
    lc = np.empty(4 * m + 16, np.int64)
    lsrc = np.empty(4 * m + 16, np.int64)
    lar = np.empty(4 * m + 16)
    nv = 0
    for q in range(m):
        f = ids[q]
        s0 = fstart[f]
        for i in range(fcount[f]):
            lv[nv + i, 0] = fv[s0 + i, 0]
            lv[nv + i, 1] = fv[s0 + i, 1]
            lv[nv + i, 2] = fv[s0 + i, 2]
        ls[q] = nv
        lc[q] = fcount[f]
        lsrc[q] = fsrc[f]
        lar[q] = farea[f]
        nv += fcount[f]
    return lv, ls, lc, lsrc, lar, nv


@kernel
def _scratch_partition(sub, p, lv, ls, lc, lsrc, lar, nv, nf, src_plane, eps, area_min):
    """Partition ``sub`` of a scratch pool by the plane of source ``p`` exactly as
    :func:`build_tree` does (:func:`_partition`: same child orders, same pieces), appending the
    pieces to the pool.

    Returns ``front, back, added, lv, ls, lc, lsrc, lar, nv, nf`` (``added``: pieces kept minus
    fragments cut; the arrays are the pool, grown where needed).
    """
    front, back, _, _, splits, dropped, _, lv, ls, lc, lsrc, lar, nv, nf = _partition(
        sub, p, eps, area_min, _NO_BUDGET, lv, ls, lc, lsrc, lar, nv, nf, src_plane)
    return front.copy(), back.copy(), splits - dropped, lv, ls, lc, lsrc, lar, nv, nf


@kernel
def _rollout(ids, first_src, fv, fstart, fcount, fsrc, farea, src_plane, eps, area_min, budget, levels, k_cand, k_area,
             n_eval, exact):
    """Fragments added (pieces kept minus pieces cut) when the subset ``ids`` is partitioned with
    the plane of source polygon ``first_src`` at its root and by the plain fewest-splits choice
    below, down to ``levels`` levels (the root being level 1).

    The plain choice tries every fragment (:func:`_greedy_pick`) when ``exact`` or in subsets of at
    most ``k_cand + k_area``, else samples as :func:`_choose`. The fragments are copied into a scratch
    pool; nothing of the real pool changes. The count stops early once it reaches ``budget`` (the
    value returned is then at least ``budget``).
    """
    m = ids.shape[0]
    lv, ls, lc, lsrc, lar, nv = _scratch_copy(ids, fv, fstart, fcount, fsrc, farea)
    nf = m
    added = 0
    stack = [np.arange(m)]
    stack_lev = [1]
    first = True
    while len(stack) > 0:
        sub = stack.pop()
        lev = stack_lev.pop()
        n = sub.shape[0]
        if n <= 1 or lev > levels:
            first = False
            continue
        if first:
            p = first_src
            first = False
        elif exact or n <= k_cand + k_area:
            p = lsrc[sub[_greedy_pick(sub, lv, ls, lc, lsrc, src_plane, eps)]]
        else:
            p = lsrc[sub[_choose(sub, FEWEST_SPLITS, k_cand, k_area, 1.0, 0.0, eps, n_eval, lv, ls, lc, lsrc, lar,
                                 src_plane)]]
        front, back, add, lv, ls, lc, lsrc, lar, nv, nf = _scratch_partition(sub, p, lv, ls, lc, lsrc, lar, nv, nf,
                                                                             src_plane, eps, area_min)
        added += add
        if added >= budget:
            return added
        stack.append(back)
        stack_lev.append(lev + 1)
        stack.append(front)
        stack_lev.append(lev + 1)
    return added


@kernel
def _choose_rollout(ids, fv, fstart, fcount, fsrc, farea, src_plane, eps, area_min, la_k, levels, k_cand, k_area,
                    n_eval):
    """Fewest-splits choice with lookahead (a *rollout*, Bertsekas, Tsitsiklis and Wu,
    "Rollout Algorithms for Combinatorial Optimization", J. Heuristics 1997).

    The candidates (as in :func:`_choose`) are ranked by the plain fewest-splits order; the first
    ``la_k`` distinct planes are each scored by the fragments their subtree creates when built by
    the plain choice below them, down to ``levels`` levels (:func:`_rollout`); ties keep the plain
    order. A candidate whose own splits already reach the best total is not rolled out.

    In a subset of at most ``k_cand + k_area`` fragments (every fragment a candidate, rollouts
    trying every fragment too, no random numbers drawn) the plain choice is rolled out first, so the
    chosen total is at most the plain greedy subtree's: applied at every such node, the tree never
    gets more fragments than the plain choice builds (barring pieces dropped as slivers).
    """
    m = ids.shape[0]
    cands, evals, n_e = _sample(ids, m, k_cand, k_area, n_eval, farea)
    nc = cands.shape[0]
    key = np.full(nc, np.inf)
    spl = np.zeros(nc, np.int64)
    for ci in range(nc):
        p = fsrc[ids[cands[ci]]]
        if _seen_plane(p, cands, ci, ids, fsrc, True):
            continue
        front, back, splits, cop = _plane_counts(p, ids, evals, n_e, True, n_e + 1, fv, fstart, fcount, eps,
                                                 src_plane, fsrc)
        spl[ci] = splits if n_e == m else 0
        key[ci] = (splits * (n_e + 1.0) + (n_e - cop)) * (n_e + 1.0) + abs(front - back)
    rank = np.argsort(key, kind="mergesort")
    best = cands[rank[0]]
    best_total = np.iinfo(np.int64).max
    for j in range(min(nc, la_k)):
        ci = rank[j]
        if key[ci] == np.inf:
            break
        if spl[ci] >= best_total:
            break
        total = _rollout(ids, fsrc[ids[cands[ci]]], fv, fstart, fcount, fsrc, farea, src_plane, eps, area_min,
                         best_total, levels, k_cand, k_area, n_eval, m <= k_cand + k_area)
        if total < best_total:
            best_total = total
            best = cands[ci]
    return best


@kernel
def build_tree(in_verts, in_off, src_plane, src_area, heuristic, k_cand, k_area, ws, wb, eps, area_min, seed,
               max_fragments, n_eval, lookahead, la_k):
    """Build the BSP tree over convex input polygons.

    Parameters
    ----------
    in_verts : (V, 3) float64
        Vertices of the input polygons, polygon ``i`` being ``in_verts[in_off[i]:in_off[i+1]]``.
    in_off : (n+1,) int64
        Offsets.
    src_plane : (n, 4) float64
        Plane of each input polygon (unit normal), from :func:`input_planes`.
    src_area : (n,) float64
        Area of each input polygon (fragments carry their own area).
    heuristic : int
        One of ``FIRST, RANDOM, FEWEST_SPLITS, BALANCED, MIX``.
    k_cand, k_area : int
        Candidates tried per node, drawn uniformly and by area (every fragment when the subset holds
        at most ``k_cand + k_area``); see :func:`_choose`.
    ws, wb : float
        Weights of splits and of ``|front - back|`` for ``MIX``.
    eps : float
        Half thickness of a plane (absolute).
    area_min : float
        Fragments with an area not above this are dropped.
    seed : int
        Seed of the random choices.
    max_fragments : int
        Fragment budget; the build stops (``status = 1``) when it would be exceeded.
    n_eval : int
        Size of the random sample of the subset used to score a candidate in large subsets.
    lookahead : int
        ``FEWEST_SPLITS`` only: subsets of at most this many fragments choose by
        :func:`_choose_rollout` (0: never).
    la_k : int
        Candidates rolled out per subset (the best plain ones).

    Returns
    -------
    planes : (k, 4) float64
        Node planes (the splitter's source plane).
    children : (k, 2) int32
        Front and back child (-1 when empty). Children come after their parent.
    node_polys : (k, 3) int64
        ``(first, n_same, n_opp)``: the node's fragments are ``order[first : first+n_same+n_opp]``,
        first those facing like the plane's normal, then those facing the other way.
    depth : (k,) int64
        Depth of each node (root 1).
    order : (F,) int64
        Fragment pool indices, grouped by node.
    fv, fstart, fcount, fsrc
        The fragment pool (vertices, start row, vertex count, source polygon).
    stats : (4,) int64
        ``splits, dropped fragments, max depth, status`` (status 1: fragment budget exceeded).
    """
    np.random.seed(seed)
    n_in = in_off.shape[0] - 1
    cap_f = max(16, 2 * n_in)
    cap_v = max(64, 2 * in_off[n_in])
    fv = np.empty((cap_v, 3))
    fstart = np.empty(cap_f, np.int64)
    fcount = np.empty(cap_f, np.int64)
    fsrc = np.empty(cap_f, np.int64)
    farea = np.empty(cap_f)
    nv = 0
    nf = 0
    init = np.empty(n_in, np.int64)
    n_init = 0
    max_n = 3
    for i in range(n_in):
        cnt = in_off[i + 1] - in_off[i]
        max_n = max(max_n, cnt)
        for q in range(cnt):
            fv[nv + q] = in_verts[in_off[i] + q]
        fstart[nf] = nv
        fcount[nf] = cnt
        fsrc[nf] = i
        farea[nf] = src_area[i]
        nv += cnt
        # polygons without a plane (degenerate) are left out
        if src_plane[i, 0] != 0.0 or src_plane[i, 1] != 0.0 or src_plane[i, 2] != 0.0:
            init[n_init] = nf
            n_init += 1
        nf += 1
    cap_n = max(16, n_init)
    planes = np.empty((cap_n, 4))
    children = np.full((cap_n, 2), -1, np.int32)
    node_polys = np.zeros((cap_n, 3), np.int64)
    depth = np.zeros(cap_n, np.int64)
    order = np.empty(max(16, n_init), np.int64)
    n_order = 0
    k = 0
    splits = 0
    dropped = 0
    max_depth = 0
    status = 0
    stack_ids = [init[:n_init].copy()]
    stack_parent = [-1]
    stack_side = [0]
    stack_depth = [1]
    while len(stack_ids) > 0:
        ids = stack_ids.pop()
        parent = stack_parent.pop()
        side = stack_side.pop()
        dep = stack_depth.pop()
        m = ids.shape[0]
        if m == 0:
            continue
        if heuristic == FEWEST_SPLITS and 1 < m <= lookahead:
            cidx = _choose_rollout(ids, fv, fstart, fcount, fsrc, farea, src_plane, eps, area_min, la_k, 1 << 30,
                                   k_cand, k_area, n_eval)
        else:
            cidx = _choose(ids, heuristic, k_cand, k_area, ws, wb, eps, n_eval, fv, fstart, fcount, fsrc, farea,
                           src_plane)
        p = fsrc[ids[cidx]]
        if k == planes.shape[0]:
            cap = 2 * k
            planes = _grow2(planes, cap)
            ch = np.full((cap, 2), -1, np.int32)
            ch[:k] = children
            children = ch
            node_polys = _grow2(node_polys, cap)
            depth = _grow1(depth, cap)
        node = k
        k += 1
        planes[node] = src_plane[p]
        depth[node] = dep
        max_depth = max(max_depth, dep)
        if parent >= 0:
            children[parent, side] = node
        front, back, same, opp, n_split, n_dropped, over, fv, fstart, fcount, fsrc, farea, nv, nf = _partition(
            ids, p, eps, area_min, max_fragments, fv, fstart, fcount, fsrc, farea, nv, nf, src_plane)
        splits += n_split
        dropped += n_dropped
        if over:
            # over budget: the build is reported as failed
            status = 1
        n_same = same.shape[0]
        n_opp = opp.shape[0]
        if n_order + n_same + n_opp > order.shape[0]:
            order = _grow1(order, 2 * (n_order + n_same + n_opp))
        node_polys[node, 0] = n_order
        node_polys[node, 1] = n_same
        node_polys[node, 2] = n_opp
        for q in range(n_same):
            order[n_order] = same[q]
            n_order += 1
        for q in range(n_opp):
            order[n_order] = opp[q]
            n_order += 1
        if status != 0:
            # stop refining: the rest of the budgeted build is abandoned
            break
        stack_ids.append(back.copy())
        stack_parent.append(node)
        stack_side.append(1)
        stack_depth.append(dep + 1)
        stack_ids.append(front.copy())
        stack_parent.append(node)
        stack_side.append(0)
        stack_depth.append(dep + 1)
    stats = np.array([splits, dropped, max_depth, status], np.int64)
    return (planes[:k].copy(), children[:k].copy(), node_polys[:k].copy(), depth[:k].copy(),
            order[:n_order].copy(), fv[:nv].copy(), fstart[:nf].copy(), fcount[:nf].copy(), fsrc[:nf].copy(), stats)


@kernel
def gather_fragments(order, fv, fstart, fcount, fsrc):
    """Fragments in node order as ``(offsets (F+1,), verts (V, 3), src (F,))``."""
    nfr = order.shape[0]
    off = np.zeros(nfr + 1, np.int64)
    for i in range(nfr):
        off[i + 1] = off[i] + fcount[order[i]]
    verts = np.empty((off[nfr], 3))
    src = np.empty(nfr, np.int64)
    for i in range(nfr):
        f = order[i]
        s = fstart[f]
        for q in range(fcount[f]):
            verts[off[i] + q, 0] = fv[s + q, 0]
            verts[off[i] + q, 1] = fv[s + q, 1]
            verts[off[i] + q, 2] = fv[s + q, 2]
        src[i] = fsrc[f]
    return off, verts, src


@inline_kernel
def empty_box(box, row):
    """Set ``box[row]`` (``lo, hi``) to the empty box (``+inf, -inf``)."""
    for k in range(3):
        box[row, k] = np.inf
        box[row, 3 + k] = -np.inf


@inline_kernel
def grow_box(box, row, pts, start, end):
    """Grow ``box[row]`` (``lo, hi``) to hold the points ``pts[start:end]``."""
    for q in range(start, end):
        for k in range(3):
            box[row, k] = min(box[row, k], pts[q, k])
            box[row, 3 + k] = max(box[row, 3 + k], pts[q, k])


@kernel
def subtree_boxes(children, node_polys, frag_off, frag_verts):
    """(k, 6) bounding box of every subtree's fragments (children come after their parents)."""
    k = children.shape[0]
    box = np.empty((k, 6))
    for node in range(k - 1, -1, -1):
        empty_box(box, node)
        first = node_polys[node, 0]
        for f in range(first, first + node_polys[node, 1] + node_polys[node, 2]):
            grow_box(box, node, frag_verts, frag_off[f], frag_off[f + 1])
        for side in range(2):
            ch = children[node, side]
            if ch >= 0:
                for j in range(3):
                    box[node, j] = min(box[node, j], box[ch, j])
                    box[node, 3 + j] = max(box[node, 3 + j], box[ch, 3 + j])
    return box


@kernel
def tree_depths(children):
    """Depth of each node (root 1) and the largest, or ``(-1)`` entries when ``children`` is not a
    tree whose children come after their parent (a corrupt layout)."""
    k = children.shape[0]
    depth = np.zeros(k, np.int64)
    if k == 0:
        return depth, 0, True
    depth[0] = 1
    seen = np.zeros(k, np.bool_)
    seen[0] = True
    deepest = 1
    for node in range(k):
        if not seen[node]:
            return depth, 0, False
        for side in range(2):
            ch = children[node, side]
            if ch == -1:
                continue
            if ch <= node or ch >= k or seen[ch]:
                return depth, 0, False
            seen[ch] = True
            depth[ch] = depth[node] + 1
            deepest = max(deepest, depth[ch])
    return depth, deepest, True


# ---------------------------------------------------------------------- the build, from Python


def unreliable(verts, offsets, eps_abs):
    """Planes and areas of the polygons, and a mask of those whose vertices are not within ``eps/2``
    of their own computed plane or whose area is not above ``area_min``."""
    planes_in, areas = input_planes(verts, offsets)
    per = np.diff(offsets)
    owner = np.repeat(np.arange(len(per)), per)
    dist = np.abs(np.einsum("ij,ij->i", verts, planes_in[owner, :3]) + planes_in[owner, 3])
    worst = np.zeros(len(per))
    np.maximum.at(worst, owner, dist)
    bad = (worst > 0.5 * eps_abs) | ~(areas > 1e-6 * eps_abs * eps_abs)
    return planes_in, areas, bad


def build_layout(verts, offsets, poly_toff, poly_tris, tris, ids, bounds, heuristic, cand, n_eval, ws, wb, eps, diag,
                 scale, seed, budget, k_area=0, lookahead=0, la_k=0):
    """Build the tree over the polygons ``verts[offsets[p]:offsets[p+1]]`` (made of the triangles
    ``tris[poly_tris[poly_toff[p]:poly_toff[p+1]]]``) and return the arrays of a
    :class:`spacetrees.bsp.BSPLayout`, in its field order."""
    eps_abs = eps * diag if diag > 0 else eps
    area_min = 1e-6 * eps_abs * eps_abs
    planes_in = np.zeros((len(offsets) - 1, 4))
    areas = np.zeros(len(offsets) - 1)
    loose = np.zeros(0, np.int64)
    if len(tris):
        # polygons whose vertices are not within eps/2 of their own computed plane (nearly collinear
        # slivers, where the normal is rounding noise) cannot be partitioned reliably: keep them apart
        planes_in, areas, bad = unreliable(verts, offsets, eps_abs)
        rows = poly_tris[np.repeat(bad, np.diff(poly_toff))]
        loose = np.sort(rows).astype(np.int64)
        planes_in[bad] = 0.0
    (planes, children, node_polys, _depth, order, fv, fstart, fcount, fsrc, stats) = build_tree(
        verts, offsets, planes_in, areas, HEURISTICS[heuristic], cand, k_area, ws, wb, eps_abs, area_min,
        seed, budget, n_eval, lookahead, la_k if la_k > 0 else 1 << 62)
    if stats[3] != 0:
        raise ValueError(
            f"BSP build exceeded max_fragments={budget} fragments with heuristic {heuristic!r}; "
            "use heuristic='fewest_splits' or 'mix', or raise max_fragments")
    frag_off, frag_verts, frag_src = gather_fragments(order, fv, fstart, fcount, fsrc)
    sub_box = subtree_boxes(children, node_polys, frag_off, frag_verts)
    max_verts = int(np.diff(frag_off).max()) if len(frag_src) else 3
    params = np.array([eps_abs, scale, int(stats[2]), area_min, max_verts, int(stats[0]), int(stats[1]),
                       len(offsets) - 1, len(poly_tris), int(np.sum(np.diff(poly_toff) > 1))], np.float64)
    return (
        np.ascontiguousarray(planes), np.ascontiguousarray(children), np.ascontiguousarray(node_polys),
        np.ascontiguousarray(sub_box), frag_off, frag_verts, frag_src, np.ascontiguousarray(poly_toff, np.int64),
        np.ascontiguousarray(poly_tris, np.int64), tris, ids, bounds, loose, params)
