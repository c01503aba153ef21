"""Bounding volumes: the conservative ray/box slab test (Ize, "Robust BVH Ray Traversal", JCGT 2(2),
2013: ``tfar *= 1 + 2*gamma(3)``), with NaNs from ``0 * inf`` (a ray lying in a box face) dropped by
the comparison order. Spheres and oriented boxes come next to it.
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel
from .floats import SLAB_SCALE, widen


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
    if ix >= 0.0:
        a = (np.float64(bounds[k, 0]) - ox) * ix
        b = (np.float64(bounds[k, 3]) - ox) * ix
    else:
        a = (np.float64(bounds[k, 3]) - ox) * ix
        b = (np.float64(bounds[k, 0]) - ox) * ix
    t0 = tmin
    t1 = widen(tmax, slack)
    b = b * SLAB_SCALE + slack
    if a > t0:
        t0 = a
    if b < t1:
        t1 = b
    if iy >= 0.0:
        a = (np.float64(bounds[k, 1]) - oy) * iy
        b = (np.float64(bounds[k, 4]) - oy) * iy
    else:
        a = (np.float64(bounds[k, 4]) - oy) * iy
        b = (np.float64(bounds[k, 1]) - oy) * iy
    b = b * SLAB_SCALE + slack
    if a > t0:
        t0 = a
    if b < t1:
        t1 = b
    if iz >= 0.0:
        a = (np.float64(bounds[k, 2]) - oz) * iz
        b = (np.float64(bounds[k, 5]) - oz) * iz
    else:
        a = (np.float64(bounds[k, 5]) - oz) * iz
        b = (np.float64(bounds[k, 2]) - oz) * iz
    b = b * SLAB_SCALE + slack
    if a > t0:
        t0 = a
    if b < t1:
        t1 = b
    return t0 <= t1, t0


@kernel
def ray_interval_box(lo, hi, ox, oy, oz, ix, iy, iz, tmin, tmax, slack):
    """Like :func:`slab` for one box given as two 3-tuples; returns ``(hit, tnear, tfar)``."""
    t0 = tmin
    t1 = widen(tmax, slack)
    for axis in range(3):
        if axis == 0:
            o, inv, l, h = ox, ix, lo[0], hi[0]
        elif axis == 1:
            o, inv, l, h = oy, iy, lo[1], hi[1]
        else:
            o, inv, l, h = oz, iz, lo[2], hi[2]
        if inv >= 0.0:
            a = (l - o) * inv
            b = (h - o) * inv
        else:
            a = (h - o) * inv
            b = (l - o) * inv
        b = b * SLAB_SCALE + slack
        if a > t0:
            t0 = a
        if b < t1:
            t1 = b
    return t0 <= t1, t0, t1
