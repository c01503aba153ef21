"""Bounding-volume hierarchies from the model's own node graph (lecture slides 7-8, the human figure).

A model file already groups its triangles: the nodes of a glTF scene graph (a figure's pelvis, torso,
arms, forearms, hands ...) or the objects and groups of an OBJ file. ``build(scene, "bvh",
hierarchy="model")`` makes those nodes the top levels of the BVH: each model node becomes a row whose
slots are its own triangles (one SAH subtree, Wald 2007, or a leaf) and one slot per child node; a node
with more children than a row has slots gets grouping rows, split by the SAH over the children's boxes.
Below the model's levels the tree is the ordinary binned-SAH BVH of each node's own triangles, so the
result is a plain :class:`~spacetrees.bvh.BVHLayout` that every BVH query walks unchanged.

The scene's node graph is ``scene.hierarchy`` (:class:`spacetrees.scene.Hierarchy`, kept by
:func:`spacetrees.load` for glTF and OBJ files); a scene without one gets the flat hierarchy of its
geometry ids (one node per object under a root). Nodes whose subtree holds no triangle are dropped,
and a node with no triangles of its own and one child is passed through to that child (a row with one
used slot would cost a full row test for nothing).

The lecture's point is the comparison: the model's grouping is what the artist made, not what is
cheapest for rays, so ``benchmarks/model_hierarchy.py`` measures ``n*B + m*I`` (node visits and
triangle tests per ray, and the SAH cost of the tree) of both builds on the same rays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._traverse import MAX_DEPTH, WIDTH


class ModelTree(NamedTuple):
    """Where the model's nodes are in the rows of a ``hierarchy="model"`` BVH (``k`` kept nodes,
    parents before children).

    Attributes
    ----------
    names : list of str
        Node names (the file's, or ``"scene"`` and the geometry names for a scene without a graph).
    node : (k,) int64
        Index of each kept node in ``scene.hierarchy``; for a scene without a graph, the node's geometry
        id. ``-1`` for a root made here (over several roots, or over the geometries).
    parent : (k,) int64
        Kept parent of each node (``-1`` for the root).
    volume : (k,) int64
        Volume id of the node's slot, ``WIDTH r + s`` for slot ``s`` of row ``r`` (``WIDTH = 4``), or
        ``WIDTH R`` (``R`` rows) for the root node: the box there bounds the node's whole subtree.
    row : (k,) int64
        The row holding the node's parts (its own triangles' subtree first, then its children, through
        grouping rows when they do not fit), ``-1`` for a node without children (its slot holds its
        own subtree directly).
    own : (k,) int64
        Triangles of the node itself.
    first, count : (k,) int64
        The node's subtree is ``tris[first:first + count]`` of the layout.
    model_rows : (q,) int64
        Every row made for the model's levels: node rows and grouping rows.
    group_rows : int
        How many of them are grouping rows.
    file_nodes : int
        Nodes in the file's graph (before empty nodes were dropped and one-child nodes passed through).
    """

    names: list
    node: np.ndarray
    parent: np.ndarray
    volume: np.ndarray
    row: np.ndarray
    own: np.ndarray
    first: np.ndarray
    count: np.ndarray
    model_rows: np.ndarray
    group_rows: int
    file_nodes: int


def graph_of(scene):
    """``(names, parent, geom_node, from_file)`` of the scene's model hierarchy: ``scene.hierarchy``
    when it has one, else a root ``"scene"`` with one node per geometry id."""
    h = getattr(scene, "hierarchy", None)
    n_geom = int(scene.geom.max()) + 1 if len(scene.geom) else 1
    if h is not None and len(h.geom_node) >= n_geom:
        return list(h.names), np.asarray(h.parent, np.int64), np.asarray(h.geom_node, np.int64), True
    names = ["scene"] + [str(scene.names[g]) if g < len(scene.names) else f"geometry_{g}" for g in range(n_geom)]
    parent = np.array([-1] + [0] * n_geom, np.int64)
    return names, parent, np.arange(1, n_geom + 1, dtype=np.int64), False


def _box_of(lo, hi, idx):
    return np.concatenate([lo[idx].min(axis=0), hi[idx].max(axis=0)])


def _area(box):
    e = np.maximum(box[..., 3:] - box[..., :3], 0.0)
    return 2.0 * (e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 2] * e[..., 0])


def _split2(boxes, counts):
    """Split items (``(k, 6)`` boxes, ``k >= 2``) in two by the SAH ``A_L N_L + A_R N_R`` over the
    items sorted by box centre on each axis; returns the two index arrays."""
    best, best_split = np.inf, None
    cent = boxes[:, :3] + boxes[:, 3:]
    for axis in range(3):
        o = np.argsort(cent[:, axis], kind="stable")
        b, n = boxes[o], counts[o].astype(np.float64)
        left = np.concatenate([np.minimum.accumulate(b[:, :3]), np.maximum.accumulate(b[:, 3:])], axis=1)
        right = np.concatenate([np.minimum.accumulate(b[::-1, :3]), np.maximum.accumulate(b[::-1, 3:])], axis=1)[::-1]
        nl = np.cumsum(n)
        cost = _area(left[:-1]) * nl[:-1] + _area(right[1:]) * (nl[-1] - nl[:-1])
        i = int(np.argmin(cost))
        if cost[i] < best:
            best, best_split = cost[i], (o[: i + 1], o[i + 1:])
    return best_split


def build(scene, ids, lo, hi, width, sah_subtree):
    """The rows of a BVH whose top levels are the scene's model hierarchy.

    Parameters
    ----------
    scene : Scene
        For ``geom``, ``names`` and ``hierarchy``.
    ids : (m,) int64
        Scene triangle id of each stored (non-degenerate) triangle.
    lo, hi : (m, 3) float64
        Their boxes (from the stored precision, so the slot boxes are exact).
    width : int
        Slots used per row (2 or 4).
    sah_subtree : callable
        ``sah_subtree(lo, hi, depth_left)`` -> ``(bounds, meta, order)`` of the binary SAH build
        (:func:`._build.build_tree` with the structure's options, depth bounded by ``depth_left``).

    Returns
    -------
    boxes : (R, width, 6) float64
    refs : (R, width, 2) int64
        The rows, as :func:`._build.collapse` returns them (row 0 the root, children after parents).
    order : (m,) int64
        Stored triangle of each position in leaf order.
    model : ModelTree
    """
    from . import _build

    names, parent, geom_node, from_file = graph_of(scene)
    k = len(names)
    tri_node = geom_node[scene.geom[ids]]
    own_idx = np.split(np.argsort(tri_node, kind="stable"), np.cumsum(np.bincount(tri_node, minlength=k))[:-1])
    children = [[] for _ in range(k)]
    for i in range(k):
        if parent[i] >= 0:
            children[parent[i]].append(i)
    total = np.array([len(a) for a in own_idx], np.int64)
    for i in range(k - 1, 0, -1):  # parents come before children
        if parent[i] >= 0:
            total[parent[i]] += total[i]
    roots = [i for i in range(k) if parent[i] < 0 and total[i] > 0]

    def through(n):  # pass through nodes with no triangles of their own and one non-empty child
        while True:
            kids = [c for c in children[n] if total[c] > 0]
            if len(own_idx[n]) or len(kids) != 1:
                return n, kids
            n = kids[0]

    chunks_box, chunks_ref = [], []  # rows in blocks: one per model row, one per SAH subtree
    single = {}  # model row -> its (box, ref) arrays, filled in by fill()
    n_rows = [0]
    order = np.empty(len(ids), np.int64)
    cursor = [0]
    kept = {}  # file node -> kept index
    rec = {"names": [], "node": [], "parent": [], "volume": [], "row": [], "own": [], "first": [], "count": []}
    model_rows, groups = [], [0]

    def new_row():
        box = np.empty((1, width, 6))
        box[..., :3] = np.inf
        box[..., 3:] = -np.inf
        ref = np.zeros((1, width, 2), np.int64)
        ref[..., 1] = 1  # an unreachable one-triangle leaf, as the flat build leaves unused slots
        chunks_box.append(box)
        chunks_ref.append(ref)
        r = n_rows[0]
        n_rows[0] += 1
        single[r] = (box[0], ref[0])
        return r

    def own_slot(n, depth):
        S = own_idx[n]
        left = min(MAX_DEPTH - depth - 2, MAX_DEPTH)
        if left < 1:
            raise ValueError(f"hierarchy='model': the model's node graph is too deep for the BVH (more than "
                             f"{MAX_DEPTH - 3} rows above node {names[n]!r})")
        bounds, meta, o = sah_subtree(np.ascontiguousarray(lo[S]), np.ascontiguousarray(hi[S]), left)
        a = cursor[0]
        order[a:a + len(S)] = S[o]
        cursor[0] += len(S)
        if meta[0, 1] > 0:  # one leaf
            return bounds[0], a, len(S)
        boxes, refs = _build.collapse(bounds, meta, width)
        base = n_rows[0]
        used = boxes[..., 0] <= boxes[..., 3]
        refs = refs.copy()
        refs[..., 0] += np.where(used & (refs[..., 1] > 0), a, np.where(used & (refs[..., 1] == 0), base, 0))
        chunks_box.append(boxes)
        chunks_ref.append(refs)
        n_rows[0] += len(boxes)
        return bounds[0], base, 0

    def node_slot(n, par, depth):
        n, kids = through(n)
        me = len(rec["names"])
        kept[n] = me
        file_node = (n if n < k else -1) if from_file else n - 1  # without a graph: the geometry id
        for key, val in (("names", names[n]), ("node", file_node), ("parent", par), ("volume", -1), ("row", -1),
                         ("own", len(own_idx[n])), ("first", cursor[0]), ("count", int(total[n]))):
            rec[key].append(val)
        if not kids:
            return own_slot(n, depth) + (me,)
        r = new_row()
        rec["row"][me] = r
        model_rows.append(r)
        parts = ([("own", n)] if len(own_idx[n]) else []) + [("node", c) for c in kids]
        fill(r, parts, me, depth + 1)
        return sub_box[n], r, 0, me

    def part_box(p):
        kind, n = p
        return own_box[n] if kind == "own" else sub_box[n]

    def fill(r, parts, me, depth):
        if len(parts) <= width:
            grouped = [[p] for p in parts]
        else:
            boxes = np.stack([part_box(p) for p in parts])
            counts = np.array([len(own_idx[n]) if kind == "own" else total[n] for kind, n in parts])
            halves = _split2(boxes, counts)
            grouped = []
            for h in halves:
                if width == 4 and len(h) > 1:
                    for q in _split2(boxes[h], counts[h]):
                        grouped.append([parts[i] for i in h[q]])
                else:
                    grouped.append([parts[i] for i in h])
        for s, g in enumerate(grouped):
            if len(g) == 1 and g[0][0] == "own":
                box, idx, cnt = own_slot(g[0][1], depth)
            elif len(g) == 1:
                box, idx, cnt, child = node_slot(g[0][1], me, depth)
                rec["volume"][child] = WIDTH * r + s
            else:
                idx, cnt = new_row(), 0
                model_rows.append(idx)
                groups[0] += 1
                fill(idx, g, me, depth + 1)
                b = np.stack([part_box(p) for p in g])  # the parts' boxes are exact: so is their union
                box = np.concatenate([b[:, :3].min(axis=0), b[:, 3:].max(axis=0)])
            single[r][0][s] = box
            single[r][1][s] = (idx, cnt)

    sub_box, own_box = {}, {}
    for i in range(k - 1, -1, -1):  # subtree boxes, children first
        if total[i] == 0:
            continue
        if len(own_idx[i]):
            own_box[i] = _box_of(lo, hi, own_idx[i])
        parts = [own_box[i]] if len(own_idx[i]) else []
        parts += [sub_box[c] for c in children[i] if total[c] > 0]
        b = np.stack(parts)
        sub_box[i] = np.concatenate([b[:, :3].min(axis=0), b[:, 3:].max(axis=0)])
    if len(roots) != 1:  # several roots: a virtual one above them (a graph always has one)
        names = names + ["root"]
        parent = np.append(np.where(parent < 0, k, parent), -1)
        children.append(roots)
        own_idx.append(np.zeros(0, np.int64))
        total = np.append(total, total[roots].sum())
        sub_box[k] = np.concatenate([np.min([sub_box[c][:3] for c in roots], axis=0),
                                     np.max([sub_box[c][3:] for c in roots], axis=0)])
        roots = [k]
    box, idx, cnt, top = node_slot(roots[0], -1, 0)
    if cnt > 0:  # the whole scene is one leaf: one row holding it, as the flat build does
        r = new_row()
        single[r][0][0] = box
        single[r][1][0] = (idx, cnt)
    boxes = np.concatenate(chunks_box)
    refs = np.concatenate(chunks_ref)
    rec["volume"][top] = WIDTH * len(boxes)
    model = ModelTree(rec["names"], *(np.array(rec[f], np.int64) for f in
                                      ("node", "parent", "volume", "row", "own", "first", "count")),
                      np.array(model_rows, np.int64), int(groups[0]), k)
    return boxes, refs, order, model


def summary(model, width):
    """The ``info()["model"]`` entry: the model's levels in the tree, in numbers."""
    depth = np.zeros(len(model.names), np.int64)
    for i in range(len(model.names)):
        if model.parent[i] >= 0:
            depth[i] = depth[model.parent[i]] + 1
    return {
        "nodes": len(model.names), "file_nodes": model.file_nodes, "levels": int(depth.max()) + 1 if len(depth) else 0,
        "node_rows": int((model.row >= 0).sum()), "group_rows": model.group_rows,
        "leaf_nodes": int((model.row < 0).sum()), "width": int(width),
    }
