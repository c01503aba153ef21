"""Planes and splits: the robust split of a ray's parametric interval at an axis-aligned plane, shared by
the structures that cut space with planes (k-d tree, octree).

Both structures cut space with axis-aligned planes and may list one triangle in several leaves. The
ray's parametric interval ``[tn, tf]`` in a node is split at the plane crossing
``ts = (p - o) / d`` (Havran, "Heuristic Ray Shooting Algorithms", PhD thesis, 2000, ch. 4: the
near/far child order), with three robustness rules:

* a zero direction component (``+0.0`` or ``-0.0``) means the ray is parallel to the plane: only the
  side holding the origin is visited, both sides when the origin lies *in* the plane;
* an origin exactly on the plane gives ``ts = 0`` (never ``0 * inf = NaN``);
* both child intervals are widened by the rounding error of ``ts`` plus the ray's absolute slack
  (:func:`spacetrees._kernels.rays.ray_slack`), so a ray grazing a plane visits both sides rather than
  neither.
"""

from __future__ import annotations

from .._config import inline_kernel
from .floats import t_err


@inline_kernel
def plane_split(o, d, inv, p, tn, tf, slack):
    """Split a ray's interval ``[tn, tf]`` at the axis-aligned plane ``x = p``.

    Parameters
    ----------
    o, d, inv : float
        Origin, direction and reciprocal direction on the plane's axis.
    p : float
        Plane position.
    tn, tf : float
        The ray's interval inside the node.
    slack : float
        Absolute slack of the ray (:func:`spacetrees._kernels.rays.ray_slack`).

    Returns
    -------
    near : int
        0 when the low side (``x <= p``) is met first, 1 when the high side is.
    vn : bool
        The near side is visited, over ``[tn, ntf]``.
    ntf : float
    vf : bool
        The far side is visited, over ``[ftn, tf]``.
    ftn : float
    """
    if d == 0.0:
        if o < p:
            return 0, True, tf, False, tn
        if o > p:
            return 1, True, tf, False, tn
        return 0, True, tf, True, tn
    if o == p:
        ts = 0.0
    else:
        ts = (p - o) * inv
    e = t_err(ts, slack)
    near = 0 if d > 0.0 else 1
    ntf = min(tf, ts + e)
    ftn = max(tn, ts - e)
    return near, tn <= ntf, ntf, ftn <= tf, ftn
