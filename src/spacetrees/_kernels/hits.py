"""Hits: the tie rule among equally near hits (:func:`closer`), per-ray mailboxing, growable hit
buffers, sorting and exact de-duplication of a ray's hits (``count`` / ``intersect_all``), and the
packaging of closest hits into geometry ids and normals.

Among hits at exactly the same ``t`` the smaller primitive id wins (:func:`closer`), so every structure
reports the same primitive as the brute-force oracle. A structure that lists a triangle in several
cells tests it once per ray where a small direct-mapped mailbox remembers it (:func:`mailbox_seen`),
and reports it once exactly (:func:`unique_hits`).
"""

from __future__ import annotations

import numpy as np

from numba import prange

from .._config import inline_kernel, kernel, parallel_kernel
from .floats import INF

#: Entries of the direct-mapped per-ray mailbox (a power of two).
MAILBOX = 32
#: Hits at or above which de-duplication switches from insertion sort to merge sort.
_SMALL = 32


@inline_kernel
def closer(t, prim, best_t, best_prim):
    """True when a hit ``(t, prim)`` beats ``(best_t, best_prim)``: nearer, or as near with a smaller id."""
    return t < best_t or (t == best_t and prim < best_prim and t < INF)


@inline_kernel
def no_hit():
    """The state of a walk before its first hit: ``(best_t, best_p, u, v, hits, visits, tests, skips)``
    = ``(inf, -1, 0, 0, 0, 0, 0, 0)``."""
    return INF, np.int64(-1), 0.0, 0.0, np.int64(0), np.int64(0), np.int64(0), np.int64(0)


@inline_kernel
def take_closer(t, p, u, v, best_t, best_p, bu, bv, tmax):
    """The closest-hit update of a traversal: ``(t, p, u, v)`` replaces ``(best_t, best_p, bu, bv)``
    and shrinks ``tmax`` to ``t`` when :func:`closer`; returns ``(best_t, best_p, bu, bv, tmax)``."""
    if closer(t, p, best_t, best_p):
        return t, p, u, v, t
    return best_t, best_p, bu, bv, tmax


@kernel
def sort_hits(ts, prims, start, end):
    """Insertion-sort ``ts[start:end]`` (and ``prims`` with it) by ``(t, prim)``."""
    for i in range(start + 1, end):
        t = ts[i]
        p = prims[i]
        j = i - 1
        while j >= start and (ts[j] > t or (ts[j] == t and prims[j] > p)):
            ts[j + 1] = ts[j]
            prims[j + 1] = prims[j]
            j -= 1
        ts[j + 1] = t
        prims[j + 1] = p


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


@inline_kernel
def _package_one(i, prim, normals, geom_ids, u, v, geom, normal):
    p = prim[i]
    if p < 0:
        geom[i] = -1
        normal[i, 0] = 0.0
        normal[i, 1] = 0.0
        normal[i, 2] = 0.0
        u[i] = 0.0
        v[i] = 0.0
    else:
        geom[i] = geom_ids[p]
        normal[i, 0] = normals[p, 0]
        normal[i, 1] = normals[p, 1]
        normal[i, 2] = normals[p, 2]


@kernel
def package_hits(prim, normals, geom_ids, u, v, geom, normal):
    """Geometry id and unit normal per hit (-1 and 0 on a miss, where ``u, v`` are zeroed too)."""
    for i in range(prim.shape[0]):
        _package_one(i, prim, normals, geom_ids, u, v, geom, normal)


#: Batches of more than this many hits are packaged by :func:`package_hits_parallel`.
PARALLEL_HITS = 1 << 14


@parallel_kernel
def package_hits_parallel(prim, normals, geom_ids, u, v, geom, normal):
    """:func:`package_hits` with the hits in parallel blocks (on the current Numba threads), so that
    packaging a large batch costs no serial time after a parallel query."""
    n = prim.shape[0]
    size = PARALLEL_HITS
    for c in prange((n + size - 1) // size):
        for i in range(c * size, min(n, (c + 1) * size)):
            _package_one(i, prim, normals, geom_ids, u, v, geom, normal)
