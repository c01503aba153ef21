"""The 2-D quadtree class and the teaching scene."""

from __future__ import annotations

import numpy as np

from .._validate import as_float_array, check_int
from . import _quadtree

#: Structures :func:`picture` draws.
STRUCTURES = ("quadtree", "kdtree", "bsp")

MAX_DEPTH = 48


class QuadTree:
    """Bucket quadtree over 2-D points and/or segments.

    Parameters
    ----------
    points : (n, 2) float, optional
        Items ``0 .. n-1``.
    segments : (s, 2, 2) float, optional
        Items ``n .. n+s-1``, each listed in every leaf cell it crosses (exact clip).
    leaf_size : int
        A cell with more items is split into four.
    max_depth : int
        Depth bound (root = 0, at most 48).

    Attributes
    ----------
    square : (3,) float64
        Root square ``cx, cy, half`` (the items' bounding square, slightly enlarged).
    nodes : (k, 2) int32
        Interior ``(first_child, -1)`` with children ``first_child + bx + 2 by``; leaf
        ``(first, count)`` into ``refs``.
    refs : (r,) int32
        Item ids listed by the leaves.
    depth : int
    """

    def __init__(self, points=None, segments=None, leaf_size=4, max_depth=16):
        pts = np.zeros((0, 2)) if points is None else as_float_array(points, "points", last_dim=2, ndim=2)
        if segments is None:
            seg = np.zeros((0, 2, 2))
        else:
            seg = as_float_array(segments, "segments")
            if seg.ndim != 3 or seg.shape[1:] != (2, 2):
                raise ValueError(f"segments must have shape (s, 2, 2), got {seg.shape}")
        self.leaf_size = check_int("leaf_size", leaf_size, 1, 1 << 20)
        self.max_depth = check_int("max_depth", max_depth, 0, MAX_DEPTH)
        self.points, self.segments = pts, seg
        self.n_points = len(pts)
        items = np.concatenate([np.c_[pts, pts], seg.reshape(-1, 4)]) if len(seg) or len(pts) else np.zeros((0, 4))
        self.items = np.ascontiguousarray(items, np.float64)
        if len(items):
            lo = np.minimum(items[:, :2].min(0), items[:, 2:].min(0))
            hi = np.maximum(items[:, :2].max(0), items[:, 2:].max(0))
            half = 0.5 * float((hi - lo).max()) * (1 + 1e-9) + 1e-12
            self.square = np.array([*(0.5 * (lo + hi)), half])
        else:
            self.square = np.array([0.0, 0.0, 1.0])
        cap = 8 * len(items) + 1024
        while True:
            nodes, refs, depth = _quadtree.build(self.items, self.square, self.leaf_size, self.max_depth, cap)
            if depth >= 0:
                break
            cap *= 4
        self.nodes, self.refs, self.depth = (nodes, refs, int(depth)) if len(items) else (nodes[:0], refs[:0], 0)

    def nearest(self, queries, stats=False):
        """Nearest point (among ``points``) of each query.

        Parameters
        ----------
        queries : (q, 2) float
        stats : bool
            Also return (q, 2) int64 counters: cells visited and distance computations.

        Returns
        -------
        dist : (q,) float64
            ``inf`` when the tree has no points.
        index : (q,) int64
            Point index, ``-1`` when there are none (ties: the smaller index).
        """
        q = as_float_array(queries, "queries", last_dim=2, ndim=2)
        d = np.empty(len(q))
        i = np.empty(len(q), np.int64)
        counters = np.zeros((len(q) if stats else 0, 2), np.int64)
        if self.n_points == 0:
            d[:] = np.inf
            i[:] = -1
        elif len(q):
            if len(self.segments):
                raise ValueError("nearest answers point-only trees; build a QuadTree of the points alone")
            _quadtree.nearest(self.items, self.square, self.nodes, self.refs, np.ascontiguousarray(q), d, i, counters)
        return (d, i, counters) if stats else (d, i)

    def in_box(self, lo, hi):
        """Sorted ids of the items (points, then segments) meeting the closed box ``lo .. hi``."""
        lo = as_float_array(lo, "lo").reshape(-1)
        hi = as_float_array(hi, "hi").reshape(-1)
        if lo.shape != (2,) or hi.shape != (2,):
            raise ValueError("lo and hi must have shape (2,)")
        mark = np.zeros(len(self.items), bool)
        _quadtree.in_box(self.items, self.square, self.nodes, self.refs, lo[0], lo[1], hi[0], hi[1], mark)
        return np.flatnonzero(mark).astype(np.int64)

    def cells(self):
        """(c, 4) boxes ``x0, y0, x1, y1`` of every cell and (c,) their depths, and (c,) item counts
        (``-1`` for interior cells)."""
        boxes, depth, count = [], [], []
        if len(self.nodes):
            stack = [(0, *self.square, 0)]
            while stack:
                node, cx, cy, h, d = stack.pop()
                a, b = int(self.nodes[node, 0]), int(self.nodes[node, 1])
                boxes.append((cx - h, cy - h, cx + h, cy + h))
                depth.append(d)
                count.append(b)
                if b < 0:
                    q = h / 2
                    for c in range(4):
                        stack.append((a + c, cx + (q if c & 1 else -q), cy + (q if c & 2 else -q), q, d + 1))
        return np.array(boxes, float).reshape(-1, 4), np.array(depth, np.int64), np.array(count, np.int64)


def teaching_scene(points=200, segments=24, seed=0):
    """A small 2-D scene in the unit square: clustered points and axis-aligned and oblique "walls".

    Returns
    -------
    points : (points, 2) float64
    segments : (segments, 2, 2) float64
    """
    points = check_int("points", points, 0, 1_000_000)
    segments = check_int("segments", segments, 0, 100_000)
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.15, 0.85, (4, 2))
    pts = centres[rng.integers(0, 4, points)] + rng.normal(scale=0.06, size=(points, 2))
    pts = np.clip(pts, 0.0, 1.0)
    a = rng.uniform(0.05, 0.95, (segments, 2))
    kind = rng.integers(0, 3, segments)
    ang = np.where(kind == 0, 0.0, np.where(kind == 1, np.pi / 2, rng.uniform(0, np.pi, segments)))
    length = rng.uniform(0.1, 0.35, segments)
    b = np.clip(a + np.c_[np.cos(ang), np.sin(ang)] * length[:, None], 0.0, 1.0)
    return pts, np.stack([a, b], 1)

