"""The one ray-query interface that every ray accelerator implements, and the structure registry.

A structure subclasses :class:`Accelerator`, declares its ``NAME``, its ``OPTIONS`` (defaults) and four
compiled kernels with a common calling convention (see :class:`Accelerator`), and is listed by name in
:data:`STRUCTURES` (imported lazily, so there is no import cycle between this module and the structures). Validation, broadcasting, threading, statistics, result packaging and
serialisation are written once, here.
"""

from __future__ import annotations

import copy
import importlib
import json
import os
import time
from typing import NamedTuple

import numpy as np

from . import _config, _dask
from ._validate import as_float_array, check_dtype, check_float, check_options
from ._kernels.hits import PARALLEL_HITS, package_hits, package_hits_parallel
from ._kernels.queries import ANY, CLOSEST, COUNT, FILL, no_outputs
from ._kernels.rays import prepare_rays
from ._kernels.triangles import pair_crosses, prim_blocks, sphere_normals, triangle_arrays
from .scene import Scene

FORMAT_VERSION = 1
#: Point queries of at least this many points are answered in Morton order (then put back in order).
_MORTON_MIN = 4096


class Hits(NamedTuple):
    """Closest hits of a batch of rays of shape ``(...)``.

    Attributes
    ----------
    t : (...) float64
        Hit distance along the (unnormalised) direction, ``inf`` on a miss.
    prim : (...) int64
        Triangle index in the scene, ``-1`` on a miss; ``n_triangles + k`` for sphere ``k``.
    u, v : (...) float64
        Barycentrics of the hit: ``p = (1-u-v)*v0 + u*v1 + v*v2`` (0 on a miss). On a sphere, the
        spherical coordinates of the outward normal ``n``: ``u = atan2(n_y, n_x) / (2 pi)`` in
        ``[0, 1)``, ``v = theta / pi`` with ``theta`` its angle from ``+z``.
    geom : (...) int32
        Geometry id of the triangle (or sphere) hit, ``-1`` on a miss.
    normal : (..., 3) float64
        Unit geometric normal ``(v1-v0) x (v2-v0)`` of the triangle hit, the outward normal of a
        sphere (0 on a miss).
    """

    t: np.ndarray
    prim: np.ndarray
    u: np.ndarray
    v: np.ndarray
    geom: np.ndarray
    normal: np.ndarray

    @property
    def hit(self):
        """(...) bool: where a ray hit something."""
        return self.prim >= 0


class ClosestPoints(NamedTuple):
    """Closest points of the mesh to a batch of query points of shape ``(...)``; unpacks as
    ``points, distance, prim, u, v``.

    Attributes
    ----------
    points : (..., 3) float64
        Closest point on the mesh (NaN where nothing lies within ``max_distance``).
    distance : (...) float64
        Euclidean distance to it (``inf`` where nothing lies within ``max_distance``).
    prim : (...) int64
        Scene triangle holding it, ``-1`` for none; among equally near triangles the smallest id.
    u, v : (...) float64
        Its barycentrics on that triangle: ``point = (1-u-v)*v0 + u*v1 + v*v2`` (0 for none).
    """

    points: np.ndarray
    distance: np.ndarray
    prim: np.ndarray
    u: np.ndarray
    v: np.ndarray


class AllHits(NamedTuple):
    """Every hit of a batch of rays, as flat arrays sorted by ray, then ``t``, then ``prim``.

    Attributes
    ----------
    ray : (k,) int64
        Flat index of the ray (into the broadcast ray shape, C order).
    prim : (k,) int64
        Triangle index; each triangle appears at most once per ray.
    t : (k,) float64
        Hit distance.
    """

    ray: np.ndarray
    prim: np.ndarray
    t: np.ndarray


class RayStats(NamedTuple):
    """Per-ray work counters, for checking the cost model ``n*B + m*I`` against measurements.

    Attributes
    ----------
    nodes : (...) int64
        Bounding-volume (or cell) tests: the ``n`` of the cost model.
    tests : (...) int64
        Ray/primitive tests actually carried out: the ``m`` of the cost model.
    mailbox_skips : (...) int64
        Primitive tests avoided by mailboxing (0 for structures that list each primitive once).
    """

    nodes: np.ndarray
    tests: np.ndarray
    mailbox_skips: np.ndarray

    def summary(self):
        """Mean counters per ray as a dict."""
        return {f: float(np.mean(getattr(self, f))) if getattr(self, f).size else 0.0 for f in self._fields}


class RefitStats(NamedTuple):
    """What :meth:`Accelerator.refit` did.

    Attributes
    ----------
    refitted : bool
        The boxes were recomputed bottom-up in place (the tree's topology kept).
    rebuilt : bool
        The structure was built again from scratch (asked for, chosen by the rule, or the only way
        for a structure that cannot refit).
    reason : str
        Why, in words (e.g. ``"refitted"``, ``"cost ratio 1.62 > 1.5: rebuilt"``,
        ``"grid cannot refit: rebuilt"``).
    seconds : float
        Wall time of the whole call.
    refit_seconds, rebuild_seconds : float
        Time spent refitting and rebuilding (0 for what was not done).
    cost_before : float
        SAH cost of the tree before the call (``nan`` for structures without one).
    cost_refit : float
        SAH cost of the refitted tree (``nan`` when not refitted).
    cost_built : float
        SAH cost of the tree at its last build, the baseline of the rebuild rule.
    cost_after : float
        SAH cost of the tree the structure holds now.
    ratio : float
        ``cost_refit / cost_built`` (``nan`` when not refitted).
    """

    refitted: bool
    rebuilt: bool
    reason: str
    seconds: float
    refit_seconds: float
    rebuild_seconds: float
    cost_before: float
    cost_refit: float
    cost_built: float
    cost_after: float
    ratio: float


