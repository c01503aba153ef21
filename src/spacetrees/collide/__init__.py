"""Collision detection and distance between BVHs under rigid poses (OBB trees, Gottschalk et al. 1996).

``a`` and ``b`` are hierarchies from ``build(scene, "bvh", volume="obb" | "sphere" | "aabb")``: the same
trees the ray queries walk, with a volume fitted to every node (:mod:`spacetrees.bvh._volumes`). A
pair of nodes is pruned by its bounding spheres and, unless either tree is a sphere tree, by the
15-axis separating axis test of their oriented boxes (an ``"aabb"`` tree's boxes are oriented boxes
with the coordinate axes); leaves test their triangles exactly (Moller 1997). Triangles are the trees'
stored ones: build with ``dtype="float64"`` for answers exact to the scene's vertices.

Poses are 4x4 rigid transforms (rotation and translation, last row ``0 0 0 1``) placing each mesh in
the world; ``None`` is the identity.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import types

from .._config import run_in_threads, set_threads
from .._validate import as_float_array, check_choice
from ..bvh import BVH
from . import _entry, _pack, _traverse
from ._entry import RIGID_TOL

_EYE = np.eye(4)
_F8 = np.dtype(np.float64)
_NO_PAIRS = np.zeros((0, 2), np.int64)
_NO_PAIRS.flags.writeable = False  # shared by every empty result


class Collision(NamedTuple):
    """Result of :func:`collide`.

    Attributes
    ----------
    hit : bool
        Do the meshes meet?
    pairs : (k, 2) int64
        Intersecting triangles (scene index in ``a``, in ``b``): one pair for ``contacts="first"``,
        every pair, sorted, for ``"all"``; ``(0, 2)`` when there is no contact (one shared, read-only
        empty array).
    """

    hit: bool
    pairs: np.ndarray


class Distance(NamedTuple):
    """Result of :func:`distance`.

    Attributes
    ----------
    distance : float
        Smallest distance between the two meshes (0 when they meet; ``inf`` when one is empty).
    point_a, point_b : (3,) float64
        Closest points on ``a`` and on ``b``, in world coordinates (the same point when they meet).
    pairs : (1, 2) int64
        The triangles (of ``a``, of ``b``) the points lie on; ``(0, 2)`` when one mesh is empty.
    """

    distance: float
    point_a: np.ndarray
    point_b: np.ndarray
    pairs: np.ndarray


_MISS = Collision(False, _NO_PAIRS)

# ------------------------------------------------------------------ compiled entry points
# The Python API calls the compiled functions through their entry points for one fixed signature
# (trees as int64 buffers, poses as 2-D float64 arrays of any layout): no type dispatch per call, and
# one specialisation of every kernel. Compiled (or loaded from Numba's cache) on first use.
_BUF = types.Array(types.int64, 1, "C")
_POSE = types.Array(types.float64, 2, "A")
_FACES = types.Array(types.int64, 2, "C")
_SIGS = {"first_b": (_BUF, _BUF, _POSE), "all_b": (_BUF, _BUF, _POSE), "query": (_BUF, _BUF, _POSE, _POSE, _FACES, types.int64),
         "distance_ab": (_BUF, _BUF, _POSE, _POSE), "rigid": (_POSE,), "relative": (_POSE, _POSE)}
_NO_FACES = np.zeros((0, 3), np.int64)
_EP = {}
#: The entry points of :func:`collide`'s thin path, once compiled (a global read is the cheapest lookup).
_FIRST_B = _ALL_B = None


def _entry_point(name):
    """The entry point of the :mod:`._entry` kernel ``name`` for its one signature (:data:`_SIGS`)."""
    global _FIRST_B, _ALL_B
    try:
        return _EP[name]
    except KeyError:
        ep = _EP[name] = getattr(_entry, name).compile(_SIGS[name])
        if name == "first_b":
            _FIRST_B = ep
        elif name == "all_b":
            _ALL_B = ep
        return ep


def _packed(accel, name):
    """``(layout, buffer, volumes)`` of a tree: its :mod:`._pack` buffer, cached on it while its
    layout is unchanged (a refit or rebuild replaces the layout)."""
    if not isinstance(accel, BVH):
        raise TypeError(f"{name} must be a hierarchy from build(scene, 'bvh', volume=...), got {type(accel).__name__}")
    cached = accel.__dict__.get("_collide_pack")
    L = accel.layout
    if cached is not None and cached[0] is L:
        return cached
    if cached is not None and accel.options["volume"] == "aabb" and accel.__dict__.get("_volumes") is cached[2]:
        accel._volumes = None  # refitted boxes: the collision volumes were fitted to the old layout
    V = accel.volumes
    buf = _pack.pack(V.vrefs, V.spheres, V.obbs, L.tris, L.prim_ids, accel.options["volume"] != "sphere",
                     accel.scene.n_triangles)
    accel._collide_pack = (L, buf, V)
    return accel._collide_pack


def _pose(pose, name):
    """A pose as a 4x4 float64 array (``None``: the identity); rigidity is checked by the kernels."""
    if pose is None:
        return _EYE
    if type(pose) is np.ndarray and pose.dtype is _F8 and pose.shape == (4, 4):
        return pose
    arr = as_float_array(pose, name, allow_nonfinite=True)  # NaN is refused with the rigidity check
    if arr.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got {arr.shape}")
    return arr


def _bad_pose(code):
    name = "pose_a" if code == _entry.BAD_A else "pose_b"
    raise ValueError(f"{name} must be a finite rigid transform (orthonormal rotation with det +1, last row 0 0 0 1)")


def _hit(code, n_b):
    i, j = divmod(code, n_b)
    pairs = np.empty((1, 2), np.int64)
    pairs[0, 0] = i
    pairs[0, 1] = j
    return Collision(True, pairs)


def _collide_checked(a, b, pose_a, pose_b, contacts):
    """:func:`collide` with every argument checked (the path of first calls, odd inputs and errors)."""
    A = _packed(a, "a")[1]
    B = _packed(b, "b")[1]
    check_choice("contacts", contacts, ("first", "all"))
    pa = _pose(pose_a, "pose_a")
    pb = _pose(pose_b, "pose_b")
    first = contacts == "first"
    _entry_point("first_b" if first else "all_b")  # compiled (or loaded) now: the next call takes the thin path
    code, pairs = _entry_point("query")(A, B, pa, pb, _NO_FACES, _entry.FIRST if first else _entry.ALL)
    if first and code >= 0:
        return _hit(code, B[3])
    if code < _entry.MISS:
        _bad_pose(code)
    return _MISS if pairs is None else Collision(True, _sorted(pairs))


def _sorted(pairs):
    """Pairs sorted by the first column, then the second."""
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))] if len(pairs) > 1 else pairs


class Collider:
    """Two trees prepared for repeated collision queries: calling it with ``b``'s pose is the
    thinnest path from Python to the walk (what a planner's inner loop wants).

    ``Collider(a, b)(pose_b)`` answers as ``collide(a, b, pose_b=pose_b, contacts=contacts)``; the
    trees' buffers are prepared once (and again after a tree is refitted or rebuilt).

    Parameters
    ----------
    a, b : BVH
        Hierarchies from ``build(scene, "bvh", volume=...)``.
    contacts : {"first", "all"}

    Examples
    --------
    >>> import numpy as np, spacetrees as st
    >>> tet = st.Scene(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]), [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> a = st.build(tet, "bvh", volume="obb", dtype="float64")
    >>> hits = st.Collider(a, a)
    >>> far = np.eye(4); far[0, 3] = 5.0
    >>> bool(hits(np.eye(4)).hit), bool(hits(far).hit)
    (True, False)
    """

    __slots__ = ("a", "b", "contacts", "_la", "_lb", "_ba", "_bb", "_nb", "_first", "_all")

    def __init__(self, a, b, contacts="first"):
        self.a, self.b = a, b
        self.contacts = check_choice("contacts", contacts, ("first", "all"))
        self._first = _entry_point("first_b") if contacts == "first" else None
        self._all = _entry_point("all_b")
        self._refresh()

    def _refresh(self):
        self._la, self._ba = _packed(self.a, "a")[:2]
        self._lb, self._bb = _packed(self.b, "b")[:2]
        self._nb = int(self._bb[3])

    def __call__(self, pose_b=None, pose_a=None):
        """:class:`Collision` of ``a`` (at ``pose_a``, default identity) and ``b`` at ``pose_b``."""
        if pose_a is None and type(pose_b) is np.ndarray and pose_b.ndim == 2 and pose_b.dtype is _F8 \
                and self.a.layout is self._la and self.b.layout is self._lb:
            if self._first is not None:
                code = self._first(self._ba, self._bb, pose_b)
                if code == -1:
                    return _MISS
                if code >= 0:
                    return _hit(code, self._nb)
            else:
                code, pairs = self._all(self._ba, self._bb, pose_b)
                if code == -1:
                    return _MISS
                if code == 0:
                    return Collision(True, _sorted(pairs))
        elif self.a.layout is not self._la or self.b.layout is not self._lb:
            self._refresh()
        return _collide_checked(self.a, self.b, pose_a, pose_b, self.contacts)

    def distance(self, pose_b=None, pose_a=None):
        """:func:`distance` of the two trees."""
        return distance(self.a, self.b, pose_a, pose_b)


def collide(a, b, pose_a=None, pose_b=None, contacts="first"):
    """Do two meshes meet, and where?

    Parameters
    ----------
    a, b : BVH
        Hierarchies from ``build(scene, "bvh", volume="obb" | "sphere" | "aabb")``.
    pose_a, pose_b : (4, 4) float or None
        Rigid transforms placing ``a`` and ``b`` in the world (``None``: identity).
    contacts : {"first", "all"}
        Stop at the first intersecting pair of triangles, or report every pair.

    Returns
    -------
    Collision
        ``.hit`` and ``.pairs`` ((k, 2) int64, scene triangle indices of ``a`` and ``b``).

    Examples
    --------
    >>> import numpy as np, spacetrees as st
    >>> tet = st.Scene(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]), [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> a = st.build(tet, "bvh", volume="obb", dtype="float64")
    >>> shift = np.eye(4); shift[0, 3] = 0.5
    >>> hit = st.collide(a, a, pose_b=shift)
    >>> bool(hit.hit), hit.pairs.shape[1]
    (True, 2)
    """
    # the thin path: trees seen before (their buffers are cached on them, and dropped when a refit
    # replaces the layout) and a plain 2-D float64 pose of b (the compiled call checks it is 4x4 and rigid)
    if pose_a is None and type(pose_b) is np.ndarray and pose_b.ndim == 2 and pose_b.dtype is _F8:
        try:
            ba = a._collide_pack[1]
            bb = b._collide_pack[1]
            if contacts == "first":
                code = _FIRST_B(ba, bb, pose_b)
                if code == -1:
                    return _MISS
                if code >= 0:
                    return _hit(code, bb[3])
            elif contacts == "all":
                code, pairs = _ALL_B(ba, bb, pose_b)
                if code == -1:
                    return _MISS
                if code == 0:
                    return Collision(True, _sorted(pairs))
        except (AttributeError, TypeError):  # not packed yet, or that entry point not compiled yet
            pass
    return _collide_checked(a, b, pose_a, pose_b, contacts)


def distance(a, b, pose_a=None, pose_b=None):
    """Smallest distance between two meshes, with the closest points and their triangles.

    A first-contact search runs first (meshes that meet are at distance 0, with a point where an edge
    of one triangle crosses the other); otherwise, branch and bound over both trees: a pair of nodes is opened only while its lower bound (the gap
    of the bounding spheres and, for box trees, the largest gap along the boxes' six face axes and the
    line of their centres) is
    below the best triangle distance found, children nearest first.

    Parameters
    ----------
    a, b : BVH
        Hierarchies from ``build(scene, "bvh", volume=...)``.
    pose_a, pose_b : (4, 4) float or None
        Rigid transforms placing ``a`` and ``b`` in the world.

    Returns
    -------
    Distance
        ``.distance``, ``.point_a``, ``.point_b`` (world coordinates), ``.pairs`` ((1, 2) int64).
    """
    A = _packed(a, "a")[1]
    B = _packed(b, "b")[1]
    code, d, x, y, i, j = _entry_point("distance_ab")(A, B, _pose(pose_a, "pose_a"), _pose(pose_b, "pose_b"))
    if code < _entry.MISS:
        _bad_pose(code)
    pairs = np.array([[i, j]], np.int64) if i >= 0 else np.zeros((0, 2), np.int64)
    return Distance(float(d), x, y, pairs)


def _poses(poses, name):
    arr = as_float_array(poses, name)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ValueError(f"{name} must have shape (n, 4, 4), got {arr.shape}")
    R = arr[:, :3, :3]
    err = np.abs(np.einsum("nki,nkj->nij", R, R) - np.eye(3)).max(axis=(1, 2)) if len(arr) else np.zeros(0)
    bad = (err > RIGID_TOL) | (np.linalg.det(R) <= 0) | np.any(arr[:, 3] != [0.0, 0.0, 0.0, 1.0], axis=1)
    if bad.any():
        raise ValueError(f"{name} must hold rigid transforms (pose {int(np.flatnonzero(bad)[0])} is not: orthonormal "
                         "rotation with det +1, last row 0 0 0 1)")
    return arr


def collide_many(a, b, poses_b, pose_a=None, *, threads=None):
    """Does ``b`` meet ``a`` at each of many poses? (What a motion planner asks.) Poses in parallel.

    Parameters
    ----------
    a, b : BVH
        Hierarchies from ``build(scene, "bvh", volume=...)``.
    poses_b : (n, 4, 4) float
        Rigid poses of ``b`` in the world.
    pose_a : (4, 4) float or None
        Pose of ``a`` (the same for every query).
    threads : int or None
        Threads for this call (``None``: Numba's current thread count); ranges of poses run on a
        thread pool over the serial, ``nogil`` walk.

    Returns
    -------
    (n,) bool
    """
    A = _packed(a, "a")[1]
    B = _packed(b, "b")[1]
    P = _poses(poses_b, "poses_b")
    pa = _pose(pose_a, "pose_a")
    if _entry_point("rigid")(pa):
        _bad_pose(_entry.BAD_A)
    inv = np.eye(4)
    inv[:3, :3] = pa[:3, :3].T
    inv[:3, 3] = -pa[:3, :3].T @ pa[:3, 3]
    rel = inv @ P
    Rs = np.ascontiguousarray(rel[:, :3, :3])
    ts = np.ascontiguousarray(rel[:, :3, 3])
    out = np.zeros(len(P), np.bool_)
    if threads is not None:  # checked as everywhere else; the poses run on that many Python threads
        set_threads(set_threads(threads))

    def part(lo, hi):
        _traverse.collide_poses(A, B, Rs, ts, out, lo, hi)

    run_in_threads(part, len(P), threads, min_rows=16)
    return out


def self_collide(a, contacts="all"):
    """Pairs of triangles of one mesh that intersect, triangles sharing a vertex excluded (cloth-like use).

    Parameters
    ----------
    a : BVH
        Hierarchy from ``build(scene, "bvh", volume=...)``.
    contacts : {"first", "all"}

    Returns
    -------
    Collision
        ``.pairs`` ((k, 2) int64) with the smaller scene index first, sorted.
    """
    L, A, _ = _packed(a, "a")
    check_choice("contacts", contacts, ("first", "all"))
    faces = a.__dict__.get("_stored_faces")
    if faces is None or faces[0] is not L:
        faces = a._stored_faces = (L, np.ascontiguousarray(np.asarray(a.scene.faces, np.int64)[L.prim_ids]))
    first = contacts == "first"
    code, pairs = _entry_point("query")(A, A, _EYE, _EYE, faces[1], _entry.SELF | (_entry.FIRST if first else 0))
    if first and code >= 0:
        i, j = divmod(code, A[3])
        return Collision(True, np.array([[min(i, j), max(i, j)]], np.int64))
    return _MISS if pairs is None else Collision(True, _sorted(pairs))


def brute_collide(a, b, pose_a=None, pose_b=None):
    """The oracle of ``collide(..., contacts="all")``: every triangle of ``a`` against every triangle
    of ``b`` whose box meets its box (a sweep over x, no hierarchy), the same exact test. Sorted pairs."""
    A = _packed(a, "a")[1]
    B = _packed(b, "b")[1]
    R, t = _rel_numpy(pose_a, pose_b)
    sweep, order = _sweep(B, R, t)
    counts = np.zeros(int(A[1]), np.int64)
    out = np.zeros((0, 2), np.int64)
    _traverse.brute_pairs(A, B, R, t, sweep, order, counts, out, False)
    out = np.zeros((int(counts.sum()), 2), np.int64)
    _traverse.brute_pairs(A, B, R, t, sweep, order, counts, out, True)
    return out[np.lexsort((out[:, 1], out[:, 0]))]


def brute_distance(a, b, pose_a=None, pose_b=None, cutoff=np.inf):
    """The oracle of :func:`distance`: the smallest triangle/triangle distance over every pair whose
    boxes are within ``cutoff`` (every pair with the default), no hierarchy."""
    A = _packed(a, "a")[1]
    B = _packed(b, "b")[1]
    R, t = _rel_numpy(pose_a, pose_b)
    sweep, order = _sweep(B, R, t)
    out = np.empty(int(A[1]))
    _traverse.brute_distance(A, B, R, t, sweep, order, float(cutoff), out)
    return float(out.min()) if len(out) else np.inf


def _sweep(buf, R, t):
    """Boxes ``(m, 6)`` of a tree's triangles placed by ``R, t``, padded so that they contain the
    kernels' own transformed vertices (rounding differs), and their order by low x."""
    tris = _pack.views(buf)[3].reshape(-1, 3, 3)
    p = tris @ R.T + t
    pad = 1e-12 * (1.0 + (np.abs(p).max() if p.size else 0.0))
    sweep = np.ascontiguousarray(np.concatenate([p.min(axis=1) - pad, p.max(axis=1) + pad], axis=1))
    return sweep, np.argsort(sweep[:, 0], kind="stable")


def _rel_numpy(pose_a, pose_b):
    code, R, t = _entry_point("relative")(_pose(pose_a, "pose_a"), _pose(pose_b, "pose_b"))
    if code:
        _bad_pose(-1 - code)
    return R, t
