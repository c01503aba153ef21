"""``bvh``: bounding volume hierarchy of axis-aligned boxes, binned-SAH or spatial-median built."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..accel import Accelerator, register
from .._common import triangle_arrays, triangle_boxes
from .._validate import check_choice, check_float, check_int
from . import _build, _traverse


class BVHLayout(NamedTuple):
    """Flat arrays of a binary BVH.

    Attributes
    ----------
    bounds : (k, 6) float32 or float64
        Node boxes ``lox, loy, loz, hix, hiy, hiz`` (exact in the storage precision: they are the
        extremes of the stored vertices). Node 0 is the root.
    meta : (k, 2) int32
        ``(first, count)``. ``count > 0``: a leaf holding ``tris[first:first+count]``.
        ``count == 0``: an interior node with children ``first`` and ``first + 1``.
    tris : (m', 9) float32 or float64
        Non-degenerate triangles in leaf order.
    prim_ids : (m',) int64
        Scene triangle index of each row of ``tris``.
    """

    bounds: np.ndarray
    meta: np.ndarray
    tris: np.ndarray
    prim_ids: np.ndarray


@register
class BVH(Accelerator):
    """Binary BVH with ordered stack traversal.

    Options
    -------
    method : {"sah", "median"}
        Binned SAH (Wald 2007), or the spatial median of the centroid bounds on the widest axis.
    max_leaf_size : int
        Largest leaf the SAH may choose to keep (larger nodes are always split while they can be).
    max_depth : int
        Depth bound (<= 100); nodes at this depth become leaves.
    bins : int
        SAH bins per axis.
    traversal_cost, intersection_cost : float
        ``C_t`` and ``C_i`` of the SAH.
    dtype : {"float32", "float64"}
        Storage precision of boxes and triangles (arithmetic is float64 either way).
    """

    NAME = "bvh"
    OPTIONS = {
        "method": "sah", "max_leaf_size": 8, "max_depth": 64, "bins": 16,
        "traversal_cost": 1.0, "intersection_cost": 1.0, "dtype": "float32",
    }
    Layout = BVHLayout
    _k_closest = staticmethod(_traverse.closest)
    _k_any = staticmethod(_traverse.any_hit)
    _k_count = staticmethod(_traverse.count)
    _k_fill = staticmethod(_traverse.fill)

    def _build(self, scene, o):
        check_choice("method", o["method"], ("sah", "median"))
        leaf = check_int("max_leaf_size", o["max_leaf_size"], 1, 1 << 16)
        depth = check_int("max_depth", o["max_depth"], 1, _traverse.STACK_SIZE - 28)
        bins = check_int("bins", o["bins"], 2, 256)
        ct = check_float("traversal_cost", o["traversal_cost"], 0.0)
        ci = check_float("intersection_cost", o["intersection_cost"], 1e-12)
        tris, valid = triangle_arrays(scene, self.dtype)
        ids = np.flatnonzero(valid).astype(np.int64)
        tris = tris[ids]
        lo, hi = triangle_boxes(tris)
        bounds, meta, order, deepest = _build.build_tree(lo, hi, leaf, depth, bins, o["method"] == "sah", ct, ci)
        self.depth = int(deepest)
        self.layout = BVHLayout(
            np.ascontiguousarray(bounds.astype(self.dtype)), np.ascontiguousarray(meta),
            np.ascontiguousarray(tris[order]), np.ascontiguousarray(ids[order]),
        )

    def _kernel_args(self):
        L = self.layout
        return (L.bounds, L.meta, L.tris, L.prim_ids)

    def _restore(self):
        L = self.layout
        k = len(L.bounds)
        ok = L.bounds.ndim == 2 and L.bounds.shape[1] == 6 and L.meta.shape == (k, 2)
        ok = ok and L.tris.ndim == 2 and L.tris.shape[1] == 9 and L.prim_ids.shape == (len(L.tris),)
        if ok and k:
            leaf = L.meta[:, 1] > 0
            first, cnt = L.meta[:, 0].astype(np.int64), L.meta[:, 1].astype(np.int64)
            ok = bool(np.all(first >= 0) and np.all(first[leaf] + cnt[leaf] <= len(L.tris)))
            ok = ok and bool(np.all(first[~leaf] + 1 < k) and np.all(first[~leaf] > np.flatnonzero(~leaf)))
            ok = ok and bool(np.all((L.prim_ids >= 0) & (L.prim_ids < self.scene.n_triangles)))
        if not ok:
            raise ValueError("corrupt bvh structure: node arrays are inconsistent")
        self.depth = _depth(L.meta)

    def _info(self):
        L = self.layout
        leaves = L.meta[:, 1] > 0
        o = self.options
        return {
            "depth": self.depth,
            "nodes": int(len(L.meta)),
            "leaves": int(leaves.sum()),
            "mean_leaf_size": float(L.meta[leaves, 1].mean()) if leaves.any() else 0.0,
            "sah_cost": float(_build.sah_cost(L.bounds.astype(np.float64), L.meta,
                                              float(o["traversal_cost"]), float(o["intersection_cost"]))),
        }


def _depth(meta):
    if len(meta) == 0:
        return 0
    depth = np.zeros(len(meta), np.int64)
    for k in range(len(meta)):  # children always come after their parent
        if meta[k, 1] == 0:
            depth[meta[k, 0]] = depth[meta[k, 0] + 1] = depth[k] + 1
    return int(depth.max())
