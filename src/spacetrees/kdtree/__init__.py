"""``kdtree``: k-d tree of axis-aligned splitting planes, SAH-built (Wald & Havran 2006) or spatial median."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..accel import Accelerator, POINT_QUERIES, RAY_QUERIES
from .._kernels.triangles import triangle_boxes, valid_triangles
from .._validate import check_cost_split, check_float, check_int
from . import _build, _points, _traverse

#: Largest accepted ``max_depth`` (the traversal stack holds ``STACK_SIZE`` entries, one per level).
MAX_DEPTH = _traverse.STACK_SIZE - 8


class KDLayout(NamedTuple):
    """Flat arrays of a k-d tree.

    Attributes
    ----------
    box : (6,) float64
        Root box ``lo, hi`` (bounds of the stored triangles).
    nodes : (k, 2) int32
        One 8-byte record per node (pbrt's compact node). Interior node ``k``:
        ``(split, 16 * child + 8 * e_H + 4 * e_L + axis)``, where column 0 holds the bits of the
        float32 plane position (read through ``nodes.view(np.float32)``; the builder splits at float32
        planes): the plane ``x[axis] = split``, low-side child ``child`` and high-side child
        ``child + 1`` (siblings side by side, ``child > k``); ``e_L`` / ``e_H`` are 1 when the low /
        high child is an empty leaf, so that the walk passes empty leaves without visiting them (no
        push, pop or leaf step for empty space). Leaf: ``(first, -1 - count)``, holding
        ``tris[first:first+count]``. Node 0 is the root and record 1 is padding (an empty leaf nothing
        points to), so sibling pairs start at even records and never straddle a cache line; the pairs
        are laid out in treelets of :data:`TREELET_LEVELS` levels (:func:`_build.treelet_order`). No
        nodes for an empty scene. Layout version 3 (version 2 had the low child at ``k + 1`` in
        depth-first preorder and the high child's index in the code).
    tris : (r, 9) float32 or float64
        One row per (leaf, triangle) reference, in leaf order: a triangle in several leaves is
        stored once per leaf, so that a leaf's triangles are contiguous in memory (measured faster
        than an index array into one copy of the triangles, at the price of memory).
    prim_ids : (r,) int64
        Scene triangle index of each row of ``tris`` (also the mailbox key).
    """

    box: np.ndarray
    nodes: np.ndarray
    tris: np.ndarray
    prim_ids: np.ndarray


def default_depth(n):
    """Depth bound ``8 + 1.3 log2(n)`` (Wald & Havran 2006), capped at :data:`MAX_DEPTH`."""
    return int(min(MAX_DEPTH, 8 + 1.3 * np.log2(max(n, 1))))


class KDTree(Accelerator):
    """k-d tree with front-to-back near/far traversal.

    Options
    -------
    method : {"sah", "median"}
        ``"sah"``: the O(N log N) event sweep of Wald & Havran (2006) with perfect split clipping,
        planar-event handling, empty-space bonus and SAH leaf termination. ``"median"``: the middle
        of the node's longest axis, until ``max_leaf_size``.
    max_depth : int or None
        Bound on the splits that separate triangles along any path (cuts of empty space are free, so
        a small object far inside a large enclosure costs none of it); ``None`` means
        ``8 + 1.3 log2(N)``. No tree is deeper than :data:`MAX_DEPTH` in all (the traversal stack).
    max_leaf_size : int
        Leaf size of the median build (the SAH decides leaves by cost).
    traversal_cost, intersection_cost : float
        ``C_t`` and ``C_i`` of the SAH.
    empty_bonus : float
        Factor ``lambda`` in ``(0, 1]`` applied to the cost of a split with an empty side.
    dtype : {"float32", "float64"}
        Storage precision of the triangles (arithmetic is float64 either way).
    """

    NAME = "kdtree"
    #: Point queries through :mod:`._points` (closest point, distance).
    CAPABILITIES = RAY_QUERIES | POINT_QUERIES
    point_kernels = _points
    LAYOUT_VERSION = 3
    OPTIONS = {
        "method": "sah", "max_depth": None, "max_leaf_size": 8, "traversal_cost": 1.0,
        "intersection_cost": 0.5, "empty_bonus": 0.8, "dtype": "float32",
    }
    Layout = KDLayout
    kernels = _traverse

    def _build(self, scene, o):
        use_sah, leaf, ct, ci = check_cost_split(o, 1 << 20)
        bonus = check_float("empty_bonus", o["empty_bonus"], 1e-6)
        if bonus > 1.0:
            raise ValueError(f"empty_bonus must be <= 1, got {bonus}")
        tris, ids = valid_triangles(scene, self.dtype)
        m = len(ids)
        if o["max_depth"] is None:
            depth = default_depth(m)
        else:
            depth = check_int("max_depth", o["max_depth"], 0, MAX_DEPTH)
        if m == 0:
            self.layout = KDLayout(np.zeros(6), np.zeros((0, 2), np.int32), tris, ids)
            self.depth = 0
            return
        lo, hi = triangle_boxes(tris)
        root = np.concatenate([lo.min(axis=0), hi.max(axis=0)])
        pos, code, off = _build.initial_events(lo, hi)
        scale = float(np.abs(root).max())
        pad = 8.0 * np.finfo(np.float64).eps * scale
        ref_cap = 64 * m + (1 << 20)
        split, meta, leaf_ids, deepest = _build.build(
            np.ascontiguousarray(tris.astype(np.float64)), pos, code, off, root, use_sah, depth, leaf,
            ct, ci, bonus, ref_cap, pad, MAX_DEPTH,
        )
        self.depth = int(deepest)
        self.layout = KDLayout(root, pack_nodes(split, meta), np.ascontiguousarray(tris[leaf_ids]),
                               np.ascontiguousarray(ids[leaf_ids]))

    def _kernel_args(self):
        L = self.layout
        # flat (2k,) views: node k's words are 2k (leaf first / float32 plane) and 2k+1 (code); one
        # index multiply instead of a 2-D stride per step (measured ~5-9% on incoherent rays)
        return (L.box, L.nodes.reshape(-1), L.nodes.view(np.float32).reshape(-1), L.tris, L.prim_ids)

    def _restore(self):
        L = self.layout
        ok = L.box.shape == (6,) and L.box.dtype == np.float64 and bool(np.isfinite(L.box).all())
        ok = ok and L.nodes.ndim == 2 and L.nodes.shape[1] == 2 and L.nodes.dtype == np.int32
        ok = ok and L.nodes.flags.c_contiguous
        ok = ok and L.tris.ndim == 2 and L.tris.shape[1] == 9 and L.tris.dtype == np.dtype(self.dtype)
        ok = ok and L.prim_ids.shape == (len(L.tris),) and L.prim_ids.dtype == np.int64
        depth = 0
        if ok and len(L.nodes):
            meta = None
            code = L.nodes[:, 1]
            ok = bool(np.isfinite(L.nodes.view(np.float32)[code >= 0, 0]).all())
            if ok:
                split, meta = unpack_nodes(L.nodes)
                k = len(meta)
                a = meta[:, 0].astype(np.int64)
                b = meta[:, 1].astype(np.int64)
                inner = a >= 0
                leaf = ~inner
                cnt = -1 - a[leaf]
                ok = bool(np.all(b[inner] > np.flatnonzero(inner)))
                ok = ok and bool(np.all(b[inner] + 1 < k) and np.all(a <= 2))
                ok = ok and bool(np.all(b[leaf] >= 0) and np.all(b[leaf] + cnt <= len(L.tris)))
                if ok:
                    ok = bool(np.array_equal((code[inner].astype(np.int64) >> 2) & 3, _empty_flags(code, inner)))
                ok = ok and bool(np.all((L.prim_ids >= 0) & (L.prim_ids < self.scene.n_prims)))
            if ok:
                depth = int(_build.node_depths(meta).max())
                ok = depth <= MAX_DEPTH
        if not ok:
            raise ValueError("corrupt kdtree structure: node arrays are inconsistent")
        self.depth = depth

    def _info(self):
        L = self.layout
        code = L.nodes[:, 1]
        leaves = code < 0
        sizes = (-1 - code[leaves]).astype(np.int64)
        m = max(1, self.scene.n_triangles)
        return {
            "depth": self.depth,
            "max_depth": self.options["max_depth"] if self.options["max_depth"] is not None else default_depth(len(np.unique(L.prim_ids))),
            "nodes": int(len(L.nodes)),
            "leaves": int(leaves.sum()),
            "empty_leaves": int((sizes == 0).sum()),
            "references": int(len(L.tris)),
            "references_per_triangle": float(len(L.tris) / m),
            "mean_leaf_size": float(sizes[sizes > 0].mean()) if (sizes > 0).any() else 0.0,
            "max_leaf_size": int(sizes.max()) if sizes.size else 0,
        }


#: Levels of sibling pairs per cache-line treelet of the node layout (:func:`_build.treelet_order`).
TREELET_LEVELS = 3


def pack_nodes(split, meta):
    """(k, 2) int32 node records in cache-line treelets (:func:`_build.treelet_order`), from the builder's
    ``split`` (k,) (float32 values) and ``meta`` (k, 2) int32 (interior: ``(axis, child)`` with the
    children at ``child`` and ``child + 1``; leaf ``(-1 - count, first)``)."""
    new, size = _build.treelet_order(meta.astype(np.int64), TREELET_LEVELS)
    if 16 * size >= 2**31:
        raise ValueError(f"kdtree: {size} nodes do not fit the 32-bit node records")
    a = meta[:, 0].astype(np.int64)
    b = meta[:, 1].astype(np.int64)
    inner = a >= 0
    child = new[np.where(inner, b, 0)]
    nodes = np.zeros((size, 2), np.int32)
    nodes[1, 1] = -1  # padding record: an empty leaf no node points to
    nodes[new, 1] = np.where(inner, 16 * child + a, a)
    nodes[new, 0] = np.where(inner, 0, b)
    code = nodes[:, 1]
    is_inner = code >= 0
    nodes[is_inner, 1] += 4 * _empty_flags(code, is_inner).astype(np.int32)
    f = nodes.view(np.float32)
    f[new[inner], 0] = split[inner].astype(np.float32)
    return nodes


def unpack_nodes(nodes):
    """Split positions (k,) float64 and ``meta`` (k, 2) int64 of packed node records: interior
    ``(axis, child)`` (children ``child`` and ``child + 1``), leaf ``(-1 - count, first)``."""
    code = nodes[:, 1].astype(np.int64)
    inner = code >= 0
    meta = np.empty((len(nodes), 2), np.int64)
    meta[:, 0] = np.where(inner, code & 3, code)
    meta[:, 1] = np.where(inner, code >> 4, nodes[:, 0].astype(np.int64))
    split = np.ascontiguousarray(nodes).view(np.float32)[:, 0].astype(np.float64)
    return np.where(inner, split, 0.0), meta


def _empty_flags(code, inner):
    """``e_L + 2 e_R`` of every interior node (``code`` (k,) of packed records, ``inner`` its mask):
    whether the low child and the high child (the pair at ``code >> 4``) are empty leaves (code ``-1``)."""
    idx = np.flatnonzero(inner)
    c = code.astype(np.int64)
    low = np.clip(c[idx] >> 4, 0, len(c) - 1)
    high = np.clip(low + 1, 0, len(c) - 1)
    return (c[low] == -1).astype(np.int64) + 2 * (c[high] == -1).astype(np.int64)