#: Rule of ``refit(..., rebuild="auto")``: rebuild when the refitted tree's SAH cost exceeds this
#: multiple of the cost the tree had when it was last built.
REBUILD_RATIO = 1.5

class FrustumStats(NamedTuple):
    """Work of one view-frustum query (:meth:`Accelerator.frustum`).

    Attributes
    ----------
    outside, inside, partial : int
        Nodes (boxes or cells) whose test answered outside (skipped), inside (subtree taken without
        further tests) or partial (recursed into with the straddled planes only).
    taken : int
        Nodes inside a subtree answered inside, taken without a test.
    tests : int
        Triangle/frustum tests.
    """

    outside: int
    inside: int
    partial: int
    taken: int
    tests: int

    @property
    def nodes(self):
        """Nodes tested (outside + inside + partial)."""
        return self.outside + self.inside + self.partial


#: The structure registry: name -> ``"module:Class"``, imported on first use (so that this module never
#: imports a structure and no structure needs to import anything but the base class from here).
STRUCTURES = {
    "brute": "spacetrees.brute:Brute",
    "bvh": "spacetrees.bvh:BVH",
    "grid": "spacetrees.grid:Grid",
    "nested_grid": "spacetrees.grid:NestedGrid",
    "octree": "spacetrees.octree:Octree",
    "kdtree": "spacetrees.kdtree:KDTree",
    "bsp": "spacetrees.bsp:BSPTree",
}

#: Queries every ray accelerator answers; structures declare extra ones in ``CAPABILITIES``.
RAY_QUERIES = frozenset({"intersect", "occluded", "count", "intersect_all"})
#: Point queries (:meth:`Accelerator.closest_point`, :meth:`~Accelerator.distance`): a structure that
#: declares them has a ``point_kernels`` module with ``closest(accel, P, r2, out_d, out_prim, out_u,
#: out_v, out_q)``.
POINT_QUERIES = frozenset({"closest_point", "distance"})
#: Inside/outside queries (:meth:`Accelerator.contains`, :meth:`~Accelerator.signed_distance`): the
#: ``point_kernels`` module also has ``winding(accel, P, out_w, exact)``.
INSIDE_QUERIES = frozenset({"contains", "signed_distance", "winding_number"})

_CLASSES: dict[str, type] = {}


def structure_class(name):
    """The class of structure ``name`` (imported on first use).

    Raises
    ------
    ValueError
        For a name that is not in :data:`STRUCTURES`.
    """
    if name not in STRUCTURES:
        raise ValueError(f"unknown structure {name!r}; valid structures: {', '.join(STRUCTURES)}")
    cls = _CLASSES.get(name)
    if cls is None:
        module, attr = STRUCTURES[name].split(":")
        cls = getattr(importlib.import_module(module), attr)
        _CLASSES[name] = cls
    return cls


def structures(capability=None):
    """Names of the ray structures (the oracle first, then the lecture's order).

    Parameters
    ----------
    capability : str, optional
        Only the structures that answer this query (see :attr:`Accelerator.CAPABILITIES`), e.g.
        ``"paint"``.

    Examples
    --------
    >>> import spacetrees as st
    >>> st.structures()[:3]
    ['brute', 'bvh', 'grid']
    >>> st.structures("paint")
    ['bsp']
    """
    names = list(STRUCTURES)
    if capability is None:
        return names
    return [n for n in names if capability in structure_class(n).CAPABILITIES]


def build(scene, structure="bvh", **options):
    """Build a ray accelerator over ``scene``.

    Parameters
    ----------
    scene : Scene or trimesh.Trimesh or str
        The triangles (a path is read with :func:`spacetrees.load`).
    structure : str
        One of :func:`structures`.
    **options
        Structure options (``dtype="float32"`` or ``"float64"`` for all of them); an unknown option
        is a ``ValueError`` that lists the valid ones.

    Returns
    -------
    Accelerator

    Examples
    --------
    >>> import spacetrees as st
    >>> scene = st.demo_scene("cornell")
    >>> accel = st.build(scene, "bvh", max_leaf_size=4)
    >>> hits = accel.intersect([0.0, 0.0, 0.0], [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    >>> hits.t.round(3).tolist(), hits.hit.tolist()
    ([1.0, 1.0], [True, True])
    """
    cls = structure_class(structure)
    return cls(_as_scene(scene), **options)


def _as_scene(scene):
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, (str, os.PathLike)):
        from .scene import load

        return load(scene)
    try:
        import trimesh

        if isinstance(scene, (trimesh.Trimesh, trimesh.Scene)):
            return Scene.from_trimesh(scene)
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"scene must be a spacetrees.Scene, a trimesh mesh or a path, got {type(scene).__name__}")


