"""Helpers shared by the structures' builders: triangle arrays in the storage precision."""

from __future__ import annotations

import numpy as np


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
    tris = np.ascontiguousarray(scene.vertices[scene.faces].reshape(-1, 9).astype(dtype))
    t64 = tris.astype(np.float64).reshape(-1, 3, 3)
    cross = np.cross(t64[:, 1] - t64[:, 0], t64[:, 2] - t64[:, 0])
    valid = (cross != 0).any(axis=1)
    return tris, valid


def triangle_boxes(tris):
    """(m, 3) lower and upper corners of each triangle (exact in the storage precision) as float64."""
    t = tris.astype(np.float64).reshape(-1, 3, 3)
    return t.min(axis=1), t.max(axis=1)
