"""``bsp``: binary space partitioning trees (Fuchs, Kedem and Naylor, SIGGRAPH 1980).

* :class:`BSPTree` — autopartition of a scene's polygons: its triangles, with edge-adjacent coplanar
  ones first merged into convex polygons (``merge_coplanar=True``, Hertel-Mehlhorn), selectable split
  heuristics, drawing orders for any viewpoint (:meth:`BSPTree.back_to_front`,
  :meth:`BSPTree.front_to_back`), and ray queries as the registered structure ``"bsp"``
  (``spacetrees.build(scene, "bsp")``).
* :class:`BSP2D` — the same tree over line segments in the plane (the lecture's worked example).
* :func:`boolean` — union, intersection and difference of closed meshes as BSP solids, and
  :func:`clip_to_frustum` — a tree clipped to a view frustum by merging it with the frustum's own
  tree (Naylor, Amanatides and Thibault, SIGGRAPH 1990; ``_solid``, ``_boolean``, ``_frustum_merge``).

Modules: ``_build`` (the compiled autopartition and the layout it fills), ``_merge`` (coplanar
merging of the input triangles), ``_traverse`` (the ray queries and the drawing-order walk). The
painter's rasteriser that draws a tree is :mod:`spacetrees.painter`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._kernels.triangles import valid_triangles
from .._validate import as_float_array, check_choice, check_float, check_int
from ..accel import Accelerator, Scene, _as_scene, _is_closed
from . import _boolean, _build, _frustum_merge, _merge, _traverse

__all__ = ["BSP2D", "BSPLayout", "BSPTree", "boolean", "clip_to_frustum"]


class BSPLayout(NamedTuple):
    """Flat arrays of a BSP tree.

    Attributes
    ----------
    planes : (k, 4) float64
        Node planes ``(A, B, C, D)`` with a unit normal; ``Ax + By + Cz + D > 0`` is the front side.
        Node 0 is the root.
    children : (k, 2) int32
        Front and back child, -1 when empty; a child always comes after its parent.
    node_polys : (k, 3) int64
        ``(first, n_same, n_opp)``: the node's coplanar fragments are ``first .. first+n_same+n_opp-1``,
        those facing like the plane's normal first.
    sub_box : (k, 6) float64
        Bounding box of each subtree's fragments (``lo, hi``), for view-volume culling.
    frag_off : (F+1,) int64
        Fragment ``f`` has the vertices ``frag_verts[frag_off[f]:frag_off[f+1]]`` (a convex polygon).
    frag_verts : (V, 3) float64
        Fragment vertices.
    frag_src : (F,) int64
        Input polygon each fragment was cut from.
    poly_toff : (P+1,) int64
        Input polygon ``p`` is the union of the triangles ``tris[poly_tris[poly_toff[p]:poly_toff[p+1]]]``
        (one triangle each, or edge-adjacent coplanar triangles merged into a convex polygon).
    poly_tris : (m',) int64
        Rows of ``tris``, grouped by polygon (every row once).
    tris : (m', 9) float32 or float64
        Non-degenerate scene triangles.
    prim_ids : (m',) int64
        Scene triangle index of each row of ``tris``.
    bounds : (1, 6) or (0, 6) float32 or float64
        Box of ``tris`` (empty for an empty scene).
    loose : (q,) int64
        Rows of ``tris`` left out of the tree because their plane is unreliable (nearly collinear
        slivers whose vertices are not within ``eps/2`` of their computed plane): every ray tests
        them. They are invisible to the painter (sub-pixel wide).
    params : (10,) float64
        ``eps (absolute), scale (largest |coordinate|), depth, area_min, max fragment vertices,
        splits, dropped fragments, input polygons, input triangles, merged polygons`` (polygons
        made of two or more triangles).
    """

    planes: np.ndarray
    children: np.ndarray
    node_polys: np.ndarray
    sub_box: np.ndarray
    frag_off: np.ndarray
    frag_verts: np.ndarray
    frag_src: np.ndarray
    poly_toff: np.ndarray
    poly_tris: np.ndarray
    tris: np.ndarray
    prim_ids: np.ndarray
    bounds: np.ndarray
    loose: np.ndarray
    params: np.ndarray


def _with_spheres(L, srows, sids):
    """The layout ``L`` (over triangles) with the sphere rows ``srows`` (scene prims ``sids``) added.

    A sphere has no plane to partition by, so it is kept out of the autopartition: each sphere is
    a polygon of its own that no fragment references, listed in ``loose`` (tested by every ray that
    meets the tree's box, which grows to hold the spheres). The painter does not draw spheres.
    """
    from .._kernels.triangles import triangle_boxes

    m, k = len(L.tris), len(srows)
    lo, hi = triangle_boxes(srows)
    box = np.concatenate([lo.min(axis=0), hi.max(axis=0)])
    if len(L.bounds):
        old = L.bounds[0].astype(np.float64)
        box = np.concatenate([np.minimum(box[:3], old[:3]), np.maximum(box[3:], old[3:])])
    stored = box.astype(srows.dtype)  # rounded outwards: the box holds every sphere
    stored[:3] = np.where(stored[:3] > box[:3], np.nextafter(stored[:3], -np.inf), stored[:3])
    stored[3:] = np.where(stored[3:] < box[3:], np.nextafter(stored[3:], np.inf), stored[3:])
    params = L.params.copy()
    params[1] = max(float(params[1]), float(np.abs(box).max()))
    new_rows = np.arange(m, m + k, dtype=np.int64)
    return L._replace(
        tris=np.ascontiguousarray(np.concatenate([L.tris, srows])),
        prim_ids=np.ascontiguousarray(np.concatenate([L.prim_ids, sids])),
        poly_toff=np.concatenate([L.poly_toff, L.poly_toff[-1] + 1 + np.arange(k, dtype=np.int64)]),
        poly_tris=np.concatenate([L.poly_tris, new_rows]),
        loose=np.sort(np.concatenate([L.loose, new_rows])),
        bounds=np.ascontiguousarray(stored[None, :]), params=params)


class BSPTree(Accelerator):
    """Binary space partitioning tree of a static scene (Fuchs, Kedem and Naylor, SIGGRAPH 1980).

    Built once by autopartition (each node splits with the plane of one of its polygons); then
    :meth:`back_to_front` / :meth:`front_to_back` give the drawing order for any viewpoint,
    :func:`spacetrees.paint` draws it without a z-buffer, and the ray queries of
    :class:`~spacetrees.Accelerator` traverse it front to back (``spacetrees.build(scene, "bsp")``).

    Parameters
    ----------
    scene : Scene or trimesh.Trimesh or str
        The triangles (degenerate ones are left out).

    Options
    -------
    merge_coplanar : bool
        Before building, merge edge-adjacent coplanar triangles of the same object into convex
        polygons (Hertel-Mehlhorn diagonal removal, see :mod:`spacetrees.bsp._merge`): fewer
        polygons, nodes and fragments on architectural scenes, no change on curved meshes. Rays
        and the painter's triangle-id image still give the original triangles.
    heuristic : {"mix", "fewest_splits", "balanced", "random", "first"}
        Split choice: the first polygon of the subset, a random one, the candidate causing the
        fewest splits (ties: the most fragments in its plane, then balance), the most balanced one (``|front - back|`` smallest), or the
        weighted sum ``split_weight * splits + balance_weight * |front - back|``.
    candidates : int
        Candidates drawn uniformly per node by the scoring heuristics (with replacement). Subsets of
        at most ``candidates + area_candidates`` fragments try every fragment.
    area_candidates : int
        Further candidates per node drawn with a probability proportional to the fragment's area
        (large polygons, which later planes would cut into many pieces, are tried early). The
        default 32 (with 16 uniform) was measured on the kitchen (34,751 merged polygons):
        fewest-splits fragments 57,223 with ``area_candidates=0``, 55,263 with 32 (54,902 with 4
        uniform + 32, 55,604 with 4 + 64: a plateau); 16 or 64 uniform candidates alone give 57-58k.
    eval_sample : int
        In subsets larger than this, a candidate is scored on a random sample of this many polygons.
    lookahead : int
        ``"fewest_splits"`` only: in subsets of at most this many fragments, the fewest-splits
        choice looks ahead (a rollout, Bertsekas, Tsitsiklis and Wu 1997): each candidate plane is
        scored by the fragments of the whole subtree it leads to when that subtree is built by the
        plain fewest-splits choice, instead of by its own splits only; 0 turns it off. Where every
        fragment is a candidate (subsets of at most ``candidates + area_candidates``) the subtree
        never gets more fragments than the plain choice would give it. The default 48 was measured
        on the kitchen (34,751 merged polygons): 55,263 fragments without, 54,008 with 32, 53,643
        with 48 (build 4.2 -> 8.1 s; bunny 146,007 -> 143,890, 15.7 -> 26.2 s); a sampled lookahead
        in larger subsets (128 fragments, 32 candidates rolled out: 53,139, 36 s; 500 fragments, 4
        candidates: 52,842, 67 s) costs far more for little.
    lookahead_candidates : int
        Candidates rolled out per subset, best plain fewest-splits ones first (0: all of them).
    split_weight, balance_weight : float
        Weights of the ``"mix"`` heuristic.
    eps : float
        Half thickness of a plane relative to the scene's diagonal: vertices within it count as on
        the plane.
    seed : int
        Seed of the random choices.
    max_fragments : int
        Fragment budget (0: ``max(200000, 64 * triangles)``); exceeding it is a ``ValueError``.
    dtype : {"float32", "float64"}
        Storage precision of the triangles used by the ray queries.
    """

    #: The autopartition's build grows faster than linearly (about 5 s for 20k and 25 s for 60k
    #: triangles on a 2-core machine); ``spacetrees demo`` and ``spacetrees bench`` skip larger scenes.
    BENCH_MAX_TRIANGLES = 60_000
    NAME = "bsp"
    #: Beyond rays: drawing orders for the painter's algorithm (:meth:`back_to_front`, :func:`spacetrees.paint`).
    CAPABILITIES = Accelerator.CAPABILITIES | {"paint"}
    OPTIONS = {
        "merge_coplanar": True, "heuristic": "mix", "candidates": 16, "area_candidates": 32,
        "eval_sample": 2000, "lookahead": 48, "lookahead_candidates": 0, "split_weight": 1.0,
        "balance_weight": 0.1, "eps": 1e-7, "seed": 0, "max_fragments": 0, "dtype": "float32",
    }
    Layout = BSPLayout
    kernels = _traverse

    def __init__(self, scene, **options):
        super().__init__(_as_scene(scene), **options)

    # ------------------------------------------------------------------ build
    def _build(self, scene, o):
        heuristic = check_choice("heuristic", o["heuristic"], tuple(_build.HEURISTICS))
        cand = check_int("candidates", o["candidates"], 0, 1 << 20)
        n_eval = check_int("eval_sample", o["eval_sample"], 1, 1 << 30)
        ws = check_float("split_weight", o["split_weight"], 0.0)
        wb = check_float("balance_weight", o["balance_weight"], 0.0)
        eps = check_float("eps", o["eps"], 0.0)
        seed = check_int("seed", o["seed"], 0, 2**32 - 1)
        budget = check_int("max_fragments", o["max_fragments"], 0)
        k_area = check_int("area_candidates", o["area_candidates"], 0, 1 << 20)
        lookahead = check_int("lookahead", o["lookahead"], 0, 1 << 20)
        la_k = check_int("lookahead_candidates", o["lookahead_candidates"], 0, 1 << 20)
        if cand + k_area < 1:
            raise ValueError("options 'candidates' and 'area_candidates' must not both be 0")
        merge = o["merge_coplanar"]
        if not isinstance(merge, (bool, np.bool_)):
            raise ValueError(f"option 'merge_coplanar' must be a bool, got {merge!r}")
        rows, row_ids = valid_triangles(scene, self.dtype)
        sphere = row_ids >= scene.n_triangles  # spheres are kept out of the partition (see _with_spheres)
        tris, ids = np.ascontiguousarray(rows[~sphere]), row_ids[~sphere]
        m = len(tris)
        if budget == 0:
            budget = max(200_000, 64 * m)
        verts = tris.astype(np.float64).reshape(-1, 3)
        offsets = np.arange(0, 3 * m + 1, 3, dtype=np.int64)
        poly_toff = np.arange(m + 1, dtype=np.int64)
        poly_tris = np.arange(m, dtype=np.int64)
        if m:
            lo, hi = verts.min(axis=0), verts.max(axis=0)
            diag = float(np.linalg.norm(hi - lo))
            scale = float(np.max(np.abs(np.concatenate([lo, hi]))))
            bounds = np.concatenate([lo, hi])[None, :].astype(self.dtype)
        else:
            diag, scale = 0.0, 0.0
            bounds = np.zeros((0, 6), self.dtype)
        if merge and m:
            eps_abs = eps * diag if diag > 0 else eps
            verts, offsets, poly_toff, poly_tris = _merge.merge_polygons(verts, self.scene.geom[ids], eps_abs)
        self.layout = BSPLayout(*_build.build_layout(verts, offsets, poly_toff, poly_tris, tris, ids, bounds, heuristic,
                                                     cand, n_eval, ws, wb, eps, diag, scale, seed, budget, k_area,
                                                     lookahead, la_k))
        if sphere.any():
            self.layout = _with_spheres(self.layout, np.ascontiguousarray(rows[sphere]), row_ids[sphere])

    def _kernel_args(self):
        L = self.layout
        return (L.planes, L.children, L.node_polys, L.frag_src, L.poly_toff, L.poly_tris, L.tris, L.prim_ids, L.bounds,
                L.loose, L.params)

    def _restore(self):
        L = self.layout
        k = len(L.planes)
        F = len(L.frag_src)
        ok = (L.planes.ndim == 2 and L.planes.shape[1] == 4 and L.children.shape == (k, 2)
              and L.node_polys.shape == (k, 3) and L.sub_box.shape == (k, 6) and L.frag_off.shape == (F + 1,)
              and L.frag_verts.ndim == 2 and L.frag_verts.shape[1] == 3 and L.tris.ndim == 2
              and L.tris.shape[1] == 9 and L.prim_ids.shape == (len(L.tris),) and L.params.shape == (10,)
              and L.poly_toff.ndim == 1 and len(L.poly_toff) >= 1 and L.poly_tris.shape == (len(L.tris),)
              and L.bounds.ndim == 2 and L.bounds.shape[1] == 6 and len(L.bounds) == (1 if len(L.tris) else 0))
        if ok:
            ok = L.planes.dtype == np.float64 and L.children.dtype == np.int32 and L.node_polys.dtype == np.int64
            ok = ok and L.frag_off.dtype == np.int64 and L.frag_src.dtype == np.int64 and L.frag_verts.dtype == np.float64
            ok = ok and L.poly_toff.dtype == np.int64 and L.poly_tris.dtype == np.int64
        if ok:
            off = L.frag_off
            ok = off[0] == 0 and bool(np.all(np.diff(off) >= 3)) and off[-1] == len(L.frag_verts)
            pt = L.poly_toff
            n_poly = len(pt) - 1
            ok = ok and pt[0] == 0 and pt[-1] == len(L.tris) and bool(np.all(np.diff(pt) >= 1))
            ok = ok and bool(np.all((L.poly_tris >= 0) & (L.poly_tris < len(L.tris))))
            ok = ok and bool(np.all((L.frag_src >= 0) & (L.frag_src < n_poly)))
            ok = ok and bool(np.all((L.prim_ids >= 0) & (L.prim_ids < self.scene.n_prims)))
            ok = ok and L.loose.ndim == 1 and L.loose.dtype == np.int64
            ok = ok and bool(np.all((L.loose >= 0) & (L.loose < len(L.tris))))
            if ok and k:
                first, ns, no = L.node_polys[:, 0], L.node_polys[:, 1], L.node_polys[:, 2]
                ok = bool(np.all((first >= 0) & (ns >= 0) & (no >= 0) & (first + ns + no <= F)))
                ok = ok and bool(np.all(np.isfinite(L.planes)))
            if ok and k == 0:
                ok = F == 0
        if ok:
            children = np.ascontiguousarray(L.children)
            _, deepest, ok = _build.tree_depths(children)
        if not ok:
            raise ValueError("corrupt bsp structure: node arrays are inconsistent")
        params = L.params.copy()
        params[2] = deepest
        params[4] = int(np.diff(L.frag_off).max()) if F else 3
        self.layout = L._replace(params=params)

    # ------------------------------------------------------------------ description
    @property
    def depth(self):
        """Number of nodes on the longest root-to-leaf path."""
        return int(self.layout.params[2])

    @property
    def n_fragments(self):
        """Number of polygon fragments stored in the tree (the polygons out)."""
        return len(self.layout.frag_src)

    def fragment(self, f):
        """(n, 3) float64 vertices of fragment ``f`` (a convex polygon)."""
        L = self.layout
        return L.frag_verts[L.frag_off[f]:L.frag_off[f + 1]].copy()

    @property
    def fragment_triangles(self):
        """(F,) int64 scene triangle index of each fragment: the first (lowest row) triangle of the
        polygon it was cut from; with ``merge_coplanar=False``, *the* triangle it was cut from. See
        :meth:`triangles_of` for all of them."""
        L = self.layout
        return L.prim_ids[L.poly_tris[L.poly_toff[L.frag_src]]]

    def triangles_of(self, fragments):
        """(k,) int64 sorted scene triangle indices of the polygons the given fragments come from."""
        L = self.layout
        f = np.asarray(fragments, np.int64).reshape(-1)
        p = np.unique(L.frag_src[f])
        rows = [L.poly_tris[L.poly_toff[q]:L.poly_toff[q + 1]] for q in p]
        return np.unique(L.prim_ids[np.concatenate(rows)]) if rows else np.zeros(0, np.int64)

    def _info(self):
        L = self.layout
        p = L.params
        k = len(L.planes)
        counts = _subtree_counts(L.children, L.node_polys) if k else np.zeros(0, np.int64)
        ratios = []
        if k:
            ch = L.children
            cf = np.where(ch[:, 0] >= 0, counts[np.maximum(ch[:, 0], 0)], 0)
            cb = np.where(ch[:, 1] >= 0, counts[np.maximum(ch[:, 1], 0)], 0)
            inner = (cf + cb) > 0
            ratios = np.minimum(cf, cb)[inner] / np.maximum(np.maximum(cf, cb)[inner], 1)
        depths, _, _ = _build.tree_depths(np.ascontiguousarray(L.children))
        per_frag = np.repeat(depths, L.node_polys[:, 1] + L.node_polys[:, 2]) if k else np.zeros(0)
        return {
            "depth": self.depth,
            "nodes": k,
            "leaves": int(np.sum(np.all(L.children < 0, axis=1))) if k else 0,
            "triangles_in": int(p[8]),
            "polygons_in": int(p[7]),
            "merged_polygons": int(p[9]),
            "fragments": self.n_fragments,
            "fragments_per_polygon": self.n_fragments / max(1, int(p[7])),
            "splits": int(p[5]),
            "dropped": int(p[6]),
            "balance": float(np.mean(ratios)) if len(ratios) else 1.0,
            "mean_fragment_depth": float(per_frag.mean()) if len(per_frag) else 0.0,
            "min_possible_depth": int(np.ceil(np.log2(k + 1))) if k else 0,
            "eps_absolute": float(p[0]),
        }

    # ------------------------------------------------------------------ drawing orders
    def back_to_front(self, viewpoint, cull=False):
        """Fragment indices in painter's order for ``viewpoint``: farther child first at every node.

        Parameters
        ----------
        viewpoint : (3,) float
        cull : bool
            Leave out fragments facing away from the viewpoint (the sign test of the lecture).

        Returns
        -------
        (F',) int64
            Indices of fragments (see :meth:`fragment`, :attr:`fragment_triangles`).
        """
        return self._order(viewpoint, False, cull)

    def front_to_back(self, viewpoint, cull=False):
        """Fragment indices nearest first (the exact reverse of :meth:`back_to_front`)."""
        return self._order(viewpoint, True, cull)

    def _order(self, viewpoint, ftb, cull):
        eye = as_float_array(viewpoint, "viewpoint").reshape(-1)
        if eye.shape != (3,):
            raise ValueError(f"viewpoint must have shape (3,), got {eye.shape}")
        L = self.layout
        return _traverse.draw_order(L.planes, L.children, L.node_polys, eye, bool(ftb), bool(cull), max(self.depth, 1))


def _subtree_counts(children, node_polys):
    counts = (node_polys[:, 1] + node_polys[:, 2]).astype(np.int64)
    # children come after their parents: accumulate bottom-up
    for node in range(len(children) - 1, -1, -1):
        for side in (0, 1):
            c = children[node, side]
            if c >= 0:
                counts[node] += counts[c]
    return counts


class BSP2D:
    """A 2-D BSP tree of line segments, built by the same compiled code as :class:`BSPTree`.

    Each segment ``a -> b`` is lifted to a vertical quad over it (``z`` in ``[-1, 1]``), whose plane
    is the segment's line; the 3-D autopartition of the quads is then exactly the 2-D partition of
    the segments (the lecture's worked example). The front side of a segment is its left side.

    Parameters
    ----------
    segments : (n, 2, 2) float
        Segments ``(a, b)``.
    names : sequence of str, optional
        Labels (default ``"1", "2", ...``); fragments of a split segment get suffixes ``a, b, ...``
        in order from ``a`` to ``b``.
    heuristic, candidates, eps, seed
        As for :class:`BSPTree` (``"first"`` keeps the input order).
    """

    def __init__(self, segments, names=None, heuristic="first", candidates=16, eps=1e-9, seed=0):
        seg = as_float_array(segments, "segments")
        if seg.ndim != 3 or seg.shape[1:] != (2, 2):
            raise ValueError(f"segments must have shape (n, 2, 2), got {seg.shape}")
        check_choice("heuristic", heuristic, tuple(_build.HEURISTICS))
        n = len(seg)
        self.segments = seg
        self.names = [str(i + 1) for i in range(n)] if names is None else [str(x) for x in names]
        if len(self.names) != n:
            raise ValueError(f"names must have {n} entries, got {len(self.names)}")
        a, b = seg[:, 0], seg[:, 1]
        quads = np.stack([np.c_[a, -np.ones(n)], np.c_[a, np.ones(n)], np.c_[b, np.ones(n)], np.c_[b, -np.ones(n)]], 1)
        verts = np.ascontiguousarray(quads.reshape(-1, 3))
        offsets = np.arange(0, 4 * n + 1, 4, dtype=np.int64)
        lo, hi = (verts.min(axis=0), verts.max(axis=0)) if n else (np.zeros(3), np.zeros(3))
        diag = float(np.linalg.norm(hi - lo))
        tris = np.zeros((n, 9))
        self.layout = BSPLayout(*_build.build_layout(verts, offsets, np.arange(n + 1), np.arange(n), tris,
                                                     np.arange(n), np.zeros((0, 6)), heuristic, int(candidates), 2000,
                                                     1.0, 0.1, float(eps), diag, 0.0, int(seed), max(10000, 64 * n)))
        L = self.layout
        # fragment endpoints along their segment, and labels
        self.fragment_segment = L.frag_src.copy()
        ends = np.zeros((len(L.frag_src), 2, 2))
        pos = np.zeros(len(L.frag_src))
        for f, s in enumerate(L.frag_src):
            p = L.frag_verts[L.frag_off[f]:L.frag_off[f + 1], :2]
            d = b[s] - a[s]
            proj = (p - a[s]) @ d
            ends[f] = p[np.argmin(proj)], p[np.argmax(proj)]
            pos[f] = proj.min()
        self.fragment_ends = ends
        labels = []
        for f, s in enumerate(L.frag_src):
            pieces = np.flatnonzero(L.frag_src == s)
            if len(pieces) == 1:
                labels.append(self.names[s])
            else:
                rank = int(np.sum(pos[pieces] < pos[f]))
                labels.append(self.names[s] + "abcdefghijklmnopqrstuvwxyz"[rank % 26])
        self.labels = labels
        depths, deepest, _ = _build.tree_depths(np.ascontiguousarray(L.children))
        self.depth = int(deepest)

    def back_to_front(self, viewpoint):
        """Fragment labels in painter's order for a 2-D ``viewpoint``."""
        return [self.labels[f] for f in self._order(viewpoint, False)]

    def front_to_back(self, viewpoint):
        """Fragment labels nearest first."""
        return [self.labels[f] for f in self._order(viewpoint, True)]

    def _order(self, viewpoint, ftb):
        v = as_float_array(viewpoint, "viewpoint").reshape(-1)
        if v.shape != (2,):
            raise ValueError(f"viewpoint must have shape (2,), got {v.shape}")
        L = self.layout
        return _traverse.draw_order(L.planes, L.children, L.node_polys, np.array([v[0], v[1], 0.0]), ftb, False,
                                 max(self.depth, 1))

    def tree(self):
        """The tree as nested tuples ``(labels at the node, front subtree, back subtree)`` (``None``
        for an empty subtree)."""
        L = self.layout
        if len(L.planes) == 0:
            return None

        def rec(node):
            if node < 0:
                return None
            first, ns, no = L.node_polys[node]
            labels = tuple(self.labels[f] for f in range(first, first + ns + no))
            return (labels, rec(int(L.children[node, 0])), rec(int(L.children[node, 1])))

        return rec(0)

    def side(self, label, point):
        """``+1`` when ``point`` lies in front of (left of) the line of the fragment ``label``, ``-1``
        behind, ``0`` on it."""
        f = self.labels.index(label)
        a, b = self.fragment_ends[f]
        d = b - a
        s = d[0] * (point[1] - a[1]) - d[1] * (point[0] - a[0])
        return int(np.sign(s))


def boolean(a, b, op, *, info=False):
    """Union, intersection or difference of two closed meshes as BSP solids.

    Each mesh becomes a BSP solid (its autopartition: in cells behind, out cells in front of its
    polygons); every boundary fragment of one is cut by the other's tree into pieces in its in or
    out cells, the pieces the operation keeps are joined into one closed mesh (welded, T-junctions
    removed, wound outward). Coincident faces (coplanar, overlapping) give one face or none as the
    operation requires. After Naylor, Amanatides and Thibault, "Merging BSP Trees Yields Polyhedral
    Set Operations", SIGGRAPH 1990 (see :mod:`spacetrees.bsp._boolean`).

    Parameters
    ----------
    a, b : Scene
        Closed (every edge shared by exactly two triangles, once each way), outward-wound meshes.
    op : {"union", "intersection", "difference"}
        ``a | b``, ``a & b`` or ``a - b``.
    info : bool
        Also return a dict of counters and timings (``nodes_a``, ``fragments_a``, ``pieces_a``,
        ``kept``, ``closed``, ``seconds``, ...).

    Returns
    -------
    Scene
        The result as a closed triangle mesh wound outward (no triangles when it is empty).

    Raises
    ------
    ValueError
        ``op`` not one of the three; ``a`` or ``b`` empty, open or inside out.
    TypeError
        ``a`` or ``b`` not a Scene.

    Examples
    --------
    >>> import trimesh
    >>> import spacetrees as st
    >>> from spacetrees.bsp import boolean
    >>> box = lambda c: st.Scene.from_trimesh(trimesh.creation.box((2, 2, 2)).apply_translation(c))
    >>> out = boolean(box((0, 0, 0)), box((1, 1, 1)), "union")
    >>> round(float(trimesh.Trimesh(out.vertices, out.faces).volume), 9)
    15.0
    """
    V, F, stats = _boolean.boolean(a, b, op, BSPTree, Scene, _is_closed)
    out = Scene(V, F)
    return (out, stats) if info else out


def clip_to_frustum(tree, camera, *, near=0.0, far=np.inf):
    """Clip a BSP tree to a camera's view frustum by merging it with the frustum's own BSP tree.

    The frustum (its four sides and near plane, half angles widened by 1e-3 like the painter's
    culling planes) is a small BSP solid; merging the scene's tree with it (Naylor, Amanatides and
    Thibault, SIGGRAPH 1990; the lecture's slide 24) cuts off every subtree whose cell misses the
    frustum and clips every fragment to it (see :mod:`spacetrees.bsp._frustum_merge`). The result
    paints the same image as ``tree`` from ``camera`` (:func:`spacetrees.paint`) with no culling
    tests at all.

    Parameters
    ----------
    tree : BSPTree
    camera : Camera
    near, far : float
        Distances along the view axis bounding the frustum (``far = inf``: no far plane).

    Returns
    -------
    clipped : BSPTree
        A tree over the same scene whose fragments are the parts of ``tree``'s fragments in the
        frustum (``frag_src`` and the triangle ids unchanged).
    stats : dict
        ``nodes_total``, ``nodes_visited`` (by the merge), ``nodes_kept``, ``subtrees_cut``,
        ``fragments_total``, ``fragments_tested``, ``fragments_kept``, ``fragments_clipped`` (cut by a
        frustum plane), ``frustum_nodes``, ``source_fragment`` ((F',) int64: the fragment of ``tree``
        each fragment of ``clipped`` comes from), ``seconds``.
    """
    if not isinstance(tree, BSPTree):
        raise TypeError(f"tree must be a spacetrees.BSPTree, got {type(tree).__name__}")
    for attr in ("eye", "target", "up", "fov", "width", "height", "frustum_planes"):
        if not hasattr(camera, attr):
            raise TypeError(f"camera must be a spacetrees.Camera, got {type(camera).__name__}")
    fields, stats = _frustum_merge.clip_to_frustum(tree, camera, near, far)
    out = BSPTree._from_saved(tree.scene, dict(tree.options), fields, float("nan"))
    return out, stats
