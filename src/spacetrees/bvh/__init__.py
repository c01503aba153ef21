"""``bvh``: bounding volume hierarchy of axis-aligned boxes, binned-SAH or spatial-median built."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..accel import Accelerator, INSIDE_QUERIES, POINT_QUERIES, RAY_QUERIES
from .._config import set_threads
from .._kernels.queries import ANY, CLOSEST
from .._kernels.triangles import has_spheres, triangle_arrays, triangle_boxes, valid_triangles
from .._validate import check_choice, check_cost_split, check_int
from . import (_build, _frustum, _mixed, _model, _points, _refit, _traverse, _traverse_packet, _traverse_simd,
               _traverse_volumes, _volumes)


class BVHLayout(NamedTuple):
    """Flat arrays of a wide BVH (``W`` = 2 or 4 children per node).

    Attributes
    ----------
    root : (6,) float32 or float64
        Box of the whole tree ``lox, loy, loz, hix, hiy, hiz``.
    nodes : (r, 8 W) float32 or float64
        One row per interior node. Columns ``k W + s`` hold plane ``k`` (``lox, loy, loz, hix, hiy,
        hiz``) of the box of child slot ``s`` (structure of arrays; exact in the storage precision:
        extremes of the stored vertices; an unused slot holds an inverted box); columns ``6 W + 2 s``
        and ``6 W + 2 s + 1`` hold the slot's ``(index, count)`` as integers
        of the same item size (read through ``nodes.view(int32 or int64)``): ``count > 0`` is a leaf of
        ``tris[index:index+count]``, ``count == 0`` is the row ``index``. Row 0 is the root.
    tris : (m', 9) float32 or float64
        Non-degenerate triangles in leaf order.
    prim_ids : (m',) int64
        Scene triangle index of each row of ``tris``.
    """

    root: np.ndarray
    nodes: np.ndarray
    tris: np.ndarray
    prim_ids: np.ndarray


class BVH(Accelerator):
    """Binary BVH with ordered stack traversal.

    Options
    -------
    method : {"sah", "median"}
        Binned SAH (Wald 2007), or the spatial median of the centroid bounds on the widest axis.
    max_leaf_size : int
        Largest leaf the SAH may choose to keep (larger nodes are always split while they can be).
    max_depth : int
        Depth bound of the binary build (<= 100); nodes at this depth become leaves.
    width : {2, 4}
        Children per node of the traversed tree (the binary tree is collapsed into it).
    bins : int
        SAH bins per axis.
    traversal_cost, intersection_cost : float
        ``C_t`` and ``C_i`` of the SAH.
    dtype : {"float32", "float64"}
        Storage precision of boxes and triangles (arithmetic is float64 either way).
    volume : {"aabb", "sphere", "obb"} or sequence of them
        Bounding volume the ray queries test per node: the boxes of the rows, or a sphere (Ritter
        1990) or oriented box (Gottschalk, Lin and Manocha 1996) fitted to every slot of the same tree
        (:mod:`spacetrees.bvh._volumes`). Collision and distance queries use the same volumes. A
        sequence gives one kind per level (root first; the last holds below), e.g.
        ``("sphere", "sphere", "aabb")`` (:mod:`spacetrees.bvh._mixed`).
    hierarchy : {"flat", "model"}
        ``"flat"``: the tree is built over the triangles alone. ``"model"``: the model's own node
        graph (``scene.hierarchy``: glTF nodes, OBJ objects; else one node per geometry id) makes the
        top levels, each node's own triangles an SAH subtree (:mod:`spacetrees.bvh._model`);
        ``accel.model`` says where each node is.
    model_volume : {None, "aabb", "sphere", "obb"}
        With ``hierarchy="model"``: the volume of the model's levels (``volume`` is then that of the
        SAH subtrees below them); ``None``: ``volume`` everywhere.
    kernel : {"scalar", "simd"}
        Ray traversal of closest- and any-hit queries (``volume="aabb"`` only): the scalar float64
        walk, or the float32 explicit-SIMD node tests: packets of 8 coherent rays tested together
        (:mod:`spacetrees.bvh._traverse_packet`), the one-ray walk with Embree-style child ordering
        (:mod:`spacetrees.bvh._traverse_simd`) for the others, picked per packet by a coherence test
        (``last_paths`` says which rays took which path); same hits. Count and all-hits use the
        scalar walk.
    """

    NAME = "bvh"
    #: Point queries through :mod:`._points` (closest point, distance, winding number), view-frustum
    #: culling (:mod:`._frustum`) and refitting (:mod:`._refit`).
    CAPABILITIES = RAY_QUERIES | POINT_QUERIES | INSIDE_QUERIES | {"frustum", "refit"}
    point_kernels = _points
    #: 2: rows store the child boxes plane-major (structure of arrays); 1 (slot-major) files are refused.
    LAYOUT_VERSION = 2
    OPTIONS = {
        "method": "sah", "max_leaf_size": 8, "max_depth": 64, "bins": 16, "width": 4,
        "traversal_cost": 1.0, "intersection_cost": 1.0, "dtype": "float32", "volume": "aabb",
        "hierarchy": "flat", "model_volume": None,
        "kernel": "scalar",
    }
    #: Where the model's nodes are (:class:`spacetrees.bvh._model.ModelTree`) for ``hierarchy="model"``.
    model = None
    #: ``(levels, model_kind)`` of a tree mixing volume kinds (:mod:`._mixed`), else ``None``.
    _mix = None
    #: With ``kernel="simd"``: how many rays of the last closest/any-hit query took each path,
    #: ``{"packet": n, "one_ray": n, "scalar": n}`` (:func:`._traverse_packet.query`), else ``None``.
    last_paths = None
    #: Coherence policy of the simd kernel (:data:`._traverse_packet.POLICIES`): ``"auto"`` picks per
    #: packet; ``"off"`` (one-ray walk only) and ``"always"`` (packets everywhere) are for tests and benches.
    packet_policy = "auto"
    Layout = BVHLayout
    kernels = _traverse

    def _build(self, scene, o):
        use_sah, leaf, ct, ci = check_cost_split(o, 1 << 16)
        depth = check_int("max_depth", o["max_depth"], 1, _traverse.MAX_DEPTH)
        width = check_choice("width", o["width"], (2, 4))
        bins = check_int("bins", o["bins"], 2, 256)
        hierarchy = check_choice("hierarchy", o["hierarchy"], ("flat", "model"))
        tris, ids = valid_triangles(scene, self.dtype)
        lo, hi = triangle_boxes(tris)
        self.model = None
        if hierarchy == "model" and scene.n_spheres:
            raise ValueError("hierarchy='model' does not take spheres: use hierarchy='flat' for a scene with spheres")
        if hierarchy == "model" and len(tris):
            boxes, refs, order, self.model = _model.build(
                scene, ids, lo, hi, width,
                lambda a, b, left: _build.build_tree(a, b, leaf, min(depth, left), bins, use_sah, ct, ci)[:3])
            self.binary_depth = None  # no binary tree above the model's levels
            self._sah = None
            bounds = np.concatenate([lo.min(axis=0), hi.max(axis=0)])[None]
        else:
            bounds, meta, order, deepest = _build.build_tree(lo, hi, leaf, depth, bins, use_sah, ct, ci)
            self.binary_depth = int(deepest)
            self._sah = float(_build.sah_cost(bounds, meta, ct, ci))
            boxes, refs = _build.collapse(bounds, meta, width)
        W = _traverse.WIDTH  # rows always have WIDTH slots; a binary tree leaves two of them empty
        full_boxes = np.empty((len(boxes), W, 6))
        full_boxes[..., :3] = np.inf
        full_boxes[..., 3:] = -np.inf
        full_boxes[:, :width] = boxes
        full_refs = np.zeros((len(refs), W, 2), np.int64)
        full_refs[..., 1] = 1
        full_refs[:, :width] = refs
        nodes = np.empty((len(boxes), 8 * W), self.dtype)
        ints = nodes.view(_int_type(self.dtype))
        nodes[:, : 6 * W] = full_boxes.transpose(0, 2, 1).reshape(len(boxes), 6 * W)  # SoA: plane-major
        ints[:, 6 * W:] = full_refs.reshape(len(refs), 2 * W)
        root = bounds[0] if len(bounds) else np.array([np.inf] * 3 + [-np.inf] * 3)
        self.layout = BVHLayout(
            np.ascontiguousarray(root.astype(self.dtype)), nodes,
            np.ascontiguousarray(tris[order]), np.ascontiguousarray(ids[order]),
        )
        self.depth = _row_depth(nodes)
        self._set_volume()

    def _drop_collision_buffers(self):
        """Forget the collision queries' buffers (:mod:`spacetrees.collide`), made for the old layout:
        their thin path trusts a tree's cached buffer without comparing layouts."""
        for stale in ("_collide_pack", "_stored_faces"):
            self.__dict__.pop(stale, None)

    def _set_volume(self):
        """Check the ``volume`` option; fit sphere or OBB volumes over the tree (boxes: on first use)."""
        self.options.setdefault("kernel", "scalar")
        check_choice("kernel", self.options["kernel"], ("scalar", "simd"))
        self._simd = None
        self._volumes = None
        self._drop_collision_buffers()
        self._mix = _mixed.parse(self.options["volume"], self.options.get("model_volume"),
                                 self.options.get("hierarchy", "flat"))
        if self._mix is not None:  # volume kinds per level (and on the model's levels)
            if has_spheres(self.layout.tris):
                raise ValueError("mixed volumes are not fitted to spheres: use volume='aabb' for a scene with spheres")
            self._set_mixed()
            return
        volume = check_choice("volume", self.options["volume"], tuple(_volumes.KINDS))
        if volume != "aabb" and has_spheres(self.layout.tris):
            raise ValueError(f"volume={volume!r} is not fitted to spheres: use volume='aabb' for a scene with spheres")
        if volume != "aabb":
            self.kernels = _traverse_volumes
            self.volumes  # fit now: part of the build
        else:
            self.kernels = _traverse

    def _set_mixed(self):
        levels, model_kind = self._mix
        if model_kind is not None and self.model is None:
            raise ValueError("model_volume needs the model's node graph, which saved files do not keep: rebuild "
                             "with hierarchy='model'")
        L = self.layout
        W = L.nodes.shape[1] // 8
        refs = L.nodes.view(_int_type(L.nodes.dtype))[:, 6 * W:].reshape(-1, W, 2).astype(np.int64)
        used = np.all(np.isfinite(_slot_boxes(L.nodes)), axis=-1)
        rows = () if self.model is None else self.model.model_rows
        self._vkinds = _mixed.kinds(refs, used, levels, model_kind, rows)
        self.kernels = _traverse_volumes
        self._volumes = _mixed.fit(L.root, L.nodes, L.nodes.view(_int_type(L.nodes.dtype)), L.tris, self._vkinds)
        self._ray_refs = _mixed.ray_refs(self._volumes, self._vkinds)

    @property
    def volumes(self):
        """The per-slot volumes of the tree (:class:`spacetrees.bvh._volumes.VolumeLayout`), fitted on
        first use for ``volume="aabb"`` (collision queries use them)."""
        if self._volumes is None:
            L = self.layout
            self._volumes = _volumes.fit_volumes(L.root, L.nodes, L.nodes.view(_int_type(L.nodes.dtype)), L.tris,
                                                 self.options["volume"])
        return self._volumes

    def fit(self, per_level=64):
        """The lecture's fit measure of the tree's volumes: object volume (convex hull of the vertices
        under a node) over bounding-volume volume, per level (see :func:`._volumes.fit_report`)."""
        if self._mix is not None:
            return _volumes.fit_report(self.layout.tris, self.volumes, self.options["volume"], per_level,
                                       kinds=self._vkinds)
        return _volumes.fit_report(self.layout.tris, self.volumes, self.options["volume"], per_level)

    def _kernel_args(self):
        L = self.layout
        if self._mix is not None:
            V = self.volumes
            return (L.root, L.tris, L.prim_ids, _volumes.MIXED, self._ray_refs, V.spheres, V.obbs)
        if self.options["volume"] != "aabb":
            V = self.volumes
            return (L.root, L.tris, L.prim_ids, _volumes.KINDS[self.options["volume"]], V.vrefs, V.spheres, V.obbs)
        return (L.root, L.nodes, L.nodes.view(_int_type(L.nodes.dtype)), L.tris, L.prim_ids)

    def _run(self, mode, threads, *args):
        """As :meth:`Accelerator._run`; with ``kernel="simd"`` (and boxes), closest and any hit go to
        :func:`._traverse_packet.query` with the float32 rows (made on first use, again after a refit),
        which records the paths taken in :attr:`last_paths`."""
        if self.options.get("kernel") != "simd" or self.kernels is not _traverse or mode not in (CLOSEST, ANY):
            return super()._run(mode, threads, *args)
        L = self.layout
        if self._simd is None or self._simd[0] is not L.nodes:
            self._simd = (L.nodes, _traverse_simd.simd_rows(L.nodes), has_spheres(L.tris))
        root, nodes, refs, tris, prim_ids = self._kernel_args()
        previous = set_threads(threads)
        try:
            self.last_paths = _traverse_packet.query(root, nodes, refs, self._simd[1], tris, prim_ids, *args[:4], mode,
                                                     *args[4:], which=self.packet_policy, spheres=self._simd[2])
        finally:
            if threads is not None:
                set_threads(previous)

    def _frustum_cull(self, planes, tol, exact, mark, counters):
        _frustum.cull(*self._kernel_args(), planes, tol, exact, mark, counters)

    def _restore(self):
        L = self.layout
        ok = L.root.shape == (6,) and L.nodes.ndim == 2 and L.nodes.shape[1] == 8 * _traverse.WIDTH
        ok = ok and L.nodes.dtype == L.root.dtype == L.tris.dtype and L.nodes.flags.c_contiguous
        ok = ok and L.tris.ndim == 2 and L.tris.shape[1] == 9 and L.prim_ids.shape == (len(L.tris),)
        if ok and len(L.nodes):
            W = L.nodes.shape[1] // 8
            refs = L.nodes.view(_int_type(L.nodes.dtype))[:, 6 * W:].reshape(-1, W, 2).astype(np.int64)
            leaf = refs[..., 1] > 0
            rows = np.arange(len(L.nodes))[:, None].repeat(W, 1)
            idx, cnt = refs[..., 0], refs[..., 1]
            ok = bool(np.all(cnt >= 0) and np.all(idx >= 0) and np.all(idx[leaf] + cnt[leaf] <= max(len(L.tris), 1)))
            ok = ok and bool(np.all(idx[~leaf] < len(L.nodes)) and np.all(idx[~leaf] > rows[~leaf]))
            ok = ok and bool(np.all((L.prim_ids >= 0) & (L.prim_ids < self.scene.n_prims)))
        if not ok:
            raise ValueError("corrupt bvh structure: node arrays are inconsistent")
        self.depth = _row_depth(L.nodes)
        self.binary_depth = None
        self._sah = None
        self.options.setdefault("volume", "aabb")
        self.options.setdefault("hierarchy", "flat")
        self.options.setdefault("model_volume", None)
        self.model = None
        self._set_volume()

    def _info(self):
        L = self.layout
        W = L.nodes.shape[1] // 8 if L.nodes.ndim == 2 and L.nodes.shape[1] else 0
        refs = L.nodes.view(_int_type(L.nodes.dtype))[:, 6 * W:].reshape(-1, W, 2) if W else np.zeros((0, 1, 2))
        real = np.all(np.isfinite(_slot_boxes(L.nodes)), axis=-1) if W else np.zeros((0, 1), bool)
        leaves = real & (refs[..., 1] > 0)
        return {
            "width": int(self.options["width"]),
            "depth": self.depth,
            "binary_depth": self.binary_depth,
            "nodes": int(len(L.nodes)),
            "leaves": int(leaves.sum()),
            "mean_leaf_size": float(refs[..., 1][leaves].mean()) if leaves.any() else 0.0,
            "sah_cost": self._sah,
            "sah_cost_wide": _wide_sah(L.root, L.nodes, refs, real, float(self.options["traversal_cost"]),
                                       float(self.options["intersection_cost"])),
            "volume": self.options["volume"],
            "fit": self._fit_or_none(),
            "hierarchy": self.options["hierarchy"],
            **({"model": _model.summary(self.model, self.options["width"])} if self.model is not None else {}),
        }

    # ------------------------------------------------------------------ refit (dynamic scenes)
    def _tree_cost(self):
        """SAH cost of the tree as traversed (:func:`_refit.wide_cost`), from the stored boxes."""
        L = self.layout
        return float(_refit.wide_cost(L.root, L.nodes, L.nodes.view(_int_type(L.nodes.dtype)),
                                      float(self.options["traversal_cost"]), float(self.options["intersection_cost"])))

    def _refit(self, scene):
        """Refit the boxes to ``scene`` (same faces, moved vertices) in place, bottom-up (see
        :mod:`._refit`). Returns ``(done, reason)``; ``done`` is False (the caller rebuilds) when the
        tree cannot be refitted: a bounding volume other than boxes, or a triangle left out of the
        tree as degenerate that is no longer degenerate."""
        if self.options.get("volume", "aabb") != "aabb":
            return False, f"a bvh of {self.options['volume']} volumes is not refitted"
        if scene.n_spheres:
            return False, "a bvh over spheres is not refitted"
        tris, valid = triangle_arrays(scene, self.dtype)
        L = self.layout
        if len(L.prim_ids) < len(valid):  # some triangles were left out as degenerate
            kept = np.zeros(len(valid), bool)
            kept[L.prim_ids] = True
            if np.any(valid & ~kept):
                return False, "a triangle that was degenerate at build time is not any more"
        moved = np.ascontiguousarray(tris[L.prim_ids])
        nodes = L.nodes.copy()  # queries running in other threads keep the old arrays
        root = L.root.copy()
        _refit.refit(root, nodes, nodes.view(_int_type(nodes.dtype)), moved)
        self.layout = BVHLayout(root, nodes, moved, L.prim_ids)
        self._drop_collision_buffers()
        self._sah = None  # the binary tree's cost is not kept up to date; the wide cost is
        self._volumes = None  # volumes fitted to the old vertices (collision, fit()) are refitted on demand
        return True, "refitted"

    def _fit_or_none(self):
        if has_spheres(self.layout.tris):  # the fitted volumes (and their fit measure) are for triangles
            return None
        try:
            return self.fit()
        except ImportError:  # the hull volumes need scipy (an optional dependency)
            return None


def _area(box):
    e = np.maximum(box[..., 3:] - box[..., :3], 0)
    return 2 * (e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 2] * e[..., 0])


