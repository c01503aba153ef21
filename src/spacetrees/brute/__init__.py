"""``brute``: every ray against every triangle. The compiled oracle that all structures are checked against."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..accel import Accelerator, INSIDE_QUERIES, POINT_QUERIES, RAY_QUERIES
from .._kernels.frustums import cull_triangles
from .._kernels.triangles import triangle_arrays, valid_triangles
from . import _points, _traverse


class BruteLayout(NamedTuple):
    """Arrays of the brute-force "structure".

    Attributes
    ----------
    tris : (m, 9) float32 or float64
        Every triangle of the scene, in scene order (degenerate ones included; they never hit).
    """

    tris: np.ndarray


class Brute(Accelerator):
    """Test every ray against every triangle (O(n·m)); exact reference for the other structures."""

    NAME = "brute"
    #: Point queries through :mod:`._points` (closest point, distance, winding number).
    CAPABILITIES = RAY_QUERIES | POINT_QUERIES | INSIDE_QUERIES | {"frustum"}
    point_kernels = _points
    OPTIONS = {"dtype": "float64"}
    Layout = BruteLayout
    kernels = _traverse

    def _build(self, scene, options):
        tris, _ = triangle_arrays(scene, self.dtype)
        self.layout = BruteLayout(tris)

    def _kernel_args(self):
        return (self.layout.tris,)

    def _frustum_cull(self, planes, tol, exact, mark, counters):
        """Every (non-degenerate) triangle against the planes: the baseline that hierarchies beat."""
        tris, ids = self._valid()
        cull_triangles(planes, tris, ids, tol, exact, mark, counters)

    def _valid(self):
        if getattr(self, "_valid_tris", None) is None:
            self._valid_tris = valid_triangles(self.scene, self.dtype)
        return self._valid_tris

    def _restore(self):
        if self.layout.tris.ndim != 2 or self.layout.tris.shape[1] != 9:
            raise ValueError("corrupt brute structure: tris must be (m, 9)")

    def _info(self):
        return {"depth": 0, "nodes": 0, "leaves": 1}
