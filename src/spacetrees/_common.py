"""Helpers shared by the structures' builders: triangle arrays in the storage precision."""

from __future__ import annotations

import numpy as np

from ._config import kernel


@kernel
def _gather(verts, faces, tris, valid):
    for j in range(faces.shape[0]):
        for c in range(3):
            for q in range(3):
                tris[j, 3 * c + q] = verts[faces[j, c], q]
        # degenerate after rounding: zero cross product in float64 (exact zero test)
        ax = np.float64(tris[j, 3]) - np.float64(tris[j, 0])
        ay = np.float64(tris[j, 4]) - np.float64(tris[j, 1])
        az = np.float64(tris[j, 5]) - np.float64(tris[j, 2])
        bx = np.float64(tris[j, 6]) - np.float64(tris[j, 0])
        by = np.float64(tris[j, 7]) - np.float64(tris[j, 1])
        bz = np.float64(tris[j, 8]) - np.float64(tris[j, 2])
        cx = ay * bz - az * by
        cy = az * bx - ax * bz
        cz = ax * by - ay * bx
        valid[j] = cx != 0.0 or cy != 0.0 or cz != 0.0


@kernel
def _boxes(tris, lo, hi):
    for j in range(tris.shape[0]):
        for q in range(3):
            a = np.float64(tris[j, q])
            b = np.float64(tris[j, 3 + q])
            c = np.float64(tris[j, 6 + q])
            lo[j, q] = min(a, min(b, c))
            hi[j, q] = max(a, max(b, c))


def triangle_arrays(scene, dtype):
    """Triangles of ``scene`` in the storage precision, with degenerate ones flagged.

    Returns
    -------
    tris : (m, 9) dtype
        ``v0, v1, v2`` per triangle, rounded to ``dtype``.
    valid : (m,) bool
        False for triangles with zero area (after rounding) or repeated vertices: they can never be
        hit by the watertight test, so structures leave them out.
    """
    verts = np.ascontiguousarray(scene.vertices.astype(dtype))
    m = scene.n_triangles
    tris = np.empty((m, 9), dtype)
    valid = np.empty(m, np.bool_)
    if m:
        _gather(verts, scene.faces, tris, valid)
    return tris, valid


def triangle_boxes(tris):
    """(m, 3) lower and upper corners of each triangle (exact in the storage precision) as float64."""
    m = tris.shape[0]
    lo = np.empty((m, 3))
    hi = np.empty((m, 3))
    if m:
        _boxes(np.ascontiguousarray(tris), lo, hi)
    return lo, hi