class Accelerator:
    """Base class of every ray accelerator (closest hit, any hit, all hits, counts).

    Subclasses set ``NAME`` and ``OPTIONS`` and implement :meth:`_build` (fill ``self.layout``, a
    NamedTuple of flat arrays) and :meth:`_kernel_args` (the layout arrays passed first to each
    kernel), and point ``kernels`` at the structure's traversal module, which defines the compiled
    entry point of :mod:`spacetrees._kernels.queries`, after the layout arrays::

        query(O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v, offsets, counters)

    ``O, D`` are (n, 3) float64 rays, ``TMIN, TMAX`` (n,) float64; ``counters`` is (n, 3) int64
    (nodes, tests, mailbox skips) or (0, 3) when statistics are not wanted. Primitive ids written
    by the kernels are scene triangle indices.
    """

    NAME = "abstract"
    #: The structure's traversal module (its ``query`` kernel).
    kernels = None
    OPTIONS: dict = {"dtype": "float32"}
    #: Queries the structure answers: every ray query (:data:`RAY_QUERIES`), plus the structure's own
    #: (e.g. ``"paint"`` for the BSP tree). Tests, the command line and the bench discover structures by
    #: these instead of listing them.
    CAPABILITIES = RAY_QUERIES
    #: Version of the structure's own layout in saved files; bumped when the meaning of its arrays
    #: changes, so that an old file is refused instead of being misread.
    LAYOUT_VERSION = 1

    def __init__(self, scene, **options):
        self.options = check_options(self.NAME, options, self.OPTIONS)
        self.dtype = check_dtype(self.options["dtype"])
        self.options["dtype"] = np.dtype(self.dtype).name
        self.scene = scene
        t0 = time.perf_counter()
        self._build(scene, self.options)
        self.build_seconds = time.perf_counter() - t0
        self._normals = None
        self._stored_tris = None

    # ------------------------------------------------------------------ to implement
    def _build(self, scene, options):  # pragma: no cover - abstract
        raise NotImplementedError

    def _kernel_args(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def _info(self):
        return {}

    # ------------------------------------------------------------------ queries
    def intersect(self, origins, directions, tmin=0.0, tmax=np.inf, *, stats=False, threads=None):
        """Closest hit of each ray.

        Parameters
        ----------
        origins, directions : (..., 3) float
            Rays (broadcastable; one origin with many directions is fine). Directions need not be
            unit length: ``t`` is measured in units of the direction. A ray with a NaN/inf component
            or a zero direction misses.
        tmin, tmax : float or (...) float
            Closed interval of accepted distances.
        stats : bool
            Also return :class:`RayStats`.
        threads : int, optional
            Numba threads for this query (default: all).

        Returns
        -------
        Hits, or (Hits, RayStats) when ``stats``.

        Examples
        --------
        >>> import numpy as np
        >>> import spacetrees as st
        >>> accel = st.build(st.demo_scene("cornell"), "bvh")
        >>> hits, stats = accel.intersect(np.zeros(3), [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]], stats=True)
        >>> hits.t.tolist(), hits.geom.tolist(), bool((stats.tests > 0).all())
        ([1.0, 1.0], [0, 0], True)
        """
        if _dask.is_lazy(origins, directions, tmin, tmax):  # Dask arrays in, lazy Dask arrays out
            return _dask.map_rows(self, "intersect", (origins, 1), (directions, 1), (tmin, 0), (tmax, 0), stats=stats, threads=threads)
        t, prim, u, v, counters, shape = self._query(CLOSEST, origins, directions, tmin, tmax, stats, threads)
        hits = self._package(t, prim, u, v, shape, threads)
        return (hits, self._stats(counters, shape)) if stats else hits

    def occluded(self, origins, directions, tmin=0.0, tmax=np.inf, *, stats=False, threads=None):
        """Any-hit query (shadow rays): True where some triangle lies in ``[tmin, tmax]``.

        Parameters are those of :meth:`intersect`. Returns a (...) bool array (and :class:`RayStats`
        when ``stats``).

        Examples
        --------
        >>> import spacetrees as st
        >>> accel = st.build(st.demo_scene("cornell"), "bvh")
        >>> accel.occluded([0.3, 0.1, 0.0], [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]], tmax=[0.5, 2.0]).tolist()
        [False, True]
        """
        if _dask.is_lazy(origins, directions, tmin, tmax):  # Dask arrays in, lazy Dask arrays out
            return _dask.map_rows(self, "occluded", (origins, 1), (directions, 1), (tmin, 0), (tmax, 0), stats=stats, threads=threads)
        _, prim, _, _, counters, shape = self._query(ANY, origins, directions, tmin, tmax, stats, threads)
        result = (prim >= 0).reshape(shape)
        return (result, self._stats(counters, shape)) if stats else result

    def occluder(self, origins, directions, tmin=0.0, tmax=np.inf, *, threads=None):
        """Like :meth:`occluded` but returns the id of *a* blocking triangle (not the nearest), -1 if none."""
        _, prim, _, _, _, shape = self._query(ANY, origins, directions, tmin, tmax, False, threads)
        return prim.reshape(shape)

    def count(self, origins, directions, tmin=0.0, tmax=np.inf, *, stats=False, threads=None):
        """Number of distinct triangles each ray meets in ``[tmin, tmax]``: a (...) int64 array.

        Examples
        --------
        >>> import spacetrees as st
        >>> accel = st.build(st.demo_scene("cornell"), "kdtree")
        >>> accel.count([0.3, 0.1, -2.0], [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]).tolist()  # floor + ceiling; nothing
        [2, 0]
        """
        if _dask.is_lazy(origins, directions, tmin, tmax):  # Dask arrays in, lazy Dask arrays out
            return _dask.map_rows(self, "count", (origins, 1), (directions, 1), (tmin, 0), (tmax, 0), stats=stats, threads=threads)
        _, out, _, _, counters, shape = self._query(COUNT, origins, directions, tmin, tmax, stats, threads)
        result = out.reshape(shape)
        return (result, self._stats(counters, shape)) if stats else result

    def intersect_all(self, origins, directions, tmin=0.0, tmax=np.inf, *, stats=False, threads=None):
        """Every hit of every ray, as :class:`AllHits` (flat, sorted by ray, then t, then prim).

        Examples
        --------
        >>> import spacetrees as st
        >>> accel = st.build(st.demo_scene("cornell"), "octree")
        >>> every = accel.intersect_all([0.3, 0.1, -2.0], [0.0, 0.0, 1.0])
        >>> every.t.round(6).tolist()  # floor and ceiling of the room
        [1.0, 3.0]
        """
        O, D, TMIN, TMAX, shape = _prepare(origins, directions, tmin, tmax, threads)
        n = len(O)
        counts = np.zeros(n, np.int64)
        counters = np.zeros((n if stats else 0, 3), np.int64)
        none_f, none_i = no_outputs()
        if n:
            self._run(COUNT, threads, O, D, TMIN, TMAX, none_f, counts, none_f, none_f, none_i, counters)
        offsets = np.zeros(n + 1, np.int64)
        np.cumsum(counts, out=offsets[1:])
        total = int(offsets[-1])
        prim = np.empty(total, np.int64)
        t = np.empty(total)
        if total:
            self._run(FILL, threads, O, D, TMIN, TMAX, t, prim, none_f, none_f, offsets, counters[:0])
        ray = np.repeat(np.arange(n, dtype=np.int64), counts)
        result = AllHits(ray, prim, t)
        return (result, self._stats(counters, shape)) if stats else result

    def crossings(self, origins, directions, tmin=0.0, tmax=np.inf, *, threads=None):
        """Number of times each ray crosses the surface in ``[tmin, tmax]``: a (...) int64 array whose
        parity tells inside from outside on a closed mesh.

        Unlike :meth:`count` (distinct triangles met, edges inclusive: a ray through the edge shared by
        two triangles meets both, so ``count`` says 2), a ray through a shared edge or vertex counts
        once here: edges follow the symbolic-perturbation rule of
        :func:`spacetrees._kernels.triangles.tri_cross`. Computed from :meth:`intersect_all`'s hits
        (a superset), each re-tested with that rule on the triangles as the structure stores them.

        Examples
        --------
        >>> import numpy as np
        >>> import spacetrees as st
        >>> quad = st.Scene(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]), np.array([[0, 1, 2], [1, 3, 2]]))
        >>> accel = st.build(quad, "bvh")
        >>> ray = ([0.5, 0.5, 1.0], [0.0, 0.0, -1.0])        # through the diagonal both triangles share
        >>> int(accel.count(*ray)), int(accel.crossings(*ray))
        (2, 1)
        """
        O, D, TMIN, TMAX, shape = prepare_rays(origins, directions, tmin, tmax)
        every = self.intersect_all(O, D, TMIN, TMAX, threads=threads)
        if self._stored_tris is None:
            self._stored_tris = triangle_arrays(self.scene, self.dtype)[0]
        ok = np.zeros(len(every.prim), bool)
        if len(ok):
            pair_crosses(self._stored_tris, every.prim, every.ray, O, D, TMIN, TMAX, ok)
        return np.bincount(every.ray[ok], minlength=len(O)).astype(np.int64).reshape(shape)

    def blocks(self, origins, directions, prims, tmin=0.0, tmax=np.inf, *, threads=None):
        """Whether one given triangle per ray meets the ray: the test behind shadow caching.

        The triangle is tested as the structure stores it (in its ``dtype``), with the same watertight
        test its traversal uses, so a cached answer is always the answer the structure would give.

        Parameters
        ----------
        origins, directions : (..., 3) float
            Rays, as for :meth:`intersect`.
        prims : (...) int
            Scene triangle id to test per ray; ``-1`` for none (answer False).
        tmin, tmax : float or (...) float

        Returns
        -------
        (...) bool

        Examples
        --------
        >>> import spacetrees as st
        >>> accel = st.build(st.demo_scene("cornell"), "brute")
        >>> hit = accel.intersect([0.0, 0.0, 0.0], [0.0, 0.0, -1.0])
        >>> bool(accel.blocks([0.0, 0.0, 0.0], [0.0, 0.0, -1.0], hit.prim)), bool(accel.blocks([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], hit.prim))
        (True, False)
        """
        O, D, TMIN, TMAX, shape = prepare_rays(origins, directions, tmin, tmax)
        p = check_prims(prims, shape, self.scene.n_prims)
        if self._stored_tris is None:
            self._stored_tris = triangle_arrays(self.scene, self.dtype)[0]
        out = np.zeros(len(O), bool)
        if len(O):
            previous = _config.set_threads(threads)
            try:
                prim_blocks(self._stored_tris, p, O, D, TMIN, TMAX, out)
            finally:
                if threads is not None:
                    _config.set_threads(previous)
        return out.reshape(shape)

    # ------------------------------------------------------------------ dynamic scenes
    def refit(self, vertices, *, rebuild="auto", max_cost_ratio=REBUILD_RATIO):
        """Follow a deforming mesh: the same faces over moved ``vertices``.

        A BVH (``accel.supports("refit")``) recomputes its boxes bottom-up in a compiled pass and keeps
        its topology (Wald, Boulos and Shirley 2007); its SAH cost before and after is reported, and
        with ``rebuild="auto"`` it is rebuilt when the refitted cost exceeds ``max_cost_ratio`` times
        the cost at its last build (the tree has decayed: rays would pay more than a rebuild costs
        over a few frames). Structures that subdivide space (grids, octree, k-d tree, BSP tree)
        cannot refit: they are rebuilt, and the result says so.

        Parameters
        ----------
        vertices : (n, 3) float
            New vertex positions, the shape of ``accel.scene.vertices``, finite.
        rebuild : {"auto", False, True}
            ``"auto"``: refit, then rebuild when the cost rule says so; ``False``: refit only (where
            possible); ``True``: rebuild.
        max_cost_ratio : float
            The rule's threshold (>= 1; default :data:`REBUILD_RATIO`).

        Returns
        -------
        RefitStats

        Raises
        ------
        ValueError
            ``vertices`` of the wrong shape, or with NaN/inf entries; a bad ``rebuild``.

        Examples
        --------
        >>> import numpy as np
        >>> import spacetrees as st
        >>> scene = st.demo_scene("cornell")
        >>> accel = st.build(scene, "bvh")
        >>> r = accel.refit(scene.vertices + [0.0, 0.0, 0.5])
        >>> r.refitted, r.rebuilt, round(r.ratio, 6)
        (True, False, 1.0)
        >>> st.build(scene, "grid").refit(scene.vertices).reason
        'grid cannot refit: rebuilt'
        """
        t_start = time.perf_counter()
        v = as_float_array(vertices, "vertices", last_dim=3, ndim=2)
        if v.shape != self.scene.vertices.shape:
            raise ValueError(f"vertices must have the scene's shape {self.scene.vertices.shape}, got {v.shape}")
        if not (rebuild is True or rebuild is False or (isinstance(rebuild, str) and rebuild == "auto")):
            raise ValueError(f"rebuild must be 'auto', False or True, got {rebuild!r}")
        ratio_limit = check_float("max_cost_ratio", max_cost_ratio, 1.0)
        scene = copy.copy(self.scene)
        scene.vertices = v
        cost = getattr(self, "_tree_cost", None)
        nan = float("nan")
        before = cost() if cost else nan
        if cost and getattr(self, "_cost_built", None) is None:
            self._cost_built = before  # the tree has not been refitted since it was built
        built = getattr(self, "_cost_built", nan)
        refitted, cost_refit, ratio, refit_s = False, nan, nan, 0.0
        reason = "rebuild=True: rebuilt" if rebuild is True else f"{self.NAME} cannot refit: rebuilt"
        if rebuild is not True and "refit" in self.CAPABILITIES:
            t0 = time.perf_counter()
            done, why = self._refit(scene)
            refit_s = time.perf_counter() - t0
            if done:
                refitted = True
                cost_refit = cost()
                ratio = cost_refit / built if built > 0 else 1.0
                reason = why
            else:
                reason = f"{why}: rebuilt"
        must = not refitted or rebuild is True or (rebuild == "auto" and ratio > ratio_limit)
        if refitted and must:
            reason = f"cost ratio {ratio:.2f} > {ratio_limit:g}: rebuilt"
        rebuild_s = 0.0
        if must and not (refitted and rebuild is False):
            t0 = time.perf_counter()
            self._build(scene, self.options)
            rebuild_s = self.build_seconds = time.perf_counter() - t0
            self._cost_built = cost() if cost else nan
        else:
            must = False
        self.scene = scene
        self._normals = None
        self._stored_tris = None
        after = cost() if cost else nan
        return RefitStats(refitted, bool(must), reason, time.perf_counter() - t_start, refit_s, rebuild_s,
                          before, cost_refit, built, after, ratio)

    def _refit(self, scene):  # pragma: no cover - structures that refit override it
        """Refit the structure to ``scene`` in place; return ``(done, reason)``."""
        return False, f"{self.NAME} cannot refit"

    def frustum(self, camera, geoms=False, *, near=0.0, far=np.inf, exact=True, stats=False):
        """Triangles that may be visible from ``camera``: hierarchical view-frustum culling.

        The structure's tree is walked from the root with a bit mask of the frustum planes still to
        test; each node's box is answered *outside* (behind one plane: skipped), *inside* (in front of
        every active plane: the whole subtree is taken without further tests) or *partial* (recursed
        into, the children inheriting only the planes the box straddles). In a partial leaf each
        triangle is clipped by the straddled planes (``exact``, the default) or dropped only when all
        three vertices lie behind one of them. The result is a conservative superset of the
        triangles that meet the frustum: every test carries the storage precision's rounding as
        tolerance (planes moved out by it), so no triangle that meets the frustum is missed, and
        octree leaves test only the planes their cell straddles.

        Parameters
        ----------
        camera : spacetrees.Camera
            Its pyramid: four side planes and the ``near`` plane (through the eye by default).
        geoms : bool
            Also return the sorted ids of the geometries (objects) of those triangles.
        near, far : float
            Distances along the view axis bounding the frustum (``far = inf``: no far plane).
        exact : bool
            Clip each triangle of a partial leaf by the straddled planes (Sutherland-Hodgman);
            ``False``: the cheaper vertex/plane test, which keeps triangles that straddle a corner of
            the frustum without meeting it. ``brute`` tests every triangle this way.
        stats : bool
            Also return :class:`FrustumStats` (nodes per answer, triangle tests).

        Returns
        -------
        tris : (k,) int64
            Sorted scene triangle ids (degenerate triangles are never returned).
        geom_ids : (g,) int64
            Sorted geometry ids, when ``geoms``.
        stats : FrustumStats
            When ``stats``.

        Examples
        --------
        >>> import spacetrees as st
        >>> scene = st.demo_scene("cornell")
        >>> accel = st.build(scene, "bvh")
        >>> cam = st.Camera((0.0, -0.9, 0.0), (0.0, 0.0, 0.0), fov=30, width=64, height=48)
        >>> tris, objects = accel.frustum(cam, geoms=True)
        >>> bool(0 < len(tris) < scene.n_triangles), tris.dtype.name
        (True, 'int64')
        >>> st.structures("frustum")
        ['brute', 'bvh', 'octree']
        """
        from .camera import Camera
        from ._kernels.frustums import N_COUNTERS

        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a spacetrees.Camera, got {type(camera).__name__}")
        if not self.supports("frustum"):
            raise ValueError(f"structure {self.NAME!r} does not answer frustum queries; "
                             f"use one of {structures('frustum')}")
        planes = camera.frustum_planes(near, far)
        scale = getattr(self, "_frustum_scale", None)
        if scale is None:  # the scene's bounds cost a pass over the vertices: once per structure
            lo, hi = self.scene.bounds if self.scene.n_prims else (np.zeros(3), np.zeros(3))
            scale = self._frustum_scale = max(float(np.abs(lo).max()), float(np.abs(hi).max()))
        scale = max(scale, float(np.abs(camera.eye).max()), 1e-300)
        unit = np.finfo(self.dtype).eps  # storage rounding of a vertex, relative
        tol = 2.0 * float(unit) * scale  # > sqrt(3)/2 ulp: a rounded vertex moves a plane value by less
        # the cleared marks are kept for the next query (fresh pages cost more than the walk on large
        # scenes); a query in another thread meanwhile, or a copy of this object, takes a new array
        kept = self.__dict__.pop("_frustum_mark", None)  # atomic: no two queries share one
        if kept is not None and kept[0] == id(self) and len(kept[1]) == self.scene.n_prims:
            mark = kept[1]
        else:
            mark = np.zeros(self.scene.n_prims, bool)
        counters = np.zeros(N_COUNTERS, np.int64)
        if self.scene.n_prims:
            self._frustum_cull(planes, tol, bool(exact), mark, counters)
        out = np.flatnonzero(mark).astype(np.int64)
        if 64 * len(out) < len(mark):
            mark[out] = False
        else:
            mark.fill(False)  # a memset is cheaper than that many scattered stores
        self._frustum_mark = (id(self), mark)
        result = [out]
        if geoms:
            result.append(np.unique(self.scene.prim_geom[out]).astype(np.int64))
        if stats:
            result.append(FrustumStats(*(int(c) for c in counters)))
        return result[0] if len(result) == 1 else tuple(result)

    def _frustum_cull(self, planes, tol, exact, mark, counters):  # pragma: no cover - structures override
        raise NotImplementedError

    # ------------------------------------------------------------------ point queries
    #: Module with the structure's point kernels (see :data:`POINT_QUERIES`), or None.
    point_kernels = None
    #: Winding numbers in ``(LOW, HIGH)`` from the hierarchical approximation are recomputed exactly.
    _WINDING_BAND = (0.2, 0.8)

    def _points(self, points, capability):
        if not self.supports(capability):
            able = ", ".join(structures(capability))
            raise TypeError(f"structure {self.NAME!r} does not answer {capability}(); structures that do: {able}")
        if self.scene.n_spheres:
            raise ValueError(f"{capability}() does not handle spheres yet: the scene holds {self.scene.n_spheres} "
                             "spheres (point queries answer triangle meshes only)")
        P = as_float_array(points, "points", last_dim=3)
        return np.ascontiguousarray(P.reshape(-1, 3)), P.shape[:-1]

    def closest_point(self, points, max_distance=np.inf, *, threads=None):
        """Closest point of the mesh to each query point (exact point/triangle distance, float64).

        Parameters
        ----------
        points : (..., 3) float
            Query points (finite; NaN/inf is a ``ValueError`` naming ``points``).
        max_distance : float
            Search radius (closed): points with no triangle within it get the sentinels below, and
            the walk is pruned by it (faster).
        threads : int, optional
            Numba threads for this query (default: all).

        Returns
        -------
        ClosestPoints
            ``(points, distance, prim, u, v)``: ``(..., 3)`` closest points, ``(...)`` distances,
            triangle ids and barycentrics; ``nan``, ``inf``, ``-1``, ``0``, ``0`` where nothing lies
            within ``max_distance``.

        Examples
        --------
        >>> import spacetrees as st
        >>> accel = st.build(st.demo_scene("cornell"), "bvh", dtype="float64")
        >>> near = accel.closest_point([[0.3, 0.1, 0.05]])  # nearest: a face of the tall block, at x = -0.1
        >>> near.points.round(6).tolist(), near.distance.round(6).tolist(), int(near.prim[0])
        ([[-0.1, 0.1, 0.05]], [0.4], 23)
        """
        if _dask.is_lazy(points):  # Dask arrays in, lazy Dask arrays out
            return _dask.map_rows(self, "closest_point", (points, 1), max_distance=max_distance, threads=threads)
        P, shape = self._points(points, "closest_point")
        r = check_float("max_distance", max_distance, 0.0) if max_distance != np.inf else np.inf
        n = len(P)
        d = np.empty(n)
        prim = np.empty(n, np.int64)
        u = np.empty(n)
        v = np.empty(n)
        q = np.empty((n, 3))
        if n:
            order = None
            if n >= _MORTON_MIN:  # nearby points in turn: they share nodes in cache and warm-start each other
                from .neighbors._build import morton_order

                order = morton_order(P, P.min(axis=0), P.max(axis=0))
                P = np.ascontiguousarray(P[order])
            previous = _config.set_threads(threads)
            try:
                self.point_kernels.closest(self, P, r * r, d, prim, u, v, q)
            finally:
                if threads is not None:
                    _config.set_threads(previous)
            if order is not None:
                back = np.empty_like(order)
                back[order] = np.arange(n)
                d, prim, u, v, q = d[back], prim[back], u[back], v[back], q[back]
        return ClosestPoints(q.reshape(shape + (3,)), d.reshape(shape), prim.reshape(shape), u.reshape(shape),
                             v.reshape(shape))

    def distance(self, points, max_distance=np.inf, *, threads=None):
        """Unsigned distance from each point to the mesh: ``(...)`` float64 (``inf`` beyond
        ``max_distance``); see :meth:`closest_point`."""
        return self.closest_point(points, max_distance, threads=threads).distance

    def winding_number(self, points, *, exact=False, threads=None):
        """Generalized winding number of the mesh at each point (Jacobson et al. 2013): 1 inside a
        closed outward-oriented mesh, 0 outside, fractional near holes of an open one.

        The BVH evaluates it hierarchically (Barill et al. 2018, first order, ``beta = 2``) and
        recomputes exactly (every triangle's solid angle) the points whose approximate value lies
        within 0.3 of 1/2, so its rounding to 0 or 1 is the exact sum's; ``exact=True`` sums every
        solid angle for all points. Returns ``(...)`` float64.
        """
        P, shape = self._points(points, "winding_number")
        w = np.empty(len(P))
        if len(P):
            previous = _config.set_threads(threads)
            try:
                self.point_kernels.winding(self, P, w, exact)
                lo, hi = self._WINDING_BAND
                unsure = np.flatnonzero((w > lo) & (w < hi)) if not exact else np.empty(0, np.int64)
                if len(unsure):
                    again = np.empty(len(unsure))
                    self.point_kernels.winding(self, np.ascontiguousarray(P[unsure]), again, True)
                    w[unsure] = again
            finally:
                if threads is not None:
                    _config.set_threads(previous)
        return w.reshape(shape)

    def contains(self, points, *, threads=None):
        """Whether each point lies inside the mesh: winding number > 1/2 (see :meth:`winding_number`).

        Meant for closed (watertight) meshes; on an open mesh the winding number still gives a
        sensible answer away from the holes, and a ``UserWarning`` says the mesh is not closed.
        Returns ``(...)`` bool.

        Examples
        --------
        >>> import spacetrees as st
        >>> accel = st.build(st.demo_scene("sphere", triangles=1280), "bvh")
        >>> accel.contains([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]).tolist()
        [True, False]
        """
        self._points(np.zeros((0, 3)), "contains")
        self._warn_open()
        return self.winding_number(points, threads=threads) > 0.5

    def signed_distance(self, points, *, threads=None):
        """Signed distance to the mesh: ``(...)`` float64, **negative inside**, positive outside (the
        usual signed distance field convention; ``trimesh.proximity.signed_distance`` and
        :func:`spacetrees.compat.trimesh.signed_distance` use the opposite sign). The magnitude is
        :meth:`distance`, the sign :meth:`contains`'s."""
        self._points(np.zeros((0, 3)), "signed_distance")
        self._warn_open()
        d = self.closest_point(points, threads=threads).distance
        inside = self.winding_number(points, threads=threads) > 0.5
        return np.where(inside, -d, d)

    def _warn_open(self):
        closed = getattr(self, "_closed", None)
        if closed is None:
            closed = self._closed = _is_closed(self.scene.faces)
        if not closed:
            import warnings

            warnings.warn("the mesh is not closed (some edge is not shared by exactly two triangles): inside/outside "
                          "is the winding number's guess near its holes", UserWarning, stacklevel=3)

    # ------------------------------------------------------------------ helpers
    def _query(self, mode, origins, directions, tmin, tmax, stats, threads):
        """Run a per-ray query (``CLOSEST``, ``ANY`` or ``COUNT``) over validated rays; returns the
        output arrays ``t, prim, u, v`` (``prim`` holds the count for ``COUNT``; unused ones are
        empty), the counters and the ray shape. The ray set-up runs on ``threads`` threads too."""
        previous = _config.set_threads(threads)
        try:
            O, D, TMIN, TMAX, shape = prepare_rays(origins, directions, tmin, tmax)
            n = len(O)
            none_f, none_i = no_outputs()
            per_ray = mode == CLOSEST
            t = np.empty(n) if per_ray else none_f
            u = np.empty(n) if per_ray else none_f
            v = np.empty(n) if per_ray else none_f
            prim = np.empty(n, np.int64)
            counters = np.zeros((n if stats else 0, 3), np.int64)
            if n:
                self._run(mode, threads, O, D, TMIN, TMAX, t, prim, u, v, none_i, counters)
        finally:
            if threads is not None:
                _config.set_threads(previous)
        return t, prim, u, v, counters, shape

    def _run(self, mode, threads, *args):
        """Call the structure's ``query`` kernel with its layout arrays, in ``threads`` threads."""
        previous = _config.set_threads(threads)
        try:
            self.kernels.query(*self._kernel_args(), *args[:4], mode, *args[4:])
        finally:
            if threads is not None:
                _config.set_threads(previous)

    def _package(self, t, prim, u, v, shape, threads=None):
        scene = self.scene
        if self._normals is None:
            normals = scene.normals()
            if scene.n_spheres:  # sphere normals come from u, v (below)
                normals = np.concatenate([normals, np.zeros((scene.n_spheres, 3))])
            self._normals = np.ascontiguousarray(normals)
        n = len(prim)
        geom = np.empty(n, np.int32)
        normal = np.empty((n, 3))
        if n > PARALLEL_HITS:
            previous = _config.set_threads(threads)
            try:
                package_hits_parallel(prim, self._normals, scene.prim_geom, u, v, geom, normal)
            finally:
                if threads is not None:
                    _config.set_threads(previous)
        elif n:
            package_hits(prim, self._normals, scene.prim_geom, u, v, geom, normal)
        if n and scene.n_spheres:
            on = np.flatnonzero(prim >= scene.n_triangles)
            if len(on):
                normal[on] = sphere_normals(u[on], v[on])
        return Hits(
            t.reshape(shape), prim.reshape(shape), u.reshape(shape), v.reshape(shape),
            geom.reshape(shape), normal.reshape(shape + (3,)),
        )

    @staticmethod
    def _stats(counters, shape):
        return RayStats(*(np.ascontiguousarray(counters[:, k]).reshape(shape) for k in range(3)))

    # ------------------------------------------------------------------ description
    @property
    def nbytes(self):
        """Bytes held by the structure's arrays (the layout, including its copy of the triangles)."""
        return int(sum(a.nbytes for a in self.layout if isinstance(a, np.ndarray)))

    def supports(self, capability):
        """True when the structure answers ``capability`` (a query name, see :attr:`CAPABILITIES`)."""
        return capability in self.CAPABILITIES

    def info(self):
        """Description of the built structure: sizes, depth, node and leaf counts, costs."""
        out = {
            "structure": self.NAME,
            "triangles": int(self.scene.n_triangles),
            **({"spheres": int(self.scene.n_spheres)} if self.scene.n_spheres else {}),
            "build_seconds": self.build_seconds,
            "nbytes": self.nbytes,
            "bytes_per_triangle": self.nbytes / max(1, self.scene.n_triangles),
            "options": dict(self.options),
        }
        out.update(self._info())
        return out

    def __repr__(self):
        return f"<spacetrees {self.NAME} over {self.scene.n_triangles} triangles, {self.nbytes / 1e6:.1f} MB>"

    # ------------------------------------------------------------------ persistence
    def save(self, path):
        """Write the structure to a versioned ``.npz`` file (read it with :func:`load_structure`)."""
        arrays = {f"layout_{k}": v for k, v in self.layout._asdict().items()}
        meta = {
            "format": "spacetrees", "version": FORMAT_VERSION, "structure": self.NAME,
            "layout_version": self.LAYOUT_VERSION,
            "options": self.options, "build_seconds": self.build_seconds,
            "layout_fields": list(self.layout._fields), "names": self.scene.names,
        }
        np.savez_compressed(
            path, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8),
            scene_vertices=self.scene.vertices, scene_faces=self.scene.faces, scene_geom=self.scene.geom,
            **({"scene_spheres": self.scene.spheres, "scene_sphere_geom": self.scene.sphere_geom}
               if self.scene.n_spheres else {}),
            **arrays,
        )

    @classmethod
    def _from_saved(cls, scene, options, layout_arrays, build_seconds):
        self = cls.__new__(cls)
        self.options = options
        self.dtype = check_dtype(options["dtype"])
        self.scene = scene
        self.build_seconds = build_seconds
        self._normals = None
        self._stored_tris = None
        self.layout = self.Layout(**layout_arrays)
        self._restore()
        return self

    def _restore(self):
        """Hook for subclasses that derive attributes from ``self.layout`` after loading."""


