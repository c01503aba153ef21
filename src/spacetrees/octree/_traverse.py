"""Octree traversal: children visited in the order the ray meets them, front to back.

An interior cell is crossed as three implicit binary splits at its mid-planes (x, then y, then z),
each handled like a k-d tree node (:func:`spacetrees._kernels.planes.plane_split`: near side first,
far side pushed with its parametric interval). This visits exactly the one to four children the ray
pierces (a ray grazing a mid-plane within rounding visits both sides), in the order it meets them: an
ordered scheme equivalent to the parametric traversal of Revelles, Urena and Lastra, "An Efficient
Parametric Algorithm for Octree Traversal", WSCG 2000, but with robust handling of ``+-0.0``
direction components and of origins on mid-planes. Closest hit resumes only at pushed cells that
start no later than the best hit (widened by the ray's slack), so it stops at the first leaf holding a
hit safely inside that leaf's interval (a ray lying in a mid-plane visits both sides over the same
interval, so the leaf's own interval is not the test); a direct-mapped per-ray mailbox avoids
re-testing triangles that lie in several leaves (skips counted in ``counters[:, 2]``);
``count``/``intersect_all`` de-duplicate hits exactly.

The walk is written once (:func:`_walk`, a chunk of rays at a time) and parametrised by a mode constant
(``CLOSEST``, ``ANY``, ``ALL``) that decides what a leaf does and how the walk is pruned. It is inlined
into the ``closest`` and ``any_hit`` kernels (serial, over a range of chunks: each thread runs one range,
:func:`spacetrees._config.run_in_threads`), so that the other modes' branches are pruned; ``count`` and
``fill`` share one compiled ``ALL`` walk
(:func:`_walk_all`), as their ray/triangle work is the same and only what is written differs. The per-cell
walk (:func:`_descend`) and the root clip are inlined into the walk (a call per leaf had cost 3-28% of
the time: 0.72-0.97x the ns per ray on stadium and bunny rays, same hits). Measured and not taken: the
walk as one compiled function with the mode as a run-time argument (one compile for all four kernels)
ran 1.35-2.2x the ns per ray of closest and any hit, and a compiled (not inlined) per-chunk function with
the mode as a literal 1.15-2.2x; an extra inlined level between the kernel and the walk cost 6-10 s more
CPU time to compile per kernel (Numba's inlining pass), for the same machine code.

Narrow chains (cells with one non-empty child and seven empty leaves, e.g. the cells around a small
object deep inside a large enclosure) are crossed with one box test: a chain's first cell names, in
``jump``, the first cell below it that splits, and the walk clips the ray to that cell and goes on
there (or leaves the chain at once when the ray misses it), so depth costs nothing where nothing
splits. The stack holds at most three entries per level (one per mid-plane) and no tree is deeper
than :data:`MAX_DEPTH` (cells stop at 256 ulps of the scale first), so ``STACK_SIZE = 3 * MAX_DEPTH
+ 4`` never overflows (depth checked on load). ``counters[:, 0]`` counts cells entered.
"""

from __future__ import annotations

import numpy as np

from .._kernels import queries
from .._kernels.queries import record
from .._config import RAY_CHUNK, chunk_kernel, inline_kernel, kernel, run_in_threads
from .._kernels.floats import INF, t_err, widen
from .._kernels.hits import MAILBOX, closer, mailbox_seen, push_hit, unique_hits
from .._kernels.rays import ray_begin, ray_watertight
from .._kernels.triangles import tri_hit
from .._kernels.volumes import ray_interval_box
from .._kernels.planes import plane_split
from ._build import DEPTH_LIMIT, child_cube

#: Largest accepted depth bound (no tree gets deeper: cells stop at 256 ulps of the scale first).
MAX_DEPTH = DEPTH_LIMIT
#: Traversal stack entries (three per level).
STACK_SIZE = 3 * MAX_DEPTH + 4


