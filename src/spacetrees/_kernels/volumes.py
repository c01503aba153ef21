"""Bounding volumes: the conservative ray/box slab test (Ize, "Robust BVH Ray Traversal", JCGT 2(2),
2013: ``tfar *= 1 + 2*gamma(3)``), with NaNs from ``0 * inf`` (a ray lying in a box face) dropped by
the comparison order. Spheres and oriented boxes come next to it.
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel
from .floats import SLAB_SCALE, widen


@inline_kernel
def slab_axis(lo, hi, o, inv, t0, t1, slack):
    """One axis of the slab test: the interval ``[t0, t1]`` clipped to the slab ``lo <= x <= hi`` of a
    ray with origin ``o`` and reciprocal direction ``inv`` on that axis, the far distance scaled by
    ``1 + 2 gamma(3)`` and widened by ``slack`` (Ize 2013). A NaN from ``0 * inf`` (the ray lies in a
    face of the slab) fails both comparisons and leaves the interval unchanged."""
    if inv >= 0.0:
        a = (lo - o) * inv
        b = (hi - o) * inv
    else:
        a = (hi - o) * inv
        b = (lo - o) * inv
    b = b * SLAB_SCALE + slack
    if a > t0:
        t0 = a
    if b < t1:
        t1 = b
    return t0, t1


@inline_kernel
def slab(bounds, k, ox, oy, oz, ix, iy, iz, tmin, tmax, slack):
    """Conservative ray/box test against row ``k`` of ``bounds`` (Ize 2013).

    Parameters
    ----------
    bounds : (n, 6) float
        Boxes as ``lox, loy, loz, hix, hiy, hiz``.
    k : int
        Row.
    ox, oy, oz : float
        Ray origin.
    ix, iy, iz : float
        Reciprocal of the direction (``1/±0.0 = ±inf``).
    tmin, tmax : float
        Interval of the ray.
    slack : float
        Absolute widening of ``tmax`` (:func:`ray_slack`; 0 for a strict test).

    Returns
    -------
    hit : bool
    tnear : float
        Entry distance (``>= tmin``) when ``hit``.
    """
    t0, t1 = slab_axis(np.float64(bounds[k, 0]), np.float64(bounds[k, 3]), ox, ix, tmin, widen(tmax, slack), slack)
    t0, t1 = slab_axis(np.float64(bounds[k, 1]), np.float64(bounds[k, 4]), oy, iy, t0, t1, slack)
    t0, t1 = slab_axis(np.float64(bounds[k, 2]), np.float64(bounds[k, 5]), oz, iz, t0, t1, slack)
    return t0 <= t1, t0


@kernel
def ray_interval_box(lo, hi, ox, oy, oz, ix, iy, iz, tmin, tmax, slack):
    """Like :func:`slab` for one box given as two 3-tuples; returns ``(hit, tnear, tfar)``."""
    t0, t1 = slab_axis(lo[0], hi[0], ox, ix, tmin, widen(tmax, slack), slack)
    t0, t1 = slab_axis(lo[1], hi[1], oy, iy, t0, t1, slack)
    t0, t1 = slab_axis(lo[2], hi[2], oz, iz, t0, t1, slack)
    return t0 <= t1, t0, t1