def _prepare(origins, directions, tmin, tmax, threads):
    """:func:`prepare_rays` on ``threads`` threads (a function, not a method: :class:`Instances
    <spacetrees.instances.Instances>` borrows :meth:`Accelerator.intersect_all`)."""
    previous = _config.set_threads(threads)
    try:
        return prepare_rays(origins, directions, tmin, tmax)
    finally:
        if threads is not None:
            _config.set_threads(previous)


def check_prims(prims, shape, n_triangles):
    """``prims`` (one triangle id per ray, -1 for none) as a flat int64 array over the ray ``shape``.

    Raises
    ------
    TypeError, ValueError
        Naming ``prims``: not integers, not broadcastable, or ids outside ``[-1, n_triangles)``.
    """
    p = np.asarray(prims)
    if p.dtype.kind not in "iu":
        raise TypeError(f"prims must be an integer array, got dtype {p.dtype}")
    try:
        p = np.ascontiguousarray(np.broadcast_to(p, shape), np.int64).reshape(-1)
    except ValueError:
        raise ValueError(f"prims of shape {p.shape} does not broadcast to the ray shape {shape}") from None
    if p.size and (p.min() < -1 or p.max() >= n_triangles):
        raise ValueError(f"prims must lie in [-1, {n_triangles}), got {p.min()}..{p.max()}")
    return p


