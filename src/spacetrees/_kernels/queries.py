"""Queries: what a traversal is asked, as one compiled entry point per structure.

Every structure's traversal module defines one parallel kernel ::

    query(*layout, O, D, TMIN, TMAX, mode, out_t, out_prim, out_u, out_v, offsets, counters)

whose walk is written once and parametrised by ``mode``, a *runtime* value, one of:

``CLOSEST``
    the nearest hit: ``out_t, out_prim, out_u, out_v`` per ray (``inf, -1, 0, 0`` on a miss); the walk
    shrinks its interval to each nearer hit and skips subtrees that start beyond it.
``ANY``
    some hit (shadow rays): ``out_prim`` per ray (``-1`` if none); the walk stops at the first hit.
``COUNT``
    the number of distinct triangles met, in ``out_prim``.
``FILL``
    every hit, written to ``out_prim[offsets[i]:offsets[i+1]]`` and ``out_t`` (same slice), sorted by
    ``(t, prim)`` (``offsets`` from a ``COUNT`` pass).

``counters`` is ``(n, 3)`` int64 (nodes or cells visited, primitive tests, mailbox skips) or ``(0, 3)``
when statistics are not wanted. Arrays a mode does not use are passed empty.

Why one kernel with a runtime mode rather than four kernels with the mode constant-folded: the mode is
loop-invariant, so its branches are perfectly predicted, and the BVH measured the same ns per ray
either way (closest 1.00x, any 0.99-1.01x on stadium camera and random rays, one thread), while
compiling one kernel instead of four took a third of the time (a parallel kernel compiles about three
times slower than the same body serial, and this is most of a cold start).
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel

CLOSEST, ANY, COUNT, FILL = 0, 1, 2, 3
MODES = {"closest": CLOSEST, "any": ANY, "count": COUNT, "fill": FILL}


@inline_kernel
def record(mode, i, t, p, u, v, hits, out_t, out_prim, out_u, out_v):
    """Write ray ``i``'s result for ``CLOSEST`` (``t, p, u, v``), ``ANY`` (``p``) or ``COUNT``
    (``hits``); ``FILL`` writes its hits during the walk."""
    if mode == CLOSEST:
        out_t[i] = t
        out_prim[i] = p
        out_u[i] = u
        out_v[i] = v
    elif mode == ANY:
        out_prim[i] = p
    elif mode == COUNT:
        out_prim[i] = hits


@inline_kernel
def count_work(counters, i, visits, tests, skips):
    """Store ray ``i``'s work counters when statistics are wanted (``counters`` has rows)."""
    if counters.shape[0] > 0:
        counters[i, 0] = visits
        counters[i, 1] = tests
        counters[i, 2] = skips


def no_outputs():
    """Typed empty output arrays, for the outputs a mode does not use (one compiled signature for all)."""
    return np.empty(0), np.empty(0, np.int64)


def by_mode(closest, any_hit, count, fill):
    """A ``query`` entry point over four kernels each compiled for its own mode, for walks where a
    compile-time mode measured faster than a run-time one (octree, k-d tree, BSP tree). The kernels
    take the layout and ray arrays, then ``(out_t, out_prim, out_u, out_v, counters)``,
    ``(out_prim, counters)``, ``(out_count, counters)`` and ``(offsets, out_prim, out_t)``."""

    def query(*args):
        *front, mode, out_t, out_prim, out_u, out_v, offsets, counters = args
        if mode == CLOSEST:
            closest(*front, out_t, out_prim, out_u, out_v, counters)
        elif mode == ANY:
            any_hit(*front, out_prim, counters)
        elif mode == COUNT:
            count(*front, out_prim, counters)
        else:
            fill(*front, offsets, out_prim, out_t)

    query.__doc__ = "The :mod:`spacetrees._kernels.queries` entry point: the kernel compiled for ``mode``."
    return query