def _wide_sah(root, nodes, refs, real, ct, ci):
    """SAH cost of the tree as traversed: each row costs ``W * C_t`` box tests weighted by the
    probability of reaching it (its box area over the root's), each leaf ``C_i * count``."""
    if len(nodes) == 0:
        return 0.0
    W = nodes.shape[1] // 8
    boxes = _slot_boxes(nodes).astype(np.float64)
    a_root = max(float(_area(root.astype(np.float64))), 1e-300)
    area = np.where(real, _area(np.where(real[..., None], boxes, 0)), 0.0)
    leaf = real & (refs[..., 1] > 0)
    row_area = np.zeros(len(nodes))
    row_area[0] = a_root
    inner = real & (refs[..., 1] == 0)
    row_area[refs[..., 0][inner]] = area[inner]
    return float((row_area.sum() * W * ct + (area[leaf] * refs[..., 1][leaf]).sum() * ci) / a_root)


def _slot_boxes(nodes):
    """``(r, W, 6)`` view of the child boxes stored plane-major in the rows."""
    W = nodes.shape[1] // 8
    return nodes[:, : 6 * W].reshape(-1, 6, W).transpose(0, 2, 1)


def _int_type(dtype):
    return np.int32 if np.dtype(dtype).itemsize == 4 else np.int64


def _row_depth(nodes):
    """Depth of the row tree (root row = 0; leaves below the deepest row count one more): level by level
    from the root (one vectorised step per level, not a Python loop over the rows)."""
    if len(nodes) == 0:
        return 0
    W = nodes.shape[1] // 8
    refs = nodes.view(_int_type(nodes.dtype))[:, 6 * W:].reshape(-1, W, 2)
    frontier = np.zeros(1, np.int64)
    depth = 0
    while True:
        kids = refs[frontier]
        frontier = kids[..., 0][kids[..., 1] == 0].astype(np.int64)  # the rows below (unused slots count 1)
        if frontier.size == 0:
            return depth + 1
        depth += 1
