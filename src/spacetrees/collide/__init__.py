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

from .._config import kernel, run_in_threads, set_threads
from .._validate import as_float_array, check_choice
from ..bvh import BVH
from . import _traverse

#: Largest deviation of ``R^T R`` from the identity accepted in a rigid pose.
RIGID_TOL = 1e-6
_EYE = np.eye(4)
_NO_FACES = np.zeros((0, 3), np.int64)


class Collision(NamedTuple):
    """Result of :func:`collide`.

    Attributes
    ----------
    hit : bool
        Do the meshes meet?
    pairs : (k, 2) int64
        Intersecting triangles (scene index in ``a``, in ``b``): one pair for ``contacts="first"``,
        every pair, sorted, for ``"all"``; ``(0, 2)`` when there is no contact.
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


@kernel
def _rigid(P):
    """0 when ``P`` is a finite 4x4 rigid transform, else 1."""
    for i in range(4):
        for j in range(4):
            if not np.isfinite(P[i, j]):
                return 1
    if P[3, 0] != 0.0 or P[3, 1] != 0.0 or P[3, 2] != 0.0 or P[3, 3] != 1.0:
        return 1
    for i in range(3):
        for j in range(3):
            s = P[0, i] * P[0, j] + P[1, i] * P[1, j] + P[2, i] * P[2, j]
            if abs(s - (1.0 if i == j else 0.0)) > RIGID_TOL:
                return 1
    det = (P[0, 0] * (P[1, 1] * P[2, 2] - P[1, 2] * P[2, 1]) - P[0, 1] * (P[1, 0] * P[2, 2] - P[1, 2] * P[2, 0])
           + P[0, 2] * (P[1, 0] * P[2, 1] - P[1, 1] * P[2, 0]))
    return 0 if det > 0.0 else 1


@kernel
def _relative(pa, pb):
    """``(code, R, t)``: ``b``'s pose in ``a``'s frame (``pa^-1 pb``); code 1/2 names a bad pose."""
    R = np.empty((3, 3))
    t = np.empty(3)
    if _rigid(pa):
        return 1, R, t
    if _rigid(pb):
        return 2, R, t
    for i in range(3):
        for j in range(3):
            R[i, j] = pa[0, i] * pb[0, j] + pa[1, i] * pb[1, j] + pa[2, i] * pb[2, j]
        t[i] = (pa[0, i] * (pb[0, 3] - pa[0, 3]) + pa[1, i] * (pb[1, 3] - pa[1, 3])
                + pa[2, i] * (pb[2, 3] - pa[2, 3]))
    return 0, R, t


@kernel
def _collide(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, pa, pb, use_obb, first):
    code, R, t = _relative(pa, pb)
    if code:
        return code, np.empty((0, 2), np.int64)
    return 0, _traverse.collide_one(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, R, t,
                                    use_obb, first, _NO_FACES, False, True)


@kernel
def _distance(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, pa, pb, use_obb):
    code, R, t = _relative(pa, pb)
    x = np.zeros(3)
    y = np.zeros(3)
    if code:
        return code, np.inf, x, y, -1, -1
    d, p, q, i, j = _traverse.touching(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b, ids_b, R, t,
                                       use_obb)
    if i < 0:  # apart: branch and bound
        d, p, q, i, j = _traverse.distance_trees(vrefs_a, sph_a, obb_a, tris_a, ids_a, vrefs_b, sph_b, obb_b, tris_b,
                                                 ids_b, R, t, use_obb)
    for k in range(3):  # back to the world
        x[k] = pa[k, 0] * p[0] + pa[k, 1] * p[1] + pa[k, 2] * p[2] + pa[k, 3]
        y[k] = pa[k, 0] * q[0] + pa[k, 1] * q[1] + pa[k, 2] * q[2] + pa[k, 3]
    return 0, d, x, y, i, j


def _tree(accel, name):
    """The arrays a collision query reads from a BVH (cached on it while its layout is unchanged)."""
    cached = accel.__dict__.get("_collide_cache") if isinstance(accel, BVH) else None
    if cached is not None and cached[0][3] is accel.layout.tris and cached[0][0] is accel.volumes.vrefs:
        return cached
    if not isinstance(accel, BVH):
        raise TypeError(f"{name} must be a hierarchy from build(scene, 'bvh', volume=...), got {type(accel).__name__}")
    V, L = accel.volumes, accel.layout
    arrays = (V.vrefs, V.spheres, V.obbs, L.tris, L.prim_ids)
    accel._collide_cache = (arrays, accel.options["volume"] != "sphere")
    return accel._collide_cache


def _pose(pose, name):
    if pose is None:
        return _EYE
    if type(pose) is np.ndarray and pose.dtype == np.float64 and pose.shape == (4, 4):
        return pose
    arr = as_float_array(pose, name, allow_nonfinite=True)  # NaN is refused with the rigidity check
    if arr.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got {arr.shape}")
    return arr


def _bad_pose(code):
    name = "pose_a" if code == 1 else "pose_b"
    raise ValueError(f"{name} must be a finite rigid transform (orthonormal rotation with det +1, last row 0 0 0 1)")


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
    A, obb_a = _tree(a, "a")
    B, obb_b = _tree(b, "b")
    first = contacts == "first"
    if not first:
        check_choice("contacts", contacts, ("first", "all"))
    code, pairs = _traverse_call(A, B, _pose(pose_a, "pose_a"), _pose(pose_b, "pose_b"), obb_a and obb_b, first)
    if code:
        _bad_pose(code)
    if not first and len(pairs) > 1:
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    return Collision(len(pairs) > 0, pairs)


def _traverse_call(A, B, pa, pb, use_obb, first):
    return _collide(A[0], A[1], A[2], A[3], A[4], B[0], B[1], B[2], B[3], B[4], pa, pb, use_obb, first)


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
    A, obb_a = _tree(a, "a")
    B, obb_b = _tree(b, "b")
    code, d, x, y, i, j = _distance(A[0], A[1], A[2], A[3], A[4], B[0], B[1], B[2], B[3], B[4],
                                    _pose(pose_a, "pose_a"), _pose(pose_b, "pose_b"), obb_a and obb_b)
    if code:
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
    A, obb_a = _tree(a, "a")
    B, obb_b = _tree(b, "b")
    P = _poses(poses_b, "poses_b")
    pa = _pose(pose_a, "pose_a")
    if _rigid(pa):
        _bad_pose(1)
    inv = np.eye(4)
    inv[:3, :3] = pa[:3, :3].T
    inv[:3, 3] = -pa[:3, :3].T @ pa[:3, 3]
    rel = inv @ P
    Rs = np.ascontiguousarray(rel[:, :3, :3])
    ts = np.ascontiguousarray(rel[:, :3, 3])
    out = np.zeros(len(P), np.bool_)
    if threads is not None:  # checked as everywhere else; the poses run on that many Python threads
        set_threads(set_threads(threads))
    use_obb = obb_a and obb_b

    def part(lo, hi):
        _traverse.collide_poses(*A, *B, Rs, ts, use_obb, _NO_FACES, out, lo, hi)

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
    A, use_obb = _tree(a, "a")
    check_choice("contacts", contacts, ("first", "all"))
    faces = a.__dict__.get("_stored_faces")
    if faces is None or len(faces) != len(A[4]):
        faces = np.ascontiguousarray(np.asarray(a.scene.faces, np.int64)[A[4]])
        a._stored_faces = faces
    pairs = _traverse.collide_one(*A, *A, np.eye(3), np.zeros(3), use_obb, contacts == "first", faces, True, True)
    if len(pairs) > 1:
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    return Collision(len(pairs) > 0, pairs)


def brute_collide(a, b, pose_a=None, pose_b=None):
    """The oracle of ``collide(..., contacts="all")``: every triangle of ``a`` against every triangle
    of ``b`` whose box meets its box (a sweep over x, no hierarchy), the same exact test. Sorted pairs."""
    A, _ = _tree(a, "a")
    B, _ = _tree(b, "b")
    R, t = _rel_numpy(pose_a, pose_b)
    counts = np.zeros(len(A[3]), np.int64)
    out = np.zeros((0, 2), np.int64)
    _traverse.brute_pairs(A[3], A[4], B[3], B[4], R, t, counts, out, False)
    out = np.zeros((int(counts.sum()), 2), np.int64)
    _traverse.brute_pairs(A[3], A[4], B[3], B[4], R, t, counts, out, True)
    return out[np.lexsort((out[:, 1], out[:, 0]))]


def brute_distance(a, b, pose_a=None, pose_b=None, cutoff=np.inf):
    """The oracle of :func:`distance`: the smallest triangle/triangle distance over every pair whose
    boxes are within ``cutoff`` (every pair with the default), no hierarchy."""
    A, _ = _tree(a, "a")
    B, _ = _tree(b, "b")
    R, t = _rel_numpy(pose_a, pose_b)
    out = np.empty(len(A[3]))
    _traverse.brute_distance(A[3], B[3], R, t, float(cutoff), out)
    return float(out.min()) if len(out) else np.inf


def _rel_numpy(pose_a, pose_b):
    code, R, t = _relative(_pose(pose_a, "pose_a"), _pose(pose_b, "pose_b"))
    if code:
        _bad_pose(code)
    return R, t
