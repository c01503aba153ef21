"""Instances: a two-level structure over several meshes, each placed by a 4x4 transform.

Each object keeps its own BVH, built once in its own (object) space; the top level is a BVH over the
instances' world-space boxes. Moving an object (:meth:`Instances.set_transform`) changes its matrix
and rebuilds only the top level, over as many boxes as there are instances; the objects' trees are
untouched. A ray is carried into an object's space by the inverse transform (the parameter ``t`` is
the same in both spaces), where the object's own watertight walk answers it. This is the two-level
scheme of Wald, Benthin and Slusallek, "Distributed Interactive Ray Tracing of Dynamic Scenes", IEEE
PVG 2003 (and Embree's and OptiX's instancing): one object may be placed many times at the cost of
one tree.

Examples
--------
>>> import numpy as np
>>> import spacetrees as st
>>> from spacetrees.instances import Instances
>>> room = st.demo_scene("cornell")
>>> shifted = np.eye(4); shifted[0, 3] = 10.0
>>> scene = Instances([(room, None), (room, shifted)])
>>> hits = scene.intersect([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]], [0.0, 0.0, -1.0])
>>> hits.instance.tolist(), hits.t.round(6).tolist()
([0, 1], [1.0, 1.0])
>>> scene.set_transform(1, np.eye(4))     # both rooms now overlap
>>> int(scene.count([0.3, 0.1, -2.0], [0.0, 0.0, 1.0]))   # floor and ceiling of each
4
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numba
import numpy as np

from .._kernels.queries import ANY, CLOSEST, COUNT, FILL
from .._kernels.rays import prepare_rays
from .._kernels.triangles import prim_blocks, triangle_arrays
from .._validate import as_float_array, check_int
from ..accel import Accelerator, _as_scene, build, check_prims
from ..bvh import BVH
from ..bvh import _build as _bvh_build
from ..scene import Scene
from . import _traverse


class InstanceHits(NamedTuple):
    """Closest hits of a batch of rays of shape ``(...)`` over instances.

    Attributes
    ----------
    t : (...) float64
        Hit distance along the (world-space) direction, ``inf`` on a miss.
    prim : (...) int64
        Triangle index in the flattened scene (:meth:`Instances.flatten`), ``-1`` on a miss.
    u, v : (...) float64
        Barycentrics of the hit (affine maps keep them), 0 on a miss.
    geom : (...) int32
        Geometry id in the flattened scene (instance ``k``'s geometries are numbered after those of
        instances ``0..k-1``), ``-1`` on a miss.
    normal : (..., 3) float64
        Unit world-space geometric normal of the triangle hit (0 on a miss).
    instance : (...) int64
        Instance hit, ``-1`` on a miss.
    object_prim : (...) int64
        Triangle index in the instance's own object (scene), ``-1`` on a miss.
    """

    t: np.ndarray
    prim: np.ndarray
    u: np.ndarray
    v: np.ndarray
    geom: np.ndarray
    normal: np.ndarray
    instance: np.ndarray
    object_prim: np.ndarray

    @property
    def hit(self):
        """(...) bool: where a ray hit something."""
        return self.prim >= 0


class InstanceAllHits(NamedTuple):
    """Every hit of a batch of rays, flat, sorted by ray, then ``t``, then ``prim``.

    Attributes
    ----------
    ray : (k,) int64
        Flat index of the ray.
    prim : (k,) int64
        Triangle index in the flattened scene.
    t : (k,) float64
    instance : (k,) int64
    object_prim : (k,) int64
        Triangle index in the instance's object.
    """

    ray: np.ndarray
    prim: np.ndarray
    t: np.ndarray
    instance: np.ndarray
    object_prim: np.ndarray


class InstancesLayout(NamedTuple):
    """Flat arrays of the two-level structure (all float64 / int64).

    Attributes
    ----------
    top_root : (6,) float64
        World box of every instance.
    top_nodes : (r, 32) float64
        Top-level rows in the BVH's row layout (:class:`spacetrees.bvh.BVHLayout`, 4 slots); a leaf
        slot ``(index, count)`` lists instances ``top_ids[index:index+count]``.
    top_ids : (i',) int64
        Instance ids in top-level leaf order (instances of empty objects are left out).
    inst_obj : (i,) int64
        Object of each instance.
    inv : (i, 3, 4) float64
        Top three rows of each instance's inverse transform (world to object space).
    prim_base : (i + 1,) int64
        First flattened-scene triangle id of each instance (and the total).
    obj_rows, obj_tris : (b + 1,) int64
        Each object's rows of ``nodes`` and triangles of ``tris`` are ``[obj_rows[b], obj_rows[b+1])``
        and ``[obj_tris[b], obj_tris[b+1])``.
    obj_roots : (b, 6) float64
        Each object's box, in object space.
    obj_scale : (b,) float64
        Largest absolute coordinate of each object's box (the rays' rounding slack).
    nodes : (R, 32) float64
        The objects' BVH rows, concatenated (references relative to the object).
    tris : (M, 9) float64
        The objects' stored triangles, concatenated.
    prim_ids : (M,) int64
        Triangle index within its object of each row of ``tris``.
    """

    top_root: np.ndarray
    top_nodes: np.ndarray
    top_ids: np.ndarray
    inst_obj: np.ndarray
    inv: np.ndarray
    prim_base: np.ndarray
    obj_rows: np.ndarray
    obj_tris: np.ndarray
    obj_roots: np.ndarray
    obj_scale: np.ndarray
    nodes: np.ndarray
    tris: np.ndarray
    prim_ids: np.ndarray


#: Queries :class:`Instances` answers (those of :data:`spacetrees.RAY_QUERIES`, and ``blocks``).
CAPABILITIES = frozenset({"intersect", "occluded", "count", "intersect_all", "blocks"})


def check_transform(value, name="transform"):
    """A 4x4 affine transform as float64: finite, last row ``0 0 0 1``, invertible.

    ``None`` is the identity. Raises ``ValueError``/``TypeError`` naming ``name``.
    """
    if value is None:
        return np.eye(4)
    m = as_float_array(value, name)
    if m.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got {m.shape}")
    if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"{name} must be affine: its last row must be [0, 0, 0, 1], got {m[3].tolist()}")
    a = m[:3, :3]
    det = float(np.linalg.det(a))
    size = float(np.abs(a).max())
    if not abs(det) > 1e-12 * size**3:
        raise ValueError(f"{name} must be invertible (its 3x3 part has determinant {det:g})")
    return m


def _float64_rows(layout):
    """A BVH's rows with float64 boxes and int64 references (exact for float32 trees)."""
    W = layout.nodes.shape[1] // 8
    ints = np.int32 if layout.nodes.dtype.itemsize == 4 else np.int64
    rows = np.empty((len(layout.nodes), 8 * W))
    rows[:, : 6 * W] = layout.nodes[:, : 6 * W]
    rows.view(np.int64)[:, 6 * W:] = layout.nodes.view(ints)[:, 6 * W:]
    return rows


