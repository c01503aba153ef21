"""``octree``: a cube recursively split into eight equal sub-cubes, leaves listing overlapping triangles."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..accel import Accelerator, POINT_QUERIES, RAY_QUERIES
from .._kernels.triangles import triangle_boxes, valid_triangles
from .._validate import check_int
from . import _build, _frustum, _points, _traverse

#: Largest accepted ``max_depth`` and the deepest a tree can be (cells stop at
#: :data:`~spacetrees.octree._build.MIN_CELL_ULPS` ulps of the scale first; the traversal stack holds
#: three entries per level).
MAX_DEPTH = _traverse.MAX_DEPTH


class OctreeLayout(NamedTuple):
    """Flat arrays of an octree.

    Attributes
    ----------
    cube : (4,) float64
        Root cube: centre ``x, y, z`` and half size (the scene's bounding cube, slightly enlarged).
    nodes : (k, 2) int32
        Interior cell: ``(first_child, -1)``; its eight children are ``first_child + b`` with
        ``b = bx + 2 by + 4 bz`` (bit set = high half of that axis), after their parent.
        Leaf: ``(first, count)``, listing ``leaf_ids[first:first+count]`` (``count`` may be 0).
        Node 0 is the root; no nodes for an empty scene. Cell geometry is implicit (halving).
    leaf_ids : (r,) int32
        Rows of ``tris`` overlapping each leaf (a triangle appears in every leaf it overlaps); rows
        are numbered in order of first reference.
    tris : (m', 9) float32 or float64
        Non-degenerate triangles.
    prim_ids : (m',) int64
        Scene triangle index of each row of ``tris``.
    jump : (k,) int32
        Row of ``jumps`` for the first cell of a narrow chain (cells with one non-empty child and seven
        empty leaves), else -1. Optional for readers: walking ``nodes`` alone gives the same results.
    jumps : (j, 5) float64
        Per jump: the node it leads to (the first cell below the chain that splits, or a leaf), and
        that cell's centre ``x, y, z`` and half size.
    """

    cube: np.ndarray
    nodes: np.ndarray
    leaf_ids: np.ndarray
    tris: np.ndarray
    prim_ids: np.ndarray
    jump: np.ndarray
    jumps: np.ndarray


class Octree(Accelerator):
    """Octree with ordered (front-to-back) child traversal and per-ray mailboxing.

    Options
    -------
    max_leaf_size : int
        A cell holding at most this many triangles is not split (nor one whose split does not pay
        by the surface area estimate, nor one whose children would be under 256 ulps of the scale).
    max_depth : int or None
        Optional depth cap (root = 0, at most :data:`MAX_DEPTH`); ``None``: depth limited only by the
        content, float64 resolution and the reference budget (64 per triangle + 2**20).
    dtype : {"float32", "float64"}
        Storage precision of the triangles (arithmetic is float64 either way).

    Notes
    -----
    ``max_leaf_size=8`` comes from the sweep in ``benchmarks/trees.py``. A narrow chain of cells (a
    small object deep inside a large cell) is crossed with one box test (``jump``), so depth costs
    nothing where nothing splits (``benchmarks/scale.py``).
    """

    NAME = "octree"
    #: Point queries through :mod:`._points` (closest point, distance) and view-frustum culling.
    CAPABILITIES = RAY_QUERIES | POINT_QUERIES | {"frustum"}
    point_kernels = _points
    OPTIONS = {"max_leaf_size": 8, "max_depth": None, "dtype": "float32"}
    LAYOUT_VERSION = 2  # 2026-12-15: jump, jumps
    Layout = OctreeLayout
    kernels = _traverse

    def _build(self, scene, o):
        leaf = check_int("max_leaf_size", o["max_leaf_size"], 1, 1 << 20)
        depth = MAX_DEPTH if o["max_depth"] is None else check_int("max_depth", o["max_depth"], 0, MAX_DEPTH)
        tris, ids = valid_triangles(scene, self.dtype)
        m = len(ids)
        if m == 0:
            self.layout = OctreeLayout(np.zeros(4), np.zeros((0, 2), np.int32), np.zeros(0, np.int32), tris, ids,
                                       np.zeros(0, np.int32), np.zeros((0, 5)))
            self.depth = 0
            return
        lo, hi = triangle_boxes(tris)
        blo, bhi = lo.min(axis=0), hi.max(axis=0)
        half = 0.5 * float((bhi - blo).max()) * (1.0 + 1e-6)
        cube = np.array([*(0.5 * (blo + bhi)), half])
        scale = float(np.abs(cube[:3]).max() + half)
        eps = np.finfo(np.float64).eps
        pad = 16.0 * eps * scale
        ref_cap = 64 * m + (1 << 20)
        nodes, leaf_ids, deepest = _build.build(
            np.ascontiguousarray(tris.astype(np.float64)), lo, hi, cube, leaf, depth, ref_cap, pad,
            _build.MIN_CELL_ULPS * eps * scale)
        jump, jumps = _build.chains(nodes, cube)
        self.depth = int(deepest)
        first = np.full(m, len(leaf_ids), np.int64)
        np.minimum.at(first, leaf_ids, np.arange(len(leaf_ids)))
        order = np.argsort(first, kind="stable")
        row = np.empty(m, np.int32)
        row[order] = np.arange(m, dtype=np.int32)
        self.layout = OctreeLayout(cube, np.ascontiguousarray(nodes), np.ascontiguousarray(row[leaf_ids]),
                                   np.ascontiguousarray(tris[order]), np.ascontiguousarray(ids[order]), jump, jumps)

    def _kernel_args(self):
        L = self.layout
        return (L.cube, L.nodes, L.leaf_ids, L.tris, L.prim_ids, L.jump, L.jumps)

    def _frustum_cull(self, planes, tol, exact, mark, counters):
        L = self.layout  # the walk reads the plain cells (the chain jumps are for rays)
        cached = getattr(self, "_frustum_spans", None)
        if cached is None or cached[0] is not L.nodes:  # derived once per layout, not saved
            cached = self._frustum_spans = (L.nodes, _frustum.subtree_spans(L.nodes))
        _frustum.cull(L.cube, L.nodes, L.leaf_ids, L.tris, L.prim_ids, cached[1], planes, tol, exact, mark,
                      counters)

    def _restore(self):
        L = self.layout
        ok = L.cube.shape == (4,) and L.cube.dtype == np.float64 and bool(np.isfinite(L.cube).all())
        ok = ok and L.nodes.ndim == 2 and L.nodes.shape[1] == 2 and L.nodes.dtype == np.int32
        ok = ok and L.leaf_ids.ndim == 1 and L.leaf_ids.dtype == np.int32
        ok = ok and L.tris.ndim == 2 and L.tris.shape[1] == 9 and L.tris.dtype == np.dtype(self.dtype)
        ok = ok and L.prim_ids.shape == (len(L.tris),) and L.prim_ids.dtype == np.int64
        ok = ok and L.jump.shape == (len(L.nodes),) and L.jump.dtype == np.int32
        ok = ok and L.jumps.ndim == 2 and L.jumps.shape[1] == 5 and L.jumps.dtype == np.float64
        if ok and len(L.jumps):
            # a jump leads to a later node (every node lies after its parent) with a positive cell
            used = L.jump[L.jump >= 0].astype(np.int64)
            src = np.flatnonzero(L.jump >= 0)
            tgt = L.jumps[:, 0]
            ok = bool(np.all(L.jump >= -1) and np.all(used < len(L.jumps)) and np.isfinite(L.jumps).all())
            ok = ok and bool(np.all((tgt >= 1) & (tgt < len(L.nodes)) & (tgt == np.round(tgt)) & (L.jumps[:, 4] > 0)))
            ok = ok and bool(np.all(tgt[used] > src) and np.all(L.nodes[src, 1] < 0))
        elif ok:
            ok = bool(np.all(L.jump == -1))
        depth = 0
        if ok and len(L.nodes):
            k = len(L.nodes)
            a = L.nodes[:, 0].astype(np.int64)
            b = L.nodes[:, 1].astype(np.int64)
            inner = b < 0
            leaf = ~inner
            ok = bool(np.all(b[inner] == -1) and np.all(a[inner] > np.flatnonzero(inner)))
            ok = ok and bool(np.all(a[inner] + 7 < k) and L.cube[3] > 0)
            ok = ok and bool(np.all(a[leaf] >= 0) and np.all(a[leaf] + b[leaf] <= len(L.leaf_ids)))
            ok = ok and bool(np.all((L.leaf_ids >= 0) & (L.leaf_ids < len(L.tris))))
            ok = ok and bool(np.all((L.prim_ids >= 0) & (L.prim_ids < self.scene.n_prims)))
            if ok:
                depth = int(_build.node_depths(L.nodes).max())
                ok = depth <= MAX_DEPTH
        if not ok:
            raise ValueError("corrupt octree structure: node arrays are inconsistent")
        self.depth = depth

    def _info(self):
        L = self.layout
        leaves = L.nodes[:, 1] >= 0
        sizes = L.nodes[leaves, 1].astype(np.int64)
        m = max(1, len(L.tris))
        return {
            "depth": self.depth,
            "nodes": int(len(L.nodes)),
            "cells": int(len(L.nodes)),
            "leaves": int(leaves.sum()),
            "empty_leaves": int((sizes == 0).sum()),
            "references": int(len(L.leaf_ids)),
            "references_per_triangle": float(len(L.leaf_ids) / m),
            "mean_leaf_size": float(sizes[sizes > 0].mean()) if (sizes > 0).any() else 0.0,
            "max_leaf_size": int(sizes.max()) if sizes.size else 0,
            "cube_half_size": float(L.cube[3]),
            "jumps": int(len(L.jumps)),
        }