def load_structure(path):
    """Read a structure written by :meth:`Accelerator.save`.

    Raises
    ------
    ValueError
        When the file is not a spacetrees structure, is corrupt, or was written by another format
        version.

    Examples
    --------
    >>> import os, tempfile
    >>> import spacetrees as st
    >>> accel = st.build(st.demo_scene("cornell"), "bvh")
    >>> path = os.path.join(tempfile.mkdtemp(), "room.npz")
    >>> accel.save(path)
    >>> st.load_structure(path).info()["structure"]
    'bvh'
    """
    path = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(bytes(data["meta"]).decode())
            files = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise
    except Exception as exc:
        raise ValueError(f"{path!r} is not a readable spacetrees structure file: {exc}") from exc
    if meta.get("format") != "spacetrees":
        raise ValueError(f"{path!r} is not a spacetrees structure file")
    if meta.get("version") != FORMAT_VERSION:
        raise ValueError(
            f"{path!r} has format version {meta.get('version')!r}; this spacetrees reads version {FORMAT_VERSION}"
        )
    name = meta.get("structure")
    if name not in STRUCTURES:
        raise ValueError(f"{path!r} holds unknown structure {name!r}")
    cls = structure_class(name)
    if meta.get("layout_version", 1) != cls.LAYOUT_VERSION:
        raise ValueError(
            f"{path!r} holds a {name!r} structure of layout version {meta.get('layout_version', 1)!r}; "
            f"this spacetrees reads version {cls.LAYOUT_VERSION}: rebuild and save it again"
        )
    fields = meta["layout_fields"]
    if list(cls.Layout._fields) != fields:
        raise ValueError(f"{path!r}: layout fields {fields} do not match structure {name!r}")
    try:
        spheres = None
        if "scene_spheres" in files:
            sph = files["scene_spheres"]
            if sph.ndim != 2 or sph.shape[1] != 4:
                raise ValueError(f"{path!r} is corrupt: scene_spheres must be (k, 4), got {sph.shape}")
            spheres = (sph[:, :3], sph[:, 3], files["scene_sphere_geom"])
        scene = Scene(files["scene_vertices"], files["scene_faces"], files["scene_geom"], meta.get("names"),
                      spheres=spheres)
        layout = {k: files[f"layout_{k}"] for k in fields}
    except KeyError as exc:
        raise ValueError(f"{path!r} is corrupt: missing array {exc}") from None
    return cls._from_saved(scene, meta["options"], layout, meta.get("build_seconds", float("nan")))


def _is_closed(faces):
    """True when every edge of ``faces`` is used by exactly two triangles, once in each direction."""
    if len(faces) == 0:
        return False
    f = np.asarray(faces, np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = e[:, 0] * (int(f.max()) + 1) + e[:, 1]
    rev = e[:, 1] * (int(f.max()) + 1) + e[:, 0]
    key.sort()
    if len(np.unique(key)) != len(key):
        return False
    return bool(np.array_equal(key, np.sort(rev)))