@kernel
def _scale(cube):
    return max(abs(cube[0]), max(abs(cube[1]), abs(cube[2]))) + cube[3]


@inline_kernel
def _root_interval(cube, ox, oy, oz, ix, iy, iz, tmin, tmax, slack):
    h = cube[3]
    lo = (cube[0] - h, cube[1] - h, cube[2] - h)
    hi = (cube[0] + h, cube[1] + h, cube[2] + h)
    ok, t0, t1 = ray_interval_box(lo, hi, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
    t0 = max(tmin, t0 - t_err(t0, slack))
    return ok, t0, t1


@inline_kernel
def _descend(nodes, jump, jumps, node, level, bits, cx, cy, cz, h, ox, oy, oz, dx, dy, dz, ix, iy, iz, tn, tf, slack,
             st_i, st_f, sp):
    """Walk down from a (cell, mid-plane level) state to the next leaf, pushing far sides.

    Returns ``(leaf, tn, tf, sp, visits, ok)``; ``ok`` is False when the interval emptied.
    """
    visits = 0
    while True:
        if level == 0:
            visits += 1
            if nodes[node, 1] >= 0:
                return node, tn, tf, sp, visits, True
            r = jump[node]
            if r >= 0:  # a narrow chain: straight to the cell below it that splits, if the ray meets it
                cx = jumps[r, 1]
                cy = jumps[r, 2]
                cz = jumps[r, 3]
                h = jumps[r, 4]
                ok, t0, t1 = ray_interval_box((cx - h, cy - h, cz - h), (cx + h, cy + h, cz + h), ox, oy, oz, ix,
                                              iy, iz, tn, tf, slack)
                if not ok:
                    return node, tn, tf, sp, visits, False
                tn = max(tn, t0 - t_err(t0, slack))
                tf = t1
                node = np.int64(jumps[r, 0])
                continue
        elif level == 3:
            node = nodes[node, 0] + bits
            cx, cy, cz, h = child_cube(cx, cy, cz, h, bits)
            level = 0
            bits = 0
            continue
        if level == 0:
            near, vn, ntf, vf, ftn = plane_split(ox, dx, ix, cx, tn, tf, slack)
        elif level == 1:
            near, vn, ntf, vf, ftn = plane_split(oy, dy, iy, cy, tn, tf, slack)
        else:
            near, vn, ntf, vf, ftn = plane_split(oz, dz, iz, cz, tn, tf, slack)
        if vn and vf:
            st_i[sp, 0] = node
            st_i[sp, 1] = level + 1
            st_i[sp, 2] = bits | ((1 - near) << level)
            st_f[sp, 0] = cx
            st_f[sp, 1] = cy
            st_f[sp, 2] = cz
            st_f[sp, 3] = h
            st_f[sp, 4] = ftn
            st_f[sp, 5] = tf
            sp += 1
            bits = bits | (near << level)
            tf = ntf
        elif vn:
            bits = bits | (near << level)
            tf = ntf
        elif vf:
            bits = bits | ((1 - near) << level)
            tn = ftn
        else:
            return node, tn, tf, sp, visits, False
        level += 1


#: Walk modes: what a leaf does and how the walk is pruned (a constant at each call site of the inlined
#: :func:`_walk`, so the other modes' branches are pruned before typing).
CLOSEST, ANY, ALL = 0, 1, 2


@inline_kernel
def _walk(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, c, mode, out_t, out_prim, out_u, out_v,
          out_count, offsets, counters):
    """Ordered walk of the rays of chunk ``c`` through the octree, with the chunk's scratch (stack,
    mailbox, hit buffers), writing the mode's outputs (inlined, ``mode`` a constant at each call site).

    ``CLOSEST`` shrinks ``tmax`` to each nearer hit and resumes only at pushed cells that start no
    later than the best hit (widened by the ray's slack), writing ``out_t, out_prim, out_u, out_v``;
    ``ANY`` stops at the first hit, writing ``out_prim``; ``ALL`` collects every hit in growable buffers
    and de-duplicates them (sorted by ``(t, prim)``), then writes their number to ``out_count`` or, when
    ``offsets`` has rows (``fill``), the hits to ``out_prim, out_t`` from ``offsets[i]`` (rays with no
    room are skipped). The three counters go to ``counters`` when it has rows.
    """
    n = O.shape[0]
    want = counters.shape[0] > 0
    empty = nodes.shape[0] == 0
    fill = offsets.shape[0] > 0
    scale = _scale(cube)
    st_i = np.empty((STACK_SIZE, 3), np.int64)
    st_f = np.empty((STACK_SIZE, 6))
    mbox = np.empty(MAILBOX, np.int64)
    buf_p = np.empty(64 if mode == ALL else 0, np.int64)
    buf_t = np.empty(64 if mode == ALL else 0)
    for i in range(c * RAY_CHUNK, min(n, (c + 1) * RAY_CHUNK)):
        if mode == ALL and fill and offsets[i + 1] <= offsets[i]:
            continue
        best_t = INF
        best_p = -1
        bu = 0.0
        bv = 0.0
        nh = 0
        visits = 0
        tests = 0
        skips = 0
        tmin, tmax, ox, oy, oz, dx, dy, dz, ix, iy, iz, slack = ray_begin(O, D, TMIN, TMAX, i, scale)
        ok = (tmin <= tmax) and not empty
        tn = 0.0
        tf = 0.0
        if ok:
            ok, tn, tf = _root_interval(cube, ox, oy, oz, ix, iy, iz, tmin, tmax, slack)
        if ok:
            kx, ky, kz, sx, sy, sz, okx, oky, okz = ray_watertight(ox, oy, oz, dx, dy, dz)
            for q in range(MAILBOX):  # (a loop, not an array expression: see chunk_kernel)
                mbox[q] = -1
            node = 0
            level = 0
            bits = 0
            cx = cube[0]
            cy = cube[1]
            cz = cube[2]
            h = cube[3]
            sp = 0
            while True:
                node, tn, tf, sp, vis, live = _descend(nodes, jump, jumps, node, level, bits, cx, cy, cz, h, ox, oy, oz, dx, dy,
                                                       dz, ix, iy, iz, tn, tf, slack, st_i, st_f, sp)
                visits += vis
                if live:
                    cnt = nodes[node, 1]
                    first = nodes[node, 0]
                    for q in range(first, first + cnt):
                        j = leaf_ids[q]
                        if mailbox_seen(mbox, j):
                            skips += 1
                            continue
                        tests += 1
                        t, u, v = tri_hit(tris, j, okx, oky, okz, kx, ky, kz, sx, sy, sz, tmin, tmax)
                        if t < INF:
                            p = prim_ids[j]
                            if mode == CLOSEST:
                                if closer(t, p, best_t, best_p):
                                    best_t = t
                                    best_p = p
                                    bu = u
                                    bv = v
                                    tmax = t
                            elif mode == ANY:
                                best_p = p
                                break
                            else:
                                buf_p, buf_t = push_hit(buf_p, buf_t, nh, p, t)
                                nh += 1
                    if mode == ANY and best_p >= 0:
                        break
                # resume at the nearest pending cell; for CLOSEST only at one that may hold a closer hit:
                # once the best hit lies (safely) inside the current leaf's interval, every pending cell
                # starts beyond it and the walk stops. (Not tested against the leaf's own interval: a ray
                # lying in a splitting plane visits both sides over the same interval.)
                found = False
                wt = widen(best_t, slack)
                while sp > 0:
                    sp -= 1
                    if mode != CLOSEST or st_f[sp, 4] <= wt:
                        node = st_i[sp, 0]
                        level = st_i[sp, 1]
                        bits = st_i[sp, 2]
                        cx = st_f[sp, 0]
                        cy = st_f[sp, 1]
                        cz = st_f[sp, 2]
                        h = st_f[sp, 3]
                        tn = st_f[sp, 4]
                        tf = st_f[sp, 5]
                        found = True
                        break
                if not found:
                    break
        if mode != ALL:
            record(mode, i, best_t, best_p, bu, bv, 0, out_t, out_prim, out_u, out_v)
        else:
            nh = unique_hits(buf_p, buf_t, nh)
            if fill:
                for q in range(min(nh, offsets[i + 1] - offsets[i])):
                    out_prim[offsets[i] + q] = buf_p[q]
                    out_t[offsets[i] + q] = buf_t[q]
            else:
                out_count[i] = nh
        if want:
            counters[i, 0] = visits
            counters[i, 1] = tests
            counters[i, 2] = skips


@kernel
def _walk_all(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, c0, c1, out_count, offsets, out_prim,
              out_t, counters):
    """:func:`_walk` of chunks ``c0:c1`` in mode ``ALL``, compiled once for ``count`` and ``fill``."""
    for c in range(c0, c1):
        _walk(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, c, ALL, out_t, out_prim, out_t, out_t,
              out_count, offsets, counters)


@chunk_kernel
def _closest_chunks(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, c0, c1, out_t, out_prim, out_u,
                    out_v, counters):
    """:func:`_walk` of chunks ``c0:c1`` in mode ``CLOSEST`` (inlined: the mode's branches pruned)."""
    none = np.empty(0, np.int64)
    for c in range(c0, c1):
        _walk(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, c, CLOSEST, out_t, out_prim, out_u, out_v,
              none, none, counters)


@chunk_kernel
def _any_chunks(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, c0, c1, out_prim, counters):
    """:func:`_walk` of chunks ``c0:c1`` in mode ``ANY``."""
    none = np.empty(0, np.int64)
    no_t = np.empty(0)
    for c in range(c0, c1):
        _walk(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, c, ANY, no_t, out_prim, no_t, no_t, none,
              none, counters)


def _over_chunks(O, part):
    """Run ``part(c0, c1)`` over the chunks of ``RAY_CHUNK`` rays, one contiguous range of chunks per thread
    (:func:`spacetrees._config.run_in_threads`: the static split a ``prange`` makes)."""
    run_in_threads(part, (O.shape[0] + RAY_CHUNK - 1) // RAY_CHUNK)


# The entry points: serial kernels over ranges of chunks of RAY_CHUNK rays, one range per thread (no
# ``prange`` kernel to compile); the outputs a mode does not write are empty arrays. ``closest`` and
# ``any_hit`` inline the walk into kernels compiled with the parallel pipeline (its copy propagation
# drops the reference counting of the inlined walk's array arguments; see
# :func:`spacetrees._config.chunk_kernel`), ``count`` and ``fill`` share the plain ``ALL`` walk.

def closest(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, out_t, out_prim, out_u, out_v, counters):
    def part(c0, c1):
        _closest_chunks(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, c0, c1, out_t, out_prim,
                        out_u, out_v, counters)
    _over_chunks(O, part)


def any_hit(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, out_prim, counters):
    def part(c0, c1):
        _any_chunks(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, c0, c1, out_prim, counters)
    _over_chunks(O, part)


def count(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, out_count, counters):
    none = np.empty(0, np.int64)
    no_t = np.empty(0)

    def part(c0, c1):
        _walk_all(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, c0, c1, out_count, none, none,
                  no_t, counters)
    _over_chunks(O, part)


def fill(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, offsets, out_prim, out_t):
    none = np.empty(0, np.int64)
    no_counters = np.empty((0, 3), np.int64)

    def part(c0, c1):
        _walk_all(cube, nodes, leaf_ids, tris, prim_ids, jump, jumps, O, D, TMIN, TMAX, c0, c1, none, offsets, out_prim,
                  out_t, no_counters)
    _over_chunks(O, part)


#: (For the octree's walk a run-time mode measured 1.35-2.2x slower on closest and any-hit, one thread.)
query = queries.by_mode(closest, any_hit, count, fill)
