"""Floating-point error bounds shared by every kernel: the unit roundoff, ``gamma(n)`` of Higham
(*Accuracy and Stability of Numerical Algorithms*, 2002), the conservative far-distance scale of Ize
("Robust BVH Ray Traversal", JCGT 2(2), 2013), and the widening of a ray's distances by its rounding slack.
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel

#: Unit roundoff of float64.
EPS = 2.0**-53
#: ``gamma(3) = 3 eps / (1 - 3 eps)``: relative error bound of three roundings.
GAMMA3 = 3 * EPS / (1 - 3 * EPS)
#: Ize (2013): scale on the far slab distance that makes the float64 slab test conservative.
SLAB_SCALE = 1.0 + 2.0 * GAMMA3
#: Relative rounding bound of a plane distance ``(p - o) * (1/d)`` (three roundings, with margin).
REL = 1e-15
INF = np.inf


@inline_kernel
def widen(t, slack):
    """``t`` enlarged by ``2*gamma(3)`` of its magnitude (Ize 2013) plus the ray's absolute ``slack``
    (see :func:`ray_slack`)."""
    if t < INF:
        return t + abs(t) * (2.0 * GAMMA3) + slack
    return t


@inline_kernel
def t_err(t, slack):
    """Absolute error bound of a computed plane/box distance ``t`` (0 for infinite ``t``)."""
    if t > -INF and t < INF:
        return abs(t) * REL + slack
    return 0.0
