"""One flat buffer per tree for the collision queries: what a query reads, passed as one argument.

A call from Python into a compiled kernel pays per argument (type dispatch and unboxing, ~0.2 us an
array on the project's VM), so the five arrays a collision walk reads from a BVH (volume refs,
spheres, oriented boxes, triangles, scene ids) are copied once into one ``int64`` buffer, cached on
the tree, and cut back into views inside the compiled call (:func:`unpack`: no copy). Floats are
stored as their bits (``view``); triangles are stored as float64 whatever the tree's dtype (the
arithmetic is float64 either way, so answers are unchanged), so every walk kernel is compiled for
one set of types.

Buffer layout (``int64``, header of :data:`HEADER` entries)::

    [0] V       volumes (4 R + 1; the root is the last)      [4] offset of vrefs  (V, 2) int64
    [1] m       stored triangles (rows of tris)              [5] offset of spheres (V, 4) float64
    [2] use_obb 0 for a sphere tree, else 1                  [6] offset of obbs   (V, 15) float64
    [3] n       scene triangles (pairs are encoded i n + j)  [7] offset of tris   (m, 9) float64
                                                              [8] offset of ids    (m,) int64
    [16:20] the root's sphere and [20:35] its oriented box (float64 bits), [35] the root's count
            (``-1``: an empty tree): a copy read by :func:`root_volume` without cutting the
            buffer into arrays (what a call that ends at the roots costs least with)
"""

from __future__ import annotations

import numpy as np

from .._config import inline_kernel, kernel

HEADER = 40
#: Where the copy of the root's sphere, box and count starts in the header.
ROOT = 16


def pack(vrefs, spheres, obbs, tris, ids, use_obb, n_scene):
    """The buffer of one tree (see the module docstring)."""
    V, m = len(vrefs), len(tris)
    sizes = (2 * V, 4 * V, 15 * V, 9 * m, m)
    offsets = HEADER + np.concatenate([[0], np.cumsum(sizes)[:-1]])
    buf = np.zeros(HEADER + sum(sizes), np.int64)
    buf[:9] = [V, m, int(bool(use_obb)), n_scene, *offsets]
    parts = (np.asarray(vrefs, np.int64), np.asarray(spheres, np.float64), np.asarray(obbs, np.float64),
             np.asarray(tris, np.float64), np.asarray(ids, np.int64))
    for off, size, arr in zip(offsets, sizes, parts):
        buf[off: off + size].view(arr.dtype)[:] = arr.reshape(-1)
    if V:
        buf[ROOT: ROOT + 4].view(np.float64)[:] = parts[1][V - 1]
        buf[ROOT + 4: ROOT + 19].view(np.float64)[:] = parts[2][V - 1]
        buf[ROOT + 19] = parts[0][V - 1, 1]
    else:
        buf[ROOT + 19] = -1
    return buf


def views(buf):
    """The five arrays of a buffer as NumPy views (the same types :func:`unpack` gives)."""
    V, m = int(buf[0]), int(buf[1])
    o = [int(x) for x in buf[4:9]]
    return (buf[o[0]: o[0] + 2 * V].reshape(V, 2), buf[o[1]: o[1] + 4 * V].view(np.float64).reshape(V, 4),
            buf[o[2]: o[2] + 15 * V].view(np.float64).reshape(V, 15),
            buf[o[3]: o[3] + 9 * m].view(np.float64).reshape(m, 9), buf[o[4]: o[4] + m])


@inline_kernel
def root_volume(buf):
    """``(empty, centre, radius, box)`` of a buffer's root (``box`` as
    :func:`spacetrees.collide._kernels.obb_row` gives it), read from the header's copy."""
    f = buf.view(np.float64)
    r = ROOT
    box = ((f[r + 4], f[r + 5], f[r + 6]), (f[r + 7], f[r + 8], f[r + 9]), (f[r + 10], f[r + 11], f[r + 12]),
           (f[r + 13], f[r + 14], f[r + 15]), (f[r + 16], f[r + 17], f[r + 18]))
    return buf[r + 19] < 0, (f[r], f[r + 1], f[r + 2]), f[r + 3], box


@kernel
def unpack(buf):
    """``(vrefs, spheres, obbs, tris, ids)``: views into a buffer (no copy)."""
    V, m = buf[0], buf[1]
    o0, o1, o2, o3, o4 = buf[4], buf[5], buf[6], buf[7], buf[8]
    vrefs = buf[o0: o0 + 2 * V].reshape((V, 2))
    sph = buf[o1: o1 + 4 * V].view(np.float64).reshape((V, 4))
    obb = buf[o2: o2 + 15 * V].view(np.float64).reshape((V, 15))
    tris = buf[o3: o3 + 9 * m].view(np.float64).reshape((m, 9))
    ids = buf[o4: o4 + m]
    return vrefs, sph, obb, tris, ids
