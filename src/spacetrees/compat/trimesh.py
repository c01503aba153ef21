"""``trimesh``'s ray and proximity queries answered by spacetrees: a drop-in for ``mesh.ray`` and for
``trimesh.proximity.closest_point`` / ``signed_distance``.

>>> import trimesh
>>> from spacetrees.compat.trimesh import RayMeshIntersector, closest_point, signed_distance
>>> mesh = trimesh.creation.icosphere()
>>> mesh.ray = RayMeshIntersector(mesh)          # mesh.contains, mesh.ray.intersects_* now use spacetrees
>>> mesh.ray.intersects_first([[0, 0, -5]], [[0, 0, 1]]).shape
(1,)
>>> bool(mesh.contains([[0, 0, 0]])[0])
True
>>> closest, distance, triangle_id = closest_point(mesh, [[0.0, 0.0, 2.0]])
>>> round(float(distance[0]), 3), round(float(signed_distance(mesh, [[0.0, 0.0, 0.0]])[0]), 3) > 0.9
(1.0, True)

The structure (a float64 BVH by default) is built on first use and cached on the mesh (in trimesh's
own cache, so it is rebuilt when the mesh changes). Results follow ``trimesh.ray.ray_triangle`` (the
exact reference implementation) and ``ray_pyembree``: the same return types, shapes and orders
(hits grouped by ray, nearest first), ``-1`` for no hit, typed empty arrays for no rays. Differences,
all of them deliberate: hits are exact (watertight float64 test, no ``tol.zero`` slack, no hits
behind the origin), ``max_hits`` counts distinct triangles along the ray, and ``contains_points``
uses the generalized winding number instead of ray parity (so it is robust at edges and vertices; on
an open mesh it warns).
"""

from __future__ import annotations

import numpy as np

from .._validate import as_float_array, check_int
from ..accel import build

_KEY = "spacetrees_accel"


def _accel(mesh, structure="bvh", dtype="float64"):
    """The spacetrees structure over ``mesh``, built once and kept in the mesh's cache."""
    key = f"{_KEY}_{structure}_{dtype}"
    cache = getattr(mesh, "_cache", None)
    accel = cache[key] if cache is not None else None
    if accel is None:
        from ..scene import Scene

        accel = build(Scene(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)), structure,
                      dtype=dtype)
        if cache is not None:
            cache[key] = accel
    return accel


def _rays(ray_origins, ray_directions):
    O = as_float_array(ray_origins, "ray_origins", ndim=2, last_dim=3)
    D = as_float_array(ray_directions, "ray_directions", ndim=2, last_dim=3)
    if O.shape != D.shape:
        raise ValueError(f"ray_origins {O.shape} and ray_directions {D.shape} must have the same shape")
    return O, D


