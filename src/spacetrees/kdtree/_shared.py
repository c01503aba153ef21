"""Traversal helpers shared by the k-d tree and the octree: robust ray/plane interval splitting, a small
per-ray mailbox, and the exact de-duplication of hits for ``count`` / ``intersect_all``.

Both structures cut space with axis-aligned planes and may list one triangle in several leaves. The
ray's parametric interval ``[tn, tf]`` in a node is split at the plane crossing
``ts = (p - o) / d`` (Havran, "Heuristic Ray Shooting Algorithms", PhD thesis, 2000, ch. 4: the
near/far child order), with three robustness rules:

* a zero direction component (``+0.0`` or ``-0.0``) means the ray is parallel to the plane: only the
  side holding the origin is visited, both sides when the origin lies *in* the plane;
* an origin exactly on the plane gives ``ts = 0`` (never ``0 * inf = NaN``);
* both child intervals are widened by the rounding error of ``ts`` plus the ray's absolute slack
  (:func:`spacetrees._geometry.ray_slack`), so a ray grazing a plane visits both sides rather than
  neither.
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel
from .._geometry import INF, sort_hits

#: Relative rounding bound of a plane distance ``(p - o) * (1/d)`` (three roundings, with margin).
REL = 1e-15
#: Entries of the direct-mapped per-ray mailbox (a power of two).
MAILBOX = 32
#: Hits at or above which de-duplication switches from insertion sort to merge sort.
_SMALL = 32


@inline_kernel
def t_err(t, slack):
    """Absolute error bound of a computed plane/box distance ``t`` (0 for infinite ``t``)."""
    if t > -INF and t < INF:
        return abs(t) * REL + slack
    return 0.0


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
        Absolute slack of the ray (:func:`spacetrees._geometry.ray_slack`).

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


@inline_kernel
def mailbox_seen(mbox, j):
    """True when triangle row ``j`` was already tested by this ray (direct-mapped cache); else record it.

    A collision only evicts an entry (the triangle is tested again), so the cache never changes a result.
    """
    slot = j & (MAILBOX - 1)
    if mbox[slot] == j:
        return True
    mbox[slot] = j
    return False


@kernel
def push_hit(buf_p, buf_t, nh, p, t):
    """Append a hit to growable buffers; returns the (possibly reallocated) buffers."""
    if nh >= buf_p.shape[0]:
        cap = 2 * buf_p.shape[0] + 16
        bp = np.empty(cap, np.int64)
        bt = np.empty(cap)
        bp[:nh] = buf_p[:nh]
        bt[:nh] = buf_t[:nh]
        buf_p = bp
        buf_t = bt
    buf_p[nh] = p
    buf_t[nh] = t
    return buf_p, buf_t


@kernel
def unique_hits(buf_p, buf_t, nh):
    """Sort ``buf_*[:nh]`` by ``(t, prim)`` in place and drop repeated prims; returns the new count.

    A triangle tested in several leaves gives bit-identical ``t`` each time (same row, same ray), so
    its repeats are adjacent in ``(t, prim)`` order.
    """
    if nh <= 1:
        return nh
    if nh < _SMALL:
        sort_hits(buf_t, buf_p, 0, nh)
    else:
        o1 = np.argsort(buf_p[:nh], kind="mergesort")
        tt = buf_t[:nh][o1]
        o2 = np.argsort(tt, kind="mergesort")
        order = o1[o2]
        sp = buf_p[:nh][order]
        st = buf_t[:nh][order]
        buf_p[:nh] = sp
        buf_t[:nh] = st
    k = 1
    for q in range(1, nh):
        if buf_p[q] != buf_p[k - 1] or buf_t[q] != buf_t[k - 1]:
            buf_p[k] = buf_p[q]
            buf_t[k] = buf_t[q]
            k += 1
    return k