class Instances:
    """Several meshes, each placed by a 4x4 affine transform, answering every ray query of
    :class:`~spacetrees.Accelerator` (closest hit, any hit, counts, all hits).

    Parameters
    ----------
    objects : sequence of (object, transform)
        ``object`` is a :class:`~spacetrees.Scene` (or anything :func:`spacetrees.build` takes: a
        trimesh mesh, a path), or a built ``bvh`` accelerator, used as it is (any other structure's
        scene is built into a BVH, since instances walk BVHs). The same object given several times is
        stored once. ``transform`` is a (4, 4) affine matrix from object to world space (rotation,
        scale, shear, translation; ``None`` for the identity).
    **options
        Options of the BVHs built for objects given as scenes (see :class:`spacetrees.bvh.BVH`).

    Attributes
    ----------
    objects : list of BVH
        The distinct objects' trees.
    update_seconds : float
        Time of the last top-level (re)build (at construction or :meth:`set_transform`).
    build_seconds : float
        Time to build everything at construction.

    Raises
    ------
    ValueError, TypeError
        A transform that is not a finite, invertible affine 4x4 matrix (naming ``transforms[i]``),
        or an object that is not a scene or accelerator.
    """

    NAME = "instances"
    CAPABILITIES = CAPABILITIES

    def __init__(self, objects, **options):
        t0 = time.perf_counter()
        items = list(objects)
        accels, ids, inst_obj, mats = [], {}, [], []
        for i, item in enumerate(items):
            try:
                obj, transform = item
            except (TypeError, ValueError):
                raise TypeError(f"objects[{i}] must be an (object, transform) pair") from None
            key = id(obj)
            if key not in ids:
                ids[key] = len(accels)
                accels.append(_as_bvh(obj, options))
            inst_obj.append(ids[key])
            mats.append(check_transform(transform, f"transforms[{i}]"))
        self.objects = accels
        self._scene_tris = [None] * len(accels)
        self._keep = [item[0] for item in items]  # the ids above stay valid while the objects live
        self._matrices = np.array(mats).reshape(-1, 4, 4)
        self._inst_obj = np.array(inst_obj, np.int64)
        n_tris = np.array([a.scene.n_triangles for a in accels], np.int64)
        self._prim_base = np.concatenate([[0], np.cumsum(n_tris[self._inst_obj])]).astype(np.int64)
        n_geom = np.array([len(a.scene.names) for a in accels], np.int64)
        self._geom_base = np.concatenate([[0], np.cumsum(n_geom[self._inst_obj])]).astype(np.int64)
        self._bottom = self._concatenate(accels)
        self._inv = np.array([np.linalg.inv(m)[:3] for m in self._matrices]).reshape(-1, 3, 4)
        self._boxes = np.array([self._world_box(i) for i in range(len(mats))]).reshape(-1, 6)
        self._flat = None
        self._build_top()
        self.build_seconds = time.perf_counter() - t0

    # ------------------------------------------------------------------ construction
    @staticmethod
    def _concatenate(accels):
        rows = [_float64_rows(a.layout) for a in accels]
        obj_rows = np.concatenate([[0], np.cumsum([len(r) for r in rows])]).astype(np.int64)
        obj_tris = np.concatenate([[0], np.cumsum([len(a.layout.tris) for a in accels])]).astype(np.int64)
        roots = np.array([a.layout.root.astype(np.float64) for a in accels]).reshape(-1, 6)
        finite = np.where(np.isfinite(roots), np.abs(roots), 0.0)
        return dict(
            obj_rows=obj_rows, obj_tris=obj_tris, obj_roots=np.ascontiguousarray(roots),
            obj_scale=finite.max(axis=1) if len(roots) else np.zeros(0),
            nodes=np.ascontiguousarray(np.concatenate(rows) if rows else np.zeros((0, 32))),
            tris=np.ascontiguousarray(np.concatenate([a.layout.tris.astype(np.float64) for a in accels])
                                      if accels else np.zeros((0, 9))),
            prim_ids=np.concatenate([a.layout.prim_ids for a in accels]).astype(np.int64)
            if accels else np.zeros(0, np.int64),
        )

    def _world_box(self, i):
        """World box of instance ``i``: its object's box corners transformed, widened by a few ulps
        of their magnitude so that the box holds the object's triangles whatever the rounding."""
        root = self._bottom["obj_roots"][self._inst_obj[i]]
        if not np.all(root[:3] <= root[3:]):
            return np.array([np.inf] * 3 + [-np.inf] * 3)
        corners = np.array([[root[3 * a], root[1 + 3 * b], root[2 + 3 * c]]
                            for a in (0, 1) for b in (0, 1) for c in (0, 1)])
        m = self._matrices[i]
        world = corners @ m[:3, :3].T + m[:3, 3]
        lo, hi = world.min(axis=0), world.max(axis=0)
        pad = 1e-12 * (np.abs(world).max() + np.abs(m).max() * np.abs(corners).max())
        return np.concatenate([lo - pad, hi + pad])

    def _build_top(self):
        t0 = time.perf_counter()
        active = np.flatnonzero(np.all(self._boxes[:, :3] <= self._boxes[:, 3:], axis=1))
        lo = np.ascontiguousarray(self._boxes[active, :3])
        hi = np.ascontiguousarray(self._boxes[active, 3:])
        bounds, meta, order = _bvh_build.build_tree(lo, hi, 1, 64, 16, True, 1.0, 1.0)[:3]
        boxes, refs = _bvh_build.collapse(bounds, meta, 4)
        W = 4
        nodes = np.empty((len(boxes), 8 * W))
        nodes[:, : 6 * W] = boxes.transpose(0, 2, 1).reshape(len(boxes), 6 * W)
        nodes.view(np.int64)[:, 6 * W:] = refs.reshape(len(refs), 2 * W)
        root = np.concatenate([lo.min(axis=0), hi.max(axis=0)]) if len(active) else np.array([np.inf] * 3 + [-np.inf] * 3)
        self._top = (np.ascontiguousarray(root), nodes, np.ascontiguousarray(active[order].astype(np.int64)))
        self.update_seconds = time.perf_counter() - t0

    # ------------------------------------------------------------------ moving objects
    def set_transform(self, i, transform):
        """Place instance ``i`` by ``transform`` ((4, 4) affine, ``None`` = identity); rebuilds only
        the top level (the time is in :attr:`update_seconds`).

        Raises
        ------
        IndexError
            For an instance that does not exist.
        ValueError
            For a transform that is not a finite, invertible affine matrix.
        """
        t0 = time.perf_counter()
        n = len(self._matrices)
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not -n <= i < n:
            raise IndexError(f"instance index {i!r} out of range for {n} instances")
        i = int(i) % n
        m = check_transform(transform, "transform")
        self._matrices[i] = m
        self._inv[i] = np.linalg.inv(m)[:3]
        self._boxes[i] = self._world_box(i)
        self._flat = None
        self._build_top()
        self.update_seconds = time.perf_counter() - t0

    @property
    def transforms(self):
        """(i, 4, 4) float64: a copy of every instance's transform."""
        return self._matrices.copy()

    def __len__(self):
        return len(self._matrices)

    @property
    def layout(self):
        """The structure's arrays (:class:`InstancesLayout`)."""
        b = self._bottom
        return InstancesLayout(self._top[0], self._top[1], self._top[2], self._inst_obj, self._inv,
                               self._prim_base, b["obj_rows"], b["obj_tris"], b["obj_roots"], b["obj_scale"],
                               b["nodes"], b["tris"], b["prim_ids"])

    def flatten(self):
        """Every instance's triangles in world space as one :class:`~spacetrees.Scene` (instance 0's
        triangles first), the scene whose triangle ids :attr:`InstanceHits.prim` reports; geometry
        ``k`` of instance ``i`` is named ``"i:name"``. Vertices are those the objects store (rounded
        to their ``dtype``), transformed in float64: a brute-force oracle over this scene answers
        what the instances answer, up to the rounding of the transform."""
        if self._flat is None:
            verts, faces, geom, names, offset = [], [], [], [], 0
            for i, b in enumerate(self._inst_obj):
                s = self.objects[b].scene
                m = self._matrices[i]
                stored = s.vertices.astype(self.objects[b].dtype).astype(np.float64)  # as the object stores them
                verts.append(stored @ m[:3, :3].T + m[:3, 3])
                faces.append(s.faces + offset)
                geom.append(s.geom + self._geom_base[i])
                names += [f"{i}:{name}" for name in s.names]
                offset += len(s.vertices)
            if verts:
                self._flat = Scene(np.concatenate(verts), np.concatenate(faces), np.concatenate(geom), names)
            else:
                self._flat = Scene(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
        return self._flat

    @property
    def scene(self):
        """The flattened scene (:meth:`flatten`), so that :func:`spacetrees.render` can draw instances."""
        return self.flatten()

    def supports(self, capability):
        return capability in self.CAPABILITIES

    def info(self):
        """Sizes and timings."""
        b = self._bottom
        return {
            "structure": self.NAME, "instances": len(self), "objects": len(self.objects),
            "triangles": int(self._prim_base[-1]), "stored_triangles": int(len(b["tris"])),
            "top_rows": int(len(self._top[1])), "object_rows": int(len(b["nodes"])),
            "build_seconds": self.build_seconds, "update_seconds": self.update_seconds,
            "nbytes": int(sum(a.nbytes for a in self.layout)),
        }

    def __repr__(self):
        return f"<spacetrees instances: {len(self)} of {len(self.objects)} objects, {int(self._prim_base[-1])} triangles>"

    # ------------------------------------------------------------------ queries
    def intersect(self, origins, directions, tmin=0.0, tmax=np.inf, *, stats=False, threads=None):
        """Closest hit of each ray (parameters of :meth:`spacetrees.Accelerator.intersect`).

        Returns
        -------
        InstanceHits, or (InstanceHits, RayStats) when ``stats``.
        """
        t, prim, u, v, counters, shape = self._query(CLOSEST, origins, directions, tmin, tmax, stats, threads)
        hits = self._package(t, prim, u, v, shape)
        return (hits, Accelerator._stats(counters, shape)) if stats else hits

    def occluded(self, origins, directions, tmin=0.0, tmax=np.inf, *, stats=False, threads=None):
        """Any-hit query: a (...) bool array, True where some triangle lies in ``[tmin, tmax]``."""
        _, prim, _, _, counters, shape = self._query(ANY, origins, directions, tmin, tmax, stats, threads)
        result = (prim >= 0).reshape(shape)
        return (result, Accelerator._stats(counters, shape)) if stats else result

    def occluder(self, origins, directions, tmin=0.0, tmax=np.inf, *, threads=None):
        """Flattened-scene id of *a* triangle blocking each ray (not the nearest), -1 if none."""
        _, prim, _, _, _, shape = self._query(ANY, origins, directions, tmin, tmax, False, threads)
        return prim.reshape(shape)

    def count(self, origins, directions, tmin=0.0, tmax=np.inf, *, stats=False, threads=None):
        """Number of distinct (flattened-scene) triangles each ray meets: a (...) int64 array."""
        _, out, _, _, counters, shape = self._query(COUNT, origins, directions, tmin, tmax, stats, threads)
        result = out.reshape(shape)
        return (result, Accelerator._stats(counters, shape)) if stats else result

    def intersect_all(self, origins, directions, tmin=0.0, tmax=np.inf, *, stats=False, threads=None):
        """Every hit of every ray as :class:`InstanceAllHits` (flat, sorted by ray, t, prim)."""
        every = Accelerator.intersect_all(self, origins, directions, tmin, tmax, stats=stats, threads=threads)
        every, counters = every if stats else (every, None)
        result = InstanceAllHits(every.ray, every.prim, every.t, *self._split(every.prim))
        return (result, counters) if stats else result

    def blocks(self, origins, directions, prims, tmin=0.0, tmax=np.inf, *, threads=None):
        """Whether one given (flattened-scene) triangle per ray meets the ray, tested in its object's
        space exactly as the walk tests it: the shadow cache of :func:`spacetrees.render`.

        Parameters are those of :meth:`spacetrees.Accelerator.blocks`; returns a (...) bool array.
        """
        O, D, TMIN, TMAX, shape = prepare_rays(origins, directions, tmin, tmax)
        p = check_prims(prims, shape, int(self._prim_base[-1]))
        inst, local = self._split(p)
        out = np.zeros(len(O), bool)
        if threads is not None:
            check_int("threads", threads, 1)
        for k in np.unique(inst[inst >= 0]):
            sel = np.flatnonzero(inst == k)
            b = self._inst_obj[k]
            if self._scene_tris[b] is None:  # the object's triangles in scene order, as it stores them
                self._scene_tris[b] = triangle_arrays(self.objects[b].scene, self.objects[b].dtype)[0]
            m = self._inv[k]
            o, d = O[sel], D[sel]
            o1 = np.empty((len(sel), 3))
            d1 = np.empty((len(sel), 3))
            for a in range(3):  # the kernel's arithmetic, in its order
                o1[:, a] = m[a, 0] * o[:, 0] + m[a, 1] * o[:, 1] + m[a, 2] * o[:, 2] + m[a, 3]
                d1[:, a] = m[a, 0] * d[:, 0] + m[a, 1] * d[:, 1] + m[a, 2] * d[:, 2]
            res = np.zeros(len(sel), bool)
            prim_blocks(self._scene_tris[b], local[sel], o1, d1, TMIN[sel], TMAX[sel], res)
            out[sel] = res
        return out.reshape(shape)

    # ------------------------------------------------------------------ helpers
    #: The base class's set-up of per-ray queries (it calls :meth:`_run`).
    _query = Accelerator._query

    def _run(self, mode, threads, O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v, offsets, counters):
        """Call the kernel on ``threads`` slices of the rays at once (it releases the GIL)."""
        if threads is not None:
            check_int("threads", threads, 1)
        workers = threads or numba.get_num_threads()
        n = len(O)
        workers = max(1, min(workers, n // 256))
        L = self.layout
        front = (L.top_root, L.top_nodes, L.top_nodes.view(np.int64), L.top_ids, L.inst_obj, L.inv,
                 L.prim_base, L.obj_rows, L.obj_tris, L.obj_roots, L.obj_scale,
                 L.nodes, L.nodes.view(np.int64), L.tris, L.prim_ids)

        def part(a, b):
            def rows(x):
                return x[a:b] if len(x) else x
            _traverse.query(*front, O[a:b], D[a:b], TMIN[a:b], TMAX[a:b], mode, out_t if mode == FILL else rows(out_t),
                            out_prim if mode == FILL else rows(out_prim), rows(out_u), rows(out_v),
                            offsets[a:b + 1] if len(offsets) else offsets, rows(counters))

        cuts = np.linspace(0, n, workers + 1).astype(np.int64)
        if workers == 1:
            part(0, n)
            return
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(part, cuts[:-1], cuts[1:]))

    def _split(self, prim):
        """Instance and object-local triangle id of flattened ids ``prim`` (-1 for -1)."""
        inst = np.searchsorted(self._prim_base, prim, side="right") - 1
        inst = np.where(prim >= 0, inst, -1).astype(np.int64)
        local = np.where(prim >= 0, prim - self._prim_base[np.maximum(inst, 0)], -1).astype(np.int64)
        return inst, local

    def _package(self, t, prim, u, v, shape):
        inst, local = self._split(prim)
        hit = prim >= 0
        geom = np.full(len(prim), -1, np.int32)
        normal = np.zeros((len(prim), 3))
        u = np.where(hit, u, 0.0)
        v = np.where(hit, v, 0.0)
        for b, acc in enumerate(self.objects):
            sel = hit & (self._inst_obj[np.maximum(inst, 0)] == b)
            if not sel.any():
                continue
            if acc._normals is None:
                acc._normals = np.ascontiguousarray(acc.scene.normals())
            k, p = inst[sel], local[sel]
            geom[sel] = acc.scene.geom[p] + self._geom_base[k]
            lin = self._matrices[k, :3, :3]
            # normals map by the inverse transpose; a mirror flips the winding, hence the sign
            nrm = np.einsum("kji,kj->ki", self._inv[k, :, :3], acc._normals[p])
            nrm *= np.sign(np.linalg.det(lin))[:, None]
            length = np.linalg.norm(nrm, axis=1, keepdims=True)
            normal[sel] = np.divide(nrm, length, out=np.zeros_like(nrm), where=length > 0)
        return InstanceHits(t.reshape(shape), prim.reshape(shape), u.reshape(shape), v.reshape(shape),
                            geom.reshape(shape), normal.reshape(shape + (3,)), inst.reshape(shape),
                            local.reshape(shape))


def _as_bvh(obj, options):
    """The object's BVH: a ``bvh`` accelerator as it is, else one built over its scene."""
    if isinstance(obj, BVH) and obj.options.get("volume", "aabb") == "aabb":
        return obj
    if isinstance(obj, Accelerator):
        opts = dict(options)
        opts.setdefault("dtype", np.dtype(obj.dtype).name)
        return build(obj.scene, "bvh", **opts)
    try:
        scene = _as_scene(obj)
    except TypeError:
        raise TypeError(f"an instance's object must be a Scene, a mesh, a path or an Accelerator, "
                        f"got {type(obj).__name__}") from None
    return build(scene, "bvh", **options)


__all__ = ["InstanceAllHits", "InstanceHits", "Instances", "InstancesLayout", "check_transform"]