class RayMeshIntersector:
    """Ray queries on a trimesh mesh, usable as ``mesh.ray`` (same methods as
    ``trimesh.ray.ray_triangle.RayMeshIntersector`` and ``ray_pyembree.RayMeshIntersector``).

    Parameters
    ----------
    mesh : trimesh.Trimesh
    structure : str
        The spacetrees structure to build (default ``"bvh"``; any of :func:`spacetrees.structures`).
    dtype : {"float64", "float32"}
        Its storage precision (default float64: exact on large coordinates, unlike Embree's float32).
    """

    def __init__(self, mesh, structure="bvh", dtype="float64"):
        self.mesh = mesh
        self.structure = structure
        self.dtype = dtype

    @property
    def accel(self):
        """The spacetrees structure (built on first use, cached on the mesh)."""
        return _accel(self.mesh, self.structure, self.dtype)

    def intersects_id(self, ray_origins, ray_directions, multiple_hits=True, max_hits=20, return_locations=False,
                      **kwargs):
        """Triangles hit by each ray.

        Parameters
        ----------
        ray_origins, ray_directions : (m, 3) float
        multiple_hits : bool
            Every hit along each ray (nearest first, at most ``max_hits``), or only the first.
        max_hits : int
            Most hits reported per ray.
        return_locations : bool
            Also return the hit points.

        Returns
        -------
        index_tri : (h,) int64
        index_ray : (h,) int64
        locations : (h, 3) float64
            Only when ``return_locations``. With locations, hits of one ray at the same point (a ray
            through an edge meets both triangles there) are reported once, as trimesh does.
        """
        O, D = _rays(ray_origins, ray_directions)
        if multiple_hits:
            check_int("max_hits", max_hits, 1)
            every = self.accel.intersect_all(O, D)
            ray, tri, t = every.ray, every.prim, every.t
            if len(ray):
                start = np.searchsorted(ray, ray, side="left")
                keep = np.arange(len(ray)) - start < int(max_hits)
                ray, tri, t = ray[keep], tri[keep], t[keep]
        else:
            hits = self.accel.intersect(O, D)
            ray = np.flatnonzero(hits.prim >= 0).astype(np.int64)
            tri = hits.prim[ray]
            t = hits.t[ray]
        index_tri = np.asarray(tri, np.int64)
        index_ray = np.asarray(ray, np.int64)
        if not return_locations:
            return index_tri, index_ray
        locations = O[index_ray] + t[:, None] * D[index_ray] if len(index_ray) else np.zeros((0, 3))
        if len(index_ray) > 1:
            from trimesh import grouping

            unique = np.sort(grouping.unique_rows(np.column_stack((locations, index_ray)))[0])
            index_tri, index_ray, locations = index_tri[unique], index_ray[unique], locations[unique]
        return index_tri, index_ray, locations

    def intersects_location(self, ray_origins, ray_directions, multiple_hits=True, **kwargs):
        """Hit points: ``(locations (h, 3), index_ray (h,), index_tri (h,))`` (see :meth:`intersects_id`)."""
        index_tri, index_ray, locations = self.intersects_id(ray_origins, ray_directions, multiple_hits=multiple_hits,
                                                             return_locations=True, **kwargs)
        return locations, index_ray, index_tri

    def intersects_first(self, ray_origins, ray_directions, **kwargs):
        """Index of the first triangle each ray hits, ``-1`` for none: ``(m,)`` int64."""
        O, D = _rays(ray_origins, ray_directions)
        return np.asarray(self.accel.intersect(O, D).prim, np.int64)

    def intersects_any(self, ray_origins, ray_directions, **kwargs):
        """Whether each ray hits the mesh: ``(m,)`` bool."""
        O, D = _rays(ray_origins, ray_directions)
        return np.asarray(self.accel.occluded(O, D), bool)

    def contains_points(self, points):
        """Whether each point is inside the mesh: ``(n,)`` bool, by the generalized winding number
        (:meth:`spacetrees.Accelerator.contains`; warns on an open mesh)."""
        P = as_float_array(points, "points", ndim=2, last_dim=3)
        return np.asarray(self.accel.contains(P), bool)


def closest_point(mesh, points):
    """``trimesh.proximity.closest_point``: the closest point of ``mesh`` to each point.

    Returns
    -------
    closest : (m, 3) float64
    distance : (m,) float64
    triangle_id : (m,) int64
        Among equally near triangles the smallest index.
    """
    P = as_float_array(points, "points", ndim=2, last_dim=3)
    near = _accel(mesh).closest_point(P)
    return near.points, near.distance, near.prim


def signed_distance(mesh, points):
    """``trimesh.proximity.signed_distance``: **positive inside** the mesh, negative outside (trimesh's
    sign convention, the opposite of :meth:`spacetrees.Accelerator.signed_distance`); points within
    ``trimesh.tol.merge`` of the surface get a positive distance, as in trimesh. ``(m,)`` float64."""
    from trimesh.constants import tol

    P = as_float_array(points, "points", ndim=2, last_dim=3)
    accel = _accel(mesh)
    d = accel.closest_point(P).distance
    inside = accel.contains(P) | (d < tol.merge)
    return np.where(inside, d, -d)
