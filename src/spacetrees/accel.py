"""The one ray-query interface that every ray accelerator implements, and the structure registry.

A structure subclasses :class:`Accelerator`, declares its ``NAME``, its ``OPTIONS`` (defaults) and four
compiled kernels with a common calling convention (see :class:`Accelerator`), and is listed by name in
:data:`STRUCTURES` (imported lazily, so there is no import cycle between this module and the structures). Validation, broadcasting, threading, statistics, result packaging and
serialisation are written once, here.
"""

from __future__ import annotations

import importlib
import json
import os
import time
from typing import NamedTuple

import numpy as np

from . import _config, _dask
from ._validate import check_dtype, check_options
from ._kernels.hits import package_hits
from ._kernels.queries import ANY, CLOSEST, COUNT, FILL, no_outputs
from ._kernels.rays import prepare_rays
from ._kernels.triangles import prim_blocks, triangle_arrays
from .scene import Scene

FORMAT_VERSION = 1


class Hits(NamedTuple):
    """Closest hits of a batch of rays of shape ``(...)``.

    Attributes
    ----------
    t : (...) float64
        Hit distance along the (unnormalised) direction, ``inf`` on a miss.
    prim : (...) int64
        Triangle index in the scene, ``-1`` on a miss.
    u, v : (...) float64
        Barycentrics of the hit: ``p = (1-u-v)*v0 + u*v1 + v*v2`` (0 on a miss).
    geom : (...) int32
        Geometry id of the triangle hit, ``-1`` on a miss.
    normal : (..., 3) float64
        Unit geometric normal ``(v1-v0) x (v2-v0)`` of the triangle hit (0 on a miss).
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
        hits = self._package(t, prim, u, v, shape)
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
        O, D, TMIN, TMAX, shape = prepare_rays(origins, directions, tmin, tmax)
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
        p = np.asarray(prims)
        if p.dtype.kind not in "iu":
            raise TypeError(f"prims must be an integer array, got dtype {p.dtype}")
        try:
            p = np.ascontiguousarray(np.broadcast_to(p, shape), np.int64).reshape(-1)
        except ValueError:
            raise ValueError(f"prims of shape {p.shape} does not broadcast to the ray shape {shape}") from None
        if p.size and (p.min() < -1 or p.max() >= self.scene.n_triangles):
            raise ValueError(f"prims must lie in [-1, {self.scene.n_triangles}), got {p.min()}..{p.max()}")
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

    # ------------------------------------------------------------------ helpers
    def _query(self, mode, origins, directions, tmin, tmax, stats, threads):
        """Run a per-ray query (``CLOSEST``, ``ANY`` or ``COUNT``) over validated rays; returns the
        output arrays ``t, prim, u, v`` (``prim`` holds the count for ``COUNT``; unused ones are
        empty), the counters and the ray shape."""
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
        return t, prim, u, v, counters, shape

    def _run(self, mode, threads, *args):
        """Call the structure's ``query`` kernel with its layout arrays, in ``threads`` threads."""
        previous = _config.set_threads(threads)
        try:
            self.kernels.query(*self._kernel_args(), *args[:4], mode, *args[4:])
        finally:
            if threads is not None:
                _config.set_threads(previous)

    def _package(self, t, prim, u, v, shape):
        if self._normals is None:
            self._normals = np.ascontiguousarray(self.scene.normals())
        geom = np.empty(len(prim), np.int32)
        normal = np.empty((len(prim), 3))
        if len(prim):
            package_hits(prim, self._normals, self.scene.geom, u, v, geom, normal)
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
        scene = Scene(files["scene_vertices"], files["scene_faces"], files["scene_geom"], meta.get("names"))
        layout = {k: files[f"layout_{k}"] for k in fields}
    except KeyError as exc:
        raise ValueError(f"{path!r} is corrupt: missing array {exc}") from None
    return cls._from_saved(scene, meta["options"], layout, meta.get("build_seconds", float("nan")))
